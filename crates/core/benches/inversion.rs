#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

//! The inversion of eq. (6) on the map identified from the committed fixture (simulated
//! unit 1, d = 2), with the paper's λ_P = λ_ΔP = 10:
//!
//! - `real_time/tracking_step`: one warm-started Gauss-Newton solve of a typical tracking
//!   step (a 30 mm circle at 10 mm/s, 50 Hz: the reference moves 0.2 mm per call; the warm
//!   start is the previous solution), cycling through 500 consecutive steps;
//! - `real_time/cold_start`: the same references from the vented state (0 kPa);
//! - `real_time/outside`: a reference 100 mm outside the workspace, warm-started at the
//!   centre (the solve presses against the bounds);
//! - `kernel/predict_with_jacobian`: one evaluation of f and J_f, the unit of work;
//! - `offline/tracking_step`: the ten-start Levenberg-Marquardt on the tracking steps.
//!
//! The budget of the whole control step is 2 µs; the Gauss-Newton solve should be well
//! under it.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use softctl_core::chambers::{Channels, Pressures};
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::{Inverter, OfflineInverter, RealTimeInverter};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::static_map::{StaticMap, equilibria, fit_static_map};
use std::hint::black_box;

fn map() -> StaticMap {
    let text = include_str!("../tests/fixtures/staircase_unit1_150s.csv");
    let data = Dataset::parse_csv("fixture", text, 0.02).unwrap();
    fit_static_map(
        &equilibria(&data.samples, data.dt),
        2,
        1e-4,
        241.0,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap()
}

/// 500 consecutive tracking steps: (reference, previous command).
fn tracking(map: &StaticMap) -> Vec<(Vector3<f64>, Pressures)> {
    let centre = map.predict(&Vector3::repeat(100.0));
    let mut gn = RealTimeInverter::default();
    (0..500)
        .map(|k| {
            let th = 0.2 * k as f64 / 30.0;
            let p_ref = centre + Vector3::new(30.0 * th.cos(), 30.0 * th.sin(), 0.0);
            let prev = gn.previous;
            gn.step(map, &p_ref).unwrap();
            (p_ref, prev)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let map = map();
    let steps = tracking(&map);
    let (gn, lm) = (RealTimeInverter::default(), OfflineInverter::default());
    let mut g = c.benchmark_group("inversion");
    let mut k = 0;
    g.bench_function("kernel/predict_with_jacobian", |b| {
        b.iter(|| {
            k = (k + 1) % steps.len();
            black_box(map.predict_with_jacobian(black_box(&steps[k].1.fixed::<3>())))
        })
    });
    g.bench_function("real_time/tracking_step", |b| {
        b.iter(|| {
            k = (k + 1) % steps.len();
            let (p_ref, prev) = &steps[k];
            black_box(gn.invert(&map, black_box(p_ref), prev).unwrap().cost)
        })
    });
    g.bench_function("real_time/cold_start", |b| {
        b.iter(|| {
            k = (k + 1) % steps.len();
            let zero = Pressures::zeros(Channels::THREE);
            black_box(gn.invert(&map, black_box(&steps[k].0), &zero).unwrap().cost)
        })
    });
    let far = map.predict(&Vector3::repeat(120.0)) + Vector3::new(250.0, 0.0, 0.0);
    let centre = Pressures::repeat(Channels::THREE, 120.5);
    g.bench_function("real_time/outside", |b| {
        b.iter(|| black_box(gn.invert(&map, black_box(&far), &centre).unwrap().cost))
    });
    g.bench_function("offline/tracking_step", |b| {
        b.iter(|| {
            k = (k + 1) % steps.len();
            let (p_ref, prev) = &steps[k];
            black_box(lm.invert(&map, black_box(p_ref), prev).unwrap().cost)
        })
    });
    g.finish();
    // the whole control step the loop runs at 50 Hz: inversion, Jacobian, M⁺, PI, saturation
    let mut g = c.benchmark_group("control");
    let mut controller = Controller::new(
        ControllerConfig::default().with_gains(Gains::default_jacobian()),
        map.clone(),
        nalgebra::DMatrix::identity(3, 3) * 0.004,
        RealTimeInverter::default(),
    )
    .unwrap();
    g.bench_function("step_ff+fb_jacobian", |b| {
        b.iter(|| {
            k = (k + 1) % steps.len();
            let r = &steps[k].0;
            let measured = r + Vector3::new(0.4, -0.3, 0.2);
            black_box(
                controller
                    .control(black_box(r), Some(&measured), 0.02)
                    .command,
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
