//! Local closed-loop stability from the learned model (Section IV-C and the appendix of
//! Kumar & Barth): the augmented matrix A_aug of the residual dynamics closed by the
//! task-space PI, and its spectral radius ρ(A_aug) < 1 for local stability.
//!
//! `paper` formulation (docs/conventions.md, "Stability: A_aug"), state (z̃, E):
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
//! | `A, B` | residual model, normalised | n_z × n_z, n_z × n |
//! | `S_z, S_u` | normalisation scales (diagonal) | n_z, n |
//! | `C` | `[I_m 0]` | m × n_z |
//! | `K_P, K_I` | task-space gains (the m × m block of the 3 × 3 gains) | m × m |
//!
//! n is the chamber count and m the tip's coordinate count (3 and 3 in the paper); a
//! planar tip's loop has only its x and y error and integral. With fewer chambers than
//! coordinates (n < m) the controller integrates only the error's reachable part
//! `Π e = M M⁺ e`, and both formulations carry the integral in the r = rank M coordinates
//! of M's range (`E = U ξ`): the unreachable directions would otherwise be modes at exactly
//! 1 that no gain can move.
//!
//! `jacobian` formulation (the default; derivation in docs/stability.md), state
//! (δz_k, δP_k, δE_{k+1}) about an equilibrium at pressure P*, with J = ∂f/∂P(P*) the
//! static map's Jacobian, `A_p = S_z A S_z⁻¹`, `B_p = S_z B S_u⁻¹` the model in mm and kPa,
//! and `M⁺` the pseudo-inverse of the Jacobian the controller inverts:
//!
//! ```text
//! δp_{k+1}   = J δP_k + C (A_p δz_k + B_p δP_k)          tip: static part + residual
//! δP_{k+1}   = M⁺ (−K_P δp_{k+1} + K_I δE_{k+1})          the controller's command
//! δE_{k+2}   = δE_{k+1} − dt δp_{k+1}                     its integral, e = −δp
//! δz_{k+1}   = [δp_{k+1} − J δP_{k+1}; δz_k shifted]      the residual history (eq. 7)
//! ```
//!
//! The residual model is read as what it learned from the staircase record: within a
//! hold `P_{k+1} = P_k`, so its one-step prediction is the residual of the next
//! measurement against the *current* command, `p_{k+1} − f(P_k)`. That makes the loop
//! causal (the measurement that the next command reacts to does not depend on it).

use nalgebra::{DMatrix, Matrix3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::control::feedback::{FeedbackMap, Gains, regularized_pinv};
use crate::identify::residual::ResidualModel;
use crate::linalg::{EigenError, spectral_radius};
use crate::model::LearnedModel;

/// `M⁺` (n × m) of an m × n map, with Tikhonov α: [`regularized_pinv`] on the map padded
/// to three rows (a planar map's z row is zero, and adds nothing).
pub fn pinv_dyn(m: &DMatrix<f64>, alpha: f64) -> DMatrix<f64> {
    let (rows, n) = m.shape();
    let n = crate::chambers::Channels::new(n).unwrap_or(crate::chambers::Channels::THREE);
    crate::with_channels!(n, N => {
        let padded = nalgebra::SMatrix::<f64, 3, N>::from_fn(|i, j| {
            if i < rows && j < m.ncols() { m[(i, j)] } else { 0.0 }
        });
        let p = regularized_pinv(&padded, alpha);
        DMatrix::from_fn(N, rows, |i, j| p[(i, j)])
    })
}

/// The integral's coordinates when there are fewer chambers than tip coordinates
/// (n < m): the controller integrates only the reachable part `Π e`, `Π = M M⁺`
/// ([`crate::control::controller`]), so the integral stays in the range of M and is
/// written `E = U ξ` with U (m × r) an orthonormal basis of that range (r = rank M). The
/// loop's integral state is then ξ, updated by `Uᵀ Π`: the unreachable directions carry no
/// state at all (they would be modes at exactly 1 that no gain moves). Returns `(U, Uᵀ Π)`,
/// or `None` when n ≥ m (the full integral, E = ξ).
fn integral_basis(m_map: &DMatrix<f64>, alpha: f64) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let (rows, n) = m_map.shape();
    if n >= rows {
        return None;
    }
    let svd = m_map.clone().svd(true, false);
    let u = svd.u?;
    let top = svd.singular_values.iter().copied().fold(0.0f64, f64::max);
    let keep: Vec<usize> = (0..svd.singular_values.len())
        .filter(|&i| svd.singular_values[i] > 1e-9 * top)
        .collect();
    let basis = DMatrix::from_fn(rows, keep.len(), |i, j| u[(i, keep[j])]);
    let projector = m_map * pinv_dyn(m_map, alpha);
    let update = basis.transpose() * projector;
    Some((basis, update))
}

/// The m × m task-space block of the gains.
fn gain_block(k: &Matrix3<f64>, m: usize) -> DMatrix<f64> {
    DMatrix::from_fn(m, m, |i, j| k[(i, j)])
}

/// The `paper` formulation's A_aug for gains `gains`, sample period `dt` (s) and the
/// Tikhonov α of M⁺; size n_z + m.
pub fn augmented_matrix_paper(
    model: &ResidualModel,
    gains: &Gains,
    dt: f64,
    alpha: f64,
) -> DMatrix<f64> {
    let nz = model.n_z();
    let (m, n) = (model.outputs(), model.channels());
    let m_paper = model.feedback_map_paper();
    let m_pinv = pinv_dyn(&m_paper, alpha);
    let kp = &m_pinv * gain_block(&gains.k_p, m);
    let ki = &m_pinv * gain_block(&gains.k_i, m);
    // B S_u⁻¹ (n_z × n) and C S_z (m × n_z)
    let b_su = DMatrix::from_fn(nz, n, |i, j| model.b[(i, j)] / model.s_u[j]);
    let c_sz = DMatrix::from_fn(m, nz, |i, j| if i == j { model.s_z[j] } else { 0.0 });
    let top_left = &model.a - &b_su * &kp * &c_sz;
    match integral_basis(&m_paper, alpha) {
        None => {
            let mut a = DMatrix::zeros(nz + m, nz + m);
            a.view_mut((0, 0), (nz, nz)).copy_from(&top_left);
            a.view_mut((0, nz), (nz, m)).copy_from(&(&b_su * &ki));
            a.view_mut((nz, 0), (m, nz)).copy_from(&(-dt * &c_sz));
            a.view_mut((nz, nz), (m, m))
                .copy_from(&DMatrix::identity(m, m));
            a
        }
        // n < m: E = U ξ, ξ_{k+1} = ξ_k − dt Uᵀ Π C S_z z̃_k
        Some((basis, update)) => {
            let r = basis.ncols();
            let mut a = DMatrix::zeros(nz + r, nz + r);
            a.view_mut((0, 0), (nz, nz)).copy_from(&top_left);
            a.view_mut((0, nz), (nz, r))
                .copy_from(&(&b_su * &ki * &basis));
            a.view_mut((nz, 0), (r, nz))
                .copy_from(&(-dt * &update * &c_sz));
            a.view_mut((nz, nz), (r, r))
                .copy_from(&DMatrix::identity(r, r));
            a
        }
    }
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

/// The default (`jacobian`) formulation's A_aug, size n_z + n + r (r = m, or rank M when
/// there are fewer chambers than coordinates: [`integral_basis`]), for the plant's
/// static-map Jacobian `j` (m × n) at the operating pressure, the Jacobian `mj` the
/// controller inverts (the same `j` with feedforward; the pressure-cube centre's in FB-only
/// mode), gains `gains`, period `dt` (s) and Tikhonov α. State order (δz, δP, δE).
pub fn augmented_matrix_jacobian(
    model: &ResidualModel,
    j: &DMatrix<f64>,
    mj: &DMatrix<f64>,
    gains: &Gains,
    dt: f64,
    alpha: f64,
) -> DMatrix<f64> {
    let nz = model.n_z();
    let (m, nu) = (model.outputs(), model.channels());
    let m_pinv = pinv_dyn(mj, alpha);
    let kp = &m_pinv * gain_block(&gains.k_p, m);
    // n < m: the integral is E = U ξ and moves by Uᵀ Π (integral_basis); else U = I
    let (basis, update) = integral_basis(mj, alpha)
        .unwrap_or_else(|| (DMatrix::identity(m, m), DMatrix::identity(m, m)));
    let r = basis.ncols();
    let n = nz + nu + r;
    let ki = &m_pinv * gain_block(&gains.k_i, m) * &basis;
    // δp_{k+1} = y_z δz + y_u δP: C A_p (m × n_z) and J + C B_p (m × n)
    let y_z = DMatrix::from_fn(m, nz, |i, c| model.s_z[i] * model.a[(i, c)] / model.s_z[c]);
    let y_u = DMatrix::from_fn(m, nu, |i, c| {
        j[(i, c)] + model.s_z[i] * model.b[(i, c)] / model.s_u[c]
    });
    // the row block of δp_{k+1} over the whole state
    let mut y = DMatrix::zeros(m, n);
    y.view_mut((0, 0), (m, nz)).copy_from(&y_z);
    y.view_mut((0, nz), (m, nu)).copy_from(&y_u);
    // δP_{k+1} = −M⁺K_P δp_{k+1} + M⁺K_I U δξ_{k+1}
    let mut u = -&kp * &y;
    let mut ki_part = u.view_mut((0, nz + nu), (nu, r));
    ki_part += &ki;
    // δξ_{k+2} = δξ_{k+1} − dt Uᵀ Π δp_{k+1} (δE = δξ, Uᵀ Π = I when n ≥ m)
    let mut e = -dt * &update * &y;
    let mut e_part = e.view_mut((0, nz + nu), (r, r));
    e_part += DMatrix::identity(r, r);
    // newest residual δp_{k+1} − J δP_{k+1}
    let newest = &y - j * &u;
    let mut a = DMatrix::zeros(n, n);
    a.view_mut((0, 0), (m, n)).copy_from(&newest);
    for i in m..nz {
        a[(i, i - m)] = 1.0;
    }
    a.view_mut((nz, 0), (nu, n)).copy_from(&u);
    a.view_mut((nz + nu, 0), (r, n)).copy_from(&e);
    a
}

/// ρ(A_aug) of the `jacobian` formulation (arguments as [`augmented_matrix_jacobian`]).
pub fn spectral_radius_jacobian(
    model: &ResidualModel,
    j: &DMatrix<f64>,
    mj: &DMatrix<f64>,
    gains: &Gains,
    dt: f64,
    alpha: f64,
) -> Result<f64, EigenError> {
    spectral_radius(&augmented_matrix_jacobian(model, j, mj, gains, dt, alpha))
}

/// The static map's Jacobian at `p` as an m × n matrix (mm/kPa).
pub fn map_jacobian(model: &LearnedModel, p: &crate::chambers::Pressures) -> DMatrix<f64> {
    let full = model.map.jacobian_dyn(p);
    full.rows(0, model.map.outputs()).into_owned()
}

/// Where and how a closed loop is linearised: everything A_aug needs besides the gains.
#[derive(Debug, Clone)]
pub struct LoopPoint<'a> {
    /// The residual model.
    pub model: &'a ResidualModel,
    /// Which M the controller inverts.
    pub formulation: FeedbackMap,
    /// The static map's Jacobian at the operating pressure, m × n, mm/kPa.
    pub j: DMatrix<f64>,
    /// The Jacobian the controller inverts (the same `j` in FF+FB mode).
    pub m: DMatrix<f64>,
    /// Sample period, s.
    pub dt: f64,
    /// Tikhonov α of M⁺.
    pub alpha: f64,
}

impl<'a> LoopPoint<'a> {
    /// The FF+FB loop of `model` at the operating pressure `p` (kPa): M = J(p).
    pub fn at_pressure(
        model: &'a LearnedModel,
        formulation: FeedbackMap,
        p: &crate::chambers::Pressures,
    ) -> Self {
        let j = map_jacobian(model, p);
        Self {
            model: &model.residual,
            formulation,
            m: j.clone(),
            j,
            dt: model.dt,
            alpha: crate::control::feedback::ALPHA,
        }
    }

    /// [`at_pressure`](Self::at_pressure) with each fit of the residual dynamics the model
    /// has: the whole record's (eq. 9-11) and, when there is one, the transients'
    /// ([`crate::identify::transient`]). A set of gains must keep its margins on both
    /// (docs/stability.md, "Two fits of the dynamics").
    pub fn at_pressure_each(
        model: &'a LearnedModel,
        formulation: FeedbackMap,
        p: &crate::chambers::Pressures,
    ) -> Vec<Self> {
        let whole = Self::at_pressure(model, formulation, p);
        let mut out = Vec::with_capacity(2);
        if let Some(t) = &model.transient {
            // the paper formulation's M is the whole record's literal map either way
            out.push(Self {
                model: &t.residual,
                ..whole.clone()
            });
        }
        out.insert(0, whole);
        out
    }

    /// A_aug for `gains`.
    pub fn matrix(&self, gains: &Gains) -> DMatrix<f64> {
        match self.formulation {
            FeedbackMap::Jacobian => {
                augmented_matrix_jacobian(self.model, &self.j, &self.m, gains, self.dt, self.alpha)
            }
            FeedbackMap::Paper => augmented_matrix_paper(self.model, gains, self.dt, self.alpha),
        }
    }

    /// ρ(A_aug) for `gains`.
    pub fn rho(&self, gains: &Gains) -> Result<f64, EigenError> {
        spectral_radius(&self.matrix(gains))
    }

    /// ρ(A_aug) for `gains` and whether its modes within `band` of the unit circle are all
    /// slow real ones ([`slow_modes_only`]).
    pub fn rho_and_slow(&self, gains: &Gains, band: f64) -> Result<(f64, bool), EigenError> {
        rho_and_slow_of(&self.matrix(gains), band)
    }

    /// ρ for many gain sets, split over `threads` scoped threads (the screening of
    /// Section IV-C). The order of the results is the order of `gains`.
    pub fn rho_many(&self, gains: &[Gains], threads: usize) -> Vec<Result<f64, EigenError>> {
        let threads = threads.clamp(1, gains.len().max(1));
        let chunk = gains.len().div_ceil(threads).max(1);
        std::thread::scope(|scope| {
            let handles: Vec<_> = gains
                .chunks(chunk)
                .map(|part| {
                    scope.spawn(move || part.iter().map(|g| self.rho(g)).collect::<Vec<_>>())
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| match h.join() {
                    Ok(v) => v,
                    Err(p) => std::panic::resume_unwind(p),
                })
                .collect()
        })
    }

    /// [`LoopPoint::rho_and_slow`] for many gain sets on `threads` scoped threads, in the
    /// order of `gains`.
    pub fn rho_and_slow_many(
        &self,
        gains: &[Gains],
        band: f64,
        threads: usize,
    ) -> Vec<Result<(f64, bool), EigenError>> {
        let threads = threads.clamp(1, gains.len().max(1));
        let chunk = gains.len().div_ceil(threads).max(1);
        std::thread::scope(|scope| {
            let handles: Vec<_> = gains
                .chunks(chunk)
                .map(|part| {
                    scope.spawn(move || {
                        part.iter()
                            .map(|g| self.rho_and_slow(g, band))
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| match h.join() {
                    Ok(v) => v,
                    Err(p) => std::panic::resume_unwind(p),
                })
                .collect()
        })
    }

    /// The gain margin: the largest factor `s` such that `s·gains` keeps ρ(A_aug) < 1 for
    /// every factor in (0, s]. Searched on a geometric grid from 1/1024 to 1024 (eighth
    /// octaves) and refined by bisection to 1e-6 relative; `None` if ρ < 1 up to 1024
    /// (no bound found), `Some(0.0)` if already the smallest factor is not stable.
    pub fn gain_margin(&self, gains: &Gains) -> Result<Option<f64>, EigenError> {
        let scaled = |s: f64| Gains {
            k_p: gains.k_p * s,
            k_i: gains.k_i * s,
        };
        let stable = |s: f64| -> Result<bool, EigenError> { Ok(self.rho(&scaled(s))? < 1.0) };
        let mut last_stable = None;
        for i in -80..=80 {
            let s = 2f64.powf(f64::from(i) / 8.0);
            if stable(s)? {
                last_stable = Some(s);
                continue;
            }
            let Some(mut lo) = last_stable else {
                return Ok(Some(0.0));
            };
            let mut hi = s;
            while hi - lo > 1e-6 * hi {
                let mid = 0.5 * (lo + hi);
                if stable(mid)? {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return Ok(Some(lo));
        }
        Ok(None)
    }
}

/// How a gain set is predicted to behave: ρ below `1 − band` stable, above `1 + band`
/// unstable, in between marginal (the paper's three regimes, Fig. 11) — except that a set
/// whose modes in the band are all slow real ones (an integrator settling slowly, ρ < 1) is
/// stable: it converges without oscillating ([`Regime::classify`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Regime {
    /// ρ < 1 − band, or ρ < 1 with only slow real modes in the band.
    Stable,
    /// |ρ − 1| ≤ band with an oscillating mode there (or ρ ≥ 1).
    Marginal,
    /// ρ > 1 + band.
    Unstable,
}

/// The largest angle (rad per period) of an eigenvalue that counts as a slow real mode:
/// 0.02 rad is one turn in 314 periods (0.16 Hz at 50 Hz), slower than any oscillation a
/// tracking run can show.
pub const REAL_ANGLE: f64 = 0.02;

/// ρ of `m` and whether its modes within `band` of the unit circle are all slow real ones;
/// when the eigenvalues cannot be computed, ρ from Gelfand's formula and whether the
/// dominant mode is a positive real one (the power iteration sees only that one).
pub fn rho_and_slow_of(m: &DMatrix<f64>, band: f64) -> Result<(f64, bool), EigenError> {
    match crate::linalg::eigenvalues(m) {
        Ok(eig) => {
            let rho = eig.iter().map(|l| l.norm()).fold(0.0, f64::max);
            Ok((rho, slow_modes_only(&eig, band)))
        }
        Err(e) => crate::linalg::spectral_radius_by_powers(m)
            .map(|rho| (rho, crate::linalg::dominant_is_positive_real(m, rho)))
            .ok_or(e),
    }
}

/// Whether every eigenvalue of modulus ≥ 1 − `band` is a slow real mode (positive real part,
/// angle at most [`REAL_ANGLE`]).
pub fn slow_modes_only(eigenvalues: &[nalgebra::Complex<f64>], band: f64) -> bool {
    eigenvalues
        .iter()
        .filter(|l| l.norm() >= 1.0 - band)
        .all(|l| l.re > 0.0 && l.im.atan2(l.re).abs() <= REAL_ANGLE)
}

impl Regime {
    /// The regime ρ predicts with a marginal band of half-width `band`, from ρ alone.
    pub fn predict(rho: f64, band: f64) -> Self {
        Self::classify(rho, false, band)
    }

    /// The regime of a loop of spectral radius `rho` whose modes in the band are all slow
    /// real ones when `slow` ([`slow_modes_only`]).
    pub fn classify(rho: f64, slow: bool, band: f64) -> Self {
        if rho < 1.0 - band || (slow && rho < 1.0) {
            Regime::Stable
        } else if rho > 1.0 + band {
            Regime::Unstable
        } else {
            Regime::Marginal
        }
    }
}

/// Random gain sets as in Section IV-C: every entry of K_P and K_I perturbed with standard
/// normal draws around dominant magnitudes, `K = k (I + σ N)` with N a 3 × 3 matrix of
/// independent N(0, 1) draws and σ the relative spread.
pub fn draw_gains<R: Rng + ?Sized>(rng: &mut R, k_p: f64, k_i: f64, spread: f64) -> Gains {
    let mut perturbed = |k: f64| {
        Matrix3::from_fn(|i, j| {
            let n: f64 = StandardNormal.sample(rng);
            k * (if i == j { 1.0 } else { 0.0 } + spread * n)
        })
    };
    let k_p = perturbed(k_p);
    let k_i = perturbed(k_i);
    Gains { k_p, k_i }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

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
            mu_u: DVector::zeros(3),
            s_u: DVector::repeat(3, 4.0),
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

    fn model_point(m: &ResidualModel) -> LoopPoint<'_> {
        LoopPoint {
            model: m,
            formulation: FeedbackMap::Jacobian,
            j: DMatrix::from_row_slice(3, 3, &[0.5, -0.2, 0.1, 0.1, 0.4, -0.3, 0.05, 0.06, 0.07]),
            m: DMatrix::from_row_slice(3, 3, &[0.5, -0.2, 0.1, 0.1, 0.4, -0.3, 0.05, 0.06, 0.07]),
            dt: 0.02,
            alpha: 1e-4,
        }
    }

    #[test]
    fn gain_margin_is_where_rho_crosses_one() {
        let m = model(2);
        let lp = model_point(&m);
        let g = Gains::diagonal(0.3, 2.0);
        let margin = lp.gain_margin(&g).unwrap().unwrap();
        assert!(margin > 0.0);
        let at = |s: f64| {
            lp.rho(&Gains {
                k_p: g.k_p * s,
                k_i: g.k_i * s,
            })
            .unwrap()
        };
        assert!(
            at(margin * (1.0 - 1e-5)) < 1.0,
            "{}",
            at(margin * (1.0 - 1e-5))
        );
        assert!(
            at(margin * (1.0 + 1e-4)) >= 1.0,
            "{}",
            at(margin * (1.0 + 1e-4))
        );
        // every smaller factor on the grid is stable
        for i in 1..50 {
            assert!(at(margin * f64::from(i) / 50.0) < 1.0);
        }
    }

    #[test]
    fn screening_in_parallel_equals_one_by_one() {
        let m = model(2);
        let lp = model_point(&m);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(4);
        let sets: Vec<Gains> = (0..37)
            .map(|_| draw_gains(&mut rng, 0.5, 3.0, 0.3))
            .collect();
        let serial: Vec<f64> = sets.iter().map(|g| lp.rho(g).unwrap()).collect();
        for threads in [1, 2, 5, 64] {
            let par: Vec<f64> = lp
                .rho_many(&sets, threads)
                .into_iter()
                .map(|r| r.unwrap())
                .collect();
            assert_eq!(par, serial, "{threads} threads");
        }
        assert!(lp.rho_many(&[], 2).is_empty());
    }

    #[test]
    fn drawn_gains_have_the_stated_distribution() {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(9);
        let n = 4000;
        let (mut sum, mut sq) = (Matrix3::zeros(), Matrix3::zeros());
        for _ in 0..n {
            let g = draw_gains(&mut rng, 2.0, 10.0, 0.25);
            sum += g.k_p;
            sq += g.k_p.component_mul(&g.k_p);
        }
        let mean = sum / f64::from(n);
        let var = sq / f64::from(n) - mean.component_mul(&mean);
        // K = 2 (I + 0.25 N): mean 2 I, standard deviation 0.5 in every entry
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j { 2.0 } else { 0.0 };
                assert!(
                    (mean[(i, j)] - want).abs() < 0.03,
                    "mean[{i},{j}] {}",
                    mean[(i, j)]
                );
                assert!(
                    (var[(i, j)].sqrt() - 0.5).abs() < 0.02,
                    "std[{i},{j}] {}",
                    var[(i, j)].sqrt()
                );
            }
        }
    }

    #[test]
    fn regimes_follow_the_band() {
        assert_eq!(Regime::predict(0.97, 0.02), Regime::Stable);
        assert_eq!(Regime::predict(0.99, 0.02), Regime::Marginal);
        assert_eq!(Regime::predict(1.02, 0.02), Regime::Marginal);
        assert_eq!(Regime::predict(1.03, 0.02), Regime::Unstable);
        assert_eq!(Regime::predict(f64::NAN, 0.02), Regime::Marginal);
    }

    #[test]
    fn zero_gains_jacobian_formulation_is_the_open_loop_and_the_integrator() {
        let m = model(1);
        let lp = model_point(&m);
        // with K = 0 the command never moves: the eigenvalues are those of the residual
        // history chain and the held command and integral (1)
        let rho = lp.rho(&Gains::diagonal(0.0, 0.0)).unwrap();
        assert!((rho - 1.0).abs() < 1e-9, "{rho}");
    }
}
