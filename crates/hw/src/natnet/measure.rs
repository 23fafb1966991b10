//! The paper's measurement from a NatNet frame: the tip position in the actuator frame, mm.
//!
//! The actuator frame {X_A, Y_A, Z_A} (docs/conventions.md, "The actuator frame") comes from the
//! three base markers β1, β2, β3 (Motive's frame, converted from m to mm):
//!
//! ```text
//! o  = mean(β1, β2, β3)                       origin: the centre of the base plate's top face
//! x̂  = (β1 − o) / ‖β1 − o‖                     X_A towards base marker 1
//! ẑ  = n̂((β2 − β1) × (β3 − β1))               normal to the marker plane
//! ŷ  = ẑ × x̂
//! R_b = [x̂ ŷ ẑ]                               columns: the actuator axes in Motive's frame
//! y  = R_bᵀ (mean(τ1, τ2, τ3) − o)            the tip: centroid of the tip markers τ
//! ```
//!
//! ẑ points from base to tip when β1, β2, β3 run counter-clockwise seen from the tip (the
//! simulator's markers sit at 0°, 120°, 240° about Z_A); label them in that order in
//! Motive, or the tip comes out at negative z.
//!
//! Symbols: β base markers, τ tip markers, o origin, R_b base rotation, y measurement.
//!
//! Markers are found by their labeled-marker id ([`MarkerId`]: Motive's model and marker
//! id), never by their position in the frame, so a reordered frame gives the same
//! answer. A tip marker that is missing or occluded (a model-filled position) makes the
//! sample a dropout: `tip` is `None` and [`Dropout`] says why. Instead of markers, the tip
//! and the base can come from rigid bodies (position, and for the base orientation, of a
//! Motive rigid body whose axes the lab aligned with the actuator frame).
//!
//! **Base calibration.** The base is fixed to the bench, so its frame does not change: a
//! [`BaseCalibration`] averages the base markers over N frames at start (each marker
//! separately, then the frame above from the means) and [`Measurer::with_base`] reuses
//! that frame for every sample. Marker noise (σ ≈ 0.15 mm per marker and axis) then no
//! longer rotates the frame from sample to sample: at 35 mm marker radius and 150 mm tip
//! height the live frame's tilt noise alone adds ≈ 150·0.15/35 ≈ 0.6 mm to the tip, while
//! the calibrated frame's error shrinks as 1/√N and is constant (a bias, not noise).
//! With [`MeasureConfig::use_calibrated_base`] false, the live frame is used and the
//! calibrated one only stands in when a base marker is missing.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use super::{Frame, MarkerId, NatNetError};

/// NatNet positions are metres; softctl's are mm.
pub const MM_PER_M: f64 = 1000.0;

/// Smallest accepted ‖(β2 − β1) × (β3 − β1)‖, mm² (a real base plate gives thousands).
const MIN_CROSS_MM2: f64 = 1e-6;

/// Where the base frame comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum BaseSource {
    /// The labeled markers β1, β2, β3, in this order.
    Markers([MarkerId; 3]),
    /// A rigid body whose pivot is the origin and whose axes are the actuator axes.
    RigidBody {
        /// Streaming id.
        id: i32,
    },
}

/// Where a point (the tip, the handheld marker) comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum PointSource {
    /// The centroid of these labeled markers (the tip: its three markers).
    Markers(Vec<MarkerId>),
    /// A rigid body's pivot plus `offset` (mm, in the body's own frame).
    RigidBody {
        /// Streaming id.
        id: i32,
        /// Offset from the pivot in the body frame, mm.
        #[serde(default)]
        offset: [f64; 3],
    },
}

/// Which markers or rigid bodies make the measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasureConfig {
    /// The base frame's source.
    pub base: BaseSource,
    /// The tip's source.
    pub tip: PointSource,
    /// The user's handheld marker (a live reference or obstacle source), if any.
    #[serde(default)]
    pub handheld: Option<PointSource>,
    /// Use the calibrated base frame for every sample when there is one (default true);
    /// otherwise only when the live base is unavailable.
    #[serde(default = "yes")]
    pub use_calibrated_base: bool,
    /// Treat occluded (model-filled) markers as missing (default true).
    #[serde(default = "yes")]
    pub reject_occluded: bool,
}

fn yes() -> bool {
    true
}

impl Default for MeasureConfig {
    /// A placeholder layout: base markers 1-3 of model 1, tip markers 1-3 of model 2
    /// (two Motive rigid bodies with streaming ids 1 and 2), no handheld marker.
    fn default() -> Self {
        MeasureConfig::markers(
            [
                MarkerId::new(1, 1),
                MarkerId::new(1, 2),
                MarkerId::new(1, 3),
            ],
            [
                MarkerId::new(2, 1),
                MarkerId::new(2, 2),
                MarkerId::new(2, 3),
            ],
        )
    }
}

impl MeasureConfig {
    /// The paper's setup: three base markers and three tip markers.
    ///
    /// ```
    /// use softctl_hw::natnet::{MarkerId, MeasureConfig};
    /// let c = MeasureConfig::markers(
    ///     [MarkerId::new(1, 1), MarkerId::new(1, 2), MarkerId::new(1, 3)],
    ///     [MarkerId::new(2, 1), MarkerId::new(2, 2), MarkerId::new(2, 3)],
    /// );
    /// assert!(c.validate().is_ok());
    /// ```
    pub fn markers(base: [MarkerId; 3], tip: [MarkerId; 3]) -> MeasureConfig {
        MeasureConfig {
            base: BaseSource::Markers(base),
            tip: PointSource::Markers(tip.to_vec()),
            handheld: None,
            use_calibrated_base: true,
            reject_occluded: true,
        }
    }

    /// Checks the configuration; every constructor calls it.
    pub fn validate(&self) -> Result<(), NatNetError> {
        if let BaseSource::Markers([a, b, c]) = self.base
            && (a == b || a == c || b == c)
        {
            return Err(NatNetError::Config {
                field: "base",
                reason: "the three base markers must be distinct",
            });
        }
        validate_point(&self.tip, "tip")?;
        if let Some(h) = &self.handheld {
            validate_point(h, "handheld")?;
        }
        Ok(())
    }
}

fn validate_point(p: &PointSource, field: &'static str) -> Result<(), NatNetError> {
    match p {
        PointSource::Markers(ids) => {
            if ids.is_empty() {
                return Err(NatNetError::Config {
                    field,
                    reason: "needs at least one marker",
                });
            }
            let mut sorted = ids.clone();
            sorted.sort_unstable();
            sorted.dedup();
            if sorted.len() != ids.len() {
                return Err(NatNetError::Config {
                    field,
                    reason: "lists a marker twice",
                });
            }
        }
        PointSource::RigidBody { offset, .. } => {
            if !offset.iter().all(|x| x.is_finite()) {
                return Err(NatNetError::Config {
                    field,
                    reason: "offset must be finite",
                });
            }
        }
    }
    Ok(())
}

/// The actuator frame in Motive's frame: origin and axes, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorFrame {
    origin: Vector3<f64>,
    rotation: Matrix3<f64>,
}

impl ActuatorFrame {
    /// The frame of docs/conventions.md ("The actuator frame") from the base markers β1, β2, β3 (mm, Motive frame).
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use softctl_hw::natnet::ActuatorFrame;
    /// let (c, s) = (0.5_f64, 3f64.sqrt() / 2.0);
    /// let b = ActuatorFrame::from_base_markers(
    ///     Vector3::new(35.0, 0.0, 0.0),
    ///     Vector3::new(-35.0 * c, 35.0 * s, 0.0),
    ///     Vector3::new(-35.0 * c, -35.0 * s, 0.0),
    /// )?;
    /// let tip = b.to_actuator(&Vector3::new(1.0, 2.0, 150.0));
    /// assert!((tip - Vector3::new(1.0, 2.0, 150.0)).norm() < 1e-12);
    /// # Ok::<(), softctl_hw::natnet::NatNetError>(())
    /// ```
    pub fn from_base_markers(
        b1: Vector3<f64>,
        b2: Vector3<f64>,
        b3: Vector3<f64>,
    ) -> Result<ActuatorFrame, NatNetError> {
        let o = (b1 + b2 + b3) / 3.0;
        let cross = (b2 - b1).cross(&(b3 - b1));
        let cross_norm = cross.norm();
        let x_arm = b1 - o;
        if !(cross_norm.is_finite() && cross_norm >= MIN_CROSS_MM2 && x_arm.norm() > 0.0) {
            return Err(NatNetError::DegenerateBase {
                cross_norm_mm2: cross_norm,
            });
        }
        let x = x_arm / x_arm.norm();
        let z = cross / cross_norm;
        let y = z.cross(&x);
        Ok(ActuatorFrame {
            origin: o,
            rotation: Matrix3::from_columns(&[x, y, z]),
        })
    }

    /// The frame of a rigid body pose: pivot `position` (mm) and orientation `[x, y, z, w]`.
    /// `None` for a zero or non-finite quaternion.
    pub fn from_pose(position: Vector3<f64>, orientation: [f64; 4]) -> Option<ActuatorFrame> {
        let [x, y, z, w] = orientation;
        let q = Quaternion::new(w, x, y, z);
        let n = q.norm();
        if !(n.is_finite() && n > 1e-9 && position.iter().all(|v| v.is_finite())) {
            return None;
        }
        Some(ActuatorFrame {
            origin: position,
            rotation: UnitQuaternion::from_quaternion(q)
                .to_rotation_matrix()
                .into_inner(),
        })
    }

    /// The origin o in Motive's frame, mm.
    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    /// R_b: columns x̂, ŷ, ẑ in Motive's frame.
    pub fn rotation(&self) -> Matrix3<f64> {
        self.rotation
    }

    /// A point of Motive's frame (mm) in the actuator frame: R_bᵀ (p − o), mm.
    pub fn to_actuator(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (p - self.origin)
    }
}

/// Why a sample has no tip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dropout {
    /// A marker is not in the frame.
    MarkerMissing(MarkerId),
    /// A marker is flagged occluded (its position is a model fill).
    MarkerOccluded(MarkerId),
    /// A rigid body is not in the frame.
    RigidBodyMissing(i32),
    /// A rigid body is in the frame but not tracked.
    RigidBodyNotTracked(i32),
    /// A position is NaN or infinite.
    NonFinite,
    /// No base frame: the live base is unavailable (missing markers, degenerate) and
    /// there is no calibrated one.
    NoBase,
}

/// Which base frame a sample used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaseUsed {
    /// This frame's own base markers or base rigid body.
    Live,
    /// The calibrated base frame.
    Calibrated,
    /// None (the tip and handheld are `None`).
    None,
}

/// One motion-capture sample: the paper's tip measurement and the handheld marker, actuator
/// frame, mm, with the frame it came from. [`RigPlant`](crate::rig::RigPlant) turns it into
/// a [`softctl_core::Measurement`] (which adds the chamber pressures).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapSample {
    /// The frame's number.
    pub frame_number: i32,
    /// Motive's timestamp of the frame, s.
    pub timestamp: f64,
    /// The tip position y, mm; `None` is a dropout.
    pub tip: Option<Vector3<f64>>,
    /// Why `tip` is `None`.
    pub dropout: Option<Dropout>,
    /// The handheld marker, mm, when configured and visible.
    pub handheld: Option<Vector3<f64>>,
    /// The base frame used.
    pub base: BaseUsed,
}

/// Turns frames into [`MocapSample`]s.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurer {
    config: MeasureConfig,
    calibrated: Option<ActuatorFrame>,
}

impl Measurer {
    /// A measurer without a calibrated base (each frame's own base is used).
    pub fn new(config: MeasureConfig) -> Result<Measurer, NatNetError> {
        config.validate()?;
        Ok(Measurer {
            config,
            calibrated: None,
        })
    }

    /// The same measurer with a calibrated base frame ([`BaseCalibration::finish`]).
    pub fn with_base(self, base: ActuatorFrame) -> Measurer {
        Measurer {
            calibrated: Some(base),
            ..self
        }
    }

    /// The configuration.
    pub fn config(&self) -> &MeasureConfig {
        &self.config
    }

    /// The calibrated base frame, if any.
    pub fn calibrated_base(&self) -> Option<&ActuatorFrame> {
        self.calibrated.as_ref()
    }

    /// A calibration of this measurer's base over `frames` frames.
    pub fn calibration(&self, frames: usize) -> Result<BaseCalibration, NatNetError> {
        let mut c = BaseCalibration::new(self.config.base.clone(), frames)?;
        c.reject_occluded = self.config.reject_occluded;
        Ok(c)
    }

    /// The base frame this measurer would use for `frame`.
    pub fn base_frame(&self, frame: &Frame) -> Option<(ActuatorFrame, BaseUsed)> {
        if self.config.use_calibrated_base
            && let Some(c) = self.calibrated
        {
            return Some((c, BaseUsed::Calibrated));
        }
        match live_base(frame, &self.config.base, self.config.reject_occluded) {
            Ok(b) => Some((b, BaseUsed::Live)),
            Err(_) => self.calibrated.map(|c| (c, BaseUsed::Calibrated)),
        }
    }

    /// The measurement of one frame.
    pub fn measure(&self, frame: &Frame) -> MocapSample {
        let mut m = MocapSample {
            frame_number: frame.frame_number,
            timestamp: frame.timing.timestamp,
            tip: None,
            dropout: Some(Dropout::NoBase),
            handheld: None,
            base: BaseUsed::None,
        };
        let Some((base, used)) = self.base_frame(frame) else {
            return m;
        };
        m.base = used;
        let reject = self.config.reject_occluded;
        match point(frame, &self.config.tip, reject) {
            Ok(p) => {
                m.tip = Some(base.to_actuator(&p));
                m.dropout = None;
            }
            Err(d) => m.dropout = Some(d),
        }
        m.handheld = self
            .config
            .handheld
            .as_ref()
            .and_then(|h| point(frame, h, reject).ok())
            .map(|p| base.to_actuator(&p));
        m
    }
}

/// A marker's position in Motive's frame, mm.
fn marker(frame: &Frame, id: MarkerId, reject_occluded: bool) -> Result<Vector3<f64>, Dropout> {
    let m = frame.labeled_marker(id).ok_or(Dropout::MarkerMissing(id))?;
    if reject_occluded && m.occluded() {
        return Err(Dropout::MarkerOccluded(id));
    }
    finite_mm(m.position)
}

fn finite_mm(p: [f32; 3]) -> Result<Vector3<f64>, Dropout> {
    let v = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])) * MM_PER_M;
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        Err(Dropout::NonFinite)
    }
}

/// A tracked rigid body's pose in Motive's frame (mm), as a frame.
fn body(frame: &Frame, id: i32) -> Result<ActuatorFrame, Dropout> {
    let r = frame.rigid_body(id).ok_or(Dropout::RigidBodyMissing(id))?;
    if !r.tracking_valid() {
        return Err(Dropout::RigidBodyNotTracked(id));
    }
    let q = r.orientation.map(f64::from);
    ActuatorFrame::from_pose(finite_mm(r.position)?, q).ok_or(Dropout::NonFinite)
}

/// A point source in Motive's frame, mm.
fn point(
    frame: &Frame,
    source: &PointSource,
    reject_occluded: bool,
) -> Result<Vector3<f64>, Dropout> {
    match source {
        PointSource::Markers(ids) => {
            let mut sum = Vector3::zeros();
            for &id in ids {
                sum += marker(frame, id, reject_occluded)?;
            }
            // `validate` guarantees at least one marker.
            Ok(sum / ids.len().max(1) as f64)
        }
        PointSource::RigidBody { id, offset } => {
            let b = body(frame, *id)?;
            Ok(b.origin + b.rotation * Vector3::from(*offset))
        }
    }
}

fn live_base(
    frame: &Frame,
    source: &BaseSource,
    reject_occluded: bool,
) -> Result<ActuatorFrame, Dropout> {
    match source {
        BaseSource::Markers([a, b, c]) => ActuatorFrame::from_base_markers(
            marker(frame, *a, reject_occluded)?,
            marker(frame, *b, reject_occluded)?,
            marker(frame, *c, reject_occluded)?,
        )
        .map_err(|_| Dropout::NoBase),
        BaseSource::RigidBody { id } => body(frame, *id),
    }
}

/// Averages the base over N frames; [`BaseCalibration::finish`] gives the frame.
///
/// Base markers: each marker's position is averaged, then the frame is built from the
/// means. Base rigid body: the positions are averaged, and the orientations (sign-aligned
/// quaternions) averaged and normalised. Frames missing a base marker (or with one
/// occluded) are not counted.
///
/// ```
/// use softctl_hw::natnet::{BaseCalibration, BaseSource, MarkerId};
/// let ids = [MarkerId::new(1, 1), MarkerId::new(1, 2), MarkerId::new(1, 3)];
/// let c = BaseCalibration::new(BaseSource::Markers(ids), 100).unwrap();
/// assert!(!c.is_complete());
/// assert!(c.finish().is_err()); // no frames yet
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct BaseCalibration {
    source: BaseSource,
    needed: usize,
    /// Occluded base markers do not count (default true).
    pub reject_occluded: bool,
    sums: [Vector3<f64>; 3],
    quat_sum: Vector4<f64>,
    quat_ref: Option<Vector4<f64>>,
    frames: usize,
}

impl BaseCalibration {
    /// A calibration of `source` over `frames` frames (at least 1).
    pub fn new(source: BaseSource, frames: usize) -> Result<BaseCalibration, NatNetError> {
        if frames == 0 {
            return Err(NatNetError::Config {
                field: "calibration frames",
                reason: "must be at least 1",
            });
        }
        Ok(BaseCalibration {
            source,
            needed: frames,
            reject_occluded: true,
            sums: [Vector3::zeros(); 3],
            quat_sum: Vector4::zeros(),
            quat_ref: None,
            frames: 0,
        })
    }

    /// Adds a frame; `true` if it counted (every base marker, or the base body, present).
    /// Frames past the number needed are ignored.
    pub fn add(&mut self, frame: &Frame) -> bool {
        if self.is_complete() {
            return false;
        }
        match &self.source {
            BaseSource::Markers(ids) => {
                let mut p = [Vector3::zeros(); 3];
                for (slot, id) in p.iter_mut().zip(ids) {
                    match marker(frame, *id, self.reject_occluded) {
                        Ok(v) => *slot = v,
                        Err(_) => return false,
                    }
                }
                for (s, v) in self.sums.iter_mut().zip(p) {
                    *s += v;
                }
            }
            BaseSource::RigidBody { id } => {
                let Some(r) = frame.rigid_body(*id).filter(|r| r.tracking_valid()) else {
                    return false;
                };
                let Ok(pos) = finite_mm(r.position) else {
                    return false;
                };
                let q = Vector4::from(r.orientation.map(f64::from));
                if !(q.iter().all(|x| x.is_finite()) && q.norm() > 1e-9) {
                    return false;
                }
                let q = q / q.norm();
                // q and −q are the same rotation: align every sample with the first.
                let reference = *self.quat_ref.get_or_insert(q);
                self.quat_sum += if q.dot(&reference) < 0.0 { -q } else { q };
                self.sums[0] += pos;
            }
        }
        self.frames += 1;
        true
    }

    /// Frames counted so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Frames needed.
    pub fn needed(&self) -> usize {
        self.needed
    }

    /// Enough frames counted.
    pub fn is_complete(&self) -> bool {
        self.frames >= self.needed
    }

    /// The calibrated base frame; an error until [`BaseCalibration::is_complete`].
    pub fn finish(&self) -> Result<ActuatorFrame, NatNetError> {
        if !self.is_complete() {
            return Err(NatNetError::CalibrationIncomplete {
                frames: self.frames,
                needed: self.needed,
            });
        }
        let n = self.frames as f64;
        match self.source {
            BaseSource::Markers(_) => {
                let [a, b, c] = self.sums.map(|s| s / n);
                ActuatorFrame::from_base_markers(a, b, c)
            }
            BaseSource::RigidBody { .. } => {
                let q = self.quat_sum / n;
                ActuatorFrame::from_pose(self.sums[0] / n, [q.x, q.y, q.z, q.w]).ok_or(
                    NatNetError::DegenerateBase {
                        cross_norm_mm2: 0.0,
                    },
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::natnet::{LabeledMarker, RigidBody};
    use approx::assert_relative_eq;
    use nalgebra::Rotation3;

    const R_MARKER: f64 = 35.0;

    fn base_ids() -> [MarkerId; 3] {
        [
            MarkerId::new(1, 1),
            MarkerId::new(1, 2),
            MarkerId::new(1, 3),
        ]
    }

    fn tip_ids() -> [MarkerId; 3] {
        [
            MarkerId::new(2, 1),
            MarkerId::new(2, 2),
            MarkerId::new(2, 3),
        ]
    }

    /// Markers at 0°, 120°, 240° on a circle of radius 35 mm at height z (actuator frame).
    fn ring(center: Vector3<f64>, z: f64) -> [Vector3<f64>; 3] {
        [0.0_f64, 120.0, 240.0].map(|deg| {
            let a = deg.to_radians();
            center + Vector3::new(R_MARKER * a.cos(), R_MARKER * a.sin(), z)
        })
    }

    /// A world placement of the actuator frame: Motive point = rot · p + t (mm).
    struct Pose {
        rot: Rotation3<f64>,
        t: Vector3<f64>,
    }

    impl Pose {
        fn tilted() -> Pose {
            Pose {
                rot: Rotation3::from_axis_angle(
                    &nalgebra::Unit::new_normalize(Vector3::new(0.3, -1.0, 0.5)),
                    2.1,
                ),
                t: Vector3::new(412.0, 1210.5, -733.25),
            }
        }

        fn to_motive_m(&self, p: &Vector3<f64>) -> [f32; 3] {
            let w = self.rot * p + self.t;
            [w.x, w.y, w.z].map(|v| (v / MM_PER_M) as f32)
        }
    }

    fn labeled(id: MarkerId, p: [f32; 3]) -> LabeledMarker {
        LabeledMarker {
            id,
            position: p,
            size: 0.012,
            params: 0x0a,
            residual: 0.0,
        }
    }

    /// A frame with the base ring at z = 0 and the tip ring around `tip` (actuator frame).
    fn frame(pose: &Pose, tip: Vector3<f64>) -> Frame {
        let mut f = Frame {
            frame_number: 7,
            ..Frame::default()
        };
        for (id, p) in base_ids().into_iter().zip(ring(Vector3::zeros(), 0.0)) {
            f.labeled_markers.push(labeled(id, pose.to_motive_m(&p)));
        }
        for (id, p) in tip_ids().into_iter().zip(ring(tip, 0.0)) {
            f.labeled_markers.push(labeled(id, pose.to_motive_m(&p)));
        }
        f
    }

    fn measurer() -> Measurer {
        Measurer::new(MeasureConfig::markers(base_ids(), tip_ids())).unwrap()
    }

    #[test]
    fn identity_pose_gives_the_tip_centroid() {
        let pose = Pose {
            rot: Rotation3::identity(),
            t: Vector3::zeros(),
        };
        let tip = Vector3::new(12.0, -7.5, 151.0);
        let m = measurer().measure(&frame(&pose, tip));
        assert_eq!(m.base, BaseUsed::Live);
        assert_relative_eq!(m.tip.unwrap(), tip, epsilon = 1e-4);
    }

    #[test]
    fn rotation_and_translation_of_the_rig_do_not_change_the_tip() {
        // Closed form: the tip in the actuator frame is the ring centre, whatever R and t.
        for (k, tip) in [
            Vector3::new(0.0, 0.0, 150.0),
            Vector3::new(30.0, -20.0, 140.0),
            Vector3::new(-45.0, 10.0, 120.0),
        ]
        .into_iter()
        .enumerate()
        {
            let pose = Pose {
                rot: Rotation3::from_euler_angles(0.4 * k as f64, -1.1, 2.5 + k as f64),
                t: Vector3::new(100.0 * k as f64, 1500.0, -800.0),
            };
            let m = measurer().measure(&frame(&pose, tip));
            // f32 metres keep ~0.1 µm at 1.5 m: 2 µm covers the rounding through R_b.
            assert_relative_eq!(m.tip.unwrap(), tip, epsilon = 2e-3);
        }
    }

    #[test]
    fn the_frame_axes_follow_the_definition() {
        let pose = Pose::tilted();
        let f = frame(&pose, Vector3::new(0.0, 0.0, 150.0));
        let (b, _) = measurer().base_frame(&f).unwrap();
        // x̂ towards β1: R_b = pose.rot exactly (β1 at 0° on X_A).
        assert_relative_eq!(b.rotation(), *pose.rot.matrix(), epsilon = 1e-6);
        assert_relative_eq!(b.origin(), pose.t, epsilon = 1e-3);
    }

    #[test]
    fn reordered_markers_give_the_identical_measurement() {
        let pose = Pose::tilted();
        let f = frame(&pose, Vector3::new(5.0, 5.0, 130.0));
        let mut g = f.clone();
        g.labeled_markers.reverse();
        g.labeled_markers.rotate_left(2);
        // Extra markers (another model, an unlabeled one) change nothing either.
        g.labeled_markers
            .insert(1, labeled(MarkerId::new(0, 50007), [0.1, 0.2, 0.3]));
        g.labeled_markers
            .push(labeled(MarkerId::new(3, 1), [1.0, 1.0, 1.0]));
        assert_eq!(measurer().measure(&f), measurer().measure(&g));
    }

    #[test]
    fn a_missing_or_occluded_tip_marker_is_a_dropout() {
        let pose = Pose::tilted();
        let f = frame(&pose, Vector3::new(0.0, 0.0, 150.0));
        let mut missing = f.clone();
        missing
            .labeled_markers
            .retain(|m| m.id != MarkerId::new(2, 2));
        let m = measurer().measure(&missing);
        assert_eq!(m.tip, None);
        assert_eq!(m.dropout, Some(Dropout::MarkerMissing(MarkerId::new(2, 2))));

        let mut occluded = f.clone();
        occluded.labeled_markers[4].params |= 0x01;
        let m = measurer().measure(&occluded);
        assert_eq!(m.tip, None);
        assert_eq!(
            m.dropout,
            Some(Dropout::MarkerOccluded(MarkerId::new(2, 2)))
        );

        // Accepting model-filled positions is a choice the config can make.
        let mut cfg = MeasureConfig::markers(base_ids(), tip_ids());
        cfg.reject_occluded = false;
        assert!(Measurer::new(cfg).unwrap().measure(&occluded).tip.is_some());

        let mut nan = f;
        nan.labeled_markers[3].position[0] = f32::NAN;
        assert_eq!(measurer().measure(&nan).dropout, Some(Dropout::NonFinite));
    }

    #[test]
    fn a_missing_base_marker_falls_back_to_the_calibrated_base() {
        let pose = Pose::tilted();
        let tip = Vector3::new(-10.0, 20.0, 145.0);
        let f = frame(&pose, tip);
        let mut no_base = f.clone();
        no_base
            .labeled_markers
            .retain(|m| m.id != MarkerId::new(1, 3));

        let live = measurer();
        let m = live.measure(&no_base);
        assert_eq!(
            (m.tip, m.dropout, m.base),
            (None, Some(Dropout::NoBase), BaseUsed::None)
        );

        let mut cal = live.calibration(1).unwrap();
        assert!(cal.add(&f));
        let mut cfg = MeasureConfig::markers(base_ids(), tip_ids());
        cfg.use_calibrated_base = false;
        let fallback = Measurer::new(cfg).unwrap().with_base(cal.finish().unwrap());
        assert_eq!(fallback.measure(&f).base, BaseUsed::Live);
        let m = fallback.measure(&no_base);
        assert_eq!(m.base, BaseUsed::Calibrated);
        assert_relative_eq!(m.tip.unwrap(), tip, epsilon = 2e-3);
    }

    #[test]
    fn calibration_averages_out_base_marker_noise() {
        let pose = Pose::tilted();
        let tip = Vector3::new(0.0, 0.0, 150.0);
        let clean = frame(&pose, tip);
        let m = measurer();
        let mut cal = m.calibration(4).unwrap();
        // Symmetric noise of ±0.3 mm on every base marker: each marker's mean is exact.
        for (k, sign) in [1.0, -1.0, 1.0, -1.0].into_iter().enumerate() {
            let mut f = clean.clone();
            for (i, lm) in f.labeled_markers.iter_mut().take(3).enumerate() {
                let axis = (i + k / 2) % 3;
                lm.position[axis] += (sign * 0.3 / MM_PER_M) as f32;
            }
            // The noisy live frame tilts: the tip moves by a few tenths of a mm.
            let live_tip = m.measure(&f).tip.unwrap();
            assert!((live_tip - tip).norm() > 0.2, "{live_tip}");
            assert!(cal.add(&f));
        }
        assert!(cal.is_complete());
        assert!(
            !cal.add(&clean),
            "frames past the number needed are ignored"
        );
        let calibrated = measurer().with_base(cal.finish().unwrap());
        let mut noisy = clean.clone();
        noisy.labeled_markers[0].position[1] += 0.0004;
        let s = calibrated.measure(&noisy);
        assert_eq!(s.base, BaseUsed::Calibrated);
        assert_relative_eq!(s.tip.unwrap(), tip, epsilon = 2e-3);
    }

    #[test]
    fn incomplete_calibration_and_degenerate_bases_are_errors() {
        let mut cal = measurer().calibration(3).unwrap();
        let mut f = frame(&Pose::tilted(), Vector3::new(0.0, 0.0, 150.0));
        assert!(cal.add(&f));
        f.labeled_markers.remove(0);
        assert!(!cal.add(&f));
        let e = cal.finish().unwrap_err();
        assert_eq!(
            e.to_string(),
            "base calibration: 1 complete frames of the 3 needed"
        );
        assert!(BaseCalibration::new(BaseSource::RigidBody { id: 1 }, 0).is_err());

        let p = Vector3::new(1.0, 2.0, 3.0);
        let collinear = ActuatorFrame::from_base_markers(p, 2.0 * p, 3.0 * p);
        assert!(matches!(collinear, Err(NatNetError::DegenerateBase { .. })));
        assert!(ActuatorFrame::from_base_markers(p, p, p).is_err());
        assert!(ActuatorFrame::from_pose(p, [0.0; 4]).is_none());
    }

    #[test]
    fn swapping_base_markers_2_and_3_flips_z() {
        let pose = Pose::tilted();
        let f = frame(&pose, Vector3::new(0.0, 0.0, 150.0));
        let [a, b, c] = base_ids();
        let swapped = Measurer::new(MeasureConfig::markers([a, c, b], tip_ids())).unwrap();
        assert_relative_eq!(swapped.measure(&f).tip.unwrap().z, -150.0, epsilon = 2e-3);
    }

    fn rigid(id: i32, rot: &Rotation3<f64>, t_mm: Vector3<f64>, valid: bool) -> RigidBody {
        let q = UnitQuaternion::from_rotation_matrix(rot);
        RigidBody {
            id,
            position: [t_mm.x, t_mm.y, t_mm.z].map(|v| (v / MM_PER_M) as f32),
            orientation: [q.i, q.j, q.k, q.w].map(|v| v as f32),
            mean_error: 0.0,
            params: u16::from(valid),
        }
    }

    #[test]
    fn rigid_bodies_as_base_tip_and_handheld() {
        let pose = Pose::tilted();
        let tip_rot = Rotation3::from_euler_angles(0.1, 0.2, 0.3);
        let tip_pivot = Vector3::new(10.0, -5.0, 140.0);
        let offset = Vector3::new(0.0, 0.0, 6.0);
        let mut f = Frame::default();
        f.rigid_bodies.push(rigid(1, &pose.rot, pose.t, true));
        // The tip body's pose in Motive: pose ∘ (tip_rot, tip_pivot).
        f.rigid_bodies.push(rigid(
            2,
            &(pose.rot * tip_rot),
            pose.rot * tip_pivot + pose.t,
            true,
        ));
        f.labeled_markers.push(labeled(
            MarkerId::new(0, 9),
            pose.to_motive_m(&Vector3::new(50.0, 60.0, 70.0)),
        ));
        let cfg = MeasureConfig {
            base: BaseSource::RigidBody { id: 1 },
            tip: PointSource::RigidBody {
                id: 2,
                offset: offset.into(),
            },
            handheld: Some(PointSource::Markers(vec![MarkerId::new(0, 9)])),
            use_calibrated_base: true,
            reject_occluded: true,
        };
        let m = Measurer::new(cfg.clone()).unwrap().measure(&f);
        assert_relative_eq!(m.tip.unwrap(), tip_pivot + tip_rot * offset, epsilon = 2e-3);
        assert_relative_eq!(
            m.handheld.unwrap(),
            Vector3::new(50.0, 60.0, 70.0),
            epsilon = 2e-3
        );

        let mut cal = BaseCalibration::new(cfg.base.clone(), 2).unwrap();
        assert!(cal.add(&f));
        // The same orientation as −q still averages to the same rotation.
        let mut flipped = f.clone();
        flipped.rigid_bodies[0].orientation = flipped.rigid_bodies[0].orientation.map(|v| -v);
        assert!(cal.add(&flipped));
        let base = cal.finish().unwrap();
        assert_relative_eq!(base.rotation(), *pose.rot.matrix(), epsilon = 1e-6);

        let mut lost = f.clone();
        lost.rigid_bodies[1].params = 0;
        let m = Measurer::new(cfg.clone()).unwrap().measure(&lost);
        assert_eq!(m.dropout, Some(Dropout::RigidBodyNotTracked(2)));
        lost.rigid_bodies.remove(1);
        let m = Measurer::new(cfg).unwrap().measure(&lost);
        assert_eq!(m.dropout, Some(Dropout::RigidBodyMissing(2)));
        assert!(
            m.handheld.is_some(),
            "the handheld marker does not need the tip"
        );
    }

    #[test]
    fn bad_configs_are_refused() {
        let [a, b, _] = base_ids();
        assert!(
            MeasureConfig::markers([a, b, a], tip_ids())
                .validate()
                .is_err()
        );
        let mut c = MeasureConfig {
            tip: PointSource::Markers(vec![]),
            ..MeasureConfig::default()
        };
        assert!(Measurer::new(c.clone()).is_err());
        c.tip = PointSource::Markers(vec![a, a]);
        assert!(c.validate().is_err());
        c.tip = PointSource::RigidBody {
            id: 1,
            offset: [f64::NAN, 0.0, 0.0],
        };
        assert!(c.validate().is_err());
    }

    #[test]
    fn config_reads_from_json() {
        let c: MeasureConfig = serde_json::from_str(
            r#"{"base":{"markers":[{"model":1,"marker":1},{"model":1,"marker":2},{"model":1,"marker":3}]},
                "tip":{"rigid_body":{"id":2}},
                "handheld":{"markers":[{"model":0,"marker":9}]}}"#,
        )
        .unwrap();
        assert!(c.use_calibrated_base && c.reject_occluded);
        assert_eq!(
            c.tip,
            PointSource::RigidBody {
                id: 2,
                offset: [0.0; 3]
            }
        );
    }
}
