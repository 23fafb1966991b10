//! The residual dynamics model, eq. (7)-(11) of Kumar & Barth, identified with EDMDc on
//! delay coordinates, and the literal pressure-to-residual map of Section III-C.
//!
//! | symbol | meaning | shape / unit |
//! |---|---|---|
//! | `r_k` | residual `p_k − Wᵀ Θ(P_cmd,k)`, eq. (7) | m, mm |
//! | `t_r` | residual history length | – |
//! | `z_k` | delay state `[r_k; r_{k−1}; …; r_{k−t_r}]`, eq. (8) | n_z = m(t_r + 1), mm |
//! | `u_k` | input `P_cmd,k` | n, kPa |
//! | `μ_z, S_z`, `μ_u, S_u` | training mean and (sample) standard deviation, eq. (10) | n_z, n |
//! | `A, B` | `z̃_{k+1} = A z̃_k + B ũ_k` in normalised coordinates, eq. (9) | n_z × n_z, n_z × n |
//! | `G` | `[A B] = Z̃₂ Ωᵀ (Ω Ωᵀ + λI)⁻¹`, `Ω = [Z̃₁; Ũ]`, eq. (11) | n_z × (n_z + n) |
//! | `C` | `[I_m 0]`: the current residual from the lifted state | m × n_z |
//! | `M` | `C S_z B S_u⁻¹`, the literal "Δr = M ΔP" (docs/conventions.md, the `paper` M) | m × n, mm/kPa |
//!
//! n is the chamber count and m the tip's coordinate count (3 and 3 in the paper); a
//! planar tip's residual is its x, y only.
//!
//! Gaps: a snapshot pair (z_k, z_{k+1}) is used only when the tip was measured at every
//! sample from k − t_r to k + 1; nothing is interpolated across a dropout.

use nalgebra::{Complex, DMatrix, DVector, Vector3};

use crate::chambers::Outputs;
use crate::identify::dataset::Sample;
use crate::identify::static_map::{ChamberValues, Rmse, StaticMap};

/// Why a residual model cannot be identified.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResidualError {
    /// Too few usable snapshot pairs (gaps or a short record).
    #[error(
        "{found} usable snapshot pairs (after skipping dropout gaps) are too few for history {history}: at least {needed} needed"
    )]
    TooFewSnapshots {
        /// Pairs found.
        found: usize,
        /// Pairs needed.
        needed: usize,
        /// History t_r.
        history: usize,
    },
    /// A signal that never varies cannot be normalised (e.g. one chamber's command constant).
    #[error(
        "{what} is constant over the training data (standard deviation {std}): the excitation must vary every chamber"
    )]
    ConstantSignal {
        /// Which signal.
        what: String,
        /// Its standard deviation.
        std: f64,
    },
    /// The regularised normal matrix is not positive definite.
    #[error(
        "the EDMDc normal matrix (Ω Ωᵀ + λI, {n}×{n}) is singular: the data do not excite the lifted state"
    )]
    RankDeficient {
        /// Its size.
        n: usize,
    },
    /// The eigenvalues of A did not converge.
    #[error("{0}")]
    Eigen(crate::linalg::EigenError),
    /// History outside 0 to [`MAX_HISTORY`].
    #[error("history t_r = {0} is not supported (0 to 24)")]
    BadHistory(usize),
    /// Ridge parameter negative or not finite.
    #[error("ridge parameter {0} must be finite and ≥ 0")]
    BadLambda(f64),
}

/// The identified residual model.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualModel {
    /// History t_r.
    pub history: usize,
    /// A, n_z × n_z (normalised coordinates).
    pub a: DMatrix<f64>,
    /// B, n_z × n (normalised coordinates).
    pub b: DMatrix<f64>,
    /// μ_z, mean of the Z₁ snapshots, mm (the normalisation of eq. 10).
    pub mu_z: DVector<f64>,
    /// Mean of the Z₂ snapshots, mm: the intercept the ridge fit leaves in the targets.
    /// The paper reverses the normalisation with μ_z alone; on a finite record with gaps
    /// the Z₂ mean differs from it (each gap boundary shifts it), and predicting with it
    /// makes the model exact on data it fits exactly. A, B and M do not depend on it.
    pub mu_z_next: DVector<f64>,
    /// Diagonal of S_z, mm.
    pub s_z: DVector<f64>,
    /// μ_u, kPa (n).
    pub mu_u: DVector<f64>,
    /// Diagonal of S_u, kPa (n).
    pub s_u: DVector<f64>,
    /// Ridge λ used.
    pub lambda: f64,
    /// Snapshot pairs used.
    pub n_snapshots: usize,
}

/// The longest residual history t_r a model may have, periods.
pub const MAX_HISTORY: usize = 24;

/// Residuals `r_k = p_k − Wᵀ Θ(P_cmd,k)` of every row (eq. 7); `None` where the tip is missing.
pub fn residuals(samples: &[Sample], map: &StaticMap) -> Vec<Option<Vector3<f64>>> {
    samples
        .iter()
        .map(|s| s.tip.map(|p| p - map.predict(&s.command)))
        .collect()
}

/// Number of consecutive measured residuals ending at each index.
fn run_lengths(r: &[Option<Vector3<f64>>]) -> Vec<usize> {
    let mut out = Vec::with_capacity(r.len());
    let mut run = 0;
    for v in r {
        run = if v.is_some() { run + 1 } else { 0 };
        out.push(run);
    }
    out
}

/// Writes z_k into `z` (length m(t_r + 1), m = `z.len() / (history + 1)`); the caller
/// guarantees r_{k−t_r..=k} exist.
fn delay_state(r: &[Option<Vector3<f64>>], k: usize, history: usize, z: &mut [f64]) {
    let m = z.len() / (history + 1);
    for j in 0..=history {
        let v = r[k - j].unwrap_or_else(Vector3::zeros);
        z[m * j..m * j + m].copy_from_slice(&v.as_slice()[..m]);
    }
}

/// Indices k (within `range`) of the usable snapshot pairs (z_k, z_{k+1}).
fn snapshot_indices(
    runs: &[usize],
    history: usize,
    range: std::ops::Range<usize>,
) -> impl Iterator<Item = usize> + '_ {
    let end = range.end.min(runs.len());
    // the whole delay state lies inside the range: a training fold never reads a held-out row
    ((range.start + history)..end.saturating_sub(1)).filter(move |&k| runs[k + 1] >= history + 2)
}

/// Identifies A and B by EDMDc (eq. 9-11) from the rows `range` of a record, for a tip of
/// `outputs` coordinates.
///
/// `residuals` are those of [`residuals`]; `u_k` is the command of row k. Inputs and lifted
/// states are normalised by the mean and the sample standard deviation (n − 1) of the Z₁
/// and U snapshots; `G = Z̃₂ Ωᵀ (Ω Ωᵀ + λI)⁻¹` is solved by Cholesky on the (n_z + n)-square
/// regularised normal matrix, which normalisation keeps well conditioned. Two passes over
/// the data, no snapshot matrix is stored: memory is independent of the record length.
pub fn fit_residual_model(
    samples: &[Sample],
    residuals: &[Option<Vector3<f64>>],
    range: std::ops::Range<usize>,
    history: usize,
    lambda: f64,
    outputs: Outputs,
) -> Result<ResidualModel, ResidualError> {
    fit_residual_model_on(samples, residuals, &[range], history, lambda, outputs)
}

/// [`fit_residual_model`] on several stretches of the record at once (the training folds
/// of a cross-validation): snapshot pairs are taken within each range, never across the
/// gap between two (so each episode of a record is a range of its own).
pub fn fit_residual_model_on(
    samples: &[Sample],
    residuals: &[Option<Vector3<f64>>],
    ranges: &[std::ops::Range<usize>],
    history: usize,
    lambda: f64,
    outputs: Outputs,
) -> Result<ResidualModel, ResidualError> {
    fit_residual_model_where(
        samples,
        residuals,
        ranges,
        history,
        lambda,
        outputs,
        &|_| true,
    )
}

/// [`fit_residual_model_on`] on the snapshot pairs (z_k, z_{k+1}) whose row k passes
/// `keep` only (the transient fit of [`crate::identify::pipeline`] keeps the rows within
/// the settling time of a command change).
pub fn fit_residual_model_where(
    samples: &[Sample],
    residuals: &[Option<Vector3<f64>>],
    ranges: &[std::ops::Range<usize>],
    history: usize,
    lambda: f64,
    outputs: Outputs,
    keep: &dyn Fn(usize) -> bool,
) -> Result<ResidualModel, ResidualError> {
    if history > MAX_HISTORY {
        return Err(ResidualError::BadHistory(history));
    }
    if !(lambda.is_finite() && lambda >= 0.0) {
        return Err(ResidualError::BadLambda(lambda));
    }
    let m = outputs.get();
    let nu = samples.first().map_or(3, |s| s.command.len());
    let nz = m * (history + 1);
    let n = nz + nu;
    let runs = run_lengths(residuals);
    let needed = 4 * n;
    // pass 1: means and standard deviations of the Z₁ and U snapshots (Welford)
    let mut count = 0usize;
    let mut mean = DVector::<f64>::zeros(n);
    let mut m2 = DVector::<f64>::zeros(n);
    let mut mean_next = DVector::<f64>::zeros(nz);
    let mut x = vec![0.0; n];
    let mut x2 = vec![0.0; nz];
    let pairs = || {
        ranges
            .iter()
            .flat_map(|r| snapshot_indices(&runs, history, r.clone()))
            .filter(|&k| keep(k))
    };
    for k in pairs() {
        delay_state(residuals, k, history, &mut x[..nz]);
        x[nz..].copy_from_slice(samples[k].command.as_slice());
        delay_state(residuals, k + 1, history, &mut x2);
        count += 1;
        let inv_c = 1.0 / count as f64;
        for i in 0..n {
            let d = x[i] - mean[i];
            mean[i] += d * inv_c;
            m2[i] += d * (x[i] - mean[i]);
        }
        for i in 0..nz {
            mean_next[i] += (x2[i] - mean_next[i]) * inv_c;
        }
    }
    if count < needed {
        return Err(ResidualError::TooFewSnapshots {
            found: count,
            needed,
            history,
        });
    }
    let std = m2.map(|v| (v / (count as f64 - 1.0)).sqrt());
    for i in 0..n {
        let scale = if i < nz { mean[i].abs().max(1.0) } else { 1.0 };
        if std[i].is_nan() || std[i] <= 1e-9 * scale {
            let what = if i < nz {
                format!("residual {} at lag {}", ["x", "y", "z"][i % m], i / m)
            } else {
                format!("input P{}_cmd", i - nz + 1)
            };
            return Err(ResidualError::ConstantSignal { what, std: std[i] });
        }
    }
    // pass 2: Ω Ωᵀ (lower triangle) and Z̃₂ Ωᵀ in normalised coordinates, on flat buffers
    let inv_std: Vec<f64> = std.iter().map(|s| 1.0 / s).collect();
    let mut gram_flat = vec![0.0; n * n];
    let mut cross_flat = vec![0.0; nz * n];
    let mut omega = vec![0.0; n];
    let mut z2 = vec![0.0; nz];
    for k in pairs() {
        delay_state(residuals, k, history, &mut omega[..nz]);
        omega[nz..].copy_from_slice(samples[k].command.as_slice());
        delay_state(residuals, k + 1, history, &mut z2);
        for i in 0..n {
            omega[i] = (omega[i] - mean[i]) * inv_std[i];
        }
        for i in 0..nz {
            z2[i] = (z2[i] - mean[i]) * inv_std[i];
        }
        for i in 0..n {
            let oi = omega[i];
            let row = &mut gram_flat[i * n..i * n + i + 1];
            for (g, oj) in row.iter_mut().zip(&omega[..=i]) {
                *g += oi * oj;
            }
        }
        for i in 0..nz {
            let zi = z2[i];
            for (c, oj) in cross_flat[i * n..(i + 1) * n].iter_mut().zip(&omega) {
                *c += zi * oj;
            }
        }
    }
    let mut gram = DMatrix::<f64>::from_fn(n, n, |i, j| {
        if j <= i {
            gram_flat[i * n + j]
        } else {
            gram_flat[j * n + i]
        }
    });
    let cross = DMatrix::<f64>::from_fn(nz, n, |i, j| cross_flat[i * n + j]);
    for i in 0..n {
        gram[(i, i)] += lambda;
    }
    // G (Ω Ωᵀ + λI) = Z̃₂ Ωᵀ  ⇔  (Ω Ωᵀ + λI) Gᵀ = (Z̃₂ Ωᵀ)ᵀ
    let chol = gram.cholesky().ok_or(ResidualError::RankDeficient { n })?;
    let g = chol.solve(&cross.transpose()).transpose();
    Ok(ResidualModel {
        history,
        a: g.columns(0, nz).into_owned(),
        b: g.columns(nz, nu).into_owned(),
        mu_z: mean.rows(0, nz).into_owned(),
        mu_z_next: mean_next,
        s_z: std.rows(0, nz).into_owned(),
        mu_u: mean.rows(nz, nu).into_owned(),
        s_u: std.rows(nz, nu).into_owned(),
        lambda,
        n_snapshots: count,
    })
}

impl ResidualModel {
    /// Size n_z of the lifted state.
    pub fn n_z(&self) -> usize {
        self.a.nrows()
    }

    /// The tip's coordinate count m.
    pub fn outputs(&self) -> usize {
        self.a.nrows() / (self.history + 1)
    }

    /// The chamber count n.
    pub fn channels(&self) -> usize {
        self.b.ncols()
    }

    /// [`feedback_map_paper`](Self::feedback_map_paper) of a three-chamber, spatial-tip
    /// model as a fixed 3 × 3 matrix (the control kernels'); `None` for other n, m.
    pub fn feedback_map_paper3(&self) -> Option<nalgebra::Matrix3<f64>> {
        (self.outputs() == 3 && self.channels() == 3)
            .then(|| nalgebra::Matrix3::from_fn(|i, j| self.s_z[i] * self.b[(i, j)] / self.s_u[j]))
    }

    /// The literal feedback map of the paper, `M = C S_z B S_u⁻¹` (m × n, mm/kPa).
    pub fn feedback_map_paper(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.outputs(), self.channels(), |i, j| {
            self.s_z[i] * self.b[(i, j)] / self.s_u[j]
        })
    }

    /// Eigenvalues of A (bounded Schur iteration, [`crate::linalg::eigenvalues`]).
    pub fn eigenvalues(&self) -> Result<Vec<Complex<f64>>, ResidualError> {
        crate::linalg::eigenvalues(&self.a).map_err(ResidualError::Eigen)
    }

    /// Spectral radius ρ(A) (the paper reports 0.954 for its actuator).
    pub fn spectral_radius(&self) -> Result<f64, ResidualError> {
        Ok(self
            .eigenvalues()?
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max))
    }

    /// One step of eq. (9) in physical units:
    /// `z_{k+1} = μ_z' + S_z (A S_z⁻¹ (z_k − μ_z) + B S_u⁻¹ (u_k − μ_u))`, with μ_z' the
    /// mean of the Z₂ snapshots ([`ResidualModel::mu_z_next`]).
    pub fn step(&self, z: &DVector<f64>, u: &impl ChamberValues) -> DVector<f64> {
        let zn = (z - &self.mu_z).component_div(&self.s_z);
        let un = DVector::from_fn(self.channels(), |j, _| {
            (u.values()[j] - self.mu_u[j]) / self.s_u[j]
        });
        let next = &self.a * zn + &self.b * un;
        next.component_mul(&self.s_z) + &self.mu_z_next
    }
}

/// The current residual `C z` (its first m entries) as a tip-frame vector (z = 0 when planar).
fn current(z: &DVector<f64>, m: usize) -> Vector3<f64> {
    Vector3::from_fn(|i, _| if i < m { z[i] } else { 0.0 })
}

/// Prediction errors of the model on a stretch of record: the static map alone against the
/// static map with the residual dynamics, so the value of the dynamics is visible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictionErrors {
    /// The static map alone, `p̂_k = Wᵀ Θ(P_cmd,k)`.
    pub static_only: Rmse,
    /// One step ahead from the measured delay state: `p̂_{k+1} = Wᵀ Θ(P_cmd,k+1) + C z_{k+1}`.
    pub one_step: Rmse,
    /// Open loop: the delay state is measured once at the start and then only propagated
    /// with the commands, as a simulation of the model.
    pub open_loop: Rmse,
    /// Samples compared (one-step).
    pub samples: usize,
}

/// Evaluates `map` + `model` on rows `range` of `samples` (normally rows not used for fitting).
pub fn prediction_errors(
    samples: &[Sample],
    map: &StaticMap,
    model: &ResidualModel,
    range: std::ops::Range<usize>,
) -> PredictionErrors {
    pooled_prediction_errors(samples, map, model, &[range])
}

/// [`prediction_errors`] over several stretches (the episodes of a record), each predicted
/// on its own from its own first measured delay state, the errors pooled.
pub fn pooled_prediction_errors(
    samples: &[Sample],
    map: &StaticMap,
    model: &ResidualModel,
    ranges: &[std::ops::Range<usize>],
) -> PredictionErrors {
    let r = residuals(samples, map);
    let runs = run_lengths(&r);
    let nz = model.n_z();
    let m = model.outputs();
    let h = model.history;
    let (mut e_static, mut e_one, mut e_open) = (Vec::new(), Vec::new(), Vec::new());
    let mut z = DVector::zeros(nz);
    for range in ranges {
        let mut open: Option<DVector<f64>> = None;
        let end = range.end.min(samples.len());
        for k in range.start..end {
            if let Some(p) = samples[k].tip {
                e_static.push(p - map.predict(&samples[k].command));
            }
            if k + 1 >= end {
                break;
            }
            let next_ff = map.predict(&samples[k + 1].command);
            if k >= range.start + h && runs[k] > h {
                delay_state(&r, k, h, z.as_mut_slice());
                if open.is_none() {
                    open = Some(z.clone());
                }
                if let Some(p) = samples[k + 1].tip {
                    let zp = model.step(&z, &samples[k].command);
                    e_one.push(p - (next_ff + current(&zp, m)));
                }
            }
            if let Some(zo) = open.as_mut() {
                *zo = model.step(zo, &samples[k].command);
                if let Some(p) = samples[k + 1].tip {
                    e_open.push(p - (next_ff + current(zo, m)));
                }
            }
        }
    }
    let rmse = |v: &[Vector3<f64>]| Rmse::of(&DMatrix::from_fn(v.len(), m, |i, j| v[i][j]));
    PredictionErrors {
        static_only: rmse(&e_static),
        one_step: rmse(&e_one),
        open_loop: rmse(&e_open),
        samples: e_one.len(),
    }
}

/// Errors of `horizon`-step-ahead predictions of the tip by the model run as the plant the
/// controller sees (the causal reading of docs/stability.md, as
/// [`crate::analysis::learned_plant::LearnedPlant`] runs it): from every `stride`-th row `k₀` of `range`
/// whose delay state is measured, with the recorded commands,
///
/// ```text
/// ẑ_{k+1} = A ẑ_k + B u_k          (eq. 9, normalised by eq. 10)
/// p̂_{k+1} = f(P_k) + C ẑ_{k+1}     the tip after the command P_k acted for one period
/// ẑ_{k+1} ← [p̂_{k+1} − f(P_{k+1}); ẑ_k shifted]    the residual of eq. (7) by its definition
/// ```
///
/// for k = k₀ … k₀ + horizon − 1, compared with every measured tip; `residuals` are those of
/// [`residuals`] with the same `map`. Returns the per-axis RMSE over all compared samples,
/// or `None` when no window fits in `range`.
pub fn multi_step_rmse(
    samples: &[Sample],
    residuals: &[Option<Vector3<f64>>],
    map: &StaticMap,
    model: &ResidualModel,
    range: std::ops::Range<usize>,
    horizon: usize,
    stride: usize,
) -> Option<Rmse> {
    let runs = run_lengths(residuals);
    let h = model.history;
    let nz = model.n_z();
    let m = model.outputs();
    let end = range.end.min(samples.len());
    let (mut se, mut n) = (Vector3::<f64>::zeros(), 0usize);
    let mut z = DVector::zeros(nz);
    let mut zn = DVector::zeros(nz);
    let mut next = DVector::zeros(nz);
    let inv_sz = model.s_z.map(|v| 1.0 / v);
    let mut k0 = range.start + h;
    while k0 + horizon < end {
        if runs[k0] > h {
            delay_state(residuals, k0, h, z.as_mut_slice());
            for k in k0..k0 + horizon {
                let u = &samples[k].command;
                // ẑ_{k+1} = μ_z' + S_z (A S_z⁻¹ (z − μ_z) + B S_u⁻¹ (u − μ_u))
                for i in 0..nz {
                    zn[i] = (z[i] - model.mu_z[i]) * inv_sz[i];
                }
                next.gemv(1.0, &model.a, &zn, 0.0);
                for j in 0..u.len() {
                    let un = (u[j] - model.mu_u[j]) / model.s_u[j];
                    next.axpy(un, &model.b.column(j), 1.0);
                }
                let f_now = map.predict(u);
                let p_hat = f_now
                    + Vector3::from_fn(|i, _| {
                        if i < m {
                            next[i] * model.s_z[i] + model.mu_z_next[i]
                        } else {
                            0.0
                        }
                    });
                if let Some(p) = samples[k + 1].tip {
                    let e = p - p_hat;
                    se += e.component_mul(&e);
                    n += 1;
                }
                for i in (m..nz).rev() {
                    z[i] = z[i - m];
                }
                let newest = p_hat - map.predict(&samples[k + 1].command);
                z.rows_mut(0, m).copy_from(&newest.rows(0, m));
            }
        }
        k0 += stride.max(1);
    }
    (n > 0).then(|| {
        let axis = (se / n as f64).map(f64::sqrt);
        Rmse {
            axis,
            total: axis.norm(),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::static_map::Basis;
    use approx::assert_relative_eq;
    use nalgebra::Matrix3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A record whose static map is zero, so the residual is the tip itself, generated by a
    /// known linear system in the delay coordinates.
    fn linear_record(
        n: usize,
        drop_every: Option<usize>,
    ) -> (Vec<Sample>, StaticMap, DMatrix<f64>, DMatrix<f64>) {
        // physical-units truth: r_{k+1} = F1 r_k + F2 r_{k−1} + H u_k (history 1)
        let f1 = Matrix3::new(0.6, 0.1, 0.0, -0.05, 0.7, 0.02, 0.0, 0.03, 0.5);
        let f2 = Matrix3::new(0.2, 0.0, 0.01, 0.0, 0.1, 0.0, 0.02, 0.0, 0.3);
        let hm = Matrix3::new(0.05, -0.02, 0.01, 0.0, 0.04, -0.01, 0.02, 0.01, 0.03);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut r = [Vector3::zeros(), Vector3::zeros()];
        let mut samples = Vec::new();
        let mut u = Vector3::zeros();
        for k in 0..n {
            if k % 7 == 0 {
                u = Vector3::from_fn(|_, _| rng.random::<f64>() * 241.0);
            }
            let missing = drop_every.is_some_and(|d| k % d == 3);
            samples.push(Sample {
                t: k as f64 * 0.02,
                command: u.into(),
                pressure: Some(u.into()),
                tip: (!missing).then_some(r[0]),
            });
            let next = f1 * r[0] + f2 * r[1] + hm * u;
            r = [next, r[0]];
        }
        let map = StaticMap {
            basis: Basis::new(crate::chambers::Channels::THREE, 1),
            w: DMatrix::zeros(4, 3),
            p_max: 241.0,
        };
        let mut a = DMatrix::zeros(6, 6);
        a.view_mut((0, 0), (3, 3)).copy_from(&f1);
        a.view_mut((0, 3), (3, 3)).copy_from(&f2);
        a.view_mut((3, 0), (3, 3)).copy_from(&Matrix3::identity());
        let mut b = DMatrix::zeros(6, 3);
        b.view_mut((0, 0), (3, 3)).copy_from(&hm);
        (samples, map, a, b)
    }

    /// The physical-units system of a normalised model: z' = Ap z + Bp u + c.
    fn physical(m: &ResidualModel) -> (DMatrix<f64>, DMatrix<f64>) {
        let sz = DMatrix::from_diagonal(&m.s_z);
        let sz_inv = DMatrix::from_diagonal(&m.s_z.map(|v| 1.0 / v));
        let su_inv =
            DMatrix::from_diagonal(&DVector::from_iterator(3, m.s_u.iter().map(|v| 1.0 / v)));
        (&sz * &m.a * &sz_inv, &sz * &m.b * su_inv)
    }

    #[test]
    fn edmdc_recovers_a_known_system_from_noiseless_data() {
        let (samples, map, a, b) = linear_record(4000, None);
        let r = residuals(&samples, &map);
        let m = fit_residual_model(
            &samples,
            &r,
            0..samples.len(),
            1,
            0.0,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap();
        let (ap, bp) = physical(&m);
        assert_relative_eq!(ap, a, epsilon = 1e-10);
        assert_relative_eq!(bp, b, epsilon = 1e-10);
        // and the literal M is C of the physical B
        assert_relative_eq!(
            m.feedback_map_paper3().unwrap(),
            Matrix3::from_fn(|i, j| b[(i, j)]),
            epsilon = 1e-10
        );
        assert_relative_eq!(
            m.feedback_map_paper(),
            DMatrix::from_fn(3, 3, |i, j| b[(i, j)]),
            epsilon = 1e-10
        );
    }

    #[test]
    fn gaps_are_skipped_not_bridged() {
        // with every 11th tip missing the fit must still be exact: no pair spans a gap
        let (samples, map, a, b) = linear_record(4000, Some(11));
        let r = residuals(&samples, &map);
        let m = fit_residual_model(
            &samples,
            &r,
            0..samples.len(),
            1,
            0.0,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap();
        let (ap, bp) = physical(&m);
        assert_relative_eq!(ap, a, epsilon = 1e-10);
        assert_relative_eq!(bp, b, epsilon = 1e-10);
        // pairs need r_{k−1}, r_k, r_{k+1}: 3 of every 11 indices are lost
        let full = fit_residual_model(
            &samples,
            &r,
            0..samples.len(),
            1,
            0.0,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap()
        .n_snapshots;
        assert!(
            full < 4000 * 8 / 11 + 5 && full > 4000 * 8 / 11 - 5,
            "{full}"
        );
    }

    #[test]
    fn exact_model_predicts_exactly_one_step_and_open_loop() {
        let (samples, map, _, _) = linear_record(3000, Some(13));
        let r = residuals(&samples, &map);
        let m = fit_residual_model(
            &samples,
            &r,
            0..2000,
            1,
            0.0,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap();
        let e = prediction_errors(&samples, &map, &m, 2000..3000);
        assert!(e.one_step.total < 1e-9 && e.open_loop.total < 1e-8, "{e:?}");
        assert!(e.static_only.total > 1.0);
        assert!(m.spectral_radius().unwrap() < 1.0);
    }

    #[test]
    fn constant_input_is_refused() {
        let (mut samples, map, _, _) = linear_record(500, None);
        for s in &mut samples {
            s.command[1] = 100.0;
        }
        let r = residuals(&samples, &map);
        let e = fit_residual_model(
            &samples,
            &r,
            0..samples.len(),
            1,
            1e-4,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap_err();
        assert!(
            matches!(&e, ResidualError::ConstantSignal { what, .. } if what == "input P2_cmd"),
            "{e}"
        );
        let short = fit_residual_model(
            &samples[..20],
            &r[..20],
            0..20,
            1,
            1e-4,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap_err();
        assert!(matches!(short, ResidualError::TooFewSnapshots { .. }));
    }
}
