//! Local closed-loop stability from the learned model (Section IV-C and the appendix of
//! Kumar & Barth): the augmented matrix A_aug of the residual dynamics closed by the
//! task-space PI, and its spectral radius ρ(A_aug) < 1 for local stability.
//!
//! `paper` formulation (DESIGN.md "Stability"), state (z̃, E):
//!
//! ```text
//! A_aug = [ A − B S_u⁻¹ K̃_P C S_z    B S_u⁻¹ K̃_I ]      K̃ = M⁺ K,  M = C S_z B S_u⁻¹
//!         [ −dt · C S_z               I           ]
//! ```
//!
//! from z̃_{k+1} = A z̃_k + B ũ_k, ũ_k = S_u⁻¹ P_FB,k, P_FB,k = K̃_P e_k + K̃_I E_k,
//! e_k = −C S_z z̃_k (the feedforward cancels the static part, the error is the residual)
//! and E_{k+1} = E_k + dt·e_k.
//!
//! | symbol | meaning | shape |
//! |---|---|---|
//! | `A, B` | residual model, normalised | n_z × n_z, n_z × 3 |
//! | `S_z, S_u` | normalisation scales (diagonal) | n_z, 3 |
//! | `C` | `[I₃ 0]` | 3 × n_z |
//! | `K_P, K_I` | task-space gains (full 3 × 3) | 3 × 3 |
//!
//! The default (Jacobian) formulation gets its own A_aug in issue 5.

use nalgebra::{DMatrix, Matrix3};

use crate::feedback::{Gains, regularized_pinv};
use crate::linalg::{EigenError, spectral_radius};
use crate::residual::ResidualModel;

/// The `paper` formulation's A_aug for gains `gains`, sample period `dt` (s) and the
/// Tikhonov α of M⁺; size n_z + 3.
pub fn augmented_matrix_paper(
    model: &ResidualModel,
    gains: &Gains,
    dt: f64,
    alpha: f64,
) -> DMatrix<f64> {
    let nz = model.n_z();
    let m_pinv = regularized_pinv(&model.feedback_map_paper(), alpha);
    let kp = m_pinv * gains.k_p;
    let ki = m_pinv * gains.k_i;
    // B S_u⁻¹ (n_z × 3) and C S_z (3 × n_z)
    let b_su = DMatrix::from_fn(nz, 3, |i, j| model.b[(i, j)] / model.s_u[j]);
    let c_sz = DMatrix::from_fn(3, nz, |i, j| if i == j { model.s_z[j] } else { 0.0 });
    let to_d = |m: &Matrix3<f64>| DMatrix::from_fn(3, 3, |i, j| m[(i, j)]);
    let mut a = DMatrix::zeros(nz + 3, nz + 3);
    let top_left = &model.a - &b_su * to_d(&kp) * &c_sz;
    a.view_mut((0, 0), (nz, nz)).copy_from(&top_left);
    a.view_mut((0, nz), (nz, 3)).copy_from(&(&b_su * to_d(&ki)));
    a.view_mut((nz, 0), (3, nz)).copy_from(&(-dt * &c_sz));
    a.view_mut((nz, nz), (3, 3))
        .copy_from(&DMatrix::identity(3, 3));
    a
}

/// ρ(A_aug) of the `paper` formulation.
pub fn spectral_radius_paper(
    model: &ResidualModel,
    gains: &Gains,
    dt: f64,
    alpha: f64,
) -> Result<f64, EigenError> {
    spectral_radius(&augmented_matrix_paper(model, gains, dt, alpha))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DVector, Vector3};

    fn model(nz_hist: usize) -> ResidualModel {
        let nz = 3 * (nz_hist + 1);
        ResidualModel {
            history: nz_hist,
            a: DMatrix::from_fn(nz, nz, |i, j| {
                if i == j {
                    0.9
                } else if j + 3 == i {
                    0.05
                } else {
                    0.0
                }
            }),
            b: DMatrix::from_fn(nz, 3, |i, j| if i == j { 0.1 } else { 0.0 }),
            mu_z: DVector::zeros(nz),
            mu_z_next: DVector::zeros(nz),
            s_z: DVector::from_element(nz, 2.0),
            mu_u: Vector3::zeros(),
            s_u: Vector3::repeat(4.0),
            lambda: 1e-4,
            n_snapshots: 0,
        }
    }

    #[test]
    fn zero_gains_leave_the_open_loop_and_the_integrator() {
        let m = model(1);
        let a = augmented_matrix_paper(&m, &Gains::diagonal(0.0, 0.0), 0.02, 1e-4);
        // block-triangular: eigenvalues of A (0.9) and the integrator's 1
        let rho = spectral_radius(&a).unwrap();
        assert!((rho - 1.0).abs() < 1e-9, "{rho}");
    }

    #[test]
    fn scalar_loop_matches_the_closed_form() {
        // history 0, decoupled channels: each is z' = a z + b u/su, u = k̃p e + k̃i E,
        // e = −s z, with M = s b / su so k̃ = k su/(s b) (α → 0): the 2×2 block is
        // [[a − kp, ki/s], [−dt s, 1]] in (z, E); compare its eigenvalues
        let m = model(0);
        let (kp, ki, dt) = (0.25, 2.0, 0.02); // (0.3, 2) would make a defective double root
        let a = augmented_matrix_paper(&m, &Gains::diagonal(kp, ki), dt, 0.0);
        let s = 2.0;
        let blk = nalgebra::Matrix2::new(0.9 - kp, ki / s, -dt * s, 1.0);
        let tr = blk.trace();
        let det = blk.determinant();
        let disc = tr * tr - 4.0 * det;
        let rho_closed = if disc >= 0.0 {
            ((tr.abs() + disc.sqrt()) / 2.0).abs()
        } else {
            det.sqrt()
        };
        let rho = spectral_radius(&a).unwrap();
        assert!((rho - rho_closed).abs() < 1e-9, "{rho} vs {rho_closed}");
    }
}
