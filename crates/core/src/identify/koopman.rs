//! A second model structure: direct EDMDc on a polynomial lift of a delay embedding of the
//! tip and the commands, after Bruder et al., beside the paper's static map + residual
//! model ([`super::static_map`], [`super::residual`]).
//!
//! D. Bruder, B. Gillespie, C. D. Remy, R. Vasudevan, "Modeling and control of soft robots
//! using the Koopman operator and model predictive control", RSS 2019; D. Bruder, X. Fu,
//! R. B. Gillespie, C. D. Remy, R. Vasudevan, "Data-driven control of soft robots using
//! Koopman operator theory", IEEE T-RO 2021; their public code (`ksysid.m` of
//! `soft-robot-koopman`) for the details the papers leave open. The equation labels
//! (K1)-(K6) are this module's.
//!
//! | symbol | meaning | shape / unit |
//! |---|---|---|
//! | `y_k` | the tip's first m coordinates at row k | m, mm |
//! | `u_k` | the command of row k (applied from `t_k` to `t_{k+1}`) | n, kPa |
//! | `d` | delays ([`KoopmanSettings::delays`]) | – |
//! | `x_k` | delay state `[y_k; y_{k−1}; …; y_{k−d}; u_{k−1}; …; u_{k−d}]` (K1) | n_x = m(d + 1) + n d |
//! | `μ_y, s_y`, `μ_u, s_u` | per-signal training mean and sample standard deviation (n − 1) | m, n |
//! | `x̃_k`, `ũ_k` | every y entry of x_k as `(y − μ_y) / s_y`, every u entry as `(u − μ_u) / s_u` (K2) | n_x, n |
//! | `ψ(x̃)` | the monomials of x̃ of total degree ≤ p, in [`Lift`] order: `ψ_0 = 1`, `ψ_{1..=n_x} = x̃` (K3) | N = C(n_x + p, p) |
//! | `A, B` | the lifted linear model `ψ(x̃_{k+1}) ≈ A ψ(x̃_k) + B ũ_k` (K4) | N × N, N × n |
//! | `G` | the fitted rows of `[A B]`: `G = T Ωᵀ (Ω Ωᵀ + λI)⁻¹`, `Ω = [Ψ(X̃₁); Ũ]`, `T` those rows of `Ψ(X̃₂)` (K5) | N_fit × (N + n) |
//! | `C` | `ŷ_k = μ_y + s_y ⊙ [ψ_1 … ψ_m]`: the y_k entries of the linear terms, unnormalised (K6) | m × N |
//!
//! **Formulation choices.**
//! - The delay state (K1) is Bruder et al.'s ζ (`get_zeta` in their code): the current and
//!   d past tips, and the d past commands; the current command enters linearly through B,
//!   it is not lifted (their "linear" model type).
//! - Normalisation (K2) is per signal, not per entry: every lag of tip coordinate c uses
//!   the same `μ_y[c], s_y[c]`, every lag of chamber j the same `μ_u[j], s_u[j]`, taken over
//!   the `y_k` and `u_k` of the training pairs. Bruder et al. scale each signal to [−1, 1]
//!   by its range; the mean and sample standard deviation are the residual model's
//!   normalisation ([`super::residual`], eq. 10), less sensitive to one outlier. Because
//!   every lag shares its signal's scale, a delay entry of `x̃_{k+1}` *is* an entry of
//!   `x̃_k` (or `ũ_k`).
//! - The lift (K3) holds the constant and the linear terms, so x̃ — and y through C — is a
//!   linear function of ψ, as in Bruder et al.'s basis (state first, monomials of degree ≥ 2
//!   after; they put the constant last, here it is first).
//! - Fixed rows of (K4): the constant's row is `e_0ᵀ` (ψ_0 = 1 at every step), and the rows
//!   of the delayed entries are the exact shifts `ψ(x̃_{k+1})_{lag j} = ψ(x̃_k)_{lag j−1}`,
//!   `ψ(x̃_{k+1})_{u lag 1} = ũ_k` — Bruder et al.'s delay constraint in their Koopman QP.
//!   Only the rows of the current tip and of the degree ≥ 2 monomials are fitted (K5).
//! - The fit (K5) is ridge least squares solved by Cholesky of the regularised normal
//!   matrix, accumulated in two passes as the residual model's: no snapshot matrix is
//!   stored. Bruder et al. solve an L1-constrained QP whose default bound "emulates least
//!   squares"; a ridge keeps the solve closed-form. λ is added to the *summed* Gram matrix
//!   (not to a mean), as in [`super::residual`].
//! - Their post-fit projection matrix (`get_model`, "M") is not applied: A, B are the least
//!   squares solution itself.
//!
//! **Gaps and episodes.** A snapshot pair `(x_k, x_{k+1})` is used only when the tip is
//! measured at every row `k − d … k + 1` and those rows lie in one of the given ranges
//! (never across two: each episode is a range of its own,
//! [`within_episodes`](super::pipeline::within_episodes)). Nothing is interpolated.
//!
//! **Prediction** ([`KoopmanModel::prediction_errors`]): one step from each measured
//! `x_k`, and open loop from the first measured `x_k` of each range, the lifted state ψ
//! propagated linearly by (K4) with the recorded commands and read out by (K6) — Bruder et
//! al.'s simulation of the lifted model, not a re-lift of the predicted outputs.
//!
//! What the lift can and cannot buy: one step ahead, (K4) is exact for any system whose
//! next tip is a polynomial of degree ≤ p in x_k plus a linear term in u_k. Open loop,
//! `ψ_{k+1} = A ψ_k + B ũ_k` is linear time-invariant from the commands to the tip, so once
//! the initial state is forgotten every such model — any p — maps a held command to an
//! equilibrium that is *affine* in it; the lift improves the prediction over a horizon
//! (an MPC's, started from a measured state), not the static nonlinearity the paper's
//! static map W captures. The monomials of x̃_{k+1} that hold u_k or y_{k+1} (`ũ_k²`,
//! `y_{k+1} ũ_k`, `y_{k+1}²`) are only approximated by their fitted rows.

use std::ops::Range;

use nalgebra::{Complex, DMatrix, DVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::chambers::{Channels, MAX_CHANNELS, Outputs};
use crate::identify::dataset::Sample;
use crate::identify::residual::PredictionErrors;
use crate::identify::static_map::Rmse;
use crate::linalg::EigenError;

/// The most lifted functions N a model may have (the normal matrix is (N + n)², the
/// open-loop step N²): beyond, the settings are refused.
pub const MAX_LIFTED: usize = 500;

/// The highest degree p of the lift.
pub const MAX_DEGREE: usize = 6;

/// Snapshot pairs needed per regressor (N + n of them), as the residual model asks.
pub const PAIRS_PER_REGRESSOR: usize = 4;

/// Settings of a Koopman (EDMDc) model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KoopmanSettings {
    /// Delays d of the delay state (K1); 0 is a state of the current tip only.
    pub delays: usize,
    /// Total degree p of the monomial lift (K3), 1 to [`MAX_DEGREE`]; 1 is plain DMDc on
    /// the delay state (with a constant).
    pub degree: usize,
    /// Ridge λ, added to the summed normal matrix in normalised coordinates (K5); finite
    /// and ≥ 0.
    pub lambda: f64,
}

impl Default for KoopmanSettings {
    /// d = 1, p = 2, λ = 1e-6.
    ///
    /// One delay is Bruder et al.'s code default ("to ensure the model is dynamic"); it
    /// gives a state its velocity and the last command. Degree 2 is the smallest lift that
    /// is nonlinear, and stays small: for n = m = 3, n_x = 9 and N = C(11, 2) = 55
    /// functions, fitted from a few hundred pairs ([`PAIRS_PER_REGRESSOR`]). λ = 1e-6 added
    /// to a normal matrix summed over thousands of normalised pairs (entries of order of the
    /// pair count) is no regularisation of the estimate — Bruder et al.'s default is least
    /// squares too — only a guard that keeps the Cholesky factor defined on a degenerate
    /// record.
    fn default() -> Self {
        Self {
            delays: 1,
            degree: 2,
            lambda: 1e-6,
        }
    }
}

impl KoopmanSettings {
    /// Checks the degree and λ (the size needs n and m: [`lifted_len`](Self::lifted_len)).
    pub fn validate(&self) -> Result<(), KoopmanError> {
        if !(1..=MAX_DEGREE).contains(&self.degree) {
            return Err(KoopmanError::BadDegree(self.degree));
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return Err(KoopmanError::BadLambda(self.lambda));
        }
        Ok(())
    }

    /// The delay state's size n_x = m(d + 1) + n d (K1), `None` if it overflows.
    pub fn state_len(&self, channels: Channels, outputs: Outputs) -> Option<usize> {
        let d = self.delays;
        outputs
            .get()
            .checked_mul(d.checked_add(1)?)?
            .checked_add(channels.get().checked_mul(d)?)
    }

    /// The lifted size N = C(n_x + p, p) for n chambers and m tip coordinates, after
    /// [`validate`](Self::validate); [`KoopmanError::TooLarge`] beyond [`MAX_LIFTED`].
    pub fn lifted_len(&self, channels: Channels, outputs: Outputs) -> Result<usize, KoopmanError> {
        self.validate()?;
        let state = self.state_len(channels, outputs).unwrap_or(usize::MAX);
        let lifted = Lift::size(state, self.degree);
        if lifted > MAX_LIFTED {
            return Err(KoopmanError::TooLarge {
                lifted,
                state,
                degree: self.degree,
            });
        }
        Ok(lifted)
    }
}

/// Why a Koopman model cannot be identified (or a stored one is not consistent).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KoopmanError {
    /// Degree outside 1 to [`MAX_DEGREE`].
    #[error("lift degree p = {0} is not supported (1 to 6; 1 is linear DMDc)")]
    BadDegree(usize),
    /// Ridge parameter negative or not finite.
    #[error("ridge parameter {0} must be finite and ≥ 0")]
    BadLambda(f64),
    /// The lift would have more than [`MAX_LIFTED`] functions.
    #[error(
        "a degree-{degree} lift of the {state}-entry delay state has {lifted} functions (usize::MAX: overflow), more than {MAX_LIFTED}: use fewer delays or a lower degree"
    )]
    TooLarge {
        /// N = C(n_x + p, p), saturated at `usize::MAX`.
        lifted: usize,
        /// n_x (saturated at `usize::MAX`).
        state: usize,
        /// p.
        degree: usize,
    },
    /// No sample in the ranges.
    #[error("no sample in the training ranges")]
    NoSamples,
    /// A command with another chamber count than the first one of the ranges.
    #[error("sample {index}: {found} commanded chambers, the first training sample has {expected}")]
    ChannelMismatch {
        /// The sample's index.
        index: usize,
        /// Its chamber count.
        found: usize,
        /// The first sample's.
        expected: usize,
    },
    /// A value that is not finite in the training ranges (a dropout is `tip: None`, not NaN).
    #[error("sample {index}: the {what} is not finite (a missing tip is a dropout, `None`)")]
    NonFinite {
        /// The sample's index.
        index: usize,
        /// `"command"` or `"tip"`.
        what: &'static str,
    },
    /// Too few usable snapshot pairs.
    #[error(
        "{found} usable snapshot pairs (tips measured from k − d to k + 1, within one range) are too few for a model of {lifted} lifted functions: at least {needed} needed"
    )]
    TooFewPairs {
        /// Pairs found.
        found: usize,
        /// Pairs needed ([`PAIRS_PER_REGRESSOR`] × (N + n)).
        needed: usize,
        /// N.
        lifted: usize,
    },
    /// A signal that never varies cannot be normalised.
    #[error(
        "{what} is constant over the training pairs (standard deviation {std}): the excitation must vary every chamber and move the tip along every coordinate"
    )]
    ConstantSignal {
        /// Which signal (`tip x`, `input P2_cmd`).
        what: String,
        /// Its standard deviation.
        std: f64,
    },
    /// The regularised normal matrix is singular (or not finite).
    #[error(
        "the EDMDc normal matrix (Ω Ωᵀ + λI, {n}×{n}) is singular: the data do not excite the lifted state (a λ > 0 regularises it)"
    )]
    RankDeficient {
        /// Its size N + n.
        n: usize,
    },
    /// The eigenvalues of A did not converge.
    #[error("{0}")]
    Eigen(EigenError),
    /// A stored model whose parts do not fit together.
    #[error("inconsistent Koopman model: {0}")]
    BadModel(String),
}

/// The monomial lift ψ (K3): every monomial of total degree ≤ p in the n_x entries of x.
///
/// Order: graded by degree, the constant first (index 0), then the linear terms
/// `x_1 … x_{n_x}` (indices 1 to n_x, in the order of x); within degree k ≥ 2, the
/// products `x_{i_1} ⋯ x_{i_k}` with `i_1 ≤ … ≤ i_k` in lexicographic order of
/// `(i_1, …, i_k)` — equivalently, descending lexicographic order of the exponent vectors:
/// `x_1², x_1x_2, …, x_1x_{n_x}, x_2², x_2x_3, …`. (This is not the static map's
/// [`Basis`](super::static_map::Basis) order, which puts fewer distinct variables first.)
/// Each monomial is its parent — itself without its last factor, earlier in the order —
/// times one entry, so ψ is evaluated with one product per function.
///
/// ```
/// use softctl_core::identify::koopman::Lift;
/// let l = Lift::new(2, 2).unwrap();
/// assert_eq!(l.len(), 6); // C(2 + 2, 2)
/// let mut out = [0.0; 6];
/// l.eval_into(&[2.0, 3.0], &mut out);
/// assert_eq!(out, [1.0, 2.0, 3.0, 4.0, 6.0, 9.0]); // 1, x1, x2, x1², x1x2, x2²
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lift {
    state: usize,
    degree: usize,
    /// `parent[i]`: the monomial ψ_i is `ψ_parent[i] · x[var[i]]` (unused for i = 0).
    parent: Vec<u32>,
    var: Vec<u32>,
}

impl Lift {
    /// C(state + degree, degree), saturated at `usize::MAX`, without building the lift.
    pub fn size(state: usize, degree: usize) -> usize {
        // C(n + p, p) = Π_{i=1..p} (n + i) / i, each partial product an integer
        let mut c: u128 = 1;
        for i in 1..=degree as u128 {
            match c.checked_mul(state as u128 + i) {
                Some(v) => c = v / i,
                None => return usize::MAX,
            }
            if c > usize::MAX as u128 {
                return usize::MAX;
            }
        }
        c as usize
    }

    /// The lift of degree `degree` (1 to [`MAX_DEGREE`]) of `state` entries, at most
    /// [`MAX_LIFTED`] functions.
    pub fn new(state: usize, degree: usize) -> Result<Self, KoopmanError> {
        if !(1..=MAX_DEGREE).contains(&degree) {
            return Err(KoopmanError::BadDegree(degree));
        }
        let lifted = Self::size(state, degree);
        if lifted > MAX_LIFTED {
            return Err(KoopmanError::TooLarge {
                lifted,
                state,
                degree,
            });
        }
        let mut parent = Vec::with_capacity(lifted);
        let mut var = Vec::with_capacity(lifted);
        // the last (largest) variable index of each monomial: its children start there
        let mut last = Vec::with_capacity(lifted);
        parent.push(0);
        var.push(0);
        last.push(0);
        let mut previous = 0..1;
        for _ in 1..=degree {
            let start = parent.len();
            for q in previous {
                for v in last[q]..state {
                    parent.push(q as u32);
                    var.push(v as u32);
                    last.push(v);
                }
            }
            previous = start..parent.len();
        }
        debug_assert_eq!(parent.len(), lifted);
        Ok(Self {
            state,
            degree,
            parent,
            var,
        })
    }

    /// Number of functions N.
    pub fn len(&self) -> usize {
        self.parent.len()
    }

    /// Never: the constant is always there.
    pub fn is_empty(&self) -> bool {
        self.parent.is_empty()
    }

    /// n_x, the entries lifted.
    pub fn state_len(&self) -> usize {
        self.state
    }

    /// Degree p.
    pub fn degree(&self) -> usize {
        self.degree
    }

    /// ψ(x) into `out`.
    ///
    /// # Panics
    /// If `x` does not have [`state_len`](Self::state_len) entries or `out`
    /// [`len`](Self::len).
    pub fn eval_into(&self, x: &[f64], out: &mut [f64]) {
        assert_eq!(x.len(), self.state, "lift of a state of the wrong size");
        assert_eq!(
            out.len(),
            self.len(),
            "lift into a buffer of the wrong size"
        );
        out[0] = 1.0;
        for i in 1..out.len() {
            out[i] = out[self.parent[i] as usize] * x[self.var[i] as usize];
        }
    }

    /// ψ(x) (allocates; [`eval_into`](Self::eval_into) does not).
    pub fn eval(&self, x: &[f64]) -> DVector<f64> {
        let mut v = DVector::zeros(self.len());
        self.eval_into(x, v.as_mut_slice());
        v
    }

    /// The exponent vector (n_x entries) of each function, in order.
    pub fn exponents(&self) -> Vec<Vec<u32>> {
        (0..self.len())
            .map(|mut i| {
                let mut e = vec![0; self.state];
                while i != 0 {
                    e[self.var[i] as usize] += 1;
                    i = self.parent[i] as usize;
                }
                e
            })
            .collect()
    }
}

/// The identified lifted model (K4), with what is needed to lift a measured state and read
/// the tip out. Serialises whole (a model file can store it); deserialising checks that
/// the parts fit together ([`KoopmanModel::validate`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "StoredKoopmanModel")]
pub struct KoopmanModel {
    /// Delays, degree and λ it was fitted with.
    pub settings: KoopmanSettings,
    /// n.
    pub channels: Channels,
    /// m.
    pub outputs: Outputs,
    /// μ_y, mm (m).
    pub mu_y: DVector<f64>,
    /// s_y, mm (m).
    pub s_y: DVector<f64>,
    /// μ_u, kPa (n).
    pub mu_u: DVector<f64>,
    /// s_u, kPa (n).
    pub s_u: DVector<f64>,
    /// A, N × N (normalised coordinates; row 0 is `e_0ᵀ`).
    pub a: DMatrix<f64>,
    /// B, N × n (normalised coordinates).
    pub b: DMatrix<f64>,
    /// Snapshot pairs used.
    pub n_pairs: usize,
}

/// The serialised form of [`KoopmanModel`], checked before it becomes one.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StoredKoopmanModel {
    settings: KoopmanSettings,
    channels: Channels,
    outputs: Outputs,
    mu_y: DVector<f64>,
    s_y: DVector<f64>,
    mu_u: DVector<f64>,
    s_u: DVector<f64>,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    n_pairs: usize,
}

impl TryFrom<StoredKoopmanModel> for KoopmanModel {
    type Error = KoopmanError;

    fn try_from(s: StoredKoopmanModel) -> Result<Self, KoopmanError> {
        let m = Self {
            settings: s.settings,
            channels: s.channels,
            outputs: s.outputs,
            mu_y: s.mu_y,
            s_y: s.s_y,
            mu_u: s.mu_u,
            s_u: s.s_u,
            a: s.a,
            b: s.b,
            n_pairs: s.n_pairs,
        };
        m.validate()?;
        Ok(m)
    }
}

/// The normalisation (K2) on the stack.
struct Norm {
    m: usize,
    n: usize,
    mu_y: [f64; 3],
    inv_y: [f64; 3],
    mu_u: [f64; MAX_CHANNELS],
    inv_u: [f64; MAX_CHANNELS],
}

impl Norm {
    fn new(mu_y: &[f64], s_y: &[f64], mu_u: &[f64], s_u: &[f64]) -> Self {
        let mut n = Self {
            m: mu_y.len(),
            n: mu_u.len(),
            mu_y: [0.0; 3],
            inv_y: [0.0; 3],
            mu_u: [0.0; MAX_CHANNELS],
            inv_u: [0.0; MAX_CHANNELS],
        };
        for (c, (mu, s)) in mu_y.iter().zip(s_y).enumerate() {
            n.mu_y[c] = *mu;
            n.inv_y[c] = 1.0 / s;
        }
        for (j, (mu, s)) in mu_u.iter().zip(s_u).enumerate() {
            n.mu_u[j] = *mu;
            n.inv_u[j] = 1.0 / s;
        }
        n
    }

    /// ũ of a command (n values) into `out`.
    fn input(&self, u: &[f64], out: &mut [f64]) {
        for ((o, u), (mu, inv)) in out.iter_mut().zip(u).zip(self.mu_u.iter().zip(&self.inv_u)) {
            *o = (u - mu) * inv;
        }
    }
}

/// The tip's first m coordinates of a sample, when measured and finite.
fn tip(s: &Sample, m: usize) -> Option<Vector3<f64>> {
    s.tip.filter(|p| p.iter().take(m).all(|v| v.is_finite()))
}

/// Whether row `s` can be part of a delay state: tip measured and finite, command finite
/// with n chambers.
fn usable(s: &Sample, n: usize, m: usize) -> bool {
    tip(s, m).is_some() && s.command.len() == n && s.command.is_finite()
}

/// Number of consecutive usable rows ending at each index.
fn run_lengths(samples: &[Sample], n: usize, m: usize) -> Vec<usize> {
    let mut run = 0;
    samples
        .iter()
        .map(|s| {
            run = if usable(s, n, m) { run + 1 } else { 0 };
            run
        })
        .collect()
}

/// `range` clamped to the samples.
fn clamp(range: &Range<usize>, len: usize) -> Range<usize> {
    range.start.min(len)..range.end.min(len)
}

/// Indices k (within `range`) of the usable snapshot pairs (x_k, x_{k+1}): rows k − d to
/// k + 1 usable and inside the range.
fn pair_indices(runs: &[usize], d: usize, range: Range<usize>) -> impl Iterator<Item = usize> + '_ {
    let end = range.end.min(runs.len());
    (range.start.saturating_add(d)..end.saturating_sub(1)).filter(move |&k| runs[k + 1] >= d + 2)
}

/// Writes x̃_k (K1, K2) into `x` (n_x entries); the caller guarantees that rows k − d to k
/// are usable.
fn delay_state(samples: &[Sample], k: usize, d: usize, norm: &Norm, x: &mut [f64]) {
    let (m, n) = (norm.m, norm.n);
    for j in 0..=d {
        let p = samples[k - j].tip.unwrap_or_else(Vector3::zeros);
        for (c, xc) in x[m * j..m * (j + 1)].iter_mut().enumerate() {
            *xc = (p[c] - norm.mu_y[c]) * norm.inv_y[c];
        }
    }
    let base = m * (d + 1);
    for j in 1..=d {
        let start = base + n * (j - 1);
        norm.input(samples[k - j].command.as_slice(), &mut x[start..start + n]);
    }
}

/// Welford's running mean and sum of squared deviations of up to `L` signals.
struct Moments<const L: usize> {
    mean: [f64; L],
    m2: [f64; L],
}

impl<const L: usize> Moments<L> {
    fn new() -> Self {
        Self {
            mean: [0.0; L],
            m2: [0.0; L],
        }
    }

    fn push(&mut self, values: &[f64], count: usize) {
        let inv = 1.0 / count as f64;
        for ((v, mean), m2) in values.iter().zip(&mut self.mean).zip(&mut self.m2) {
            let d = v - *mean;
            *mean += d * inv;
            *m2 += d * (v - *mean);
        }
    }

    fn std(&self, i: usize, count: usize) -> f64 {
        (self.m2[i] / (count as f64 - 1.0)).sqrt()
    }
}

/// Identifies a Koopman model (K4) by EDMDc (K5) from the rows `ranges` of a record, for a
/// tip of `outputs` coordinates; n is the first training sample's chamber count.
///
/// Snapshot pairs lie within one range each and need the tip measured at every row from
/// k − d to k + 1. Two passes over them: the per-signal means and sample standard
/// deviations (K2), then the normal matrix `Ω Ωᵀ` (lower triangle) and `T Ωᵀ` in
/// normalised coordinates; memory is independent of the record length, and nothing is
/// allocated per pair. The fitted rows solve `(Ω Ωᵀ + λI) Gᵀ = (T Ωᵀ)ᵀ` by Cholesky; a
/// factor with a pivot below `(N + n) ε` of the largest diagonal entry counts as singular.
pub fn fit_koopman(
    samples: &[Sample],
    ranges: &[Range<usize>],
    outputs: Outputs,
    s: &KoopmanSettings,
) -> Result<KoopmanModel, KoopmanError> {
    s.validate()?;
    let len = samples.len();
    let first = ranges
        .iter()
        .map(|r| clamp(r, len))
        .find(|r| r.start < r.end)
        .ok_or(KoopmanError::NoSamples)?;
    let channels = samples[first.start].command.channels();
    let (n, m, d) = (channels.get(), outputs.get(), s.delays);
    let lifted = s.lifted_len(channels, outputs)?;
    let state = s.state_len(channels, outputs).unwrap_or(usize::MAX);
    let lift = Lift::new(state, s.degree)?;
    for r in ranges {
        for k in clamp(r, len) {
            let sm = &samples[k];
            if sm.command.len() != n {
                return Err(KoopmanError::ChannelMismatch {
                    index: k,
                    found: sm.command.len(),
                    expected: n,
                });
            }
            if !sm.command.is_finite() {
                return Err(KoopmanError::NonFinite {
                    index: k,
                    what: "command",
                });
            }
            if sm.tip.is_some() && tip(sm, m).is_none() {
                return Err(KoopmanError::NonFinite {
                    index: k,
                    what: "tip",
                });
            }
        }
    }
    let runs = run_lengths(samples, n, m);
    let pairs = || {
        ranges
            .iter()
            .flat_map(|r| pair_indices(&runs, d, clamp(r, len)))
    };
    let q = lifted + n;
    let needed = PAIRS_PER_REGRESSOR * q;

    // pass 1: per-signal moments of y_k and u_k over the pairs
    let mut my = Moments::<3>::new();
    let mut mu = Moments::<MAX_CHANNELS>::new();
    let mut count = 0usize;
    for k in pairs() {
        count += 1;
        let y = samples[k].tip.unwrap_or_else(Vector3::zeros);
        my.push(&y.as_slice()[..m], count);
        mu.push(samples[k].command.as_slice(), count);
    }
    if count < needed {
        return Err(KoopmanError::TooFewPairs {
            found: count,
            needed,
            lifted,
        });
    }
    let s_y: Vec<f64> = (0..m).map(|c| my.std(c, count)).collect();
    let s_u: Vec<f64> = (0..n).map(|j| mu.std(j, count)).collect();
    for (c, &sd) in s_y.iter().enumerate() {
        if sd.is_nan() || sd <= 1e-9 * my.mean[c].abs().max(1.0) {
            return Err(KoopmanError::ConstantSignal {
                what: format!("tip {}", ["x", "y", "z"][c]),
                std: sd,
            });
        }
    }
    for (j, &sd) in s_u.iter().enumerate() {
        if sd.is_nan() || sd <= 1e-9 * mu.mean[j].abs().max(1.0) {
            return Err(KoopmanError::ConstantSignal {
                what: format!("input P{}_cmd", j + 1),
                std: sd,
            });
        }
    }
    let norm = Norm::new(&my.mean[..m], &s_y, &mu.mean[..n], &s_u);

    // the rows of (K4) that are fitted: the current tip and the monomials of degree ≥ 2
    let fitted: Vec<usize> = (1..=m).chain(1 + state..lifted).collect();
    let nf = fitted.len();

    // pass 2: Ω Ωᵀ (lower triangle) and T Ωᵀ on flat buffers
    let mut gram_flat = vec![0.0; q * q];
    let mut cross_flat = vec![0.0; nf * q];
    let mut omega = vec![0.0; q];
    let mut x = vec![0.0; state];
    let mut psi_next = vec![0.0; lifted];
    for k in pairs() {
        delay_state(samples, k, d, &norm, &mut x);
        lift.eval_into(&x, &mut omega[..lifted]);
        norm.input(samples[k].command.as_slice(), &mut omega[lifted..]);
        delay_state(samples, k + 1, d, &norm, &mut x);
        lift.eval_into(&x, &mut psi_next);
        for i in 0..q {
            let oi = omega[i];
            for (g, oj) in gram_flat[i * q..=i * q + i].iter_mut().zip(&omega) {
                *g += oi * oj;
            }
        }
        for (row, &r) in cross_flat.chunks_exact_mut(q).zip(&fitted) {
            let t = psi_next[r];
            for (c, oj) in row.iter_mut().zip(&omega) {
                *c += t * oj;
            }
        }
    }
    let mut gram = DMatrix::<f64>::from_fn(q, q, |i, j| {
        if j <= i {
            gram_flat[i * q + j]
        } else {
            gram_flat[j * q + i]
        }
    });
    for i in 0..q {
        gram[(i, i)] += s.lambda;
    }
    let singular = KoopmanError::RankDeficient { n: q };
    if !gram.iter().all(|v| v.is_finite()) {
        return Err(singular);
    }
    let max_diag = gram.diagonal().max();
    let chol = gram.cholesky().ok_or(singular.clone())?;
    let floor = q as f64 * f64::EPSILON * max_diag;
    if chol
        .l_dirty()
        .diagonal()
        .iter()
        .any(|l| l.is_nan() || l * l <= floor)
    {
        return Err(singular);
    }
    let cross = DMatrix::<f64>::from_fn(q, nf, |i, j| cross_flat[j * q + i]);
    // (Ω Ωᵀ + λI) Gᵀ = (T Ωᵀ)ᵀ
    let gt = chol.solve(&cross);
    if !gt.iter().all(|v| v.is_finite()) {
        return Err(singular);
    }

    let mut a = DMatrix::<f64>::zeros(lifted, lifted);
    let mut b = DMatrix::<f64>::zeros(lifted, n);
    // fixed rows: the constant, and the delay shifts (Bruder et al.'s delay constraint)
    a[(0, 0)] = 1.0;
    for j in 1..=d {
        for c in 0..m {
            a[(1 + m * j + c, 1 + m * (j - 1) + c)] = 1.0;
        }
    }
    let base_u = 1 + m * (d + 1);
    if d >= 1 {
        for c in 0..n {
            b[(base_u + c, c)] = 1.0;
        }
    }
    for j in 2..=d {
        for c in 0..n {
            a[(base_u + n * (j - 1) + c, base_u + n * (j - 2) + c)] = 1.0;
        }
    }
    for (i, &r) in fitted.iter().enumerate() {
        for col in 0..lifted {
            a[(r, col)] = gt[(col, i)];
        }
        for col in 0..n {
            b[(r, col)] = gt[(lifted + col, i)];
        }
    }
    Ok(KoopmanModel {
        settings: *s,
        channels,
        outputs,
        mu_y: DVector::from_column_slice(&my.mean[..m]),
        s_y: DVector::from_vec(s_y),
        mu_u: DVector::from_column_slice(&mu.mean[..n]),
        s_u: DVector::from_vec(s_u),
        a,
        b,
        n_pairs: count,
    })
}

/// Whether a row is exactly `e_0ᵀ`: (K4) sets it so, and a stored model must keep it.
#[allow(clippy::float_cmp)] // an exact structural value, not a computed one
fn is_constant_row(mut row: impl Iterator<Item = f64>) -> bool {
    row.next() == Some(1.0) && row.all(|v| v == 0.0)
}

/// Per-axis sums of squared errors.
#[derive(Default)]
struct Errors {
    se: [f64; 3],
    count: usize,
}

impl Errors {
    fn push(&mut self, e: &Vector3<f64>, m: usize) {
        for (s, v) in self.se.iter_mut().zip(e.iter()).take(m) {
            *s += v * v;
        }
        self.count += 1;
    }

    /// The RMSE; `diverged` makes it +∞ (never NaN).
    fn rmse(&self, m: usize, diverged: bool) -> Rmse {
        let c = self.count.max(1) as f64;
        let axis = Vector3::from_fn(|j, _| match (j < m, diverged) {
            (false, _) => 0.0,
            (true, true) => f64::INFINITY,
            (true, false) => (self.se[j] / c).sqrt(),
        });
        Rmse {
            axis,
            total: (axis.x * axis.x + axis.y * axis.y + axis.z * axis.z).sqrt(),
        }
    }
}

impl KoopmanModel {
    /// N, the lifted size.
    pub fn lifted_len(&self) -> usize {
        self.a.nrows()
    }

    /// n_x, the delay state's size (K1).
    pub fn state_len(&self) -> usize {
        self.settings
            .state_len(self.channels, self.outputs)
            .unwrap_or(usize::MAX)
    }

    /// The lift ψ of this model (rebuilt from the settings: it is not stored).
    pub fn lift(&self) -> Result<Lift, KoopmanError> {
        Lift::new(self.state_len(), self.settings.degree)
    }

    /// Checks that the parts fit together: settings valid, A N × N and B N × n for the lift
    /// of the settings, row 0 of A and B the constant's, normalisation of m and n entries,
    /// standard deviations positive, everything finite.
    pub fn validate(&self) -> Result<(), KoopmanError> {
        let bad = |s: String| Err(KoopmanError::BadModel(s));
        let lifted = self.settings.lifted_len(self.channels, self.outputs)?;
        let (n, m) = (self.channels.get(), self.outputs.get());
        if self.a.shape() != (lifted, lifted) || self.b.shape() != (lifted, n) {
            return bad(format!(
                "A is {:?} and B {:?}, the lift needs ({lifted}, {lifted}) and ({lifted}, {n})",
                self.a.shape(),
                self.b.shape()
            ));
        }
        if self.mu_y.len() != m
            || self.s_y.len() != m
            || self.mu_u.len() != n
            || self.s_u.len() != n
        {
            return bad(format!(
                "the normalisation has {}/{} tip and {}/{} input entries, expected {m} and {n}",
                self.mu_y.len(),
                self.s_y.len(),
                self.mu_u.len(),
                self.s_u.len()
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(self.a.as_slice())
            && finite(self.b.as_slice())
            && finite(self.mu_y.as_slice())
            && finite(self.mu_u.as_slice()))
        {
            return bad("a value is not finite".into());
        }
        if !self
            .s_y
            .iter()
            .chain(self.s_u.iter())
            .all(|s| s.is_finite() && *s > 0.0)
        {
            return bad("a standard deviation is not positive and finite".into());
        }
        let constant_row = is_constant_row(self.a.row(0).iter().copied())
            && self.b.row(0).iter().all(|v| *v == 0.0);
        if !constant_row {
            return bad("row 0 of A, B is not the constant's (e_0ᵀ, 0)".into());
        }
        Ok(())
    }

    /// Eigenvalues of A without its constant mode: A is block lower triangular with
    /// `A_00 = 1` (the constant observable is invariant), so its spectrum is {1} ∪ that of
    /// `A[1.., 1..]`, and only the latter says anything about the dynamics.
    pub fn eigenvalues(&self) -> Result<Vec<Complex<f64>>, KoopmanError> {
        let k = self.a.nrows().saturating_sub(1);
        let dynamics = self.a.view((1, 1), (k, k)).into_owned();
        crate::linalg::eigenvalues(&dynamics).map_err(KoopmanError::Eigen)
    }

    /// Spectral radius of the lifted dynamics ([`eigenvalues`](Self::eigenvalues): A
    /// without the constant's eigenvalue 1).
    pub fn spectral_radius(&self) -> Result<f64, KoopmanError> {
        Ok(self
            .eigenvalues()?
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max))
    }

    fn norm(&self) -> Norm {
        Norm::new(
            self.mu_y.as_slice(),
            self.s_y.as_slice(),
            self.mu_u.as_slice(),
            self.s_u.as_slice(),
        )
    }

    /// ψ(x̃_k) of the measured delay state at row k (K1-K3), `None` unless rows k − d to
    /// k are usable (tip measured, command of n chambers, all finite). For a caller that
    /// starts a simulation or an MPC from a record.
    pub fn lifted_state(&self, samples: &[Sample], k: usize) -> Option<DVector<f64>> {
        let (n, m, d) = (
            self.channels.get(),
            self.outputs.get(),
            self.settings.delays,
        );
        let lift = self.lift().ok()?;
        if k < d || k >= samples.len() || !samples[k - d..=k].iter().all(|s| usable(s, n, m)) {
            return None;
        }
        let mut x = vec![0.0; self.state_len()];
        delay_state(samples, k, d, &self.norm(), &mut x);
        Some(lift.eval(&x))
    }

    /// One step of (K4) in the lifted space: `A ψ + B ũ` for the command `u` (kPa, n).
    /// Allocates the result (for a caller's loop; [`prediction_errors`](Self::prediction_errors)
    /// steps in place).
    ///
    /// # Panics
    /// If `psi` does not have N entries or `u` n.
    pub fn step(&self, psi: &DVector<f64>, u: &[f64]) -> DVector<f64> {
        assert_eq!(u.len(), self.channels.get(), "command of the wrong size");
        let mut un = [0.0; MAX_CHANNELS];
        self.norm().input(u, &mut un);
        let mut next = &self.a * psi;
        for (j, uj) in un.iter().take(u.len()).enumerate() {
            next.axpy(*uj, &self.b.column(j), 1.0);
        }
        next
    }

    /// The tip read out of a lifted state (K6), mm (z = 0 when planar).
    ///
    /// # Panics
    /// If `psi` has fewer than m + 1 entries.
    pub fn output(&self, psi: &[f64]) -> Vector3<f64> {
        let m = self.outputs.get();
        Vector3::from_fn(|c, _| {
            if c < m {
                self.mu_y[c] + self.s_y[c] * psi[1 + c]
            } else {
                0.0
            }
        })
    }

    /// Prediction errors on `ranges` of a record (normally rows not used for fitting), each
    /// range predicted on its own, the errors pooled:
    ///
    /// - `one_step`: `ŷ_{k+1} = C (A ψ(x̃_k) + B ũ_k)` from every measured delay state x_k
    ///   whose next tip is measured;
    /// - `open_loop`: from the first measured x_k of each range, `ψ ← A ψ + B ũ_j` with the
    ///   recorded commands (through dropouts), `ŷ_{j+1} = C ψ`, compared with every measured
    ///   tip; a command that is not finite (or of another n) ends the run, and the next
    ///   measured state starts another;
    /// - `static_only`: a Koopman model has no static map; this baseline is persistence,
    ///   `ŷ_{k+1} = y_k`, on the same comparisons as `one_step` — what any dynamic model
    ///   must beat one step ahead;
    /// - `samples`: the one-step comparisons.
    ///
    /// Tips that are not finite count as dropouts. If the open-loop state leaves the finite
    /// numbers (an unstable model), `open_loop` is +∞ on every axis; no field is ever NaN.
    /// A model that fails [`validate`](Self::validate) predicts nothing: every RMSE +∞,
    /// `samples` 0.
    pub fn prediction_errors(
        &self,
        samples: &[Sample],
        ranges: &[Range<usize>],
    ) -> PredictionErrors {
        let (n, m, d) = (
            self.channels.get(),
            self.outputs.get(),
            self.settings.delays,
        );
        let lift = match self.validate().and_then(|_| self.lift()) {
            Ok(l) => l,
            Err(_) => {
                let inf = Errors::default().rmse(m, true);
                return PredictionErrors {
                    static_only: inf,
                    one_step: inf,
                    open_loop: inf,
                    samples: 0,
                };
            }
        };
        let norm = self.norm();
        let lifted = self.lifted_len();
        let runs = run_lengths(samples, n, m);
        let mut x = vec![0.0; lift.state_len()];
        let mut psi = vec![0.0; lifted];
        let mut open = DVector::<f64>::zeros(lifted);
        let mut next = DVector::<f64>::zeros(lifted);
        let mut un = [0.0; MAX_CHANNELS];
        let (mut e_static, mut e_one, mut e_open) =
            (Errors::default(), Errors::default(), Errors::default());
        let mut diverged = false;
        for range in ranges {
            let r = clamp(range, samples.len());
            // the open loop runs (`open_active`) from the first measured state, stops at a
            // bad command until the next one, and for good (`open_done`) on divergence
            let mut open_active = false;
            let mut open_done = false;
            for k in r.clone() {
                if k + 1 >= r.end {
                    break;
                }
                let command_ok = samples[k].command.len() == n && samples[k].command.is_finite();
                if command_ok {
                    norm.input(samples[k].command.as_slice(), &mut un[..n]);
                }
                if k >= r.start + d && runs[k] > d {
                    delay_state(samples, k, d, &norm, &mut x);
                    lift.eval_into(&x, &mut psi);
                    if !open_active && !open_done {
                        open.copy_from_slice(&psi);
                        open_active = true;
                    }
                    if let (Some(y1), Some(y0)) = (tip(&samples[k + 1], m), tip(&samples[k], m)) {
                        let yhat = Vector3::from_fn(|c, _| {
                            if c >= m {
                                return 0.0;
                            }
                            let row = 1 + c;
                            let lin: f64 = (0..lifted).map(|j| self.a[(row, j)] * psi[j]).sum();
                            let inp: f64 = (0..n).map(|j| self.b[(row, j)] * un[j]).sum();
                            self.mu_y[c] + self.s_y[c] * (lin + inp)
                        });
                        e_one.push(&(y1 - yhat), m);
                        e_static.push(&(y1 - y0), m);
                    }
                }
                if open_active {
                    if !command_ok {
                        open_active = false;
                        continue;
                    }
                    next.gemv(1.0, &self.a, &open, 0.0);
                    for (j, uj) in un.iter().take(n).enumerate() {
                        next.axpy(*uj, &self.b.column(j), 1.0);
                    }
                    std::mem::swap(&mut open, &mut next);
                    if !open.iter().all(|v| v.is_finite()) {
                        diverged = true;
                        open_active = false;
                        open_done = true;
                        continue;
                    }
                    if let Some(y1) = tip(&samples[k + 1], m) {
                        e_open.push(&(y1 - self.output(open.as_slice())), m);
                    }
                }
            }
        }
        PredictionErrors {
            static_only: e_static.rmse(m, false),
            one_step: e_one.rmse(m, false),
            open_loop: e_open.rmse(m, diverged),
            samples: e_one.count,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chambers::Pressures;

    #[test]
    fn lift_order_and_size() {
        let l = Lift::new(3, 2).unwrap();
        assert_eq!(l.len(), 10);
        let e = l.exponents();
        assert_eq!(e[0], [0, 0, 0]);
        assert_eq!(e[1..4], [[1, 0, 0], [0, 1, 0], [0, 0, 1]]);
        assert_eq!(
            e[4..],
            [
                [2, 0, 0],
                [1, 1, 0],
                [1, 0, 1],
                [0, 2, 0],
                [0, 1, 1],
                [0, 0, 2]
            ]
        );
        assert_eq!(Lift::size(9, 2), 55);
        assert_eq!(Lift::size(usize::MAX, 3), usize::MAX);
        assert!(matches!(
            Lift::new(30, 3),
            Err(KoopmanError::TooLarge { lifted: 5456, .. })
        ));
        assert_eq!(Lift::new(3, 0), Err(KoopmanError::BadDegree(0)));
    }

    #[test]
    fn default_settings_are_small() {
        let s = KoopmanSettings::default();
        assert_eq!(s.lifted_len(Channels::THREE, Outputs::SPATIAL), Ok(55));
        assert_eq!(s.lifted_len(Channels::THREE, Outputs::PLANAR), Ok(36));
        let huge = KoopmanSettings {
            delays: usize::MAX,
            ..s
        };
        assert!(matches!(
            huge.lifted_len(Channels::THREE, Outputs::SPATIAL),
            Err(KoopmanError::TooLarge {
                lifted: usize::MAX,
                ..
            })
        ));
    }

    #[test]
    fn pairs_need_every_tip_of_the_window_inside_the_range() {
        let sample = |tip: bool| Sample {
            t: 0.0,
            command: Pressures::three([1.0, 2.0, 3.0]),
            pressure: None,
            tip: tip.then(Vector3::zeros),
        };
        // rows 0..10, a dropout at 5
        let samples: Vec<Sample> = (0..10).map(|k| sample(k != 5)).collect();
        let runs = run_lengths(&samples, 3, 3);
        let got: Vec<usize> = pair_indices(&runs, 1, 0..10).collect();
        // k − 1, k, k + 1 measured: k = 1, 2, 3 and 7, 8
        assert_eq!(got, [1, 2, 3, 7, 8]);
        let got: Vec<usize> = pair_indices(&runs, 1, 2..9).collect();
        assert_eq!(got, [3, 7]);
        // a range that is empty (start past its end) has none
        let backwards = Range { start: 9, end: 4 };
        assert_eq!(pair_indices(&runs, 1, backwards).count(), 0);
    }
}
