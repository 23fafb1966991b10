//! [`Frame`]: NAT_FRAMEOFDATA, one motion-capture frame.
//!
//! Layout (NatNet 3.0-4.1; all little-endian; positions in metres in Motive's frame).
//! Every section is `i32 count`, then from NatNet 4.1 on `i32 byte size`, then the
//! entries (`UnpackDataSize` in the SDK's `PacketClient.cpp`):
//!
//! ```text
//! i32 frame number
//! marker sets     : cstr name, i32 n, n × f32[3]
//! other markers   : f32[3]                                 (unlabeled, legacy)
//! rigid bodies    : i32 id, f32[3] pos, f32[4] quat (x,y,z,w), f32 mean error, i16 params
//! skeletons       : i32 id, i32 n, n × rigid body
//! assets          : i32 id, i32 n, n × rigid body, i32 m, m × labeled marker   (4.1 only)
//! labeled markers : i32 id (model << 16 | marker), f32[3] pos, f32 size, i16 params,
//!                   f32 residual
//! force plates    : i32 id, i32 channels, per channel i32 n, n × f32   (skipped)
//! devices         : same as force plates                                (skipped)
//! u32 timecode, u32 timecode subframe, f64 timestamp (s),
//! u64 camera mid-exposure, u64 camera data received, u64 transmit (server ticks)
//! u32 precision timestamp s, u32 fractional                            (4.1 only)
//! i16 frame params, i32 end-of-data (0)
//! ```
//!
//! Since NatNet 3.0 a rigid body carries no marker list in frames (it moved to the
//! MODELDEF). Counts are bounded by the bytes left before anything is allocated.

use super::message::{self, MessageKind};
use super::{NatNetError, ServerInfo, Version};

const KIND: MessageKind = MessageKind::FrameOfData;

/// One decoded NAT_FRAMEOFDATA.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Frame number (Motive's FrameID).
    pub frame_number: i32,
    /// Marker sets with their marker positions (same order as the MODELDEF names).
    pub marker_sets: Vec<MarkerSet>,
    /// Unlabeled ("other") markers, m.
    pub other_markers: Vec<[f32; 3]>,
    /// Rigid bodies.
    pub rigid_bodies: Vec<RigidBody>,
    /// Skeletons.
    pub skeletons: Vec<Skeleton>,
    /// Assets (NatNet 4.1 only; empty before).
    pub assets: Vec<Asset>,
    /// Labeled markers (includes markers of rigid bodies and unlabeled markers with a
    /// temporary id; see [`LabeledMarker::unlabeled`]).
    pub labeled_markers: Vec<LabeledMarker>,
    /// Force plates: skipped, kept for re-encoding.
    pub force_plates: SkippedSection,
    /// Devices: skipped, kept for re-encoding.
    pub devices: SkippedSection,
    /// Timecode and timestamps.
    pub timing: FrameTiming,
    /// Frame parameters: bit 0 recording, bit 1 tracked models changed.
    pub params: u16,
}

/// A marker set's positions in one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerSet {
    /// Marker set name.
    pub name: String,
    /// Marker positions, m, in the order of the MODELDEF's marker names.
    pub markers: Vec<[f32; 3]>,
}

/// A rigid body's pose in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigidBody {
    /// Streaming id (see [`super::RigidBodyDef::id`]).
    pub id: i32,
    /// Position of its pivot, m.
    pub position: [f32; 3],
    /// Orientation quaternion `[x, y, z, w]`.
    pub orientation: [f32; 4],
    /// Mean marker error, m.
    pub mean_error: f32,
    /// Parameters: bit 0 tracking valid.
    pub params: u16,
}

impl RigidBody {
    /// Motive tracked the body in this frame (params bit 0).
    pub fn tracking_valid(&self) -> bool {
        self.params & 0x01 != 0
    }
}

/// A skeleton's bones in one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Skeleton {
    /// Skeleton id.
    pub id: i32,
    /// Bone poses (bone ids are `skeleton id << 16 | bone id` on the wire, kept as is).
    pub bones: Vec<RigidBody>,
}

/// An asset (NatNet 4.1, e.g. a trained marker set) in one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Asset {
    /// Asset id.
    pub id: i32,
    /// Its rigid bodies.
    pub rigid_bodies: Vec<RigidBody>,
    /// Its markers.
    pub markers: Vec<LabeledMarker>,
}

/// The id of a labeled marker: the model (rigid body, asset; 0 for none) and the marker
/// within it. On the wire one `i32`, `model << 16 | marker`.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Default,
    serde::Serialize,
    serde::Deserialize,
)]
pub struct MarkerId {
    /// Model id (SampleClient's `ModelID`), the high 16 bits, signed.
    pub model: i16,
    /// Marker id within the model (SampleClient's `MarkerID`), the low 16 bits.
    pub marker: u16,
}

impl MarkerId {
    /// The marker `marker` of model `model`.
    pub const fn new(model: i16, marker: u16) -> MarkerId {
        MarkerId { model, marker }
    }

    /// Splits a wire id.
    ///
    /// ```
    /// use softctl_hw::natnet::MarkerId;
    /// let id = MarkerId::from_raw(131073);
    /// assert_eq!(id, MarkerId::new(2, 1));
    /// assert_eq!(id.raw(), 131073);
    /// ```
    pub const fn from_raw(raw: i32) -> MarkerId {
        // An arithmetic shift by 16 leaves a value in i16 range, and the mask one in u16
        // range, so both casts are exact.
        MarkerId {
            model: (raw >> 16) as i16,
            marker: (raw & 0xffff) as u16,
        }
    }

    /// The wire id.
    pub const fn raw(self) -> i32 {
        ((self.model as i32) << 16) | self.marker as i32
    }
}

impl std::fmt::Display for MarkerId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.model, self.marker)
    }
}

/// A labeled marker in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LabeledMarker {
    /// Model and marker id.
    pub id: MarkerId,
    /// Position, m.
    pub position: [f32; 3],
    /// Diameter, m.
    pub size: f32,
    /// Parameters: see the accessors.
    pub params: u16,
    /// Residual, m.
    pub residual: f32,
}

impl LabeledMarker {
    /// Bit 0: not seen by the cameras this frame; the position is a model fill.
    pub fn occluded(&self) -> bool {
        self.params & 0x01 != 0
    }
    /// Bit 1: the position was solved from the point cloud.
    pub fn point_cloud_solved(&self) -> bool {
        self.params & 0x02 != 0
    }
    /// Bit 2: the position was solved from the model.
    pub fn model_solved(&self) -> bool {
        self.params & 0x04 != 0
    }
    /// Bit 3: the marker belongs to a model.
    pub fn has_model(&self) -> bool {
        self.params & 0x08 != 0
    }
    /// Bit 4: an unlabeled marker (its id is temporary).
    pub fn unlabeled(&self) -> bool {
        self.params & 0x10 != 0
    }
    /// Bit 5: an active marker.
    pub fn active(&self) -> bool {
        self.params & 0x20 != 0
    }
}

/// Timecode and timestamps of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameTiming {
    /// SMPTE timecode, packed `hh << 24 | mm << 16 | ss << 8 | ff`.
    pub timecode: u32,
    /// Timecode subframe.
    pub timecode_subframe: u32,
    /// Motive's software timestamp, s.
    pub timestamp: f64,
    /// Camera mid-exposure, server ticks.
    pub camera_mid_exposure: u64,
    /// Camera data received by Motive, server ticks.
    pub camera_data_received: u64,
    /// Frame transmitted, server ticks.
    pub transmit: u64,
    /// Precision (PTP) timestamp, s (NatNet 4.1; 0 before).
    pub precision_timestamp_secs: u32,
    /// Precision timestamp, fractional part (NatNet 4.1; 0 before).
    pub precision_timestamp_fractional_secs: u32,
}

impl FrameTiming {
    /// The timecode as SampleClient prints it: `hh:mm:ss:ff.sub`, zero padded
    /// (`00:00:00:00.0` when Motive has no timecode source).
    pub fn timecode_string(&self) -> String {
        let t = self.timecode;
        format!(
            "{:02}:{:02}:{:02}:{:02}.{}",
            (t >> 24) & 0xff,
            (t >> 16) & 0xff,
            (t >> 8) & 0xff,
            t & 0xff,
            self.timecode_subframe
        )
    }

    /// Motive's processing time: transmit − camera data received, s (SampleClient's
    /// "Software latency"). `None` if the clock frequency is 0 or the stamps go backwards.
    pub fn software_latency(&self, server: &ServerInfo) -> Option<f64> {
        server.ticks_to_seconds(self.transmit.checked_sub(self.camera_data_received)?)
    }

    /// Mid-exposure to transmit, s (SampleClient's "System latency").
    pub fn system_latency(&self, server: &ServerInfo) -> Option<f64> {
        server.ticks_to_seconds(self.transmit.checked_sub(self.camera_mid_exposure)?)
    }
}

/// A frame section this module skips (force plates, devices): its count is visible, its
/// bytes re-encode unchanged.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SkippedSection {
    count: i32,
    bytes: Vec<u8>,
}

impl SkippedSection {
    /// Number of entries.
    pub fn count(&self) -> i32 {
        self.count
    }

    fn from_crate(s: natnet::RawSection) -> SkippedSection {
        SkippedSection {
            count: s.count,
            bytes: s.payload,
        }
    }

    fn to_crate(&self) -> natnet::RawSection {
        natnet::RawSection {
            count: self.count,
            payload: self.bytes.clone(),
        }
    }
}

impl Frame {
    /// Decodes a payload (after the header) of bitstream `version`; `strict` refuses
    /// trailing bytes and a non-zero end-of-data marker.
    pub fn from_payload(
        payload: &[u8],
        version: Version,
        strict: bool,
    ) -> Result<Frame, NatNetError> {
        version.check_supported()?;
        let policy = if strict {
            natnet::ParsePolicy::Strict
        } else {
            natnet::ParsePolicy::Compatible
        };
        let err = |e| NatNetError::from_crate(KIND, e);
        let f =
            natnet::FrameOfData::parse_payload_with_policy(payload, version.to_natnet(), policy)
                .map_err(err)?;
        let skeletons = f
            .decode_skeletons()
            .map_err(err)?
            .into_iter()
            .map(|s| Skeleton {
                id: s.id,
                bones: s.rigid_bodies.iter().map(rigid_body_from_crate).collect(),
            })
            .collect();
        let assets = f
            .decode_assets()
            .map_err(err)?
            .into_iter()
            .map(|a| Asset {
                id: a.id,
                rigid_bodies: a.rigid_bodies.iter().map(rigid_body_from_crate).collect(),
                markers: a.markers.iter().map(labeled_from_crate).collect(),
            })
            .collect();
        let t = f.timing;
        Ok(Frame {
            frame_number: f.frame_number,
            marker_sets: f
                .marker_sets
                .into_iter()
                .map(|m| MarkerSet {
                    name: m.name,
                    markers: m.markers,
                })
                .collect(),
            other_markers: f.other_markers,
            rigid_bodies: f.rigid_bodies.iter().map(rigid_body_from_crate).collect(),
            skeletons,
            assets,
            labeled_markers: f.labeled_markers.iter().map(labeled_from_crate).collect(),
            force_plates: SkippedSection::from_crate(f.force_plates),
            devices: SkippedSection::from_crate(f.devices),
            timing: FrameTiming {
                timecode: t.timecode,
                timecode_subframe: t.timecode_subframe,
                timestamp: t.timestamp,
                camera_mid_exposure: t.camera_mid_exposure,
                camera_data_received: t.camera_data_received,
                transmit: t.transmit,
                precision_timestamp_secs: t.precision_timestamp_secs,
                precision_timestamp_fractional_secs: t.precision_timestamp_fractional_secs,
            },
            params: f.params,
        })
    }

    /// Decodes a whole datagram (strict).
    pub fn from_datagram(datagram: &[u8], version: Version) -> Result<Frame, NatNetError> {
        match message::split(datagram, true)? {
            (MessageKind::FrameOfData, payload) => Frame::from_payload(payload, version, true),
            (found, _) => Err(NatNetError::UnexpectedMessage {
                expected: KIND,
                found,
            }),
        }
    }

    /// Encodes the payload in the layout of `version`. Assets and precision timestamps
    /// exist only in 4.1: a frame that has them is refused for older versions.
    pub fn to_payload(&self, version: Version) -> Result<Vec<u8>, NatNetError> {
        version.check_supported()?;
        let err = |e| NatNetError::from_crate(KIND, e);
        let skeletons: Vec<natnet::Skeleton> = self
            .skeletons
            .iter()
            .map(|s| natnet::Skeleton {
                id: s.id,
                rigid_bodies: s.bones.iter().map(rigid_body_to_crate).collect(),
            })
            .collect();
        let assets: Vec<natnet::Asset> = self
            .assets
            .iter()
            .map(|a| natnet::Asset {
                id: a.id,
                rigid_bodies: a.rigid_bodies.iter().map(rigid_body_to_crate).collect(),
                markers: a.markers.iter().map(labeled_to_crate).collect(),
            })
            .collect();
        let t = self.timing;
        let f = natnet::FrameOfData {
            frame_number: self.frame_number,
            marker_sets: self
                .marker_sets
                .iter()
                .map(|m| natnet::MarkerSet {
                    name: m.name.clone(),
                    markers: m.markers.clone(),
                })
                .collect(),
            other_markers: self.other_markers.clone(),
            rigid_bodies: self.rigid_bodies.iter().map(rigid_body_to_crate).collect(),
            skeletons: natnet::RawSection::from_skeletons(&skeletons).map_err(err)?,
            assets: natnet::RawSection::from_assets(&assets).map_err(err)?,
            labeled_markers: self.labeled_markers.iter().map(labeled_to_crate).collect(),
            force_plates: self.force_plates.to_crate(),
            devices: self.devices.to_crate(),
            timing: natnet::FrameTiming {
                timecode: t.timecode,
                timecode_subframe: t.timecode_subframe,
                timestamp: t.timestamp,
                camera_mid_exposure: t.camera_mid_exposure,
                camera_data_received: t.camera_data_received,
                transmit: t.transmit,
                precision_timestamp_secs: t.precision_timestamp_secs,
                precision_timestamp_fractional_secs: t.precision_timestamp_fractional_secs,
            },
            params: self.params,
        };
        f.to_payload(version.to_natnet()).map_err(err)
    }

    /// Encodes the whole datagram.
    ///
    /// ```
    /// use softctl_hw::natnet::{Frame, LabeledMarker, MarkerId, Version};
    /// let mut f = Frame { frame_number: 42, ..Frame::default() };
    /// f.labeled_markers.push(LabeledMarker {
    ///     id: MarkerId::new(1, 3),
    ///     position: [0.1, 0.2, 0.3],
    ///     ..LabeledMarker::default()
    /// });
    /// for v in [Version::V3_0, Version::V4_1] {
    ///     let wire = f.to_datagram(v).unwrap();
    ///     assert_eq!(Frame::from_datagram(&wire, v).unwrap(), f);
    /// }
    /// ```
    pub fn to_datagram(&self, version: Version) -> Result<Vec<u8>, NatNetError> {
        message::frame_datagram(KIND, &self.to_payload(version)?)
    }

    /// The labeled marker `id`, if present in this frame.
    pub fn labeled_marker(&self, id: MarkerId) -> Option<&LabeledMarker> {
        self.labeled_markers.iter().find(|m| m.id == id)
    }

    /// The rigid body `id`, if present in this frame.
    pub fn rigid_body(&self, id: i32) -> Option<&RigidBody> {
        self.rigid_bodies.iter().find(|r| r.id == id)
    }

    /// The marker set named `name`, if present.
    pub fn marker_set(&self, name: &str) -> Option<&MarkerSet> {
        self.marker_sets.iter().find(|m| m.name == name)
    }

    /// Motive was recording (params bit 0).
    pub fn is_recording(&self) -> bool {
        self.params & 0x01 != 0
    }

    /// The list of tracked models changed: fetch the MODELDEF again (params bit 1).
    pub fn tracked_models_changed(&self) -> bool {
        self.params & 0x02 != 0
    }
}

fn rigid_body_from_crate(r: &natnet::RigidBody) -> RigidBody {
    RigidBody {
        id: r.id,
        position: r.position,
        orientation: r.orientation,
        mean_error: r.mean_marker_error,
        params: r.params,
    }
}

fn rigid_body_to_crate(r: &RigidBody) -> natnet::RigidBody {
    natnet::RigidBody {
        id: r.id,
        position: r.position,
        orientation: r.orientation,
        mean_marker_error: r.mean_error,
        params: r.params,
    }
}

fn labeled_from_crate(m: &natnet::LabeledMarker) -> LabeledMarker {
    LabeledMarker {
        id: MarkerId::from_raw(m.id),
        position: m.position,
        size: m.size,
        params: m.params,
        residual: m.residual,
    }
}

fn labeled_to_crate(m: &LabeledMarker) -> natnet::LabeledMarker {
    natnet::LabeledMarker {
        id: m.id.raw(),
        position: m.position,
        size: m.size,
        params: m.params,
        residual: m.residual,
    }
}
