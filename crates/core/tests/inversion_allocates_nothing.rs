//! The real-time inversion performs no heap allocation per call: a counting global
//! allocator (this test binary only) sees zero allocations across warm-started tracking
//! steps, cold starts, references far outside the workspace, and the error path.
//!
//! The workspace denies `unsafe_code`; this test binary alone allows it, because a counting
//! allocator must implement the unsafe trait `GlobalAlloc` (it only forwards to `System`).
#![allow(unsafe_code)]

use nalgebra::Vector3;
use softctl_core::control::controller::{Controller, ControllerConfig, FeedforwardSolver};
use softctl_core::control::feedback::{FeedbackMap, Gains};
use softctl_core::control::inversion::{Inverter, RealTimeInverter};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::static_map::{equilibria, fit_static_map};

mod counting_alloc;
use counting_alloc::allocations;

#[test]
fn real_time_inversion_and_control_step_allocate_nothing_per_call() {
    // construction may allocate (the fit, the map); the solves may not
    let text = include_str!("fixtures/staircase_unit1_150s.csv");
    let data = Dataset::parse_csv("staircase_unit1_150s.csv", text, 0.02).unwrap();
    let map = fit_static_map(
        &equilibria(&data.samples, data.dt),
        2,
        1e-4,
        241.0,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let mut gn = RealTimeInverter::default();
    let centre = map.predict(&Vector3::repeat(100.0));
    let references: Vec<Vector3<f64>> = (0..500)
        .map(|k| {
            let th = 0.01 * k as f64;
            centre + Vector3::new(30.0 * th.cos(), 30.0 * th.sin(), 5.0 * th.sin())
        })
        .chain([
            Vector3::new(300.0, 0.0, 150.0),
            Vector3::new(0.0, 0.0, 50.0),
            Vector3::new(1e6, -1e6, 1e6),
        ])
        .collect();
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);

    let before = allocations();
    let mut checksum = 0.0;
    for p_ref in &references {
        checksum += gn.step(&map, p_ref).unwrap().cost;
    }
    Inverter::reset(&mut gn);
    checksum += gn.step(&map, &references[0]).unwrap().cost;
    checksum += FeedforwardSolver::solve(&mut gn, &map, &references[1])[0];
    let error = gn.step(&map, &nan).is_err();
    checksum += FeedforwardSolver::solve(&mut gn, &map, &nan)[0];
    let after = allocations();

    assert!(error && checksum.is_finite());
    assert_eq!(
        after - before,
        0,
        "{} allocations in {} solves",
        after - before,
        references.len() + 4
    );

    // the whole control step: inversion, Jacobian, M⁺, PI, saturation; with dropouts.
    // (In the same test function: the counter is global and tests run in parallel.)
    for map_kind in [FeedbackMap::Jacobian, FeedbackMap::Paper] {
        let config = ControllerConfig {
            feedback_map: map_kind,
            gains: Some(Gains::default_jacobian()),
            ..ControllerConfig::default()
        };
        let m_paper = nalgebra::DMatrix::from_row_slice(
            3,
            3,
            &[
                0.0004, 0.0044, -0.0039, -0.0036, 0.0024, 0.0026, 0.0008, 0.0007, 0.0007,
            ],
        );
        let mut controller =
            Controller::new(config, map.clone(), m_paper, RealTimeInverter::default()).unwrap();
        let before = allocations();
        let mut checksum = 0.0;
        for (k, r) in references.iter().enumerate() {
            let measured = (k % 17 != 3).then(|| r + Vector3::new(0.5, -0.3, 0.2));
            checksum += controller.control(r, measured.as_ref(), 0.02).command.kpa()[0];
        }
        let after = allocations();
        assert!(checksum.is_finite());
        assert_eq!(
            after - before,
            0,
            "{map_kind:?}: {} allocations in {} control steps",
            after - before,
            references.len()
        );
    }
    // the same for one, six and eight chambers: the kernels are fixed-size for every n
    {
        use softctl_core::chambers::{Channels, Pressures};
        use softctl_core::identify::static_map::StaticMap;
        for n in [1, 6, 8] {
            let map = StaticMap::example(Channels::new(n).unwrap(), 241.0);
            let centre = map.predict(&Pressures::repeat(map.channels(), 100.0));
            let references: Vec<Vector3<f64>> = (0..400)
                .map(|k| {
                    let th = 0.05 * k as f64;
                    centre + Vector3::new(8.0 * th.cos(), 8.0 * th.sin(), 0.0)
                })
                .collect();
            for map_kind in [FeedbackMap::Jacobian, FeedbackMap::Paper] {
                let config = ControllerConfig {
                    feedback_map: map_kind,
                    gains: Some(Gains::default_jacobian()),
                    ..ControllerConfig::default()
                };
                let m_paper = nalgebra::DMatrix::from_fn(3, n, |i, j| 0.001 * (1 + i + j) as f64);
                let mut controller =
                    Controller::new(config, map.clone(), m_paper, RealTimeInverter::default())
                        .unwrap();
                let before = allocations();
                let mut checksum = 0.0;
                for (k, r) in references.iter().enumerate() {
                    let measured = (k % 17 != 3).then(|| r + Vector3::new(0.5, -0.3, 0.2));
                    let out = controller.control(r, measured.as_ref(), 0.02);
                    checksum += out.command.kpa().iter().sum::<f64>();
                }
                let after = allocations();
                assert!(checksum.is_finite());
                assert_eq!(
                    after - before,
                    0,
                    "n = {n}, {map_kind:?}: {} allocations in {} control steps",
                    after - before,
                    references.len()
                );
            }
        }
    }
}
