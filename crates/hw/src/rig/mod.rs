//! A real rig as a [`softctl_core::Plant`]: OptiTrack motion capture (NatNet) as the
//! source, the valve box (`docs/valvebox.md`) as the sink, on the mocap clock
//! (`docs/rig.md`).
//!
//! | module | what |
//! |---|---|
//! | [`config`] | the rig file of `--plant rig:CONFIG.toml`: [`RigConfig`], strict parsing and validation |
//! | [`plant`] | [`RigPlant`]: start-up (connect, model definitions, marker check, base calibration) and the step |
//!
//! One step ([`RigPlant`]'s `step`): send the set-point to the box (ARM), wait for the next
//! *new* NatNet frame, measure the tip in the actuator frame (mm) and ask the box for its
//! pressures. So the loop runs at the rate frames arrive, and the measurement answering a
//! command is the first frame exposed after the command was sent.

pub mod config;
pub mod plant;

pub use config::{Limits, NatNetConfig, RigConfig, TransportKind, ValveBoxConfig, parse_marker_id};
pub use plant::{RigPlant, RigStats};

use std::net::SocketAddr;

use crate::natnet::NatNetError;
use crate::valvebox::LinkError;

/// Why a rig could not start. Each displays as one line; configuration problems name the
/// file and the field.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// A value in the rig file is wrong.
    #[error("{file}: {field}: {reason}")]
    Config {
        /// The rig file (as given).
        file: String,
        /// The field, `table.key`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The rig file's `[natnet]` markers make no measurement.
    #[error("{file}: natnet: {source}")]
    Measure {
        /// The rig file (as given).
        file: String,
        /// Why the measurement cannot be built.
        #[source]
        source: NatNetError,
    },
    /// A configured marker or rigid body is not in Motive's stream.
    #[error(
        "{file}: {field}: {what} {id} is not in Motive's model definitions ({known}) nor in the {frames} frames received"
    )]
    Missing {
        /// The rig file.
        file: String,
        /// The field naming it.
        field: &'static str,
        /// "marker" or "rigid body".
        what: &'static str,
        /// The id as written in the file.
        id: String,
        /// What the model definitions hold.
        known: String,
        /// Frames looked at.
        frames: usize,
    },
    /// Motion capture failed at start.
    #[error("NatNet server {server}: {op}: {source}")]
    NatNet {
        /// Motive's command address.
        server: SocketAddr,
        /// What was being done.
        op: &'static str,
        /// Why.
        #[source]
        source: NatNetError,
    },
    /// Motive's frames do not fit the configured period.
    #[error("NatNet server {server}: {reason}")]
    FrameRate {
        /// Motive's command address.
        server: SocketAddr,
        /// What is wrong (measured period, dt).
        reason: String,
    },
    /// The base calibration did not get enough frames with every base marker.
    #[error(
        "NatNet server {server}: base calibration got {frames} of the {needed} frames with every base marker in {seconds:.1} s (are the base markers visible?)"
    )]
    Calibration {
        /// Motive's command address.
        server: SocketAddr,
        /// Frames with every base marker.
        frames: usize,
        /// Frames needed (`natnet.calibration_frames`).
        needed: usize,
        /// How long it tried, s.
        seconds: f64,
    },
    /// The valve box did not answer or refused at start.
    #[error("valve box {addr}: {source}")]
    Link {
        /// The box.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: LinkError,
    },
    /// The valve box has another channel count than the rig file's `channels`.
    #[error(
        "{file}: channels: {configured}, but the valve box {addr} has {found} pressure channels (nothing was commanded; set `channels = {found}` if that is the actuator)"
    )]
    Channels {
        /// The rig file.
        file: String,
        /// The rig file's count.
        configured: usize,
        /// The box.
        addr: SocketAddr,
        /// The box's count (its hello).
        found: usize,
    },
    /// The valve box answered but cannot be used.
    #[error("valve box {addr}: {reason}")]
    Box {
        /// The box.
        addr: SocketAddr,
        /// Its state and what to do.
        reason: String,
    },
}
