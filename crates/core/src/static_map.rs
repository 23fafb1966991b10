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
//! Equilibria come from the holds of a staircase record (DESIGN.md "Holds"): a hold is a
//! maximal run of rows with identical command; its equilibrium is the mean tip position
//! over its final 0.5 s; holds shorter than 1 s are skipped.

use nalgebra::{DMatrix, DVector, Vector3};

use crate::dataset::Sample;

/// A monomial basis of total degree ≤ `degree` in the three scaled pressures.
///
/// Order (DESIGN.md): graded by degree; within a degree, monomials with fewer distinct
/// variables first, then lexicographic by descending exponents of (u1, u2, u3). For d = 2
/// this is exactly the paper's eq. (2): `1, u1, u2, u3, u1², u2², u3², u1u2, u1u3, u2u3`.
///
/// ```
/// use softctl_core::static_map::Basis;
/// let b = Basis::new(2);
/// assert_eq!(b.len(), 10);
/// assert_eq!(b.exponents()[4], [2, 0, 0]);
/// assert_eq!(b.exponents()[7], [1, 1, 0]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Basis {
    degree: usize,
    exponents: Vec<[u8; 3]>,
}

impl Basis {
    /// The basis of total degree ≤ `degree`.
    pub fn new(degree: usize) -> Self {
        let mut exponents = Vec::new();
        for d in 0..=degree {
            let mut deg: Vec<[u8; 3]> = Vec::new();
            for a in (0..=d).rev() {
                for b in (0..=d - a).rev() {
                    deg.push([a as u8, b as u8, (d - a - b) as u8]);
                }
            }
            // fewer distinct variables first; the stable sort keeps the lexicographic order
            deg.sort_by_key(|e| e.iter().filter(|&&x| x > 0).count());
            exponents.extend(deg);
        }
        Self { degree, exponents }
    }

    /// Total degree.
    pub fn degree(&self) -> usize {
        self.degree
    }

    /// Number of basis functions q = C(d + 3, 3).
    pub fn len(&self) -> usize {
        self.exponents.len()
    }

    /// Whether the basis is empty (never: it always holds the constant).
    pub fn is_empty(&self) -> bool {
        self.exponents.is_empty()
    }

    /// Exponents of each basis function, in order.
    pub fn exponents(&self) -> &[[u8; 3]] {
        &self.exponents
    }

    /// Θ(u) for scaled pressures `u`, written into `out` (length q).
    pub fn eval_into(&self, u: &Vector3<f64>, out: &mut [f64]) {
        for (o, e) in out.iter_mut().zip(&self.exponents) {
            *o = u[0].powi(e[0] as i32) * u[1].powi(e[1] as i32) * u[2].powi(e[2] as i32);
        }
    }

    /// Θ(u) for scaled pressures `u`.
    pub fn eval(&self, u: &Vector3<f64>) -> DVector<f64> {
        let mut v = DVector::zeros(self.len());
        self.eval_into(u, v.as_mut_slice());
        v
    }
}

/// Per-axis and total RMSE, mm (DESIGN.md: total = √(x² + y² + z²) of the per-axis RMSEs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rmse {
    /// RMSE along X_A, Y_A, Z_A, mm.
    pub axis: Vector3<f64>,
    /// √(x² + y² + z²), mm.
    pub total: f64,
}

impl Rmse {
    /// RMSE of the rows of `residual` (m × 3).
    pub fn of(residual: &DMatrix<f64>) -> Self {
        let m = residual.nrows().max(1) as f64;
        let axis = Vector3::from_fn(|j, _| (residual.column(j).norm_squared() / m).sqrt());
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
    pub command: Vector3<f64>,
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
    let window = (EQUILIBRIUM_WINDOW / dt).round() as usize;
    let min_len = (MIN_HOLD / dt).round() as usize;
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

/// A fitted static map `p = Wᵀ Θ(P / P_max)`.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticMap {
    /// The basis Θ.
    pub basis: Basis,
    /// Coefficients W, q × 3, mm.
    pub w: DMatrix<f64>,
    /// Pressure scale P_max, kPa.
    pub p_max: f64,
}

impl StaticMap {
    /// The predicted equilibrium tip position for pressures `p` (kPa), mm.
    pub fn predict(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let theta = self.basis.eval(&(p / self.p_max));
        let y = self.w.tr_mul(&theta);
        Vector3::new(y[0], y[1], y[2])
    }
}

/// Fits eq. (5), `W = (ΦᵀΦ + λI)⁻¹ΦᵀY`, without forming the normal matrix: the ridge
/// problem is the least-squares problem `[Φ; √λ I] W = [Y; 0]`, solved by SVD, which stays
/// accurate when Φ is ill-conditioned (high degree, clustered pressures).
/// Returns `None` if there are no equilibria.
pub fn fit_static_map(
    eq: &[Equilibrium],
    degree: usize,
    lambda: f64,
    p_max: f64,
) -> Option<StaticMap> {
    if eq.is_empty() {
        return None;
    }
    let basis = Basis::new(degree);
    let (m, q) = (eq.len(), basis.len());
    let mut a = DMatrix::zeros(m + q, q);
    let mut y = DMatrix::zeros(m + q, 3);
    let mut row = vec![0.0; q];
    for (i, e) in eq.iter().enumerate() {
        basis.eval_into(&(e.command / p_max), &mut row);
        for j in 0..q {
            a[(i, j)] = row[j];
        }
        for k in 0..3 {
            y[(i, k)] = e.tip[k];
        }
    }
    for j in 0..q {
        a[(m + j, j)] = lambda.sqrt();
    }
    let w = a.svd(true, true).solve(&y, 0.0).ok()?;
    Some(StaticMap { basis, w, p_max })
}

/// In-sample RMSE of a map over the equilibria it was fitted on (Table I).
pub fn static_rmse(map: &StaticMap, eq: &[Equilibrium]) -> Rmse {
    let mut r = DMatrix::zeros(eq.len(), 3);
    for (i, e) in eq.iter().enumerate() {
        let d = e.tip - map.predict(&e.command);
        for k in 0..3 {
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
            assert_eq!(Basis::new(d).len(), q);
        }
        let b = Basis::new(2);
        let names: Vec<[u8; 3]> = b.exponents().to_vec();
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
        let eq: Vec<Equilibrium> = (0..40)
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
                    command: c,
                    tip,
                    first_row: 0,
                    samples: 25,
                }
            })
            .collect();
        let map = fit_static_map(&eq, 2, 1e-4, 241.0).unwrap();
        let b = Basis::new(2);
        let phi = DMatrix::from_fn(eq.len(), 10, |i, j| b.eval(&(eq[i].command / 241.0))[j]);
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
                    command: c,
                    tip: f(c / 241.0),
                    first_row: 0,
                    samples: 25,
                }
            })
            .collect();
        let map = fit_static_map(&eq, 2, 1e-12, 241.0).unwrap();
        assert!(static_rmse(&map, &eq).total < 1e-8);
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
                    command: Vector3::repeat(cmd),
                    pressure: Vector3::zeros(),
                    tip: Some(tip),
                });
                t += dt;
            }
        }
        let eq = equilibria(&rows, dt);
        assert_eq!(eq.len(), 2);
        // rows 125..150 of hold A: mean of k = 125..149 is 137
        assert_relative_eq!(eq[0].tip.x, 137.0, epsilon = 1e-12);
        assert_eq!(eq[1].command, Vector3::repeat(30.0));
        assert_relative_eq!(eq[1].tip.x, 87.0, epsilon = 1e-12);
    }
}
