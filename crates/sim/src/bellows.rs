//! The tension law of one TPU bellow (docs/simulator.md §2):
//!
//! `F = f(e) + Σ_j g_j [f(e) − f(ξ_j)] + α_h |f(e)| w + η k_t(e) ė`
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `f(e)` | elastic backbone: linear core k0 with exponential knees | N |
//! | `ξ_j` | Prony branch states (Fung's quasi-linear viscoelasticity), `ξ̇_j = (e − ξ_j)/τ_j` | m |
//! | `w` | normalised Bouc-Wen hysteresis state in [−1, 1] | 1 |
//! | `k_t` | tangent stiffness f′(e) | N/m |

/// ψ(x) = eˣ − 1 − x for x > 0, else 0 (argument capped at 30 to stay finite).
fn knee(x: f64) -> f64 {
    if x > 0.0 {
        let x = x.min(30.0);
        x.exp_m1() - x
    } else {
        0.0
    }
}

/// The elastic backbone of one bellow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backbone {
    /// Linear-core stiffness k0, N/m.
    pub k0: f64,
    /// Extension knee e_ke, m.
    pub e_ke: f64,
    /// Extension stiffening length ℓ_e, m.
    pub l_e: f64,
    /// Compression knee e_kc, m.
    pub e_kc: f64,
    /// Compression stiffening length ℓ_c, m.
    pub l_c: f64,
}

impl Backbone {
    /// `f(e) = k0 e + k0 ℓ_e ψ((e − e_ke)/ℓ_e) − k0 ℓ_c ψ((−e − e_kc)/ℓ_c)`, N.
    #[inline]
    pub fn force(&self, e: f64) -> f64 {
        self.k0
            * (e + self.l_e * knee((e - self.e_ke) / self.l_e)
                - self.l_c * knee((-e - self.e_kc) / self.l_c))
    }

    /// Tangent stiffness k_t = f′(e), N/m.
    #[inline]
    pub fn stiffness(&self, e: f64) -> f64 {
        // k0 (1 + ψ'(x_e) + ψ'(x_c)) with ψ'(x) = eˣ − 1 beyond each knee
        let dpsi = |x: f64| if x > 0.0 { x.min(30.0).exp_m1() } else { 0.0 };
        self.k0 * (1.0 + dpsi((e - self.e_ke) / self.l_e) + dpsi((-e - self.e_kc) / self.l_c))
    }
}

/// Rate of the normalised Bouc-Wen state (n = 1, A = 1, β = γ = ½):
/// `ẇ = (ė/δ_h)(1 − ½(|w| + sgn(ė) w))`.
#[inline]
pub fn bouc_wen_rate(w: f64, e_dot: f64, delta_h: f64) -> f64 {
    let sgn = if e_dot > 0.0 {
        1.0
    } else if e_dot < 0.0 {
        -1.0
    } else {
        0.0
    };
    (e_dot / delta_h) * (1.0 - 0.5 * (w.abs() + sgn * w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const B: Backbone = Backbone {
        k0: 1881.0,
        e_ke: 0.03,
        l_e: 0.008,
        e_kc: 0.03,
        l_c: 0.008,
    };

    #[test]
    fn linear_inside_the_knees() {
        for e in [-0.029, -0.01, 0.0, 0.015, 0.0299] {
            assert_relative_eq!(B.force(e), 1881.0 * e, epsilon = 1e-12);
            assert_relative_eq!(B.stiffness(e), 1881.0, epsilon = 1e-9);
        }
    }

    #[test]
    fn stiffness_is_the_derivative_of_force() {
        for e in [-0.045, -0.031, 0.0, 0.034, 0.044, 0.05] {
            let h = 1e-7;
            let fd = (B.force(e + h) - B.force(e - h)) / (2.0 * h);
            assert_relative_eq!(B.stiffness(e), fd, max_relative = 1e-6);
        }
    }

    #[test]
    fn long_term_full_pressure_extension_is_about_44_mm() {
        // docs/simulator.md §7: long-term full-pressure extension 44 mm, tangent stiffness
        // 10.9 kN/m there. Long term the Prony branches relax, so A_eff·241 kPa = f(e).
        let force = 5.3e-4 * 241e3;
        let (mut lo, mut hi) = (0.0, 0.1);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if B.force(mid) < force {
                lo = mid
            } else {
                hi = mid
            }
        }
        assert!((lo - 0.044).abs() < 1.5e-3, "extension {lo}");
        assert!(
            (B.stiffness(lo) - 10.9e3).abs() < 0.1 * 10.9e3,
            "stiffness {}",
            B.stiffness(lo)
        );
    }

    #[test]
    fn bouc_wen_saturates_at_plus_minus_one() {
        // integrate a long monotone extension: w → 1, then reversal drives it to −1
        let mut w = 0.0;
        for _ in 0..300_000 {
            w += 1e-4 * bouc_wen_rate(w, 0.01, 0.0015);
        }
        assert_relative_eq!(w, 1.0, epsilon = 1e-6);
        for _ in 0..300_000 {
            w += 1e-4 * bouc_wen_rate(w, -0.01, 0.0015);
        }
        assert_relative_eq!(w, -1.0, epsilon = 1e-6);
        // closed form on loading from 0: w(x) = 1 − exp(−x/δ_h) for x = travelled elongation
        let mut w = 0.0;
        let (de, n) = (1e-7, 15_000);
        for _ in 0..n {
            w += bouc_wen_rate(w, de, 0.0015);
        }
        assert_relative_eq!(
            w,
            1.0 - (-(n as f64) * de / 0.0015f64).exp(),
            epsilon = 1e-4
        );
    }
}
