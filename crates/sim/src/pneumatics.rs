//! Chamber pneumatics (docs/simulator.md §3): ISO 6358 (Sanville) valve flow and the polytropic
//! chamber pressure dynamics of Richer & Hurmuzlu (2000).
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `C` | sonic conductance of the path | m³/(s Pa) |
//! | `b` | critical pressure ratio | 1 |
//! | `r` | downstream/upstream pressure ratio | 1 |
//! | `ṁ` | mass flow into the chamber | kg/s |

use crate::params::RHO0;

/// Pressure ratio above which ψ(r) is linearised to zero flow (laminar), which keeps the
/// ODE non-stiff near equal pressures.
pub const R_LAMINAR: f64 = 0.999;

/// ISO 6358 mass flow from `p_u` to `p_d` (Pa absolute) through conductance `c` with
/// critical ratio `b`, kg/s; negative when the flow goes from `p_d` to `p_u`.
///
/// `q = C ρ0 P_up ψ(r)`, ψ = 1 for r ≤ b, ψ = √(1 − ((r − b)/(1 − b))²) for b < r < 0.999,
/// and linear to zero above.
#[inline]
pub fn iso6358(c: f64, b: f64, p_u: f64, p_d: f64) -> f64 {
    let (sgn, up, dn) = if p_u >= p_d {
        (1.0, p_u, p_d)
    } else {
        (-1.0, p_d, p_u)
    };
    let r = dn / up;
    let psi = if r <= b {
        1.0
    } else if r < R_LAMINAR {
        let x = (r - b) / (1.0 - b);
        (1.0 - x * x).max(0.0).sqrt()
    } else {
        let x = (R_LAMINAR - b) / (1.0 - b);
        (1.0 - x * x).max(0.0).sqrt() * (1.0 - r) / (1.0 - R_LAMINAR)
    };
    sgn * c * RHO0 * up * psi
}

/// Conductance of one port for the delayed spool position `x` (normalised, ±1), given the
/// overlap and the full-open conductance: `C_max sat((x − x_lap)/(1 − x_lap))`.
#[inline]
pub fn port_opening(x: f64, lap: f64) -> f64 {
    ((x - lap) / (1.0 - lap)).clamp(0.0, 1.0)
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact zeros and ones of a clamp
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn choked_flow_at_six_bar_is_2_7_g_per_s() {
        // docs/simulator.md §3: choked flow at 6 bar abs supply with C = 3.8e-9 is 2.7 g/s
        let q = iso6358(3.8e-9, 0.35, 6.0e5, 101_325.0);
        assert!((q - 2.7e-3).abs() < 0.05e-3, "{q}");
    }

    #[test]
    fn festo_nominal_flow_gives_the_conductance() {
        // Q_N = 100 l/min ANR from 6 to 5 bar gauge: C = Q_N / (p1 ψ(p2/p1)) ≈ 3.8e-9
        let (p1, p2) = (7.013e5, 6.013e5);
        let qn = 100e-3 / 60.0; // m³/s ANR
        let mass = iso6358(1.0, 0.35, p1, p2); // with C = 1
        let c = qn * RHO0 / mass;
        assert!((c - 3.8e-9).abs() < 0.15e-9, "{c}");
    }

    #[test]
    fn flow_is_antisymmetric_and_continuous() {
        let (c, b) = (3.8e-9, 0.35);
        assert_relative_eq!(
            iso6358(c, b, 3e5, 2e5),
            -iso6358(c, b, 2e5, 3e5),
            epsilon = 1e-18
        );
        assert_eq!(iso6358(c, b, 2e5, 2e5), 0.0);
        // continuous at r = b and at the laminar switch
        for r in [0.35, R_LAMINAR] {
            let lo = iso6358(c, b, 1e5 / (r - 1e-9), 1e5);
            let hi = iso6358(c, b, 1e5 / (r + 1e-9), 1e5);
            assert_relative_eq!(lo, hi, max_relative = 1e-4);
        }
    }

    #[test]
    fn ports_open_past_the_overlap() {
        assert_eq!(port_opening(0.01, 0.02), 0.0);
        assert_relative_eq!(port_opening(0.51, 0.02), 0.5, epsilon = 1e-12);
        assert_eq!(port_opening(2.0, 0.02), 1.0);
    }
}
