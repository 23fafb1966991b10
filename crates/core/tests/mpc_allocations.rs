//! How much the MPC allocates per period after warm-up, counted by a counting global
//! allocator (this test binary only; the pattern of `inversion_allocates_nothing.rs`).
//!
//! softctl's own part of the step (the feedforward cache, the free response, Γ, the
//! condensed Q and q, the bounds, the data updates) allocates nothing: every buffer is sized
//! in `Mpc::new`. clarabel 0.11's `solve` makes one heap allocation per call; that count is
//! measured and held here (a rise means a new allocation somewhere) rather than asserted to
//! be zero, and `docs/mpc.md` reports it. The same holds for six chambers (the n-chamber
//! kernels are fixed-size, the stacks sized in `new`).
//!
//! The counter is global, so everything runs in one test function, kept short enough
//! (debug build) that libtest's "running for over 60 seconds" notice, which allocates,
//! never fires inside a counted stretch.
#![allow(unsafe_code)]

use nalgebra::{DMatrix, DVector, Vector3};
use softctl_core::control::controller::TrackingController;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::residual::{ResidualModel, fit_residual_model, residuals};
use softctl_core::identify::static_map::{StaticMap, equilibria, fit_static_map};

mod counting_alloc;
use counting_alloc::allocations;

#[test]
fn allocations_per_mpc_period_are_clarabels_only_and_bounded() {
    let text = include_str!("fixtures/staircase_unit1_150s.csv");
    let d = Dataset::parse_csv("fixture", text, 0.02).unwrap();
    let map = fit_static_map(
        &equilibria(&d.samples, d.dt),
        2,
        1e-4,
        241.0,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let r = residuals(&d.samples, &map);
    let model = fit_residual_model(
        &d.samples,
        &r,
        0..d.samples.len(),
        2,
        1e-4,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let centre = map.predict(&Vector3::repeat(100.0));
    let traj = |k: usize| {
        let th = 0.05 * k as f64;
        centre + Vector3::new(20.0 * th.cos(), 20.0 * th.sin(), 3.0 * th.sin())
    };
    for horizon in [10, 25] {
        let config = MpcConfig {
            horizon,
            ..MpcConfig::default()
        };
        let mut mpc = Mpc::new(config, map.clone(), &model, RealTimeInverter::default()).unwrap();
        // warm-up
        for k in 0..10 {
            let y = traj(k) + Vector3::new(0.5, -0.3, 0.2);
            mpc.step(&traj(k), &|j| traj(k + j), Some(&y), 0.02);
        }
        let periods = 100;
        let before = allocations();
        let mut checksum = 0.0;
        for k in 10..10 + periods {
            let y = (k % 17 != 3).then(|| traj(k) + Vector3::new(0.5, -0.3, 0.2));
            checksum += mpc
                .step(&traj(k), &|j| traj(k + j), y.as_ref(), 0.02)
                .command
                .kpa()[0];
        }
        let per_period = (allocations() - before) as f64 / periods as f64;
        assert!(checksum.is_finite());
        assert_eq!(mpc.stats.fallbacks, 0);
        println!("horizon {horizon}: {per_period:.1} allocations per period (clarabel's solve)");
        // what clarabel 0.11 does today: one per solve
        assert!(per_period <= 1.0, "{per_period} allocations per period");

        // softctl's part alone, without the solve: zero (the fallback path skips clarabel)
        let mut nothing = Mpc::new(
            MpcConfig {
                horizon,
                ..MpcConfig::default()
            },
            map.clone(),
            &model,
            RealTimeInverter::default(),
        )
        .unwrap();
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        let mut counts = Vec::with_capacity(30);
        for k in 0..30 {
            let before = allocations();
            nothing.step(&traj(k), &|_| nan, Some(&traj(k)), 0.02);
            counts.push(allocations() - before);
        }
        println!("horizon {horizon}, without the solve: {counts:?}");
        assert!(counts.iter().all(|&c| c == 0));
    }

    // six chambers (the example map of six bellows, a t_r = 2 residual model): no more
    // than the three-chamber MPC, i.e. clarabel's one per solve and none of softctl's
    let six = softctl_core::Channels::new(6).unwrap();
    let map6 = StaticMap::example(six, 241.0);
    let nz = 9;
    let model6 = ResidualModel {
        history: 2,
        a: DMatrix::from_fn(nz, nz, |i, j| {
            if i < 3 {
                if j == i {
                    0.6
                } else if j == i + 3 {
                    0.2
                } else {
                    0.0
                }
            } else if j + 3 == i {
                1.0
            } else {
                0.0
            }
        }),
        b: DMatrix::from_fn(nz, 6, |i, j| {
            if i < 3 {
                0.01 * ((i + j) as f64).cos()
            } else {
                0.0
            }
        }),
        mu_z: DVector::zeros(nz),
        mu_z_next: DVector::zeros(nz),
        s_z: DVector::repeat(nz, 1.0),
        mu_u: DVector::repeat(6, 100.0),
        s_u: DVector::repeat(6, 50.0),
        lambda: 0.0,
        n_snapshots: 0,
    };
    let centre6 = map6.predict(&softctl_core::Pressures::repeat(six, 100.0));
    let traj6 = |k: usize| {
        let th = 0.05 * k as f64;
        centre6 + Vector3::new(15.0 * th.cos(), 15.0 * th.sin(), 2.0 * th.sin())
    };
    let mut mpc = Mpc::new(
        MpcConfig::default(),
        map6.clone(),
        &model6,
        RealTimeInverter::default(),
    )
    .unwrap();
    for k in 0..10 {
        let y = traj6(k) + Vector3::new(0.5, -0.3, 0.2);
        mpc.step(&traj6(k), &|j| traj6(k + j), Some(&y), 0.02);
    }
    let periods = 100;
    let before = allocations();
    let mut checksum = 0.0;
    for k in 10..10 + periods {
        let y = (k % 17 != 3).then(|| traj6(k) + Vector3::new(0.5, -0.3, 0.2));
        let out = mpc.step(&traj6(k), &|j| traj6(k + j), y.as_ref(), 0.02);
        checksum += out.command.kpa()[5];
    }
    let per_period = (allocations() - before) as f64 / periods as f64;
    assert!(checksum.is_finite());
    assert_eq!(mpc.stats.fallbacks, 0);
    println!("six chambers, horizon 15: {per_period:.1} allocations per period (clarabel's solve)");
    assert!(per_period <= 1.0, "{per_period} allocations per period");
    let mut nothing = Mpc::new(
        MpcConfig::default(),
        map6,
        &model6,
        RealTimeInverter::default(),
    )
    .unwrap();
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    let mut counts = Vec::with_capacity(30);
    for k in 0..30 {
        let before = allocations();
        nothing.step(&traj6(k), &|_| nan, Some(&traj6(k)), 0.02);
        counts.push(allocations() - before);
    }
    println!("six chambers, without the solve: {counts:?}");
    assert!(counts.iter().all(|&c| c == 0));
}
