//! The reachable workspace as a half-ellipsoid: Fig. 2 and Section IV-B of Kumar & Barth.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `p` | a tip position in the actuator frame {X_A, Y_A, Z_A} | mm |
//! | `c = (x₀, y₀, z₀)` | centre of the ellipsoid, also the centre of the flat base disk | mm |
//! | `s = (a, b, c_z)` | semi-axes along X_A, Y_A, Z_A | mm |
//! | `u = (p − c) ⊘ s` | normalised coordinates (componentwise division) | 1 |
//! | `‖u‖` | normalised radius: the dome is `‖u‖ = 1, u_z ≥ 0` | 1 |
//! | `z₀` | height of the base plane (the rim) | mm |
//! | `K` | the solid `{ p : ‖u‖ ≤ 1, p_z ≥ z₀ }` | mm³ |
//! | `y = \|p − c\|` | componentwise absolute offset, used by the projection | mm |
//! | `t` | Lagrange multiplier of the closest-point problem | mm² |
//!
//! The paper fits "the reachable workspace ... together with its least-squares best-fit
//! half-ellipsoidal approximation (of dimensions 195 mm in x, 200 mm in y, and 63 mm in z)"
//! and uses it "to project user-generated references onto the reachable workspace". The tip
//! equilibria of a staircase form a dome: Z_A points from base to tip, the most extended
//! poses (z ≈ 243 mm) lie near x = y = 0 and the most bent ones lie lowest, at the rim
//! |x|, |y| ≈ 100 mm. The half-ellipsoid is therefore the solid `K`: a flat base disk in the
//! plane z = z₀ (the rim) and the dome towards +Z_A. Its [`extents`](HalfEllipsoid::extents)
//! `(2a, 2b, c_z)` are the paper's "dimensions".
//!
//! **Axis-aligned in the actuator frame.** The actuator is 3-fold symmetric about Z_A
//! (bellows at 90°, 210°, 330°), so its workspace is nearly a solid of revolution: with
//! a ≈ b a rotation about Z_A is ill-determined, and a fitted orientation would chase noise
//! rather than geometry. The paper, too, reports per-axis dimensions. Tilts of the dome
//! away from Z_A are not modelled: the frame's Z_A is the base normal, the dome's axis.
//!
//! **Projection** ([`HalfEllipsoid::project`]) is the exact Euclidean closest point of `K`,
//! computed by a bounded, bracketed Newton iteration (see its doc).
//!
//! **Fit** ([`fit_half_ellipsoid`]) selects the outer envelope of the point cloud by
//! direction and fits an axis-aligned quadric to it by linear least squares (see its doc).

use nalgebra::{DMatrix, DVector, Vector3};
use serde::{Deserialize, Serialize};

/// Fewest points [`fit_half_ellipsoid`] accepts (and fewest covered boundary directions).
pub const MIN_FIT_POINTS: usize = 10;

/// Elevation bands of the boundary selection, equal in area (uniform in sin(elevation)).
pub const ELEVATION_BINS: usize = 6;

/// Azimuth sectors of each elevation band in the boundary selection.
pub const AZIMUTH_BINS: usize = 24;

/// Relative tolerance of [`HalfEllipsoid::contains`]: `‖u‖ ≤ 1 + 1e-9` and
/// `p_z ≥ z₀ − 1e-9·c_z`.
pub const CONTAINS_TOLERANCE: f64 = 1e-9;

/// Iteration cap of the closest-point root finder (it converges in far fewer).
const MAX_ROOT_ITERATIONS: usize = 200;

/// Errors of the workspace model and its fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorkspaceError {
    /// Fewer points than the fit needs.
    #[error("workspace fit needs at least {needed} points, got {found}")]
    TooFewPoints {
        /// Points given.
        found: usize,
        /// Points needed ([`MIN_FIT_POINTS`]).
        needed: usize,
    },
    /// A point has a NaN or infinite coordinate.
    #[error("point {index} has a non-finite coordinate")]
    NotFinite {
        /// Index of the first offending point.
        index: usize,
    },
    /// The points do not determine a half-ellipsoid (flat, identical, or the quadric fit
    /// is not a bounded ellipsoid).
    #[error("workspace points are degenerate: {reason}")]
    Degenerate {
        /// What was wrong.
        reason: &'static str,
    },
    /// A centre coordinate is not finite or a semi-axis is not finite and positive.
    #[error(
        "invalid half-ellipsoid: {field}[{index}] = {value} (centre must be finite, semi-axes finite and > 0)"
    )]
    BadShape {
        /// `"center"` or `"semi_axes"`.
        field: &'static str,
        /// Axis index, 0 = X_A, 1 = Y_A, 2 = Z_A.
        index: usize,
        /// The offending value, mm.
        value: f64,
    },
}

/// An axis-aligned half-ellipsoid in the actuator frame: the solid
/// `K = { p : ‖(p − c) ⊘ s‖ ≤ 1, p_z ≥ z₀ }`, a flat base disk at z₀ = `center[2]` and the
/// dome towards +Z_A.
///
/// The fields are public plain arrays so that the JSON form is simply
/// `{"center": [x, y, z], "semi_axes": [a, b, c_z]}`; deserialisation validates them as
/// [`HalfEllipsoid::new`] does. The methods assume valid fields (finite centre, finite
/// positive semi-axes), which is what `new`, the fit and deserialisation produce.
///
/// ```
/// use nalgebra::Vector3;
/// use softctl_core::reference::workspace::HalfEllipsoid;
/// let w = HalfEllipsoid::new(Vector3::new(0.0, 0.0, 180.0), Vector3::new(97.5, 100.0, 63.0)).unwrap();
/// assert!(w.contains(&Vector3::new(0.0, 0.0, 200.0)));
/// let q = w.project(&Vector3::new(0.0, 0.0, 300.0)); // straight above the apex
/// assert!((q - Vector3::new(0.0, 0.0, 243.0)).norm() < 1e-9);
/// assert_eq!(w.extents(), Vector3::new(195.0, 200.0, 63.0));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "HalfEllipsoidFields")]
pub struct HalfEllipsoid {
    /// Centre `c` of the ellipsoid, the centre of the base disk, mm.
    pub center: [f64; 3],
    /// Semi-axes `(a, b, c_z)` along X_A, Y_A, Z_A, mm; all finite and positive.
    pub semi_axes: [f64; 3],
}

/// The unvalidated serde form of [`HalfEllipsoid`].
#[derive(Deserialize)]
struct HalfEllipsoidFields {
    center: [f64; 3],
    semi_axes: [f64; 3],
}

impl TryFrom<HalfEllipsoidFields> for HalfEllipsoid {
    type Error = WorkspaceError;

    fn try_from(f: HalfEllipsoidFields) -> Result<Self, WorkspaceError> {
        Self::new(f.center.into(), f.semi_axes.into())
    }
}

impl HalfEllipsoid {
    /// A half-ellipsoid with centre `center` (mm, finite) and semi-axes `semi_axes`
    /// (mm, finite and > 0); [`WorkspaceError::BadShape`] otherwise.
    pub fn new(center: Vector3<f64>, semi_axes: Vector3<f64>) -> Result<Self, WorkspaceError> {
        for (index, &value) in center.iter().enumerate() {
            if !value.is_finite() {
                return Err(WorkspaceError::BadShape {
                    field: "center",
                    index,
                    value,
                });
            }
        }
        for (index, &value) in semi_axes.iter().enumerate() {
            if !(value.is_finite() && value > 0.0) {
                return Err(WorkspaceError::BadShape {
                    field: "semi_axes",
                    index,
                    value,
                });
            }
        }
        Ok(Self {
            center: center.into(),
            semi_axes: semi_axes.into(),
        })
    }

    /// Normalised coordinates `u = (p − c) ⊘ s` of `p` (mm in, dimensionless out): the dome
    /// is `‖u‖ = 1` with `u_z ≥ 0`, the base disk `u_z = 0`, `‖u‖ ≤ 1`.
    pub fn normalized(&self, p: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| (p[i] - self.center[i]) / self.semi_axes[i])
    }

    /// Whether `p` (mm) lies in the solid `K`, with a relative tolerance of
    /// [`CONTAINS_TOLERANCE`]: `‖u‖ ≤ 1 + 1e-9` and `p_z ≥ z₀ − 1e-9·c_z`.
    /// False for a non-finite `p`.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        let tol = CONTAINS_TOLERANCE;
        let above = p[2] - self.center[2] >= -tol * self.semi_axes[2];
        let r2 = self.normalized(p).norm_squared();
        above && r2 <= (1.0 + tol) * (1.0 + tol)
    }

    /// The closest point of the solid `K` to `p` (Euclidean, mm); `p` itself, bit for bit,
    /// if [`contains`](Self::contains) holds. Never NaN for finite `p` (with `p − c`
    /// representable).
    ///
    /// `K` is convex, and the closest point is found by cases:
    /// - `p_z ≤ z₀`: on the base disk. Every horizontal section of `K` lies inside the
    ///   base ellipse, so dropping any point of `K` vertically onto the base plane brings it
    ///   closer to `p`. The answer is `(x, y)` itself if it is inside the base ellipse, else
    ///   the closest point of the 2-D ellipse (same root finding as below), at z = z₀.
    /// - `p_z > z₀`, outside the ellipsoid: the closest point of the ellipsoid surface. It
    ///   lies in the octant of `p` about `c`, hence has z ≥ z₀ and is on the dome. With
    ///   `y = |p − c|` it is `x_i = s_i² y_i / (t + s_i²)`, where `t > 0` is the root of
    ///   `F(t) = Σ (s_i y_i / (t + s_i²))² − 1`. `F` is convex and decreasing on t ≥ 0,
    ///   `F(0) > 0` outside, `F ≥ 0` at `max_i (s_i y_i − s_i²)` (one term alone is 1
    ///   there) and `F < 0` at `‖s ∘ y‖`; the root is bracketed by these (within a factor
    ///   √3 of each other far away, so distance costs no iterations) and found by Newton
    ///   steps from the lower end, falling back to bisection whenever a step would leave the
    ///   bracket, at most 200 iterations (under 30 in the tests, from 1e-2 to 1e300 mm
    ///   away), to a correction of a few ulp. The signs of `p − c` are restored afterwards.
    ///   Coordinates on an axis (`y_i = 0`) and equal semi-axes need no special case.
    pub fn project(&self, p: &Vector3<f64>) -> Vector3<f64> {
        if self.contains(p) {
            return *p;
        }
        let c = self.center;
        let s = self.semi_axes;
        let d = p - Vector3::from(c);
        if p[2] <= c[2] {
            let u = [d[0] / s[0], d[1] / s[1]];
            let (x, y) = if u[0] * u[0] + u[1] * u[1] <= 1.0 {
                (p[0], p[1])
            } else {
                let (r, _) = closest_on_surface([s[0], s[1]], [d[0].abs(), d[1].abs()]);
                (
                    c[0] + (s[0] * r[0]).copysign(d[0]),
                    c[1] + (s[1] * r[1]).copysign(d[1]),
                )
            };
            Vector3::new(x, y, c[2])
        } else {
            let (r, _) = closest_on_surface(s, [d[0].abs(), d[1].abs(), d[2].abs()]);
            Vector3::from_fn(|i, _| c[i] + (s[i] * r[i]).copysign(d[i]))
        }
    }

    /// The paper's "dimensions" `(2a, 2b, c_z)`: width along X_A, width along Y_A and
    /// height of the dome above its base, mm.
    pub fn extents(&self) -> Vector3<f64> {
        let s = self.semi_axes;
        Vector3::new(2.0 * s[0], 2.0 * s[1], s[2])
    }
}

/// Normalised coordinates `r` (`r_i ≥ 0`, `‖r‖ = 1`) of the point of the ellipse or
/// ellipsoid `{ x : Σ (x_i / s_i)² = 1 }` closest to `y` (`y_i ≥ 0`, outside it), and the
/// number of iterations used; the point itself is `x_i = s_i r_i`.
fn closest_on_surface<const N: usize>(s: [f64; N], y: [f64; N]) -> ([f64; N], usize) {
    // Work in units of the largest semi-axis (s' ∈ (0, 1], t' = t / s_max²), so that
    // nothing over- or underflows for any representable y.
    let k = s.iter().fold(0.0_f64, |m, &v| m.max(v));
    let s = s.map(|v| v / k);
    let y = y.map(|v| v / k);
    let sy: [f64; N] = std::array::from_fn(|i| s[i] * y[i]);
    // r_i(t) = s_i y_i / (t + s_i²) are the normalised coordinates of the candidate point,
    // and F(t) = Σ r_i(t)² − 1.
    let terms = |t: f64| -> [f64; N] { std::array::from_fn(|i| sy[i] / (t + s[i] * s[i])) };
    let eval = |t: f64| -> (f64, f64) {
        let mut f = -1.0;
        let mut df = 0.0;
        for i in 0..N {
            let den = t + s[i] * s[i];
            let r = sy[i] / den;
            f += r * r;
            df -= 2.0 * r * r / den;
        }
        (f, df)
    };
    // Bracket: one term alone reaches 1 at t = s_i y_i − s_i², so F ≥ 0 there; and
    // F(t) < Σ (s_i y_i / t)² − 1, which is 0 at t = ‖s ∘ y‖. Far from the ellipsoid the
    // two are within a factor √N, so Newton needs few steps from any distance.
    let mut lo = (0..N).map(|i| sy[i] - s[i] * s[i]).fold(0.0_f64, f64::max);
    let sy_max = sy.iter().fold(0.0_f64, |m, &v| m.max(v));
    let mut hi = sy_max * sy.iter().map(|v| (v / sy_max).powi(2)).sum::<f64>().sqrt();
    let mut t = lo;
    let (mut f, mut df) = eval(t);
    let mut iterations = 0;
    // F is convex and decreasing: Newton from the left end approaches the root from the
    // left; a step that would leave the bracket (rounding, or from the right) is replaced
    // by a bisection. Stop when the Newton correction is a few ulp of t or the bracket has
    // closed.
    while iterations < MAX_ROOT_ITERATIONS {
        if f == 0.0 || hi - lo <= 4.0 * f64::EPSILON * hi {
            break;
        }
        iterations += 1;
        let newton = t - f / df;
        if newton.is_finite() && (newton - t).abs() <= 4.0 * f64::EPSILON * t {
            break;
        }
        t = if newton.is_finite() && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        (f, df) = eval(t);
        if f > 0.0 {
            lo = t;
        } else {
            hi = t;
        }
    }
    let r = terms(t);
    // The root makes ‖r‖ = 1 to rounding; renormalise so the point is on the surface.
    let norm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
    let r = if norm.is_finite() && norm > 0.0 {
        r.map(|v| v / norm)
    } else {
        r
    };
    (r, iterations)
}

/// Least-squares half-ellipsoid of a cloud of reachable tip positions (mm, actuator frame),
/// such as the equilibria of a staircase record.
///
/// What is fitted, exactly:
/// 1. **Provisional half-ellipsoid from the ranges**: centre x₀, y₀ at mid-range, z₀ at
///    the lowest z of the points; a, b the half ranges in x, y; c_z the range in z.
/// 2. **Boundary selection**: in the provisional normalised coordinates `u`, the directions
///    of the upper hemisphere are binned into [`ELEVATION_BINS`] bands equal in area
///    (uniform in sin(elevation)) × [`AZIMUTH_BINS`] sectors, and each bin keeps its point of largest `‖u‖`. Only this
///    outer envelope is fitted: interior points of the reachable volume say nothing about
///    its boundary. At least [`MIN_FIT_POINTS`] bins must be occupied.
/// 3. **Algebraic least squares** of the axis-aligned quadric
///    `A u_x² + B u_y² + C u_z² + D u_x + E u_y = 1` over the envelope points, in the
///    provisional normalised coordinates (centred and scaled, so the problem is well
///    conditioned: the solution is near A = B = C = 1, D = E = 0). It minimises
///    `Σ (A u_x² + … + E u_y − 1)²`, the algebraic residual, which near the surface is about
///    twice the normalised radial distance. Solved by SVD (no normal equations); a
///    rank-deficient system, A, B or C not positive, or an ellipsoid far out of scale with
///    the data is [`WorkspaceError::Degenerate`]. Completing the squares gives the centre
///    `(−D / 2A, −E / 2B, 0)` and the semi-axes `(√(G/A), √(G/B), √(G/C))`,
///    `G = 1 + D²/4A + E²/4B`, mapped back to mm.
/// 4. Steps 2-3 once more, with the fitted half-ellipsoid as the provisional one.
///
/// **The base plane is held at the lowest point** (there is no `u_z` term, so z₀, the
/// base plane, stays at the lowest z of the points). The five free parameters are x₀, y₀
/// and the three semi-axes. The reason is the shape of the real dome:
/// its most bent poses are both its lowest and its widest, so its surface still slopes
/// outward at the rim instead of turning vertical as an ellipsoid does at its equator.
/// With a free z₀ (a sixth, `F u_z`, term) the least-squares quadric of the
/// simulator's staircase equilibria is a hyperboloid (C < 0), not an ellipsoid, for 167 as
/// for 1000 equilibria; with the base held it is an ellipsoid of extents ≈ 204 × 203 ×
/// 64 mm, near the paper's 195 × 200 × 63 mm. A single low outlier lowers the base, so
/// feed equilibria (averaged holds), not raw samples.
///
/// Errors: fewer than [`MIN_FIT_POINTS`] points ([`WorkspaceError::TooFewPoints`]), a
/// non-finite point ([`WorkspaceError::NotFinite`]), no extent along some axis or an
/// unusable quadric ([`WorkspaceError::Degenerate`]).
///
/// A least-squares fit is not a hull: envelope points lie on both sides of the result
/// (on the simulator's equilibria up to ≈ 15 mm outside, at the lobes of its 3-fold
/// footprint), and the solid contains unreachable points below the shell of equilibria.
/// Because each bin keeps its outermost point, measurement noise biases the semi-axes
/// outward by about the expected maximum of the noise over the points of a bin.
pub fn fit_half_ellipsoid(points: &[Vector3<f64>]) -> Result<HalfEllipsoid, WorkspaceError> {
    if points.len() < MIN_FIT_POINTS {
        return Err(WorkspaceError::TooFewPoints {
            found: points.len(),
            needed: MIN_FIT_POINTS,
        });
    }
    if let Some(index) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(WorkspaceError::NotFinite { index });
    }
    let provisional = range_ellipsoid(points)?;
    if let Some(thin) = crate::reference::trajectory::flat_axis(&provisional) {
        return fit_flat(points, provisional, thin);
    }
    let first = quadric_fit(&select_boundary(points, &provisional)?, &provisional)?;
    quadric_fit(&select_boundary(points, &first)?, &first)
}

/// [`fit_half_ellipsoid`] of a flat cloud: one horizontal range under
/// [`FLAT_FRACTION`](crate::reference::trajectory::FLAT_FRACTION) of the other, as the
/// tips of an actuator that bends in one plane (two chambers). Across the thin axis the
/// envelope is noise, and the 3-D quadric's coefficient along it is not determined (it
/// came out negative on simulated units 1 and 2). The half-ellipse of the wide axis and z
/// is fitted instead, by steps 2-4 in that plane (the outermost point of each of
/// `ELEVATION_BINS · AZIMUTH_BINS / 2` angle bins of the upper half-plane, then the
/// quadric `B u_w² + C u_z² + E u_w = 1`), and the thin semi-axis is the points' half
/// range along it (at least 1e-3 of the wide one), centred on its middle.
fn fit_flat(
    points: &[Vector3<f64>],
    provisional: HalfEllipsoid,
    thin: usize,
) -> Result<HalfEllipsoid, WorkspaceError> {
    let wide = 1 - thin;
    let mut e = provisional;
    for _ in 0..2 {
        let bins = ELEVATION_BINS * AZIMUTH_BINS / 2;
        let mut best: Vec<Option<(f64, [f64; 2])>> = vec![None; bins];
        for p in points {
            let u = e.normalized(p);
            let v = [u[wide], u[2]];
            let r = v[0].hypot(v[1]);
            if r.is_nan() || r <= 0.0 {
                continue;
            }
            let angle = v[1].max(0.0).atan2(v[0]); // [0, π]
            let bin = ((angle / std::f64::consts::PI * bins as f64) as usize).min(bins - 1);
            if best[bin].is_none_or(|(rb, _)| r > rb) {
                best[bin] = Some((r, v));
            }
        }
        let boundary: Vec<[f64; 2]> = best.into_iter().flatten().map(|(_, v)| v).collect();
        if boundary.len() < MIN_FIT_POINTS {
            return Err(WorkspaceError::Degenerate {
                reason: "the points cover too few directions of the upper half-plane",
            });
        }
        let design = DMatrix::from_fn(boundary.len(), 3, |r, col| {
            let v = boundary[r];
            match col {
                0 => v[0] * v[0],
                1 => v[1] * v[1],
                _ => v[0],
            }
        });
        let svd = design.svd(true, true);
        let (sv_max, sv_min) = (svd.singular_values.max(), svd.singular_values.min());
        if sv_min.is_nan() || sv_min <= 1e-10 * sv_max {
            return Err(WorkspaceError::Degenerate {
                reason: "the envelope points do not determine the half-ellipse",
            });
        }
        let q = svd
            .solve(&DVector::from_element(boundary.len(), 1.0), 0.0)
            .map_err(|_| WorkspaceError::Degenerate {
                reason: "the half-ellipse least-squares problem could not be solved",
            })?;
        if !(q[0] > 0.0 && q[1] > 0.0) {
            return Err(WorkspaceError::Degenerate {
                reason: "the fitted quadric is not an ellipse (a squared coefficient is not positive)",
            });
        }
        let g = 1.0 + q[2] * q[2] / (4.0 * q[0]);
        let (centre_u, semi_w, semi_z) =
            (-q[2] / (2.0 * q[0]), (g / q[0]).sqrt(), (g / q[1]).sqrt());
        if !([semi_w, semi_z].iter().all(|v| (1e-3..=1e3).contains(v)) && centre_u.abs() <= 1e3) {
            return Err(WorkspaceError::Degenerate {
                reason: "the fitted ellipse is out of scale with the points",
            });
        }
        let (c0, s0) = (Vector3::from(e.center), Vector3::from(e.semi_axes));
        let mut center = c0;
        let mut semi = s0;
        center[wide] = c0[wide] + s0[wide] * centre_u;
        semi[wide] = s0[wide] * semi_w;
        semi[2] = s0[2] * semi_z;
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p[thin]), hi.max(p[thin]))
            });
        center[thin] = 0.5 * (lo + hi);
        semi[thin] = (0.5 * (hi - lo)).max(1e-3 * semi[wide]);
        e = HalfEllipsoid::new(center, semi).map_err(|_| WorkspaceError::Degenerate {
            reason: "the fitted ellipse is not finite",
        })?;
    }
    Ok(e)
}

/// The workspace of a planar tip (m = 2, docs/conventions.md "Outputs"): the smallest
/// axis-aligned ellipse in the X_A-Y_A plane, centred on the middle of the points' ranges
/// with semi-axes in the ratio of those ranges, that contains every point. It is held as
/// a [`HalfEllipsoid`] whose base disk is that ellipse (centre at z = 0, `c_z` the larger
/// semi-axis): a reference in the plane is inside it exactly when it is inside the
/// ellipse, and its projection stays in the plane (the ellipsoid is symmetric about it, so
/// the closest point to a point of the plane lies in the plane).
///
/// Errors as [`fit_half_ellipsoid`]; a planar point set must have `z = 0` throughout.
pub fn fit_planar_workspace(points: &[Vector3<f64>]) -> Result<HalfEllipsoid, WorkspaceError> {
    if points.len() < MIN_FIT_POINTS {
        return Err(WorkspaceError::TooFewPoints {
            found: points.len(),
            needed: MIN_FIT_POINTS,
        });
    }
    if let Some(index) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(WorkspaceError::NotFinite { index });
    }
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in points {
        for i in 0..2 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    let range = [hi[0] - lo[0], hi[1] - lo[1]];
    let scale = lo
        .iter()
        .chain(&hi)
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(range[0])
        .max(range[1]);
    if range.iter().any(|&r| r <= 1e-9 * scale) {
        return Err(WorkspaceError::Degenerate {
            reason: "the planar points have no extent along x or y (identical or collinear)",
        });
    }
    let c = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let half = [0.5 * range[0], 0.5 * range[1]];
    // the largest normalised radius over the points scales the range ellipse to cover them
    let k = points
        .iter()
        .map(|p| ((p[0] - c[0]) / half[0]).powi(2) + ((p[1] - c[1]) / half[1]).powi(2))
        .fold(0.0f64, f64::max)
        .sqrt()
        .max(1e-12);
    let (a, b) = (half[0] * k, half[1] * k);
    HalfEllipsoid::new(Vector3::new(c[0], c[1], 0.0), Vector3::new(a, b, a.max(b)))
}

/// Step 1 of the fit: the half-ellipsoid spanned by the ranges of the points.
fn range_ellipsoid(points: &[Vector3<f64>]) -> Result<HalfEllipsoid, WorkspaceError> {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let range = hi - lo;
    let scale = range.amax().max(lo.amax()).max(hi.amax());
    if range.iter().any(|&r| r <= 1e-9 * scale) {
        return Err(WorkspaceError::Degenerate {
            reason: "the points have no extent along some axis (identical or coplanar)",
        });
    }
    let center = Vector3::new(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]);
    let semi_axes = Vector3::new(0.5 * range[0], 0.5 * range[1], range[2]);
    HalfEllipsoid::new(center, semi_axes)
}

/// Step 2 of the fit: the outermost point (largest `‖u‖`) of each direction bin of the
/// upper hemisphere of `e`, as normalised coordinates `u` of `e`.
fn select_boundary(
    points: &[Vector3<f64>],
    e: &HalfEllipsoid,
) -> Result<Vec<Vector3<f64>>, WorkspaceError> {
    let (ne, na) = (ELEVATION_BINS, AZIMUTH_BINS);
    let mut best: Vec<Option<(f64, Vector3<f64>)>> = vec![None; ne * na];
    for p in points {
        let u = e.normalized(p);
        let r = u.norm();
        if r.is_nan() || r <= 0.0 {
            continue;
        }
        let sin_el = (u[2] / r).clamp(0.0, 1.0);
        let band = ((sin_el * ne as f64) as usize).min(ne - 1);
        let az = u[1].atan2(u[0]) + std::f64::consts::PI; // [0, 2π]
        let sector = ((az / std::f64::consts::TAU * na as f64) as usize).min(na - 1);
        let slot = &mut best[band * na + sector];
        if slot.is_none_or(|(rb, _)| r > rb) {
            *slot = Some((r, u));
        }
    }
    let boundary: Vec<Vector3<f64>> = best.into_iter().flatten().map(|(_, u)| u).collect();
    if boundary.len() < MIN_FIT_POINTS {
        return Err(WorkspaceError::Degenerate {
            reason: "the points cover too few directions of the upper hemisphere",
        });
    }
    Ok(boundary)
}

/// Step 3 of the fit: the axis-aligned quadric through the envelope points `u` (normalised
/// coordinates of `e`), as a half-ellipsoid in mm.
fn quadric_fit(u: &[Vector3<f64>], e: &HalfEllipsoid) -> Result<HalfEllipsoid, WorkspaceError> {
    // Columns u_x², u_y², u_z², u_x, u_y: no u_z term, the base plane u_z = 0 is held.
    let m = u.len();
    let design = DMatrix::from_fn(m, 5, |r, col| {
        let v = u[r];
        match col {
            0..=2 => v[col] * v[col],
            _ => v[col - 3],
        }
    });
    let rhs = DVector::from_element(m, 1.0);
    let svd = design.svd(true, true);
    let sv_max = svd.singular_values.max();
    let sv_min = svd.singular_values.min();
    if sv_min.is_nan() || sv_min <= 1e-10 * sv_max {
        return Err(WorkspaceError::Degenerate {
            reason: "the envelope points do not determine the quadric",
        });
    }
    let q = svd
        .solve(&rhs, 0.0)
        .map_err(|_| WorkspaceError::Degenerate {
            reason: "the quadric least-squares problem could not be solved",
        })?;
    let (quad, lin) = ([q[0], q[1], q[2]], [q[3], q[4], 0.0]);
    if !quad.iter().all(|&v| v > 0.0) {
        return Err(WorkspaceError::Degenerate {
            reason: "the fitted quadric is not an ellipsoid (a squared coefficient is not positive)",
        });
    }
    let g = 1.0
        + (0..3)
            .map(|i| lin[i] * lin[i] / (4.0 * quad[i]))
            .sum::<f64>();
    let center_u = Vector3::from_fn(|i, _| -lin[i] / (2.0 * quad[i]));
    let semi_u = Vector3::from_fn(|i, _| (g / quad[i]).sqrt());
    // The envelope spans about the unit sphere in these coordinates; an ellipsoid three
    // orders of magnitude off is a near-planar or otherwise unusable fit.
    let sane = semi_u.iter().all(|&v| (1e-3..=1e3).contains(&v)) && center_u.amax() <= 1e3;
    if !sane {
        return Err(WorkspaceError::Degenerate {
            reason: "the fitted ellipsoid is out of scale with the points",
        });
    }
    let c0 = Vector3::from(e.center);
    let s0 = Vector3::from(e.semi_axes);
    HalfEllipsoid::new(c0 + s0.component_mul(&center_u), s0.component_mul(&semi_u)).map_err(|_| {
        WorkspaceError::Degenerate {
            reason: "the fitted ellipsoid is not finite",
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, TAU};

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    fn bits(p: &Vector3<f64>) -> [u64; 3] {
        [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()]
    }

    fn paper_like() -> HalfEllipsoid {
        HalfEllipsoid::new(v(2.0, -3.0, 180.0), v(97.0, 100.0, 63.0)).unwrap()
    }

    /// Standard normal by Box-Muller (rand_distr is not a dependency of core).
    fn normal(rng: &mut ChaCha8Rng) -> f64 {
        let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
        let u2: f64 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }

    /// A direction uniform on the upper unit hemisphere (z ≥ 0).
    fn upper_direction(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        loop {
            let d = v(
                2.0 * rng.random::<f64>() - 1.0,
                2.0 * rng.random::<f64>() - 1.0,
                rng.random::<f64>(),
            );
            let n = d.norm();
            if n > 1e-3 && n <= 1.0 {
                return d / n;
            }
        }
    }

    /// `n_surface` points on the dome of `e` (with isotropic Gaussian noise `sigma`, mm)
    /// and `n_interior` points uniform in the solid.
    fn cloud(
        e: &HalfEllipsoid,
        n_surface: usize,
        n_interior: usize,
        sigma: f64,
        seed: u64,
    ) -> Vec<Vector3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c = Vector3::from(e.center);
        let s = Vector3::from(e.semi_axes);
        let mut pts = Vec::new();
        for _ in 0..n_surface {
            let d = upper_direction(&mut rng);
            let noise = v(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * sigma;
            pts.push(c + s.component_mul(&d) + noise);
        }
        while pts.len() < n_surface + n_interior {
            let u = v(
                2.0 * rng.random::<f64>() - 1.0,
                2.0 * rng.random::<f64>() - 1.0,
                rng.random::<f64>(),
            );
            if u.norm_squared() <= 1.0 {
                pts.push(c + s.component_mul(&u));
            }
        }
        pts
    }

    fn fit_errors(fit: &HalfEllipsoid, truth: &HalfEllipsoid) -> (f64, f64) {
        let dc = (Vector3::from(fit.center) - Vector3::from(truth.center)).amax();
        let ds = (Vector3::from(fit.semi_axes) - Vector3::from(truth.semi_axes)).amax();
        (dc, ds)
    }

    // ---------------------------------------------------------------- fit

    #[test]
    fn fit_is_exact_on_dome_points_alone() {
        // Only surface points: every envelope point is on the quadric, so the fit is exact
        // up to rounding (and to how close the lowest sample is to the base plane).
        let truth = paper_like();
        let mut pts = cloud(&truth, 600, 0, 0.0, 2);
        // one rim point exactly in the base plane, so the held base is the true one
        pts.push(Vector3::from(truth.center) + v(97.0, 0.0, 0.0));
        let fit = fit_half_ellipsoid(&pts).unwrap();
        let (dc, ds) = fit_errors(&fit, &truth);
        eprintln!("dome-only fit: max centre error {dc:.3e} mm, max semi-axis error {ds:.3e} mm");
        assert!(dc < 1e-6 && ds < 1e-6, "centre error {dc}, axis error {ds}");
    }

    /// `n` points on the half-ellipse of `e` in its y-z plane, each displaced across it (x)
    /// by a uniform draw in ±`thick`, as the equilibria of an actuator bending in one plane.
    fn flat_cloud(e: &HalfEllipsoid, n: usize, thick: f64, seed: u64) -> Vec<Vector3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c = Vector3::from(e.center);
        (0..n)
            .map(|i| {
                let a = std::f64::consts::PI * (i as f64 + 0.5) / n as f64;
                let x = thick * (2.0 * rng.random::<f64>() - 1.0);
                c + v(x, e.semi_axes[1] * a.cos(), e.semi_axes[2] * a.sin())
            })
            .collect()
    }

    #[test]
    fn a_flat_cloud_is_fitted_in_its_plane() {
        // the dome of a two-chamber actuator: 81 × 43 mm in y-z, 0.4 mm across in x. The
        // 3-D quadric's x coefficient is noise there (on simulated units 1 and 2 it came out
        // negative, "not an ellipsoid"); the flat fit is exact on the half-ellipse's points
        let truth = HalfEllipsoid::new(v(0.3, -1.6, 194.2), v(1.0, 81.0, 43.0)).unwrap();
        for seed in 0..5 {
            let mut pts = flat_cloud(&truth, 200, 0.4, seed);
            pts.push(Vector3::from(truth.center) + v(0.0, 81.0, 0.0)); // a rim point in the base
            let fit = fit_half_ellipsoid(&pts).unwrap();
            assert_relative_eq!(fit.center[1], -1.6, epsilon = 1e-6);
            assert_relative_eq!(fit.center[2], 194.2, epsilon = 1e-6);
            assert_relative_eq!(fit.semi_axes[1], 81.0, epsilon = 1e-6);
            assert_relative_eq!(fit.semi_axes[2], 43.0, epsilon = 1e-6);
            // across: the middle and the half range of the points' x
            let (lo, hi) = pts
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                    (l.min(p[0]), h.max(p[0]))
                });
            assert_relative_eq!(fit.center[0], 0.5 * (lo + hi), epsilon = 1e-12);
            assert_relative_eq!(fit.semi_axes[0], 0.5 * (hi - lo), epsilon = 1e-12);
            assert_eq!(crate::reference::trajectory::flat_axis(&fit), Some(0));
        }
        // flat along y instead: the same with the axes swapped
        let swapped: Vec<_> = flat_cloud(&truth, 200, 0.4, 9)
            .into_iter()
            .map(|p| v(p[1], p[0], p[2]))
            .collect();
        let fit = fit_half_ellipsoid(&swapped).unwrap();
        assert_eq!(crate::reference::trajectory::flat_axis(&fit), Some(1));
        assert!((fit.semi_axes[0] - 81.0).abs() < 0.5, "{fit:?}");
    }

    #[test]
    fn fit_recovers_a_noise_free_half_ellipsoid() {
        let truth = paper_like();
        let pts = cloud(&truth, 400, 2000, 0.0, 1);
        let fit = fit_half_ellipsoid(&pts).unwrap();
        let (dc, ds) = fit_errors(&fit, &truth);
        // Not exact: with 400 dome points over 144 bins a few bins hold interior points only,
        // and their outermost point lies a little inside the dome.
        eprintln!(
            "noise-free fit: {fit:?}, max centre error {dc:.3e} mm, max semi-axis error {ds:.3e} mm"
        );
        assert!(dc < 0.5 && ds < 0.5, "centre error {dc}, axis error {ds}");
    }

    #[test]
    fn fit_recovers_a_noisy_half_ellipsoid() {
        let truth = paper_like();
        for seed in 0..5 {
            let pts = cloud(&truth, 400, 2000, 0.5, 100 + seed);
            let fit = fit_half_ellipsoid(&pts).unwrap();
            let (dc, ds) = fit_errors(&fit, &truth);
            eprintln!(
                "noisy fit (σ = 0.5 mm, seed {seed}): centre {:?}, semi-axes {:?}, max errors {dc:.2} / {ds:.2} mm",
                fit.center, fit.semi_axes
            );
            assert!(
                dc < 3.0 && ds < 3.0,
                "seed {seed}: centre error {dc}, axis error {ds}"
            );
        }
    }

    #[test]
    fn fit_ignores_the_interior_and_follows_translation() {
        let truth = HalfEllipsoid::new(v(-10.0, 5.0, 150.0), v(60.0, 80.0, 40.0)).unwrap();
        // Far more interior points than surface points: the envelope still decides.
        let pts = cloud(&truth, 300, 20_000, 0.0, 7);
        let fit = fit_half_ellipsoid(&pts).unwrap();
        let (dc, ds) = fit_errors(&fit, &truth);
        assert!(dc < 0.5 && ds < 0.5, "centre error {dc}, axis error {ds}");
        let offset = v(30.0, -20.0, 12.5);
        let moved: Vec<_> = pts.iter().map(|p| p + offset).collect();
        let fit2 = fit_half_ellipsoid(&moved).unwrap();
        for i in 0..3 {
            assert_relative_eq!(fit2.center[i], fit.center[i] + offset[i], epsilon = 1e-6);
            assert_relative_eq!(fit2.semi_axes[i], fit.semi_axes[i], epsilon = 1e-6);
        }
    }

    #[test]
    fn fit_of_a_thin_shell_like_the_staircase_equilibria() {
        // Equilibria fill a shell between the extension dome and a flatter inner dome; only
        // the outer dome and the rim are boundary.
        let truth = paper_like();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let c = Vector3::from(truth.center);
        let s = Vector3::from(truth.semi_axes);
        let pts: Vec<_> = (0..3000)
            .map(|_| {
                let d = upper_direction(&mut rng);
                let depth = rng.random::<f64>() * 0.5 * d[2]; // thick at the top, thin at the rim
                c + s.component_mul(&(d * (1.0 - depth)))
            })
            .collect();
        let fit = fit_half_ellipsoid(&pts).unwrap();
        let (dc, ds) = fit_errors(&fit, &truth);
        // The outermost of ~20 points per bin lies inside the dome by about
        // 0.5·u_z·c_z / 21 ≈ 1.5 mm at the top: a finite sample's envelope is inside the
        // true boundary.
        eprintln!("shell fit: max errors {dc:.3} / {ds:.3} mm");
        assert!(dc < 3.0 && ds < 3.0, "centre error {dc}, axis error {ds}");
    }

    #[test]
    fn fit_errors_are_reported_not_panicked() {
        let e = paper_like();
        let pts = cloud(&e, 9, 0, 0.0, 1);
        assert_eq!(
            fit_half_ellipsoid(&pts),
            Err(WorkspaceError::TooFewPoints {
                found: 9,
                needed: 10
            })
        );
        assert_eq!(
            fit_half_ellipsoid(&[]),
            Err(WorkspaceError::TooFewPoints {
                found: 0,
                needed: 10
            })
        );
        let mut pts = cloud(&e, 50, 50, 0.0, 1);
        pts[17][1] = f64::NAN;
        pts[30][2] = f64::INFINITY;
        assert_eq!(
            fit_half_ellipsoid(&pts),
            Err(WorkspaceError::NotFinite { index: 17 })
        );

        let same = vec![v(1.0, 2.0, 3.0); 20];
        assert!(matches!(
            fit_half_ellipsoid(&same),
            Err(WorkspaceError::Degenerate { .. })
        ));
        let zeros = vec![Vector3::zeros(); 20];
        assert!(matches!(
            fit_half_ellipsoid(&zeros),
            Err(WorkspaceError::Degenerate { .. })
        ));

        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let flat: Vec<_> = (0..200)
            .map(|_| {
                v(
                    rng.random::<f64>() * 100.0,
                    rng.random::<f64>() * 100.0,
                    180.0,
                )
            })
            .collect();
        assert!(matches!(
            fit_half_ellipsoid(&flat),
            Err(WorkspaceError::Degenerate { .. })
        ));
        // A tilted plane has extent along every axis: the quadric fit must reject it.
        for (alpha, beta) in [(0.5, 0.3), (0.4, 0.0), (0.0, -0.7)] {
            let tilted: Vec<_> = (0..300)
                .map(|_| {
                    let (x, y) = (rng.random::<f64>() * 100.0, rng.random::<f64>() * 100.0);
                    v(x, y, 180.0 + alpha * x + beta * y)
                })
                .collect();
            let r = fit_half_ellipsoid(&tilted);
            assert!(
                matches!(r, Err(WorkspaceError::Degenerate { .. })),
                "tilted plane ({alpha}, {beta}): {r:?}"
            );
        }
        // A straight line.
        let line: Vec<_> = (0..50)
            .map(|k| v(k as f64, 2.0 * k as f64, 180.0 + 0.5 * k as f64))
            .collect();
        assert!(matches!(
            fit_half_ellipsoid(&line),
            Err(WorkspaceError::Degenerate { .. })
        ));
    }

    // ---------------------------------------------------------------- shape

    #[test]
    fn new_validates_and_serde_round_trips() {
        let c = v(0.0, 0.0, 180.0);
        assert!(matches!(
            HalfEllipsoid::new(c, v(1.0, 0.0, 1.0)),
            Err(WorkspaceError::BadShape {
                field: "semi_axes",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            HalfEllipsoid::new(c, v(1.0, 1.0, -2.0)),
            Err(WorkspaceError::BadShape {
                field: "semi_axes",
                index: 2,
                ..
            })
        ));
        assert!(matches!(
            HalfEllipsoid::new(c, v(f64::INFINITY, 1.0, 1.0)),
            Err(WorkspaceError::BadShape {
                field: "semi_axes",
                index: 0,
                ..
            })
        ));
        assert!(matches!(
            HalfEllipsoid::new(v(0.0, f64::NAN, 0.0), v(1.0, 1.0, 1.0)),
            Err(WorkspaceError::BadShape {
                field: "center",
                index: 1,
                ..
            })
        ));
        let e = paper_like();
        let json = serde_json::to_string(&e).unwrap();
        assert_eq!(
            json,
            r#"{"center":[2.0,-3.0,180.0],"semi_axes":[97.0,100.0,63.0]}"#
        );
        let back: HalfEllipsoid = serde_json::from_str(&json).unwrap();
        assert_eq!(back, e);
        let bad = r#"{"center":[0.0,0.0,0.0],"semi_axes":[1.0,-1.0,1.0]}"#;
        assert!(serde_json::from_str::<HalfEllipsoid>(bad).is_err());
        assert_eq!(e.extents(), v(194.0, 200.0, 63.0));
    }

    #[test]
    fn contains_the_solid_and_nothing_else() {
        let e = paper_like();
        let c = Vector3::from(e.center);
        assert!(e.contains(&c));
        assert!(e.contains(&(c + v(0.0, 0.0, 63.0))));
        assert!(e.contains(&(c + v(97.0, 0.0, 0.0))));
        assert!(!e.contains(&(c + v(0.0, 0.0, 63.001))));
        assert!(!e.contains(&(c + v(0.0, 0.0, -0.001))));
        assert!(!e.contains(&(c + v(97.01, 0.0, 0.0))));
        assert!(!e.contains(&v(f64::NAN, 0.0, 180.0)));
        // within the documented tolerance
        assert!(e.contains(&(c + v(0.0, 0.0, 63.0 * (1.0 + 5e-10)))));
        assert!(e.contains(&(c + v(0.0, 0.0, -63.0 * 5e-10))));
    }

    // ---------------------------------------------------------------- projection

    #[test]
    fn inside_points_are_unchanged_bit_for_bit() {
        let e = paper_like();
        for p in cloud(&e, 0, 500, 0.0, 11) {
            assert_eq!(bits(&e.project(&p)), bits(&p));
        }
        // boundary points are inside too
        for p in cloud(&e, 200, 0, 0.0, 12) {
            if e.contains(&p) {
                assert_eq!(bits(&e.project(&p)), bits(&p));
            }
        }
    }

    /// Outside points in a box twice the size of `e`.
    fn outside_points(e: &HalfEllipsoid, n: usize, seed: u64) -> Vec<Vector3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let c = Vector3::from(e.center);
        let s = Vector3::from(e.semi_axes);
        let mut out = Vec::new();
        while out.len() < n {
            let u = v(
                4.0 * rng.random::<f64>() - 2.0,
                4.0 * rng.random::<f64>() - 2.0,
                4.0 * rng.random::<f64>() - 2.0,
            );
            let p = c + s.component_mul(&u);
            if !e.contains(&p) {
                out.push(p);
            }
        }
        out
    }

    /// Brute-force distance from `p` to a dense sampling of the boundary of `e` (dome by a
    /// (θ, φ) grid, base disk by an (r, φ) grid).
    fn brute_force_distance(e: &HalfEllipsoid, p: &Vector3<f64>) -> f64 {
        let c = Vector3::from(e.center);
        let s = Vector3::from(e.semi_axes);
        let (n_theta, n_phi, n_r) = (180, 360, 90);
        let mut best = f64::INFINITY;
        for j in 0..n_phi {
            let phi = TAU * j as f64 / n_phi as f64;
            let (sp, cp) = phi.sin_cos();
            for i in 0..=n_theta {
                let theta = FRAC_PI_2 * i as f64 / n_theta as f64;
                let (st, ct) = theta.sin_cos();
                let q = c + v(s[0] * st * cp, s[1] * st * sp, s[2] * ct);
                best = best.min((q - p).norm());
            }
            for i in 0..=n_r {
                let r = i as f64 / n_r as f64;
                let q = c + v(s[0] * r * cp, s[1] * r * sp, 0.0);
                best = best.min((q - p).norm());
            }
        }
        best
    }

    #[test]
    fn projection_is_optimal_against_brute_force() {
        let shapes = [
            paper_like(),
            HalfEllipsoid::new(v(0.0, 0.0, 0.0), v(30.0, 120.0, 200.0)).unwrap(),
            HalfEllipsoid::new(v(5.0, 5.0, 5.0), v(50.0, 50.0, 10.0)).unwrap(),
        ];
        let mut worst_gap: f64 = 0.0;
        for (k, e) in shapes.iter().enumerate() {
            for p in outside_points(e, 25, 20 + k as u64) {
                let q = e.project(&p);
                assert!(e.contains(&q), "{p:?} → {q:?} not in the solid");
                let d = (q - p).norm();
                let brute = brute_force_distance(e, &p);
                let scale = Vector3::from(e.semi_axes).amax();
                assert!(
                    d <= brute + 1e-9 * scale,
                    "{p:?}: projection {d} farther than brute force {brute}"
                );
                worst_gap = worst_gap.max(brute - d);
            }
        }
        // The grid is fine enough that it should come close (catches a wrong metric).
        eprintln!("largest brute-force excess over the projection: {worst_gap:.3e} mm");
        assert!(
            worst_gap < 0.5,
            "brute force is {worst_gap} mm worse than the projection"
        );
    }

    #[test]
    fn projected_points_are_on_the_boundary_and_idempotent() {
        let e = paper_like();
        let interior = cloud(&e, 0, 50, 0.0, 32);
        for p in outside_points(&e, 500, 31) {
            let q = e.project(&p);
            assert!(q.iter().all(|x| x.is_finite()));
            assert!(e.contains(&q));
            let on_dome = (e.normalized(&q).norm() - 1.0).abs() < 1e-12;
            let on_base = (q[2] - e.center[2]).abs() < 1e-12 * e.semi_axes[2];
            assert!(on_dome || on_base, "{q:?} is not on the boundary");
            assert_eq!(bits(&e.project(&q)), bits(&q));
            // Variational inequality of a projection onto a convex set:
            // (p − q)·(k − q) ≤ 0 for every k in the solid (here its vertices and a sample).
            let c = Vector3::from(e.center);
            let probes = [
                c,
                c + v(0.0, 0.0, e.semi_axes[2]),
                c + v(e.semi_axes[0], 0.0, 0.0),
                c - v(0.0, e.semi_axes[1], 0.0),
            ];
            for k in probes.iter().chain(&interior) {
                let lhs = (p - q).dot(&(k - q));
                assert!(
                    lhs <= 1e-9 * (p - q).norm() * 200.0,
                    "{p:?} → {q:?}: {lhs} at {k:?}"
                );
            }
        }
    }

    #[test]
    fn points_below_the_base_go_to_the_disk() {
        let e = paper_like();
        let c = Vector3::from(e.center);
        // under the disk: straight up
        let q = e.project(&(c + v(10.0, -20.0, -50.0)));
        assert_relative_eq!(q, c + v(10.0, -20.0, 0.0), epsilon = 1e-12);
        // below and beyond the rim, on the X_A axis: the rim point
        let q = e.project(&(c + v(150.0, 0.0, -5.0)));
        assert_relative_eq!(q, c + v(97.0, 0.0, 0.0), epsilon = 1e-9);
        let q = e.project(&(c + v(0.0, -300.0, -5.0)));
        assert_relative_eq!(q, c + v(0.0, -100.0, 0.0), epsilon = 1e-9);
        // exactly in the base plane, beyond the rim: same as the 2-D ellipse projection
        let p = c + v(120.0, 80.0, 0.0);
        let q = e.project(&p);
        assert_relative_eq!(q[2], c[2]);
        assert_relative_eq!((e.normalized(&q)).norm(), 1.0, epsilon = 1e-12);
        // and the 2-D normal condition: (p − q) ∥ (x/a², y/b²)
        let n = v(
            (q[0] - c[0]) / (97.0 * 97.0),
            (q[1] - c[1]) / (100.0 * 100.0),
            0.0,
        );
        assert_relative_eq!(
            (p - q).cross(&n).norm(),
            0.0,
            epsilon = 1e-9 * (p - q).norm() * n.norm()
        );
    }

    #[test]
    fn points_on_an_axis() {
        let e = paper_like();
        let c = Vector3::from(e.center);
        let cases = [
            (v(0.0, 0.0, 500.0), v(0.0, 0.0, 63.0)),
            (v(0.0, 0.0, 63.0 + 1e-6), v(0.0, 0.0, 63.0)),
            (v(200.0, 0.0, 0.0), v(97.0, 0.0, 0.0)),
            (v(-200.0, 0.0, 0.0), v(-97.0, 0.0, 0.0)),
            (v(0.0, 250.0, 0.0), v(0.0, 100.0, 0.0)),
            (v(0.0, 0.0, -10.0), v(0.0, 0.0, -10.0 + 10.0)),
        ];
        for (d, expected) in cases {
            let q = e.project(&(c + d));
            assert_relative_eq!(q, c + expected, epsilon = 1e-9);
        }
        // In a coordinate plane (y = 0) above the base: stays in the plane, on the dome.
        let q = e.project(&(c + v(120.0, 0.0, 40.0)));
        assert_relative_eq!(q[1], c[1]);
        assert_relative_eq!(e.normalized(&q).norm(), 1.0, epsilon = 1e-12);
    }

    #[test]
    fn sphere_matches_the_closed_form() {
        let r = 80.0;
        let c = v(3.0, -4.0, 100.0);
        let e = HalfEllipsoid::new(c, Vector3::repeat(r)).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        for _ in 0..500 {
            let p = c + v(
                400.0 * rng.random::<f64>() - 200.0,
                400.0 * rng.random::<f64>() - 200.0,
                400.0 * rng.random::<f64>() - 200.0,
            );
            let d = p - c;
            let expected = if d[2] > 0.0 {
                if d.norm() <= r {
                    p
                } else {
                    c + d * (r / d.norm())
                }
            } else {
                let h = v(d[0], d[1], 0.0);
                if h.norm() <= r {
                    c + h
                } else {
                    c + h * (r / h.norm())
                }
            };
            assert_relative_eq!(e.project(&p), expected, epsilon = 1e-9);
        }
    }

    #[test]
    fn extreme_points_stay_finite() {
        let e = paper_like();
        for p in [
            v(1e300, -1e300, 1e300),
            v(0.0, 0.0, 1e300),
            v(1e300, 0.0, -1e300),
            v(1e-300, 1e-300, 1e300),
            v(2.0, -3.0, 180.0 + 63.0 * (1.0 + 1e-8)),
        ] {
            let q = e.project(&p);
            assert!(q.iter().all(|x| x.is_finite()), "{p:?} → {q:?}");
            assert!(e.contains(&q), "{p:?} → {q:?}");
        }
        // Far along a diagonal the answer tends to the point with normal ∥ the diagonal.
        let q = e.project(&v(1e300, 0.0, 1e300));
        let u = e.normalized(&q);
        assert!(u[0] > 0.0 && u[2] > 0.0 && u[1].abs() < 1e-12);
    }

    #[test]
    fn very_flat_and_very_elongated_shapes() {
        for s in [
            v(100.0, 100.0, 1e-3),
            v(1e-3, 100.0, 100.0),
            v(1e4, 1.0, 1.0),
        ] {
            let e = HalfEllipsoid::new(Vector3::zeros(), s).unwrap();
            for p in outside_points(&e, 200, 51) {
                let q = e.project(&p);
                assert!(e.contains(&q), "{s:?}: {p:?} → {q:?}");
                assert_eq!(bits(&e.project(&q)), bits(&q));
            }
        }
    }

    #[test]
    fn root_finder_converges_in_few_iterations_at_any_distance() {
        let mut worst = 0;
        let mut rng = ChaCha8Rng::seed_from_u64(61);
        for s in [[97.0, 100.0, 63.0], [1.0, 100.0, 1e4], [50.0, 50.0, 50.0]] {
            for _ in 0..2000 {
                let scale = 10f64.powf(rng.random::<f64>() * 300.0 - 2.0);
                let y: [f64; 3] = std::array::from_fn(|i| {
                    let u: f64 = rng.random();
                    // some coordinates exactly on an axis
                    if u < 0.1 {
                        0.0
                    } else {
                        s[i] * (1.0 + scale * u)
                    }
                });
                if (0..3).map(|i| (y[i] / s[i]).powi(2)).sum::<f64>() <= 1.0 {
                    continue;
                }
                let (r, iterations) = closest_on_surface(s, y);
                assert!(
                    r.iter().all(|v| v.is_finite() && *v >= 0.0),
                    "{s:?} {y:?}: {r:?}"
                );
                assert_relative_eq!(r.iter().map(|v| v * v).sum::<f64>(), 1.0, epsilon = 1e-12);
                // Optimality (KKT): y − x is along the outward normal (x_i / s_i²) at x.
                let yv = Vector3::from(y);
                let x = Vector3::from_fn(|i, _| s[i] * r[i]);
                let n = Vector3::from_fn(|i, _| x[i] / (s[i] * s[i]));
                let w = yv - x;
                assert!(w.dot(&n) >= 0.0, "{s:?} {y:?}: inward residual");
                assert!(
                    w.cross(&n).norm() <= 1e-9 * w.norm() * n.norm(),
                    "{s:?} {y:?}: residual not normal, x = {x:?}"
                );
                worst = worst.max(iterations);
            }
        }
        eprintln!("most root-finder iterations: {worst}");
        assert!(worst < 60, "{worst} iterations");
    }

    fn shape_strategy() -> impl Strategy<Value = HalfEllipsoid> {
        (
            -50.0..50.0_f64,
            -50.0..50.0_f64,
            100.0..250.0_f64,
            5.0..200.0_f64,
            5.0..200.0_f64,
            5.0..200.0_f64,
        )
            .prop_map(|(x, y, z, a, b, cz)| HalfEllipsoid::new(v(x, y, z), v(a, b, cz)).unwrap())
    }

    /// A point of the solid in normalised coordinates, by rejection from the enclosing box.
    fn inside_unit_strategy() -> impl Strategy<Value = Vector3<f64>> {
        (-1.0..=1.0_f64, -1.0..=1.0_f64, 0.0..=1.0_f64)
            .prop_map(|(x, y, z)| v(x, y, z))
            .prop_filter("outside the unit half-ball", |u| u.norm_squared() <= 1.0)
    }

    proptest! {
        #[test]
        fn projection_properties(
            e in shape_strategy(),
            box_u in (-2.5..2.5_f64, -2.5..2.5_f64, -2.5..2.5_f64),
            q_u in inside_unit_strategy(),
        ) {
            let c = Vector3::from(e.center);
            let s = Vector3::from(e.semi_axes);
            let p = c + s.component_mul(&v(box_u.0, box_u.1, box_u.2));
            let q = c + s.component_mul(&q_u);
            let pp = e.project(&p);
            prop_assert!(pp.iter().all(|x| !x.is_nan()));
            prop_assert!(e.contains(&pp));
            prop_assert_eq!(bits(&e.project(&pp)), bits(&pp));
            let scale = s.amax();
            prop_assert!((pp - p).norm() <= (q - p).norm() + 1e-9 * scale,
                "|proj − p| = {} > |q − p| = {}", (pp - p).norm(), (q - p).norm());
            // and the sharper form: (p − proj)·(q − proj) ≤ 0 for every feasible q
            let lhs = (p - pp).dot(&(q - pp));
            prop_assert!(lhs <= 1e-9 * scale * (p - pp).norm(), "variational inequality: {}", lhs);
        }
    }
}
