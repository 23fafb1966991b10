//! Eigenvalues of small nonsymmetric matrices, with a bounded iteration.
//!
//! nalgebra's `complex_eigenvalues()` runs its Schur iteration without a limit and can loop
//! forever on companion-like matrices (github.com/dimforge/nalgebra/issues/611), which is exactly the shape a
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
    if let Some(s) = b.clone().try_schur(f64::EPSILON, 4 * iterations) {
        return Ok(s.complex_eigenvalues().iter().copied().collect());
    }
    // a matrix measured rather than built (a finite-difference Jacobian) carries rounding
    // noise at 1e-10 of its norm, and the deflation test at machine epsilon can stall on
    // it; a tolerance of 1e-12 still gives the eigenvalues to that order
    if let Some(s) = b.clone().try_schur(1e-12, 4 * iterations) {
        return Ok(s.complex_eigenvalues().iter().copied().collect());
    }
    // a defective eigenvalue (a Jordan block: an observer's repeated 1 − L) can stall the
    // shifted QR iteration for good; a perturbation of 1e-11 of the norm splits it, moving
    // the eigenvalues by at most about (1e-11)^(1/m) for a block of size m — 1e-4 for m = 3,
    // far below what a stability margin is read at
    let scale = b.amax().max(f64::MIN_POSITIVE);
    let mut c = b;
    for ((i, j), v) in c.iter_mut().enumerate().map(|(k, v)| ((k % n, k / n), v)) {
        *v += 1e-11 * scale * ((((i * 7 + j * 13) % 11) as f64) / 5.0 - 1.0);
    }
    match c.try_schur(1e-12, 4 * iterations) {
        Some(s) => Ok(s.complex_eigenvalues().iter().copied().collect()),
        None => Err(EigenError {
            n,
            iterations: 4 * iterations,
        }),
    }
}

/// Spectral radius max |λ|: from the eigenvalues, or, when the Schur iteration does not
/// converge (a defective eigenvalue it cannot deflate), by [`spectral_radius_by_powers`].
pub fn spectral_radius(m: &DMatrix<f64>) -> Result<f64, EigenError> {
    match eigenvalues(m) {
        Ok(ev) => Ok(ev.iter().map(|l| l.norm()).fold(0.0, f64::max)),
        Err(e) => spectral_radius_by_powers(m).ok_or(e),
    }
}

/// Spectral radius by Gelfand's formula ρ = lim ‖Mᵏ‖^(1/k), with k = 2⁴⁰ reached by
/// repeated squaring (normalised each time, the logarithm of the scale carried apart):
/// no eigen decomposition, so a defective eigenvalue does not matter. A Jordan block of
/// size m adds a factor k^((m−1)/k) = 1 + O(1e-11). `None` for a matrix that is not
/// finite.
pub fn spectral_radius_by_powers(m: &DMatrix<f64>) -> Option<f64> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let s0 = m.norm();
    if s0 == 0.0 {
        return Some(0.0);
    }
    let mut a = m / s0;
    // M^(2^j) = exp(log) · a, with ‖a‖ = 1
    let mut log = s0.ln();
    for j in 0..40 {
        let sq = &a * &a;
        let s = sq.norm();
        if s == 0.0 {
            // nilpotent after 2^(j+1) steps
            return Some(0.0);
        }
        a = sq / s;
        log = 2.0 * log + s.ln();
        if j == 39 {
            return Some((log / 2f64.powi(40)).exp());
        }
    }
    None
}

/// Whether the dominant eigenvalue of `m` is real and positive, by the power iteration: the
/// normalised iterate settles on an eigenvector `v` with `Mv = ρv` (within 1e-8 of ‖v‖)
/// only when the dominant eigenvalue is a positive real one; a complex pair turns it, a
/// negative one flips it. For the fallback when the eigenvalues cannot be computed.
pub fn dominant_is_positive_real(m: &DMatrix<f64>, rho: f64) -> bool {
    let n = m.nrows();
    if n == 0 || !(rho.is_finite() && rho > 0.0) {
        return false;
    }
    // a fixed start with every component present
    let mut v = nalgebra::DVector::from_fn(n, |i, _| 1.0 + 0.37 * (i as f64).sin());
    v /= v.norm();
    for _ in 0..20_000 {
        let w = m * &v;
        let norm = w.norm();
        if norm == 0.0 || !norm.is_finite() {
            return false;
        }
        let w = w / norm;
        if (&w - &v).norm() < 1e-10 {
            return ((m * &w) - &w * rho).norm() < 1e-8 * rho.max(1e-12);
        }
        v = w;
    }
    false
}

#[cfg(test)]
mod power_tests {
    use super::*;

    #[test]
    fn gelfand_agrees_with_the_eigenvalues_and_handles_jordan_blocks() {
        // a rotation-scaling block (ρ = 0.95) beside a 3×3 Jordan block at 0.9
        let mut m = DMatrix::zeros(5, 5);
        let (c, s) = (0.95 * 0.3f64.cos(), 0.95 * 0.3f64.sin());
        m[(0, 0)] = c;
        m[(0, 1)] = -s;
        m[(1, 0)] = s;
        m[(1, 1)] = c;
        for i in 2..5 {
            m[(i, i)] = 0.9;
            if i < 4 {
                m[(i, i + 1)] = 1.0;
            }
        }
        let rho = spectral_radius_by_powers(&m).unwrap();
        assert!((rho - 0.95).abs() < 1e-9, "{rho}");
        // the Jordan block alone: ρ = 0.9 despite the polynomial growth of its powers
        let j = m.view((2, 2), (3, 3)).into_owned();
        assert!((spectral_radius_by_powers(&j).unwrap() - 0.9).abs() < 1e-9);
        assert_eq!(spectral_radius_by_powers(&DMatrix::zeros(3, 3)), Some(0.0));
        // the dominant mode is the rotation: not a positive real one; that of a triangular
        // matrix with 0.9 on top is (a defective one converges only like 1/k, too slowly to
        // be told, and counts as not real)
        assert!(!dominant_is_positive_real(&m, rho));
        let t = DMatrix::from_row_slice(3, 3, &[0.9, 1.0, 0.5, 0.0, 0.4, 2.0, 0.0, 0.0, -0.3]);
        assert!(dominant_is_positive_real(&t, 0.9));
        assert!(!dominant_is_positive_real(&(-&t), 0.9));
    }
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
