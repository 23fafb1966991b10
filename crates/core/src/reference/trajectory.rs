//! Reference trajectories: the staircase, helix and lemniscate of Section IV-A (Table II,
//! Fig. 7-8) and the 0.1 Hz circle of Section IV-B of Kumar & Barth, plus user paths read
//! from CSV. Each is a pure function of time `t` (s) to a tip reference `p_ref(t)` (mm,
//! actuator frame {X_A, Y_A, Z_A}); nothing here reads a clock or a file.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `p_rest` | the rest pose, where the loop starts (zero pressure) | mm |
//! | `(x₀, y₀, z₀)`, `(a, b, c_z)` | centre and semi-axes of the workspace [`HalfEllipsoid`] | mm |
//! | `ρ(x, y)` | normalised horizontal radius `√(((x−x₀)/a)² + ((y−y₀)/b)²)` | 1 |
//! | `z_f` | floor of the reachable band, `p_rest,z + FLOOR_MARGIN` | mm |
//! | `z_c(x, y)` | ceiling of the band, `z₀ + c_z √(1 − ρ²) − CEILING_MARGIN` | mm |
//! | `v` | path speed (the requested `speed_mm_s`) | mm/s |
//! | `ℓ(t)` | arc length travelled along a shape | mm |
//! | `φ` | curve parameter of a helix, circle or lemniscate | rad |
//! | `σ(u)` | quintic smoothstep `10u³ − 15u⁴ + 6u⁵` (C², zero slope and curvature at 0, 1) | 1 |
//!
//! # Where a reference may go: the reachable band
//!
//! The workspace half-ellipsoid is the *outer* envelope of the reachable tip positions, not
//! the reachable set itself. The equilibria fill only a shell of the dome: between the rest
//! surface (the poses with some chamber at zero pressure, through `p_rest`) and the
//! full-extension dome. Near the axis that is z ∈ [≈202, ≈243] mm on the simulated unit;
//! (0, 0, 180) is inside the half-ellipsoid but unreachable. On the simulator (static
//! equilibria of `reference/sim_proto.py` on a 13³ pressure grid and on the faces of the
//! pressure cube) the lower surface rises at most ≈1 mm above `p_rest,z` (at a radius of
//! ≈17 mm, where one chamber's extension outweighs the bending drop), comes back to
//! `p_rest,z` at ≈34 mm and then falls (≈194 mm at 60 mm); the upper surface lies within a
//! few mm of the fitted dome for ρ ≤ 0.6 (above it near the axis: 246 against 237 mm).
//!
//! The conservative rule, [`ReachableBand`], uses only the fitted half-ellipsoid and the rest
//! pose, so it carries over to a real rig:
//!
//! - **floor** `z ≥ z_f = p_rest,z + FLOOR_MARGIN` (4 mm): flat, crediting none of the
//!   bending drop of the rest surface, and clear of its ≈1 mm rise;
//! - **ceiling** `z ≤ z_c(x, y) = z₀ + c_z √(1 − ρ²) − CEILING_MARGIN` (6 mm below the fitted
//!   dome: the dome is a least-squares fit, 3 s equilibria creep a few mm short of the
//!   long-term ones, and the feedforward needs headroom below full pressure);
//! - **radius** `ρ ≤ RADIAL_FRACTION` (0.6, ≈61 mm on the simulated unit): beyond it the
//!   ceiling falls fast towards the floor.
//!
//! On the simulated unit (centre ≈ (0.1, 1.1, 173.4), semi-axes ≈ (102, 102, 64) mm, rest
//! (0, 0, 202) mm) this is z ∈ [206, 231.4] mm on the axis, [206, 226.1] at 40.8 mm (the
//! helix radius) and [206, 218.6] at ρ = 0.6 (61.2 mm). Every shape is sized to lie
//! `FIT_MARGIN` (2 mm) inside the band.
//!
//! # The shapes and their sizes
//!
//! The horizontal size of each shape is a fixed fraction of `min(a, b)`; its axial
//! amplitude is the largest, up to `AXIAL_CAP_FRACTION · c_z`, that keeps every point of the
//! shape `FIT_MARGIN` inside the band, and its mid height is centred in what is then left
//! (a two-variable linear feasibility problem, solved by bisection on the amplitude over
//! 4096 points of the shape). All shapes are centred on the workspace axis `(x₀, y₀)`.
//!
//! | shape | geometry | simulated unit |
//! |---|---|---|
//! | [staircase](Trajectory::staircase) | moves of Δ along X_A, then Y_A, then Z_A to the levels `+1, +2, +1, 0, −1, −2, −1, 0` (8 steps per axis, each held `step_hold` = 2 s); `2Δ = 0.3 min(a, b)`, Δ_z the largest ≤ Δ that fits on the axis | Δ = 15.3 mm (±30.6 mm), Δ_z = 5.35 mm (±10.7 mm) about z = 218.7 mm |
//! | [helix](Trajectory::helix) | radius `R = 0.4 min(a, b)`, `z = z_m − A_z cos(φ / 6)`: 3 turns up, the next 3 down | R = 40.8 mm, z 208.0 to 224.1 mm |
//! | [lemniscate](Trajectory::lemniscate) | Gerono figure eight `x = A sin φ`, `y = (A/2) sin 2φ`, `z = z_m + A_z cos 2φ` (high at the crossing, low at the lobe tips, like the dome), `A = 0.5 min(a, b)` | A = 51 mm (x ±51, y ±25.5), z 208.0 to 229.4 mm |
//! | [circle](Trajectory::circle) | radius `R = 0.4 min(a, b)` in the X_A-Y_A plane at the mid height of the band | R = 40.8 mm at z = 216.0 mm; 25.6 mm/s at 0.1 Hz |
//!
//! # Timing
//!
//! Every generated trajectory is `hold` (1 s at `p_rest`, so the loop starts quietly), then
//! the *settle*: a quintic `σ` blend straight up from `p_rest` to the shape's start height,
//! and a second one across to the shape's start. Each leg lasts `max(settle_min,
//! 1.875 d / v_b)` (1 s minimum), so that its peak speed `1.875 d / T` is at most
//! `v_b = min(v, settle_speed)` (20 mm/s). The vertical first leg keeps the blend inside the
//! reachable set: the axis above the rest pose is reachable, whereas a straight line from
//! `p_rest` to an off-axis start would graze the rest surface. Position, velocity and
//! acceleration are continuous at every junction (each leg starts and ends at rest).
//!
//! The shape itself starts at [`tracking_start`](Trajectory::tracking_start). Along a
//! helix, lemniscate or circle the arc length follows `ℓ̇ = v σ(t / ramp)` for the first
//! `ramp` seconds (1 s), then `ℓ̇ = v` exactly, and mirrors the ramp down to rest at the end;
//! the curve is reparametrised by arc length (a 4096-interval table per pass, Gauss-Legendre
//! lengths, cubic Hermite inverse), so the speed along the path is `v` to about 1e-9 between
//! the ramps. A staircase move of length d cruises at `v` with ramps of `0.2 d / v`. Shapes
//! repeat whole passes (helix: 3 turns, lemniscate: one figure eight, circle: one turn,
//! staircase: the whole pattern) until the shape lasts at least `min_tracking` (20 s; at
//! least 6 turns for the circle), so the 100 mm/s runs are long enough to measure.
//!
//! | shape | one pass | 6.5 mm/s | 10 mm/s | 100 mm/s |
//! |---|---|---|---|---|
//! | staircase | 24 moves, 288 mm, 25 holds of 2 s | 103.1 s (2.8 mm/s on average, holds included) | 84.5 s | 53.5 s |
//! | helix | 3 turns, 769 mm | 1 pass, 119.3 s | 1 pass, 77.9 s | 3 passes, 24.1 s |
//! | lemniscate | 327 mm | 1 pass, 51.4 s | 1 pass, 33.7 s | 6 passes, 20.6 s |
//! | circle, 0.1 Hz = 25.6 mm/s | 1 turn, 256 mm | | | 6 turns, 61.0 s |
//!
//! These are shape durations on the simulated unit, from `tracking_start` to the end; the
//! hold and settle before them take 3.6 s (staircase at 100 mm/s) to 14.5 s (helix at
//! 6.5 mm/s, whose 40.8 mm crossing to the start runs at 6.5 mm/s at most). The tightest
//! bend is the lemniscate's, a 14.6 mm radius of curvature near φ = 53° and 127° (0.68 m/s²
//! centripetal at 100 mm/s); the helix's is 40.8 mm.
//!
//! # User paths
//!
//! [`Trajectory::from_path_csv`] reads the `t,x,y,z` path files of docs/conventions.md (s, mm) and
//! interpolates linearly between samples, holding the first point before the first sample
//! and the last after the last. A path is taken literally: it is not blended from the rest
//! pose and not checked against the workspace (the controller projects references onto the
//! workspace).

use crate::chambers::Outputs;
use nalgebra::Vector3;

use crate::identify::csv::{self, CsvError};
use crate::identify::dataset::{MAX_ABS_POSITION_MM, MAX_ABS_TIME_S};
use crate::reference::workspace::HalfEllipsoid;

/// Floor of the reachable band above the rest pose's height, mm.
pub const FLOOR_MARGIN: f64 = 4.0;

/// Ceiling of the reachable band below the workspace dome, mm.
pub const CEILING_MARGIN: f64 = 6.0;

/// Largest normalised horizontal radius `ρ` of the reachable band (fraction of the rim).
pub const RADIAL_FRACTION: f64 = 0.6;

/// Distance every generated shape keeps from the floor and the ceiling of the band, mm.
pub const FIT_MARGIN: f64 = 2.0;

/// Smallest band height on the workspace axis, ceiling minus floor, that shapes are built
/// in, mm.
pub const MIN_BAND_HEIGHT: f64 = 10.0;

/// Radius of the helix and of the circle, as a fraction of the smaller horizontal semi-axis.
pub const HELIX_RADIUS_FRACTION: f64 = 0.4;

/// Turns of one helix pass (up, then the next pass down).
pub const HELIX_TURNS: f64 = 3.0;

/// Half length `A` of the lemniscate along X_A, as a fraction of the smaller horizontal
/// semi-axis.
pub const LEMNISCATE_FRACTION: f64 = 0.5;

/// The staircase's outermost horizontal level `2Δ`, as a fraction of the smaller horizontal
/// semi-axis.
pub const STAIRCASE_FRACTION: f64 = 0.3;

/// Cap of the axial amplitude of the helix and lemniscate (and of the staircase's `2Δ_z`),
/// as a fraction of the dome height `c_z`.
pub const AXIAL_CAP_FRACTION: f64 = 0.2;

/// Levels of the staircase along each axis, in steps Δ from its centre, in visiting order.
pub const STAIRCASE_LEVELS: [f64; 8] = [1.0, 2.0, 1.0, 0.0, -1.0, -2.0, -1.0, 0.0];

/// Ramp time of a staircase move, as a fraction of its nominal time `d / v`.
pub const STEP_RAMP_FRACTION: f64 = 0.2;

/// Fewest turns of a circle run (60 s at 0.1 Hz).
pub const CIRCLE_MIN_TURNS: usize = 6;

/// Intervals of the arc-length table of one pass of a curve.
const TABLE_INTERVALS: usize = 4096;

/// Bisection steps of the axial amplitude fit.
const FIT_ITERATIONS: usize = 100;

/// Smallest staircase step, mm; a workspace that leaves less is refused.
const MIN_STEP: f64 = 1.0;

/// Peak of `σ'(u) = 30u²(1 − u)²`, at u = ½: a quintic blend of length d over T peaks at
/// `1.875 d / T`.
const SMOOTHSTEP_PEAK: f64 = 1.875;

/// What a trajectory is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Independent moves along X_A, Y_A, Z_A with holds (Section IV-A).
    Staircase,
    /// Circle in X_A-Y_A with axial motion (Section IV-A).
    Helix,
    /// Figure eight exciting x, y and z (Section IV-A).
    Lemniscate,
    /// Circle in the X_A-Y_A plane (Section IV-B, 0.1 Hz).
    Circle,
    /// A user path read from CSV.
    Path,
}

impl Kind {
    /// The name used on the command line: `staircase`, `helix`, `lemniscate`, `circle`,
    /// `path`.
    pub fn name(&self) -> &'static str {
        match self {
            Kind::Staircase => "staircase",
            Kind::Helix => "helix",
            Kind::Lemniscate => "lemniscate",
            Kind::Circle => "circle",
            Kind::Path => "path",
        }
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The three columns of a path file besides `t`, and `t`, in the order of the header.
pub const PATH_COLUMNS: [&str; 4] = ["t", "x", "y", "z"];

/// Smallest time between two rows of a path file, s (1 µs: the controller samples every
/// 20 ms, and closer rows could make the speed between them overflow).
pub const MIN_PATH_SPACING_S: f64 = 1e-6;

/// The header of a path file.
pub const PATH_HEADER: &str = "t,x,y,z";

/// What is wrong with a trajectory request or a path file. Path-file variants name the
/// file, and the line and column where there is one (line 1 is the header).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The path speed is not finite and positive.
    #[error("path speed must be finite and > 0 mm/s, got {value}")]
    BadSpeed {
        /// The speed given, mm/s.
        value: f64,
    },
    /// The circle frequency is not finite and positive.
    #[error("circle frequency must be finite and > 0 Hz, got {value}")]
    BadFrequency {
        /// The frequency given, Hz.
        value: f64,
    },
    /// A field of [`TrajectoryConfig`] is out of range.
    #[error("trajectory config: {field} = {value} ({requirement})")]
    BadConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        requirement: &'static str,
    },
    /// The rest pose cannot start a trajectory in this workspace.
    #[error("rest pose ({}, {}, {}) mm is {reason}", rest[0], rest[1], rest[2])]
    BadRest {
        /// The rest pose, mm.
        rest: [f64; 3],
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The workspace leaves too little height above the rest pose.
    #[error(
        "no reachable band: floor {floor:.1} mm (rest + {FLOOR_MARGIN} mm) and ceiling {ceiling:.1} mm (dome − {CEILING_MARGIN} mm) on the workspace axis are less than {MIN_BAND_HEIGHT} mm apart"
    )]
    NoReachableBand {
        /// Floor of the band, mm.
        floor: f64,
        /// Ceiling of the band on the workspace axis, mm.
        ceiling: f64,
    },
    /// The shape does not fit in the band.
    #[error("the {kind} does not fit in the reachable band: {reason}")]
    DoesNotFit {
        /// The shape.
        kind: Kind,
        /// Why.
        reason: &'static str,
    },
    /// [`Trajectory::generate`] was asked for [`Kind::Path`].
    #[error("path trajectories are read from a file (Trajectory::from_path_csv), not generated")]
    NotGenerated,
    /// The file's shape or a number is wrong (header, field count, non-numeric or
    /// non-finite value).
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// An empty field.
    #[error("{file} line {line}, column {column}: empty field")]
    MissingValue {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// Column name.
        column: &'static str,
    },
    /// A negative time (the loop starts at t = 0).
    #[error("{file} line {line}, column t: t = {t} s is negative (paths start at t ≥ 0)")]
    NegativeTime {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// The time, s.
        t: f64,
    },
    /// Time does not strictly increase.
    #[error(
        "{file} line {line}, column t: t = {t} s does not increase (previous row {previous} s)"
    )]
    TimeNotIncreasing {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// This row's time, s.
        t: f64,
        /// The previous row's time, s.
        previous: f64,
    },
    /// Two path rows closer in time than [`MIN_PATH_SPACING_S`]: the speed between them
    /// could overflow (a positive but subnormal spacing makes it infinite, and the position
    /// NaN).
    #[error(
        "{file} line {line}, column t: t = {t:e} s is only {spacing:e} s after the previous row (rows must be at least {min:e} s apart)"
    )]
    RowsTooClose {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// This row's time, s.
        t: f64,
        /// Its distance from the previous row, s.
        spacing: f64,
        /// [`MIN_PATH_SPACING_S`].
        min: f64,
    },
    /// A header and no data.
    #[error("{file}: no data rows after the header")]
    NoRows {
        /// File name.
        file: String,
    },
}

/// Timing of the generated trajectories. [`Default`] gives the values of the module doc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryConfig {
    /// Hold at the rest pose before anything moves, s (≥ 0).
    pub hold: f64,
    /// Peak speed of the settle blends, mm/s (> 0); never above the path speed either.
    pub settle_speed: f64,
    /// Shortest settle leg, s (> 0).
    pub settle_min: f64,
    /// Speed ramp at the start and the end of a helix, lemniscate or circle, s (≥ 0).
    pub ramp: f64,
    /// Hold after each staircase move (and before the first), s (≥ 0).
    pub step_hold: f64,
    /// Shapes repeat whole passes until they last at least this long, s (≥ 0).
    pub min_tracking: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            hold: 1.0,
            settle_speed: 20.0,
            settle_min: 1.0,
            ramp: 1.0,
            step_hold: 2.0,
            min_tracking: 20.0,
        }
    }
}

impl TrajectoryConfig {
    /// Checks every field; [`TrajectoryError::BadConfig`] names the first one out of range.
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        let non_negative = "must be finite and ≥ 0";
        let positive = "must be finite and > 0";
        let checks = [
            ("hold", self.hold, false),
            ("settle_speed", self.settle_speed, true),
            ("settle_min", self.settle_min, true),
            ("ramp", self.ramp, false),
            ("step_hold", self.step_hold, false),
            ("min_tracking", self.min_tracking, false),
        ];
        for (field, value, strict) in checks {
            let ok = value.is_finite() && if strict { value > 0.0 } else { value >= 0.0 };
            if !ok {
                return Err(TrajectoryError::BadConfig {
                    field,
                    value,
                    requirement: if strict { positive } else { non_negative },
                });
            }
        }
        Ok(())
    }
}

/// The conservative reachable band of the module doc: `ρ ≤ RADIAL_FRACTION`,
/// `z_f ≤ z ≤ z_c(x, y)`, from a workspace half-ellipsoid and a rest pose.
///
/// ```
/// use nalgebra::Vector3;
/// use softctl_core::reference::trajectory::ReachableBand;
/// use softctl_core::reference::workspace::HalfEllipsoid;
/// let ws = HalfEllipsoid::new(Vector3::new(0.0, 0.0, 173.0), Vector3::new(102.0, 102.0, 64.0)).unwrap();
/// let band = ReachableBand::new(&ws, Vector3::new(0.0, 0.0, 202.0)).unwrap();
/// assert!(band.contains(&Vector3::new(0.0, 0.0, 220.0)));
/// assert!(!band.contains(&Vector3::new(0.0, 0.0, 180.0))); // in the half-ellipsoid, not reachable
/// assert!((band.floor() - 206.0).abs() < 1e-12);
/// assert!((band.ceiling(0.0, 0.0) - 231.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachableBand {
    workspace: HalfEllipsoid,
    rest: Vector3<f64>,
    floor: f64,
}

impl ReachableBand {
    /// The band of `workspace` above `rest` (mm). Refused ([`TrajectoryError::BadRest`]) if
    /// the rest pose is not finite, outside the half-ellipsoid or farther from its axis than
    /// `RADIAL_FRACTION`, and ([`TrajectoryError::NoReachableBand`]) if the band is less
    /// than `MIN_BAND_HEIGHT` high on the workspace axis.
    pub fn new(workspace: &HalfEllipsoid, rest: Vector3<f64>) -> Result<Self, TrajectoryError> {
        let bad = |reason| TrajectoryError::BadRest {
            rest: rest.into(),
            reason,
        };
        if !rest.iter().all(|v| v.is_finite()) {
            return Err(bad("not finite"));
        }
        // across a flat workspace the equilibria's spread is their averaged noise, and a
        // measured rest pose is noisier: only its other coordinates must be inside
        let mut probe = rest;
        if let Some(thin) = flat_axis(workspace) {
            probe[thin] = workspace.center[thin];
        }
        if !workspace.contains(&probe) {
            return Err(bad("outside the workspace half-ellipsoid"));
        }
        let band = Self {
            workspace: *workspace,
            rest,
            floor: rest[2] + FLOOR_MARGIN,
        };
        if band.radial(rest[0], rest[1]) > RADIAL_FRACTION {
            return Err(bad(
                "farther from the workspace axis than the reachable band",
            ));
        }
        let (x0, y0) = band.axis();
        let ceiling = band.ceiling(x0, y0);
        // the ceiling is finite: the workspace and the rest pose are
        if ceiling - band.floor < MIN_BAND_HEIGHT {
            return Err(TrajectoryError::NoReachableBand {
                floor: band.floor,
                ceiling,
            });
        }
        Ok(band)
    }

    /// The workspace the band lies in.
    pub fn workspace(&self) -> &HalfEllipsoid {
        &self.workspace
    }

    /// The rest pose the band sits on, mm.
    pub fn rest(&self) -> Vector3<f64> {
        self.rest
    }

    /// The workspace axis `(x₀, y₀)`, mm, on which every shape is centred.
    pub fn axis(&self) -> (f64, f64) {
        (self.workspace.center[0], self.workspace.center[1])
    }

    /// Normalised horizontal radius `ρ(x, y)` about the workspace axis (x, y in mm). A flat
    /// workspace's thin direction ([`flat_axis`]) does not count: the shapes are sized by
    /// the other, and their part along the thin one is projected away.
    pub fn radial(&self, x: f64, y: f64) -> f64 {
        let c = self.workspace.center;
        let s = self.workspace.semi_axes;
        match flat_axis(&self.workspace) {
            Some(0) => ((y - c[1]) / s[1]).abs(),
            Some(_) => ((x - c[0]) / s[0]).abs(),
            None => ((x - c[0]) / s[0]).hypot((y - c[1]) / s[1]),
        }
    }

    /// The floor `z_f = p_rest,z + FLOOR_MARGIN`, mm.
    pub fn floor(&self) -> f64 {
        self.floor
    }

    /// The ceiling `z_c(x, y) = z₀ + c_z √(1 − ρ²) − CEILING_MARGIN` at (x, y) (mm); at the
    /// rim and beyond `z₀ − CEILING_MARGIN`.
    pub fn ceiling(&self, x: f64, y: f64) -> f64 {
        let rho = self.radial(x, y);
        let c = self.workspace.center;
        let s = self.workspace.semi_axes;
        c[2] + s[2] * (1.0 - rho * rho).max(0.0).sqrt() - CEILING_MARGIN
    }

    /// Whether `p` (mm) is in the band: `ρ ≤ RADIAL_FRACTION` and `z_f ≤ z ≤ z_c(x, y)`,
    /// each to 1e-9 mm.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        let tol = 1e-9;
        let rho_max = RADIAL_FRACTION + tol / self.min_semi_axis();
        self.radial(p[0], p[1]) <= rho_max
            && p[2] >= self.floor - tol
            && p[2] <= self.ceiling(p[0], p[1]) + tol
    }

    /// The smaller horizontal semi-axis `min(a, b)`, mm (of a flat workspace, the other).
    fn min_semi_axis(&self) -> f64 {
        shape_semi_axis(&self.workspace)
    }
}

/// A horizontal semi-axis below this fraction of the other makes the workspace *flat*: an
/// actuator that bends in one plane only (two chambers), whose reachable tips are a
/// surface. Its shapes are sized by the other axis, and the reference's part along the
/// thin one is projected onto the workspace like any unreachable reference.
pub const FLAT_FRACTION: f64 = 0.1;

/// The thin horizontal axis of a flat workspace (0 for x, 1 for y), if it is flat
/// ([`FLAT_FRACTION`]).
pub fn flat_axis(ws: &HalfEllipsoid) -> Option<usize> {
    let (a, b) = (ws.semi_axes[0], ws.semi_axes[1]);
    if a < FLAT_FRACTION * b {
        Some(0)
    } else if b < FLAT_FRACTION * a {
        Some(1)
    } else {
        None
    }
}

/// The horizontal semi-axis the shapes are sized by: `min(a, b)`, or of a flat workspace
/// the wide one.
fn shape_semi_axis(ws: &HalfEllipsoid) -> f64 {
    let (a, b) = (ws.semi_axes[0], ws.semi_axes[1]);
    if flat_axis(ws).is_some() {
        a.max(b)
    } else {
        a.min(b)
    }
}

/// Quintic smoothstep `σ(u) = 10u³ − 15u⁴ + 6u⁵` on [0, 1], clamped outside.
fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
}

/// `σ'(u) = 30u²(1 − u)²`, zero outside [0, 1].
fn smoothstep_rate(u: f64) -> f64 {
    if !(0.0..=1.0).contains(&u) {
        return 0.0;
    }
    30.0 * u * u * (1.0 - u) * (1.0 - u)
}

/// `Σ(u) = ∫₀ᵘ σ = 2.5u⁴ − 3u⁵ + u⁶` on [0, 1], clamped outside; `Σ(1) = ½`.
fn smoothstep_integral(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * u * (2.5 + u * (-3.0 + u))
}

/// Arc length against time along one move: ramp up over `ramp` (`ℓ̇ = v σ(t / ramp)`),
/// cruise at `v`, ramp down; `duration = length / v + ramp`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Profile {
    length: f64,
    speed: f64,
    ramp: f64,
    duration: f64,
}

impl Profile {
    /// A profile over `length` (mm, > 0) at cruise `speed` (mm/s, > 0); the ramp is cut to
    /// `length / speed` (no cruise left) if it is longer.
    fn new(length: f64, speed: f64, ramp: f64) -> Self {
        let ramp = ramp.min(length / speed);
        Self {
            length,
            speed,
            ramp,
            duration: length / speed + ramp,
        }
    }

    /// `(ℓ, ℓ̇)` at time `tau` into the move (clamped to the move), mm and mm/s.
    fn eval(&self, tau: f64) -> (f64, f64) {
        let tau = tau.clamp(0.0, self.duration);
        let (v, r) = (self.speed, self.ramp);
        if r <= 0.0 {
            return (v * tau, v);
        }
        if tau < r {
            (
                v * r * smoothstep_integral(tau / r),
                v * smoothstep(tau / r),
            )
        } else if tau > self.duration - r {
            let w = self.duration - tau;
            (
                self.length - v * r * smoothstep_integral(w / r),
                v * smoothstep(w / r),
            )
        } else {
            (v * (0.5 * r + (tau - r)), v)
        }
    }
}

/// A closed-form curve `c(φ)` with its derivative; one pass is `φ ∈ [0, pass)`, and the
/// speed `|c'(φ)|` is periodic with period `pass`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Curve {
    /// `(x₀ + R cos φ, y₀ + R sin φ, z_m − A_z cos(φ / 2N))`, pass = 2πN (N turns). A circle
    /// is the helix with `A_z = 0`, N = 1.
    Helix {
        center: [f64; 2],
        radius: f64,
        z_mid: f64,
        z_amp: f64,
        turns: f64,
    },
    /// `(x₀ + A sin φ, y₀ + (A/2) sin 2φ, z_m + A_z cos 2φ)`, pass = 2π.
    Lemniscate {
        center: [f64; 2],
        half_length: f64,
        z_mid: f64,
        z_amp: f64,
    },
}

impl Curve {
    fn pass(&self) -> f64 {
        match *self {
            Curve::Helix { turns, .. } => std::f64::consts::TAU * turns,
            Curve::Lemniscate { .. } => std::f64::consts::TAU,
        }
    }

    fn point(&self, phi: f64) -> Vector3<f64> {
        match *self {
            Curve::Helix {
                center,
                radius,
                z_mid,
                z_amp,
                turns,
            } => Vector3::new(
                center[0] + radius * phi.cos(),
                center[1] + radius * phi.sin(),
                z_mid - z_amp * (phi / (2.0 * turns)).cos(),
            ),
            Curve::Lemniscate {
                center,
                half_length,
                z_mid,
                z_amp,
            } => Vector3::new(
                center[0] + half_length * phi.sin(),
                center[1] + 0.5 * half_length * (2.0 * phi).sin(),
                z_mid + z_amp * (2.0 * phi).cos(),
            ),
        }
    }

    fn derivative(&self, phi: f64) -> Vector3<f64> {
        match *self {
            Curve::Helix {
                radius,
                z_amp,
                turns,
                ..
            } => Vector3::new(
                -radius * phi.sin(),
                radius * phi.cos(),
                z_amp / (2.0 * turns) * (phi / (2.0 * turns)).sin(),
            ),
            Curve::Lemniscate {
                half_length, z_amp, ..
            } => Vector3::new(
                half_length * phi.cos(),
                half_length * (2.0 * phi).cos(),
                -2.0 * z_amp * (2.0 * phi).sin(),
            ),
        }
    }
}

/// Arc length of one pass of a curve at `TABLE_INTERVALS + 1` equally spaced parameters,
/// and its inverse `φ(ℓ)` by cubic Hermite interpolation with the exact slopes
/// `dφ/dℓ = 1 / |c'(φ)|` at the nodes.
#[derive(Debug, Clone, PartialEq)]
struct ArcTable {
    /// Parameter step between nodes, rad.
    step: f64,
    /// Cumulative arc length at each node, mm; `lengths[0] = 0`.
    lengths: Vec<f64>,
    /// `dφ/dℓ` at each node, rad/mm.
    slopes: Vec<f64>,
}

impl ArcTable {
    fn new(curve: &Curve) -> Self {
        // 5-point Gauss-Legendre on [−1, 1].
        const NODES: [f64; 5] = [
            0.0,
            -0.538_469_310_105_683,
            0.538_469_310_105_683,
            -0.906_179_845_938_664,
            0.906_179_845_938_664,
        ];
        const WEIGHTS: [f64; 5] = [
            0.568_888_888_888_889,
            0.478_628_670_499_366,
            0.478_628_670_499_366,
            0.236_926_885_056_189,
            0.236_926_885_056_189,
        ];
        let step = curve.pass() / TABLE_INTERVALS as f64;
        let mut lengths = Vec::with_capacity(TABLE_INTERVALS + 1);
        let mut slopes = Vec::with_capacity(TABLE_INTERVALS + 1);
        let mut total = 0.0;
        for i in 0..=TABLE_INTERVALS {
            let phi = i as f64 * step;
            lengths.push(total);
            slopes.push(1.0 / curve.derivative(phi).norm());
            let mid = phi + 0.5 * step;
            let piece: f64 = NODES
                .iter()
                .zip(WEIGHTS)
                .map(|(x, w)| w * curve.derivative(mid + 0.5 * step * x).norm())
                .sum();
            total += 0.5 * step * piece;
        }
        Self {
            step,
            lengths,
            slopes,
        }
    }

    /// Arc length of one pass, mm.
    fn pass_length(&self) -> f64 {
        self.lengths[TABLE_INTERVALS]
    }

    /// `(φ, dφ/dℓ)` at arc length `l` ∈ [0, pass_length] into a pass.
    fn invert(&self, l: f64) -> (f64, f64) {
        let i = self
            .lengths
            .partition_point(|&v| v <= l)
            .clamp(1, TABLE_INTERVALS)
            - 1;
        let (l0, l1) = (self.lengths[i], self.lengths[i + 1]);
        let w = l1 - l0;
        let u = ((l - l0) / w).clamp(0.0, 1.0);
        let (p0, p1) = (i as f64 * self.step, (i + 1) as f64 * self.step);
        let (m0, m1) = (w * self.slopes[i], w * self.slopes[i + 1]);
        let (u2, u3) = (u * u, u * u * u);
        let phi = (2.0 * u3 - 3.0 * u2 + 1.0) * p0
            + (u3 - 2.0 * u2 + u) * m0
            + (-2.0 * u3 + 3.0 * u2) * p1
            + (u3 - u2) * m1;
        let dphi_du = (6.0 * u2 - 6.0 * u) * p0
            + (3.0 * u2 - 4.0 * u + 1.0) * m0
            + (-6.0 * u2 + 6.0 * u) * p1
            + (3.0 * u2 - 2.0 * u) * m1;
        (phi, dphi_du / w)
    }
}

/// What happens during one segment of a generated trajectory.
#[derive(Debug, Clone, PartialEq)]
enum Motion {
    /// Stand still at a point.
    Hold(Vector3<f64>),
    /// `from + (to − from) σ(τ / T)`.
    Blend {
        from: Vector3<f64>,
        to: Vector3<f64>,
    },
    /// A straight move along the unit vector `direction` with an arc-length profile.
    Line {
        from: Vector3<f64>,
        direction: Vector3<f64>,
        profile: Profile,
    },
    /// Passes of a curve, arc length by the profile.
    Curve {
        curve: Curve,
        table: ArcTable,
        profile: Profile,
    },
}

/// A timed piece of a generated trajectory.
#[derive(Debug, Clone, PartialEq)]
struct Segment {
    start: f64,
    duration: f64,
    motion: Motion,
}

impl Segment {
    /// Position and velocity at `tau` s into the segment (clamped to it), mm and mm/s.
    fn eval(&self, tau: f64) -> (Vector3<f64>, Vector3<f64>) {
        let tau = tau.clamp(0.0, self.duration);
        match &self.motion {
            Motion::Hold(p) => (*p, Vector3::zeros()),
            Motion::Blend { from, to } => {
                let u = tau / self.duration;
                let d = to - from;
                (
                    from + d * smoothstep(u),
                    d * (smoothstep_rate(u) / self.duration),
                )
            }
            Motion::Line {
                from,
                direction,
                profile,
            } => {
                let (l, dl) = profile.eval(tau);
                (from + direction * l, direction * dl)
            }
            Motion::Curve {
                curve,
                table,
                profile,
            } => {
                let (l, dl) = profile.eval(tau);
                let pass_length = table.pass_length();
                let k = (l / pass_length).floor().max(0.0);
                let rest = (l - k * pass_length).clamp(0.0, pass_length);
                let (phi, dphi_dl) = table.invert(rest);
                let phi = phi + k * curve.pass();
                (curve.point(phi), curve.derivative(phi) * (dphi_dl * dl))
            }
        }
    }

    fn end(&self) -> f64 {
        self.start + self.duration
    }
}

/// How a trajectory computes its reference.
#[derive(Debug, Clone, PartialEq)]
enum Body {
    /// Consecutive segments, the first starting at t = 0.
    Segments(Vec<Segment>),
    /// Path samples `(t, p)`, strictly increasing in t, linearly interpolated.
    Samples(Vec<(f64, Vector3<f64>)>),
}

/// A reference trajectory `p_ref(t)`: a pure function of time, see the module doc.
///
/// ```
/// use nalgebra::Vector3;
/// use softctl_core::reference::trajectory::Trajectory;
/// use softctl_core::reference::workspace::HalfEllipsoid;
/// let ws = HalfEllipsoid::new(Vector3::new(0.1, 1.1, 173.4), Vector3::new(102.0, 102.0, 64.0)).unwrap();
/// let rest = Vector3::new(0.0, 0.0, 202.0);
/// let helix = Trajectory::helix(&ws, rest, 10.0).unwrap();
/// assert_eq!(helix.position(0.0), rest);
/// for (_, p) in helix.sample(0.02) {
///     assert!(ws.contains(&p));
/// }
/// let t = helix.tracking_start() + 10.0; // cruising
/// assert!((helix.velocity(t).norm() - 10.0).abs() < 1e-6);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    kind: Kind,
    speed: Option<f64>,
    tracking_start: f64,
    duration: f64,
    body: Body,
}

impl Trajectory {
    /// The staircase of Section IV-A at path speed `speed_mm_s` (the paper runs it at
    /// 6.5 mm/s): from the centre, 8 moves along X_A, 8 along Y_A, 8 along Z_A, each
    /// cruising at the speed and held for 2 s (module doc for sizes and timing).
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use softctl_core::reference::trajectory::Trajectory;
    /// use softctl_core::reference::workspace::HalfEllipsoid;
    /// let ws = HalfEllipsoid::new(Vector3::new(0.1, 1.1, 173.4), Vector3::new(102.0, 102.0, 64.0)).unwrap();
    /// let s = Trajectory::staircase(&ws, Vector3::new(0.0, 0.0, 202.0), 6.5).unwrap();
    /// assert!(s.duration() > 100.0);
    /// assert!(Trajectory::staircase(&ws, Vector3::new(0.0, 0.0, 202.0), 0.0).is_err());
    /// ```
    pub fn staircase(
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        speed_mm_s: f64,
    ) -> Result<Self, TrajectoryError> {
        Self::generate(
            Kind::Staircase,
            ws,
            rest,
            speed_mm_s,
            &TrajectoryConfig::default(),
        )
    }

    /// The helix of Section IV-A at path speed `speed_mm_s` (the paper: 10 and 100 mm/s):
    /// a circle of radius `0.4 min(a, b)` about the workspace axis, rising over 3 turns and
    /// falling over the next 3, repeated until it lasts 20 s.
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use softctl_core::reference::trajectory::Trajectory;
    /// use softctl_core::reference::workspace::HalfEllipsoid;
    /// let ws = HalfEllipsoid::new(Vector3::new(0.1, 1.1, 173.4), Vector3::new(102.0, 102.0, 64.0)).unwrap();
    /// let h = Trajectory::helix(&ws, Vector3::new(0.0, 0.0, 202.0), 100.0).unwrap();
    /// assert!(h.duration() - h.tracking_start() >= 20.0);
    /// ```
    pub fn helix(
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        speed_mm_s: f64,
    ) -> Result<Self, TrajectoryError> {
        Self::generate(
            Kind::Helix,
            ws,
            rest,
            speed_mm_s,
            &TrajectoryConfig::default(),
        )
    }

    /// The lemniscate of Section IV-A at path speed `speed_mm_s` (the paper: 10 and
    /// 100 mm/s): a Gerono figure eight of half length `0.5 min(a, b)` along X_A whose
    /// height follows the dome, repeated until it lasts 20 s.
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use softctl_core::reference::trajectory::Trajectory;
    /// use softctl_core::reference::workspace::HalfEllipsoid;
    /// let ws = HalfEllipsoid::new(Vector3::new(0.1, 1.1, 173.4), Vector3::new(102.0, 102.0, 64.0)).unwrap();
    /// let l = Trajectory::lemniscate(&ws, Vector3::new(0.0, 0.0, 202.0), 10.0).unwrap();
    /// assert!(l.position(l.duration() + 1.0).iter().all(|v| v.is_finite()));
    /// ```
    pub fn lemniscate(
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        speed_mm_s: f64,
    ) -> Result<Self, TrajectoryError> {
        Self::generate(
            Kind::Lemniscate,
            ws,
            rest,
            speed_mm_s,
            &TrajectoryConfig::default(),
        )
    }

    /// The circle of Section IV-B at `frequency_hz` turns per second (the paper: 0.1 Hz),
    /// radius `0.4 min(a, b)` in the X_A-Y_A plane at the band's mid height, at least 6 turns
    /// (and 20 s). Its path speed is `2π R f`.
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use softctl_core::reference::trajectory::Trajectory;
    /// use softctl_core::reference::workspace::HalfEllipsoid;
    /// let ws = HalfEllipsoid::new(Vector3::new(0.1, 1.1, 173.4), Vector3::new(102.0, 102.0, 64.0)).unwrap();
    /// let c = Trajectory::circle(&ws, Vector3::new(0.0, 0.0, 202.0), 0.1).unwrap();
    /// let v = c.speed().unwrap();
    /// assert!((v - std::f64::consts::TAU * 40.8 * 0.1).abs() < 1e-9);
    /// ```
    pub fn circle(
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        frequency_hz: f64,
    ) -> Result<Self, TrajectoryError> {
        Self::circle_with(ws, rest, frequency_hz, &TrajectoryConfig::default())
    }

    /// [`circle`](Self::circle) with another timing.
    pub fn circle_with(
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        frequency_hz: f64,
        config: &TrajectoryConfig,
    ) -> Result<Self, TrajectoryError> {
        if !(frequency_hz.is_finite() && frequency_hz > 0.0) {
            return Err(TrajectoryError::BadFrequency {
                value: frequency_hz,
            });
        }
        let radius = HELIX_RADIUS_FRACTION * shape_semi_axis(ws);
        let speed = std::f64::consts::TAU * radius * frequency_hz;
        Self::generate(Kind::Circle, ws, rest, speed, config)
    }

    /// [`circle`](Self::circle) for a tip of `outputs` coordinates (a planar tip's circle
    /// lies in z = 0: [`generate_for`](Self::generate_for)).
    pub fn circle_for(
        outputs: Outputs,
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        frequency_hz: f64,
    ) -> Result<Self, TrajectoryError> {
        if outputs == Outputs::SPATIAL {
            return Self::circle(ws, rest, frequency_hz);
        }
        if !(frequency_hz.is_finite() && frequency_hz > 0.0) {
            return Err(TrajectoryError::BadFrequency {
                value: frequency_hz,
            });
        }
        let radius = HELIX_RADIUS_FRACTION * shape_semi_axis(ws);
        let speed = std::f64::consts::TAU * radius * frequency_hz;
        Self::generate_for(
            outputs,
            Kind::Circle,
            ws,
            rest,
            speed,
            &TrajectoryConfig::default(),
        )
    }

    /// [`generate`](Self::generate) for a tip of `outputs` coordinates. A planar tip
    /// (m = 2, docs/conventions.md "Outputs") gets the same shapes in its plane: the same
    /// sizes from the workspace ellipse, the same path speed, and z = 0 throughout (a helix
    /// is then its circle, traversed as often as the helix turns; a lemniscate its figure
    /// eight). The planar workspace ([`crate::reference::workspace::fit_planar_workspace`])
    /// and the rest pose lie in z = 0. A planar tip has no staircase (its levels are
    /// heights): [`TrajectoryError::DoesNotFit`].
    pub fn generate_for(
        outputs: Outputs,
        kind: Kind,
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        speed_mm_s: f64,
        config: &TrajectoryConfig,
    ) -> Result<Self, TrajectoryError> {
        Self::generate_in(
            kind,
            ws,
            rest,
            speed_mm_s,
            config,
            outputs == Outputs::PLANAR,
        )
    }

    /// Any generated shape at path speed `speed_mm_s` (for the circle too: its frequency is
    /// then `v / 2πR`) with the timing `config`. [`Kind::Path`] is
    /// [`TrajectoryError::NotGenerated`].
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use softctl_core::reference::trajectory::{Kind, Trajectory, TrajectoryConfig};
    /// use softctl_core::reference::workspace::HalfEllipsoid;
    /// let ws = HalfEllipsoid::new(Vector3::new(0.1, 1.1, 173.4), Vector3::new(102.0, 102.0, 64.0)).unwrap();
    /// let config = TrajectoryConfig { min_tracking: 60.0, ..TrajectoryConfig::default() };
    /// let h = Trajectory::generate(Kind::Helix, &ws, Vector3::new(0.0, 0.0, 202.0), 100.0, &config).unwrap();
    /// assert!(h.duration() - h.tracking_start() >= 60.0);
    /// ```
    pub fn generate(
        kind: Kind,
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        speed_mm_s: f64,
        config: &TrajectoryConfig,
    ) -> Result<Self, TrajectoryError> {
        Self::generate_in(kind, ws, rest, speed_mm_s, config, false)
    }

    /// [`generate`](Self::generate) in space, or in the plane z = 0 (`planar`).
    fn generate_in(
        kind: Kind,
        ws: &HalfEllipsoid,
        rest: Vector3<f64>,
        speed_mm_s: f64,
        config: &TrajectoryConfig,
        planar: bool,
    ) -> Result<Self, TrajectoryError> {
        if !(speed_mm_s.is_finite() && speed_mm_s > 0.0) {
            return Err(TrajectoryError::BadSpeed { value: speed_mm_s });
        }
        config.validate()?;
        let band = ReachableBand::new(ws, rest)?;
        let v = speed_mm_s;
        let a_min = band.min_semi_axis();
        let c_z = ws.semi_axes[2];
        let (x0, y0) = band.axis();
        // the axial profile: fitted into the band in space; none in the plane (z stays the
        // rest pose's, 0), where only the shape's width must fit
        let fit_axial = |band: &ReachableBand,
                         kind: Kind,
                         planar_part: &dyn Fn(f64) -> (f64, f64),
                         zeta: &dyn Fn(f64) -> f64,
                         cap: f64|
         -> Result<(f64, f64), TrajectoryError> {
            if planar {
                fit_width(band, kind, planar_part)?;
                Ok((rest[2], 0.0))
            } else {
                fit_axial(band, kind, planar_part, zeta, cap)
            }
        };
        let (start, shape) = match kind {
            Kind::Path => return Err(TrajectoryError::NotGenerated),
            Kind::Staircase if planar => {
                return Err(TrajectoryError::DoesNotFit {
                    kind,
                    reason: "a planar tip has no staircase (its levels are heights)",
                });
            }
            Kind::Staircase => staircase_shape(&band, v, config)?,
            Kind::Helix => {
                let radius = HELIX_RADIUS_FRACTION * a_min;
                let turns = HELIX_TURNS;
                // over an up and a down pass, so that every height meets every azimuth
                let (z_mid, z_amp) = fit_axial(
                    &band,
                    kind,
                    &|phi| {
                        let phi = 2.0 * phi * turns;
                        (x0 + radius * phi.cos(), y0 + radius * phi.sin())
                    },
                    &|phi| -phi.cos(),
                    AXIAL_CAP_FRACTION * c_z,
                )?;
                let curve = Curve::Helix {
                    center: [x0, y0],
                    radius,
                    z_mid,
                    z_amp,
                    turns,
                };
                curve_shape(curve, 1, v, config)
            }
            Kind::Circle => {
                let radius = HELIX_RADIUS_FRACTION * a_min;
                let (z_mid, _) = fit_axial(
                    &band,
                    kind,
                    &|phi| (x0 + radius * phi.cos(), y0 + radius * phi.sin()),
                    &|_| 0.0,
                    0.0,
                )?;
                let curve = Curve::Helix {
                    center: [x0, y0],
                    radius,
                    z_mid,
                    z_amp: 0.0,
                    turns: 1.0,
                };
                curve_shape(curve, CIRCLE_MIN_TURNS, v, config)
            }
            Kind::Lemniscate => {
                let a = LEMNISCATE_FRACTION * a_min;
                let (z_mid, z_amp) = fit_axial(
                    &band,
                    kind,
                    &|phi| (x0 + a * phi.sin(), y0 + 0.5 * a * (2.0 * phi).sin()),
                    &|phi| (2.0 * phi).cos(),
                    AXIAL_CAP_FRACTION * c_z,
                )?;
                let curve = Curve::Lemniscate {
                    center: [x0, y0],
                    half_length: a,
                    z_mid,
                    z_amp,
                };
                curve_shape(curve, 1, v, config)
            }
        };
        // Hold at rest, rise on the rest pose's vertical, cross to the start, then the shape.
        let settle_speed = v.min(config.settle_speed);
        let above_rest = Vector3::new(rest[0], rest[1], start[2]);
        let mut segments = Vec::new();
        push_segment(&mut segments, config.hold, Motion::Hold(rest));
        for (from, to) in [(rest, above_rest), (above_rest, start)] {
            let d = (to - from).norm();
            if d > 0.0 {
                let duration = config.settle_min.max(SMOOTHSTEP_PEAK * d / settle_speed);
                push_segment(&mut segments, duration, Motion::Blend { from, to });
            }
        }
        let tracking_start = segments.last().map_or(0.0, Segment::end);
        for (duration, motion) in shape {
            push_segment(&mut segments, duration, motion);
        }
        if segments.is_empty() {
            // everything of zero length: a trajectory that stays at rest
            segments.push(Segment {
                start: 0.0,
                duration: 0.0,
                motion: Motion::Hold(rest),
            });
        }
        let duration = segments.last().map_or(0.0, Segment::end);
        Ok(Self {
            kind,
            speed: Some(v),
            tracking_start,
            duration,
            body: Body::Segments(segments),
        })
    }

    /// A user path from CSV text: header `t,x,y,z` (any order; further columns are allowed
    /// and ignored), one row per sample, t in s (≥ 0, increasing by at least
    /// [`MIN_PATH_SPACING_S`] per row, at most
    /// [`MAX_ABS_TIME_S`]) and x, y, z in mm (at most [`MAX_ABS_POSITION_MM`] in magnitude),
    /// all finite. A leading UTF-8 byte-order mark is skipped. Linear interpolation between samples; the first point before the first
    /// sample, the last after the last. `name` is used in the error messages, which are one
    /// line naming the line and column. Blank lines are skipped.
    ///
    /// ```
    /// use softctl_core::reference::trajectory::Trajectory;
    /// let p = Trajectory::from_path_csv("mem.csv", "t,x,y,z\n0,0,0,210\n2,10,0,210\n").unwrap();
    /// assert!((p.position(1.0)[0] - 5.0).abs() < 1e-12);
    /// let err = Trajectory::from_path_csv("mem.csv", "t,x,y,z\n0,0,0,210\n0,1,0,210\n").unwrap_err();
    /// assert_eq!(err.to_string(), "mem.csv line 3, column t: t = 0 s does not increase (previous row 0 s)");
    /// ```
    pub fn from_path_csv(name: &str, text: &str) -> Result<Self, TrajectoryError> {
        let file = || name.to_owned();
        let mut lines = csv::lines(text);
        let header = csv::header(name, lines.next(), &PATH_COLUMNS, PATH_HEADER)?;
        let mut samples: Vec<(f64, Vector3<f64>)> = Vec::new();
        let mut fields: Vec<&str> = Vec::with_capacity(header.fields);
        for (line, row) in lines {
            csv::split(name, line, row, &header, &mut fields)?;
            let mut values = [0.0; 4];
            for (k, column) in PATH_COLUMNS.iter().enumerate() {
                let v = csv::number(name, line, column, fields[header.index[k]])?.ok_or(
                    TrajectoryError::MissingValue {
                        file: file(),
                        line,
                        column,
                    },
                )?;
                let (bound, unit) = if k == 0 {
                    (MAX_ABS_TIME_S, "s")
                } else {
                    (MAX_ABS_POSITION_MM, "mm")
                };
                values[k] = csv::plausible(name, line, column, v, bound, unit)?;
            }
            let t = values[0];
            if t < 0.0 {
                return Err(TrajectoryError::NegativeTime {
                    file: file(),
                    line,
                    t,
                });
            }
            if let Some(&(previous, _)) = samples.last() {
                if t <= previous {
                    return Err(TrajectoryError::TimeNotIncreasing {
                        file: file(),
                        line,
                        t,
                        previous,
                    });
                }
                if t - previous < MIN_PATH_SPACING_S {
                    return Err(TrajectoryError::RowsTooClose {
                        file: file(),
                        line,
                        t,
                        spacing: t - previous,
                        min: MIN_PATH_SPACING_S,
                    });
                }
            }
            samples.push((t, Vector3::new(values[1], values[2], values[3])));
        }
        let (Some(&(first, _)), Some(&(last, _))) = (samples.first(), samples.last()) else {
            return Err(TrajectoryError::NoRows { file: file() });
        };
        Ok(Self {
            kind: Kind::Path,
            speed: None,
            tracking_start: first,
            duration: last,
            body: Body::Samples(samples),
        })
    }

    /// Position and velocity at time `t` (s), mm and mm/s.
    fn eval(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        match &self.body {
            Body::Segments(segments) => {
                let i = segments
                    .partition_point(|s| s.start <= t)
                    .clamp(1, segments.len())
                    - 1;
                let segment = &segments[i];
                let (p, v) = segment.eval(t - segment.start);
                // before the start and after the end the trajectory stands still
                if t < 0.0 || t > self.duration {
                    (p, Vector3::zeros())
                } else {
                    (p, v)
                }
            }
            Body::Samples(samples) => {
                let i = samples.partition_point(|s| s.0 <= t);
                if i == 0 {
                    return (samples[0].1, Vector3::zeros());
                }
                if i == samples.len() {
                    return (samples[i - 1].1, Vector3::zeros());
                }
                let (t0, p0) = samples[i - 1];
                let (t1, p1) = samples[i];
                let slope = (p1 - p0) / (t1 - t0);
                (p0 + slope * (t - t0), slope)
            }
        }
    }

    /// The reference at time `t` (s), mm: the rest pose (a path: its first point) before
    /// the start, the last point after the end. NaN `t` gives the start.
    pub fn position(&self, t: f64) -> Vector3<f64> {
        self.eval(if t.is_nan() { 0.0 } else { t }).0
    }

    /// The reference velocity at time `t` (s), mm/s: the exact derivative of
    /// [`position`](Self::position) for generated shapes (continuous everywhere; so is the
    /// acceleration, up to jumps of ~1e-7 relative at the nodes of the arc-length table,
    /// whose inverse is C¹), the segment's slope for a path (right-continuous at the
    /// samples), zero before the start and after the end.
    pub fn velocity(&self, t: f64) -> Vector3<f64> {
        self.eval(if t.is_nan() { 0.0 } else { t }).1
    }

    /// End of the trajectory, s, settle included: after it the reference stands still.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// When the shape itself begins, after the rest hold and the settle blends, s; tracking
    /// RMSE is reported from here (a path: its first sample time).
    pub fn tracking_start(&self) -> f64 {
        self.tracking_start
    }

    /// What this trajectory is.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    /// The path speed the shape cruises at, mm/s (`None` for a path).
    pub fn speed(&self) -> Option<f64> {
        self.speed
    }

    /// `(t, position(t))` at `t = k dt` for k = 0, 1, … up to the first sample at or after
    /// [`duration`](Self::duration). Empty if `dt` (s) is not finite and positive.
    pub fn sample(&self, dt: f64) -> Vec<(f64, Vector3<f64>)> {
        if !(dt.is_finite() && dt > 0.0) {
            return Vec::new();
        }
        // a tolerance of 1e-9 dt so that a duration of n·dt gives n + 1 samples
        let n = (self.duration / dt - 1e-9).ceil().max(0.0) as usize;
        (0..=n)
            .map(|k| {
                let t = k as f64 * dt;
                (t, self.position(t))
            })
            .collect()
    }
}

/// Appends a motion lasting `duration` (s) after the last segment; nothing if it lasts 0.
fn push_segment(segments: &mut Vec<Segment>, duration: f64, motion: Motion) {
    if duration > 0.0 {
        let start = segments.last().map_or(0.0, Segment::end);
        segments.push(Segment {
            start,
            duration,
            motion,
        });
    }
}

/// A shape as its start point and its timed motions.
type Shape = (Vector3<f64>, Vec<(f64, Motion)>);

/// A planar shape's width check: every point of `planar(φ)` within `RADIAL_FRACTION` of
/// the band's axis (the test [`fit_axial`] makes first).
fn fit_width(
    band: &ReachableBand,
    kind: Kind,
    planar: &dyn Fn(f64) -> (f64, f64),
) -> Result<(), TrajectoryError> {
    let n = TABLE_INTERVALS;
    for i in 0..n {
        let phi = std::f64::consts::TAU * i as f64 / n as f64;
        let (x, y) = planar(phi);
        if band.radial(x, y) > RADIAL_FRACTION {
            return Err(TrajectoryError::DoesNotFit {
                kind,
                reason: "wider than the band's radius",
            });
        }
    }
    Ok(())
}

/// Mid height and axial amplitude `(z_m, A_z)` for a shape with horizontal track
/// `planar(φ)` and axial profile `z = z_m + A_z ζ(φ)`, `ζ ∈ [−1, 1]`, `φ ∈ [0, 2π]`: the
/// largest `A_z ≤ cap` keeping all of 4096 points `FIT_MARGIN` inside the band, centred in
/// what is then left.
fn fit_axial(
    band: &ReachableBand,
    kind: Kind,
    planar: &dyn Fn(f64) -> (f64, f64),
    zeta: &dyn Fn(f64) -> f64,
    cap: f64,
) -> Result<(f64, f64), TrajectoryError> {
    let n = TABLE_INTERVALS;
    let mut points = Vec::with_capacity(n);
    for i in 0..n {
        let phi = std::f64::consts::TAU * i as f64 / n as f64;
        let (x, y) = planar(phi);
        if band.radial(x, y) > RADIAL_FRACTION {
            return Err(TrajectoryError::DoesNotFit {
                kind,
                reason: "wider than the band's radius",
            });
        }
        points.push((zeta(phi), band.ceiling(x, y) - FIT_MARGIN));
    }
    let floor = band.floor() + FIT_MARGIN;
    // z_m must satisfy lo(A) ≤ z_m ≤ hi(A): floor ≤ z_m + A ζ ≤ ceiling at every point.
    let limits = |amp: f64| {
        points.iter().fold(
            (f64::NEG_INFINITY, f64::INFINITY),
            |(lo, hi), &(zeta, ceiling)| (lo.max(floor - amp * zeta), hi.min(ceiling - amp * zeta)),
        )
    };
    let feasible = |amp: f64| {
        let (lo, hi) = limits(amp);
        lo <= hi
    };
    if !feasible(0.0) {
        return Err(TrajectoryError::DoesNotFit {
            kind,
            reason: "the ceiling along it comes down to the floor",
        });
    }
    // The feasible (z_m, A) form a convex set containing A = 0, so the feasible amplitudes
    // are an interval [0, A*]: bisect for A*.
    let amp = if feasible(cap) {
        cap
    } else {
        let (mut lo, mut hi) = (0.0, cap);
        for _ in 0..FIT_ITERATIONS {
            let mid = 0.5 * (lo + hi);
            if feasible(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    };
    let (lo, hi) = limits(amp);
    Ok((0.5 * (lo + hi), amp))
}

/// A curve run: enough passes (at least `min_passes`) for `min_tracking`, cruising at `v`.
fn curve_shape(curve: Curve, min_passes: usize, v: f64, config: &TrajectoryConfig) -> Shape {
    let table = ArcTable::new(&curve);
    let pass_length = table.pass_length();
    let needed = ((config.min_tracking - config.ramp).max(0.0) * v / pass_length - 1e-9).ceil();
    let passes = (needed.max(1.0) as usize).max(min_passes);
    let profile = Profile::new(passes as f64 * pass_length, v, config.ramp);
    let start = curve.point(0.0);
    let motion = Motion::Curve {
        curve,
        table,
        profile,
    };
    (start, vec![(profile.duration, motion)])
}

/// The staircase: a hold at the centre, then moves to [`STAIRCASE_LEVELS`] along X_A, Y_A
/// and Z_A, each followed by a hold; repeated until it lasts `min_tracking`.
fn staircase_shape(
    band: &ReachableBand,
    v: f64,
    config: &TrajectoryConfig,
) -> Result<Shape, TrajectoryError> {
    let kind = Kind::Staircase;
    let (x0, y0) = band.axis();
    let delta = 0.5 * STAIRCASE_FRACTION * band.min_semi_axis();
    let floor = band.floor() + FIT_MARGIN;
    let top_axis = band.ceiling(x0, y0) - FIT_MARGIN;
    let top_rim = [(2.0, 0.0), (-2.0, 0.0), (0.0, 2.0), (0.0, -2.0)]
        .iter()
        .map(|(i, j)| band.ceiling(x0 + i * delta, y0 + j * delta) - FIT_MARGIN)
        .fold(f64::INFINITY, f64::min);
    let z_mid = (0.5 * (floor + top_axis)).min(top_rim);
    let delta_z = delta
        .min(0.5 * (top_axis - z_mid).min(z_mid - floor))
        .min(0.5 * AXIAL_CAP_FRACTION * band.workspace().semi_axes[2]);
    if z_mid < floor || delta_z < MIN_STEP {
        return Err(TrajectoryError::DoesNotFit {
            kind,
            reason: "less than 1 mm steps fit on the axis",
        });
    }
    let centre = Vector3::new(x0, y0, z_mid);
    let mut pattern = Vec::new();
    let mut duration = 0.0;
    let mut from = centre;
    for (axis, step) in [(0, delta), (1, delta), (2, delta_z)] {
        for level in STAIRCASE_LEVELS {
            let mut to = centre;
            to[axis] += level * step;
            let d = (to - from).norm();
            let profile = Profile::new(d, v, STEP_RAMP_FRACTION * d / v);
            pattern.push((
                profile.duration,
                Motion::Line {
                    from,
                    direction: (to - from) / d,
                    profile,
                },
            ));
            pattern.push((config.step_hold, Motion::Hold(to)));
            duration += profile.duration + config.step_hold;
            from = to;
        }
    }
    let mut shape = vec![(config.step_hold, Motion::Hold(centre))];
    let mut total = config.step_hold;
    loop {
        shape.extend(pattern.iter().cloned());
        total += duration;
        if total >= config.min_tracking {
            break;
        }
    }
    Ok((centre, shape))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const DT: f64 = crate::DT;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    /// The workspace of the default simulated unit.
    fn sim_ws() -> HalfEllipsoid {
        HalfEllipsoid::new(v(0.1, 1.1, 173.4), v(102.0, 102.0, 64.0)).unwrap()
    }

    /// The paper's dimensions (195 × 200 × 63 mm).
    fn paper_ws() -> HalfEllipsoid {
        HalfEllipsoid::new(v(0.0, 0.0, 180.0), v(97.5, 100.0, 63.0)).unwrap()
    }

    fn rest() -> Vector3<f64> {
        v(0.0, 0.0, 202.0)
    }

    #[test]
    fn a_planar_tip_gets_its_shapes_in_the_plane_at_the_path_speed() {
        // a planar workspace as fit_planar_workspace makes it: an ellipse in z = 0
        let ws = HalfEllipsoid::new(v(1.0, -2.0, 0.0), v(110.0, 100.0, 110.0)).unwrap();
        let rest = v(0.5, -1.5, 0.0);
        for (kind, speed) in [
            (Kind::Helix, 10.0),
            (Kind::Lemniscate, 100.0),
            (Kind::Circle, 20.0),
        ] {
            let t = Trajectory::generate_for(
                Outputs::PLANAR,
                kind,
                &ws,
                rest,
                speed,
                &TrajectoryConfig::default(),
            )
            .unwrap();
            let dt = 1e-3;
            let (from, to) = (t.tracking_start() + 1.5, t.duration() - 1.5);
            let mut k = from;
            let (mut lo_x, mut hi_x) = (f64::INFINITY, f64::NEG_INFINITY);
            while k < to {
                let (a, b) = (t.position(k), t.position(k + dt));
                assert!(a.z.abs() < 1e-12, "{kind} z = {} at {k}", a.z);
                // the path speed is the plane's (no z motion to share it with)
                let s = (b - a).norm() / dt;
                assert!((s - speed).abs() < 1e-3 * speed, "{kind}: {s} mm/s at {k}");
                lo_x = lo_x.min(a.x);
                hi_x = hi_x.max(a.x);
                k += 0.05;
            }
            // sized from the ellipse as in space: helix radius 0.4 a_min, lemniscate 0.5 a_min
            let want = match kind {
                Kind::Lemniscate => 2.0 * LEMNISCATE_FRACTION * 100.0,
                _ => 2.0 * HELIX_RADIUS_FRACTION * 100.0,
            };
            assert!(
                (hi_x - lo_x - want).abs() < 0.02 * want,
                "{kind}: x spans {lo_x}..{hi_x}"
            );
            assert!(t.position(0.0).z.abs() < 1e-12);
        }
        let err = Trajectory::generate_for(
            Outputs::PLANAR,
            Kind::Staircase,
            &ws,
            rest,
            10.0,
            &TrajectoryConfig::default(),
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("planar tip has no staircase"),
            "{err}"
        );
        // the spatial dispatch is `generate` itself
        let a = Trajectory::generate_for(
            Outputs::SPATIAL,
            Kind::Helix,
            &sim_ws(),
            super::tests::rest(),
            10.0,
            &TrajectoryConfig::default(),
        )
        .unwrap();
        let b = Trajectory::generate(
            Kind::Helix,
            &sim_ws(),
            super::tests::rest(),
            10.0,
            &TrajectoryConfig::default(),
        )
        .unwrap();
        assert_eq!(a.position(17.3), b.position(17.3));
    }

    #[test]
    fn a_flat_workspace_sizes_its_shapes_by_the_wide_axis() {
        // two chambers bend in the y-z plane only: x is 1 % of y
        let ws = HalfEllipsoid::new(v(0.0, -3.7, 194.0), v(0.87, 84.0, 46.0)).unwrap();
        assert_eq!(flat_axis(&ws), Some(0));
        let band = ReachableBand::new(&ws, v(0.0, 0.0, 202.0)).unwrap();
        // the thin direction does not count in the radius
        assert!((band.radial(30.0, 8.4 - 3.7) - 0.1).abs() < 1e-12);
        let t = Trajectory::generate(
            Kind::Helix,
            &ws,
            v(0.0, 0.0, 202.0),
            10.0,
            &TrajectoryConfig::default(),
        )
        .unwrap();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut k = t.tracking_start();
        while k < t.duration() {
            let p = t.position(k);
            lo = lo.min(p.y);
            hi = hi.max(p.y);
            k += 0.05;
        }
        let want = 2.0 * HELIX_RADIUS_FRACTION * 84.0;
        assert!((hi - lo - want).abs() < 0.02 * want, "y spans {lo}..{hi}");
        // a round workspace is not flat, and keeps min(a, b)
        assert_eq!(flat_axis(&sim_ws()), None);
        let ws = HalfEllipsoid::new(v(0.0, 0.0, 173.0), v(84.0, 8.0, 46.0)).unwrap();
        assert_eq!(flat_axis(&ws), Some(1));
    }

    /// Every shape at the paper's speeds (and between), on both workspaces.
    fn all() -> Vec<(String, HalfEllipsoid, Trajectory)> {
        let mut out = Vec::new();
        for (wname, ws, r) in [
            ("sim", sim_ws(), rest()),
            ("paper", paper_ws(), v(1.5, -2.0, 201.0)),
        ] {
            for speed in [6.5, 10.0, 25.0, 100.0] {
                for kind in [Kind::Staircase, Kind::Helix, Kind::Lemniscate] {
                    let t = Trajectory::generate(kind, &ws, r, speed, &TrajectoryConfig::default())
                        .unwrap();
                    out.push((format!("{wname} {kind} {speed} mm/s"), ws, t));
                }
            }
            for f in [0.05, 0.1, 0.4] {
                let t = Trajectory::circle(&ws, r, f).unwrap();
                out.push((format!("{wname} circle {f} Hz"), ws, t));
            }
        }
        out
    }

    fn segments(t: &Trajectory) -> &[Segment] {
        match &t.body {
            Body::Segments(s) => s,
            Body::Samples(_) => panic!("not generated"),
        }
    }

    /// The cruise windows (constant speed) of a generated trajectory.
    fn cruise_windows(t: &Trajectory) -> Vec<(f64, f64)> {
        segments(t)
            .iter()
            .filter_map(|s| match &s.motion {
                Motion::Line { profile, .. } | Motion::Curve { profile, .. } => {
                    Some((s.start + profile.ramp, s.end() - profile.ramp))
                }
                _ => None,
            })
            .filter(|(a, b)| b > a)
            .collect()
    }

    #[test]
    fn every_sample_is_in_the_workspace_and_the_band() {
        for (name, ws, t) in all() {
            let band = ReachableBand::new(&ws, t.position(0.0)).unwrap();
            let r = band.rest();
            for (time, p) in t.sample(DT) {
                assert!(
                    ws.contains(&p),
                    "{name}: t = {time}: {p:?} outside the workspace"
                );
                // during the settle the reference may be on the rest pose's vertical below
                // the floor: the axis above the rest pose is reachable
                let on_rest_vertical = (p[0] - r[0]).hypot(p[1] - r[1]) < 1e-9
                    && p[2] >= r[2] - 1e-9
                    && p[2] <= band.ceiling(r[0], r[1]);
                let ok = band.contains(&p) || (time < t.tracking_start() && on_rest_vertical);
                assert!(ok, "{name}: t = {time}: {p:?} outside the reachable band");
                if time >= t.tracking_start() {
                    // and FIT_MARGIN inside it
                    assert!(p[2] >= band.floor() + FIT_MARGIN - 1e-6, "{name}: {p:?}");
                    assert!(
                        p[2] <= band.ceiling(p[0], p[1]) - FIT_MARGIN + 1e-6,
                        "{name}: {p:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_sim_band_is_the_documented_one() {
        let band = ReachableBand::new(&sim_ws(), rest()).unwrap();
        assert_relative_eq!(band.floor(), 206.0);
        assert_relative_eq!(band.ceiling(0.1, 1.1), 231.4, epsilon = 1e-9);
        assert!(band.contains(&v(0.0, 0.0, 230.0)));
        assert!(!band.contains(&v(0.0, 0.0, 180.0)));
        assert!(!band.contains(&v(0.0, 0.0, 235.0)));
        assert!(!band.contains(&v(70.0, 0.0, 210.0)));
        assert!(band.contains(&v(60.0, 0.0, 210.0)));
    }

    #[test]
    fn speed_along_the_path_is_the_requested_speed() {
        for (name, _, t) in all() {
            let speed = t.speed().unwrap();
            let mut checked = 0;
            for (a, b) in cruise_windows(&t) {
                let n = ((b - a) / DT).floor() as usize;
                for k in 0..n {
                    let t0 = a + k as f64 * DT;
                    let chord = (t.position(t0 + DT) - t.position(t0)).norm() / DT;
                    assert!(
                        (chord / speed - 1.0).abs() < 0.01,
                        "{name}: {chord} mm/s at t = {t0}"
                    );
                    assert_relative_eq!(t.velocity(t0).norm(), speed, max_relative = 1e-6);
                    checked += 1;
                }
            }
            assert!(checked > 10, "{name}: only {checked} cruise samples");
        }
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        for (name, _, t) in all() {
            let n = 3000;
            for k in 0..=n {
                let time = -1.0 + (t.duration() + 2.0) * k as f64 / n as f64;
                let h = 1e-5;
                let fd = (t.position(time + h) - t.position(time - h)) / (2.0 * h);
                let vel = t.velocity(time);
                let scale = t.speed().unwrap();
                assert!(
                    (fd - vel).norm() <= 1e-4 * scale,
                    "{name}: t = {time}: velocity {vel:?}, finite difference {fd:?}"
                );
            }
        }
    }

    /// Largest curvature `|c' × c''| / |c'|³` of a curve (1/mm), from 20 000 points of a
    /// pass and central differences of `c'`.
    fn max_curvature(curve: &Curve) -> f64 {
        let n = 20_000;
        let h = 1e-6;
        (0..n)
            .map(|i| {
                let phi = curve.pass() * i as f64 / n as f64;
                let d1 = curve.derivative(phi);
                let d2 = (curve.derivative(phi + h) - curve.derivative(phi - h)) / (2.0 * h);
                d1.cross(&d2).norm() / d1.norm().powi(3)
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn lemniscate_curvature_is_documented() {
        let t = Trajectory::lemniscate(&sim_ws(), rest(), 10.0).unwrap();
        let curve = segments(&t)
            .iter()
            .find_map(|s| match &s.motion {
                Motion::Curve { curve, .. } => Some(*curve),
                _ => None,
            })
            .unwrap();
        assert_relative_eq!(1.0 / max_curvature(&curve), 14.6, epsilon = 0.05);
    }

    #[test]
    fn position_is_continuous_and_smooth() {
        for (name, _, t) in all() {
            let speed = t.speed().unwrap();
            let samples = t.sample(DT);
            for w in samples.windows(2) {
                let jump = (w[1].1 - w[0].1).norm();
                assert!(
                    jump <= 1.5 * speed * DT,
                    "{name}: jump of {jump} mm at t = {}",
                    w[0].0
                );
            }
            // the velocity is continuous too: no step in the velocity between samples larger
            // than the ramps allow (peak acceleration ≤ 1.875 v / min ramp)
            let vel: Vec<_> = samples.iter().map(|(time, _)| t.velocity(*time)).collect();
            // peak acceleration of each segment: 5.774 d / T² for a quintic blend (the peak of
            // σ''), 1.875 v / ramp along a profile plus v² κ across it
            let peak_accel = segments(&t)
                .iter()
                .map(|s| match &s.motion {
                    Motion::Hold(_) => 0.0,
                    Motion::Blend { from, to } => {
                        5.774 * (to - from).norm() / (s.duration * s.duration)
                    }
                    Motion::Line { profile, .. } => SMOOTHSTEP_PEAK * speed / profile.ramp,
                    Motion::Curve { curve, profile, .. } => {
                        SMOOTHSTEP_PEAK * speed / profile.ramp
                            + speed * speed * max_curvature(curve)
                    }
                })
                .fold(0.0, f64::max);
            for w in vel.windows(2) {
                let dv = (w[1] - w[0]).norm();
                let bound = peak_accel * DT;
                assert!(dv <= bound * 1.01, "{name}: velocity step {dv} > {bound}");
            }
        }
    }

    #[test]
    fn starts_at_rest_and_ends_standing_still() {
        for (name, _, t) in all() {
            let r = t.position(0.0);
            let expected = if name.starts_with("sim") {
                rest()
            } else {
                v(1.5, -2.0, 201.0)
            };
            assert!((r - expected).norm() < 1e-12, "{name}: {r:?}");
            // before the start and throughout the 1 s hold
            for time in [-5.0, f64::NAN, 0.5, 0.999] {
                assert!(
                    (t.position(time) - expected).norm() < 1e-12,
                    "{name}: {time}"
                );
                assert!(t.velocity(time).norm() < 1e-12, "{name}: {time}");
            }
            let end = t.position(t.duration());
            for time in [t.duration() + 0.01, t.duration() + 100.0] {
                assert!((t.position(time) - end).norm() < 1e-12, "{name}");
                assert!(t.velocity(time).norm() < 1e-12, "{name}");
            }
            assert!(t.velocity(t.duration() - 1e-9).norm() < 1e-3, "{name}");
            assert!(t.tracking_start() > 1.0 && t.tracking_start() < t.duration());
            // at the start of the shape the reference is at rest and the shape's start
            assert!(t.velocity(t.tracking_start()).norm() < 1e-9, "{name}");
            let samples = t.sample(DT);
            assert!(samples.last().unwrap().0 >= t.duration());
            assert!(samples.last().unwrap().0 < t.duration() + DT);
        }
    }

    #[test]
    fn fast_runs_last_long_enough_to_measure() {
        for (name, _, t) in all() {
            assert!(
                t.duration() - t.tracking_start() >= 20.0,
                "{name}: {} s",
                t.duration() - t.tracking_start()
            );
        }
        let ws = sim_ws();
        let slow = Trajectory::helix(&ws, rest(), 10.0).unwrap();
        let fast = Trajectory::helix(&ws, rest(), 100.0).unwrap();
        // one pass at 10 mm/s, three at 100 mm/s
        let slow_shape = slow.duration() - slow.tracking_start();
        let fast_shape = fast.duration() - fast.tracking_start();
        assert_relative_eq!(
            (fast_shape - 1.0) * 100.0 / 3.0,
            (slow_shape - 1.0) * 10.0,
            max_relative = 1e-9
        );
        let circle = Trajectory::circle(&ws, rest(), 0.1).unwrap();
        assert_relative_eq!(
            circle.duration() - circle.tracking_start(),
            61.0,
            epsilon = 1e-6
        );
    }

    #[test]
    fn circle_runs_at_the_frequency() {
        let t = Trajectory::circle(&sim_ws(), rest(), 0.1).unwrap();
        let a = t.tracking_start() + 5.0;
        assert!((t.position(a) - t.position(a + 10.0)).norm() < 1e-6);
        assert!((t.position(a) - t.position(a + 5.0)).norm() > 80.0);
        // in the X_A-Y_A plane
        for (time, p) in t.sample(DT) {
            if time >= t.tracking_start() {
                assert_relative_eq!(p[2], 216.03, epsilon = 0.01);
            }
        }
    }

    #[test]
    fn shapes_have_the_documented_sizes() {
        let ws = sim_ws();
        let extent = |t: &Trajectory| {
            let mut lo = Vector3::repeat(f64::INFINITY);
            let mut hi = Vector3::repeat(f64::NEG_INFINITY);
            for (time, p) in t.sample(DT) {
                if time >= t.tracking_start() {
                    lo = lo.inf(&p);
                    hi = hi.sup(&p);
                }
            }
            (lo, hi)
        };
        let (lo, hi) = extent(&Trajectory::helix(&ws, rest(), 10.0).unwrap());
        assert_relative_eq!(hi[0] - 0.1, 40.8, epsilon = 0.01);
        assert_relative_eq!(lo[2], 208.0, epsilon = 0.01);
        assert_relative_eq!(hi[2], 224.06, epsilon = 0.01);
        let (lo, hi) = extent(&Trajectory::lemniscate(&ws, rest(), 10.0).unwrap());
        assert_relative_eq!(hi[0] - 0.1, 51.0, epsilon = 0.01);
        assert_relative_eq!(hi[1] - 1.1, 25.5, epsilon = 0.01);
        assert_relative_eq!(lo[2], 208.0, epsilon = 0.01);
        assert_relative_eq!(hi[2], 229.4, epsilon = 0.01);
        let (lo, hi) = extent(&Trajectory::staircase(&ws, rest(), 6.5).unwrap());
        assert_relative_eq!(hi[0] - 0.1, 30.6, epsilon = 1e-9);
        assert_relative_eq!(lo[1] - 1.1, -30.6, epsilon = 1e-9);
        assert_relative_eq!(hi[2] - lo[2], 21.4, epsilon = 1e-6);
    }

    #[test]
    fn staircase_moves_one_axis_at_a_time() {
        let t = Trajectory::staircase(&sim_ws(), rest(), 6.5).unwrap();
        let mut moves = 0;
        for s in segments(&t) {
            if let Motion::Line { direction, .. } = &s.motion
                && s.start >= t.tracking_start()
            {
                assert_eq!(direction.iter().filter(|c| c.abs() > 1e-12).count(), 1);
                moves += 1;
            }
        }
        assert_eq!(moves, 24);
    }

    #[test]
    fn bad_speeds_are_refused() {
        let ws = sim_ws();
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, -0.0] {
            for kind in [Kind::Staircase, Kind::Helix, Kind::Lemniscate, Kind::Circle] {
                let err =
                    Trajectory::generate(kind, &ws, rest(), bad, &TrajectoryConfig::default())
                        .unwrap_err();
                assert!(matches!(err, TrajectoryError::BadSpeed { .. }), "{err}");
            }
            assert!(Trajectory::helix(&ws, rest(), bad).is_err());
            assert!(matches!(
                Trajectory::circle(&ws, rest(), bad).unwrap_err(),
                TrajectoryError::BadFrequency { .. }
            ));
        }
        let err = Trajectory::helix(&ws, rest(), -2.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "path speed must be finite and > 0 mm/s, got -2"
        );
        assert_eq!(
            Trajectory::generate(Kind::Path, &ws, rest(), 10.0, &TrajectoryConfig::default()),
            Err(TrajectoryError::NotGenerated)
        );
    }

    #[test]
    fn a_flat_workspace_takes_a_rest_pose_off_its_plane_but_not_outside_it() {
        // a two-chamber dome: 0.4 mm thick in x, the rest pose measured 0.45 mm off its plane
        let ws = HalfEllipsoid::new(v(0.0, -1.6, 194.2), v(0.4, 81.0, 43.0)).unwrap();
        let rest = v(-0.45, 0.4, 202.1);
        assert!(!ws.contains(&rest));
        let band = ReachableBand::new(&ws, rest).unwrap();
        assert!((band.floor() - (rest[2] + FLOOR_MARGIN)).abs() < 1e-12);
        Trajectory::helix(&ws, rest, 10.0).unwrap();
        // along the wide axis or in z it is still refused
        for r in [v(0.0, 0.4, 240.0), v(0.0, 90.0, 195.0)] {
            let err = ReachableBand::new(&ws, r).err().unwrap();
            assert!(
                matches!(err, TrajectoryError::BadRest { reason, .. } if reason == "outside the workspace half-ellipsoid"),
                "{err}"
            );
        }
    }

    #[test]
    fn bad_rest_poses_configs_and_workspaces_are_refused() {
        let ws = sim_ws();
        for (r, reason) in [
            (v(f64::NAN, 0.0, 202.0), "not finite"),
            (v(0.0, 0.0, 300.0), "outside the workspace half-ellipsoid"),
            (
                v(80.0, 0.0, 190.0),
                "farther from the workspace axis than the reachable band",
            ),
        ] {
            let err = Trajectory::helix(&ws, r, 10.0).unwrap_err();
            assert!(
                matches!(err, TrajectoryError::BadRest { reason: why, .. } if why == reason),
                "{err}"
            );
        }
        // a rest pose too close to the dome leaves no band
        let err = Trajectory::helix(&ws, v(0.0, 0.0, 225.0), 10.0).unwrap_err();
        assert!(
            matches!(err, TrajectoryError::NoReachableBand { .. }),
            "{err}"
        );
        assert!(!err.to_string().contains('\n'));
        for (field, config) in [
            (
                "hold",
                TrajectoryConfig {
                    hold: -1.0,
                    ..Default::default()
                },
            ),
            (
                "settle_speed",
                TrajectoryConfig {
                    settle_speed: 0.0,
                    ..Default::default()
                },
            ),
            (
                "ramp",
                TrajectoryConfig {
                    ramp: f64::NAN,
                    ..Default::default()
                },
            ),
        ] {
            let err = Trajectory::generate(Kind::Helix, &ws, rest(), 10.0, &config).unwrap_err();
            assert!(
                matches!(err, TrajectoryError::BadConfig { field: f, .. } if f == field),
                "{err}"
            );
        }
    }

    #[test]
    fn zero_hold_and_zero_ramp_still_work() {
        let config = TrajectoryConfig {
            hold: 0.0,
            ramp: 0.0,
            step_hold: 0.0,
            min_tracking: 0.0,
            ..Default::default()
        };
        for kind in [Kind::Staircase, Kind::Helix, Kind::Lemniscate, Kind::Circle] {
            let t = Trajectory::generate(kind, &sim_ws(), rest(), 10.0, &config).unwrap();
            assert!((t.position(0.0) - rest()).norm() < 1e-12);
            assert!(
                t.sample(DT)
                    .iter()
                    .all(|(_, p)| p.iter().all(|c| c.is_finite()))
            );
        }
    }

    #[test]
    fn arc_table_inverts_arc_length() {
        let curve = Curve::Lemniscate {
            center: [0.0, 0.0],
            half_length: 50.0,
            z_mid: 215.0,
            z_amp: 10.0,
        };
        let table = ArcTable::new(&curve);
        let n = 2000;
        let l = table.pass_length();
        let mut prev = curve.point(0.0);
        let mut length = 0.0;
        for k in 1..=n * 10 {
            let p = curve.point(std::f64::consts::TAU * k as f64 / (n * 10) as f64);
            length += (p - prev).norm();
            prev = p;
        }
        assert_relative_eq!(l, length, max_relative = 1e-6);
        for k in 0..=n {
            let target = l * k as f64 / n as f64;
            let (phi, _) = table.invert(target);
            // arc length from 0 to phi by fine quadrature of |c'|
            let m = 4000;
            let h = phi / m as f64;
            let s: f64 = (0..m)
                .map(|i| curve.derivative((i as f64 + 0.5) * h).norm() * h)
                .sum();
            assert!((s - target).abs() < 1e-4, "{target}: {s}");
        }
    }

    fn parse(text: &str) -> Result<Trajectory, TrajectoryError> {
        Trajectory::from_path_csv("path.csv", text)
    }

    #[test]
    fn path_interpolates_and_holds() {
        let t = parse("t,x,y,z\n\n0.5,0,0,210\r\n1.5,10,-10,220\n2.5,10,-10,200\n").unwrap();
        assert_eq!(t.kind(), Kind::Path);
        assert_eq!(t.speed(), None);
        assert_relative_eq!(t.tracking_start(), 0.5);
        assert_relative_eq!(t.duration(), 2.5);
        assert_relative_eq!(t.position(0.0), v(0.0, 0.0, 210.0));
        assert_relative_eq!(t.position(1.0), v(5.0, -5.0, 215.0));
        assert_relative_eq!(t.position(2.0), v(10.0, -10.0, 210.0));
        assert_relative_eq!(t.position(9.0), v(10.0, -10.0, 200.0));
        assert_relative_eq!(t.velocity(1.0), v(10.0, -10.0, 10.0));
        assert_relative_eq!(t.velocity(1.5), v(0.0, 0.0, -20.0));
        assert_relative_eq!(t.velocity(0.2), Vector3::zeros());
        assert_relative_eq!(t.velocity(3.0), Vector3::zeros());
        // columns in another order, extra columns ignored
        let u =
            parse("z,extra,t,y,x\n210,a,0.5,0,0\n220,b,1.5,-10,10\n200,c,2.5,-10,10\n").unwrap();
        for time in [0.0, 0.7, 1.5, 2.2, 4.0] {
            assert_relative_eq!(t.position(time), u.position(time));
        }
        // a spreadsheet's byte-order mark is skipped
        let bom = parse("\u{feff}t,x,y,z\n0.5,0,0,210\n1.5,10,-10,220\n").unwrap();
        assert_relative_eq!(bom.position(1.0), v(5.0, -5.0, 215.0));
        // a single sample is a constant reference
        let one = parse("t,x,y,z\n0,1,2,210\n").unwrap();
        assert_relative_eq!(one.position(5.0), v(1.0, 2.0, 210.0));
        assert_eq!(one.sample(DT).len(), 1);
    }

    #[test]
    fn path_errors_name_line_and_column() {
        let cases = [
            ("", "path.csv: empty file, expected the header `t,x,y,z`"),
            (
                "\n  \n",
                "path.csv: empty file, expected the header `t,x,y,z`",
            ),
            (
                "t,x,z\n0,0,210\n",
                "path.csv line 1: missing column `y` (the header must be `t,x,y,z`)",
            ),
            (
                "t,x,y,z,x\n0,0,0,210,1\n",
                "path.csv line 1: column `x` appears twice",
            ),
            ("t,x,y,z\n", "path.csv: no data rows after the header"),
            (
                "t,x,y,z\n0,0,0,210\n1,0,0\n",
                "path.csv line 3: 3 fields, the header has 4",
            ),
            (
                "t,x,y,z\n0,0,abc,210\n",
                "path.csv line 2, column y: `abc` is not a number",
            ),
            (
                "t,x,y,z\n0,0,0,NaN\n",
                "path.csv line 2, column z: NaN is not a finite number",
            ),
            (
                "t,x,y,z\n0,inf,0,210\n",
                "path.csv line 2, column x: inf is not a finite number",
            ),
            (
                "t,x,y,z\n0,0,0,210\n1,1e308,-1e308,210\n",
                "path.csv line 3, column x: 1e308 mm is absurd (|x| must be at most 1e6 mm)",
            ),
            (
                // a subnormal spacing once gave an infinite velocity and a NaN position
                "t,x,y,z\n0,0,0,210\n5e-324,1,0,210\n",
                "path.csv line 3, column t: t = 5e-324 s is only 5e-324 s after the previous row (rows must be at least 1e-6 s apart)",
            ),
            (
                "t,x,y,z\n1e12,0,0,210\n",
                "path.csv line 2, column t: 1e12 s is absurd (|t| must be at most 1e9 s)",
            ),
            (
                "t,x,y,z\n0,0,,210\n",
                "path.csv line 2, column y: empty field",
            ),
            (
                "t,x,y,z\n0,0,0,210\n\n0.2,0,0,210\n0.1,0,0,210\n",
                "path.csv line 5, column t: t = 0.1 s does not increase (previous row 0.2 s)",
            ),
            (
                "t,x,y,z\n0,0,0,210\n0,0,0,210\n",
                "path.csv line 3, column t: t = 0 s does not increase (previous row 0 s)",
            ),
            (
                "t,x,y,z\n-1,0,0,210\n",
                "path.csv line 2, column t: t = -1 s is negative (paths start at t ≥ 0)",
            ),
        ];
        for (text, message) in cases {
            let err = parse(text).unwrap_err();
            assert_eq!(err.to_string(), message, "{text:?}");
            assert!(!err.to_string().contains('\n'));
        }
    }

    #[test]
    fn sample_handles_bad_steps() {
        let t = Trajectory::helix(&sim_ws(), rest(), 10.0).unwrap();
        assert!(t.sample(0.0).is_empty());
        assert!(t.sample(-0.02).is_empty());
        assert!(t.sample(f64::NAN).is_empty());
        let s = t.sample(DT);
        assert_relative_eq!(s[1].0, DT);
        assert_relative_eq!(s[100].0, 100.0 * DT);
    }

    /// Prints the sizes and durations the module doc quotes
    /// (`cargo test -p softctl-core trajectory::tests::report -- --nocapture`).
    #[test]
    fn report() {
        let ws = sim_ws();
        for speed in [6.5, 10.0, 100.0] {
            for kind in [Kind::Staircase, Kind::Helix, Kind::Lemniscate] {
                let t =
                    Trajectory::generate(kind, &ws, rest(), speed, &Default::default()).unwrap();
                let samples = t.sample(DT);
                let mut length = 0.0;
                let mut lo = Vector3::repeat(f64::INFINITY);
                let mut hi = Vector3::repeat(f64::NEG_INFINITY);
                for w in samples.windows(2) {
                    if w[0].0 >= t.tracking_start() {
                        length += (w[1].1 - w[0].1).norm();
                        lo = lo.inf(&w[0].1);
                        hi = hi.sup(&w[0].1);
                    }
                }
                let shape = t.duration() - t.tracking_start();
                for seg in segments(&t) {
                    if let Motion::Curve { table, profile, .. } = &seg.motion {
                        eprintln!(
                            "{kind} pass {:.1} mm, {:.2} passes",
                            table.pass_length(),
                            profile.length / table.pass_length()
                        );
                    }
                }
                eprintln!(
                    "{kind:>10} {speed:>5} mm/s: settle {:.1} s, shape {shape:.1} s, path {length:.0} mm (mean {:.2} mm/s), x [{:.1}, {:.1}] y [{:.1}, {:.1}] z [{:.1}, {:.1}]",
                    t.tracking_start(),
                    length / shape,
                    lo[0],
                    hi[0],
                    lo[1],
                    hi[1],
                    lo[2],
                    hi[2]
                );
            }
        }
        let t = Trajectory::circle(&ws, rest(), 0.1).unwrap();
        eprintln!(
            "circle 0.1 Hz: {:.2} mm/s, settle {:.1} s, shape {:.1} s",
            t.speed().unwrap(),
            t.tracking_start(),
            t.duration() - t.tracking_start()
        );
    }
}
