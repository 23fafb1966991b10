//! Rate-independent pressure hysteresis: a Prandtl–Ishlinskii sum of play operators whose
//! loop closes at 0 and p_max.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `p` | chamber pressure | kPa |
//! | `W` | loop width at p_max/2 ([`super::params::Hysteresis::width`]) | kPa |
//! | `n` | number of plays | 1 |
//! | `r_j = (W/2)(2j − 1)/n` | play thresholds, j = 1…n (their mean is W/2) | kPa |
//! | `y_j ← max(p − r_j, min(p + r_j, y_j))` | play operator j | kPa |
//! | `h = p − (1/n) Σ y_j` | the lag of the plays, in [−W/2, W/2] | kPa |
//! | `s(p) = 4 (p/p_max)(1 − p/p_max)` | shape: 0 at both ends, 1 at p_max/2 | 1 |
//! | `p̃ = p − s(p) h` | effective pressure the structure feels | kPa |
//!
//! On a slow ramp over the whole range every play saturates, `h = +W/2` loading and
//! `−W/2` unloading, so the branches are `p ∓ s(p) W/2` and differ by W at p_max/2. A bare
//! play operator would leave a remanent `W/2` at zero pressure (the actuator would not
//! return to its rest pose); the shape `s` closes the loop at both ends, as the
//! loading/unloading curves of an elastomer actuator meet at its rest pose. Inside the
//! range a reversal has a short, nearly flat stretch where the plays are stuck, the
//! backlash of a play operator; `W ≤ p_max/2` keeps both branches increasing in p.
//! (While the plays are stuck the shape still moves with p, so `p̃` can step back by a
//! hair: at most 0.002 kPa for W = 50 kPa and p_max = 241 kPa over every reversal point on a
//! 1 % grid, checked numerically; a small price for a loop that closes.)

/// The play operators of one chamber.
#[derive(Debug, Clone, PartialEq)]
pub struct Play {
    thresholds: Vec<f64>,
    y: Vec<f64>,
    p_max: f64,
}

impl Play {
    /// `plays` play operators for a loop of width `width` (kPa) on `[0, p_max]`, all at
    /// rest at zero pressure.
    pub fn new(width: f64, plays: usize, p_max: f64) -> Self {
        let n = plays.max(1);
        let thresholds = (1..=n)
            .map(|j| 0.5 * width * (2 * j - 1) as f64 / n as f64)
            .collect();
        Self {
            thresholds,
            y: vec![0.0; n],
            p_max,
        }
    }

    /// Moves the plays to chamber pressure `p` (kPa) and returns the effective pressure p̃.
    pub fn update(&mut self, p: f64) -> f64 {
        let mut sum = 0.0;
        for (y, &r) in self.y.iter_mut().zip(&self.thresholds) {
            *y = (p - r).max((p + r).min(*y));
            sum += *y;
        }
        let h = p - sum / self.y.len() as f64;
        let u = p / self.p_max;
        let s = 4.0 * u * (1.0 - u);
        p - s * h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn full_ramp_gives_the_width_at_mid_range_and_closes_at_the_ends() {
        let mut play = Play::new(40.0, 4, 200.0);
        let mut up = f64::NAN;
        for k in 0..=2000 {
            let p = 0.1 * k as f64;
            let e = play.update(p);
            if k == 1000 {
                up = e;
            }
            if k == 2000 {
                assert_abs_diff_eq!(e, 200.0, epsilon = 1e-12);
            }
        }
        let mut down = f64::NAN;
        for k in (0..=2000).rev() {
            let p = 0.1 * k as f64;
            let e = play.update(p);
            if k == 1000 {
                down = e;
            }
            if k == 0 {
                assert_abs_diff_eq!(e, 0.0, epsilon = 1e-12);
            }
        }
        assert_abs_diff_eq!(up, 80.0, epsilon = 1e-9);
        assert_abs_diff_eq!(down, 120.0, epsilon = 1e-9);
    }

    #[test]
    fn zero_width_is_the_identity() {
        let mut play = Play::new(0.0, 3, 241.0);
        for p in [0.0, 50.0, 241.0, 10.0, 130.0] {
            assert_abs_diff_eq!(play.update(p), p, epsilon = 1e-12);
        }
    }
}
