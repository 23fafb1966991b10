//! The MPC's commands are always finite, within `[0, P_max]` and within the rate limit
//! `|P_k − P_{k−1}| ≤ r·dt`, whatever references (reachable or absurd), measurements,
//! dropouts and settings arrive (proptest); and a QP that does not solve falls back to the
//! clamped feedforward.

use nalgebra::Vector3;
use proptest::prelude::*;
use softctl_core::control::controller::TrackingController;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::residual::{ResidualModel, fit_residual_model, residuals};
use softctl_core::identify::static_map::{StaticMap, equilibria, fit_static_map};

fn fixture() -> (StaticMap, ResidualModel) {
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
    (map, model)
}

fn check(cmd: &Vector3<f64>, last: &Vector3<f64>, p_max: f64, step: f64) -> Result<(), String> {
    for i in 0..3 {
        let v = cmd[i];
        if !(v.is_finite() && (0.0..=p_max).contains(&v)) {
            return Err(format!("chamber {i}: {v} kPa outside [0, {p_max}]"));
        }
        if (v - last[i]).abs() > step + 1e-9 {
            return Err(format!(
                "chamber {i}: change {} kPa above the limit {step}",
                v - last[i]
            ));
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    #[test]
    fn commands_respect_bounds_and_rates(
        refs in proptest::collection::vec(proptest::array::uniform3(-300.0f64..300.0), 8..30),
        offsets in proptest::collection::vec(
            proptest::option::weighted(0.85, proptest::array::uniform3(-40.0f64..40.0)), 30),
        horizon in 2usize..12,
        rate in 50.0f64..5000.0,
        p_max in 150.0f64..241.0,
        lambda_dp in prop_oneof![Just(0.0), 1.0f64..1e5],
        observer_gain in 0.05f64..1.0,
        absurd in any::<bool>(),
    ) {
        let (map, model) = fixture();
        let config = MpcConfig {
            horizon,
            rate_limit: rate,
            p_max,
            lambda_dp,
            observer_gain,
            ..MpcConfig::default()
        };
        let mut mpc = Mpc::new(config, map.clone(), &model, RealTimeInverter::default()).unwrap();
        // references around the workspace's centre, or (absurd) anywhere in a 600 mm cube
        let centre = map.predict(&Vector3::repeat(100.0));
        let at = |k: usize| {
            let r = Vector3::from(refs[k.min(refs.len() - 1)]);
            if absurd { r } else { centre + r * 0.1 }
        };
        let mut last = Vector3::zeros();
        for (k, offset) in offsets.iter().take(refs.len()).enumerate() {
            let measured = offset.map(|o| at(k) + Vector3::from(o));
            let out = mpc.step(&at(k), &|j| at(k + j), measured.as_ref(), 0.02);
            let cmd = out.command.pressures().fixed::<3>();
            if let Err(e) = check(&cmd, &last, p_max, rate * 0.02) {
                return Err(TestCaseError::fail(format!("period {k}: {e}")));
            }
            prop_assert!(out.p_ff.iter().all(|v| v.is_finite()));
            prop_assert_eq!(out.p_fb, softctl_core::Pressures::from(cmd) - out.p_ff);
            last = cmd;
        }
    }
}

#[test]
fn a_qp_that_does_not_solve_falls_back_to_the_clamped_feedforward() {
    let (map, model) = fixture();
    // one interior-point iteration cannot converge: status MaxIterations
    let config = MpcConfig {
        max_iter: 1,
        rate_limit: 500.0,
        ..MpcConfig::default()
    };
    let mut mpc = Mpc::new(config, map.clone(), &model, RealTimeInverter::default()).unwrap();
    let target = map.predict(&Vector3::new(150.0, 80.0, 120.0));
    let rest = map.predict(&Vector3::zeros());
    let mut last = Vector3::zeros();
    for k in 0..40 {
        let out = mpc.step(&target, &|_| target, Some(&rest), 0.02);
        assert!(!mpc.stats.last_solved);
        assert_eq!(mpc.stats.fallbacks, k + 1);
        // the feedforward, moved towards at the rate limit
        let step = 500.0 * 0.02;
        let expect = Vector3::from_fn(|i, _| out.p_ff[i].clamp(last[i] - step, last[i] + step));
        assert_eq!(out.command.pressures().fixed::<3>(), expect);
        assert!(out.saturated || out.command.pressures() == out.p_ff);
        last = out.command.pressures().fixed::<3>();
    }
    // after 40 periods at 10 kPa each the feedforward is reached
    assert_eq!(
        last,
        mpc.step(&target, &|_| target, Some(&rest), 0.02)
            .p_ff
            .fixed::<3>()
    );

    // non-finite data never reach the solver: a NaN reference falls back too
    let mut mpc = Mpc::new(
        MpcConfig::default(),
        map.clone(),
        &model,
        RealTimeInverter::default(),
    )
    .unwrap();
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    let out = mpc.step(&nan, &|_| nan, Some(&rest), 0.02);
    assert!(!mpc.stats.last_solved && mpc.stats.solves == 0);
    assert!(
        out.command
            .kpa()
            .iter()
            .all(|v| v.is_finite() && (0.0..=241.0).contains(v))
    );
}
