//! [`NatNetError`]: every way decoding, encoding, the network or a measurement can fail.
//!
//! One line each, naming the message and the payload byte offset (offsets count from the
//! first byte after the 4-byte message header, as the NatNet SDK's unpackers do).

use std::time::Duration;

use super::message::MessageKind;

/// A NatNet failure. Decoding never panics: malformed input always ends here.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NatNetError {
    /// A field ran past the end of the datagram.
    #[error(
        "{message}: truncated at payload byte {offset}: needed {needed} bytes, {available} left"
    )]
    Truncated {
        /// The message being decoded.
        message: MessageKind,
        /// Payload offset of the field.
        offset: usize,
        /// Bytes the field needs.
        needed: usize,
        /// Bytes left at `offset`.
        available: usize,
    },
    /// The header declares a payload length that does not match the datagram.
    #[error(
        "{message}: header declares a {declared}-byte payload, the datagram carries {available}"
    )]
    DeclaredLength {
        /// The message being decoded.
        message: MessageKind,
        /// Payload length from the header (u16).
        declared: usize,
        /// Payload bytes actually present.
        available: usize,
    },
    /// A count or size is negative.
    #[error("{message}: negative count {count} at payload byte {offset}")]
    NegativeCount {
        /// The message being decoded.
        message: MessageKind,
        /// The count as read.
        count: i64,
        /// Payload offset of the count.
        offset: usize,
    },
    /// A count larger than the bytes left could hold (refused before any allocation).
    #[error("{message}: count {count} cannot fit the {available} bytes left")]
    ImplausibleCount {
        /// The message being decoded.
        message: MessageKind,
        /// The count as read.
        count: u64,
        /// Bytes left after the count.
        available: usize,
    },
    /// A NUL-terminated string has no NUL before the end of its field.
    #[error("{message}: unterminated string at payload byte {offset}")]
    Unterminated {
        /// The message being decoded.
        message: MessageKind,
        /// Payload offset where the string starts.
        offset: usize,
    },
    /// A NatNet 4.1 section's byte size disagrees with its entries.
    #[error("{message}: section declares {declared} bytes, its entries take {consumed}")]
    SectionSize {
        /// The message being decoded.
        message: MessageKind,
        /// Size from the section header.
        declared: usize,
        /// Bytes its entries consumed.
        consumed: usize,
    },
    /// Bytes left over after a complete message (strict decoding).
    #[error("{message}: {remaining} unexplained bytes after the last field")]
    TrailingBytes {
        /// The message being decoded.
        message: MessageKind,
        /// Bytes left over.
        remaining: usize,
    },
    /// The frame's end-of-data marker is not 0 (strict decoding).
    #[error("{message}: end-of-data marker is {value}, not 0, at payload byte {offset}")]
    BadTerminator {
        /// The message being decoded.
        message: MessageKind,
        /// The marker as read.
        value: i32,
        /// Its payload offset.
        offset: usize,
    },
    /// The NatNet bitstream version has no layout here (3.0, 3.1, 4.0 and 4.1 do).
    #[error("NatNet {major}.{minor} is not supported (3.0, 3.1, 4.0, 4.1 are)")]
    UnsupportedVersion {
        /// Major version.
        major: u8,
        /// Minor version.
        minor: u8,
    },
    /// A NatNet 3.x/4.0 data description of a type whose extent cannot be known.
    #[error(
        "{message}: data description type {type_id} cannot be skipped in NatNet {major}.{minor}"
    )]
    UnsupportedDataSet {
        /// The message being decoded.
        message: MessageKind,
        /// Data description type id.
        type_id: i32,
        /// Major version.
        major: u8,
        /// Minor version.
        minor: u8,
    },
    /// A field holds a value the layout cannot carry (decoding or encoding).
    #[error("{message}: {field}: {reason}")]
    Invalid {
        /// The message being decoded or encoded.
        message: MessageKind,
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A value is too long for its wire field (encoding).
    #[error("{message}: {field} is {length}, the wire field holds at most {max}")]
    TooLong {
        /// The message being encoded.
        message: MessageKind,
        /// The field.
        field: &'static str,
        /// The offered length or count.
        length: usize,
        /// The largest representable one.
        max: usize,
    },
    /// A datagram of another message type than the one expected.
    #[error("expected {expected}, received {found}")]
    UnexpectedMessage {
        /// What the caller waited for.
        expected: MessageKind,
        /// What arrived.
        found: MessageKind,
    },
    /// Nothing (valid) arrived within the receive timeout.
    #[error("timed out after {} ms waiting for {what}", .waited.as_millis())]
    Timeout {
        /// What was awaited.
        what: MessageKind,
        /// How long.
        waited: Duration,
    },
    /// A socket operation failed.
    #[error("{op}: {source}")]
    Io {
        /// The operation (`bind command socket`, `send NAT_CONNECT`, ...).
        op: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A configuration value is unusable.
    #[error("natnet config: {field}: {reason}")]
    Config {
        /// The configuration field.
        field: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// Base calibration ended before enough frames had all base markers.
    #[error("base calibration: {frames} complete frames of the {needed} needed")]
    CalibrationIncomplete {
        /// Frames with every base marker (or the base rigid body) present.
        frames: usize,
        /// Frames asked for.
        needed: usize,
    },
    /// The three base markers are (nearly) collinear or coincident: no frame.
    #[error("base markers span no plane: |(b2-b1)x(b3-b1)| = {cross_norm_mm2:.3e} mm^2")]
    DegenerateBase {
        /// Norm of the cross product of the two edge vectors, mm².
        cross_norm_mm2: f64,
    },
    /// A marker id written as text is not `MODEL:MARKER` (a rig file's marker lists).
    #[error("`{text}` is not a marker id MODEL:MARKER (e.g. \"2:1\")")]
    MarkerIdSyntax {
        /// The text as written.
        text: String,
    },
    /// A decoder error of a kind this wrapper does not know (the crate may add kinds).
    #[error("{message}: {source}")]
    Other {
        /// The message being decoded or encoded.
        message: MessageKind,
        /// The decoder's own error.
        #[source]
        source: natnet::Error,
    },
}

impl NatNetError {
    /// Maps the `natnet` crate's error for `message` onto ours.
    pub(crate) fn from_crate(message: MessageKind, e: natnet::Error) -> Self {
        use natnet::Error as E;
        match e {
            E::UnexpectedEof {
                offset,
                needed,
                available,
            } => NatNetError::Truncated {
                message,
                offset,
                needed,
                available,
            },
            E::InvalidCount { count, offset } => NatNetError::NegativeCount {
                message,
                count: i64::from(count),
                offset,
            },
            E::ImplausibleCount { count, available } => NatNetError::ImplausibleCount {
                message,
                count: u64::try_from(count).unwrap_or(u64::MAX),
                available,
            },
            E::UnterminatedString { offset } => NatNetError::Unterminated { message, offset },
            E::SectionSizeMismatch { declared, consumed } => NatNetError::SectionSize {
                message,
                declared,
                consumed,
            },
            E::TrailingBytes { remaining } => NatNetError::TrailingBytes { message, remaining },
            E::InvalidTerminator { value, offset } => NatNetError::BadTerminator {
                message,
                value,
                offset,
            },
            E::UnsupportedVersion { major, minor } => {
                NatNetError::UnsupportedVersion { major, minor }
            }
            E::UnsupportedDataSet {
                type_id,
                major,
                minor,
            } => NatNetError::UnsupportedDataSet {
                message,
                type_id,
                major,
                minor,
            },
            E::InvalidValue { field, reason } => NatNetError::Invalid {
                message,
                field,
                reason,
            },
            E::InteriorNul { field, .. } => NatNetError::Invalid {
                message,
                field,
                reason: "contains a NUL byte",
            },
            E::LengthOverflow { field, length, max } => NatNetError::TooLong {
                message,
                field,
                length,
                max,
            },
            E::UnexpectedMessageId { found, expected } => NatNetError::UnexpectedMessage {
                expected: MessageKind::from_id(expected),
                found: MessageKind::from_id(found),
            },
            other => NatNetError::Other {
                message,
                source: other,
            },
        }
    }

    /// Wraps an I/O error with the operation that failed.
    pub(crate) fn io(op: &'static str) -> impl FnOnce(std::io::Error) -> Self {
        move |source| NatNetError::Io { op, source }
    }
}
