//! [`Error`]: every way an emulator of softctl-emu fails, as one enum.
//!
//! Each variant displays as one line naming the field, the input line, the step or the
//! operation at fault, and keeps what caused it (an I/O error, a plant's error, a driver's
//! error from softctl-hw) as its [`source`](std::error::Error::source), so a caller can
//! look at the cause instead of parsing text.

use std::io;

use softctl_core::PlantError;
use softctl_hw::natnet::NatNetError;
use softctl_hw::protocol::{Problem, ProtocolError};
use softctl_hw::valvebox::WireError;

/// A failure of an emulator (module docs).
///
/// ```
/// use softctl_emu::valvebox::BoxConfig;
/// let e = BoxConfig { p_max: 300.0, ..BoxConfig::default() }.validate().unwrap_err();
/// assert!(matches!(e, softctl_emu::Error::Config { field: "p_max", .. }));
/// assert_eq!(e.to_string(), "valve-box emulator: `p_max` is 300, must be in (0, 241] kPa");
/// ```
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    // ---- settings
    /// A setting of the valve box, its faults or the rig emulator is out of range.
    #[error("valve-box emulator: `{field}` is {value}, {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// A setting of the NatNet test server is unusable.
    #[error("natnet config: {field}: {reason}")]
    NatNetConfig {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },

    // ---- the valve box
    /// A datagram the emulated valve box refuses (it changes nothing and is not answered).
    #[error(transparent)]
    Wire(#[from] WireError),
    /// The valve-box server's socket or thread failed (bind, address, receive, spawn).
    #[error(transparent)]
    ValveBoxIo(#[from] io::Error),
    /// The valve-box server's thread panicked.
    #[error("the valve-box server thread panicked")]
    ValveBoxPanicked,
    /// The valve-box server was stopped before.
    #[error("the valve-box server was already stopped")]
    ValveBoxStopped,

    // ---- the NatNet test server
    /// A socket or thread of the NatNet test server could not be set up.
    #[error("{op}: {source}")]
    NatNetIo {
        /// The operation (`bind test server command socket`, …).
        op: &'static str,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// What the NatNet test server answers cannot be encoded, or its version is not one of
    /// NatNet 3.0-4.1.
    #[error(transparent)]
    NatNet(#[from] NatNetError),

    // ---- the rig emulator
    /// The rig emulator's NatNet end could not start.
    #[error("rig emulator, NatNet end: {0}")]
    RigNatNet(#[source] Box<Error>),
    /// The rig emulator's valve-box end could not start.
    #[error("rig emulator, valve-box end: {0}")]
    RigValveBox(#[source] Box<Error>),

    // ---- the exec-protocol plant server
    /// An input line is not a valid `step` or `stop` (or its command is out of range).
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// Reading the input failed.
    #[error("could not read input line {line_no}: {source}")]
    Read {
        /// The line being read, 1-based.
        line_no: usize,
        /// The I/O error.
        #[source]
        source: io::Error,
    },
    /// Writing the output failed (the controller went away: broken pipe).
    #[error("could not write to the output: {0}")]
    Write(#[source] io::Error),
    /// The plant's info cannot be announced (non-finite numbers, `dt` not positive, …).
    #[error("the plant's info cannot be sent as a hello: {0}")]
    Info(#[source] Problem),
    /// The plant failed to take a step.
    #[error("plant failed at step {step}: {source}")]
    Plant {
        /// The step, 1-based.
        step: usize,
        /// The plant's error.
        #[source]
        source: PlantError,
    },
    /// The plant returned a measurement that cannot be sent (a non-finite number).
    #[error("plant's measurement at step {step} cannot be sent: {problem}")]
    Measurement {
        /// The step, 1-based.
        step: usize,
        /// What is wrong with it.
        #[source]
        problem: Problem,
    },
    /// The plant failed to stop.
    #[error("plant failed to stop: {0}")]
    Stop(#[source] PlantError),
}
