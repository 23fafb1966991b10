//! Obstacle avoidance as a reference-modification layer: Section IV-B of Kumar & Barth.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `p_ref` | the nominal reference (from a trajectory, a path or the user marker) | mm |
//! | `p` | the measured tip | mm |
//! | `p_o` | the obstacle position | mm |
//! | `L = ‖p − p_o‖` | obstacle-tip distance | mm |
//! | `n̂ = (p − p_o) / L` | unit vector from the obstacle towards the tip | 1 |
//! | `r_in` | inner (minimum) safety distance, 25 mm in the paper | mm |
//! | `r_out` | outer safety distance, where avoidance starts, 100 mm in the paper | mm |
//! | `p_safe = p_o + r_in n̂` | the safety reference | mm |
//! | `w = (r_out − L) / (r_out − r_in)` | blend weight | 1 |
//! | `p_mod = (1 − w) p_ref + w p_safe` | the modified reference | mm |
//!
//! The paper defines `L`, `n̂` and `p_safe` in the text of Section IV-B ("Define
//! L(t) = ‖p(t) − p_o(t)‖ and the unit vector n̂(t) = (p − p_o)/L … p_safe(t) = p_o + r_in n̂")
//! and numbers only the blend, `p_mod = (1 − w) p_ref + w p_safe` with
//! `w = (r_out − L)/(r_out − r_in)`: eq. (20) of Kumar & Barth when its LaTeX source is
//! numbered as compiled (every `align` row counts; ARCHITECTURE.md's index, written before
//! this layer existed, listed it as eq. (16)). The cases are the paper's: for `L ≤ r_in`
//! the reference is `p_safe`, for `L ≥ r_out` the nominal `p_ref`, linear in between —
//! which is `w` clamped to `[0, 1]`, so `p_mod` is continuous in `L` at both radii.
//!
//! The paper then projects the modified reference onto the workspace
//! ([`crate::reference::chain::ReferenceChain`] does both, in that order).
//!
//! **Which position `L` is measured from** ([`DistanceFrom`]). The paper takes `p` as the
//! *measured* tip ([`DistanceFrom::MeasuredTip`], the default). That closes a loop through
//! the plant: with the tip following its reference, `L_mod − L = (L − r_in)(D − r_out) /
//! (r_out − r_in)` along `n̂` (`D` the nominal reference's distance to the obstacle), so
//! while `D < r_out` the tip is drawn onto the `r_in` sphere, and once `D > r_out` it is
//! released and escapes back to the nominal reference at a growing rate — on a fast plant a
//! jump of the reference of up to `r_out − r_in` in a few samples. The alternative
//! [`DistanceFrom::Reference`] measures `L` from the nominal reference instead: `p_mod` is
//! then a static, continuous function of `(p_ref, p_o)`, at least `r_in` from the obstacle
//! (`‖p_mod − p_o‖ = D − (r_out − D)(D − r_in)/(r_out − r_in) ≥ r_in` on `[r_in, r_out]`),
//! and the nominal reference beyond `r_out`. The equations are the paper's in both cases;
//! only the `p` fed to them differs. docs/live.md compares the two on the simulator.
//!
//! **Degenerate case** (not in the paper): at `L = 0` the direction `n̂` is undefined. It is
//! then taken from the obstacle towards the nominal reference, or `+Z_A` (away from the
//! base) if that is zero too, so `p_safe` is always `r_in` from the obstacle.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The paper's inner safety distance `r_in`, mm.
pub const R_IN: f64 = 25.0;

/// The paper's outer safety distance `r_out`, mm.
pub const R_OUT: f64 = 100.0;

/// The position the distance `L` and the direction `n̂` are measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DistanceFrom {
    /// The measured tip `p`, as the paper writes it (Section IV-B).
    #[default]
    MeasuredTip,
    /// The nominal reference `p_ref`: no loop through the plant (see the module doc).
    Reference,
}

/// The two safety radii and where `L` is measured from.
///
/// ```
/// use softctl_core::reference::obstacle::ObstacleConfig;
/// let c = ObstacleConfig::paper();
/// assert_eq!((c.r_in, c.r_out), (25.0, 100.0));
/// assert!(ObstacleConfig { r_in: 50.0, r_out: 40.0, ..c }.validate().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Inner safety distance `r_in`, mm (finite, ≥ 0).
    pub r_in: f64,
    /// Outer safety distance `r_out`, mm (finite, > `r_in`).
    pub r_out: f64,
    /// The position `L` and `n̂` are measured from (the paper: the measured tip).
    #[serde(default)]
    pub distance_from: DistanceFrom,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        Self::paper()
    }
}

/// Why an [`ObstacleConfig`] is refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ObstacleError {
    /// The radii are not finite, negative, or not `r_in < r_out`.
    #[error(
        "obstacle radii must be finite with 0 ≤ r_in < r_out, got r_in = {r_in} mm, r_out = {r_out} mm"
    )]
    BadRadii {
        /// `r_in`, mm.
        r_in: f64,
        /// `r_out`, mm.
        r_out: f64,
    },
}

impl ObstacleConfig {
    /// The paper's radii: `r_in` = 25 mm, `r_out` = 100 mm (Section IV-B).
    pub fn paper() -> Self {
        Self {
            r_in: R_IN,
            r_out: R_OUT,
            distance_from: DistanceFrom::MeasuredTip,
        }
    }

    /// Checks `0 ≤ r_in < r_out`, both finite.
    pub fn validate(&self) -> Result<(), ObstacleError> {
        let ok = self.r_in.is_finite()
            && self.r_out.is_finite()
            && self.r_in >= 0.0
            && self.r_in < self.r_out;
        if ok {
            Ok(())
        } else {
            Err(ObstacleError::BadRadii {
                r_in: self.r_in,
                r_out: self.r_out,
            })
        }
    }

    /// The blend weight `w` for distance `L` (mm): `(r_out − L)/(r_out − r_in)` clamped to
    /// `[0, 1]` — 1 for `L ≤ r_in`, 0 for `L ≥ r_out` (eq. (20) of Kumar & Barth and its
    /// two cases). A NaN `L` gives 0 (no modification).
    pub fn weight(&self, distance: f64) -> f64 {
        let w = (self.r_out - distance) / (self.r_out - self.r_in);
        if w.is_nan() { 0.0 } else { w.clamp(0.0, 1.0) }
    }
}

/// The result of [`blend`]: the modified reference and the quantities behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blend {
    /// `p_mod`, mm.
    pub reference: Vector3<f64>,
    /// `p_safe = p_o + r_in n̂`, mm.
    pub safe: Vector3<f64>,
    /// `n̂`, unit vector from the obstacle towards the tip.
    pub normal: Vector3<f64>,
    /// `L = ‖p − p_o‖`, mm.
    pub distance: f64,
    /// `w` in `[0, 1]`.
    pub weight: f64,
}

impl Blend {
    /// Whether the modification acts (`L < r_out`, the paper's shaded intervals of Fig. 10).
    pub fn active(&self) -> bool {
        self.weight > 0.0
    }
}

/// The obstacle-modified reference of Section IV-B of Kumar & Barth (eq. (20) and the
/// definitions of `L`, `n̂`, `p_safe` before it): nominal reference `p_ref`, measured tip
/// `tip` and obstacle `obstacle`, all mm in the actuator frame.
///
/// Every input is expected finite; if one is not, the nominal reference is returned
/// unmodified (`w = 0`, `L` NaN), never a NaN reference made of a NaN obstacle.
///
/// ```
/// use nalgebra::Vector3;
/// use softctl_core::reference::obstacle::{ObstacleConfig, blend};
/// let c = ObstacleConfig::paper();
/// let (p_ref, p_o) = (Vector3::new(0.0, 0.0, 210.0), Vector3::new(-40.0, 0.0, 210.0));
/// // tip 62.5 mm from the obstacle: w = (100 − 62.5) / 75 = 0.5
/// let b = blend(&c, &p_ref, &Vector3::new(22.5, 0.0, 210.0), &p_o);
/// assert!((b.weight - 0.5).abs() < 1e-12);
/// assert!((b.safe - Vector3::new(-15.0, 0.0, 210.0)).norm() < 1e-12);
/// assert!((b.reference - Vector3::new(-7.5, 0.0, 210.0)).norm() < 1e-12);
/// ```
pub fn blend(
    config: &ObstacleConfig,
    p_ref: &Vector3<f64>,
    tip: &Vector3<f64>,
    obstacle: &Vector3<f64>,
) -> Blend {
    let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    if !(finite(p_ref) && finite(tip) && finite(obstacle)) {
        return Blend {
            reference: *p_ref,
            safe: *p_ref,
            normal: Vector3::z(),
            distance: f64::NAN,
            weight: 0.0,
        };
    }
    // L = ‖p − p_o‖, n̂ = (p − p_o)/L (Section IV-B)
    let offset = tip - obstacle;
    let distance = offset.norm();
    let normal = if distance > 0.0 && (offset / distance).iter().all(|v| v.is_finite()) {
        offset / distance
    } else {
        // L = 0: n̂ undefined; towards the nominal reference, else +Z_A
        let towards = p_ref - obstacle;
        let n = towards.norm();
        if n > 0.0 && n.is_finite() {
            towards / n
        } else {
            Vector3::z()
        }
    };
    // p_safe = p_o + r_in n̂
    let safe = obstacle + config.r_in * normal;
    // w = (r_out − L)/(r_out − r_in), clamped: p_safe inside r_in, p_ref beyond r_out
    let weight = config.weight(distance);
    // eq. (20): p_mod = (1 − w) p_ref + w p_safe; exact at the two ends
    let reference = if weight <= 0.0 {
        *p_ref
    } else if weight >= 1.0 {
        safe
    } else {
        (1.0 - weight) * p_ref + weight * safe
    };
    Blend {
        reference,
        safe,
        normal,
        distance,
        weight,
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact ends of a clamp
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn setup() -> (ObstacleConfig, Vector3<f64>, Vector3<f64>) {
        (
            ObstacleConfig::paper(),
            Vector3::new(10.0, -5.0, 215.0),
            Vector3::new(-30.0, 20.0, 205.0),
        )
    }

    /// A tip at distance `l` from `p_o` along the fixed direction `dir`.
    fn tip_at(p_o: &Vector3<f64>, l: f64) -> Vector3<f64> {
        p_o + l * Vector3::new(2.0, -1.0, 0.5).normalize()
    }

    #[test]
    fn inside_r_in_the_reference_is_p_safe() {
        let (c, p_ref, p_o) = setup();
        for l in [0.5, 10.0, 24.999, 25.0] {
            let b = blend(&c, &p_ref, &tip_at(&p_o, l), &p_o);
            assert_eq!(b.weight, 1.0, "L = {l}");
            assert_relative_eq!(b.reference, b.safe, epsilon = 1e-12);
            assert_relative_eq!((b.reference - p_o).norm(), 25.0, epsilon = 1e-9);
        }
    }

    #[test]
    fn beyond_r_out_the_nominal_reference_is_returned_exactly() {
        let (c, p_ref, p_o) = setup();
        for l in [100.0, 100.001, 150.0, 1e6] {
            let b = blend(&c, &p_ref, &tip_at(&p_o, l), &p_o);
            assert_eq!(b.weight, 0.0);
            assert_eq!(b.reference, p_ref, "bit for bit at L = {l}");
            assert!(!b.active());
        }
    }

    #[test]
    fn between_the_radii_the_blend_is_linear_in_l() {
        let (c, p_ref, p_o) = setup();
        for l in [25.0, 30.0, 47.3, 62.5, 80.0, 99.0, 100.0] {
            let tip = tip_at(&p_o, l);
            let b = blend(&c, &p_ref, &tip, &p_o);
            let w = (100.0 - l) / 75.0;
            assert_relative_eq!(b.weight, w, epsilon = 1e-12);
            assert_relative_eq!(b.distance, l, epsilon = 1e-12);
            let safe = p_o + 25.0 * (tip - p_o).normalize();
            assert_relative_eq!(b.safe, safe, epsilon = 1e-12);
            assert_relative_eq!(b.reference, (1.0 - w) * p_ref + w * safe, epsilon = 1e-12);
        }
        // second differences of p_mod along L vanish: linear
        let at = |l: f64| blend(&c, &p_ref, &tip_at(&p_o, l), &p_o).reference;
        for l in [30.0, 50.0, 70.0, 90.0] {
            let d2 = at(l - 2.0) - 2.0 * at(l) + at(l + 2.0);
            assert!(d2.norm() < 1e-9, "{d2}");
        }
    }

    #[test]
    fn continuous_at_both_radii() {
        let (c, p_ref, p_o) = setup();
        let at = |l: f64| blend(&c, &p_ref, &tip_at(&p_o, l), &p_o).reference;
        for r in [25.0, 100.0] {
            let jump = (at(r + 1e-7) - at(r - 1e-7)).norm();
            assert!(jump < 1e-5, "jump {jump} at {r}");
        }
    }

    #[test]
    fn normal_points_from_the_obstacle_to_the_tip() {
        let (c, p_ref, p_o) = setup();
        let tip = Vector3::new(0.0, 0.0, 230.0);
        let b = blend(&c, &p_ref, &tip, &p_o);
        assert_relative_eq!(b.normal.norm(), 1.0, epsilon = 1e-12);
        assert_relative_eq!(b.normal, (tip - p_o).normalize(), epsilon = 1e-12);
        assert!(b.normal.dot(&(tip - p_o)) > 0.0);
        // p_safe lies between the obstacle and the tip when L > r_in
        assert!((b.safe - p_o).dot(&(tip - b.safe)) > 0.0);
    }

    #[test]
    fn degenerate_and_non_finite_inputs_never_give_nan() {
        let (c, p_ref, p_o) = setup();
        // tip on the obstacle: n̂ towards the nominal reference
        let b = blend(&c, &p_ref, &p_o, &p_o);
        assert_relative_eq!(b.normal, (p_ref - p_o).normalize(), epsilon = 1e-12);
        assert_relative_eq!(b.reference, p_o + 25.0 * b.normal, epsilon = 1e-12);
        // everything at one point: +Z_A
        let b = blend(&c, &p_o, &p_o, &p_o);
        assert_eq!(b.normal, Vector3::z());
        // a NaN obstacle does not modify anything
        let b = blend(&c, &p_ref, &p_o, &Vector3::new(f64::NAN, 0.0, 0.0));
        assert_eq!(b.reference, p_ref);
        assert_eq!(b.weight, 0.0);
        assert_eq!(c.weight(f64::NAN), 0.0);
    }

    #[test]
    fn measured_from_the_reference_the_blend_keeps_r_in() {
        // L from the nominal reference: ‖p_mod − p_o‖ ≥ r_in for every nominal distance
        let c = ObstacleConfig::paper();
        let p_o = Vector3::new(0.0, 0.0, 210.0);
        for k in 0..=200 {
            let d = k as f64 * 0.75;
            let p_ref = tip_at(&p_o, d);
            let b = blend(&c, &p_ref, &p_ref, &p_o);
            assert!((b.reference - p_o).norm() >= 25.0 - 1e-9, "D = {d}");
        }
    }

    #[test]
    fn config_validation() {
        assert!(ObstacleConfig::paper().validate().is_ok());
        for (r_in, r_out) in [
            (-1.0, 10.0),
            (10.0, 10.0),
            (f64::NAN, 10.0),
            (1.0, f64::INFINITY),
        ] {
            assert!(
                matches!(
                    ObstacleConfig {
                        r_in,
                        r_out,
                        ..ObstacleConfig::paper()
                    }
                    .validate(),
                    Err(ObstacleError::BadRadii { .. })
                ),
                "{r_in} {r_out}"
            );
        }
    }
}
