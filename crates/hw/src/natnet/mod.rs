//! OptiTrack motion capture over NatNet: the tip measurement of a real rig.
//!
//! Motive streams each camera frame as a NAT_FRAMEOFDATA datagram; softctl turns the
//! three base markers and three tip markers of it into the paper's measurement, the tip
//! position in the actuator frame in mm (docs/conventions.md, "The actuator frame").
//!
//! | module | what |
//! |---|---|
//! | [`message`] | the envelope, [`Decoder`], [`Message`], connect / echo / keep-alive |
//! | [`server_info`] | [`ServerInfo`] (NAT_SERVERINFO) |
//! | [`model_def`] | [`ModelDef`] (NAT_MODELDEF): marker sets, rigid bodies, skeletons |
//! | [`frame`] | [`Frame`] (NAT_FRAMEOFDATA) |
//! | [`client`] | [`NatNetClient`]: unicast with keep-alive, or multicast; frames with a timeout |
//! | [`measure`] | the actuator frame and the tip position from a frame, [`BaseCalibration`] |
//!
//! Versions: NatNet 3.0, 3.1, 4.0 and 4.1 (Motive 2.x and 3.x). The byte layouts are
//! decoded by the `natnet` crate (checked reads, counts capped by the bytes left) and
//! wrapped here in our own types; `docs/natnet.md` gives the layouts and what was checked
//! against the real Motive packets in `shared/natnet/`. Positions in these types are
//! Motive's, in metres; [`measure`] converts to the actuator frame in mm.

pub mod client;
mod cursor;
mod error;
pub mod frame;
pub mod measure;
pub mod message;
pub mod model_def;
pub mod server_info;
mod version;

pub use client::{ClientConfig, ClientStats, NatNetClient, Transport};
pub use error::NatNetError;
pub use frame::{
    Asset, Frame, FrameTiming, LabeledMarker, MarkerId, MarkerSet, RigidBody, Skeleton,
    SkippedSection,
};
pub use measure::{
    ActuatorFrame, BaseCalibration, BaseSource, BaseUsed, Dropout, MeasureConfig, Measurer,
    MocapSample, PointSource,
};
pub use message::{ConnectRequest, Decoder, EchoRequest, EchoResponse, Message, MessageKind};
pub use model_def::{
    DataSet, MarkerSetDef, ModelDef, RigidBodyDef, RigidBodyMarker, SkeletonDef, SkippedDataSet,
};
pub use server_info::ServerInfo;
pub use version::Version;

/// Motive's default command port.
pub const COMMAND_PORT: u16 = 1510;
/// Motive's default data port.
pub const DATA_PORT: u16 = 1511;
/// Motive's default multicast group.
pub const MULTICAST_GROUP: std::net::Ipv4Addr = std::net::Ipv4Addr::new(239, 255, 42, 99);
