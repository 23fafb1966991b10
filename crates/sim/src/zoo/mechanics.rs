//! The zoo's mechanics: a rigid link on a universal joint with a telescoping extension, its
//! static equilibrium, the exact discretisation of its modal dynamics, and the output
//! frame.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `p̃_i` | effective pressure of chamber i (after hysteresis) | kPa |
//! | `φ_i = φ0 + 120°(i − 1)` | angle of chamber i about Z | rad |
//! | `m_i` | chamber gain mismatch | 1 |
//! | `g`, `θ_max` | bending gain, bending saturation | rad/kPa, rad |
//! | `b = −g Σ m_i p̃_i (cos φ_i, sin φ_i)` | raw bending vector (away from the chamber) | rad |
//! | `β_eq = θ_max tanh(‖b‖/θ_max) b/‖b‖` | bending equilibrium (tilt vector) | rad |
//! | `e_eq = k_e Σ m_i p̃_i/3 − k_c ‖β_eq‖²` | extension equilibrium | mm |
//! | `q = (β_x, β_y, e)` | generalized coordinates | rad, rad, mm |
//! | `θ = ‖β‖`, `ψ = atan2(β_y, β_x)` | tilt of the link and its direction | rad |
//! | `p_b = (0, 0, h) + (L + e)(sin θ cos ψ, sin θ sin ψ, cos θ)` | tip in the base frame | mm |
//! | `p = R_z(α)(p_b − o)` | tip in the output frame | mm |
//!
//! Each coordinate obeys `q̈ + 2ζω q̇ + ω² q = ω² q_eq`. Over one inner step h with `q_eq`
//! held, `(q, q̇) ← Φ (q, q̇) + (I − Φ)(q_eq, 0)` with `Φ = e^{A h}` in closed form
//! ([`Mode::new`]); the step is exact for a held equilibrium at any ζ and ω.

use nalgebra::{Matrix2, Vector2, Vector3};

use super::params::{Frame, Origin, Statics};

/// The static equilibrium of the coordinates q = (β_x, β_y, e) for effective pressures
/// `p_eff` (kPa): (rad, rad, mm).
pub fn equilibrium(s: &Statics, p_eff: &[f64; 3]) -> [f64; 3] {
    let mut bx = 0.0;
    let mut by = 0.0;
    let mut sum = 0.0;
    for (i, &p) in p_eff.iter().enumerate() {
        let phi = (s.phi0_deg + 120.0 * i as f64).to_radians();
        let w = s.chamber_gain[i] * p;
        bx -= s.bend_gain * w * phi.cos();
        by -= s.bend_gain * w * phi.sin();
        sum += w;
    }
    let raw = (bx * bx + by * by).sqrt();
    // θ_eq / ‖b‖ = θ_max tanh(x)/‖b‖ = tanh(x)/x with x = ‖b‖/θ_max
    let x = raw / s.bend_max;
    let ratio = if x < 1e-6 {
        1.0 - x * x / 3.0
    } else {
        x.tanh() / x
    };
    let (bx, by) = (bx * ratio, by * ratio);
    let theta2 = bx * bx + by * by;
    let e = s.ext_gain * sum / 3.0 - s.ext_coupling * theta2;
    [bx, by, e]
}

/// The tip in the base frame for coordinates `q` = (β_x, β_y in rad, e in mm), mm.
pub fn tip_base(s: &Statics, q: &[f64; 3]) -> Vector3<f64> {
    let theta2 = q[0] * q[0] + q[1] * q[1];
    let theta = theta2.sqrt();
    // sin θ / θ, continuous through θ = 0
    let sinc = if theta < 1e-6 {
        1.0 - theta2 / 6.0
    } else {
        theta.sin() / theta
    };
    let r = s.link_length + q[2];
    Vector3::new(
        r * sinc * q[0],
        r * sinc * q[1],
        s.pivot_height + r * theta.cos(),
    )
}

/// The output frame: origin and rotation resolved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputFrame {
    origin: Vector3<f64>,
    cos: f64,
    sin: f64,
}

impl OutputFrame {
    /// Resolves `frame` for the plant `s` with pressure limit `p_max` (kPa).
    pub fn new(frame: &Frame, s: &Statics, p_max: f64) -> Self {
        let origin = match frame.origin {
            Origin::Base => Vector3::zeros(),
            Origin::Rest => tip_base(s, &equilibrium(s, &[0.0; 3])),
            Origin::Top => tip_base(s, &equilibrium(s, &[p_max; 3])),
            Origin::Point(o) => Vector3::from(o),
        };
        let a = frame.rotation_deg.to_radians();
        Self {
            origin,
            cos: a.cos(),
            sin: a.sin(),
        }
    }

    /// The origin in the base frame, mm.
    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    /// `R_z(α)(p_b − o)`, mm.
    pub fn to_output(&self, p_base: &Vector3<f64>) -> Vector3<f64> {
        let d = p_base - self.origin;
        Vector3::new(
            self.cos * d.x - self.sin * d.y,
            self.sin * d.x + self.cos * d.y,
            d.z,
        )
    }
}

/// One second-order mode `q̈ + 2ζω q̇ + ω² q = ω² q_eq`, discretised exactly for a step h.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    phi: Matrix2<f64>,
    gamma: Vector2<f64>,
}

impl Mode {
    /// The mode of natural frequency `f_n` (Hz) and damping ratio `zeta` for steps of `h`
    /// (s).
    ///
    /// `e^{Ah} = e^{−σh}[c I + s (A + σI)]`, `A = [[0, 1], [−ω², −2σ]]`, `σ = ζω`, with
    /// `c = cos ω_d h`, `s = sin(ω_d h)/ω_d`, `ω_d = ω√(1 − ζ²)` (under-damped),
    /// `c = cosh κh`, `s = sinh(κh)/κ`, `κ = ω√(ζ² − 1)` (over-damped), and `c = 1`,
    /// `s = h` (critical). The input column is `(I − Φ) e₁`, since `(q_eq, 0)` is the fixed
    /// point for a held `q_eq`.
    ///
    /// ```
    /// use softctl_sim::zoo::mechanics::Mode;
    /// let mode = Mode::new(2.0, 0.1, 1e-3);
    /// let mut x = [0.0, 0.0];
    /// for _ in 0..30_000 {
    ///     x = mode.step(x, 1.0);
    /// }
    /// assert!((x[0] - 1.0).abs() < 1e-9);
    /// ```
    pub fn new(f_n: f64, zeta: f64, h: f64) -> Self {
        let w = 2.0 * std::f64::consts::PI * f_n;
        let sigma = zeta * w;
        let d = zeta * zeta - 1.0;
        let (c, s) = if d < -1e-12 {
            let wd = w * (-d).sqrt();
            ((wd * h).cos(), (wd * h).sin() / wd)
        } else if d > 1e-12 {
            let k = w * d.sqrt();
            ((k * h).cosh(), (k * h).sinh() / k)
        } else {
            (1.0, h)
        };
        let e = (-sigma * h).exp();
        let phi = Matrix2::new(
            e * (c + s * sigma),
            e * s,
            -e * s * w * w,
            e * (c - s * sigma),
        );
        let gamma = Vector2::new(1.0 - phi[(0, 0)], -phi[(1, 0)]);
        Self { phi, gamma }
    }

    /// One step from `x` = (q, q̇) with the equilibrium `q_eq` held.
    pub fn step(&self, x: [f64; 2], q_eq: f64) -> [f64; 2] {
        let p = &self.phi;
        [
            p[(0, 0)] * x[0] + p[(0, 1)] * x[1] + self.gamma[0] * q_eq,
            p[(1, 0)] * x[0] + p[(1, 1)] * x[1] + self.gamma[1] * q_eq,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::zoo::ZooParams;
    use approx::assert_abs_diff_eq;

    /// RK4 with a tiny step against the closed-form transition, for the three damping
    /// regimes.
    #[test]
    fn exact_step_matches_fine_rk4() {
        for zeta in [0.12, 1.0, 2.5] {
            let (f, h) = (3.0, 1e-3);
            let mode = Mode::new(f, zeta, h);
            let w = 2.0 * std::f64::consts::PI * f;
            let rhs = |x: [f64; 2]| [x[1], w * w * (0.7 - x[0]) - 2.0 * zeta * w * x[1]];
            let mut a = [0.1, -0.5];
            let mut b = a;
            for _ in 0..300 {
                a = mode.step(a, 0.7);
                let n = 100;
                let dt = h / n as f64;
                for _ in 0..n {
                    let k1 = rhs(b);
                    let k2 = rhs([b[0] + 0.5 * dt * k1[0], b[1] + 0.5 * dt * k1[1]]);
                    let k3 = rhs([b[0] + 0.5 * dt * k2[0], b[1] + 0.5 * dt * k2[1]]);
                    let k4 = rhs([b[0] + dt * k3[0], b[1] + dt * k3[1]]);
                    b[0] += dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]);
                    b[1] += dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]);
                }
            }
            assert_abs_diff_eq!(a[0], b[0], epsilon = 1e-10);
            assert_abs_diff_eq!(a[1], b[1], epsilon = 1e-8);
        }
    }

    #[test]
    fn one_chamber_bends_away_from_itself() {
        let s = ZooParams::default().statics;
        let q = equilibrium(&s, &[200.0, 0.0, 0.0]);
        let tip = tip_base(&s, &q);
        // chamber 1 at 90° (on +Y): the tip goes to −Y
        assert!(tip.y < -50.0 && tip.x.abs() < 1e-9, "{tip:?}");
        let rest = tip_base(&s, &equilibrium(&s, &[0.0; 3]));
        assert_abs_diff_eq!(rest.z, s.pivot_height + s.link_length, epsilon = 1e-12);
        // equal pressures extend along Z only
        let up = tip_base(&s, &equilibrium(&s, &[100.0; 3]));
        assert_abs_diff_eq!(up.x, 0.0, epsilon = 1e-9);
        assert_abs_diff_eq!(up.z - rest.z, 100.0 * s.ext_gain, epsilon = 1e-9);
    }

    #[test]
    fn frame_rotation_is_about_z() {
        let mut p = ZooParams::default();
        p.frame.rotation_deg = 90.0;
        p.frame.origin = Origin::Point([1.0, 2.0, 3.0]);
        let f = OutputFrame::new(&p.frame, &p.statics, p.p_max);
        let out = f.to_output(&Vector3::new(2.0, 2.0, 5.0));
        assert_abs_diff_eq!(out, Vector3::new(0.0, 1.0, 2.0), epsilon = 1e-12);
    }
}
