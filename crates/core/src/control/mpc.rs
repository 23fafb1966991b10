//! Model-predictive control on the learned model: beyond Kumar & Barth (the
//! paper stops at the task-space PI and names predictive control as a next step). The
//! derivation, the choices and the measurements are in docs/mpc.md.
//!
//! Every period k the controller solves, for the next N commands `P_{k..k+N−1}`, a
//! quadratic program built from the two halves of the learned model: the static map
//! linearised about the feedforward of the previewed references, and the EDMDc residual
//! dynamics propagated from the measured residual history. Only the first command is sent.
//!
//! Any actuator softctl models: n = 1..=[`MAX_CHANNELS`](crate::chambers::MAX_CHANNELS)
//! chambers and a tip of m = 2 (planar) or 3 coordinates. The period's kernels are written
//! once over `const N = n` (entered through [`with_channels!`](crate::with_channels), as
//! the PI's are), so n = 3 runs the same fixed-size arithmetic as before other n existed;
//! tip-frame quantities stay 3-vectors (a planar model's z rows are zero and the z of its
//! references and measurements is ignored), the stacked ones have m rows per period.
//!
//! | symbol | meaning | shape / unit |
//! |---|---|---|
//! | `N` | horizon (default 15 periods, 0.3 s at 50 Hz) | – |
//! | `f(P)` | the static map `Wᵀ Θ(P/P_max)`, eq. (1) | m, mm |
//! | `P_FF,j` | feedforward of the reference one period after decision j, eq. (6): `f(P_FF,j) ≈ p_ref,k+j+1` | n, kPa |
//! | `J_j` | `∂f/∂P` at `P_FF,j` (analytic, [`StaticMap::predict_with_jacobian`]) | m × n, mm/kPa |
//! | `r_k` | residual `p_k − f(P_k)`, eq. (7), `P_k` the command sent after `p_k` was measured | m, mm |
//! | `F_l` | block l of `C S_z A S_z⁻¹`: the residual model in mm, eq. (9)-(10) | m × m |
//! | `H` | `C S_z B S_u⁻¹` (the literal M of Section III-C) | m × n, mm/kPa |
//! | `c` | `C μ_z' − Σ F_l μ_z,l − H μ_u`: the model's intercept in mm | m, mm |
//! | `d̂` | disturbance: the persistent one-step prediction error | m, mm |
//! | `δ_j` | decision `P_{k+j} − P_FF,j` | n, kPa |
//! | `Γ` | sensitivity of the predicted measurements to δ (block lower triangular) | mN × nN, mm/kPa |
//! | `λ_ΔP`, `λ_FF` | input smoothing and feedforward weights, on `P/P_max` as in eq. (6) | mm² |
//! | `r` | rate limit | kPa/s |
//!
//! **Prediction (the causal reading of the residual model, docs/stability.md).** The model
//! `z_{k+1} = A z_k + B u_k` (eq. 9, normalised by eq. 10) was fitted on a staircase whose
//! command holds for many periods, so what it predicts is the next measurement's residual
//! against the *current* command, `p_{k+1} − f(P_k)`; the history then restarts from the
//! next command, `z_{k+1} = [p_{k+1} − f(P_{k+1}); z_k shifted]`. In millimetres, with the
//! first m rows of eq. (9) only (the rest of the lifted state is the shift):
//!
//! ```text
//! p̂_{k+j+1} = f(P_{k+j}) + Σ_{l=0..t_r} F_l r̂_{k+j−l} + H P_{k+j} + c + d̂        (a)
//! r̂_{k+m}   = p̂_{k+m} − f(P_{k+m})      m ≥ 0, p̂_k = p_k (the measurement)          (b)
//! r̂_{k−l}   = r_{k−l}                   l ≥ 1, from past measurements and sent commands
//! ```
//!
//! which is eq. (12) of the paper, `p̂_{k+1} = p_FF + C ẑ_{k+1}`, with the static part taken
//! at the command that acts. Linearised about `P_FF` (`f(P_FF,j + δ_j) ≈ f(P_FF,j) + J_j δ_j`;
//! everything else is already affine), the predicted measurements are
//! `p̂ = p̄ + Γ δ`: `p̄` is (a)-(b) run at `δ = 0` with the exact map, and
//!
//! ```text
//! Γ_{j+1,i} = (J_j + H)[i = j] + Σ_{l=0..min(j, t_r)} F_l (Γ_{j−l,i} − J_{j−l}[i = j − l]),   Γ_{0,i} = 0   (c)
//! ```
//!
//! (the same equations as the stability analysis' δp_{k+1} = J δP_k + C(A_p δz_k + B_p δP_k)).
//!
//! **Disturbance (offset-free).** A small observer on a constant disturbance at the model's
//! one-step prediction: `d̂_k = d̂_{k−1} + L (p_k − p̂_{k|k−1})`, where `p̂_{k|k−1}` is (a) at
//! j = 0 evaluated at the previous period with the command actually sent (it includes
//! `d̂_{k−1}`). With L = 1 this is exactly "the last measurement minus its one-step
//! prediction" by the model alone. `d̂` is held constant over the horizon and enters every
//! step of (a), so the predicted residual history carries it as the measured one does: at a
//! steady state the prediction is stationary and equal to the measurement, which is what
//! makes the loop offset-free (an output offset added after a clean model propagation would
//! not be stationary: the clean prediction drifts to the model's own equilibrium residual).
//! The default L = 0.1 filters: the identified residual model is close to an integrator
//! (Σ F_l ≈ 0.93 I), so a one-step error held over the horizon is extrapolated up to
//! N-fold, and with L = 1 the measurement noise alone makes the loop oscillate on the
//! default simulated unit (docs/mpc.md).
//!
//! **Cost and constraints.** With `p_ref,k+m` the previewed references and `P_{k−1}` the
//! last command sent,
//!
//! ```text
//! min_δ  Σ_{m=1..N} ‖p̂_{k+m} − p_ref,k+m‖² + (λ_ΔP/P_max²) Σ_{j=0..N−1} ‖P_{k+j} − P_{k+j−1}‖²
//!                                          + (λ_FF/P_max²) Σ_{j=0..N−1} ‖P_{k+j} − P_FF,j‖²
//! s.t.   0 ≤ P_FF,j + δ_j ≤ P_max,   |P_{k+j} − P_{k+j−1}| ≤ r·dt   (per chamber)
//! ```
//!
//! With more chambers than tip coordinates (n > m) the cost has one more term,
//! `w_N Σ_j δ_jᵀ (I − J_j⁺ J_j) δ_j` with `w_N = w_Δ/N²`: the departure in J_j's null
//! space moves no tip, and with λ_FF alone it would return in λ_ΔP/λ_FF periods (a mode at
//! ρ ≈ 1); with w_N it returns within the horizon (docs/mpc.md, "Redundant chambers").
//!
//! Condensed: with `ΔP = D δ + b` (D block-bidiagonal with I and −I; `b_0 = P_FF,0 − P_{k−1}`,
//! `b_j = P_FF,j − P_FF,j−1`) it is the dense QP `min ½δᵀQδ + qᵀδ`,
//! `Q = ΓᵀΓ + w_Δ DᵀD + w_F I`, `q = Γᵀ(p̄ − p_ref) + w_Δ Dᵀb` (`w = λ/P_max²`), with
//! `4nN` linear inequalities `[I; −I; D; −D] δ ≤ [P_max − P_FF; P_FF; r dt − b; r dt + b]`.
//! It is always feasible (`P_{k+j} = P_{k−1}` satisfies everything, since the last command is
//! within `[0, P_max]`).
//!
//! **Solver.** [clarabel](https://docs.rs/clarabel)'s interior-point method. The problem's
//! structure (P's dense upper triangle, A's constant pattern) is built once at construction;
//! every period only the values of Q, q and the bounds are overwritten (`update_P`,
//! `update_q`, `update_b`: no new allocation of the problem data). Clarabel has no warm start
//! (an interior-point method restarts from its own central point), so none is used.
//!
//! **Command.** `P_k = P_FF,0 + δ_0*`, then clamped into `[0, P_max] ∩ [P_{k−1} ± r dt]` (the
//! interior-point solution satisfies the constraints to ~1e-8; the clamp makes them exact).
//! If the QP ends in any status but solved or almost solved, or its data or solution is not
//! finite, the command is the feedforward `P_FF,0` clamped into the same set: never a NaN,
//! always within the limits. A missing measurement is replaced by its prediction
//! `p̂_{k|k−1}` (open loop, no disturbance update that period).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT::NonnegativeConeT,
};
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::chambers::{Channels, Pressures};
use crate::control::controller::{ControlOutput, FeedforwardSolver, TrackingController};
use crate::identify::residual::ResidualModel;
use crate::identify::static_map::StaticMap;
use crate::runtime::plant::PressureCommand;

/// The default horizon N, periods (0.3 s at 50 Hz).
pub const DEFAULT_HORIZON: usize = 15;

/// Settings of an [`Mpc`]. The defaults are tuned on the default simulated unit
/// (docs/mpc.md: a grid over N, λ_ΔP, L and λ_FF on noise seed 0, scored on the 100 mm/s
/// helix and lemniscate; the evaluation seeds 1-3 were not used).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MpcConfig {
    /// Horizon N, periods (1-50; 10-25 at 50 Hz is the useful range).
    pub horizon: usize,
    /// λ_ΔP, weight of the command changes `‖ΔP/P_max‖²`, mm² (the tracking error has
    /// weight 1 per mm²).
    pub lambda_dp: f64,
    /// λ_FF, weight of the departure from the feedforward `‖(P − P_FF)/P_max‖²`, mm².
    pub lambda_ff: f64,
    /// Rate limit r, kPa/s per chamber: `|P_{k+j} − P_{k+j−1}| ≤ r·dt`.
    pub rate_limit: f64,
    /// Gain L of the disturbance observer in `(0, 1]` (1: the last one-step error).
    pub observer_gain: f64,
    /// Pressure limit, kPa.
    pub p_max: f64,
    /// Interior-point iterations at most per QP (clarabel's `max_iter`).
    pub max_iter: u32,
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            horizon: DEFAULT_HORIZON,
            lambda_dp: 3e4,
            lambda_ff: 0.1,
            rate_limit: 2000.0,
            observer_gain: 0.1,
            p_max: crate::P_MAX_KPA,
            max_iter: 50,
        }
    }
}

/// Why an [`Mpc`] cannot be built.
#[derive(Debug, Clone, thiserror::Error)]
pub enum MpcError {
    /// A setting is out of its range.
    #[error("MPC setting {name} = {value} is out of range ({range})")]
    BadSetting {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The admissible range.
        range: &'static str,
    },
    /// Clarabel refused the problem structure (a bug if it ever happens: the structure is
    /// fixed by the horizon alone). Clarabel's error is the source, in an `Arc` so the
    /// error stays `Clone`.
    #[error("the QP solver refused the problem structure: {0}")]
    Setup(#[source] std::sync::Arc<clarabel::solver::SolverError>),
    /// A static map and a residual model the MPC cannot plan with: a tip of other than 2
    /// or 3 coordinates, or a map and a model that disagree on n or m (or a residual model
    /// whose arrays disagree with each other, reported as 0 tip coordinates).
    #[error(
        "the MPC needs a static map and a residual model of the same actuator with 2 or 3 tip coordinates; the map has {map_channels} chambers and {map_outputs} tip coordinates, the residual model {channels} chambers and {outputs} tip coordinates"
    )]
    Dimensions {
        /// The map's n.
        map_channels: usize,
        /// The map's m.
        map_outputs: usize,
        /// The residual model's n.
        channels: usize,
        /// The residual model's m (0: its arrays are inconsistent).
        outputs: usize,
    },
}

impl MpcConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), MpcError> {
        let check = |name, value: f64, ok: bool, range| {
            if ok {
                Ok(())
            } else {
                Err(MpcError::BadSetting { name, value, range })
            }
        };
        check(
            "horizon",
            self.horizon as f64,
            (1..=50).contains(&self.horizon),
            "1 to 50",
        )?;
        for (name, v) in [("lambda_dp", self.lambda_dp), ("lambda_ff", self.lambda_ff)] {
            check(name, v, v.is_finite() && v >= 0.0, "finite, ≥ 0")?;
        }
        check(
            "rate_limit",
            self.rate_limit,
            self.rate_limit > 0.0 && !self.rate_limit.is_nan(),
            "> 0 kPa/s",
        )?;
        check(
            "observer_gain",
            self.observer_gain,
            self.observer_gain > 0.0 && self.observer_gain <= 1.0,
            "(0, 1]",
        )?;
        check(
            "p_max",
            self.p_max,
            self.p_max.is_finite() && self.p_max > 0.0,
            "finite, > 0 kPa",
        )?;
        check(
            "max_iter",
            f64::from(self.max_iter),
            self.max_iter >= 1,
            "≥ 1",
        )
    }
}

/// Counters of the QP solves, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MpcStats {
    /// Periods run.
    pub steps: usize,
    /// QPs handed to the solver.
    pub solves: usize,
    /// Periods that sent the clamped feedforward instead of a QP solution.
    pub fallbacks: usize,
    /// Interior-point iterations of the last solve.
    pub last_iterations: u32,
    /// The most interior-point iterations any solve took (a deterministic measure of the
    /// worst period's work, unlike its wall time).
    pub max_iterations: u32,
    /// Whether the last period's command came from a solved QP.
    pub last_solved: bool,
}

/// The residual model's first m rows in millimetres and kilopascals: what (a) needs, held
/// in the tip frame (3 rows; a planar model's z row and column are zero, as a planar map's
/// z row is).
#[derive(Debug, Clone, PartialEq)]
struct ResidualRows {
    /// m, the tip coordinates the model has (2 or 3).
    outputs: usize,
    /// F_0 … F_{t_r} (m × m, zero-padded to 3 × 3).
    f: Vec<Matrix3<f64>>,
    /// H = C S_z B S_u⁻¹ (m × n, zero-padded to 3 × n).
    h: DMatrix<f64>,
    /// The intercept c (z = 0 when planar).
    c: Vector3<f64>,
}

impl ResidualRows {
    /// The rows of `m`, whose shapes [`Mpc::new`] has checked (m ∈ {2, 3}, n the map's).
    fn of(m: &ResidualModel) -> Self {
        let k = m.outputs();
        let nz = m.n_z();
        let f: Vec<Matrix3<f64>> = (0..=m.history)
            .map(|l| {
                Matrix3::from_fn(|i, j| {
                    if i < k && j < k {
                        m.s_z[i] * m.a[(i, k * l + j)] / m.s_z[k * l + j]
                    } else {
                        0.0
                    }
                })
            })
            .collect();
        let h = DMatrix::from_fn(3, m.channels(), |i, j| {
            if i < k {
                m.s_z[i] * m.b[(i, j)] / m.s_u[j]
            } else {
                0.0
            }
        });
        let channels = Channels::new(m.channels()).unwrap_or(Channels::THREE);
        let h_mu = crate::with_channels!(channels, N => {
            h.fixed_view::<3, N>(0, 0).into_owned() * SVector::<f64, N>::from_fn(|j, _| m.mu_u[j])
        });
        let mut c = Vector3::from_fn(|i, _| if i < k { m.mu_z_next[i] } else { 0.0 }) - h_mu;
        for col in 0..nz {
            let (l, j) = (col / k, col % k);
            for i in 0..k {
                c[i] -= f[l][(i, j)] * m.mu_z[col];
            }
        }
        Self {
            outputs: k,
            f,
            h,
            c,
        }
    }
}

/// Model-predictive control on the learned model (module docs, docs/mpc.md).
///
/// ```
/// use nalgebra::{DMatrix, DVector, Vector3};
/// use softctl_core::control::controller::TrackingController;
/// use softctl_core::control::inversion::RealTimeInverter;
/// use softctl_core::control::mpc::{Mpc, MpcConfig};
/// use softctl_core::identify::residual::ResidualModel;
/// use softctl_core::identify::static_map::{Basis, StaticMap};
///
/// // a linear map p = p0 + G u and a first-order residual r_{k+1} = 0.7 r_k
/// let w = DMatrix::from_row_slice(4, 3, &[
///     0.0, 0.0, 180.0,
///     0.0, 100.0, 30.0,
///     -87.0, -50.0, 30.0,
///     87.0, -50.0, 30.0,
/// ]);
/// let map = StaticMap { basis: Basis::new(softctl_core::chambers::Channels::THREE, 1), w, p_max: 241.0 };
/// let residual = ResidualModel {
///     history: 0,
///     a: DMatrix::identity(3, 3) * 0.7,
///     b: DMatrix::zeros(3, 3),
///     mu_z: DVector::zeros(3),
///     mu_z_next: DVector::zeros(3),
///     s_z: DVector::repeat(3, 1.0),
///     mu_u: DVector::zeros(3),
///     s_u: DVector::repeat(3, 1.0),
///     lambda: 0.0,
///     n_snapshots: 0,
/// };
/// let mut mpc = Mpc::new(MpcConfig::default(), map.clone(), &residual, RealTimeInverter::default()).unwrap();
/// let target = map.predict(&Vector3::new(100.0, 50.0, 20.0));
/// let rest = map.predict(&Vector3::zeros());
/// let out = mpc.step(&target, &|_| target, Some(&rest), 0.02);
/// assert!(out.command.kpa().iter().all(|p| (0.0..=241.0).contains(p)));
/// ```
pub struct Mpc<S> {
    /// Settings.
    pub config: MpcConfig,
    map: StaticMap,
    model: ResidualRows,
    solver: S,
    /// The last command sent `P_{k−1}`, kPa (one per chamber of the map).
    pub last_command: Pressures,
    /// The disturbance estimate d̂, mm (z = 0 for a planar tip).
    pub disturbance: Vector3<f64>,
    /// Past residuals `r_{k−1}, …, r_{k−t_r}`, mm (from measurements and sent commands, or
    /// predictions where the tip was missing).
    history: Vec<Vector3<f64>>,
    /// Whether `history` has been filled from a first measurement.
    history_ready: bool,
    /// `p̂_{k|k−1}`: the prediction of this period's measurement, mm.
    predicted: Option<Vector3<f64>>,
    /// Feedforward cache: reference `p_ref,k+j+1` and `P_FF,j` for decision j; the first
    /// `ff_len` entries are valid.
    ff_ref: Vec<Vector3<f64>>,
    ff_p: Vec<Pressures>,
    ff_len: usize,
    /// f(P_FF,j), and J_j side by side (3 × nN: J_j in columns n·j…n·j+n−1).
    f_ff: Vec<Vector3<f64>>,
    j_ff: DMatrix<f64>,
    /// r̄_m along the free response.
    r_free: Vec<Vector3<f64>>,
    /// p̄ − p_ref, stacked (mN).
    err_free: DVector<f64>,
    /// Γ (mN × nN), Q (nN × nN), q (nN).
    gamma: DMatrix<f64>,
    hess: DMatrix<f64>,
    grad: DVector<f64>,
    /// Q's upper triangle in clarabel's column order, q, and the constraint bounds.
    p_values: Vec<f64>,
    q_values: Vec<f64>,
    b_values: Vec<f64>,
    /// The solver, built in [`Mpc::new`] (always `Some` after it).
    qp: Option<DefaultSolver<f64>>,
    /// Solve the QP without its constraints (the linear law of the stability analysis).
    unconstrained: bool,
    /// Solve counters.
    pub stats: MpcStats,
}

impl<S> std::fmt::Debug for Mpc<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mpc")
            .field("config", &self.config)
            .field("last_command", &self.last_command)
            .field("disturbance", &self.disturbance)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// `Q`'s upper triangle, column by column, as clarabel's CSC pattern (dense).
fn upper_pattern(n: usize) -> (Vec<usize>, Vec<usize>) {
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::with_capacity(n * (n + 1) / 2);
    colptr.push(0);
    for col in 0..n {
        rowval.extend(0..=col);
        colptr.push(rowval.len());
    }
    (colptr, rowval)
}

/// The constant constraint matrix `[I; −I; D; −D]` (4nN × nN) in CSC form, for `channels`
/// chambers (n) over `horizon` (N) decisions.
fn constraint_matrix(horizon: usize, channels: usize) -> CscMatrix<f64> {
    let n = channels * horizon;
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for col in 0..n {
        let last = col + channels >= n; // the last decision has no successor in D
        let mut push = |row: usize, v: f64| {
            rowval.push(row);
            nzval.push(v);
        };
        push(col, 1.0);
        push(n + col, -1.0);
        push(2 * n + col, 1.0);
        if !last {
            push(2 * n + col + channels, -1.0);
        }
        push(3 * n + col, -1.0);
        if !last {
            push(3 * n + col + channels, 1.0);
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(4 * n, n, colptr, rowval, nzval)
}

/// Checks that `map` and `residual` describe one actuator the MPC can plan for: m ∈ {2, 3}
/// tip coordinates and the same n in both, with every array of the residual model of its
/// size (the fields are public, so a hand-built model may disagree with itself).
fn check_dimensions(map: &StaticMap, residual: &ResidualModel) -> Result<(), MpcError> {
    let (n, m) = (map.channels().get(), map.w.ncols());
    let t = residual.history + 1;
    let nz = residual.a.nrows();
    let mr = nz / t;
    let consistent = nz.is_multiple_of(t)
        && residual.a.ncols() == nz
        && residual.b.nrows() == nz
        && [&residual.mu_z, &residual.mu_z_next, &residual.s_z]
            .iter()
            .all(|v| v.len() == nz)
        && residual.mu_u.len() == residual.b.ncols()
        && residual.s_u.len() == residual.b.ncols();
    if (m == 2 || m == 3) && consistent && mr == m && residual.b.ncols() == n {
        Ok(())
    } else {
        Err(MpcError::Dimensions {
            map_channels: n,
            map_outputs: m,
            channels: residual.b.ncols(),
            outputs: if consistent { mr } else { 0 },
        })
    }
}

impl<S: FeedforwardSolver> Mpc<S> {
    /// An MPC on the static map `map` and the residual model `residual` (both from the
    /// same identification: n = 1..=8 chambers, m = 2 or 3 tip coordinates), with `solver`
    /// for the feedforward of eq. (6).
    ///
    /// Builds the QP structure once (this allocates; [`TrackingController::step`] then only
    /// overwrites values). Errors: [`MpcError::BadSetting`], [`MpcError::Dimensions`] (m = 1,
    /// or a map and a model that do not agree), [`MpcError::Setup`].
    pub fn new(
        config: MpcConfig,
        map: StaticMap,
        residual: &ResidualModel,
        solver: S,
    ) -> Result<Self, MpcError> {
        config.validate()?;
        check_dimensions(&map, residual)?;
        let channels = map.channels();
        let horizon = config.horizon;
        let (n, m) = (channels.get() * horizon, residual.outputs() * horizon);
        let model = ResidualRows::of(residual);
        let history = vec![Vector3::zeros(); residual.history];
        let mut mpc = Self {
            config,
            map,
            model,
            solver,
            last_command: Pressures::zeros(channels),
            disturbance: Vector3::zeros(),
            history,
            history_ready: false,
            predicted: None,
            ff_ref: vec![Vector3::zeros(); horizon],
            ff_p: vec![Pressures::repeat(channels, 0.5 * config.p_max); horizon],
            ff_len: 0,
            f_ff: vec![Vector3::zeros(); horizon],
            j_ff: DMatrix::zeros(3, n),
            r_free: vec![Vector3::zeros(); horizon],
            err_free: DVector::zeros(m),
            gamma: DMatrix::zeros(m, n),
            hess: DMatrix::zeros(n, n),
            grad: DVector::zeros(n),
            p_values: vec![0.0; n * (n + 1) / 2],
            q_values: vec![0.0; n],
            b_values: vec![0.0; 4 * n],
            qp: None,
            unconstrained: false,
            stats: MpcStats::default(),
        };
        // a representative problem (the cube's centre, zero residual) sets clarabel's
        // equilibration; every later period overwrites its values
        for j in 0..horizon {
            mpc.ff_ref[j] = mpc.map.predict(&mpc.ff_p[j]);
        }
        let y = mpc.ff_ref[0];
        mpc.last_command = mpc.ff_p[0];
        mpc.assemble(&y, 0.02);
        let (colptr, rowval) = upper_pattern(n);
        let p = CscMatrix::new(n, n, colptr, rowval, mpc.p_values.clone());
        let a = constraint_matrix(horizon, channels.get());
        let settings = DefaultSettings {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            max_iter: config.max_iter,
            ..DefaultSettings::default()
        };
        mpc.qp = Some(
            DefaultSolver::new(
                &p,
                &mpc.q_values,
                &a,
                &mpc.b_values,
                &[NonnegativeConeT(4 * n)],
                settings,
            )
            .map_err(|e| MpcError::Setup(std::sync::Arc::new(e)))?,
        );
        mpc.reset_state();
        Ok(mpc)
    }

    /// The static map in use.
    pub fn map(&self) -> &StaticMap {
        &self.map
    }

    /// The prediction of the next measurement `p̂_{k+1|k}` made in the last period, mm.
    pub fn prediction(&self) -> Option<Vector3<f64>> {
        self.predicted
    }

    /// Clears the state: vented last command, no history, no disturbance, no cache.
    pub fn reset_state(&mut self) {
        self.solver.reset();
        self.last_command = Pressures::zeros(self.map.channels());
        self.disturbance = Vector3::zeros();
        self.history.iter_mut().for_each(|r| *r = Vector3::zeros());
        self.history_ready = false;
        self.predicted = None;
        self.ff_len = 0;
        self.stats = MpcStats::default();
    }

    /// A tip-frame vector as the model sees it: a planar model's z is 0 (references and
    /// measurements of a planar tip carry no z the model could predict).
    fn project(&self, v: Vector3<f64>) -> Vector3<f64> {
        if self.model.outputs == 2 {
            Vector3::new(v.x, v.y, 0.0)
        } else {
            v
        }
    }

    /// The feedforward of the references one to N periods ahead, reusing last period's
    /// solutions for the references that have not changed (a trajectory's preview shifts by
    /// one entry per period, so normally one new inversion per period, in the same order
    /// and with the same warm starts as the PI controller's).
    fn update_feedforward(&mut self, preview: &dyn Fn(usize) -> Vector3<f64>) {
        let horizon = self.config.horizon;
        let first_before = (self.ff_len > 0).then(|| self.ff_p[0]);
        if self.ff_len > 0 {
            self.ff_ref.copy_within(1.., 0);
            self.ff_p.copy_within(1.., 0);
            self.ff_len -= 1;
        }
        let mut m = 0;
        while m < self.ff_len && self.ff_ref[m] == self.project(preview(m + 1)) {
            m += 1;
        }
        if m > 0 {
            self.solver.warm_start(&self.ff_p[m - 1]);
        } else if let Some(p) = first_before {
            self.solver.warm_start(&p);
        }
        let p_max = self.config.p_max;
        let channels = self.map.channels();
        for j in m..horizon {
            let r = self.project(preview(j + 1));
            self.ff_ref[j] = r;
            let p = self.solver.solve(&self.map, &r);
            // a solver answers one pressure per chamber of the map; anything else, or a
            // non-finite value, is read as vented
            self.ff_p[j] = Pressures::from_fn(channels, |i| {
                let v = if p.len() == channels.get() { p[i] } else { 0.0 };
                if v.is_finite() {
                    v.clamp(0.0, p_max)
                } else {
                    0.0
                }
            });
        }
        self.ff_len = horizon;
    }

    /// [`assemble_n`](Self::assemble_n) at the map's n.
    fn assemble(&mut self, y: &Vector3<f64>, dt: f64) {
        crate::with_channels!(self.map.channels(), N => self.assemble_n::<N>(y, dt))
    }

    /// The free response p̄ (exact map at P_FF), Γ (c), and the QP's values, for the
    /// current measurement (or its prediction) `y`, with `N` the map's n: fixed-size blocks,
    /// no allocation.
    fn assemble_n<const N: usize>(&mut self, y: &Vector3<f64>, dt: f64) {
        let horizon = self.config.horizon;
        let n = N * horizon;
        let m = self.model.outputs;
        let t_r = self.model.f.len() - 1;
        let h: SMatrix<f64, 3, N> = self.model.h.fixed_view::<3, N>(0, 0).into_owned();
        for j in 0..horizon {
            let (f, j_u) = self.map.predict_with_jacobian(&self.ff_p[j].fixed::<N>());
            self.f_ff[j] = f;
            self.j_ff
                .fixed_view_mut::<3, N>(0, N * j)
                .copy_from(&(j_u / self.map.p_max));
        }
        let j_ff = |mpc: &Self, j: usize| -> SMatrix<f64, 3, N> {
            mpc.j_ff.fixed_view::<3, N>(0, N * j).into_owned()
        };
        // free response (a)-(b) at δ = 0
        self.r_free[0] = y - self.f_ff[0];
        for j in 0..horizon {
            let mut p =
                self.f_ff[j] + h * self.ff_p[j].fixed::<N>() + self.model.c + self.disturbance;
            for (l, f_l) in self.model.f.iter().enumerate() {
                let r = if j >= l {
                    self.r_free[j - l]
                } else {
                    self.history[l - j - 1]
                };
                p += f_l * r;
            }
            if j + 1 < horizon {
                self.r_free[j + 1] = p - self.f_ff[j + 1];
            }
            let e = p - self.ff_ref[j];
            for a in 0..m {
                self.err_free[m * j + a] = e[a];
            }
        }
        // Γ by (c): block row j (m rows) holds Γ_{j+1,·}, block column i (n columns) δ_i
        self.gamma.fill(0.0);
        for i in 0..horizon {
            let j_i = j_ff(self, i);
            for j in i..horizon {
                let mut blk = if j == i {
                    j_i + h
                } else {
                    SMatrix::<f64, 3, N>::zeros()
                };
                for l in 0..=t_r.min(j - i) {
                    let s = j - l; // ≥ i
                    let q = if s == i {
                        -j_i
                    } else {
                        SMatrix::<f64, 3, N>::from_fn(|a, b| {
                            if a < m {
                                self.gamma[(m * (s - 1) + a, N * i + b)]
                            } else {
                                0.0
                            }
                        })
                    };
                    blk += self.model.f[l] * q;
                }
                for a in 0..m {
                    for b in 0..N {
                        self.gamma[(m * j + a, N * i + b)] = blk[(a, b)];
                    }
                }
            }
        }
        // Q = ΓᵀΓ + w_Δ DᵀD + w_F I, q = Γᵀ(p̄ − p_ref) + w_Δ Dᵀ b
        let p_max2 = self.config.p_max * self.config.p_max;
        let (w_d, w_f) = (
            self.config.lambda_dp / p_max2,
            self.config.lambda_ff / p_max2,
        );
        self.hess.gemm_tr(1.0, &self.gamma, &self.gamma, 0.0);
        self.gamma.tr_mul_to(&self.err_free, &mut self.grad);
        let b = |j: usize, ch: usize, ff: &[Pressures], last: &Pressures| {
            if j == 0 {
                ff[0][ch] - last[ch]
            } else {
                ff[j][ch] - ff[j - 1][ch]
            }
        };
        // redundant chambers (n > m): the departure from the feedforward in J_j's null space
        // moves no tip; w_F alone (λ_FF ≪ λ_ΔP) would return it on a time scale of
        // λ_ΔP/λ_FF periods, a mode at ρ ≈ 1. It is weighted by w_N = w_Δ/N² so that it
        // returns within the horizon (a discrete integrator under the weights w_N, w_Δ
        // closes at 1 − √(w_N/w_Δ) = 1 − 1/N).
        if N > m {
            let w_n = w_d / (horizon * horizon) as f64;
            for j in 0..horizon {
                if let Some(null) = null_space_projector::<N>(&j_ff(self, j), m) {
                    for a in 0..N {
                        for b in 0..N {
                            self.hess[(N * j + a, N * j + b)] += w_n * null[(a, b)];
                        }
                    }
                }
            }
        }
        for j in 0..horizon {
            for ch in 0..N {
                let idx = N * j + ch;
                let inner = j + 1 < horizon;
                self.hess[(idx, idx)] += w_d * if inner { 2.0 } else { 1.0 } + w_f;
                let bj = b(j, ch, &self.ff_p, &self.last_command);
                let bnext = if inner {
                    b(j + 1, ch, &self.ff_p, &self.last_command)
                } else {
                    0.0
                };
                self.grad[idx] += w_d * (bj - bnext);
                if inner {
                    self.hess[(idx, idx + N)] -= w_d;
                    self.hess[(idx + N, idx)] -= w_d;
                }
                // bounds: δ ≤ P_max − P_FF, −δ ≤ P_FF, Dδ ≤ r dt − b, −Dδ ≤ r dt + b
                let step = self.config.rate_limit * dt;
                self.b_values[idx] = self.config.p_max - self.ff_p[j][ch];
                self.b_values[n + idx] = self.ff_p[j][ch];
                self.b_values[2 * n + idx] = step - bj;
                self.b_values[3 * n + idx] = step + bj;
            }
        }
        let mut k = 0;
        for col in 0..n {
            for row in 0..=col {
                self.p_values[k] = self.hess[(row, col)];
                k += 1;
            }
        }
        self.q_values.copy_from_slice(self.grad.as_slice());
    }

    /// Solves the QP without its bounds and rate limits from now on (`true`) or with them
    /// (`false`, the default): the unconstrained law `δ = −Q⁻¹q` is linear in the state,
    /// which is what [`crate::analysis::linearize`] needs to compute its closed-loop spectral radius.
    /// Not for running a plant.
    pub fn set_unconstrained(&mut self, on: bool) {
        self.unconstrained = on;
    }

    /// Solves the QP; `Some(δ_0)` if it ended solved or almost solved with a finite answer.
    fn solve_qp<const N: usize>(&mut self) -> Option<SVector<f64, N>> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(&self.p_values) && finite(&self.q_values) && finite(&self.b_values)) {
            return None;
        }
        if self.unconstrained {
            let d = self.hess.clone().cholesky()?.solve(&(-&self.grad));
            let d0 = SVector::<f64, N>::from_fn(|i, _| d[i]);
            return d0.iter().all(|v| v.is_finite()).then_some(d0);
        }
        let qp = self.qp.as_mut()?;
        qp.update_P(&self.p_values).ok()?;
        qp.update_q(&self.q_values).ok()?;
        qp.update_b(&self.b_values).ok()?;
        self.stats.solves += 1;
        qp.solve();
        let sol = &qp.solution;
        self.stats.last_iterations = sol.iterations;
        self.stats.max_iterations = self.stats.max_iterations.max(sol.iterations);
        let ok = matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        );
        let d0 = SVector::<f64, N>::from_fn(|i, _| sol.x[i]);
        (ok && d0.iter().all(|v| v.is_finite())).then_some(d0)
    }

    /// One-step prediction (a) at j = 0 for the command `p` actually sent, with the current
    /// residual `r_now = y − f(p)`.
    fn predict_next<const N: usize>(
        &self,
        p: &SVector<f64, N>,
        f_p: &Vector3<f64>,
        r_now: &Vector3<f64>,
    ) -> Vector3<f64> {
        let h: SMatrix<f64, 3, N> = self.model.h.fixed_view::<3, N>(0, 0).into_owned();
        let mut next = f_p + h * p + self.model.c + self.disturbance;
        next += self.model.f[0] * r_now;
        for (f_l, r) in self.model.f[1..].iter().zip(&self.history) {
            next += f_l * r;
        }
        next
    }

    /// [`TrackingController::step`] for `N` = the map's n chambers: fixed-size, no
    /// allocation of softctl's own.
    fn step_n<const N: usize>(
        &mut self,
        preview: &dyn Fn(usize) -> Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> ControlOutput {
        let p_max = self.config.p_max;
        self.stats.steps += 1;
        self.update_feedforward(preview);
        let p_ff: SVector<f64, N> = self.ff_p[0].fixed();
        let dt = if dt.is_finite() && dt > 0.0 {
            dt
        } else {
            crate::DT
        };
        let step = self.config.rate_limit * dt;
        let last: SVector<f64, N> = self.last_command.fixed::<N>().map(|v| {
            if v.is_finite() {
                v.clamp(0.0, p_max)
            } else {
                0.0
            }
        });
        self.last_command = Pressures::from_fixed(&last);
        let lo = last.map(|v| (v - step).max(0.0));
        let hi = last.map(|v| (v + step).min(p_max));
        let measured = measurement
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .map(|p| self.project(*p));
        if !self.history_ready
            && let Some(y) = measured
        {
            // the plant is taken to be at rest under the last command: every past
            // residual equals the present one
            let r = y - self.map.predict(&last);
            self.history.iter_mut().for_each(|h| *h = r);
            self.history_ready = true;
        }
        let y = if self.history_ready {
            match (measured, self.predicted) {
                (Some(y), Some(pred)) => {
                    let d = self.disturbance + self.config.observer_gain * (y - pred);
                    self.disturbance = if d.iter().all(|v| v.is_finite()) {
                        d
                    } else {
                        Vector3::zeros()
                    };
                    Some(y)
                }
                (Some(y), None) => Some(y),
                (None, pred) => pred,
            }
        } else {
            None
        };
        let mut solved = None;
        if let Some(y) = y {
            self.assemble_n::<N>(&y, dt);
            solved = self.solve_qp::<N>();
        }
        self.stats.last_solved = solved.is_some();
        if solved.is_none() {
            self.stats.fallbacks += 1;
        }
        let unclamped = solved.map_or(p_ff, |d0| p_ff + d0);
        let cmd = if self.unconstrained {
            unclamped
        } else {
            SVector::<f64, N>::from_fn(|i, _| unclamped[i].clamp(lo[i], hi[i]))
        };
        let command = PressureCommand::saturate(cmd.as_slice(), p_max)
            .unwrap_or(PressureCommand::zero(self.map.channels()));
        let sent: SVector<f64, N> = command.pressures().fixed::<N>();
        let saturated =
            solved.is_none() || (0..N).any(|i| sent[i] <= lo[i] + 1e-6 || sent[i] >= hi[i] - 1e-6);
        if let Some(y) = y {
            let f_sent = self.map.predict(&sent);
            let r_now = y - f_sent;
            self.predicted = Some(self.predict_next(&sent, &f_sent, &r_now));
            if !self.history.is_empty() {
                self.history.rotate_right(1);
                self.history[0] = r_now;
            }
        }
        self.last_command = Pressures::from_fixed(&sent);
        ControlOutput {
            p_ff: Pressures::from_fixed(&p_ff),
            p_fb: Pressures::from_fixed(&(sent - p_ff)),
            command,
            saturated,
        }
    }
}

impl<S: FeedforwardSolver> TrackingController for Mpc<S> {
    /// One period: `reference` is `preview(0)` (logged, not tracked: the first command acts
    /// on the next measurement); `preview(m)` is the reference m periods ahead, mm, asked
    /// for m = 1..=N; the measured tip (mm) or `None` on a dropout. A planar model ignores
    /// the z of both.
    fn step(
        &mut self,
        _reference: &Vector3<f64>,
        preview: &dyn Fn(usize) -> Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> ControlOutput {
        crate::with_channels!(self.map.channels(), N => {
            self.step_n::<N>(preview, measurement, dt)
        })
    }

    fn reset(&mut self) {
        self.reset_state();
    }

    fn preview_len(&self) -> usize {
        self.config.horizon + 1
    }
}

impl<S: FeedforwardSolver> crate::analysis::linearize::LoopState for Mpc<S> {
    /// `P_{k−1}` (n), d̂ (m), the past residuals (m t_r) and `p̂_{k|k−1}` (m): everything a
    /// period reads besides the measurement and the (exogenous) feedforward.
    fn state(&self) -> Vec<f64> {
        let m = self.model.outputs;
        let mut x = Vec::with_capacity(self.last_command.len() + m * (2 + self.history.len()));
        x.extend_from_slice(self.last_command.as_slice());
        x.extend_from_slice(&self.disturbance.as_slice()[..m]);
        for r in &self.history {
            x.extend_from_slice(&r.as_slice()[..m]);
        }
        x.extend_from_slice(&self.predicted.unwrap_or(Vector3::zeros()).as_slice()[..m]);
        x
    }

    fn set_state(&mut self, x: &[f64]) {
        let m = self.model.outputs;
        let n = self.last_command.len();
        let v = |i: usize| Vector3::from_fn(|a, _| if a < m { x[i + a] } else { 0.0 });
        self.last_command = Pressures::from_fn(self.map.channels(), |i| x[i]);
        self.disturbance = v(n);
        for (l, r) in self.history.iter_mut().enumerate() {
            *r = v(n + m + m * l);
        }
        self.predicted = Some(v(n + m + m * self.history.len()));
        self.history_ready = true;
    }
}

/// The orthogonal projector `I − J⁺J` onto the null space of the first `m` rows of `j`
/// (3 × N, rows ≥ m zero): the pressure changes that move no tip coordinate, to first
/// order. `None` when those rows are rank-deficient (no redundancy to resolve).
fn null_space_projector<const N: usize>(
    j: &SMatrix<f64, 3, N>,
    m: usize,
) -> Option<SMatrix<f64, N, N>> {
    let mut gram: Matrix3<f64> = j * j.transpose();
    for a in m..3 {
        gram[(a, a)] = 1.0; // the unused rows of j are zero: J⁺ does not see them
    }
    let eig = gram.symmetric_eigenvalues();
    // NaN fails the comparison too
    if eig.min().partial_cmp(&(1e-9 * eig.max())) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let inv = gram.try_inverse()?;
    let full = SMatrix::<f64, N, N>::identity() - j.transpose() * inv * j;
    Some(full)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::inversion::RealTimeInverter;
    use crate::identify::dataset::Dataset;
    use crate::identify::residual::{fit_residual_model, residuals};
    use crate::identify::static_map::{equilibria, fit_static_map};
    use approx::assert_relative_eq;

    /// The d = 2 map and the t_r = 2 residual model of the committed fixture.
    fn fixture() -> (StaticMap, ResidualModel) {
        let text = include_str!("../../tests/fixtures/staircase_unit1_150s.csv");
        let d = Dataset::parse_csv("fixture", text, 0.02).unwrap();
        let map = fit_static_map(
            &equilibria(&d.samples, d.dt),
            2,
            1e-4,
            241.0,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap();
        let r = residuals(&d.samples, &map);
        let model = fit_residual_model(
            &d.samples,
            &r,
            0..d.samples.len(),
            2,
            1e-4,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap();
        (map, model)
    }

    #[test]
    fn residual_rows_are_the_first_rows_of_the_model_step() {
        let (_, model) = fixture();
        let rows = ResidualRows::of(&model);
        let z = DVector::from_fn(model.n_z(), |i, _| (i as f64 * 0.7).sin() * 5.0);
        let u = Vector3::new(30.0, 150.0, 90.0);
        let next = model.step(&z, &u);
        let mut mine = rows.h.fixed_view::<3, 3>(0, 0) * u + rows.c;
        for (l, f) in rows.f.iter().enumerate() {
            mine += f * Vector3::new(z[3 * l], z[3 * l + 1], z[3 * l + 2]);
        }
        assert_relative_eq!(
            mine,
            Vector3::new(next[0], next[1], next[2]),
            epsilon = 1e-9
        );
    }

    /// Γ (c) is the derivative of the free response (a)-(b): central differences of the
    /// nonlinear prediction with respect to every decision.
    #[test]
    fn sensitivities_match_finite_differences_of_the_prediction() {
        let (map, model) = fixture();
        let config = MpcConfig {
            horizon: 6,
            ..MpcConfig::default()
        };
        let mut mpc = Mpc::new(config, map.clone(), &model, RealTimeInverter::default()).unwrap();
        let centre = map.predict(&Vector3::new(90.0, 120.0, 60.0));
        let preview = |j: usize| centre + Vector3::new(2.0 * j as f64, -1.5 * j as f64, 0.3);
        mpc.history_ready = true;
        mpc.history = vec![Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.5, -1.0, 0.2)];
        mpc.disturbance = Vector3::new(0.3, 0.1, -0.2);
        mpc.last_command = Pressures::three([80.0, 110.0, 70.0]);
        mpc.update_feedforward(&preview);
        let y = centre + Vector3::new(3.0, 1.0, -2.0);
        mpc.assemble(&y, 0.02);
        let gamma = mpc.gamma.clone();
        let base_ff = mpc.ff_p.clone();
        let predict = |mpc: &mut Mpc<RealTimeInverter>, ff: &[Pressures]| {
            mpc.ff_p.copy_from_slice(ff);
            mpc.assemble(&y, 0.02);
            // err_free = p̄ − p_ref with p_ref fixed, so its differences are p̄'s
            mpc.err_free.clone()
        };
        let h = 1e-3;
        for col in 0..3 * config.horizon {
            let mut plus = base_ff.clone();
            let mut minus = base_ff.clone();
            plus[col / 3][col % 3] += h;
            minus[col / 3][col % 3] -= h;
            let fd = (predict(&mut mpc, &plus) - predict(&mut mpc, &minus)) / (2.0 * h);
            for row in 0..3 * config.horizon {
                assert!(
                    (fd[row] - gamma[(row, col)]).abs() < 1e-5,
                    "Γ[{row},{col}] = {} vs finite difference {}",
                    gamma[(row, col)],
                    fd[row]
                );
            }
        }
        // causality: a decision moves only later measurements
        for j in 0..config.horizon {
            for i in j + 1..config.horizon {
                let block = gamma.fixed_view::<3, 3>(3 * j, 3 * i);
                assert!(block.iter().all(|v| v.abs() < f64::MIN_POSITIVE), "{block}");
            }
        }
    }

    /// A solver that counts its solves and remembers its warm starts.
    #[derive(Default)]
    struct Counting {
        inner: RealTimeInverter,
        solves: usize,
        warm: Vec<Vector3<f64>>,
    }
    impl FeedforwardSolver for Counting {
        fn solve(&mut self, map: &StaticMap, r: &Vector3<f64>) -> Pressures {
            self.solves += 1;
            self.inner.solve(map, r)
        }
        fn warm_start(&mut self, p: &Pressures) {
            self.warm.push(p.fixed::<3>());
            self.inner.warm_start(p);
        }
    }

    #[test]
    fn a_shifting_preview_costs_one_inversion_per_period() {
        let (map, model) = fixture();
        let config = MpcConfig {
            horizon: 10,
            ..MpcConfig::default()
        };
        let mut mpc = Mpc::new(config, map.clone(), &model, Counting::default()).unwrap();
        let centre = map.predict(&Vector3::repeat(100.0));
        let traj = |k: usize| centre + Vector3::new((k as f64 * 0.05).sin() * 20.0, 0.0, 0.0);
        let y = centre;
        for k in 0..20 {
            mpc.step(&traj(k), &|j| traj(k + j), Some(&y), 0.02);
        }
        assert_eq!(mpc.solver.solves, 10 + 19);
        // a preview that departs at entry 4 re-solves from there, warm-started at entry 3
        let k = 20;
        let warm_before = mpc.solver.warm.len();
        mpc.step(
            &traj(k),
            &|j| {
                if j < 5 {
                    traj(k + j)
                } else {
                    traj(k + j) + Vector3::repeat(1.0)
                }
            },
            Some(&y),
            0.02,
        );
        assert_eq!(mpc.solver.solves, 29 + 6);
        assert_eq!(mpc.solver.warm.len(), warm_before + 1);
        assert_eq!(mpc.solver.warm[warm_before], mpc.ff_p[3].fixed::<3>());
    }

    #[test]
    fn every_setting_is_checked() {
        let ok = MpcConfig::default();
        assert!(ok.validate().is_ok());
        for bad in [
            MpcConfig { horizon: 0, ..ok },
            MpcConfig { horizon: 51, ..ok },
            MpcConfig {
                lambda_dp: -1.0,
                ..ok
            },
            MpcConfig {
                lambda_ff: f64::NAN,
                ..ok
            },
            MpcConfig {
                rate_limit: 0.0,
                ..ok
            },
            MpcConfig {
                observer_gain: 0.0,
                ..ok
            },
            MpcConfig {
                observer_gain: 1.5,
                ..ok
            },
            MpcConfig {
                p_max: f64::INFINITY,
                ..ok
            },
            MpcConfig { max_iter: 0, ..ok },
        ] {
            assert!(
                matches!(bad.validate(), Err(MpcError::BadSetting { .. })),
                "{bad:?}"
            );
        }
        let (map, model) = fixture();
        assert!(
            Mpc::new(
                MpcConfig { horizon: 0, ..ok },
                map,
                &model,
                RealTimeInverter::default()
            )
            .is_err()
        );
    }

    #[test]
    fn a_dropout_is_bridged_by_the_prediction_without_touching_the_disturbance() {
        let (map, model) = fixture();
        let mut mpc = Mpc::new(
            MpcConfig::default(),
            map.clone(),
            &model,
            RealTimeInverter::default(),
        )
        .unwrap();
        let target = map.predict(&Vector3::new(60.0, 60.0, 60.0));
        let rest = map.predict(&Vector3::zeros());
        // no measurement yet: the clamped feedforward, nothing predicted
        let first = mpc.step(&target, &|_| target, None, 0.02);
        assert!(!mpc.stats.last_solved && mpc.prediction().is_none());
        assert_eq!(first.p_fb, first.command.pressures() - first.p_ff);
        mpc.step(&target, &|_| target, Some(&rest), 0.02);
        mpc.step(
            &target,
            &|_| target,
            Some(&(rest + Vector3::new(0.5, 0.0, 0.0))),
            0.02,
        );
        let d = mpc.disturbance;
        let predicted = mpc.prediction().unwrap();
        let out = mpc.step(&target, &|_| target, None, 0.02);
        assert_eq!(mpc.disturbance, d);
        assert!(mpc.stats.last_solved);
        assert!(out.command.kpa().iter().all(|v| v.is_finite()));
        // the residual pushed into the history is the prediction's
        assert_relative_eq!(
            mpc.history[0],
            predicted - map.predict(&out.command.pressures().fixed::<3>()),
            epsilon = 1e-12
        );
    }
}
