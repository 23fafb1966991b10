//! The MPC on planar models (m = 2 tip coordinates) of four and six chambers, and the shapes
//! it refuses.
//!
//! Plant and model: the example map of n evenly spaced bellows (`StaticMap::example`, degree
//! 2, so the MPC's linearisation is not exact) restricted to its x, y columns, and a
//! first-order lag `p_{k+1} = p_k + α (f(P_k) − p_k)`, α = 0.3, whose residual model
//! `r_{k+1} = (1 − α) r_k` (t_r = 0) the MPC is given exactly. A 20 mm circle in the plane,
//! 8 s per turn, with a z of 50 mm in every reference that a planar model must ignore, and a
//! dropout every 37th period. The PI (FF + FB, K_P 2, K_I 5) runs the same loop.
//!
//! Checked: n values in [0, P_max] in every command, z never enters the MPC's state, the
//! MPC's RMSE in the plane is below the PI's and under 0.2 mm (measured when written:
//! 4 chambers MPC 0.046 mm / PI 0.27 mm, 6 chambers MPC 0.022 mm / PI 0.25 mm).

use nalgebra::{DMatrix, DVector, Vector3};
use softctl_core::Channels;
use softctl_core::control::controller::{Controller, ControllerConfig, TrackingController};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::control::mpc::{Mpc, MpcConfig, MpcError};
use softctl_core::identify::residual::ResidualModel;
use softctl_core::identify::static_map::StaticMap;

const P_MAX: f64 = 241.0;
const ALPHA: f64 = 0.3;

fn planar_map(n: usize) -> StaticMap {
    let full = StaticMap::example(Channels::new(n).unwrap(), P_MAX);
    StaticMap {
        w: full.w.columns(0, 2).into_owned(),
        ..full
    }
}

fn lag_model(n: usize, m: usize) -> ResidualModel {
    ResidualModel {
        history: 0,
        a: DMatrix::identity(m, m) * (1.0 - ALPHA),
        b: DMatrix::zeros(m, n),
        mu_z: DVector::zeros(m),
        mu_z_next: DVector::zeros(m),
        s_z: DVector::repeat(m, 1.0),
        mu_u: DVector::zeros(n),
        s_u: DVector::repeat(n, 1.0),
        lambda: 0.0,
        n_snapshots: 0,
    }
}

/// RMSE in the plane from period 150 on, and every command.
fn run(map: &StaticMap, c: &mut dyn TrackingController) -> (f64, Vec<Vec<f64>>) {
    let n = map.channels();
    let centre = map.predict(&softctl_core::Pressures::repeat(n, 120.0));
    let reference = |k: usize| {
        let th = 2.0 * std::f64::consts::PI * k as f64 * 0.02 / 8.0;
        Vector3::new(centre.x + 20.0 * th.cos(), centre.y + 20.0 * th.sin(), 50.0)
    };
    let mut y = map.predict(&softctl_core::Pressures::zeros(n));
    let (mut sum, mut count) = (0.0, 0);
    let mut commands = Vec::new();
    for k in 0..1200 {
        if k >= 150 {
            sum += (y - reference(k)).xy().norm_squared();
            count += 1;
        }
        let measured = (k % 37 != 5).then_some(y);
        let out = c.step(
            &reference(k),
            &|j| reference(k + j),
            measured.as_ref(),
            0.02,
        );
        let p = out.command.pressures();
        assert_eq!(p.channels(), n);
        commands.push(p.as_slice().to_vec());
        y += ALPHA * (map.predict(&p) - y);
        assert!(y.z.abs() < f64::MIN_POSITIVE, "a planar plant: {y}");
    }
    ((sum / count as f64).sqrt(), commands)
}

#[test]
fn planar_models_of_four_and_six_chambers_track_a_circle() {
    for n in [4, 6] {
        let map = planar_map(n);
        assert_eq!(map.outputs(), 2);
        let model = lag_model(n, 2);
        let mut mpc = Mpc::new(
            MpcConfig::default(),
            map.clone(),
            &model,
            RealTimeInverter::default(),
        )
        .unwrap();
        let (mpc_rmse, commands) = run(&map, &mut mpc);
        assert_eq!(mpc.stats.fallbacks, 0);
        assert!(
            mpc.disturbance.z.abs() < f64::MIN_POSITIVE,
            "{}",
            mpc.disturbance
        );
        assert!(mpc.prediction().unwrap().z.abs() < f64::MIN_POSITIVE);
        for c in &commands {
            assert!(c.iter().all(|v| (0.0..=P_MAX).contains(v)), "{c:?}");
        }
        let mut pi = Controller::new(
            ControllerConfig::default().with_gains(Gains::diagonal(2.0, 5.0)),
            map.clone(),
            model.feedback_map_paper(),
            RealTimeInverter::default(),
        )
        .unwrap();
        let (pi_rmse, _) = run(&map, &mut pi);
        eprintln!("planar, {n} chambers: MPC {mpc_rmse:.3} mm, PI (2, 5) {pi_rmse:.3} mm");
        assert!(
            mpc_rmse < pi_rmse,
            "{n}: MPC {mpc_rmse} mm, PI {pi_rmse} mm"
        );
        assert!(mpc_rmse < 0.2, "{n}: MPC {mpc_rmse} mm");
    }
}

#[test]
fn unsupported_shapes_are_refused_in_one_line() {
    let refuse = |map: StaticMap, model: ResidualModel| match Mpc::new(
        MpcConfig::default(),
        map,
        &model,
        RealTimeInverter::default(),
    ) {
        Err(e @ MpcError::Dimensions { .. }) => {
            let text = e.to_string();
            assert!(!text.contains('\n'), "{text}");
            text
        }
        other => panic!("{other:?}"),
    };
    // a tip of one coordinate
    let full = StaticMap::example(Channels::new(4).unwrap(), P_MAX);
    let line = StaticMap {
        w: full.w.columns(0, 1).into_owned(),
        ..full.clone()
    };
    let text = refuse(line, lag_model(4, 1));
    assert!(text.contains("1 tip coordinates"), "{text}");
    // a residual model of another chamber count or tip than the map's
    let text = refuse(full.clone(), lag_model(3, 3));
    assert!(
        text.contains("map has 4 chambers") && text.contains("model 3 chambers"),
        "{text}"
    );
    refuse(full.clone(), lag_model(4, 2));
    refuse(planar_map(4), lag_model(4, 3));
    // a residual model whose arrays disagree
    let mut broken = lag_model(4, 3);
    broken.s_z = DVector::repeat(2, 1.0);
    let text = refuse(full.clone(), broken);
    assert!(text.contains("0 tip coordinates"), "{text}");
    // every n of 1 to 8 with a spatial tip is taken
    for n in 1..=8 {
        let map = StaticMap::example(Channels::new(n).unwrap(), P_MAX);
        assert!(
            Mpc::new(
                MpcConfig {
                    horizon: 3,
                    ..MpcConfig::default()
                },
                map,
                &lag_model(n, 3),
                RealTimeInverter::default()
            )
            .is_ok(),
            "n = {n}"
        );
    }
}
