//! [`ModelDef`]: NAT_MODELDEF, the data descriptions (what Motive streams and its names).
//!
//! Layout: `i32 count`, then per description `i32 type` (NatNet 4.1: then `i32 byte
//! size`) and its body. Types: 0 marker set, 1 rigid body, 2 skeleton, 3 force plate,
//! 4 device, 5 camera, 6 asset.
//!
//! * marker set: `cstr name`, `i32 n`, `n × cstr marker name`
//! * rigid body: `cstr name`, `i32 id`, `i32 parent id`, `f32[3] offset` (m), then since
//!   NatNet 3.0 `i32 n`, `n × f32[3]` marker positions (m, in the body frame),
//!   `n × i32` required active labels, and since 4.0 `n × cstr` marker names
//! * skeleton: `cstr name`, `i32 id`, `i32 n`, `n ×` rigid body (the bones)
//!
//! Force plates, devices, cameras and assets are skipped: kept opaque
//! ([`SkippedDataSet`]) so that a MODELDEF re-encodes, but not exposed. Their extent is
//! known from their grammar (3.x, 4.0) or from the 4.1 byte size, so skipping is safe.

use super::cursor::{Cursor, Writer};
use super::message::{self, MessageKind};
use super::{NatNetError, Version};

const KIND: MessageKind = MessageKind::ModelDef;

/// A decoded NAT_MODELDEF: the data descriptions in wire order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelDef {
    /// The descriptions, in the order the server sent them.
    pub datasets: Vec<DataSet>,
}

/// One data description.
#[derive(Debug, Clone, PartialEq)]
pub enum DataSet {
    /// Type 0.
    MarkerSet(MarkerSetDef),
    /// Type 1.
    RigidBody(RigidBodyDef),
    /// Type 2.
    Skeleton(SkeletonDef),
    /// Types 3-6 and unknown 4.1 types: skipped, kept for re-encoding.
    Skipped(SkippedDataSet),
}

impl DataSet {
    /// The wire type id (0 marker set, 1 rigid body, 2 skeleton, 3 force plate, 4 device,
    /// 5 camera, 6 asset).
    pub fn type_id(&self) -> i32 {
        match self {
            DataSet::MarkerSet(_) => 0,
            DataSet::RigidBody(_) => 1,
            DataSet::Skeleton(_) => 2,
            DataSet::Skipped(s) => s.type_id(),
        }
    }
}

/// A named marker set and the names of its markers.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MarkerSetDef {
    /// Marker set name (Motive's asset name, or `all`).
    pub name: String,
    /// Its markers' names, in the order frames list their positions.
    pub marker_names: Vec<String>,
}

/// A rigid body description.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigidBodyDef {
    /// Name.
    pub name: String,
    /// Streaming id (frames carry this id, not the name). In a skeleton: the bone id.
    pub id: i32,
    /// Parent id, −1 for none.
    pub parent_id: i32,
    /// Offset from the parent, m.
    pub offset: [f32; 3],
    /// The body's markers (NatNet 3.0 and later).
    pub markers: Vec<RigidBodyMarker>,
}

/// One marker of a rigid body description.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigidBodyMarker {
    /// Position in the rigid body's frame, m.
    pub position: [f32; 3],
    /// Required active label (0: passive marker).
    pub required_label: i32,
    /// Name (NatNet 4.0 and later; `None` before).
    pub name: Option<String>,
}

/// A skeleton description: its bones are rigid bodies.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SkeletonDef {
    /// Name.
    pub name: String,
    /// Streaming id.
    pub id: i32,
    /// Bones.
    pub bones: Vec<RigidBodyDef>,
}

/// A description this module does not expose (force plate, device, camera, asset, or an
/// unknown 4.1 type): only its type id is visible; it re-encodes unchanged.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedDataSet {
    raw: natnet::DataSet,
}

impl SkippedDataSet {
    /// The wire type id.
    pub fn type_id(&self) -> i32 {
        self.raw.type_id()
    }
}

impl ModelDef {
    /// Decodes a payload (after the header) of bitstream `version`; `strict` refuses
    /// trailing bytes.
    pub fn from_payload(
        payload: &[u8],
        version: Version,
        strict: bool,
    ) -> Result<ModelDef, NatNetError> {
        version.check_supported()?;
        let policy = if strict {
            natnet::ParsePolicy::Strict
        } else {
            natnet::ParsePolicy::Compatible
        };
        let m = natnet::ModelDef::parse_payload_with_policy(payload, version.to_natnet(), policy)
            .map_err(|e| NatNetError::from_crate(KIND, e))?;
        let datasets = m
            .datasets
            .into_iter()
            .map(|d| DataSet::from_crate(d, version))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(ModelDef { datasets })
    }

    /// Decodes a whole datagram (strict).
    pub fn from_datagram(datagram: &[u8], version: Version) -> Result<ModelDef, NatNetError> {
        match message::split(datagram, true)? {
            (MessageKind::ModelDef, payload) => ModelDef::from_payload(payload, version, true),
            (found, _) => Err(NatNetError::UnexpectedMessage {
                expected: KIND,
                found,
            }),
        }
    }

    /// Encodes the payload in the layout of `version`. Marker names are written from
    /// NatNet 4.0 on (an empty name for `None`) and dropped before.
    pub fn to_payload(&self, version: Version) -> Result<Vec<u8>, NatNetError> {
        version.check_supported()?;
        let datasets = self
            .datasets
            .iter()
            .map(|d| d.to_crate(version))
            .collect::<Result<Vec<_>, _>>()?;
        natnet::ModelDef { datasets }
            .to_payload(version.to_natnet())
            .map_err(|e| NatNetError::from_crate(KIND, e))
    }

    /// Encodes the whole datagram.
    ///
    /// ```
    /// use softctl_hw::natnet::{DataSet, MarkerSetDef, ModelDef, Version};
    /// let m = ModelDef {
    ///     datasets: vec![DataSet::MarkerSet(MarkerSetDef {
    ///         name: "base".into(),
    ///         marker_names: vec!["b1".into(), "b2".into(), "b3".into()],
    ///     })],
    /// };
    /// let wire = m.to_datagram(Version::V4_1).unwrap();
    /// assert_eq!(ModelDef::from_datagram(&wire, Version::V4_1).unwrap(), m);
    /// ```
    pub fn to_datagram(&self, version: Version) -> Result<Vec<u8>, NatNetError> {
        message::frame_datagram(KIND, &self.to_payload(version)?)
    }

    /// The rigid body descriptions (top level, not skeleton bones).
    pub fn rigid_bodies(&self) -> impl Iterator<Item = &RigidBodyDef> {
        self.datasets.iter().filter_map(|d| match d {
            DataSet::RigidBody(r) => Some(r),
            _ => None,
        })
    }

    /// The marker set descriptions.
    pub fn marker_sets(&self) -> impl Iterator<Item = &MarkerSetDef> {
        self.datasets.iter().filter_map(|d| match d {
            DataSet::MarkerSet(m) => Some(m),
            _ => None,
        })
    }

    /// The skeleton descriptions.
    pub fn skeletons(&self) -> impl Iterator<Item = &SkeletonDef> {
        self.datasets.iter().filter_map(|d| match d {
            DataSet::Skeleton(s) => Some(s),
            _ => None,
        })
    }

    /// The rigid body with streaming id `id`.
    pub fn rigid_body(&self, id: i32) -> Option<&RigidBodyDef> {
        self.rigid_bodies().find(|r| r.id == id)
    }

    /// The rigid body named `name`.
    pub fn rigid_body_named(&self, name: &str) -> Option<&RigidBodyDef> {
        self.rigid_bodies().find(|r| r.name == name)
    }

    /// The marker set named `name`.
    pub fn marker_set(&self, name: &str) -> Option<&MarkerSetDef> {
        self.marker_sets().find(|m| m.name == name)
    }
}

impl DataSet {
    fn from_crate(d: natnet::DataSet, version: Version) -> Result<DataSet, NatNetError> {
        Ok(match d {
            natnet::DataSet::MarkerSet(m) => DataSet::MarkerSet(MarkerSetDef {
                name: m.name,
                marker_names: m.marker_names,
            }),
            natnet::DataSet::RigidBody(r) => DataSet::RigidBody(rigid_body_from_crate(r, version)?),
            natnet::DataSet::Skeleton(s) => DataSet::Skeleton(SkeletonDef {
                name: s.name,
                id: s.id,
                bones: s
                    .rigid_bodies
                    .into_iter()
                    .map(|b| rigid_body_from_crate(b, version))
                    .collect::<Result<Vec<_>, _>>()?,
            }),
            raw => DataSet::Skipped(SkippedDataSet { raw }),
        })
    }

    fn to_crate(&self, version: Version) -> Result<natnet::DataSet, NatNetError> {
        Ok(match self {
            DataSet::MarkerSet(m) => natnet::DataSet::MarkerSet(natnet::MarkerSetDef {
                name: m.name.clone(),
                marker_names: m.marker_names.clone(),
            }),
            DataSet::RigidBody(r) => natnet::DataSet::RigidBody(rigid_body_to_crate(r, version)?),
            DataSet::Skeleton(s) => natnet::DataSet::Skeleton(natnet::SkeletonDef {
                name: s.name.clone(),
                id: s.id,
                rigid_bodies: s
                    .bones
                    .iter()
                    .map(|b| rigid_body_to_crate(b, version))
                    .collect::<Result<Vec<_>, _>>()?,
            }),
            DataSet::Skipped(s) => s.raw.clone(),
        })
    }
}

/// Marker names in rigid body descriptions from NatNet 4.0 on.
fn has_marker_names(version: Version) -> bool {
    version.major >= 4
}

/// Decodes the marker list the crate keeps as raw bytes (its `tail`). A NatNet 4.1 tail
/// may carry a suffix the SDK does not describe; it is ignored (and not re-encoded).
fn rigid_body_from_crate(
    r: natnet::RigidBodyDef,
    version: Version,
) -> Result<RigidBodyDef, NatNetError> {
    let names = has_marker_names(version);
    let mut c = Cursor::new(&r.tail, KIND);
    let n = c.count(if names { 17 } else { 16 })?;
    let mut markers = Vec::with_capacity(n);
    for _ in 0..n {
        markers.push(RigidBodyMarker {
            position: c.vec3()?,
            required_label: 0,
            name: None,
        });
    }
    for m in &mut markers {
        m.required_label = c.i32()?;
    }
    if names {
        for m in &mut markers {
            m.name = Some(c.cstr()?);
        }
    }
    Ok(RigidBodyDef {
        name: r.name,
        id: r.id,
        parent_id: r.parent_id,
        offset: r.offset,
        markers,
    })
}

fn rigid_body_to_crate(
    r: &RigidBodyDef,
    version: Version,
) -> Result<natnet::RigidBodyDef, NatNetError> {
    let mut w = Writer::new();
    let n = i32::try_from(r.markers.len()).map_err(|_| NatNetError::TooLong {
        message: KIND,
        field: "rigid body marker count",
        length: r.markers.len(),
        max: i32::MAX as usize,
    })?;
    w.i32(n);
    for m in &r.markers {
        w.vec3(m.position);
    }
    for m in &r.markers {
        w.i32(m.required_label);
    }
    if has_marker_names(version) {
        for m in &r.markers {
            w.cstr(
                m.name.as_deref().unwrap_or_default(),
                KIND,
                "rigid body marker name",
            )?;
        }
    }
    Ok(natnet::RigidBodyDef {
        name: r.name.clone(),
        id: r.id,
        parent_id: r.parent_id,
        offset: r.offset,
        tail: w.into_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body(id: i32, names: bool) -> RigidBodyDef {
        RigidBodyDef {
            name: format!("body{id}"),
            id,
            parent_id: -1,
            offset: [0.0, 0.1, 0.2],
            markers: (0..3)
                .map(|k| RigidBodyMarker {
                    position: [k as f32 * 0.01, 0.02, -0.03],
                    required_label: k,
                    name: names.then(|| format!("m{k}")),
                })
                .collect(),
        }
    }

    fn model(names: bool) -> ModelDef {
        ModelDef {
            datasets: vec![
                DataSet::MarkerSet(MarkerSetDef {
                    name: "tip".into(),
                    marker_names: vec!["t1".into(), "t2".into(), "t3".into()],
                }),
                DataSet::RigidBody(body(1, names)),
                DataSet::Skeleton(SkeletonDef {
                    name: "arm".into(),
                    id: 4,
                    bones: vec![body(1, names), body(2, names)],
                }),
            ],
        }
    }

    #[test]
    fn round_trip_in_every_layout() {
        for v in [Version::V3_0, Version::V3_1] {
            let m = model(false);
            let wire = m.to_datagram(v).unwrap();
            assert_eq!(ModelDef::from_datagram(&wire, v).unwrap(), m);
        }
        for v in [Version::V4_0, Version::V4_1] {
            let m = model(true);
            let wire = m.to_datagram(v).unwrap();
            assert_eq!(ModelDef::from_datagram(&wire, v).unwrap(), m);
        }
        let m = model(true);
        assert_eq!(m.skeletons().next().unwrap().bones.len(), 2);
        assert_eq!(m.rigid_body(1).unwrap().name, "body1");
        assert!(
            m.rigid_body(2).is_none(),
            "bones are not top-level rigid bodies"
        );
        assert_eq!(m.marker_set("tip").unwrap().marker_names.len(), 3);
    }

    #[test]
    fn names_with_nul_are_refused() {
        let mut m = model(true);
        if let DataSet::RigidBody(r) = &mut m.datasets[1] {
            r.markers[0].name = Some("a\0b".into());
        }
        let e = m.to_datagram(Version::V4_1).unwrap_err();
        assert_eq!(
            e.to_string(),
            "NAT_MODELDEF: rigid body marker name: contains a NUL byte"
        );
    }

    #[test]
    fn hostile_marker_counts_are_refused() {
        // A rigid body claiming 2^31 − 1 markers in a 4.1 MODELDEF.
        let mut w = Writer::new();
        w.i32(1); // one description
        w.i32(1); // rigid body
        let mut body = Writer::new();
        body.cstr("rb", KIND, "name").unwrap();
        body.i32(1);
        body.i32(-1);
        body.vec3([0.0; 3]);
        body.i32(i32::MAX);
        let body = body.into_vec();
        w.i32(i32::try_from(body.len()).unwrap());
        w.bytes(&body);
        let e = ModelDef::from_payload(&w.into_vec(), Version::V4_1, true).unwrap_err();
        assert!(
            e.to_string().starts_with("NAT_MODELDEF: count 2147483647"),
            "{e}"
        );
    }
}
