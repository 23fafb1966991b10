#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

//! One MPC period (docs/mpc.md) against the 20 ms budget, by horizon: the map and the
//! t_r = 2 residual model identified from the committed fixture (simulated unit 1), a 20 mm
//! circle previewed at 50 Hz, the real-time inversion for the feedforward (one new solve per
//! period), a measurement 0.5 mm off the reference. Group `mpc/step`, sizes N = 10, 15, 25.
//! Each period builds the free response, Γ, the condensed Q, q and the bounds, and runs
//! clarabel's interior-point solve (no warm start: clarabel has none).
//!
//! `mpc/step_n6/15`: the same period for six chambers at N = 15 (90 decisions instead of
//! 45): the example map of six bellows (`StaticMap::example`, degree 2) and a t_r = 2
//! residual model of the fixture's first rows' shape (stable, lightly coupled), a 15 mm
//! circle about the map at 100 kPa.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector, Vector3};
use softctl_core::control::controller::TrackingController;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::residual::{ResidualModel, fit_residual_model, residuals};
use softctl_core::identify::static_map::{StaticMap, equilibria, fit_static_map};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let text = include_str!("../tests/fixtures/staircase_unit1_150s.csv");
    let data = Dataset::parse_csv("fixture", text, 0.02).unwrap();
    let map = fit_static_map(
        &equilibria(&data.samples, data.dt),
        2,
        1e-4,
        241.0,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let r = residuals(&data.samples, &map);
    let model = fit_residual_model(
        &data.samples,
        &r,
        0..data.samples.len(),
        2,
        1e-4,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let centre = map.predict(&Vector3::repeat(100.0));
    let traj = move |k: usize| {
        let th = 0.02 * k as f64;
        centre + Vector3::new(20.0 * th.cos(), 20.0 * th.sin(), 2.0 * th.sin())
    };
    let mut g = c.benchmark_group("mpc");
    for horizon in [10, 15, 25] {
        let config = MpcConfig {
            horizon,
            ..MpcConfig::default()
        };
        let mut mpc = Mpc::new(config, map.clone(), &model, RealTimeInverter::default()).unwrap();
        let mut k = 0usize;
        g.bench_with_input(BenchmarkId::new("step", horizon), &horizon, |b, _| {
            b.iter(|| {
                k += 1;
                let p = traj(k) + Vector3::new(0.5, -0.3, 0.2);
                black_box(mpc.step(&traj(k), &|j| traj(k + j), Some(&p), 0.02).command)
            })
        });
        assert_eq!(mpc.stats.fallbacks, 0, "every benchmarked QP solved");
    }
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
    let traj6 = move |k: usize| {
        let th = 0.02 * k as f64;
        centre6 + Vector3::new(15.0 * th.cos(), 15.0 * th.sin(), 2.0 * th.sin())
    };
    let mut mpc = Mpc::new(
        MpcConfig::default(),
        map6,
        &model6,
        RealTimeInverter::default(),
    )
    .unwrap();
    let mut k = 0usize;
    g.bench_with_input(BenchmarkId::new("step_n6", 15), &15, |b, _| {
        b.iter(|| {
            k += 1;
            let p = traj6(k) + Vector3::new(0.5, -0.3, 0.2);
            black_box(
                mpc.step(&traj6(k), &|j| traj6(k + j), Some(&p), 0.02)
                    .command,
            )
        })
    });
    assert_eq!(mpc.stats.fallbacks, 0, "every benchmarked QP solved");
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
