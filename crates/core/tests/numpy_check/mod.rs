//! The comparison of softctl's numbers with a numpy reference's, shared by the tests that
//! check the paper structure against `reference/paper_structure.py`.

use nalgebra::DMatrix;

pub const TOL: f64 = 1e-6;

/// Share of a quantity's largest reference entry below which entries are compared to it.
pub const SCALE: f64 = 1e-3;

/// The comparisons of one fixture: (quantity, largest relative difference) and the failures.
#[derive(Default)]
pub struct Check {
    pub measured: Vec<(String, f64)>,
    pub failures: Vec<String>,
}

impl Check {
    /// Compares `got` with `want` entry by entry (same length), recording the largest
    /// |a − b| / max(|b|, SCALE · max |b|).
    pub fn values(&mut self, what: &str, got: &[f64], want: &[f64]) {
        if got.len() != want.len() {
            self.failures.push(format!(
                "{what}: {} entries, the reference has {}",
                got.len(),
                want.len()
            ));
            return;
        }
        let largest = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        let floor = (SCALE * largest).max(f64::MIN_POSITIVE);
        let mut worst = (0.0f64, 0usize);
        for (i, (a, b)) in got.iter().zip(want).enumerate() {
            let rel = (a - b).abs() / b.abs().max(floor);
            // a NaN is the worst there is
            if rel.is_nan() || rel > worst.0 {
                worst = (if rel.is_nan() { f64::INFINITY } else { rel }, i);
            }
        }
        if worst.0 > TOL {
            let i = worst.1;
            self.failures.push(format!(
                "{what}[{i}]: softctl {:e}, reference {:e} (relative {:.2e})",
                got[i], want[i], worst.0
            ));
        }
        self.measured.push((what.to_owned(), worst.0));
    }

    pub fn matrix(&mut self, what: &str, got: &DMatrix<f64>, want: &DMatrix<f64>) {
        if got.shape() != want.shape() {
            self.failures.push(format!(
                "{what}: shape {:?}, the reference's {:?}",
                got.shape(),
                want.shape()
            ));
            return;
        }
        // row-major on both sides, so an index names the same entry
        let flat = |m: &DMatrix<f64>| m.transpose().iter().copied().collect::<Vec<_>>();
        self.values(what, &flat(got), &flat(want));
    }

    pub fn equal<T: PartialEq + std::fmt::Debug>(&mut self, what: &str, got: T, want: T) {
        if got != want {
            self.failures
                .push(format!("{what}: softctl {got:?}, reference {want:?}"));
        }
    }
}
