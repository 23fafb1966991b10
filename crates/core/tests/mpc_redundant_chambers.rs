//! With more chambers than tip coordinates (n > m) the MPC pulls the redundant pressures,
//! the departure from the feedforward in the static map's null space, back to the
//! minimum-effort feedforward within its horizon (weight w_N = w_Δ/N², docs/mpc.md
//! "Redundant chambers"); with w_F alone that direction would return on a time scale of
//! λ_ΔP/λ_FF periods, a closed-loop mode at ρ ≈ 1.
//!
//! Checked against the minimiser computed independently: on a linear static map
//! `f(P) = p0 + G P` (G 3 × 4) with a residual model without input matrix, at the reference,
//! a last command `P_FF + v` with `G v = 0` leaves the tracking terms blind to the null
//! direction, so the cost decouples and the null component of the plan solves the scalar
//! problem `min Σ_j w_Δ (x_j − x_{j−1})² + (w_F + w_N) x_j²`, `x_{−1} = |v|`: a tridiagonal
//! system solved here with nalgebra, not with the MPC's condensed matrices.

use approx::assert_relative_eq;
use nalgebra::{DMatrix, DVector, SMatrix, Vector3, Vector4};
use softctl_core::Pressures;
use softctl_core::chambers::Channels;
use softctl_core::control::controller::{FeedforwardSolver, TrackingController};
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::identify::residual::ResidualModel;
use softctl_core::identify::static_map::{Basis, StaticMap};

const P_MAX: f64 = 241.0;

fn g() -> SMatrix<f64, 3, 4> {
    SMatrix::<f64, 3, 4>::new(
        0.5, -0.2, 0.1, -0.3, //
        0.1, 0.4, -0.3, 0.2, //
        0.05, 0.06, 0.07, 0.08,
    )
}

fn p0() -> Vector3<f64> {
    Vector3::new(1.0, -2.0, 200.0)
}

fn linear_map() -> StaticMap {
    let (g, p0) = (g(), p0());
    // W rows: constant, u1..u4 with u = P/241, so the coefficient of u_j is 241·G[:, j]
    let w = DMatrix::from_fn(
        5,
        3,
        |r, c| if r == 0 { p0[c] } else { P_MAX * g[(c, r - 1)] },
    );
    StaticMap {
        basis: Basis::new(Channels::new(4).unwrap(), 1),
        w,
        p_max: P_MAX,
    }
}

/// The minimum-norm inverse `G⁺ (r − p0)` of the linear map.
struct MinNorm;
impl FeedforwardSolver for MinNorm {
    fn solve(&mut self, _: &StaticMap, r: &Vector3<f64>) -> Pressures {
        let g = g();
        let pinv = g.transpose() * (g * g.transpose()).try_inverse().unwrap();
        Pressures::from(pinv * (r - p0()))
    }
}

fn first_order_model(alpha: f64) -> ResidualModel {
    ResidualModel {
        history: 0,
        a: DMatrix::identity(3, 3) * (1.0 - alpha),
        b: DMatrix::zeros(3, 4),
        mu_z: DVector::zeros(3),
        mu_z_next: DVector::zeros(3),
        s_z: DVector::repeat(3, 1.0),
        mu_u: DVector::zeros(4),
        s_u: DVector::repeat(4, 1.0),
        lambda: 0.0,
        n_snapshots: 0,
    }
}

/// The first plan value x_0 of `min Σ_{j<N} w_d (x_j − x_{j−1})² + w x_j²`, x_{−1} = `x`.
fn scalar_first(horizon: usize, w_d: f64, w: f64, x: f64) -> f64 {
    let mut q = DMatrix::<f64>::zeros(horizon, horizon);
    let mut rhs = DVector::<f64>::zeros(horizon);
    for j in 0..horizon {
        q[(j, j)] += w_d + w;
        if j + 1 < horizon {
            q[(j, j)] += w_d;
            q[(j, j + 1)] -= w_d;
            q[(j + 1, j)] -= w_d;
        }
    }
    rhs[0] = w_d * x;
    q.lu().solve(&rhs).unwrap()[0]
}

#[test]
fn redundant_pressures_return_to_the_feedforward_within_the_horizon() {
    let g = g();
    // a null vector of G, 20 kPa long
    let projector = SMatrix::<f64, 4, 4>::identity()
        - g.transpose() * (g * g.transpose()).try_inverse().unwrap() * g;
    let v: Vector4<f64> = (projector * Vector4::x()).normalize() * 20.0;
    assert!((g * v).norm() < 1e-9);
    let p_star = Vector4::new(100.0, 110.0, 120.0, 90.0);
    let target = p0() + g * p_star;
    let p_ff = MinNorm.solve(&linear_map(), &target).fixed::<4>();
    for (horizon, lambda_dp, lambda_ff) in [(15, 3e4, 0.1), (5, 3e4, 0.1), (10, 500.0, 20.0)] {
        let config = MpcConfig {
            horizon,
            lambda_dp,
            lambda_ff,
            observer_gain: 0.1,
            rate_limit: 1e5, // never active
            ..MpcConfig::default()
        };
        let mut mpc = Mpc::new(config, linear_map(), &first_order_model(0.3), MinNorm).unwrap();
        mpc.last_command = Pressures::from(p_ff + v);
        let out = mpc.step(&target, &|_| target, Some(&target), 0.02);
        assert!(mpc.stats.last_solved);
        let delta = out.command.pressures().fixed::<4>() - p_ff;
        // the range part stays at the feedforward (the tip is at the reference) ...
        assert_relative_eq!(g * delta, Vector3::zeros(), epsilon = 1e-6);
        // ... and the null part is the independent scalar minimiser with w_N = w_Δ/N²
        let (w_d, w_f) = (lambda_dp / (P_MAX * P_MAX), lambda_ff / (P_MAX * P_MAX));
        let w_n = w_d / (horizon * horizon) as f64;
        let x0 = scalar_first(horizon, w_d, w_f + w_n, v.norm());
        assert_relative_eq!(delta, v * (x0 / v.norm()), epsilon = 1e-6);
        // it does move: without w_N the plan would keep nearly all of v
        let lazy = scalar_first(horizon, w_d, w_f, v.norm());
        assert!(lazy - x0 > 0.02 * v.norm(), "{lazy} vs {x0}");
    }
}
