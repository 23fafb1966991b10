//! Constant-curvature kinematics of the n-bellows actuator (docs/simulator.md §1).
//!
//! Configuration q = (s, θx, θy): s is the mean elongation of the neutral axis (arc length
//! l = L0 + s), θ = (θx, θy) = θ (cos φ, sin φ) the bending-angle vector (Della Santina et
//! al.'s singularity-free parametrisation). Symbols:
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `e_i` | elongation of bellow i, `s − d (θx cos φ_i + θy sin φ_i)` | m |
//! | `l` | arc length of the neutral axis | m |
//! | `p_arc` | arc end point, `l [θx C(θ), θy C(θ), S(θ)]` | m |
//! | `R` | tip-plate rotation, `exp([ω]×)` with ω = (−θy, θx, 0) | 1 |
//!
//! The chambers enter only through their angles φ_i (any count n = 1..=8); the tip pose is
//! that of the neutral axis and the same for every n.

use nalgebra::{Matrix3, Vector3};
use softctl_core::chambers::Channels;

use crate::params::PerChamber;

/// S(θ) = sin θ / θ, with its Taylor series below 1e-3.
pub fn sinc(th: f64) -> f64 {
    if th < 1e-3 {
        1.0 - th * th / 6.0 + th.powi(4) / 120.0
    } else {
        th.sin() / th
    }
}

/// C(θ) = (1 − cos θ) / θ², with its Taylor series below 1e-3.
pub fn cosc(th: f64) -> f64 {
    if th < 1e-3 {
        0.5 - th * th / 24.0 + th.powi(4) / 720.0
    } else {
        (1.0 - th.cos()) / (th * th)
    }
}

/// S′(θ)/θ = (θ cos θ − sin θ)/θ³, with its Taylor series below 1e-2.
pub fn dsinc_over_th(th: f64) -> f64 {
    if th < 1e-2 {
        -1.0 / 3.0 + th * th / 30.0 - th.powi(4) / 840.0
    } else {
        (th * th.cos() - th.sin()) / th.powi(3)
    }
}

/// The actuator's geometry, as the kinematics needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Free length L0, m.
    pub l0: f64,
    /// Base plate thickness, m.
    pub h_base: f64,
    /// Tip plate thickness, m.
    pub h_tip: f64,
    /// Bellow circle radius d, m.
    pub d: f64,
    /// cos φ_i of the n bellows.
    pub cos_phi: PerChamber,
    /// sin φ_i of the n bellows.
    pub sin_phi: PerChamber,
}

impl Geometry {
    /// The chamber count n.
    pub fn channels(&self) -> Channels {
        self.cos_phi.channels()
    }

    /// Bellow elongations e_i = s − d (θx cos φ_i + θy sin φ_i), m, one per bellow.
    pub fn elongations(&self, q: &[f64; 3]) -> PerChamber {
        PerChamber::from_fn(self.channels(), |i| {
            q[0] - self.d * (q[1] * self.cos_phi[i] + q[2] * self.sin_phi[i])
        })
    }

    /// Inverse map (Webster & Jones' robot-specific map, for n evenly spaced bellows): from
    /// the bellow lengths `l_i = L0 + e_i` back to q = (s, θx, θy).
    ///
    /// - n ≥ 3: `s = Σ l_i / n − L0`, `θx = −(2/(n d)) Σ l_i cos φ_i`,
    ///   `θy = −(2/(n d)) Σ l_i sin φ_i` (exact for evenly spaced angles, where
    ///   Σ cos² φ_i = Σ sin² φ_i = n/2 and every cross sum vanishes).
    /// - n = 2 (two bellows facing each other): the same with `1/(n d)`: θ along their
    ///   line is exact; θ across it changes no length and comes back 0 (the least-squares,
    ///   minimum-norm inverse), which is every pose two pressures reach.
    /// - n = 1 (on the axis): `s = l_1 − L0`, θ = 0; one bellows only extends.
    ///
    /// # Panics
    ///
    /// If `l` does not hold one length per bellow.
    pub fn configuration_from_lengths(&self, l: &[f64]) -> [f64; 3] {
        let n = self.channels().get();
        assert_eq!(l.len(), n, "{} lengths for {n} bellows", l.len());
        let mean = l.iter().sum::<f64>() / n as f64;
        let k = match n {
            1 => return [mean - self.l0, 0.0, 0.0],
            2 => -1.0 / (n as f64 * self.d),
            _ => -2.0 / (n as f64 * self.d),
        };
        let tx = k * (0..n).map(|i| l[i] * self.cos_phi[i]).sum::<f64>();
        let ty = k * (0..n).map(|i| l[i] * self.sin_phi[i]).sum::<f64>();
        [mean - self.l0, tx, ty]
    }

    /// Tip point (centre of the tip plate's top face) and tip-plate rotation, in the base
    /// frame: `p_tip = (0, 0, h_b) + p_arc + R (0, 0, h_t)`.
    pub fn tip_pose(&self, q: &[f64; 3]) -> (Vector3<f64>, Matrix3<f64>) {
        let (s, tx, ty) = (q[0], q[1], q[2]);
        let th = (tx * tx + ty * ty).sqrt();
        let l = self.l0 + s;
        let (sn_c, cc) = (sinc(th), cosc(th));
        let p_arc = Vector3::new(l * cc * tx, l * cc * ty, l * sn_c);
        let r = rotation(tx, ty);
        let tip = Vector3::new(0.0, 0.0, self.h_base) + p_arc + r.column(2) * self.h_tip;
        (tip, r)
    }
}

/// R = exp([ω]×) with ω = (−θy, θx, 0): a rotation by θ about the horizontal axis
/// (−sin φ, cos φ, 0), equal to Rz(φ) Ry(θ) Rz(−φ) (no twist).
pub fn rotation(tx: f64, ty: f64) -> Matrix3<f64> {
    let th = (tx * tx + ty * ty).sqrt();
    let (kx, ky) = if th > 1e-9 {
        (-ty / th, tx / th)
    } else {
        (0.0, 1.0)
    };
    let (c, s) = (th.cos(), th.sin());
    let v = 1.0 - c;
    Matrix3::new(
        c + kx * kx * v,
        kx * ky * v,
        ky * s,
        kx * ky * v,
        c + ky * ky * v,
        -kx * s,
        -ky * s,
        kx * s,
        c,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn geometry_n(n: usize) -> Geometry {
        let c = Channels::new(n).unwrap();
        let phi = crate::params::evenly_spaced_deg(c).map(f64::to_radians);
        Geometry {
            l0: 0.176,
            h_base: 0.01,
            h_tip: 0.01,
            d: if n == 1 { 0.0 } else { 0.02 },
            cos_phi: phi.map(f64::cos),
            sin_phi: phi.map(f64::sin),
        }
    }

    fn geometry() -> Geometry {
        geometry_n(3)
    }

    #[test]
    fn lengths_round_trip() {
        let g = geometry();
        let q = [0.013, -0.4, 0.7];
        let l = g.elongations(&q).map(|e| g.l0 + e);
        let back = g.configuration_from_lengths(l.as_slice());
        for i in 0..3 {
            assert_relative_eq!(back[i], q[i], epsilon = 1e-12);
        }
    }

    #[test]
    fn lengths_round_trip_for_every_chamber_count() {
        // n ≥ 3: any configuration; n = 2 (bellows on ±Y): bending about x only, θ = (0, θy);
        // n = 1 (on the axis): extension only
        let qs = [
            [0.013, -0.4, 0.7],
            [-0.02, 0.9, 0.1],
            [0.03, 0.0, -1.2],
            [0.0, 0.0, 0.0],
        ];
        for n in 1..=8 {
            let g = geometry_n(n);
            for q in qs {
                let q = match n {
                    1 => [q[0], 0.0, 0.0],
                    2 => [q[0], 0.0, q[2]],
                    _ => q,
                };
                let l = g.elongations(&q).map(|e| g.l0 + e);
                assert_eq!(l.len(), n);
                let back = g.configuration_from_lengths(l.as_slice());
                for i in 0..3 {
                    assert_relative_eq!(back[i], q[i], epsilon = 1e-12);
                }
            }
        }
        // two bellows: bending across their line changes no length
        let g = geometry_n(2);
        let l = g.elongations(&[0.01, 0.5, 0.0]).map(|e| g.l0 + e);
        assert_relative_eq!(l[0], l[1], epsilon = 1e-15);
        let back = g.configuration_from_lengths(l.as_slice());
        assert_relative_eq!(back[1], 0.0, epsilon = 1e-15);
    }

    #[test]
    fn webster_jones_closed_form_curvature() {
        // κ = 2 sqrt(l1²+l2²+l3²−l1l2−l1l3−l2l3) / (d (l1+l2+l3)), θ = κ l
        let g = geometry();
        let q = [0.02, 0.3, -0.5];
        let l = g.elongations(&q).map(|e| g.l0 + e);
        let l = [l[0], l[1], l[2]];
        let sum = l[0] + l[1] + l[2];
        let kappa = 2.0
            * (l[0] * l[0] + l[1] * l[1] + l[2] * l[2] - l[0] * l[1] - l[0] * l[2] - l[1] * l[2])
                .sqrt()
            / (g.d * sum);
        let theta = kappa * sum / 3.0;
        assert_relative_eq!(theta, (q[1] * q[1] + q[2] * q[2]).sqrt(), epsilon = 1e-12);
        // bending direction φ = atan2(√3(l2+l3−2l1), 3(l2−l3)) is the direction of θ
        let phi = (3f64.sqrt() * (l[1] + l[2] - 2.0 * l[0])).atan2(3.0 * (l[1] - l[2]));
        assert_relative_eq!(phi, q[2].atan2(q[1]), epsilon = 1e-12);
    }

    #[test]
    fn rotation_is_rz_ry_rz() {
        let (tx, ty): (f64, f64) = (0.3, -0.8);
        let th = (tx * tx + ty * ty).sqrt();
        let phi = ty.atan2(tx);
        let rz =
            |a: f64| Matrix3::new(a.cos(), -a.sin(), 0.0, a.sin(), a.cos(), 0.0, 0.0, 0.0, 1.0);
        let ry = Matrix3::new(
            th.cos(),
            0.0,
            th.sin(),
            0.0,
            1.0,
            0.0,
            -th.sin(),
            0.0,
            th.cos(),
        );
        let expect = rz(phi) * ry * rz(-phi);
        assert_relative_eq!(rotation(tx, ty), expect, epsilon = 1e-12);
        assert_relative_eq!(
            rotation(tx, ty) * rotation(tx, ty).transpose(),
            Matrix3::identity(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn arc_end_is_on_a_circle_tangent_to_z() {
        // A planar arc of length l and angle θ in the x-z plane ends at (l/θ)(1 − cos θ, 0, sin θ).
        let g = Geometry {
            h_base: 0.0,
            h_tip: 0.0,
            ..geometry()
        };
        let th = 0.9;
        let (p, r) = g.tip_pose(&[0.0, th, 0.0]);
        let rad = g.l0 / th;
        assert_relative_eq!(
            p,
            Vector3::new(rad * (1.0 - th.cos()), 0.0, rad * th.sin()),
            epsilon = 1e-12
        );
        // the tip tangent R e_z is the arc tangent (sin θ, 0, cos θ)
        assert_relative_eq!(
            r.column(2).into_owned(),
            Vector3::new(th.sin(), 0.0, th.cos()),
            epsilon = 1e-12
        );
        // straight: tip at L0 + plates
        let (p0, _) = geometry().tip_pose(&[0.0, 0.0, 0.0]);
        assert_relative_eq!(p0.z, 0.196, epsilon = 1e-15);
    }

    #[test]
    fn series_match_closed_forms_at_the_switch() {
        for th in [0.999e-3, 1.001e-3] {
            assert_relative_eq!(sinc(th), th.sin() / th, epsilon = 1e-14);
            assert_relative_eq!(cosc(th), (1.0 - th.cos()) / (th * th), epsilon = 1e-9);
        }
        let th = 0.00999;
        assert_relative_eq!(
            dsinc_over_th(th),
            (th * th.cos() - th.sin()) / th.powi(3),
            epsilon = 1e-8
        );
    }
}
