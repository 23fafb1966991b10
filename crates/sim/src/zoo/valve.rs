//! The zoo's valves: a pure dead time on the command (a ring buffer at 1 kHz), then a
//! first-order pressure lag with separate fill and exhaust time constants.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `u_j` | command issued at inner step j, saturated to [0, p_max] | kPa |
//! | `n_d = round(τ_d / h)` | dead time in inner steps | 1 |
//! | `c_j = u_{j − n_d}` | what the valve acts on at step j (0 before the first command) | kPa |
//! | `p_{j+1} = c_j + (p_j − c_j) e^{−h/τ}` | chamber pressure, `τ = τ_fill` if `c_j > p_j`, else `τ_exhaust` | kPa |
//!
//! The lag is exact for the held `c_j`, so after a step of the command at t = 0 the chamber
//! pressure is `c (1 − e^{−(t − τ_d)/τ_fill})` at every inner step `t ≥ τ_d`, and never
//! leaves the interval spanned by its start and the command: it cannot exceed p_max.

/// Dead time and pressure lag of the three chambers.
#[derive(Debug, Clone, PartialEq)]
pub struct Valves {
    ring: Vec<[f64; 3]>,
    head: usize,
    decay_fill: f64,
    decay_exhaust: f64,
    pressure: [f64; 3],
}

impl Valves {
    /// Vented chambers behind a dead time of `dead_steps` inner steps of `h` s, with lag
    /// time constants `tau_fill`, `tau_exhaust` (s).
    pub fn new(dead_steps: usize, h: f64, tau_fill: f64, tau_exhaust: f64) -> Self {
        Self {
            ring: vec![[0.0; 3]; dead_steps + 1],
            head: 0,
            decay_fill: (-h / tau_fill).exp(),
            decay_exhaust: (-h / tau_exhaust).exp(),
            pressure: [0.0; 3],
        }
    }

    /// One inner step with command `u` (kPa, already saturated): returns the chamber
    /// pressures at the end of the step, kPa.
    pub fn step(&mut self, u: [f64; 3]) -> [f64; 3] {
        // ring buffer: write the newest, read the one `dead_steps` steps old
        self.ring[self.head] = u;
        self.head = (self.head + 1) % self.ring.len();
        let c = self.ring[self.head];
        for (p, c) in self.pressure.iter_mut().zip(c) {
            let decay = if c > *p {
                self.decay_fill
            } else {
                self.decay_exhaust
            };
            *p = c + (*p - c) * decay;
        }
        self.pressure
    }

    /// Chamber pressures now, kPa.
    pub fn pressure(&self) -> [f64; 3] {
        self.pressure
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn dead_time_then_exact_lag() {
        let mut v = Valves::new(7, 1e-3, 0.05, 0.1);
        let mut first = None;
        for j in 0..200 {
            let p = v.step([100.0, 0.0, 0.0]);
            if p[0] > 0.0 && first.is_none() {
                first = Some(j);
            }
        }
        // the command of step 0 acts in step 7 and shows at its end
        assert_eq!(first, Some(7));
        let expected = 100.0 * (1.0 - (-(200.0 - 7.0) * 1e-3 / 0.05_f64).exp());
        assert_abs_diff_eq!(v.pressure()[0], expected, epsilon = 1e-9);
    }

    #[test]
    fn no_dead_time_acts_at_once() {
        let mut v = Valves::new(0, 1e-3, 0.05, 0.1);
        assert!(v.step([10.0, 0.0, 0.0])[0] > 0.0);
    }
}
