//! The bounded inversion of the static map, eq. (6) of Kumar & Barth: the feedforward
//! pressure `P_FF` that puts the tip at `p_ref` at equilibrium.
//!
//! In the scaled pressures `u = P / P_max ∈ [0, 1]³` (the regularizers act on P/P_max,
//! λ_P = λ_ΔP = 10 by default: docs/conventions.md, "Equation numbers") eq. (6) reads
//!
//! ```text
//! minimise  J(u) = ‖f(u) − p_ref‖² + λ_P ‖u‖² + λ_ΔP ‖u − u_prev‖²   subject to 0 ≤ u ≤ 1,
//! ```
//!
//! a 9-residual bounded least-squares problem `J = ‖r‖²` with
//! `r(u) = [f(u) − p_ref; √λ_P u; √λ_ΔP (u − u_prev)]` and `J_r = [J_f; √λ_P I; √λ_ΔP I]`.
//!
//! | symbol | meaning | shape / unit |
//! |---|---|---|
//! | `u` | scaled pressures `P / P_max` | 3, 1 |
//! | `u_prev` | the previous command `P_{k−1} / P_max`: warm start and centre of the λ_ΔP term | 3, 1 |
//! | `f(u)` | the static map `Wᵀ Θ(u)`, eq. (1) | 3, mm |
//! | `J_f` | its analytic Jacobian `∂f/∂u` ([`StaticMap::predict_with_jacobian`]) | 3 × 3, mm |
//! | `e` | `f(u) − p_ref` | 3, mm |
//! | `J` | the cost of eq. (6) | mm² |
//! | `g` | half gradient `½∇J = J_fᵀ e + λ_P u + λ_ΔP (u − u_prev)` | 3, mm² |
//! | `H` | Gauss-Newton matrix `J_rᵀ J_r = J_fᵀ J_f + (λ_P + λ_ΔP) I` | 3 × 3, mm² |
//! | `F` | free variables: not at a bound whose gradient points out of the box | ≤ 3 |
//! | `μ` | Levenberg-Marquardt damping | mm² |
//!
//! Two solvers share the [`Inverter`] interface (and implement the controller's
//! [`FeedforwardSolver`]):
//!
//! - [`RealTimeInverter`], the paper's user-guided solver: warm-started projected
//!   Gauss-Newton with the analytic Jacobian and an Armijo backtracking line search along
//!   the projected path; about 0.5 µs per tracking step, no heap allocation.
//! - [`OfflineInverter`], in place of the paper's `fmincon` for precomputed trajectories: a
//!   bounded Levenberg-Marquardt from several starts (the warm start, the centre, the eight
//!   corners of `[0.15, 0.85]³`), keeping the best.
//!
//! Both only ever return a command inside the box, so the pressure is finite and within
//! `[0, P_max]` kPa; a non-finite reference or previous command is an error and leaves the
//! state untouched (the [`FeedforwardSolver`] implementations then hold the previous
//! command).
//!
//! **Several optima.** The identified d = 2 map of a real actuator is not injective on the
//! cube: on the simulated unit 1 of the fixtures `det J_f` changes sign, being negative on
//! 18 % of the cube, almost all of it where one chamber is above 0.9 P_max. Without
//! regularization some reachable references there have two exact preimages, and
//! references far outside the workspace have several local minima on the faces of the box
//! (five for a tip below the workspace). The λ_P term selects the lower-pressure branch;
//! the offline solver's starts find the global minimum where the warm start alone might
//! not.
//!
//! **Bias of the regularization.** For a reachable reference `p_ref = f(u*)`, `u* ∈ [0, 1]³`,
//! any `û` with `J(û) ≤ J(u*)` (the global minimiser; and the real-time result whenever the
//! warm start is `u*` itself, since Gauss-Newton never increases J) satisfies
//!
//! ```text
//! ‖f(û) − p_ref‖² ≤ λ_P (‖u*‖² − ‖û‖²) + λ_ΔP (‖u* − u_prev‖² − ‖û − u_prev‖²)
//!                 ≤ λ_P ‖u*‖² + λ_ΔP ‖u* − u_prev‖²,
//! ```
//!
//! at most √(3(λ_P + λ_ΔP)) = 7.7 mm for the default λ = 10, and √λ_P ‖u*‖ ≤ 4.9 mm when
//! holding (`u_prev = u*`, `u* ∈ [0.1, 0.9]³`). This bound is rigorous but loose, because
//! most of J is the regularizers' share. The sharp statement is the stationarity of an
//! interior minimum, `J_fᵀ e = −(λ_P û + λ_ΔP (û − u_prev))`, so
//! `‖e‖ ≤ ‖λ_P û + λ_ΔP (û − u_prev)‖ / σ_min(J_f(û))`: on the fixture's map (σ_min has a
//! median of 20 mm per unit u on `[0.1, 0.9]³`) this is 0.4 mm typically and 1.15 mm at
//! most over 300 random cases, but it grows near the fold where σ_min → 0. Both bounds are
//! tested (`tests/inversion_matches_scipy.rs`).

use nalgebra::{SMatrix, SVector, Vector3};

use crate::chambers::{Channels, Pressures};
use serde::{Deserialize, Serialize};

use crate::control::controller::FeedforwardSolver;
use crate::identify::static_map::StaticMap;

/// Errors of the inversion: bad settings at construction, bad inputs per call.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InversionError {
    /// A regularization weight is negative or not finite.
    #[error(
        "regularization weights must be finite and ≥ 0, got λ_P = {lambda_p}, λ_ΔP = {lambda_dp}"
    )]
    BadRegularization {
        /// λ_P.
        lambda_p: f64,
        /// λ_ΔP.
        lambda_dp: f64,
    },
    /// A solver setting is out of its range.
    #[error("solver setting {name} = {value} is out of range ({range})")]
    BadSetting {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The admissible range.
        range: &'static str,
    },
    /// The reference has a NaN or infinite coordinate.
    #[error("the reference {reference:?} mm is not finite")]
    NonFiniteReference {
        /// The reference, mm.
        reference: [f64; 3],
    },
    /// The previous command has a NaN or infinite entry.
    #[error("the previous command {previous:?} kPa is not finite")]
    NonFinitePrevious {
        /// The previous command, kPa.
        previous: Pressures,
    },
    /// The map's pressure scale is not finite and positive.
    #[error("the static map's pressure scale {0} kPa must be finite and > 0")]
    BadPressureScale(f64),
    /// The cost at the warm start is not finite: the map has non-finite coefficients, or
    /// the reference is so far away (beyond ~1e150 mm) that its square overflows.
    #[error("the cost at the warm start is {cost} mm²: non-finite map or absurd reference")]
    NonFiniteCost {
        /// J at the warm start, mm².
        cost: f64,
    },
}

/// The weights of eq. (6), acting on the scaled pressures `P / P_max` (mm² per unit u²).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Regularization {
    /// λ_P, the weight of `‖u‖²` (effort).
    pub lambda_p: f64,
    /// λ_ΔP, the weight of `‖u − u_prev‖²` (smoothness).
    pub lambda_dp: f64,
}

impl Regularization {
    /// The paper's λ_P = λ_ΔP = 10 (Section III-A, "selected empirically").
    pub fn paper() -> Self {
        Self {
            lambda_p: 10.0,
            lambda_dp: 10.0,
        }
    }

    /// No regularization: the plain bounded least-squares inverse.
    pub fn none() -> Self {
        Self {
            lambda_p: 0.0,
            lambda_dp: 0.0,
        }
    }

    /// Both weights finite and ≥ 0.
    pub fn validate(&self) -> Result<(), InversionError> {
        let ok = |l: f64| l.is_finite() && l >= 0.0;
        if ok(self.lambda_p) && ok(self.lambda_dp) {
            Ok(())
        } else {
            Err(InversionError::BadRegularization {
                lambda_p: self.lambda_p,
                lambda_dp: self.lambda_dp,
            })
        }
    }
}

impl Default for Regularization {
    fn default() -> Self {
        Self::paper()
    }
}

/// Settings of the [`RealTimeInverter`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RealTimeSettings {
    /// The weights of eq. (6).
    pub regularization: Regularization,
    /// Gauss-Newton iterations at most (accepted steps), ≥ 1.
    pub max_iter: usize,
    /// Converged when the projected Gauss-Newton step `Δ` moves no scaled pressure by more
    /// than `tol`, or its predicted decrease `−2gᵀΔ − ΔᵀHΔ` is at most `tol · J`
    /// (default 1e-10: J within about 1e-10 relative, u within about 1e-7, 2e-5 kPa).
    pub tol: f64,
    /// Step halvings of the line search at most, 0-60.
    pub max_halvings: usize,
    /// Armijo sufficient-decrease constant σ in `(0, 0.5)`.
    pub armijo: f64,
}

impl Default for RealTimeSettings {
    fn default() -> Self {
        Self {
            regularization: Regularization::paper(),
            max_iter: 10,
            tol: 1e-10,
            max_halvings: 20,
            armijo: 1e-4,
        }
    }
}

fn check(
    name: &'static str,
    value: f64,
    ok: bool,
    range: &'static str,
) -> Result<(), InversionError> {
    if ok {
        Ok(())
    } else {
        Err(InversionError::BadSetting { name, value, range })
    }
}

impl RealTimeSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), InversionError> {
        self.regularization.validate()?;
        check("max_iter", self.max_iter as f64, self.max_iter >= 1, "≥ 1")?;
        check(
            "tol",
            self.tol,
            self.tol.is_finite() && self.tol >= 0.0,
            "finite, ≥ 0",
        )?;
        check(
            "max_halvings",
            self.max_halvings as f64,
            self.max_halvings <= 60,
            "0 to 60",
        )?;
        check(
            "armijo",
            self.armijo,
            self.armijo > 0.0 && self.armijo < 0.5,
            "(0, 0.5)",
        )
    }
}

/// Settings of the [`OfflineInverter`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OfflineSettings {
    /// The weights of eq. (6).
    pub regularization: Regularization,
    /// Levenberg-Marquardt iterations per start at most (accepted or not), ≥ 1.
    pub max_iter: usize,
    /// Converged when the projected half gradient `‖Π(u − g) − u‖∞` is at most this, mm².
    pub gradient_tol: f64,
    /// Converged when a step moves no scaled pressure by more than this.
    pub step_tol: f64,
    /// The corner starts are the eight corners of `[corner, 1 − corner]³`, in `[0, 0.5]`.
    pub corner: f64,
}

impl Default for OfflineSettings {
    fn default() -> Self {
        Self {
            regularization: Regularization::paper(),
            max_iter: 200,
            gradient_tol: 1e-10,
            step_tol: 1e-15,
            corner: 0.15,
        }
    }
}

impl OfflineSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), InversionError> {
        self.regularization.validate()?;
        check("max_iter", self.max_iter as f64, self.max_iter >= 1, "≥ 1")?;
        for (name, v) in [
            ("gradient_tol", self.gradient_tol),
            ("step_tol", self.step_tol),
        ] {
            check(name, v, v.is_finite() && v >= 0.0, "finite, ≥ 0")?;
        }
        check(
            "corner",
            self.corner,
            (0.0..=0.5).contains(&self.corner),
            "[0, 0.5]",
        )
    }
}

/// Why a solve stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Termination {
    /// The first-order test passed: the step, its predicted decrease, or the projected
    /// gradient fell below the tolerance.
    Converged,
    /// The iteration budget ran out first.
    MaxIterations,
    /// No step decreased J any more (the numerical floor, or a degenerate direction).
    Stalled,
}

/// The solution of eq. (6) for one reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inversion {
    /// The feedforward pressure `P_FF = P_max u`, kPa, finite and within `[0, P_max]`.
    pub pressure: Pressures,
    /// The scaled pressure u in `[0, 1]ⁿ`.
    pub u: Pressures,
    /// The static map's tip position at the solution, `f(u)`, mm.
    pub tip: Vector3<f64>,
    /// J at the solution, mm².
    pub cost: f64,
    /// J at the warm start (the previous command), mm²; `cost ≤ initial_cost`.
    pub initial_cost: f64,
    /// Iterations: accepted Gauss-Newton steps (real-time); Levenberg-Marquardt iterations
    /// of the start that won (offline).
    pub iterations: usize,
    /// Why the (winning) run stopped.
    pub termination: Termination,
}

/// One iterate of the real-time solver, for [`RealTimeInverter::invert_observed`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iterate {
    /// 0 for the warm start, then 1, 2, … after each accepted step.
    pub iteration: usize,
    /// The scaled pressure.
    pub u: Pressures,
    /// J there, mm².
    pub cost: f64,
}

/// A solver of eq. (6). The state is the previous command `P_{k−1}` (kPa): it is the warm
/// start, and the centre of the λ_ΔP term.
pub trait Inverter {
    /// Solves eq. (6) for the tip reference `p_ref` (mm) on `map`, with `previous` (kPa)
    /// as `P_{k−1}`; `previous` is clamped into `[0, P_max]` first. Pure: no state changes.
    ///
    /// Errors: [`InversionError::NonFiniteReference`], [`InversionError::NonFinitePrevious`],
    /// [`InversionError::BadPressureScale`], [`InversionError::NonFiniteCost`].
    ///
    /// A `previous` of another chamber count than the map's is no warm start: the solve
    /// starts vented (0 kPa).
    fn invert(
        &self,
        map: &StaticMap,
        p_ref: &Vector3<f64>,
        previous: &Pressures,
    ) -> Result<Inversion, InversionError>;

    /// The previous command `P_{k−1}`, kPa.
    fn previous(&self) -> Pressures;

    /// Sets the previous command, kPa (e.g. to the command actually applied, FF + FB).
    fn set_previous(&mut self, previous: Pressures);

    /// One update: solves from the stored previous command and stores the result as the
    /// next one. On error the state is left as it was.
    fn step(&mut self, map: &StaticMap, p_ref: &Vector3<f64>) -> Result<Inversion, InversionError> {
        let sol = self.invert(map, p_ref, &self.previous())?;
        self.set_previous(sol.pressure);
        Ok(sol)
    }

    /// Forgets the warm start: the previous command becomes 0 kPa (vented).
    fn reset(&mut self) {
        let n = self.previous().channels();
        self.set_previous(Pressures::zeros(n));
    }
}

/// The previous command made safe to hand out for a map of `n` chambers: finite, within
/// `[0, p_max]`, 0 kPa when it was for another chamber count.
fn held(previous: &Pressures, p_max: f64, n: Channels) -> Pressures {
    let p_max = if p_max.is_finite() && p_max > 0.0 {
        p_max
    } else {
        crate::P_MAX_KPA
    };
    if previous.channels() != n {
        return Pressures::zeros(n);
    }
    previous.map(|v| {
        if v.is_finite() {
            v.clamp(0.0, p_max)
        } else {
            0.0
        }
    })
}

/// `previous` as the `N` values of a map of `N` chambers: itself, or 0 kPa when it was for
/// another count (no warm start).
fn warm<const N: usize>(previous: &Pressures) -> SVector<f64, N> {
    if previous.len() == N {
        previous.fixed()
    } else {
        SVector::zeros()
    }
}

// ---------------------------------------------------------------------------------------
// The problem and its kernels, shared by both solvers.

/// Eq. (6) for one reference, in `N` scaled pressures.
struct Problem<'a, const N: usize> {
    map: &'a StaticMap,
    p_ref: Vector3<f64>,
    u_prev: SVector<f64, N>,
    lambda_p: f64,
    lambda_dp: f64,
}

/// A point with everything the solvers need there.
#[derive(Clone, Copy)]
struct Point<const N: usize> {
    u: SVector<f64, N>,
    tip: Vector3<f64>,
    jf: SMatrix<f64, 3, N>,
    cost: f64,
}

impl<'a, const N: usize> Problem<'a, N> {
    fn new(
        map: &'a StaticMap,
        p_ref: &Vector3<f64>,
        previous: &SVector<f64, N>,
        reg: &Regularization,
    ) -> Result<Self, InversionError> {
        if !p_ref.iter().all(|v| v.is_finite()) {
            return Err(InversionError::NonFiniteReference {
                reference: [p_ref.x, p_ref.y, p_ref.z],
            });
        }
        if !previous.iter().all(|v| v.is_finite()) {
            return Err(InversionError::NonFinitePrevious {
                previous: Pressures::from_fixed(previous),
            });
        }
        if !(map.p_max.is_finite() && map.p_max > 0.0) {
            return Err(InversionError::BadPressureScale(map.p_max));
        }
        Ok(Self {
            map,
            p_ref: *p_ref,
            u_prev: (previous / map.p_max).map(|v| v.clamp(0.0, 1.0)),
            lambda_p: reg.lambda_p,
            lambda_dp: reg.lambda_dp,
        })
    }

    /// f, J_f and J at `u` (inside the box).
    fn at(&self, u: SVector<f64, N>) -> Point<N> {
        let (tip, jf) = self.map.predict_with_jacobian(&(u * self.map.p_max));
        let cost = (tip - self.p_ref).norm_squared()
            + self.lambda_p * u.norm_squared()
            + self.lambda_dp * (u - self.u_prev).norm_squared();
        Point { u, tip, jf, cost }
    }

    /// g = ½∇J.
    fn gradient(&self, pt: &Point<N>) -> SVector<f64, N> {
        pt.jf.tr_mul(&(pt.tip - self.p_ref))
            + pt.u * self.lambda_p
            + (pt.u - self.u_prev) * self.lambda_dp
    }

    /// H = J_rᵀ J_r.
    fn gauss_newton(&self, pt: &Point<N>) -> SMatrix<f64, N, N> {
        let mut h = pt.jf.tr_mul(&pt.jf);
        for i in 0..N {
            h[(i, i)] += self.lambda_p + self.lambda_dp;
        }
        h
    }

    fn solution(
        &self,
        pt: &Point<N>,
        initial_cost: f64,
        iterations: usize,
        termination: Termination,
    ) -> Inversion {
        Inversion {
            // u ∈ [0, 1] exactly, so u·P_max ∈ [0, P_max] exactly (monotone rounding)
            pressure: Pressures::from_fixed(&(pt.u * self.map.p_max)),
            u: Pressures::from_fixed(&pt.u),
            tip: pt.tip,
            cost: pt.cost,
            initial_cost,
            iterations,
            termination,
        }
    }
}

/// Π: the projection onto the box `[0, 1]ⁿ`; a NaN entry keeps the coordinate of `from`,
/// so an iterate can never leave the box or become NaN.
fn project<const N: usize>(v: &SVector<f64, N>, from: &SVector<f64, N>) -> SVector<f64, N> {
    SVector::from_fn(|i, _| {
        if v[i].is_nan() {
            from[i]
        } else {
            v[i].clamp(0.0, 1.0)
        }
    })
}

/// Whether variable i sits at a bound with the descent direction `d` pointing out of the box.
fn blocked<const N: usize>(u: &SVector<f64, N>, i: usize, d: f64) -> bool {
    (u[i] <= 0.0 && d < 0.0) || (u[i] >= 1.0 && d > 0.0)
}

/// Solves `(H + μI)_FF s_F = −g_F`, `s = 0` off F, in n × n form: the rows and columns of
/// the fixed variables are replaced by those of the identity.
fn solve_free<const N: usize>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    free: &[bool; N],
    mu: f64,
) -> SVector<f64, N> {
    let mut a = *h;
    let mut b = -g;
    for i in 0..N {
        a[(i, i)] += mu;
        if !free[i] {
            for j in 0..N {
                a[(i, j)] = 0.0;
                a[(j, i)] = 0.0;
            }
            a[(i, i)] = 1.0;
            b[i] = 0.0;
        }
    }
    if let Some(s) = cholesky_solve(&a, &b) {
        return s;
    }
    // singular H_FF (λ = 0 on the fold of the map): a tiny Levenberg shift, then, if even
    // that fails, the scaled gradient
    let scale = a.trace().abs().max(f64::MIN_POSITIVE);
    for i in 0..N {
        a[(i, i)] += 1e-10 * scale;
    }
    cholesky_solve(&a, &b).unwrap_or(b / scale)
}

/// Solves `a x = b` for a symmetric positive definite n × n `a` by `LDLᵀ`, without a
/// square root (nalgebra's generic `cholesky()` costs as much as an evaluation of the map;
/// for n = 3 this loop unrolls to the three divisions written out before); `None` if a
/// pivot is below 1e-14 of the trace (numerically singular) or not finite.
fn cholesky_solve<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
) -> Option<SVector<f64, N>> {
    let floor = 1e-14 * (0..N).map(|i| a[(i, i)].abs()).sum::<f64>();
    // L (unit lower, below the diagonal) and 1/D
    let mut l = SMatrix::<f64, N, N>::zeros();
    let mut r = [0.0; N];
    for j in 0..N {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)] * r[k];
        }
        if !(d > floor && d.is_finite()) {
            return None;
        }
        r[j] = 1.0 / d;
        for i in j + 1..N {
            let mut c = a[(i, j)];
            for k in 0..j {
                c -= l[(i, k)] * l[(j, k)] * r[k];
            }
            // store c = L_ij D_j; L_ij = c r_j
            l[(i, j)] = c;
        }
    }
    // with c_ij = L_ij D_j: L y = b, D z = y, Lᵀ x = z
    let mut y = *b;
    for i in 0..N {
        for k in 0..i {
            y[i] -= l[(i, k)] * r[k] * y[k];
        }
    }
    let mut x = SVector::<f64, N>::zeros();
    for i in (0..N).rev() {
        let mut v = y[i] * r[i];
        for k in i + 1..N {
            v -= l[(k, i)] * r[i] * x[k];
        }
        x[i] = v;
    }
    Some(x)
}

/// The active-set step: variables at a bound whose gradient points out of the box are
/// fixed; the reduced system is solved; a free variable at a bound whose step would leave
/// the box is fixed too and the system solved again (at most three more times).
fn active_set_step<const N: usize>(
    h: &SMatrix<f64, N, N>,
    g: &SVector<f64, N>,
    u: &SVector<f64, N>,
    mu: f64,
) -> SVector<f64, N> {
    let mut free = [true; N];
    for (i, f) in free.iter_mut().enumerate() {
        *f = !blocked(u, i, -g[i]);
    }
    loop {
        let s = solve_free(h, g, &free, mu);
        let mut changed = false;
        for i in 0..N {
            if free[i] && blocked(u, i, s[i]) {
                free[i] = false;
                changed = true;
            }
        }
        if !changed {
            return s;
        }
    }
}

/// The projected-gradient first-order measure `‖Π(u − g) − u‖∞`, mm² (0 at a KKT point).
fn projected_gradient<const N: usize>(u: &SVector<f64, N>, g: &SVector<f64, N>) -> f64 {
    (project(&(u - g), u) - u).amax()
}

// ---------------------------------------------------------------------------------------
// The real-time solver.

/// The paper's real-time solver of eq. (6): warm-started projected Gauss-Newton.
///
/// Each iteration (at most `max_iter`, default 10):
/// 1. active set: a variable at a bound whose gradient points out of the box is fixed;
/// 2. Gauss-Newton step on the free variables, `H_FF s_F = −g_F` (an `LDLᵀ` of the 3 × 3
///    `Matrix3` with the fixed rows and columns replaced by the identity, written out; a
///    free variable at a bound whose step would leave the box is fixed in turn);
/// 3. converged if the projected step `Δ = Π(u + s) − u` is at most `tol`, or the
///    decrease the Gauss-Newton model predicts for it, `−2gᵀΔ − ΔᵀHΔ`, at most `tol · J`
///    (the Jacobian there comes with the line search's evaluation: no extra cost);
/// 4. Armijo backtracking along the projected path `u(α) = Π(u + α s)`,
///    `α = 1, ½, …` (at most `max_halvings`): accept the first with
///    `J(u(α)) ≤ J(u) + 2σ gᵀ(u(α) − u)` and `gᵀ(u(α) − u) < 0`; if none is accepted, the
///    same search along the projected scaled gradient `s = −g / tr H`; if that fails too,
///    stop ([`Termination::Stalled`]).
///
/// J never increases, the iterate never leaves the box, and nothing is allocated: the
/// evaluations are [`StaticMap::predict_with_jacobian`], everything else is `Vector3`,
/// `Matrix3` and stack arrays.
///
/// ```
/// use nalgebra::{DMatrix, Vector3};
/// use softctl_core::control::inversion::{Inverter, RealTimeInverter, RealTimeSettings};
/// use softctl_core::identify::static_map::{Basis, StaticMap};
///
/// // a linear map p = p0 + A u: three bellows pulling the tip towards themselves
/// let w = DMatrix::from_row_slice(4, 3, &[
///     0.0, 0.0, 180.0,
///     0.0, 100.0, 30.0,
///     -87.0, -50.0, 30.0,
///     87.0, -50.0, 30.0,
/// ]);
/// let map = StaticMap { basis: Basis::new(softctl_core::chambers::Channels::THREE, 1), w, p_max: 241.0 };
/// let mut gn = RealTimeInverter::new(RealTimeSettings::default()).unwrap();
/// let target = map.predict(&Vector3::new(100.0, 50.0, 20.0));
/// let sol = gn.step(&map, &target).unwrap();
/// assert!(sol.cost <= sol.initial_cost);
/// assert!(sol.pressure.iter().all(|p| (0.0..=241.0).contains(p)));
/// assert_eq!(gn.previous, sol.pressure); // the next warm start
/// gn.reset();
/// assert_eq!(gn.previous.as_slice(), &[0.0; 3]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct RealTimeInverter {
    settings: RealTimeSettings,
    /// The previous command `P_{k−1}`, kPa: the warm start and the centre of the λ_ΔP term.
    /// [`Inverter::step`] stores its result here; a controller that wants the λ_ΔP term
    /// on the applied command (FF + FB) overwrites it before the next step.
    pub previous: Pressures,
}

impl RealTimeInverter {
    /// A solver with `settings` (validated) and the previous command 0 kPa.
    pub fn new(settings: RealTimeSettings) -> Result<Self, InversionError> {
        settings.validate()?;
        Ok(Self {
            settings,
            previous: Pressures::zeros(Channels::THREE),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &RealTimeSettings {
        &self.settings
    }

    /// [`Inverter::invert`], calling `observer` with the warm start and every accepted
    /// iterate (for tests and diagnostics; with a no-op closure it costs nothing).
    pub fn invert_observed(
        &self,
        map: &StaticMap,
        p_ref: &Vector3<f64>,
        previous: &Pressures,
        mut observer: impl FnMut(&Iterate),
    ) -> Result<Inversion, InversionError> {
        crate::with_channels!(map.channels(), N => {
            self.invert_n::<N>(map, p_ref, &warm::<N>(previous), &mut observer)
        })
    }

    /// [`invert_observed`](Self::invert_observed) for a map of `N` chambers.
    fn invert_n<const N: usize>(
        &self,
        map: &StaticMap,
        p_ref: &Vector3<f64>,
        previous: &SVector<f64, N>,
        observer: &mut impl FnMut(&Iterate),
    ) -> Result<Inversion, InversionError> {
        let s = &self.settings;
        let prob = Problem::<N>::new(map, p_ref, previous, &s.regularization)?;
        let mut pt = prob.at(prob.u_prev);
        let initial_cost = pt.cost;
        if !initial_cost.is_finite() {
            return Err(InversionError::NonFiniteCost { cost: initial_cost });
        }
        observer(&Iterate {
            iteration: 0,
            u: Pressures::from_fixed(&pt.u),
            cost: pt.cost,
        });
        let mut termination = Termination::MaxIterations;
        let mut iterations = 0;
        while iterations < s.max_iter {
            // 1-2. active set and the reduced Gauss-Newton step
            let g = prob.gradient(&pt);
            let h = prob.gauss_newton(&pt);
            let step = active_set_step(&h, &g, &pt.u, 0.0);
            // 3. first-order test: the projected step is tiny, or the Gauss-Newton model
            // predicts a negligible decrease for it
            let delta = project(&(pt.u + step), &pt.u) - pt.u;
            let predicted = -2.0 * g.dot(&delta) - delta.dot(&(h * delta));
            if delta.amax() <= s.tol || predicted.abs() <= s.tol * pt.cost {
                termination = Termination::Converged;
                break;
            }
            // 4. projected Armijo search, the scaled gradient as the fallback direction
            let next = self.line_search(&prob, &pt, &g, &step).or_else(|| {
                let scale = h.trace().max(f64::MIN_POSITIVE);
                let d = SVector::<f64, N>::from_fn(|i, _| {
                    if blocked(&pt.u, i, -g[i]) {
                        0.0
                    } else {
                        -g[i] / scale
                    }
                });
                self.line_search(&prob, &pt, &g, &d)
            });
            let Some(next) = next else {
                termination = Termination::Stalled;
                break;
            };
            pt = next;
            iterations += 1;
            observer(&Iterate {
                iteration: iterations,
                u: Pressures::from_fixed(&pt.u),
                cost: pt.cost,
            });
        }
        Ok(prob.solution(&pt, initial_cost, iterations, termination))
    }

    /// Armijo backtracking along `Π(u + α d)`.
    fn line_search<const N: usize>(
        &self,
        prob: &Problem<'_, N>,
        pt: &Point<N>,
        g: &SVector<f64, N>,
        d: &SVector<f64, N>,
    ) -> Option<Point<N>> {
        let mut alpha = 1.0;
        for _ in 0..=self.settings.max_halvings {
            let u = project(&(pt.u + d * alpha), &pt.u);
            let slope = g.dot(&(u - pt.u));
            if slope < 0.0 {
                let trial = prob.at(u);
                if trial.cost <= pt.cost + 2.0 * self.settings.armijo * slope {
                    return Some(trial);
                }
            }
            alpha *= 0.5;
        }
        None
    }
}

impl Default for RealTimeInverter {
    fn default() -> Self {
        Self {
            settings: RealTimeSettings::default(),
            previous: Pressures::zeros(Channels::THREE),
        }
    }
}

impl Inverter for RealTimeInverter {
    fn invert(
        &self,
        map: &StaticMap,
        p_ref: &Vector3<f64>,
        previous: &Pressures,
    ) -> Result<Inversion, InversionError> {
        self.invert_observed(map, p_ref, previous, |_| {})
    }

    fn previous(&self) -> Pressures {
        self.previous
    }

    fn set_previous(&mut self, previous: Pressures) {
        self.previous = previous;
    }
}

/// Every inverter is a feedforward solver for the controller: [`Inverter::step`], and on
/// an error (non-finite reference) the previous command is held.
impl<T: Inverter> FeedforwardSolver for T {
    fn solve(&mut self, map: &StaticMap, reference: &Vector3<f64>) -> Pressures {
        match self.step(map, reference) {
            Ok(sol) => sol.pressure,
            Err(_) => held(&self.previous(), map.p_max, map.channels()),
        }
    }

    fn reset(&mut self) {
        Inverter::reset(self);
    }

    fn warm_start(&mut self, previous: &Pressures) {
        self.set_previous(*previous);
    }
}

/// Feedforward pressures solved once, in order, for a known reference sequence (the paper
/// precomputed its trajectories with `fmincon`), then replayed: runs that share a reference
/// (trials with other noise seeds, gain screening) solve eq. (6) only once.
///
/// [`FeedforwardSolver::solve`] returns the stored pressure when `reference` is exactly the
/// next stored reference; once a reference departs from the sequence (a user's marker, a
/// reset-free restart) it asks the fallback solver from then on, so the answer is always
/// that of a real solve.
#[derive(Debug, Clone)]
pub struct Precomputed<S> {
    table: std::sync::Arc<[(Vector3<f64>, Pressures)]>,
    next: usize,
    fallback: S,
}

impl<S: FeedforwardSolver + Clone> Precomputed<S> {
    /// Solves `references` in order with a copy of `solver` (so warm starts chain exactly
    /// as they would online) and keeps `solver` itself as the fallback.
    pub fn new(map: &StaticMap, references: &[Vector3<f64>], solver: S) -> Self {
        let mut online = solver.clone();
        let table = references
            .iter()
            .map(|r| (*r, online.solve(map, r)))
            .collect();
        Self {
            table,
            next: 0,
            fallback: solver,
        }
    }
}

impl<S: FeedforwardSolver> FeedforwardSolver for Precomputed<S> {
    fn solve(&mut self, map: &StaticMap, reference: &Vector3<f64>) -> Pressures {
        if let Some((r, p)) = self.table.get(self.next)
            && r == reference
        {
            self.next += 1;
            return *p;
        }
        self.next = usize::MAX;
        self.fallback.solve(map, reference)
    }

    fn reset(&mut self) {
        self.next = 0;
        self.fallback.reset();
    }
}

// ---------------------------------------------------------------------------------------
// The offline solver.

/// The offline solver of eq. (6) for precomputed trajectories (the paper used `fmincon`):
/// bounded Levenberg-Marquardt from several starts, keeping the lowest cost.
///
/// Starts: the warm start (the previous command), the centre of the cube and the eight
/// corners of `[c, 1 − c]³` (`c = corner`, 0.15 by default: with 0.2 the start nearest a reference at u = (0.9, 0.1, 0.1) fell into a local minimum on a chamber's bound, which the property test found). From each, at most `max_iter`
/// iterations of:
/// 1. converged if the projected half gradient `‖Π(u − g) − u‖∞ ≤ gradient_tol`;
/// 2. the active-set step of `(H + μI)_FF s_F = −g_F`, projected: `Δ = Π(u + s) − u`;
///    converged if `‖Δ‖∞ ≤ step_tol`;
/// 3. gain ratio `ρ = (J(u) − J(u + Δ)) / (−2gᵀΔ − ΔᵀHΔ)`; accept if J decreased and the
///    predicted decrease is positive, then `μ ← μ max(⅓, 1 − (2ρ − 1)³)` (Nielsen 1999);
///    otherwise `μ ← μν`, `ν ← 2ν` ([`Termination::Stalled`] once μ exceeds 1e30).
///
/// `μ` starts at `1e-3 max diag H`. Ties between starts go to the earlier one.
///
/// ```
/// use nalgebra::{DMatrix, Vector3};
/// use softctl_core::control::inversion::{Inverter, OfflineInverter, OfflineSettings, Regularization};
/// use softctl_core::identify::static_map::{Basis, StaticMap};
///
/// let w = DMatrix::from_row_slice(4, 3, &[
///     0.0, 0.0, 180.0,
///     0.0, 100.0, 30.0,
///     -87.0, -50.0, 30.0,
///     87.0, -50.0, 30.0,
/// ]);
/// let map = StaticMap { basis: Basis::new(softctl_core::chambers::Channels::THREE, 1), w, p_max: 241.0 };
/// let settings = OfflineSettings { regularization: Regularization::none(), ..Default::default() };
/// let lm = OfflineInverter::new(settings).unwrap();
/// let p = Vector3::new(100.0, 50.0, 20.0);
/// let sol = lm.invert(&map, &map.predict(&p), &softctl_core::Pressures::zeros(softctl_core::Channels::THREE)).unwrap();
/// assert!((sol.pressure.fixed::<3>() - p).amax() < 1e-6);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineInverter {
    settings: OfflineSettings,
    /// The previous command `P_{k−1}`, kPa: the first start and the centre of the λ_ΔP term.
    pub previous: Pressures,
}

/// The most starts of [`OfflineInverter`]: the warm start, the centre, and 2ⁿ corners
/// (n ≤ 3) or 2n axis points (n > 3).
const MAX_STARTS: usize = 2 + 2 * crate::chambers::MAX_CHANNELS;

impl OfflineInverter {
    /// A solver with `settings` (validated) and the previous command 0 kPa.
    pub fn new(settings: OfflineSettings) -> Result<Self, InversionError> {
        settings.validate()?;
        Ok(Self {
            settings,
            previous: Pressures::zeros(Channels::THREE),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &OfflineSettings {
        &self.settings
    }

    /// The starts for the warm start `u_prev` (scaled), in order, and their count: the
    /// warm start, the centre, then for n ≤ 3 the 2ⁿ corners of `[c, 1 − c]ⁿ`, for n > 3
    /// (2ⁿ corners would be up to 256 solves) the 2n points `½ ± (½ − c)` along each axis.
    fn starts<const N: usize>(
        &self,
        u_prev: &SVector<f64, N>,
    ) -> ([SVector<f64, N>; MAX_STARTS], usize) {
        let (lo, hi) = (self.settings.corner, 1.0 - self.settings.corner);
        let mut s = [SVector::repeat(0.5); MAX_STARTS];
        s[0] = *u_prev;
        if N <= 3 {
            for (k, start) in s[2..2 + (1 << N)].iter_mut().enumerate() {
                *start = SVector::from_fn(|i, _| if k >> i & 1 == 1 { hi } else { lo });
            }
            (s, 2 + (1 << N))
        } else {
            for i in 0..N {
                s[2 + 2 * i][i] = lo;
                s[3 + 2 * i][i] = hi;
            }
            (s, 2 + 2 * N)
        }
    }

    /// Bounded Levenberg-Marquardt from `start`: the final point, iterations, why it stopped.
    fn levenberg_marquardt<const N: usize>(
        &self,
        prob: &Problem<'_, N>,
        start: &SVector<f64, N>,
    ) -> (Point<N>, usize, Termination) {
        let s = &self.settings;
        let mut pt = prob.at(*start);
        let mut g = prob.gradient(&pt);
        let mut h = prob.gauss_newton(&pt);
        let mut mu = 1e-3 * h.diagonal().max().max(1e-12);
        let mut nu = 2.0;
        for it in 0..s.max_iter {
            // 1. first-order test
            if projected_gradient(&pt.u, &g) <= s.gradient_tol {
                return (pt, it, Termination::Converged);
            }
            // 2. damped active-set step, projected
            let step = active_set_step(&h, &g, &pt.u, mu);
            let delta = project(&(pt.u + step), &pt.u) - pt.u;
            if delta.amax() <= s.step_tol {
                return (pt, it, Termination::Converged);
            }
            // 3. gain ratio and damping update
            let trial = prob.at(pt.u + delta);
            let predicted = -2.0 * g.dot(&delta) - delta.dot(&(h * delta));
            if trial.cost < pt.cost && predicted > 0.0 {
                let rho = (pt.cost - trial.cost) / predicted;
                pt = trial;
                g = prob.gradient(&pt);
                h = prob.gauss_newton(&pt);
                mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                nu = 2.0;
            } else {
                mu *= nu;
                nu *= 2.0;
                if !mu.is_finite() || mu > 1e30 {
                    return (pt, it + 1, Termination::Stalled);
                }
            }
        }
        (pt, s.max_iter, Termination::MaxIterations)
    }
}

impl Default for OfflineInverter {
    fn default() -> Self {
        Self {
            settings: OfflineSettings::default(),
            previous: Pressures::zeros(Channels::THREE),
        }
    }
}

impl OfflineInverter {
    /// [`Inverter::invert`] for a map of `N` chambers.
    fn invert_n<const N: usize>(
        &self,
        map: &StaticMap,
        p_ref: &Vector3<f64>,
        previous: &SVector<f64, N>,
    ) -> Result<Inversion, InversionError> {
        let prob = Problem::<N>::new(map, p_ref, previous, &self.settings.regularization)?;
        let initial_cost = prob.at(prob.u_prev).cost;
        if !initial_cost.is_finite() {
            return Err(InversionError::NonFiniteCost { cost: initial_cost });
        }
        let (starts, count) = self.starts(&prob.u_prev);
        let mut best = self.levenberg_marquardt(&prob, &starts[0]);
        for start in &starts[1..count] {
            let run = self.levenberg_marquardt(&prob, start);
            if run.0.cost < best.0.cost {
                best = run;
            }
        }
        let (pt, iterations, termination) = best;
        Ok(prob.solution(&pt, initial_cost, iterations, termination))
    }
}

impl Inverter for OfflineInverter {
    fn invert(
        &self,
        map: &StaticMap,
        p_ref: &Vector3<f64>,
        previous: &Pressures,
    ) -> Result<Inversion, InversionError> {
        crate::with_channels!(map.channels(), N => {
            self.invert_n::<N>(map, p_ref, &warm::<N>(previous))
        })
    }

    fn previous(&self) -> Pressures {
        self.previous
    }

    fn set_previous(&mut self, previous: Pressures) {
        self.previous = previous;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::static_map::Basis;
    use nalgebra::{DMatrix, Matrix3};

    /// A quadratic map with a fold, like an identified one.
    fn map() -> StaticMap {
        let w = DMatrix::from_row_slice(
            10,
            3,
            &[
                -7.0, -1.1, 200.5, 13.1, -228.6, 15.4, 200.5, 63.1, 19.9, -134.0, 113.4, 31.9,
                -6.2, 89.5, -65.6, -76.1, 8.5, -76.1, 8.4, -41.6, -81.2, -0.3, -9.4, 66.0, -14.5,
                -7.6, 71.2, 14.6, 17.6, 74.6,
            ],
        );
        StaticMap {
            basis: Basis::new(crate::chambers::Channels::THREE, 2),
            w,
            p_max: 241.0,
        }
    }

    #[test]
    fn settings_are_validated() {
        let bad_reg = Regularization {
            lambda_p: -1.0,
            lambda_dp: 10.0,
        };
        assert!(matches!(
            RealTimeInverter::new(RealTimeSettings {
                regularization: bad_reg,
                ..Default::default()
            }),
            Err(InversionError::BadRegularization { .. })
        ));
        let nan_reg = Regularization {
            lambda_p: 1.0,
            lambda_dp: f64::NAN,
        };
        assert!(nan_reg.validate().is_err());
        for s in [
            RealTimeSettings {
                max_iter: 0,
                ..Default::default()
            },
            RealTimeSettings {
                tol: f64::NAN,
                ..Default::default()
            },
            RealTimeSettings {
                max_halvings: 61,
                ..Default::default()
            },
            RealTimeSettings {
                armijo: 0.5,
                ..Default::default()
            },
        ] {
            assert!(matches!(
                RealTimeInverter::new(s),
                Err(InversionError::BadSetting { .. })
            ));
        }
        for s in [
            OfflineSettings {
                max_iter: 0,
                ..Default::default()
            },
            OfflineSettings {
                gradient_tol: -1.0,
                ..Default::default()
            },
            OfflineSettings {
                step_tol: f64::INFINITY,
                ..Default::default()
            },
            OfflineSettings {
                corner: 0.7,
                ..Default::default()
            },
            OfflineSettings {
                regularization: bad_reg,
                ..Default::default()
            },
        ] {
            assert!(OfflineInverter::new(s).is_err());
        }
        assert!(RealTimeSettings::default().validate().is_ok());
        assert!(OfflineSettings::default().validate().is_ok());
    }

    #[test]
    fn bad_inputs_are_errors_and_leave_the_state_alone() {
        let m = map();
        let mut gn = RealTimeInverter {
            previous: Vector3::new(10.0, 20.0, 30.0).into(),
            ..Default::default()
        };
        let nan = Vector3::new(f64::NAN, 0.0, 200.0);
        assert!(matches!(
            gn.step(&m, &nan),
            Err(InversionError::NonFiniteReference { .. })
        ));
        assert_eq!(gn.previous.fixed::<3>(), Vector3::new(10.0, 20.0, 30.0));
        // the controller interface holds the previous command instead
        assert_eq!(
            FeedforwardSolver::solve(&mut gn, &m, &nan).fixed::<3>(),
            Vector3::new(10.0, 20.0, 30.0)
        );
        let inf_prev = Vector3::new(0.0, f64::INFINITY, 0.0);
        let p = Vector3::new(0.0, 0.0, 200.0);
        assert!(matches!(
            gn.invert(&m, &p, &crate::chambers::Pressures::from(inf_prev)),
            Err(InversionError::NonFinitePrevious { .. })
        ));
        let lm = OfflineInverter::default();
        assert!(matches!(
            lm.invert(
                &m,
                &nan,
                &crate::chambers::Pressures::from(Vector3::zeros())
            ),
            Err(InversionError::NonFiniteReference { .. })
        ));
        let mut bad = m.clone();
        bad.p_max = 0.0;
        assert!(matches!(
            gn.invert(
                &bad,
                &p,
                &crate::chambers::Pressures::from(Vector3::zeros())
            ),
            Err(InversionError::BadPressureScale(_))
        ));
        // a finite reference whose square overflows: an error, and the controller holds
        let absurd = Vector3::new(1e200, 0.0, 0.0);
        assert!(matches!(
            gn.invert(
                &m,
                &absurd,
                &crate::chambers::Pressures::from(Vector3::zeros())
            ),
            Err(InversionError::NonFiniteCost { .. })
        ));
        let mut held_gn = gn.clone();
        held_gn.previous = Vector3::new(1.0, 2.0, 3.0).into();
        assert_eq!(
            FeedforwardSolver::solve(&mut held_gn, &m, &absurd).fixed::<3>(),
            Vector3::new(1.0, 2.0, 3.0)
        );
        let mut nan_map = m.clone();
        nan_map.w[(3, 1)] = f64::NAN;
        assert!(matches!(
            lm.invert(
                &nan_map,
                &p,
                &crate::chambers::Pressures::from(Vector3::zeros())
            ),
            Err(InversionError::NonFiniteCost { .. })
        ));
        // an out-of-range previous command is clamped, not refused
        let sol = gn
            .invert(
                &m,
                &p,
                &crate::chambers::Pressures::from(Vector3::new(-50.0, 400.0, 100.0)),
            )
            .unwrap();
        assert!(
            sol.pressure
                .fixed::<3>()
                .iter()
                .all(|v| (0.0..=241.0).contains(v))
        );
    }

    #[test]
    fn exact_inverse_of_a_reachable_point_without_regularization() {
        let m = map();
        let p = Vector3::new(80.0, 120.0, 60.0);
        let target = m.predict(&p);
        let none = Regularization::none();
        let gn = RealTimeInverter::new(RealTimeSettings {
            regularization: none,
            ..Default::default()
        })
        .unwrap();
        let sol = gn
            .invert(
                &m,
                &target,
                &crate::chambers::Pressures::from(p + Vector3::repeat(5.0)),
            )
            .unwrap();
        assert_eq!(sol.termination, Termination::Converged);
        assert!((sol.tip - target).norm() < 1e-6, "{sol:?}");
        let lm = OfflineInverter::new(OfflineSettings {
            regularization: none,
            ..Default::default()
        })
        .unwrap();
        let sol = lm
            .invert(
                &m,
                &target,
                &crate::chambers::Pressures::from(Vector3::zeros()),
            )
            .unwrap();
        assert!((sol.tip - target).norm() < 1e-6, "{sol:?}");
    }

    #[test]
    fn unreachable_reference_lands_on_the_bounds() {
        let m = map();
        // far above the workspace: every chamber as low as possible is not it; the map
        // grows in z with pressure, so the optimum presses the upper bounds
        let far = Vector3::new(0.0, 0.0, 400.0);
        let gn = RealTimeInverter::default();
        let lm = OfflineInverter::default();
        let a = gn
            .invert(
                &m,
                &far,
                &crate::chambers::Pressures::from(Vector3::repeat(120.0)),
            )
            .unwrap();
        let b = lm
            .invert(
                &m,
                &far,
                &crate::chambers::Pressures::from(Vector3::repeat(120.0)),
            )
            .unwrap();
        assert!(b.cost <= a.cost * (1.0 + 1e-9));
        for sol in [a, b] {
            assert!(sol.u.iter().any(|&v| v >= 1.0), "{sol:?}");
            assert!(sol.cost <= sol.initial_cost);
        }
    }

    #[test]
    fn cholesky_solve_matches_nalgebra_and_refuses_singular_matrices() {
        let a = Matrix3::new(
            4.0e4, 1.0e3, 5.0e2, 1.0e3, 3.0e4, 2.0e2, 5.0e2, 2.0e2, 2.0e1,
        );
        let b = Vector3::new(1.0, -2.0, 3.0);
        let want = a.cholesky().unwrap().solve(&b);
        let got = cholesky_solve(&a, &b).unwrap();
        assert!((got - want).amax() <= 1e-12 * want.amax());
        let singular = Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 3.0, 6.0, 9.0);
        assert!(cholesky_solve(&singular, &b).is_none());
        assert!(cholesky_solve(&(a * f64::NAN), &b).is_none());
        // and the reduced solve falls back to something finite
        let s = solve_free(&singular, &b, &[true; 3], 0.0);
        assert!(s.iter().all(|v| v.is_finite()));
        // the same LDLᵀ for six chambers against nalgebra's Cholesky, on a random SPD matrix
        let x = nalgebra::SMatrix::<f64, 6, 6>::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        let a6 = x * x.transpose() + nalgebra::SMatrix::<f64, 6, 6>::identity() * 0.5;
        let b6 = nalgebra::SVector::<f64, 6>::from_fn(|i, _| i as f64 - 2.5);
        let want = a6.cholesky().unwrap().solve(&b6);
        let got = cholesky_solve(&a6, &b6).unwrap();
        assert!((got - want).amax() <= 1e-10 * want.amax(), "{got} {want}");
        assert!(cholesky_solve(&(x * 0.0), &b6).is_none());
    }

    #[test]
    fn active_set_step_never_pushes_out_of_the_box() {
        let h = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        let u = Vector3::new(0.0, 1.0, 0.5);
        // gradient pointing out at both bounds: both fixed
        let s = active_set_step(&h, &Vector3::new(1.0, -1.0, 0.3), &u, 0.0);
        assert!(s.x.abs() < 1e-300 && s.y.abs() < 1e-300);
        assert!((s.z + 0.15).abs() < 1e-12);
        // gradient pointing in at u1 = 0 but the coupled Newton step pointing out: fixed
        let u = Vector3::new(0.0, 0.5, 0.5);
        let g = Vector3::new(-0.1, 0.0, -4.0);
        assert!(solve_free(&h, &g, &[true; 3], 0.0).x < 0.0);
        let s = active_set_step(&h, &g, &u, 0.0);
        assert!(s.x.abs() < 1e-300 && s.z > 0.0, "{s:?}");
    }

    #[test]
    fn precomputed_replays_the_online_sequence_and_falls_back_when_it_departs() {
        let map = map();
        let refs: Vec<Vector3<f64>> = (0..20)
            .map(|k| {
                map.predict(&Vector3::new(
                    40.0 + 5.0 * k as f64,
                    100.0,
                    150.0 - 3.0 * k as f64,
                ))
            })
            .collect();
        let mut online = OfflineInverter::default();
        let want: Vec<Pressures> = refs.iter().map(|r| online.solve(&map, r)).collect();
        let mut pre = Precomputed::new(&map, &refs, OfflineInverter::default());
        for _ in 0..2 {
            for (r, w) in refs.iter().zip(&want) {
                assert_eq!(pre.solve(&map, r), *w);
            }
            FeedforwardSolver::reset(&mut pre);
        }
        // a reference off the sequence gets a real solve, and so does everything after it
        let off = map.predict(&Vector3::new(10.0, 20.0, 30.0));
        let mut fresh = OfflineInverter::default();
        assert_eq!(pre.solve(&map, &off), fresh.solve(&map, &off));
        assert_eq!(pre.solve(&map, &refs[1]), fresh.solve(&map, &refs[1]));
    }
}
