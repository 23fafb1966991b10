//! The static equilibrium map, eq. (1)-(5) of Kumar & Barth: `p ≈ Wᵀ Θ(P)`.
//!
//! | symbol | meaning | shape / unit |
//! |---|---|---|
//! | `P` | chamber pressures | 3, kPa gauge |
//! | `u` | scaled pressures `P / P_max` | 3, 1 |
//! | `Θ(u)` | polynomial basis, graded order (see [`Basis`]) | q |
//! | `Φ` | stacked basis rows of the m equilibria, eq. (3) | m × q |
//! | `Y` | stacked equilibrium tip positions, eq. (4) | m × 3, mm |
//! | `W` | coefficients, eq. (5) `W = (ΦᵀΦ + λI)⁻¹ΦᵀY` | q × 3, mm |
//!
//! Equilibria come from the holds of a staircase record (docs/conventions.md, "Holds and equilibria"): a hold
//! maximal run of rows with identical command; its equilibrium is the mean tip position
//! over its final 0.5 s; holds shorter than 1 s are skipped.

use nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector3};

use crate::chambers::{Channels, MAX_CHANNELS, Outputs, Pressures};
use crate::identify::dataset::Sample;

/// A monomial basis of total degree ≤ `degree` in the n scaled pressures.
///
/// Order (docs/conventions.md): graded by degree; within a degree, monomials with fewer distinct
/// variables first, then lexicographic by descending exponents of (u1, …, un). For n = 3,
/// d = 2 this is exactly the paper's eq. (2): `1, u1, u2, u3, u1², u2², u3², u1u2, u1u3, u2u3`.
///
/// ```
/// use softctl_core::chambers::Channels;
/// use softctl_core::identify::static_map::Basis;
/// let b = Basis::new(Channels::THREE, 2);
/// assert_eq!(b.len(), 10);
/// assert_eq!(b.exponents()[4][..3], [2, 0, 0]);
/// assert_eq!(b.exponents()[7][..3], [1, 1, 0]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Basis {
    degree: usize,
    channels: Channels,
    exponents: Vec<[u8; MAX_CHANNELS]>,
    /// Each monomial's variables with a non-zero exponent, `(variable, exponent)` in
    /// variable order, and their count (at most the degree): the kernel multiplies only
    /// those (a factor u⁰ = 1 changes no product).
    factors: Vec<([(u8, u8); MAX_DEGREE], u8)>,
}

/// The highest degree of a static map.
pub const MAX_DEGREE: usize = 6;

impl Basis {
    /// The basis of total degree ≤ `degree` (at most [`MAX_DEGREE`]) in `channels`
    /// variables.
    pub fn new(channels: Channels, degree: usize) -> Self {
        let n = channels.get();
        let degree = degree.min(MAX_DEGREE);
        let mut exponents = Vec::new();
        for d in 0..=degree {
            let mut deg: Vec<[u8; MAX_CHANNELS]> = Vec::new();
            descending(n, d, 0, &mut [0; MAX_CHANNELS], &mut deg);
            // fewer distinct variables first; the stable sort keeps the lexicographic order
            deg.sort_by_key(|e| e.iter().filter(|&&x| x > 0).count());
            exponents.extend(deg);
        }
        let factors = exponents
            .iter()
            .map(|e| {
                let mut f = [(0u8, 0u8); MAX_DEGREE];
                let mut k = 0;
                for (v, &x) in e[..n].iter().enumerate() {
                    if x > 0 {
                        f[k] = (v as u8, x);
                        k += 1;
                    }
                }
                (f, k as u8)
            })
            .collect();
        Self {
            degree,
            channels,
            exponents,
            factors,
        }
    }

    /// Total degree.
    pub fn degree(&self) -> usize {
        self.degree
    }

    /// The number n of variables.
    pub fn channels(&self) -> Channels {
        self.channels
    }

    /// Number of basis functions q = C(d + n, n).
    pub fn len(&self) -> usize {
        self.exponents.len()
    }

    /// Whether the basis is empty (never: it always holds the constant).
    pub fn is_empty(&self) -> bool {
        self.exponents.is_empty()
    }

    /// Exponents of each basis function, in order (the first n entries of each are used).
    pub fn exponents(&self) -> &[[u8; MAX_CHANNELS]] {
        &self.exponents
    }

    /// The size C(d + n, n) of the basis of degree `degree` in `n` variables, without
    /// building it.
    pub fn size(n: usize, degree: usize) -> usize {
        // C(d + n, n) by the exact product formula, in u128 (d ≤ 6)
        let mut c: u128 = 1;
        for i in 1..=degree as u128 {
            c = c * (n as u128 + i) / i;
        }
        usize::try_from(c).unwrap_or(usize::MAX)
    }

    /// Θ(u) for scaled pressures `u` (n of them), written into `out` (length q).
    pub fn eval_into(&self, u: &[f64], out: &mut [f64]) {
        debug_assert_eq!(u.len(), self.channels.get());
        let pw = powers(u, self.degree);
        for (o, e) in out.iter_mut().zip(&self.exponents) {
            *o = u
                .iter()
                .enumerate()
                .map(|(v, _)| pw[v][e[v] as usize])
                .product();
        }
    }

    /// Θ(u) for scaled pressures `u`.
    pub fn eval(&self, u: &[f64]) -> DVector<f64> {
        let mut v = DVector::zeros(self.len());
        self.eval_into(u, v.as_mut_slice());
        v
    }

    /// The analytic Jacobian ∂Θ/∂u (q × n) at scaled pressures `u`.
    pub fn jacobian(&self, u: &[f64]) -> DMatrix<f64> {
        let n = u.len();
        let (pw, dpw) = powers_and_derivatives(u, self.degree);
        let mut out = DMatrix::zeros(self.len(), n);
        for (r, e) in self.exponents.iter().enumerate() {
            for v in 0..n {
                out[(r, v)] = (0..n)
                    .map(|w| {
                        if w == v {
                            dpw[w][e[w] as usize]
                        } else {
                            pw[w][e[w] as usize]
                        }
                    })
                    .product();
            }
        }
        out
    }
}

/// Every exponent vector of `n` variables, total `d`, from variable `v` on, in descending
/// lexicographic order.
fn descending(
    n: usize,
    d: usize,
    v: usize,
    current: &mut [u8; MAX_CHANNELS],
    out: &mut Vec<[u8; MAX_CHANNELS]>,
) {
    if v + 1 == n {
        current[v] = d as u8;
        out.push(*current);
        current[v] = 0;
        return;
    }
    for a in (0..=d).rev() {
        current[v] = a as u8;
        descending(n, d - a, v + 1, current, out);
    }
    current[v] = 0;
}

/// `pw[v][e] = u_v^e` for e ≤ `degree`.
fn powers(u: &[f64], degree: usize) -> [[f64; MAX_DEGREE + 1]; MAX_CHANNELS] {
    let mut pw = [[1.0f64; MAX_DEGREE + 1]; MAX_CHANNELS];
    for (row, &x) in pw.iter_mut().zip(u) {
        for e in 1..=degree {
            row[e] = row[e - 1] * x;
        }
    }
    pw
}

/// [`powers`] and `dpw[v][e] = e u_v^(e−1)`, the derivative of `u_v^e`.
#[allow(clippy::type_complexity)]
fn powers_and_derivatives(
    u: &[f64],
    degree: usize,
) -> (
    [[f64; MAX_DEGREE + 1]; MAX_CHANNELS],
    [[f64; MAX_DEGREE + 1]; MAX_CHANNELS],
) {
    let pw = powers(u, degree);
    let mut dpw = [[0.0f64; MAX_DEGREE + 1]; MAX_CHANNELS];
    for v in 0..u.len() {
        for e in 1..=degree {
            dpw[v][e] = e as f64 * pw[v][e - 1];
        }
    }
    (pw, dpw)
}

/// A vector of chamber values the static map takes: [`Pressures`] (any n, dispatched) or a
/// fixed-size `SVector<f64, N>` (the kernels' own).
pub trait ChamberValues {
    /// The n values.
    fn values(&self) -> &[f64];
}

impl ChamberValues for Pressures {
    fn values(&self) -> &[f64] {
        self.as_slice()
    }
}

impl<const N: usize> ChamberValues for SVector<f64, N> {
    fn values(&self) -> &[f64] {
        self.as_slice()
    }
}

/// Per-axis and total RMSE, mm (docs/conventions.md: total = √(x² + y² + z²) of the per-axis RMSEs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rmse {
    /// RMSE along X_A, Y_A, Z_A, mm (0 along Z_A for a planar tip).
    pub axis: Vector3<f64>,
    /// √(x² + y² + z²), mm.
    pub total: f64,
}

impl Rmse {
    /// RMSE of the rows of `residual` (k × m, m ≤ 3 columns: the tip coordinates).
    pub fn of(residual: &DMatrix<f64>) -> Self {
        let m = residual.nrows().max(1) as f64;
        let cols = residual.ncols().min(3);
        let axis = Vector3::from_fn(|j, _| {
            if j < cols {
                (residual.column(j).norm_squared() / m).sqrt()
            } else {
                0.0
            }
        });
        Self {
            axis,
            total: axis.norm(),
        }
    }
}

/// One hold's equilibrium.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equilibrium {
    /// The held command, kPa.
    pub command: Pressures,
    /// Mean tip position over the hold's final 0.5 s, mm.
    pub tip: Vector3<f64>,
    /// Row index of the hold's first sample.
    pub first_row: usize,
    /// Number of valid tip samples averaged.
    pub samples: usize,
}

/// Length of the averaging window at the end of each hold, s.
pub const EQUILIBRIUM_WINDOW: f64 = 0.5;
/// Holds shorter than this are skipped, s.
pub const MIN_HOLD: f64 = 1.0;

/// The equilibria of a staircase record sampled at `dt`: one per hold of at least
/// [`MIN_HOLD`], the mean of the valid tip samples in its final [`EQUILIBRIUM_WINDOW`].
/// A hold whose window has fewer than half of its samples valid is skipped rather than
/// averaged over a few survivors.
pub fn equilibria(samples: &[Sample], dt: f64) -> Vec<Equilibrium> {
    // at least one sample each, whatever the period
    let window = ((EQUILIBRIUM_WINDOW / dt).round() as usize).max(1);
    let min_len = ((MIN_HOLD / dt).round() as usize).max(window);
    let mut out = Vec::new();
    let mut start = 0;
    while start < samples.len() {
        let cmd = samples[start].command;
        let mut end = start + 1;
        while end < samples.len() && samples[end].command == cmd {
            end += 1;
        }
        if end - start >= min_len {
            let tail = &samples[end - window..end];
            let valid: Vec<Vector3<f64>> = tail.iter().filter_map(|s| s.tip).collect();
            if 2 * valid.len() >= window {
                let tip = valid.iter().sum::<Vector3<f64>>() / valid.len() as f64;
                out.push(Equilibrium {
                    command: cmd,
                    tip,
                    first_row: start,
                    samples: valid.len(),
                });
            }
        }
        start = end;
    }
    out
}

/// The largest basis a static map may have (q = C(d + n, n)): degree 6 in three
/// chambers has 84, degree 4 in six 210, degree 3 in eight 165.
pub const MAX_BASIS: usize = 210;

/// A fitted static map `p = Wᵀ Θ(P / P_max)`: n chamber pressures to m tip coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticMap {
    /// The basis Θ (its n is the map's).
    pub basis: Basis,
    /// Coefficients W, q × m, mm.
    pub w: DMatrix<f64>,
    /// Pressure scale P_max, kPa.
    pub p_max: f64,
}

impl StaticMap {
    /// The chamber count n.
    pub fn channels(&self) -> Channels {
        self.basis.channels
    }

    /// The number m of tip coordinates (the columns of W; 2 or 3).
    pub fn outputs(&self) -> usize {
        self.w.ncols().min(3)
    }

    /// The predicted equilibrium tip position for pressures `p` (kPa), mm: eq. (1). A
    /// planar map (m = 2) predicts `z = 0`.
    pub fn predict(&self, p: &impl ChamberValues) -> Vector3<f64> {
        let p = p.values();
        debug_assert_eq!(p.len(), self.basis.channels.get());
        let mut u = [0.0; MAX_CHANNELS];
        for (u, p) in u.iter_mut().zip(p) {
            *u = p / self.p_max;
        }
        let pw = powers(&u[..p.len()], self.basis.degree);
        let m = self.outputs();
        let mut y = Vector3::zeros();
        for (r, e) in self.basis.exponents.iter().enumerate() {
            let theta: f64 = (0..p.len()).map(|v| pw[v][e[v] as usize]).product();
            for a in 0..m {
                y[a] += self.w[(r, a)] * theta;
            }
        }
        y
    }

    /// The Jacobian ∂p/∂P of eq. (1) at pressures `p` (kPa), mm/kPa:
    /// `Wᵀ ∂Θ/∂u / P_max` (3 × N; a planar map's third row is zero).
    pub fn jacobian<const N: usize>(&self, p: &SVector<f64, N>) -> SMatrix<f64, 3, N> {
        self.predict_with_jacobian(p).1 / self.p_max
    }

    /// The Jacobian at any n (a `3 × n` matrix), for code that is not a kernel.
    pub fn jacobian_dyn(&self, p: &Pressures) -> DMatrix<f64> {
        crate::with_channels!(p.channels(), N => {
            let j = self.jacobian::<N>(&p.fixed());
            DMatrix::from_fn(3, N, |a, v| j[(a, v)])
        })
    }

    /// The prediction and the Jacobian with respect to the *scaled* pressures u = P/P_max
    /// (mm per unit of u), in one pass and without allocating: the kernel of the
    /// real-time inversion. `N` must be the map's n.
    pub fn predict_with_jacobian<const N: usize>(
        &self,
        p: &SVector<f64, N>,
    ) -> (Vector3<f64>, SMatrix<f64, 3, N>) {
        debug_assert_eq!(N, self.basis.channels.get());
        let u = p / self.p_max;
        let degree = self.basis.degree;
        let mut pw = [[1.0f64; MAX_DEGREE + 1]; N];
        let mut dpw = [[0.0f64; MAX_DEGREE + 1]; N];
        for v in 0..N {
            for e in 1..=degree {
                pw[v][e] = pw[v][e - 1] * u[v];
                dpw[v][e] = e as f64 * pw[v][e - 1];
            }
        }
        let m = self.outputs();
        let q = self.basis.len();
        let w = self.w.as_slice(); // column-major: coefficient (r, a) at a·q + r
        let mut y = Vector3::zeros();
        let mut j = SMatrix::<f64, 3, N>::zeros();
        if N <= 3 {
            // few variables: the dense product over all N, unrolled, is the fastest
            for (r, e) in self.basis.exponents.iter().enumerate() {
                // θ and ∂θ/∂u_v by prefix and suffix products of the N factors
                let mut f = [0.0; N];
                for v in 0..N {
                    f[v] = pw[v][e[v] as usize];
                }
                let mut prefix = [1.0; N];
                for v in 1..N {
                    prefix[v] = prefix[v - 1] * f[v - 1];
                }
                let mut suffix = 1.0;
                let mut d = [0.0; N];
                for v in (0..N).rev() {
                    d[v] = prefix[v] * suffix * dpw[v][e[v] as usize];
                    suffix *= f[v];
                }
                for a in 0..m {
                    let w = w[a * q + r];
                    y[a] += w * suffix;
                    for v in 0..N {
                        j[(a, v)] += w * d[v];
                    }
                }
            }
            return (y, j);
        }
        // more variables: only each monomial's non-zero exponents (at most the degree)
        for (r, (factors, count)) in self.basis.factors.iter().enumerate() {
            let factors = &factors[..*count as usize];
            // θ = Π u_v^e over the factors, and ∂θ/∂u_v = e u_v^(e−1) Π_{others}
            let mut theta = 1.0;
            for &(v, e) in factors {
                theta *= pw[v as usize][e as usize];
            }
            for a in 0..m {
                y[a] += w[a * q + r] * theta;
            }
            for (i, &(v, e)) in factors.iter().enumerate() {
                let mut d = dpw[v as usize][e as usize];
                for (k, &(o, eo)) in factors.iter().enumerate() {
                    if k != i {
                        d *= pw[o as usize][eo as usize];
                    }
                }
                for a in 0..m {
                    j[(a, v as usize)] += w[a * q + r] * d;
                }
            }
        }
        (y, j)
    }
}

impl StaticMap {
    /// An example map of degree 2 for `channels` bellows evenly spaced at
    /// φ_i = 90° + 360° (i − 1)/n (the paper's layout for n = 3), scale `p_max`: each chamber
    /// pulls the tip 60 mm away from itself at full pressure (easing off quadratically), and
    /// every chamber lengthens the actuator; the rest pose is 200 mm below the base. For
    /// examples, tests and benchmarks of any chamber count: it is not an identified map.
    ///
    /// ```
    /// use softctl_core::chambers::{Channels, Pressures};
    /// use softctl_core::identify::static_map::StaticMap;
    /// let map = StaticMap::example(Channels::new(6).unwrap(), 241.0);
    /// let rest = map.predict(&Pressures::zeros(map.channels()));
    /// assert_eq!(rest.z, 200.0);
    /// // equal pressures in every chamber: no bending
    /// let even = map.predict(&Pressures::repeat(map.channels(), 120.0));
    /// assert!(even.x.abs() < 1e-9 && even.y.abs() < 1e-9 && even.z > rest.z);
    /// ```
    pub fn example(channels: Channels, p_max: f64) -> Self {
        let basis = Basis::new(channels, 2);
        let n = channels.get();
        let phi =
            |v: usize| std::f64::consts::FRAC_PI_2 + std::f64::consts::TAU * v as f64 / n as f64;
        let mut w = DMatrix::zeros(basis.len(), 3);
        for (r, e) in basis.exponents().iter().enumerate() {
            let vars: Vec<usize> = (0..n).filter(|&v| e[v] > 0).collect();
            let degree: u8 = e[..n].iter().sum();
            match (degree, vars.as_slice()) {
                (0, _) => w[(r, 2)] = 200.0,
                (1, [v]) => {
                    w[(r, 0)] = -60.0 * phi(*v).cos();
                    w[(r, 1)] = -60.0 * phi(*v).sin();
                    w[(r, 2)] = 90.0 / n as f64;
                }
                (2, [v]) => {
                    w[(r, 0)] = 15.0 * phi(*v).cos();
                    w[(r, 1)] = 15.0 * phi(*v).sin();
                    w[(r, 2)] = -15.0 / n as f64;
                }
                (2, [_, _]) => w[(r, 2)] = -10.0 / (n * n) as f64,
                _ => {}
            }
        }
        Self { basis, w, p_max }
    }
}

/// Why a static map cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StaticMapError {
    /// Fewer equilibria than basis functions (plus one, so the fit is not an interpolation).
    #[error(
        "{found} equilibria are too few for a degree-{degree} map ({needed} needed: one more than its {q} basis functions)"
    )]
    TooFewEquilibria {
        /// Equilibria found.
        found: usize,
        /// Equilibria needed.
        needed: usize,
        /// Degree asked for.
        degree: usize,
        /// Basis size.
        q: usize,
    },
    /// The equilibria do not excite every basis function (e.g. a constant pressure).
    #[error(
        "the equilibrium pressures span rank {rank} of the {needed} basis functions of degree {degree}: the excitation does not vary every chamber"
    )]
    RankDeficient {
        /// Numerical rank of Φ.
        rank: usize,
        /// Basis size.
        needed: usize,
        /// Degree asked for.
        degree: usize,
    },
    /// Degree outside 1-6.
    #[error("degree {0} is not supported (1 to 6)")]
    BadDegree(usize),
    /// A basis larger than [`MAX_BASIS`].
    #[error(
        "a degree-{degree} map in {channels} chambers has {q} basis functions, more than the {MAX_BASIS} softctl fits: choose a lower degree"
    )]
    BasisTooLarge {
        /// Degree asked for.
        degree: usize,
        /// Chamber count.
        channels: usize,
        /// Basis size.
        q: usize,
    },
    /// Equilibria of different chamber counts.
    #[error("equilibria of {found} chambers among ones of {expected}")]
    MixedChannels {
        /// The first equilibrium's count.
        expected: usize,
        /// Another's.
        found: usize,
    },
    /// Ridge parameter negative or not finite.
    #[error("ridge parameter {0} must be finite and ≥ 0")]
    BadLambda(f64),
}

/// Relative singular-value threshold below which Φ is considered rank deficient.
pub const RANK_TOLERANCE: f64 = 1e-10;

fn design(
    eq: &[Equilibrium],
    basis: &Basis,
    p_max: f64,
    outputs: Outputs,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let (k, q, m) = (eq.len(), basis.len(), outputs.get());
    let mut phi = DMatrix::zeros(k, q);
    let mut y = DMatrix::zeros(k, m);
    let mut row = vec![0.0; q];
    for (i, e) in eq.iter().enumerate() {
        basis.eval_into((e.command / p_max).as_slice(), &mut row);
        for j in 0..q {
            phi[(i, j)] = row[j];
        }
        for a in 0..m {
            y[(i, a)] = e.tip[a];
        }
    }
    (phi, y)
}

fn ridge_solve(phi: &DMatrix<f64>, y: &DMatrix<f64>, lambda: f64) -> DMatrix<f64> {
    let (m, q) = phi.shape();
    let out = y.ncols();
    let mut a = DMatrix::zeros(m + q, q);
    a.view_mut((0, 0), (m, q)).copy_from(phi);
    let mut b = DMatrix::zeros(m + q, out);
    b.view_mut((0, 0), (m, out)).copy_from(y);
    for j in 0..q {
        a[(m + j, j)] = lambda.sqrt();
    }
    // full-column-rank by construction for λ > 0; for λ = 0 the rank check ran first
    a.svd(true, true)
        .solve(&b, 0.0)
        .unwrap_or_else(|_| DMatrix::zeros(q, out))
}

/// Fits eq. (5), `W = (ΦᵀΦ + λI)⁻¹ΦᵀY`, without forming the normal matrix: the ridge
/// problem is the least-squares problem `[Φ; √λ I] W = [Y; 0]`, solved by SVD, which stays
/// accurate when Φ is ill-conditioned (high degree, clustered pressures).
///
/// Refuses a fit with no more equilibria than basis functions, and one whose equilibria
/// do not excite every basis function (numerical rank of Φ below q; relative tolerance
/// [`RANK_TOLERANCE`]), since the ridge would then return a meaningless, λ-driven map.
/// n is the equilibria's; the map has `outputs` tip coordinates.
pub fn fit_static_map(
    eq: &[Equilibrium],
    degree: usize,
    lambda: f64,
    p_max: f64,
    outputs: Outputs,
) -> Result<StaticMap, StaticMapError> {
    let channels = check_fit(eq, degree, lambda)?;
    let basis = Basis::new(channels, degree);
    let q = basis.len();
    if eq.len() < q + 1 {
        return Err(StaticMapError::TooFewEquilibria {
            found: eq.len(),
            needed: q + 1,
            degree,
            q,
        });
    }
    let (phi, y) = design(eq, &basis, p_max, outputs);
    let sv = phi.singular_values();
    let rank = sv
        .iter()
        .filter(|&&s| s > RANK_TOLERANCE * sv.max())
        .count();
    if rank < q {
        return Err(StaticMapError::RankDeficient {
            rank,
            needed: q,
            degree,
        });
    }
    let w = ridge_solve(&phi, &y, lambda);
    Ok(StaticMap { basis, w, p_max })
}

/// The chamber count of the equilibria, after checking the degree, the basis size, λ and
/// that every equilibrium has the same n.
fn check_fit(eq: &[Equilibrium], degree: usize, lambda: f64) -> Result<Channels, StaticMapError> {
    if !(1..=MAX_DEGREE).contains(&degree) {
        return Err(StaticMapError::BadDegree(degree));
    }
    if !(lambda.is_finite() && lambda >= 0.0) {
        return Err(StaticMapError::BadLambda(lambda));
    }
    let channels = eq.first().map_or(Channels::THREE, |e| e.command.channels());
    if let Some(e) = eq.iter().find(|e| e.command.channels() != channels) {
        return Err(StaticMapError::MixedChannels {
            expected: channels.get(),
            found: e.command.channels().get(),
        });
    }
    let q = Basis::size(channels.get(), degree);
    if q > MAX_BASIS {
        return Err(StaticMapError::BasisTooLarge {
            degree,
            channels: channels.get(),
            q,
        });
    }
    Ok(channels)
}

/// k-fold cross-validated RMSE of the static map: equilibrium i belongs to fold `i % k`
/// (the staircase levels are independent draws, so interleaved folds are as good as random
/// ones and need no seed); each fold is predicted by the map fitted on the others.
pub fn cross_validated_rmse(
    eq: &[Equilibrium],
    degree: usize,
    lambda: f64,
    p_max: f64,
    outputs: Outputs,
    k: usize,
) -> Result<Rmse, StaticMapError> {
    let k = k.max(2);
    let channels = check_fit(eq, degree, lambda)?;
    // every training set must itself be a valid fit
    let train_min = eq.len() - eq.len().div_ceil(k);
    let q = Basis::size(channels.get(), degree);
    if train_min < q + 1 {
        return Err(StaticMapError::TooFewEquilibria {
            found: train_min,
            needed: q + 1,
            degree,
            q,
        });
    }
    let m = outputs.get();
    let mut r = DMatrix::zeros(eq.len(), m);
    for f in 0..k {
        let train: Vec<Equilibrium> = eq
            .iter()
            .enumerate()
            .filter(|(i, _)| i % k != f)
            .map(|(_, e)| *e)
            .collect();
        let map = fit_static_map(&train, degree, lambda, p_max, outputs)?;
        for (i, e) in eq.iter().enumerate().filter(|(i, _)| i % k == f) {
            let d = e.tip - map.predict(&e.command);
            for a in 0..m {
                r[(i, a)] = d[a];
            }
        }
    }
    Ok(Rmse::of(&r))
}

/// In-sample RMSE of a map over the equilibria it was fitted on (Table I).
pub fn static_rmse(map: &StaticMap, eq: &[Equilibrium]) -> Rmse {
    let m = map.outputs();
    let mut r = DMatrix::zeros(eq.len(), m);
    for (i, e) in eq.iter().enumerate() {
        let d = e.tip - map.predict(&e.command);
        for k in 0..m {
            r[(i, k)] = d[k];
        }
    }
    Rmse::of(&r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn basis_sizes_are_binomial() {
        for (d, q) in [(1, 4), (2, 10), (3, 20), (4, 35), (6, 84)] {
            assert_eq!(Basis::new(Channels::THREE, d).len(), q);
        }
        let b = Basis::new(Channels::THREE, 2);
        let names: Vec<[u8; 3]> = b.exponents().iter().map(|e| [e[0], e[1], e[2]]).collect();
        assert_eq!(
            names,
            vec![
                [0, 0, 0],
                [1, 0, 0],
                [0, 1, 0],
                [0, 0, 1],
                [2, 0, 0],
                [0, 2, 0],
                [0, 0, 2],
                [1, 1, 0],
                [1, 0, 1],
                [0, 1, 1]
            ]
        );
    }

    #[test]
    fn ridge_fit_equals_the_normal_equations() {
        // an independent computation of eq. (5) by the explicit normal equations, well
        // conditioned here so both must agree
        let eq = synthetic(40);
        let map = fit_static_map(&eq, 2, 1e-4, 241.0, Outputs::SPATIAL).unwrap();
        let b = Basis::new(Channels::THREE, 2);
        let phi = DMatrix::from_fn(eq.len(), 10, |i, j| {
            b.eval((eq[i].command / 241.0).as_slice())[j]
        });
        let y = DMatrix::from_fn(eq.len(), 3, |i, k| eq[i].tip[k]);
        let normal = phi.tr_mul(&phi) + DMatrix::identity(10, 10) * 1e-4;
        let w = normal.try_inverse().unwrap() * phi.tr_mul(&y);
        assert_relative_eq!(map.w, w, max_relative = 1e-8, epsilon = 1e-8);
    }

    #[test]
    fn exact_quadratic_is_recovered_with_tiny_rmse() {
        let f = |u: Vector3<f64>| {
            Vector3::new(3.0 * u.x - u.y * u.z, 10.0 * u.y * u.y, 190.0 + u.x * u.z)
        };
        let eq: Vec<Equilibrium> = (0..60)
            .map(|i| {
                let c = Vector3::new(
                    (i * 37 % 241) as f64,
                    (i * 91 % 241) as f64,
                    (i * 53 % 241) as f64,
                );
                Equilibrium {
                    command: c.into(),
                    tip: f(c / 241.0),
                    first_row: 0,
                    samples: 25,
                }
            })
            .collect();
        let map = fit_static_map(&eq, 2, 1e-12, 241.0, Outputs::SPATIAL).unwrap();
        assert!(static_rmse(&map, &eq).total < 1e-8);
    }

    #[test]
    fn basis_jacobian_matches_finite_differences() {
        let b = Basis::new(Channels::THREE, 5);
        let u = Vector3::new(0.3, 0.71, 0.52);
        let jac = b.jacobian(u.as_slice());
        for v in 0..3 {
            let h = 1e-6;
            let mut up = u;
            let mut dn = u;
            up[v] += h;
            dn[v] -= h;
            let fd = (b.eval(up.as_slice()) - b.eval(dn.as_slice())) / (2.0 * h);
            for r in 0..b.len() {
                assert_relative_eq!(jac[(r, v)], fd[r], epsilon = 1e-8);
            }
        }
    }

    #[test]
    fn map_jacobian_matches_finite_differences() {
        let eq = synthetic(80);
        let map = fit_static_map(&eq, 3, 1e-4, 241.0, Outputs::SPATIAL).unwrap();
        let p = Vector3::new(60.0, 170.0, 120.0);
        let j = map.jacobian(&p);
        for v in 0..3 {
            let mut up = p;
            let mut dn = p;
            up[v] += 1e-4;
            dn[v] -= 1e-4;
            let fd = (map.predict(&up) - map.predict(&dn)) / 2e-4;
            for o in 0..3 {
                assert_relative_eq!(j[(o, v)], fd[o], epsilon = 1e-7, max_relative = 1e-6);
            }
        }
    }

    fn synthetic(n: usize) -> Vec<Equilibrium> {
        (0..n)
            .map(|i| {
                let c = Vector3::new(
                    (i * 37 % 241) as f64,
                    (i * 91 % 241) as f64,
                    (i * 53 % 241) as f64,
                );
                let tip = Vector3::new(
                    c.x * 0.3 - c.y * 0.1,
                    (c.y * c.z).sqrt(),
                    190.0 + 0.001 * c.x * c.x,
                );
                Equilibrium {
                    command: c.into(),
                    tip,
                    first_row: 0,
                    samples: 25,
                }
            })
            .collect()
    }

    #[test]
    fn refuses_too_few_and_rank_deficient_equilibria() {
        let eq = synthetic(10);
        assert_eq!(
            fit_static_map(&eq, 2, 1e-4, 241.0, Outputs::SPATIAL).unwrap_err(),
            StaticMapError::TooFewEquilibria {
                found: 10,
                needed: 11,
                degree: 2,
                q: 10
            }
        );
        // chamber 3 never moves: its basis functions are constant or copies of others
        let flat: Vec<Equilibrium> = synthetic(40)
            .into_iter()
            .map(|mut e| {
                e.command[2] = 50.0;
                e
            })
            .collect();
        assert!(matches!(
            fit_static_map(&flat, 2, 1e-4, 241.0, Outputs::SPATIAL),
            Err(StaticMapError::RankDeficient { needed: 10, .. })
        ));
        assert!(matches!(
            fit_static_map(&eq, 7, 1e-4, 241.0, Outputs::SPATIAL),
            Err(StaticMapError::BadDegree(7))
        ));
    }

    #[test]
    fn cross_validation_is_worse_than_in_sample_and_flags_overfitting() {
        let eq = synthetic(60);
        let ins = static_rmse(
            &fit_static_map(&eq, 2, 1e-4, 241.0, Outputs::SPATIAL).unwrap(),
            &eq,
        );
        let cv = cross_validated_rmse(&eq, 2, 1e-4, 241.0, Outputs::SPATIAL, 5).unwrap();
        assert!(cv.total >= ins.total);
        // an exact quadratic is predicted out of sample as well as in sample
        let f = |u: Vector3<f64>| {
            Vector3::new(3.0 * u.x - u.y * u.z, 10.0 * u.y * u.y, 190.0 + u.x * u.z)
        };
        let exact: Vec<Equilibrium> = eq
            .iter()
            .map(|e| Equilibrium {
                tip: f(e.command.fixed::<3>() / 241.0),
                ..*e
            })
            .collect();
        assert!(
            cross_validated_rmse(&exact, 2, 1e-12, 241.0, Outputs::SPATIAL, 5)
                .unwrap()
                .total
                < 1e-6
        );
    }

    #[test]
    fn equilibria_average_the_last_half_second_and_skip_short_holds() {
        let dt = 0.02;
        let mut rows = Vec::new();
        let mut t = 0.0;
        // hold A: 3 s with tip rising linearly, hold B: 0.5 s (skipped), hold C: 2 s constant
        for (cmd, n) in [(10.0, 150), (20.0, 25), (30.0, 100)] {
            for k in 0..n {
                let tip = Vector3::new(k as f64, 0.0, cmd);
                rows.push(Sample {
                    t,
                    command: Vector3::repeat(cmd).into(),
                    pressure: None,
                    tip: Some(tip),
                });
                t += dt;
            }
        }
        let eq = equilibria(&rows, dt);
        assert_eq!(eq.len(), 2);
        // rows 125..150 of hold A: mean of k = 125..149 is 137
        assert_relative_eq!(eq[0].tip.x, 137.0, epsilon = 1e-12);
        assert_eq!(eq[1].command, Vector3::repeat(30.0).into());
        assert_relative_eq!(eq[1].tip.x, 87.0, epsilon = 1e-12);
    }

    #[test]
    fn the_kernel_matches_finite_differences_and_predict_for_every_chamber_count() {
        // n ≤ 3 takes the dense product, n > 3 the sparse one: both against a central
        // difference of `predict`, and the value against `predict`, on a degree-3 map with
        // every coefficient non-zero
        fn check<const N: usize>() {
            let ch = Channels::new(N).unwrap();
            let basis = Basis::new(ch, 3);
            let q = basis.len();
            let w = DMatrix::from_fn(q, 3, |r, a| ((r * 7 + a * 3) % 11) as f64 - 4.5);
            let map = StaticMap {
                basis,
                w,
                p_max: 241.0,
            };
            let p = nalgebra::SVector::<f64, N>::from_fn(|i, _| 40.0 + 23.0 * i as f64);
            let (y, ju) = map.predict_with_jacobian(&p);
            assert!((y - map.predict(&p)).amax() < 1e-9 * y.amax().max(1.0));
            let jp = ju / 241.0;
            for v in 0..N {
                let (mut up, mut dn) = (p, p);
                up[v] += 1e-4;
                dn[v] -= 1e-4;
                let fd = (map.predict(&up) - map.predict(&dn)) / 2e-4;
                for a in 0..3 {
                    assert_relative_eq!(jp[(a, v)], fd[a], epsilon = 1e-6, max_relative = 1e-6);
                }
            }
        }
        check::<1>();
        check::<2>();
        check::<3>();
        check::<4>();
        check::<6>();
        check::<8>();
    }
}
