//! Task-space feedback, eq. (12)-(15) of Kumar & Barth:
//! `P_FB = Mᵀ(MMᵀ + αI)⁻¹ (K_P e + K_I E)`, `E_{k+1} = E_k + dt·e_k`.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `M` | pressure-to-tip sensitivity "Δr = M ΔP" (two formulations, [`FeedbackMap`]) | mm/kPa |
//! | `M⁺` | regularised pseudo-inverse `Mᵀ(MMᵀ + αI)⁻¹`, α = 1e-4 | kPa/mm |
//! | `e` | tracking error `p_ref − p` | mm |
//! | `E` | integral of the error | mm·s |
//! | `K_P`, `K_I` | 3 × 3 gains (paper: diag(2), diag(5)) | 1, 1/s |
//!
//! The two formulations of M (docs/conventions.md, derivation in docs/feedback.md):
//! - [`FeedbackMap::Paper`]: the text taken literally, `M = C S_z B S_u⁻¹` of the residual
//!   model: the one-step sensitivity of the residual to the command.
//! - [`FeedbackMap::Jacobian`] (default): the sensitivity of the *tip* to a sustained change
//!   of the command, which is what "Δr = M ΔP" must mean for the loop to converge: at the
//!   feedforward pressure the tip moves by `∂f/∂P · ΔP` once the residual transient has
//!   decayed, so `M = ∂f/∂P (P_FF)`, the static map's analytic Jacobian.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The default proportional gain (see [`Gains::default_jacobian`]).
pub const DEFAULT_KP: f64 = 2.0;
/// The default integral gain, 1/s (see [`Gains::default_jacobian`]).
pub const DEFAULT_KI: f64 = 10.0;

/// Tikhonov parameter α of the pseudo-inverse (paper: 1e-4).
pub const ALPHA: f64 = 1e-4;

/// Which M the feedback inverts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FeedbackMap {
    /// The static map's Jacobian at the feedforward pressure (default).
    #[default]
    Jacobian,
    /// The literal `M = C S_z B S_u⁻¹`.
    Paper,
}

/// Task-space PI gains, 3 × 3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Proportional gain K_P, 1.
    pub k_p: Matrix3<f64>,
    /// Integral gain K_I, 1/s.
    pub k_i: Matrix3<f64>,
}

impl Gains {
    /// The paper's gains (Section IV): K_P = diag(2, 2, 2), K_I = diag(5, 5, 5).
    pub fn paper() -> Self {
        Self::diagonal(2.0, 5.0)
    }

    /// softctl's default for the default (Jacobian) feedback map: K_P = diag(2),
    /// K_I = diag(10), the diagonal gains of least predicted ρ(A_aug) on the default
    /// simulated unit (0.899, against 0.960 for the paper's), chosen with
    /// `softctl stability --grid` (docs/stability.md). The paper reports the same pair as
    /// its representative stable magnitudes (Fig. 11a).
    pub fn default_jacobian() -> Self {
        Self::diagonal(DEFAULT_KP, DEFAULT_KI)
    }

    /// Diagonal gains `k_p I`, `k_i I`.
    ///
    /// ```
    /// let g = softctl_core::control::feedback::Gains::diagonal(2.0, 5.0);
    /// assert_eq!(g, softctl_core::control::feedback::Gains::paper());
    /// ```
    pub fn diagonal(k_p: f64, k_i: f64) -> Self {
        Self {
            k_p: Matrix3::identity() * k_p,
            k_i: Matrix3::identity() * k_i,
        }
    }
}

/// `M⁺ = Mᵀ(MMᵀ + αI)⁻¹` for an R × C map M (task space × chambers, 3 × n; or the
/// reverse). `MMᵀ + αI` is symmetric positive definite for α > 0, so the Cholesky
/// factorisation always exists; for α = 0 and a singular M the result is zero rather than
/// infinite.
///
/// A row of M that is exactly zero — the z row of a planar tip (m = 2, z ≡ 0,
/// docs/conventions.md "Outputs") — gets 1 instead of α on its diagonal: it adds nothing to
/// M⁺ either way (its column of M⁺ is `Mᵀ e_i / (·) = 0`), and with α = 0 the planar map is
/// inverted exactly instead of being declared singular.
pub fn regularized_pinv<const R: usize, const C: usize>(
    m: &SMatrix<f64, R, C>,
    alpha: f64,
) -> SMatrix<f64, C, R> {
    let mut g = m * m.transpose();
    for i in 0..R {
        let unused = (0..C).all(|j| m[(i, j)] == 0.0);
        g[(i, i)] += if unused { 1.0 } else { alpha };
    }
    match g.cholesky() {
        Some(c) => m.transpose() * c.inverse(),
        None => SMatrix::zeros(),
    }
}

/// The task-space PI of eq. (14), with its integral state.
///
/// Anti-windup (conditional integration): the integral is not updated in a step where the
/// command is saturated and the update would push a saturated chamber further past its
/// bound; otherwise `E_{k+1} = E_k + dt·e_k`. With `anti_windup = false` it is the paper's
/// plain PI (for the ablation).
#[derive(Debug, Clone, PartialEq)]
pub struct TaskSpacePi {
    /// Gains.
    pub gains: Gains,
    /// Conditional integration on saturation.
    pub anti_windup: bool,
    /// The integral E, mm·s.
    pub integral: Vector3<f64>,
}

impl TaskSpacePi {
    /// A PI with zero integral.
    pub fn new(gains: Gains, anti_windup: bool) -> Self {
        Self {
            gains,
            anti_windup,
            integral: Vector3::zeros(),
        }
    }

    /// Clears the integral.
    pub fn reset(&mut self) {
        self.integral = Vector3::zeros();
    }

    /// The desired correction `K_P e + K_I E` for the current integral, mm.
    pub fn correction(&self, e: &Vector3<f64>) -> Vector3<f64> {
        self.gains.k_p * e + self.gains.k_i * self.integral
    }

    /// Advances the integral by `dt·e`, or with anti-windup by the part of it that does not
    /// push a saturated chamber further past its bound. `unsaturated` is the command before
    /// saturation and `m_pinv` the map that turns the correction into pressure, so the
    /// pressure change the update would cause, `dP = M⁺ K_I e dt`, can be checked against
    /// `[0, p_max]`. If some saturated chamber would be pushed further, those entries of
    /// `dP` are zeroed and the integral moves by the least-squares preimage of the rest,
    /// `(M⁺ K_I)⁺ dP`: integration stops for the saturated chamber only, so one chamber at
    /// 0 kPa cannot freeze the correction of the others. Returns whether the update was
    /// the full `dt·e`.
    pub fn integrate<const N: usize>(
        &mut self,
        e: &Vector3<f64>,
        dt: f64,
        unsaturated: &SVector<f64, N>,
        m_pinv: &SMatrix<f64, N, 3>,
        p_max: f64,
    ) -> bool {
        let de = e * dt;
        if self.anti_windup {
            let gain = m_pinv * self.gains.k_i;
            let mut dp = gain * de;
            let mut clipped = false;
            for i in 0..N {
                if (unsaturated[i] >= p_max && dp[i] > 0.0)
                    || (unsaturated[i] <= 0.0 && dp[i] < 0.0)
                {
                    dp[i] = 0.0;
                    clipped = true;
                }
            }
            if clipped {
                self.integral +=
                    regularized_pinv(&gain, 1e-12 * gain.norm_squared().max(1e-300)) * dp;
                return false;
            }
        }
        self.integral += de;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn pinv_is_the_inverse_for_a_well_conditioned_m_and_tikhonov_otherwise() {
        let m = Matrix3::new(0.5, 0.1, -0.2, -0.3, 0.4, 0.1, 0.05, 0.07, 0.08);
        let p = regularized_pinv(&m, 0.0);
        assert_relative_eq!(p * m, Matrix3::identity(), epsilon = 1e-10);
        // with α the SVD form: σ / (σ² + α) on each singular value
        let svd = m.svd(true, true);
        let alpha = 1e-2;
        let s = Matrix3::from_diagonal(&svd.singular_values.map(|s| s / (s * s + alpha)));
        let expect = svd.v_t.unwrap().transpose() * s * svd.u.unwrap().transpose();
        assert_relative_eq!(regularized_pinv(&m, alpha), expect, epsilon = 1e-10);
        assert_eq!(regularized_pinv(&Matrix3::zeros(), 0.0), Matrix3::zeros());
    }

    #[test]
    fn integral_follows_dt_e_and_stops_when_pushing_into_saturation() {
        let mut pi = TaskSpacePi::new(Gains::paper(), true);
        let e = Vector3::new(1.0, -2.0, 0.5);
        let m_pinv = Matrix3::identity();
        assert!(pi.integrate(&e, 0.02, &Vector3::repeat(100.0), &m_pinv, 241.0));
        assert_relative_eq!(pi.integral, e * 0.02, epsilon = 1e-15);
        // chamber 1 above the limit and the error pushes it higher: chamber 1's part of the
        // update is dropped, the others integrate (M⁺ K_I is diagonal here)
        assert!(!pi.integrate(&e, 0.02, &Vector3::new(250.0, 100.0, 100.0), &m_pinv, 241.0));
        assert_relative_eq!(
            pi.integral,
            e * 0.02 + Vector3::new(0.0, e.y, e.z) * 0.02,
            epsilon = 1e-12
        );
        // saturated but the error pulls back inside: integrate
        let back = Vector3::new(-1.0, 0.0, 0.0);
        assert!(pi.integrate(
            &back,
            0.02,
            &Vector3::new(250.0, 100.0, 100.0),
            &m_pinv,
            241.0
        ));
        // plain PI integrates regardless
        let mut plain = TaskSpacePi::new(Gains::paper(), false);
        assert!(plain.integrate(&e, 0.02, &Vector3::new(250.0, 100.0, 100.0), &m_pinv, 241.0));
        assert_relative_eq!(
            pi.correction(&Vector3::zeros()),
            Gains::paper().k_i * pi.integral
        );
    }
}
