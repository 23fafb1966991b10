//! [`Error`]: every way softctl-hw fails, as one type.
//!
//! Each module speaks its own error vocabulary, precise to what it does: a
//! [`ProtocolError`] names the exec-protocol line and quotes it, a [`WireError`] the
//! valve-box datagram field, a [`LinkError`] the box and the command, a [`NatNetError`] the
//! NatNet message and the payload byte, a [`RigError`] the rig file and its field. The
//! module functions return those (a caller that decodes a datagram wants the datagram's
//! error, not the crate's); [`Error`] wraps each of them whole, so a caller that drives
//! several modules has one type to `?` into, and the message and the cause chain
//! ([`std::error::Error::source`]) are those of the wrapped error, unchanged.
//!
//! The plants ([`ExecPlant`](crate::ExecPlant), [`RigPlant`](crate::RigPlant)) step and
//! stop through [`softctl_core::Plant`], so those errors are the core's [`PlantError`].

use softctl_core::PlantError;

use crate::natnet::NatNetError;
use crate::protocol::{Problem, ProtocolError};
use crate::rig::RigError;
use crate::valvebox::{LinkError, WireError};

/// A failure of softctl-hw: one of its modules' errors, wrapped whole (module docs).
///
/// ```
/// use softctl_hw::valvebox::Status;
/// fn status(bytes: &[u8]) -> Result<Status, softctl_hw::Error> {
///     Ok(Status::decode(bytes)?)
/// }
/// let e = status(b"VS").unwrap_err();
/// assert!(matches!(e, softctl_hw::Error::Wire(_)));
/// assert_eq!(e.to_string(), "status datagram is 2 bytes, expected 52");
/// ```
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A line of the exec protocol broke it ([`crate::protocol`]): which line, what it said.
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// A message that cannot be written, or a line that does not parse, before a line
    /// number is known ([`crate::protocol::parse_line`], [`crate::protocol::Message::to_line`]).
    #[error(transparent)]
    Message(#[from] Problem),
    /// A valve-box datagram that does not decode, or a message that cannot be encoded
    /// ([`crate::valvebox`]).
    #[error(transparent)]
    Wire(#[from] WireError),
    /// The valve-box link: a configuration, a timeout, a socket ([`crate::ValveLink`]).
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Motion capture: decoding, encoding, the client, the measurement ([`crate::natnet`]).
    #[error(transparent)]
    NatNet(#[from] NatNetError),
    /// A rig that cannot start, or a rig file that is wrong ([`crate::rig`]).
    #[error(transparent)]
    Rig(#[from] RigError),
    /// A plant of this crate failed to start, step or stop ([`crate::ExecPlant::spawn`],
    /// [`softctl_core::Plant`]).
    #[error(transparent)]
    Plant(#[from] PlantError),
}
