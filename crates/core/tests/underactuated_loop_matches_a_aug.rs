//! Fewer chambers than tip coordinates (n = 2, m = 3): the PI integrates only the error's
//! reachable part `Π e`, `Π = M M⁺`, and the stability analysis carries only the integral's
//! reachable coordinates (`analysis::stability`, docs/feedback.md "Fewer chambers than
//! coordinates"). Checked against the loop itself, as
//! `stability_predicts_the_model_loop.rs` does for three chambers:
//!
//! - the real `Controller` closed around a plant that *is* a learned model (a synthetic
//!   residual model of two inputs on a linear static map, so the loop is linear) decays at
//!   the rate ρ(A_aug) predicts, for a reference off the reachable surface (a constant
//!   unreachable error the whole run);
//! - the integral stays in the range of M: its unreachable component is zero while the
//!   error's is not;
//! - the analysis without the reduction would have an eigenvalue at exactly 1 (the
//!   unreachable integral), which no gain moves; the reduced one is below 1.

use nalgebra::{DMatrix, DVector, Vector3};
use softctl_core::analysis::stability::{augmented_matrix_jacobian, spectral_radius_jacobian};
use softctl_core::chambers::{Channels, Pressures};
use softctl_core::control::controller::{Controller, ControllerConfig, FeedforwardSolver};
use softctl_core::control::feedback::Gains;
use softctl_core::identify::residual::ResidualModel;
use softctl_core::identify::static_map::{Basis, StaticMap};

const DT: f64 = 0.02;
const P_MAX: f64 = 200.0;

/// A two-input, three-output residual model with history 1 (n_z = 6): the first three rows
/// of A are a stable coupling of the newest and previous residual, the last three the
/// shift; B couples both chambers into every coordinate.
fn model() -> ResidualModel {
    let mut a = DMatrix::zeros(6, 6);
    let top = [
        [0.55, 0.08, -0.05, 0.12, 0.0, 0.03],
        [-0.06, 0.6, 0.04, 0.0, 0.1, -0.02],
        [0.03, -0.04, 0.5, 0.02, 0.01, 0.15],
    ];
    for (i, row) in top.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            a[(i, j)] = *v;
        }
    }
    for i in 3..6 {
        a[(i, i - 3)] = 1.0;
    }
    let mut b = DMatrix::zeros(6, 2);
    let b_top = [[0.04, -0.03], [0.02, 0.05], [-0.03, 0.01]];
    for (i, row) in b_top.iter().enumerate() {
        b[(i, 0)] = row[0];
        b[(i, 1)] = row[1];
    }
    ResidualModel {
        history: 1,
        a,
        b,
        mu_z: DVector::zeros(6),
        mu_z_next: DVector::zeros(6),
        s_z: DVector::from_element(6, 2.0),
        mu_u: DVector::from_element(2, 80.0),
        s_u: DVector::from_element(2, 50.0),
        lambda: 1e-4,
        n_snapshots: 0,
    }
}

/// A linear static map of two chambers: `f(P) = f0 + J P` (the degree-1 basis of P/p_max).
fn linear_map() -> (StaticMap, DMatrix<f64>) {
    let f0 = [5.0, -3.0, 190.0];
    let j = DMatrix::from_row_slice(3, 2, &[0.45, -0.4, 0.1, 0.15, -0.2, -0.25]);
    let w = DMatrix::from_fn(3, 3, |row, col| {
        if row == 0 {
            f0[col]
        } else {
            P_MAX * j[(col, row - 1)]
        }
    });
    (
        StaticMap {
            basis: Basis::new(Channels::new(2).unwrap(), 1),
            w,
            p_max: P_MAX,
        },
        j,
    )
}

/// The least-squares inverse of the linear map (the reference's reachable part).
struct LeastSquares(DMatrix<f64>);
impl FeedforwardSolver for LeastSquares {
    fn solve(&mut self, map: &StaticMap, r: &Vector3<f64>) -> Pressures {
        let f0 = map.predict(&Pressures::zeros(Channels::new(2).unwrap()));
        let rhs = DVector::from_fn(3, |i, _| r[i] - f0[i]);
        let p = self.0.clone().pseudo_inverse(1e-12).unwrap() * rhs;
        Pressures::from_slice(&[p[0].clamp(0.0, P_MAX), p[1].clamp(0.0, P_MAX)]).unwrap()
    }
}

/// Runs the controller around the model as a plant (`y_{k+1} = f(P_k) + C ẑ_{k+1}`,
/// history updated with `y_{k+1} − f(P_{k+1})`), returns the measured tips and integrals.
fn run(
    gains: Gains,
    reference: Vector3<f64>,
    steps: usize,
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let model = model();
    let (map, j) = linear_map();
    let mut c = Controller::new(
        ControllerConfig::default().with_gains(gains),
        map.clone(),
        DMatrix::zeros(3, 2),
        LeastSquares(j),
    )
    .unwrap();
    // start away from the equilibrium: a residual history that must settle
    let mut z = DVector::from_row_slice(&[1.5, -1.0, 0.8, 0.5, 0.2, -0.4]);
    let p0 = Pressures::from_slice(&[90.0, 70.0]).unwrap();
    let mut y = map.predict(&p0) + Vector3::new(z[0], z[1], z[2]);
    let (mut ys, mut integrals) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        let out = c.control(&reference, Some(&y), DT);
        assert!(!out.saturated, "the check needs a loop that stays linear");
        let p = out.command.pressures();
        let r = y - map.predict(&p);
        z.rows_mut(0, 3).copy_from(&r);
        let next = model.step(&z, &p);
        y = map.predict(&p) + Vector3::new(next[0], next[1], next[2]);
        for i in (3..6).rev() {
            z[i] = z[i - 3];
        }
        ys.push(y);
        integrals.push(c.integral());
    }
    (ys, integrals)
}

/// The left null direction of J: what no pressure reaches.
fn unreachable() -> Vector3<f64> {
    let (_, j) = linear_map();
    let c0 = Vector3::new(j[(0, 0)], j[(1, 0)], j[(2, 0)]);
    let c1 = Vector3::new(j[(0, 1)], j[(1, 1)], j[(2, 1)]);
    c0.cross(&c1).normalize()
}

#[test]
fn the_reduced_a_aug_predicts_the_decay_of_the_underactuated_loop() {
    let (map, j) = linear_map();
    let model = model();
    let reachable = map.predict(&Pressures::from_slice(&[100.0, 80.0]).unwrap());
    // 4 mm off the reachable surface: an error the loop can never remove
    let reference = reachable + 4.0 * unreachable();
    for (kp, ki) in [(0.5, 2.0), (1.0, 5.0), (0.3, 8.0), (0.1, 1.0)] {
        let gains = Gains::diagonal(kp, ki);
        let rho = spectral_radius_jacobian(&model, &j, &j, &gains, DT, 1e-4).unwrap();
        assert!(rho < 1.0, "K_P {kp} K_I {ki}: ρ {rho}");
        // long enough to see the rate, short enough that the differences stay far above
        // the rounding floor (ρ^steps ≈ 1e-7)
        let steps = ((1e-7f64.ln() / rho.ln()) as usize).clamp(60, 400);
        let (ys, integrals) = run(gains, reference, steps);
        let d = |k: usize| (ys[k + 1] - ys[k]).norm();
        let n = steps / 8;
        let mean_log = |k: usize| (k..k + n).map(|i| d(i).ln()).sum::<f64>() / n as f64;
        let (k1, k2) = (steps / 10, steps - n - 2);
        let rate = ((mean_log(k2) - mean_log(k1)) / (k2 - k1) as f64).exp();
        assert!(
            (rate - rho).abs() < 0.01,
            "K_P {kp} K_I {ki}: predicted ρ {rho:.4}, observed rate {rate:.4}"
        );
        // the error keeps its unreachable 4 mm; the integral has none of it
        let last = ys[steps - 1];
        let err_off = (reference - last).dot(&unreachable());
        assert!(err_off.abs() > 1.0, "unreachable error {err_off}");
        let int_off = integrals[steps - 1].dot(&unreachable());
        assert!(
            int_off.abs() < 1e-6 * integrals[steps - 1].norm().max(1e-3),
            "the integral wound up along the unreachable direction: {int_off}"
        );
    }
}

#[test]
fn the_reduced_a_aug_is_the_full_integral_loop_less_its_unreachable_mode() {
    // the loop with the full three-coordinate integral, built here from the equations of
    // docs/stability.md with the integral moving by Π δp: state (δz_k, δP_k, δE_{k+1}),
    //   δp_{k+1} = C A_p δz + (J + C B_p) δP,
    //   δP_{k+1} = M⁺ (−K_P δp_{k+1} + K_I δE_{k+1}),  δE_{k+2} = δE_{k+1} − dt Π δp_{k+1},
    //   δz_{k+1} = [δp_{k+1} − J δP_{k+1}; δz_k shifted]
    // Its eigenvalues must be the reduced matrix's and one more at exactly 1 (the
    // unreachable integral, constant and without effect for diagonal K_I).
    let (_, j) = linear_map();
    let model = model();
    let (kp, ki) = (1.0, 5.0);
    let m_pinv = j.clone().pseudo_inverse(0.0).unwrap();
    // with α = 1e-4 the controller's M⁺ is Mᵀ(MMᵀ + αI)⁻¹; use the same
    let g = &j * j.transpose() + DMatrix::identity(3, 3) * 1e-4;
    let m_pinv_alpha = j.transpose() * g.clone().try_inverse().unwrap();
    assert!((&m_pinv_alpha - &m_pinv).norm() < 1e-2 * m_pinv.norm());
    let pi = &j * &m_pinv_alpha;
    let (nz, nu, m) = (6, 2, 3);
    let n = nz + nu + m;
    let mut y = DMatrix::zeros(m, n);
    for i in 0..m {
        for c in 0..nz {
            y[(i, c)] = model.s_z[i] * model.a[(i, c)] / model.s_z[c];
        }
        for c in 0..nu {
            y[(i, nz + c)] = j[(i, c)] + model.s_z[i] * model.b[(i, c)] / model.s_u[c];
        }
    }
    let mut e_sel = DMatrix::zeros(m, n);
    for i in 0..m {
        e_sel[(i, nz + nu + i)] = 1.0;
    }
    let u = &m_pinv_alpha * (-kp * &y + ki * &e_sel);
    let e = &e_sel - DT * &pi * &y;
    let r = &y - &j * &u;
    let mut full = DMatrix::zeros(n, n);
    full.view_mut((0, 0), (m, n)).copy_from(&r);
    for i in m..nz {
        full[(i, i - m)] = 1.0;
    }
    full.view_mut((nz, 0), (nu, n)).copy_from(&u);
    full.view_mut((nz + nu, 0), (m, n)).copy_from(&e);

    let reduced = augmented_matrix_jacobian(&model, &j, &j, &Gains::diagonal(kp, ki), DT, 1e-4);
    // n_z + n + r with r = rank M = 2
    assert_eq!(reduced.nrows(), nz + nu + 2);
    let moduli = |a: &DMatrix<f64>| {
        let mut v: Vec<f64> = a.complex_eigenvalues().iter().map(|l| l.norm()).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let mut want = moduli(&reduced);
    want.push(1.0);
    want.sort_by(f64::total_cmp);
    let got = moduli(&full);
    for (g, w) in got.iter().zip(&want) {
        assert!(
            (g - w).abs() < 1e-8,
            "full {got:?}\nreduced ∪ {{1}} {want:?}"
        );
    }
    assert!(
        want[want.len() - 2] < 1.0,
        "the reduced loop is stable: {want:?}"
    );
}
