//! Eigenvalues of small nonsymmetric matrices, with a bounded iteration.
//!
//! nalgebra's `complex_eigenvalues()` runs its Schur iteration without a limit and can loop
//! forever on companion-like matrices (nalgebra issue #611), which is exactly the shape a
//! delay embedding produces. Here the Schur decomposition is attempted with an iteration
//! cap; if it does not converge, the matrix is balanced (a diagonal similarity, which keeps
//! the eigenvalues, Parlett & Reinsch 1969) and tried again, and failing that an error is
//! returned instead of hanging.

use nalgebra::{Complex, DMatrix};

/// The Schur iteration did not converge.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("eigenvalues of a {n}×{n} matrix did not converge within {iterations} iterations")]
pub struct EigenError {
    /// Matrix size.
    pub n: usize,
    /// Iteration cap used.
    pub iterations: usize,
}

/// Balances `m` in place by powers of two (no rounding error is introduced).
fn balance(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for _ in 0..100 {
        let mut done = true;
        for i in 0..n {
            let c: f64 = (0..n).filter(|&j| j != i).map(|j| m[(j, i)].abs()).sum();
            let r: f64 = (0..n).filter(|&j| j != i).map(|j| m[(i, j)].abs()).sum();
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let mut f = 1.0;
            let (mut c2, mut r2) = (c, r);
            while c2 < r2 / 2.0 {
                c2 *= 2.0;
                r2 /= 2.0;
                f *= 2.0;
            }
            while c2 > r2 * 2.0 {
                c2 /= 2.0;
                r2 *= 2.0;
                f /= 2.0;
            }
            if (c2 + r2) < 0.95 * (c + r) {
                done = false;
                for j in 0..n {
                    m[(i, j)] /= f;
                    m[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
}

/// Eigenvalues of a square matrix, or an error after a bounded number of iterations.
///
/// ```
/// use nalgebra::DMatrix;
/// // companion matrix of (x − 0.5)(x − 0.9): x² − 1.4x + 0.45
/// let c = DMatrix::from_row_slice(2, 2, &[1.4, -0.45, 1.0, 0.0]);
/// let mut ev: Vec<f64> = softctl_core::linalg::eigenvalues(&c).unwrap().iter().map(|l| l.re).collect();
/// ev.sort_by(f64::total_cmp);
/// assert!((ev[0] - 0.5).abs() < 1e-12 && (ev[1] - 0.9).abs() < 1e-12);
/// ```
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, EigenError> {
    let n = m.nrows();
    assert_eq!(n, m.ncols(), "eigenvalues of a non-square matrix");
    if n == 0 {
        return Ok(Vec::new());
    }
    let iterations = 200 * n;
    if let Some(s) = m.clone().try_schur(f64::EPSILON, iterations) {
        return Ok(s.complex_eigenvalues().iter().copied().collect());
    }
    let mut b = m.clone();
    balance(&mut b);
    match b.try_schur(f64::EPSILON, 4 * iterations) {
        Some(s) => Ok(s.complex_eigenvalues().iter().copied().collect()),
        None => Err(EigenError {
            n,
            iterations: 4 * iterations,
        }),
    }
}

/// Spectral radius max |λ|.
pub fn spectral_radius(m: &DMatrix<f64>) -> Result<f64, EigenError> {
    Ok(eigenvalues(m)?.iter().map(|l| l.norm()).fold(0.0, f64::max))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Companion matrix (first row −a₁ … −a_n) of the monic polynomial with these roots.
    fn companion(roots: &[Complex<f64>]) -> DMatrix<f64> {
        let mut c = vec![Complex::new(1.0, 0.0)];
        for r in roots {
            let mut next = vec![Complex::new(0.0, 0.0); c.len() + 1];
            for (i, a) in c.iter().enumerate() {
                next[i] += a;
                next[i + 1] -= a * r;
            }
            c = next;
        }
        let n = roots.len();
        let mut m = DMatrix::zeros(n, n);
        for j in 0..n {
            m[(0, j)] = -c[j + 1].re;
        }
        for i in 1..n {
            m[(i, i - 1)] = 1.0;
        }
        m
    }

    fn check(roots: &[Complex<f64>], tol: f64) {
        let ev = eigenvalues(&companion(roots)).unwrap();
        for r in roots {
            let best = ev
                .iter()
                .map(|l| (l - r).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(best < tol, "root {r} not found within {tol}: {ev:?}");
        }
    }

    #[test]
    fn companion_matrices_of_known_roots() {
        let c = |re, im| Complex::new(re, im);
        check(
            &[
                c(0.95, 0.0),
                c(0.5, 0.3),
                c(0.5, -0.3),
                c(-0.2, 0.0),
                c(0.1, 0.0),
            ],
            1e-9,
        );
        // a delay embedding's shape: 9×9 with roots inside the unit disc
        let roots: Vec<_> = (0..9)
            .map(|k| Complex::from_polar(0.3 + 0.07 * k as f64, 0.0))
            .collect();
        check(&roots, 1e-6);
    }

    #[test]
    fn repeated_and_defective_eigenvalues() {
        // double root: the companion matrix is a defective (Jordan) block; the eigenvalues
        // are then only accurate to about sqrt(machine epsilon)
        let c = |re| Complex::new(re, 0.0);
        check(&[c(0.7), c(0.7), c(0.2)], 1e-6);
        let jordan = DMatrix::from_row_slice(3, 3, &[0.9, 1.0, 0.0, 0.0, 0.9, 1.0, 0.0, 0.0, 0.9]);
        let rho = spectral_radius(&jordan).unwrap();
        assert!((rho - 0.9).abs() < 1e-9, "{rho}");
    }

    #[test]
    fn zero_and_shift_matrices_do_not_hang() {
        // a nilpotent 6×6 Jordan block: the eigenvalue 0 is perturbed to about ε^(1/6) ≈ 3e-3
        // by any backward-stable method; what matters is that it returns
        let shift = DMatrix::from_fn(6, 6, |i, j| if i == j + 1 { 1.0 } else { 0.0 });
        assert!(spectral_radius(&shift).unwrap() < 1e-2);
        assert!(spectral_radius(&DMatrix::zeros(4, 4)).unwrap().abs() < 1e-300);
        // rotation by 90°: eigenvalues ±i
        let rot = DMatrix::from_row_slice(2, 2, &[0.0, -1.0, 1.0, 0.0]);
        assert!((spectral_radius(&rot).unwrap() - 1.0).abs() < 1e-12);
    }
}
