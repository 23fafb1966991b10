//! The MPC's first command equals the minimiser of its cost computed independently, on
//! plants where the linearisation is exact (a linear static map `f(P) = p0 + G P`):
//!
//! - a first-order plant `p_{k+1} = p_k + α (f(P_k) − p_k)` (residual model
//!   `r_{k+1} = (1 − α) r_k`, t_r = 0) with no input weights: the cost can be driven to zero,
//!   and the first command is the deadbeat `P = G⁻¹((p_ref − (1 − α) p_k)/α − p0)`;
//! - a t_r = 1 residual model with non-trivial normalisation and input matrix, input weights,
//!   a second period with a measured disturbance: the predictions are simulated with
//!   `ResidualModel::step` (the causal reading: the history restarts from each command) and
//!   the cost minimised as a dense linear least-squares problem with nalgebra, not with the
//!   MPC's condensed matrices.
//!
//! Both are compared to 1e-6 kPa; the bounds and rates stay inactive (checked).

use approx::assert_relative_eq;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use softctl_core::control::controller::{FeedforwardSolver, TrackingController};
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::identify::residual::ResidualModel;
use softctl_core::identify::static_map::{Basis, StaticMap};

const P_MAX: f64 = 241.0;

fn linear_map() -> (StaticMap, Matrix3<f64>, Vector3<f64>) {
    let g = Matrix3::new(0.5, -0.2, 0.1, 0.1, 0.4, -0.3, 0.05, 0.06, 0.07);
    let p0 = Vector3::new(1.0, -2.0, 200.0);
    // W rows: constant, u1, u2, u3 with u = P/241, so the coefficient of u_j is 241·G[:, j]
    let w = DMatrix::from_fn(
        4,
        3,
        |r, c| if r == 0 { p0[c] } else { P_MAX * g[(c, r - 1)] },
    );
    (
        StaticMap {
            basis: Basis::new(softctl_core::chambers::Channels::THREE, 1),
            w,
            p_max: P_MAX,
        },
        g,
        p0,
    )
}

/// The exact inverse of the linear map (no regularisation), clamped to the cube.
struct Exact(Matrix3<f64>, Vector3<f64>);
impl FeedforwardSolver for Exact {
    fn solve(&mut self, _: &StaticMap, r: &Vector3<f64>) -> softctl_core::Pressures {
        (self.0.try_inverse().unwrap() * (r - self.1))
            .map(|v| v.clamp(0.0, P_MAX))
            .into()
    }
}

fn unconstrained(horizon: usize, lambda_dp: f64, lambda_ff: f64, observer_gain: f64) -> MpcConfig {
    MpcConfig {
        horizon,
        lambda_dp,
        lambda_ff,
        observer_gain,
        rate_limit: 1e5, // 2000 kPa per period: never active
        ..MpcConfig::default()
    }
}

fn interior(p: &Vector3<f64>) -> bool {
    p.iter().all(|v| *v > 1.0 && *v < P_MAX - 1.0)
}

#[test]
fn first_order_plant_without_input_weights_gets_the_deadbeat_command() {
    let (map, g, p0) = linear_map();
    let alpha = 0.3;
    let model = ResidualModel {
        history: 0,
        a: DMatrix::identity(3, 3) * (1.0 - alpha),
        b: DMatrix::zeros(3, 3),
        mu_z: DVector::zeros(3),
        mu_z_next: DVector::zeros(3),
        s_z: DVector::repeat(3, 1.0),
        mu_u: nalgebra::DVector::zeros(3),
        s_u: nalgebra::DVector::repeat(3, 1.0),
        lambda: 0.0,
        n_snapshots: 0,
    };
    for horizon in [1, 5, 15] {
        let mut mpc = Mpc::new(
            unconstrained(horizon, 0.0, 0.0, 1.0),
            map.clone(),
            &model,
            Exact(g, p0),
        )
        .unwrap();
        let p_k = p0 + g * Vector3::new(100.0, 110.0, 120.0);
        let target = p0 + g * Vector3::new(104.0, 108.0, 121.0);
        let out = mpc.step(&target, &|_| target, Some(&p_k), 0.02);
        let deadbeat = g.try_inverse().unwrap() * ((target - (1.0 - alpha) * p_k) / alpha - p0);
        assert!(interior(&deadbeat), "{deadbeat}");
        assert!(mpc.stats.last_solved);
        assert_relative_eq!(
            out.command.pressures().fixed::<3>(),
            deadbeat,
            epsilon = 1e-6
        );
        // and it does reach the target in one period on that plant
        let p_next = p_k + alpha * (map.predict(&out.command.pressures().fixed::<3>()) - p_k);
        assert_relative_eq!(p_next, target, epsilon = 1e-6);
    }
}

/// A t_r = 1 residual model with normalisation, an input matrix and an intercept.
fn second_order_model() -> ResidualModel {
    let a = DMatrix::from_fn(6, 6, |i, j| {
        let base = if i == j { 0.55 } else { 0.0 };
        let lag = if j == i + 3 && i < 3 { 0.2 } else { 0.0 };
        let shift = if i >= 3 && j == i - 3 { 1.0 } else { 0.0 };
        base + lag + shift + 0.03 * ((i * 7 + j * 3) as f64).sin()
    });
    let b = DMatrix::from_fn(6, 3, |i, j| 0.05 * ((i + 2 * j) as f64).cos());
    ResidualModel {
        history: 1,
        a,
        b,
        mu_z: DVector::from_fn(6, |i, _| 0.3 * i as f64 - 0.5),
        mu_z_next: DVector::from_fn(6, |i, _| 0.28 * i as f64 - 0.45),
        s_z: DVector::from_fn(6, |i, _| 2.0 + 0.5 * i as f64),
        mu_u: nalgebra::DVector::from_vec(vec![110.0, 120.0, 100.0]),
        s_u: nalgebra::DVector::from_vec(vec![60.0, 70.0, 65.0]),
        lambda: 0.0,
        n_snapshots: 0,
    }
}

/// The predicted measurements p̂_{k+1..k+N} for the command sequence `cmds`, from the
/// measurement `y`, the past residual `r_prev` and the disturbance `d`, by the model's own
/// `step` with the history restarted from each command (causal reading).
fn simulate(
    model: &ResidualModel,
    map: &StaticMap,
    y: &Vector3<f64>,
    r_prev: &Vector3<f64>,
    d: &Vector3<f64>,
    cmds: &[Vector3<f64>],
) -> Vec<Vector3<f64>> {
    let mut p = *y;
    let mut prev = *r_prev;
    let mut out = Vec::new();
    for u in cmds {
        let r = p - map.predict(u);
        let z = DVector::from_iterator(6, r.iter().chain(prev.iter()).copied());
        let next = model.step(&z, u);
        p = map.predict(u) + Vector3::new(next[0], next[1], next[2]) + d;
        prev = r;
        out.push(p);
    }
    out
}

/// The minimiser of the MPC cost as a dense linear least-squares problem (the residual is
/// affine in the commands, so its Jacobian from central differences is exact up to rounding).
#[allow(clippy::too_many_arguments)]
fn minimiser(
    model: &ResidualModel,
    map: &StaticMap,
    y: &Vector3<f64>,
    r_prev: &Vector3<f64>,
    d: &Vector3<f64>,
    refs: &[Vector3<f64>],
    ff: &[Vector3<f64>],
    last: &Vector3<f64>,
    config: &MpcConfig,
) -> Vec<Vector3<f64>> {
    let n = refs.len();
    let (w_d, w_f) = (
        (config.lambda_dp).sqrt() / P_MAX,
        (config.lambda_ff).sqrt() / P_MAX,
    );
    let residual = |x: &DVector<f64>| -> DVector<f64> {
        let cmds: Vec<Vector3<f64>> = (0..n)
            .map(|j| Vector3::new(x[3 * j], x[3 * j + 1], x[3 * j + 2]))
            .collect();
        let pred = simulate(model, map, y, r_prev, d, &cmds);
        let mut v = Vec::new();
        for j in 0..n {
            v.extend((pred[j] - refs[j]).iter());
        }
        for j in 0..n {
            let before = if j == 0 { *last } else { cmds[j - 1] };
            v.extend(((cmds[j] - before) * w_d).iter());
        }
        for j in 0..n {
            v.extend(((cmds[j] - ff[j]) * w_f).iter());
        }
        DVector::from_vec(v)
    };
    let x0 = DVector::from_iterator(3 * n, ff.iter().flat_map(|p| p.iter().copied()));
    let r0 = residual(&x0);
    let mut jac = DMatrix::zeros(r0.len(), 3 * n);
    for c in 0..3 * n {
        let mut plus = x0.clone();
        let mut minus = x0.clone();
        plus[c] += 1.0;
        minus[c] -= 1.0;
        jac.set_column(c, &((residual(&plus) - residual(&minus)) / 2.0));
    }
    // min ‖r0 + J δ‖²: δ = −(JᵀJ)⁻¹ Jᵀ r0
    let delta = (jac.transpose() * &jac)
        .cholesky()
        .unwrap()
        .solve(&(-(jac.transpose() * r0)));
    (0..n)
        .map(|j| ff[j] + Vector3::new(delta[3 * j], delta[3 * j + 1], delta[3 * j + 2]))
        .collect()
}

#[test]
fn weighted_problem_with_history_and_disturbance_matches_dense_least_squares() {
    let (map, g, p0) = linear_map();
    let model = second_order_model();
    let g_inv = g.try_inverse().unwrap();
    for (horizon, lambda_dp, lambda_ff, gain) in [
        (4, 2e3, 50.0, 1.0),
        (12, 3e4, 0.1, 0.3),
        (20, 1e4, 1e3, 0.1),
    ] {
        let config = unconstrained(horizon, lambda_dp, lambda_ff, gain);
        let mut mpc = Mpc::new(config, map.clone(), &model, Exact(g, p0)).unwrap();
        let centre = p0 + g * Vector3::new(110.0, 120.0, 115.0);
        let traj = |k: usize| {
            let s = k as f64 * 0.1;
            centre + Vector3::new(3.0 * s.sin(), 2.0 * s.cos() - 2.0, 0.5 * s)
        };
        // period 0: the history starts at rest under the last command (0 kPa)
        let y0 = centre + Vector3::new(0.4, -0.3, 0.2);
        let out0 = mpc.step(&traj(0), &|j| traj(j), Some(&y0), 0.02);
        let r0 = y0 - map.predict(&Vector3::zeros());
        // the same first command from the dense problem
        let ff0: Vec<Vector3<f64>> = (1..=horizon).map(|j| g_inv * (traj(j) - p0)).collect();
        let refs0: Vec<Vector3<f64>> = (1..=horizon).map(traj).collect();
        let expect0 = minimiser(
            &model,
            &map,
            &y0,
            &r0,
            &Vector3::zeros(),
            &refs0,
            &ff0,
            &Vector3::zeros(),
            &config,
        );
        assert!(mpc.stats.last_solved);
        assert_relative_eq!(
            out0.command.pressures().fixed::<3>(),
            expect0[0],
            epsilon = 1e-6
        );
        assert_relative_eq!(out0.p_ff.fixed::<3>(), ff0[0], epsilon = 1e-12);
        // not a trivial answer: the optimum departs from the feedforward
        assert!((out0.command.pressures().fixed::<3>() - ff0[0]).amax() > 0.1);
        // the prediction of the next measurement is the simulation's
        let sent0 = out0.command.pressures().fixed::<3>();
        let pred1 = simulate(&model, &map, &y0, &r0, &Vector3::zeros(), &[sent0])[0];
        assert_relative_eq!(mpc.prediction().unwrap(), pred1, epsilon = 1e-9);
        // period 1: the measurement departs from it; d̂ = L (y − p̂)
        let y1 = pred1 + Vector3::new(0.8, -0.5, 0.3);
        let out1 = mpc.step(&traj(1), &|j| traj(1 + j), Some(&y1), 0.02);
        let d = gain * (y1 - pred1);
        assert_relative_eq!(mpc.disturbance, d, epsilon = 1e-9);
        let r_prev = y0 - map.predict(&sent0);
        let ff1: Vec<Vector3<f64>> = (2..=horizon + 1).map(|j| g_inv * (traj(j) - p0)).collect();
        let refs1: Vec<Vector3<f64>> = (2..=horizon + 1).map(traj).collect();
        let expect1 = minimiser(
            &model, &map, &y1, &r_prev, &d, &refs1, &ff1, &sent0, &config,
        );
        for p in expect0.iter().chain(&expect1) {
            assert!(interior(p), "a bound would be active: {p}");
        }
        for w in std::iter::once(&sent0)
            .chain(&expect1)
            .collect::<Vec<_>>()
            .windows(2)
        {
            assert!((w[1] - w[0]).amax() < 1e5 * 0.02, "a rate would be active");
        }
        assert!(mpc.stats.last_solved);
        assert!((out1.command.pressures().fixed::<3>() - ff1[0]).amax() > 0.1);
        assert_relative_eq!(
            out1.command.pressures().fixed::<3>(),
            expect1[0],
            epsilon = 1e-6
        );
        assert_relative_eq!(
            out1.p_fb.fixed::<3>(),
            out1.command.pressures().fixed::<3>() - out1.p_ff.fixed::<3>()
        );
    }
}
