//! The valve-box link: the binary UDP protocol between the controller and the box that
//! drives the n = 1..=8 proportional valves of the actuator (three on the paper's), and
//! [`ValveLink`], the controller's side of it. `docs/valvebox.md` is the same protocol
//! written for the firmware side, with what the box must do.
//!
//! One datagram each way per control step, little-endian, CRC-32 last. Two layouts, one per
//! channel count, so that each count has exactly one encoding:
//!
//! - **version 1**: three channels, fixed lengths (32 and 52 bytes): the original protocol,
//!   unchanged byte for byte, so a box that speaks only it keeps working;
//! - **version 2**: any other count n in 1..=8, carried in a `channels` byte of the header;
//!   the lengths follow n ([`command_len`], [`status_len`]).
//!
//! **Command, version 1** (controller → box), [`COMMAND_LEN`] = 32 bytes:
//!
//! | offset | size | field | type | meaning |
//! |---|---|---|---|---|
//! | 0 | 2 | `magic` | `b"VC"` | [`COMMAND_MAGIC`] |
//! | 2 | 1 | `version` | u8 | [`VERSION`] = 1 |
//! | 3 | 1 | `flags` | u8 | at most one of ARM, VENT, RESET, QUERY ([`CommandMode`]) |
//! | 4 | 4 | `seq` | u32 | command sequence number, +1 per command, wraps |
//! | 8 | 8 | `timestamp` | u64 | controller clock, µs (monotonic, any epoch) |
//! | 16 | 12 | `setpoint[0..3]` | 3 × f32 | chamber set-points, kPa gauge, in [0, [`P_MAX_KPA`]] |
//! | 28 | 4 | `crc` | u32 | CRC-32/ISO-HDLC of bytes 0..28 |
//!
//! **Command, version 2**, 24 + 4n bytes: bytes 0..16 as in version 1 (with `version` =
//! [`VERSION_N`] = 2), then
//!
//! | offset | size | field | type | meaning |
//! |---|---|---|---|---|
//! | 16 | 1 | `channels` | u8 | n, in 1..=8 and not 3 |
//! | 17 | 3 | `reserved` | bytes | 0 |
//! | 20 | 4n | `setpoint[0..n]` | n × f32 | chamber set-points, kPa gauge, in [0, [`P_MAX_KPA`]] |
//! | 20 + 4n | 4 | `crc` | u32 | CRC-32/ISO-HDLC of bytes 0..20 + 4n |
//!
//! **Status, version 1** (box → controller), [`STATUS_LEN`] = 52 bytes:
//!
//! | offset | size | field | type | meaning |
//! |---|---|---|---|---|
//! | 0 | 2 | `magic` | `b"VS"` | [`STATUS_MAGIC`] |
//! | 2 | 1 | `version` | u8 | [`VERSION`] = 1 |
//! | 3 | 1 | `state` | u8 | [`BoxState`]: 0 IDLE, 1 ARMED, 2 VENTED, 3 FAULT |
//! | 4 | 4 | `echo` | u32 | `seq` of the command this status answers |
//! | 8 | 4 | `box_seq` | u32 | the box's own status counter, +1 per status, wraps |
//! | 12 | 1 | `status_flags` | u8 | WATCHDOG (latched trip), STALE (command not applied: old sequence), CLAMPED |
//! | 13 | 1 | `fault` | u8 | [`Fault`]: 0 none, 1 overpressure, 2 sensor, 3 internal |
//! | 14 | 2 | `reserved` | u16 | 0 |
//! | 16 | 8 | `box_time` | u64 | box clock, µs since boot, at the measurement |
//! | 24 | 12 | `measured[0..3]` | 3 × f32 | measured chamber pressures, kPa gauge |
//! | 36 | 12 | `applied[0..3]` | 3 × f32 | set-points the box is applying now, kPa gauge (0 unless ARMED) |
//! | 48 | 4 | `crc` | u32 | CRC-32/ISO-HDLC of bytes 0..48 |
//!
//! **Status, version 2**, 28 + 8n bytes: as version 1 (with `version` = 2) up to byte 14,
//! then
//!
//! | offset | size | field | type | meaning |
//! |---|---|---|---|---|
//! | 14 | 1 | `channels` | u8 | n, in 1..=8 and not 3 |
//! | 15 | 1 | `reserved` | u8 | 0 |
//! | 16 | 8 | `box_time` | u64 | as in version 1 |
//! | 24 | 4n | `measured[0..n]` | n × f32 | measured chamber pressures, kPa gauge |
//! | 24 + 4n | 4n | `applied[0..n]` | n × f32 | set-points applied now (0 unless ARMED) |
//! | 24 + 8n | 4 | `crc` | u32 | CRC-32/ISO-HDLC of bytes 0..24 + 8n |
//!
//! **The channel count comes from the box.** A box answers every valid command, of any
//! count, with a status of its own count, but applies only commands of its own count
//! (and VENT, an emergency stop from any tool, of any count). So the first answer tells the
//! controller the box's count: [`ValveLink::hello`] sends a version-1 QUERY, which every
//! box answers, a version-1-only box included; a link accepts only statuses of its own
//! count ([`LinkConfig::channels`]) and reports another as [`LinkError::BoxChannels`]. The
//! rig plant refuses a box whose count is not the actuator's before anything is commanded.
//!
//! **Why f32 for pressures.** The box's microcontroller (a Cortex-M4F or M7 class part) has
//! a single-precision FPU; f64 would be emulated in software there. f32 resolves 241 kPa to
//! 1.5e-5 kPa, two orders of magnitude below a 16-bit DAC step (3.7e-3 kPa) and far below
//! the sensors' noise (about 0.5 kPa), and keeps the datagrams at 32 and 52 bytes. The
//! controller computes in f64; [`ValveLink`] rounds every set-point *down* to the f32 at or
//! below it when the nearest f32 would exceed the pressure limit, so the wire never carries
//! more than the limit.
//!
//! **Why CRC-32.** UDP's own 16-bit checksum is optional over IPv4 and is not end-to-end
//! through every NIC offload or serial bridge; CRC-32/ISO-HDLC (the Ethernet and zlib CRC,
//! check value `0xCBF43926` for `"123456789"`) detects every error burst up to 32 bits, so
//! every corruption of one byte, and it is one table or one instruction on the box's MCU.
//!
//! **Sequence numbers** compare with serial-number arithmetic (RFC 1982): `a` is newer than
//! `b` when `0 < a − b < 2³¹` modulo 2³² ([`seq_newer`]), so the counter wraps from
//! `u32::MAX` to 0 without a hiccup. Both ends keep only the newest datagram: the box
//! applies a command only if its `seq` is newer than the last applied (a [`SequenceFilter`]),
//! and [`ValveLink`] accepts only the status whose `echo` is the command it is waiting for.
//!
//! Decoding is strict: the wrong length, magic or version, a channel count outside 1..=8
//! (or 3 in version 2, or not the one expected), a CRC mismatch, unknown or conflicting
//! flag bits, a NaN or out-of-range pressure, an unknown state or fault code, a non-zero
//! reserved field — each is a [`WireError`] whose message is one line naming the field.
//! Lengths and counts from the wire are checked before any byte they locate is read:
//! nothing panics, whatever the bytes. [`Command::decode`] and [`Status::decode`] take the
//! three-channel datagrams of version 1 (as they always did); [`Command::decode_for`]
//! expects a given count, [`Command::decode_any`] takes either layout.

use std::fmt;
use std::io;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::ops::Deref;
use std::time::{Duration, Instant};

use softctl_core::PressureCommand;
use softctl_core::chambers::{Channels, ChannelsError, MAX_CHANNELS, Pressures};

/// Protocol version of the three-channel datagrams, byte 2 of both: the original protocol.
pub const VERSION: u8 = 1;
/// Protocol version of the datagrams for any other channel count (1, 2, 4..=8), byte 2 of
/// both; the count is in their `channels` byte.
pub const VERSION_N: u8 = 2;
/// First two bytes of a command datagram.
pub const COMMAND_MAGIC: [u8; 2] = *b"VC";
/// First two bytes of a status datagram.
pub const STATUS_MAGIC: [u8; 2] = *b"VS";
/// Length of a (three-channel, version-1) command datagram, bytes.
pub const COMMAND_LEN: usize = 32;
/// Length of a (three-channel, version-1) status datagram, bytes.
pub const STATUS_LEN: usize = 52;
/// Longest datagram of either kind: an eight-channel status, bytes.
pub const MAX_DATAGRAM_LEN: usize = 28 + 8 * MAX_CHANNELS;
/// Offset of a version-2 command's `channels` byte.
const COMMAND_CHANNELS_AT: usize = 16;
/// Offset of a version-2 status's `channels` byte.
const STATUS_CHANNELS_AT: usize = 14;

/// Length of a command datagram for `n` channels, bytes: 32 for three (version 1),
/// 24 + 4n for any other count (version 2).
///
/// ```
/// use softctl_core::Channels;
/// use softctl_hw::valvebox::command_len;
/// assert_eq!(command_len(Channels::THREE), 32);
/// assert_eq!(command_len(Channels::new(8)?), 56);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn command_len(n: Channels) -> usize {
    if n == Channels::THREE {
        COMMAND_LEN
    } else {
        24 + 4 * n.get()
    }
}

/// Length of a status datagram for `n` channels, bytes: 52 for three (version 1),
/// 28 + 8n for any other count (version 2).
pub fn status_len(n: Channels) -> usize {
    if n == Channels::THREE {
        STATUS_LEN
    } else {
        28 + 8 * n.get()
    }
}

/// The protocol version of the datagrams for `n` channels: [`VERSION`] for three,
/// [`VERSION_N`] for any other count.
pub fn version_for(n: Channels) -> u8 {
    if n == Channels::THREE {
        VERSION
    } else {
        VERSION_N
    }
}
/// Largest set-point the protocol carries, kPa gauge (the 0-241 kPa, 0-35 psi, of docs/conventions.md). A box
/// may be configured with a lower limit and clamps to it.
pub const P_MAX_KPA: f64 = softctl_core::P_MAX_KPA;
/// Lowest measured pressure a status may carry, kPa gauge: absolute vacuum.
pub const MEASURED_MIN_KPA: f64 = -101.325;
/// Highest measured pressure a status may carry, kPa gauge (10 bar: beyond any supply).
pub const MEASURED_MAX_KPA: f64 = 1000.0;
/// The box's watchdog: it vents every chamber when no valid command has arrived for this
/// long while armed, µs (200 ms).
pub const WATCHDOG_US: u64 = 200_000;

/// Command flag: apply the set-points (the box arms).
pub const FLAG_ARM: u8 = 0x01;
/// Command flag: vent every chamber (set-points ignored).
pub const FLAG_VENT: u8 = 0x02;
/// Command flag: clear a latched watchdog trip or fault and return to IDLE (set-points
/// ignored); also starts a new sequence when the box is not armed.
pub const FLAG_RESET: u8 = 0x04;
/// Command flag: only report the status; changes nothing, does not feed the watchdog.
pub const FLAG_QUERY: u8 = 0x08;
/// Every command flag bit this version defines.
pub const COMMAND_FLAGS: u8 = FLAG_ARM | FLAG_VENT | FLAG_RESET | FLAG_QUERY;

/// Status flag: the watchdog tripped and the box stays vented until a RESET.
pub const STATUS_WATCHDOG: u8 = 0x01;
/// Status flag: the answered command was not applied, its sequence number was not newer
/// than the last applied one (a duplicate or a reordered datagram).
pub const STATUS_STALE: u8 = 0x02;
/// Status flag: the box clamped the applied set-points to its own pressure limit.
pub const STATUS_CLAMPED: u8 = 0x04;
/// Every status flag bit this version defines.
pub const STATUS_FLAGS: u8 = STATUS_WATCHDOG | STATUS_STALE | STATUS_CLAMPED;

/// Which datagram a [`WireError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Controller → box.
    Command,
    /// Box → controller.
    Status,
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Kind::Command => "command",
            Kind::Status => "status",
        })
    }
}

/// `0x5643 "VC"`-style rendering of a magic.
fn show_magic(m: &[u8; 2]) -> String {
    let printable: String = m
        .iter()
        .map(|&b| {
            if b.is_ascii_graphic() {
                char::from(b)
            } else {
                '.'
            }
        })
        .collect();
    format!("{:02x}{:02x} \"{printable}\"", m[0], m[1])
}

/// What is wrong with a datagram (decoding) or with a message to be sent (encoding). Each
/// displays as one line naming the field.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum WireError {
    /// The datagram has the wrong length.
    #[error("{kind} datagram is {got} bytes, expected {expected}")]
    Length {
        /// Which datagram.
        kind: Kind,
        /// Its length, bytes.
        got: usize,
        /// The length of this version's datagram, bytes.
        expected: usize,
    },
    /// Bytes 0..2 are not the datagram's magic.
    #[error("{kind} datagram: field `magic` is {}, expected {}", show_magic(.got), show_magic(.expected))]
    Magic {
        /// Which datagram.
        kind: Kind,
        /// The bytes found.
        got: [u8; 2],
        /// The magic of this kind of datagram.
        expected: [u8; 2],
    },
    /// Not the protocol version the decoder expects (that of its channel count).
    #[error("{kind} datagram: field `version` is {got}, this side speaks version {expected}")]
    Version {
        /// Which datagram.
        kind: Kind,
        /// The version found.
        got: u8,
        /// The version expected.
        expected: u8,
    },
    /// A version neither 1 nor 2 (a decoder that takes either).
    #[error(
        "{kind} datagram: field `version` is {got}, not 1 (three channels) or 2 (1 to 8 channels)"
    )]
    UnknownVersion {
        /// Which datagram.
        kind: Kind,
        /// The version found.
        got: u8,
    },
    /// A version-2 datagram too short to hold its `channels` byte.
    #[error(
        "{kind} datagram is {got} bytes, too short for a version-2 header with `channels` (at least {need})"
    )]
    TooShort {
        /// Which datagram.
        kind: Kind,
        /// Its length, bytes.
        got: usize,
        /// The shortest version-2 datagram of this kind that holds `channels`, bytes.
        need: usize,
    },
    /// A version-2 `channels` byte outside 1..=8.
    #[error("{kind} datagram: field `channels` is {got}, not a count in 1..=8")]
    ChannelCount {
        /// Which datagram.
        kind: Kind,
        /// The byte.
        got: u8,
    },
    /// A version-2 datagram for three channels: three channels travel as version 1 only, so
    /// that each count has one encoding.
    #[error(
        "{kind} datagram: field `channels` is 3 in version 2; three channels travel as version 1"
    )]
    ThreeInVersion2 {
        /// Which datagram.
        kind: Kind,
    },
    /// A valid layout for another channel count than the one this side has.
    #[error(
        "{kind} datagram: fields `version` and `channels` say {got} channels, this side has {expected}"
    )]
    WrongChannels {
        /// Which datagram.
        kind: Kind,
        /// The datagram's count.
        got: usize,
        /// This side's.
        expected: usize,
    },
    /// A version-2 reserved byte that is not zero.
    #[error("{kind} datagram: field `reserved` (byte {at}) is {value:#04x}, must be 0")]
    ReservedByte {
        /// Which datagram.
        kind: Kind,
        /// Its offset.
        at: usize,
        /// The byte.
        value: u8,
    },
    /// A status whose `measured` and `applied` have different counts (encoding only: on
    /// the wire one `channels` gives both).
    #[error(
        "status datagram: fields `measured` ({measured} values) and `applied` ({applied}) must have one count"
    )]
    StatusCounts {
        /// Values in `measured`.
        measured: usize,
        /// Values in `applied`.
        applied: usize,
    },
    /// The CRC does not match the bytes: corrupted in transit.
    #[error(
        "{kind} datagram: field `crc` is {got:#010x} but the bytes give {computed:#010x} (corrupted)"
    )]
    Crc {
        /// Which datagram.
        kind: Kind,
        /// The CRC carried.
        got: u32,
        /// The CRC of the bytes before it.
        computed: u32,
    },
    /// Command flag bits this version does not define.
    #[error("command datagram: field `flags` is {bits:#04x}, unknown bits {:#04x}", .bits & !COMMAND_FLAGS)]
    UnknownFlags {
        /// The flags byte.
        bits: u8,
    },
    /// More than one of ARM, VENT, RESET, QUERY.
    #[error(
        "command datagram: field `flags` is {bits:#04x}, at most one of ARM, VENT, RESET, QUERY may be set"
    )]
    ConflictingFlags {
        /// The flags byte.
        bits: u8,
    },
    /// A set-point that is NaN, infinite or outside [0, P_MAX_KPA].
    #[error(
        "command datagram: field `setpoint[{index}]` is {value} kPa, not a pressure in [0, {P_MAX_KPA}]"
    )]
    Setpoint {
        /// Chamber index, 0-based.
        index: usize,
        /// The value.
        value: f32,
    },
    /// A measured pressure that is NaN, infinite or outside [MEASURED_MIN_KPA, MEASURED_MAX_KPA].
    #[error(
        "status datagram: field `measured[{index}]` is {value} kPa, not a pressure in [{MEASURED_MIN_KPA}, {MEASURED_MAX_KPA}]"
    )]
    Measured {
        /// Chamber index, 0-based.
        index: usize,
        /// The value.
        value: f32,
    },
    /// An applied set-point that is NaN, infinite or outside [0, P_MAX_KPA].
    #[error(
        "status datagram: field `applied[{index}]` is {value} kPa, not a pressure in [0, {P_MAX_KPA}]"
    )]
    Applied {
        /// Chamber index, 0-based.
        index: usize,
        /// The value.
        value: f32,
    },
    /// Status flag bits this version does not define.
    #[error("status datagram: field `status_flags` is {bits:#04x}, unknown bits {:#04x}", .bits & !STATUS_FLAGS)]
    UnknownStatusFlags {
        /// The status flags byte.
        bits: u8,
    },
    /// A state code this version does not define.
    #[error(
        "status datagram: field `state` is {value}, not one of 0 IDLE, 1 ARMED, 2 VENTED, 3 FAULT"
    )]
    State {
        /// The byte.
        value: u8,
    },
    /// A fault code this version does not define.
    #[error(
        "status datagram: field `fault` is {value}, not one of 0 none, 1 overpressure, 2 sensor, 3 internal"
    )]
    Fault {
        /// The byte.
        value: u8,
    },
    /// `state` and `fault` disagree: a fault code goes with state FAULT, and only with it.
    #[error(
        "status datagram: fields `state` ({state}) and `fault` ({fault}) disagree: FAULT needs a fault code and only FAULT has one"
    )]
    StateFault {
        /// The state.
        state: BoxState,
        /// The fault.
        fault: Fault,
    },
    /// The reserved field is not zero.
    #[error("status datagram: field `reserved` is {value:#06x}, must be 0")]
    Reserved {
        /// The field.
        value: u16,
    },
    /// A status whose `applied` set-points are non-zero although the box is not ARMED.
    #[error(
        "status datagram: field `applied[{index}]` is {value} kPa while the state is {state}; only ARMED applies set-points"
    )]
    AppliedWhileNotArmed {
        /// Chamber index, 0-based.
        index: usize,
        /// The value.
        value: f32,
        /// The state.
        state: BoxState,
    },
}

/// CRC-32/ISO-HDLC (reflected polynomial 0xEDB88320, init and final xor 0xFFFFFFFF), the
/// CRC of both datagrams.
///
/// ```
/// assert_eq!(softctl_hw::valvebox::crc32(b"123456789"), 0xCBF4_3926);
/// ```
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// A command's mode: what the controller asks of the box. The `flags` byte of a command
/// carries at most one of these bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandMode {
    /// No flag: disarm; the box vents and goes IDLE.
    Disarm,
    /// [`FLAG_ARM`]: apply the set-points.
    Arm,
    /// [`FLAG_VENT`]: vent every chamber; the box goes VENTED.
    Vent,
    /// [`FLAG_RESET`]: clear a latched watchdog trip or fault; the box goes IDLE.
    Reset,
    /// [`FLAG_QUERY`]: report the status only.
    Query,
}

impl CommandMode {
    /// The flags byte of this mode.
    pub fn flags(self) -> u8 {
        match self {
            CommandMode::Disarm => 0,
            CommandMode::Arm => FLAG_ARM,
            CommandMode::Vent => FLAG_VENT,
            CommandMode::Reset => FLAG_RESET,
            CommandMode::Query => FLAG_QUERY,
        }
    }

    /// The mode of a flags byte.
    pub fn from_flags(bits: u8) -> Result<Self, WireError> {
        if bits & !COMMAND_FLAGS != 0 {
            return Err(WireError::UnknownFlags { bits });
        }
        Ok(match bits {
            0 => CommandMode::Disarm,
            FLAG_ARM => CommandMode::Arm,
            FLAG_VENT => CommandMode::Vent,
            FLAG_RESET => CommandMode::Reset,
            FLAG_QUERY => CommandMode::Query,
            _ => return Err(WireError::ConflictingFlags { bits }),
        })
    }
}

/// The box's state, byte 3 of a status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BoxState {
    /// 0: after boot, a disarm or a reset; chambers vented, waiting for ARM.
    Idle,
    /// 1: applying the set-points.
    Armed,
    /// 2: vented on a VENT command or by the watchdog ([`Status::watchdog`]).
    Vented,
    /// 3: vented because of a [`Fault`]; stays so until a RESET finds the cause gone.
    Fault,
}

impl BoxState {
    /// The state's byte.
    pub fn code(self) -> u8 {
        match self {
            BoxState::Idle => 0,
            BoxState::Armed => 1,
            BoxState::Vented => 2,
            BoxState::Fault => 3,
        }
    }

    /// The state of a byte.
    pub fn from_code(value: u8) -> Result<Self, WireError> {
        Ok(match value {
            0 => BoxState::Idle,
            1 => BoxState::Armed,
            2 => BoxState::Vented,
            3 => BoxState::Fault,
            _ => return Err(WireError::State { value }),
        })
    }
}

impl fmt::Display for BoxState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BoxState::Idle => "IDLE",
            BoxState::Armed => "ARMED",
            BoxState::Vented => "VENTED",
            BoxState::Fault => "FAULT",
        })
    }
}

/// Why the box is in state FAULT, byte 13 of a status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Fault {
    /// 0: no fault.
    None,
    /// 1: a measured pressure above the box's limit by more than its margin.
    Overpressure,
    /// 2: a pressure sensor reads outside its physical range (or not a number).
    Sensor,
    /// 3: the box's own self-test or hardware failed.
    Internal,
}

impl Fault {
    /// The fault's byte.
    pub fn code(self) -> u8 {
        match self {
            Fault::None => 0,
            Fault::Overpressure => 1,
            Fault::Sensor => 2,
            Fault::Internal => 3,
        }
    }

    /// The fault of a byte.
    pub fn from_code(value: u8) -> Result<Self, WireError> {
        Ok(match value {
            0 => Fault::None,
            1 => Fault::Overpressure,
            2 => Fault::Sensor,
            3 => Fault::Internal,
            _ => return Err(WireError::Fault { value }),
        })
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Fault::None => "none",
            Fault::Overpressure => "overpressure",
            Fault::Sensor => "sensor",
            Fault::Internal => "internal",
        })
    }
}

/// n per-chamber values as they travel, f32 (set-points or pressures, kPa gauge), held on
/// the stack; n = 1..=[`MAX_CHANNELS`]. Reads as a slice (`[f32]`); compares with an array
/// of the same values.
///
/// ```
/// use softctl_hw::valvebox::WirePressures;
/// let w = WirePressures::from([1.0, 2.0, 3.0, 4.0]);
/// assert_eq!(w.channels().get(), 4);
/// assert_eq!(w[3], 4.0);
/// assert_eq!(w, [1.0, 2.0, 3.0, 4.0]);
/// ```
#[derive(Clone, Copy)]
pub struct WirePressures {
    v: [f32; MAX_CHANNELS],
    n: Channels,
}

impl WirePressures {
    /// n zeros.
    pub fn zeros(n: Channels) -> Self {
        WirePressures {
            v: [0.0; MAX_CHANNELS],
            n,
        }
    }

    /// The values of `values`, if there are 1 to [`MAX_CHANNELS`] of them.
    pub fn from_slice(values: &[f32]) -> Result<Self, ChannelsError> {
        let n = Channels::new(values.len())?;
        let mut v = [0.0; MAX_CHANNELS];
        v[..values.len()].copy_from_slice(values);
        Ok(WirePressures { v, n })
    }

    /// `f(i)` for each chamber `i < n`.
    pub fn from_fn(n: Channels, mut f: impl FnMut(usize) -> f32) -> Self {
        let mut w = Self::zeros(n);
        for (i, x) in w.v[..n.get()].iter_mut().enumerate() {
            *x = f(i);
        }
        w
    }

    /// The chamber count n.
    pub fn channels(&self) -> Channels {
        self.n
    }

    /// The n values.
    pub fn as_slice(&self) -> &[f32] {
        &self.v[..self.n.get()]
    }

    /// `f` of each value.
    pub fn map(&self, mut f: impl FnMut(f32) -> f32) -> Self {
        Self::from_fn(self.n, |i| f(self.v[i]))
    }

    /// The values as f64, kPa gauge.
    pub fn to_kpa(&self) -> Pressures {
        Pressures::from_fn(self.n, |i| f64::from(self.v[i]))
    }
}

impl Deref for WirePressures {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        self.as_slice()
    }
}

impl std::ops::DerefMut for WirePressures {
    fn deref_mut(&mut self) -> &mut [f32] {
        let n = self.n.get();
        &mut self.v[..n]
    }
}

impl AsRef<[f32]> for WirePressures {
    fn as_ref(&self) -> &[f32] {
        self.as_slice()
    }
}

impl fmt::Debug for WirePressures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.as_slice().fmt(f)
    }
}

impl PartialEq for WirePressures {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl<const N: usize> PartialEq<[f32; N]> for WirePressures {
    fn eq(&self, other: &[f32; N]) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl<const N: usize> From<[f32; N]> for WirePressures {
    /// The values of an array of 1 to [`MAX_CHANNELS`] (checked when compiled).
    fn from(values: [f32; N]) -> Self {
        const { assert!(N >= 1 && N <= MAX_CHANNELS) };
        let mut v = [0.0; MAX_CHANNELS];
        v[..N].copy_from_slice(&values);
        WirePressures {
            v,
            // within 1..=MAX_CHANNELS by the assertion above
            n: Channels::new(N).unwrap_or(Channels::THREE),
        }
    }
}

/// One encoded datagram, on the stack; reads as its bytes (`[u8]`).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Datagram {
    b: [u8; MAX_DATAGRAM_LEN],
    len: usize,
}

impl Datagram {
    fn zeroed(len: usize) -> Self {
        debug_assert!(len <= MAX_DATAGRAM_LEN);
        Datagram {
            b: [0; MAX_DATAGRAM_LEN],
            len: len.min(MAX_DATAGRAM_LEN),
        }
    }

    fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.b[..self.len]
    }
}

impl Deref for Datagram {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.b[..self.len]
    }
}

impl AsRef<[u8]> for Datagram {
    fn as_ref(&self) -> &[u8] {
        self
    }
}

impl fmt::Debug for Datagram {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Datagram(")?;
        for b in self.iter() {
            write!(f, "{b:02x}")?;
        }
        write!(f, ")")
    }
}

/// A command datagram, controller → box.
///
/// ```
/// use softctl_hw::valvebox::{Command, CommandMode, COMMAND_LEN};
/// let c = Command { seq: 7, timestamp_us: 1_000, mode: CommandMode::Arm, setpoints: [120.0, 0.0, 35.5].into() };
/// let bytes = c.encode().unwrap();
/// assert_eq!(bytes.len(), COMMAND_LEN); // three channels: version 1
/// assert_eq!(Command::decode(&bytes).unwrap(), c);
/// let four = Command { setpoints: [120.0, 0.0, 35.5, 8.0].into(), ..c };
/// let bytes = four.encode().unwrap();
/// assert_eq!((bytes.len(), bytes[2], bytes[16]), (40, 2, 4)); // version 2, 4 channels
/// assert_eq!(Command::decode_any(&bytes).unwrap(), four);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Sequence number, +1 per command, wrapping.
    pub seq: u32,
    /// Controller clock, µs.
    pub timestamp_us: u64,
    /// What the box is asked to do.
    pub mode: CommandMode,
    /// Chamber set-points, kPa gauge, each in [0, [`P_MAX_KPA`]], one per channel (their
    /// count is the datagram's); applied only with [`CommandMode::Arm`].
    pub setpoints: WirePressures,
}

fn check_setpoints(p: &[f32]) -> Result<(), WireError> {
    match p
        .iter()
        .position(|&v| !(v.is_finite() && (0.0..=P_MAX_KPA).contains(&f64::from(v))))
    {
        Some(index) => Err(WireError::Setpoint {
            index,
            value: p[index],
        }),
        None => Ok(()),
    }
}

/// The channel counts a decoder takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Accept {
    /// Exactly this count (and so its version).
    Only(Channels),
    /// Any count, in either version.
    Any,
}

/// The layout of one kind of datagram.
struct Layout {
    kind: Kind,
    magic: [u8; 2],
    /// Offset of the version-2 `channels` byte.
    channels_at: usize,
    len: fn(Channels) -> usize,
}

const COMMAND_LAYOUT: Layout = Layout {
    kind: Kind::Command,
    magic: COMMAND_MAGIC,
    channels_at: COMMAND_CHANNELS_AT,
    len: command_len,
};

const STATUS_LAYOUT: Layout = Layout {
    kind: Kind::Status,
    magic: STATUS_MAGIC,
    channels_at: STATUS_CHANNELS_AT,
    len: status_len,
};

/// Checks length, magic, version and channel count, then the CRC, in that order (another
/// version has another length, so its error names the version, not the length); returns
/// the datagram's channel count. Every offset read is checked against the length first.
fn check_frame(bytes: &[u8], layout: &Layout, accept: Accept) -> Result<Channels, WireError> {
    let kind = layout.kind;
    if bytes.len() < 3 {
        let expected = match accept {
            Accept::Only(n) => (layout.len)(n),
            Accept::Any => (layout.len)(Channels::THREE),
        };
        return Err(WireError::Length {
            kind,
            got: bytes.len(),
            expected,
        });
    }
    let got = [bytes[0], bytes[1]];
    if got != layout.magic {
        return Err(WireError::Magic {
            kind,
            got,
            expected: layout.magic,
        });
    }
    let version = bytes[2];
    match accept {
        Accept::Only(n) if version != version_for(n) => {
            return Err(WireError::Version {
                kind,
                got: version,
                expected: version_for(n),
            });
        }
        Accept::Any if version != VERSION && version != VERSION_N => {
            return Err(WireError::UnknownVersion { kind, got: version });
        }
        _ => {}
    }
    let n = if version == VERSION {
        Channels::THREE
    } else {
        let Some(&count) = bytes.get(layout.channels_at) else {
            return Err(WireError::TooShort {
                kind,
                got: bytes.len(),
                need: layout.channels_at + 1,
            });
        };
        let n = Channels::new(usize::from(count))
            .map_err(|_| WireError::ChannelCount { kind, got: count })?;
        if n == Channels::THREE {
            return Err(WireError::ThreeInVersion2 { kind });
        }
        if let Accept::Only(expected) = accept
            && n != expected
        {
            return Err(WireError::WrongChannels {
                kind,
                got: n.get(),
                expected: expected.get(),
            });
        }
        n
    };
    let expected = (layout.len)(n);
    if bytes.len() != expected {
        return Err(WireError::Length {
            kind,
            got: bytes.len(),
            expected,
        });
    }
    let body = expected - 4;
    let got = read_u32(bytes, body);
    let computed = crc32(&bytes[..body]);
    if got != computed {
        return Err(WireError::Crc {
            kind,
            got,
            computed,
        });
    }
    Ok(n)
}

/// The reserved bytes `range` of a checked datagram are zero.
fn check_reserved(
    bytes: &[u8],
    kind: Kind,
    range: std::ops::Range<usize>,
) -> Result<(), WireError> {
    match range.clone().find(|&at| bytes[at] != 0) {
        Some(at) => Err(WireError::ReservedByte {
            kind,
            at,
            value: bytes[at],
        }),
        None => Ok(()),
    }
}

// Readers for a slice whose length has been checked.
fn read_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn read_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn read_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}
fn read_f32s(b: &[u8], at: usize, n: Channels) -> WirePressures {
    WirePressures::from_fn(n, |i| f32::from_bits(read_u32(b, at + 4 * i)))
}
fn write_f32s(b: &mut [u8], at: usize, v: &[f32]) {
    for (i, x) in v.iter().enumerate() {
        b[at + 4 * i..at + 4 * i + 4].copy_from_slice(&x.to_le_bytes());
    }
}
fn seal(b: &mut [u8]) {
    let body = b.len() - 4;
    let crc = crc32(&b[..body]);
    b[body..].copy_from_slice(&crc.to_le_bytes());
}

impl Command {
    /// The chamber count (that of the set-points).
    pub fn channels(&self) -> Channels {
        self.setpoints.channels()
    }

    /// The datagram: version 1 for three channels, version 2 for any other count; fails if
    /// a set-point is not a pressure in [0, [`P_MAX_KPA`]].
    pub fn encode(&self) -> Result<Datagram, WireError> {
        check_setpoints(&self.setpoints)?;
        let n = self.channels();
        let mut d = Datagram::zeroed(command_len(n));
        let b = d.bytes_mut();
        b[0..2].copy_from_slice(&COMMAND_MAGIC);
        b[2] = version_for(n);
        b[3] = self.mode.flags();
        b[4..8].copy_from_slice(&self.seq.to_le_bytes());
        b[8..16].copy_from_slice(&self.timestamp_us.to_le_bytes());
        if n == Channels::THREE {
            write_f32s(b, 16, &self.setpoints);
        } else {
            b[COMMAND_CHANNELS_AT] = n.get() as u8;
            // 17..20 reserved, zero
            write_f32s(b, 20, &self.setpoints);
        }
        seal(b);
        Ok(d)
    }

    /// Decodes and validates a three-channel (version-1) datagram: the original protocol.
    /// A datagram of another version is refused naming `version`.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        Self::decode_for(bytes, Channels::THREE)
    }

    /// Decodes and validates a datagram for `n` channels (version 1 for three, version 2
    /// with `channels` = n otherwise); any other count is refused naming the field.
    pub fn decode_for(bytes: &[u8], n: Channels) -> Result<Self, WireError> {
        Self::decode_with(bytes, Accept::Only(n))
    }

    /// Decodes and validates a datagram for any channel count, in either version (a box
    /// reading what any controller or tool sends).
    pub fn decode_any(bytes: &[u8]) -> Result<Self, WireError> {
        Self::decode_with(bytes, Accept::Any)
    }

    fn decode_with(bytes: &[u8], accept: Accept) -> Result<Self, WireError> {
        let n = check_frame(bytes, &COMMAND_LAYOUT, accept)?;
        let at = if n == Channels::THREE {
            16
        } else {
            check_reserved(bytes, Kind::Command, 17..20)?;
            20
        };
        let mode = CommandMode::from_flags(bytes[3])?;
        let setpoints = read_f32s(bytes, at, n);
        check_setpoints(&setpoints)?;
        Ok(Command {
            seq: read_u32(bytes, 4),
            timestamp_us: read_u64(bytes, 8),
            mode,
            setpoints,
        })
    }
}

/// A status datagram, box → controller.
///
/// ```
/// use softctl_hw::valvebox::{BoxState, Fault, Status};
/// let s = Status {
///     echo: 7, box_seq: 3, box_time_us: 20_000, state: BoxState::Armed,
///     watchdog: false, stale: false, clamped: false, fault: Fault::None,
///     measured: [118.5, 0.2, -0.4].into(), applied: [120.0, 0.0, 0.0].into(),
/// };
/// assert_eq!(Status::decode(&s.encode().unwrap()).unwrap(), s);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// `seq` of the command this status answers.
    pub echo: u32,
    /// The box's status counter, +1 per status, wrapping.
    pub box_seq: u32,
    /// Box clock at the measurement, µs since the box booted.
    pub box_time_us: u64,
    /// The box's state after the answered command.
    pub state: BoxState,
    /// [`STATUS_WATCHDOG`]: the watchdog tripped; vented until a RESET.
    pub watchdog: bool,
    /// [`STATUS_STALE`]: the answered command was not applied (old sequence number). Never
    /// set on the answer to a VENT, which a box applies whatever its sequence number.
    pub stale: bool,
    /// [`STATUS_CLAMPED`]: the applied set-points were clamped to the box's limit.
    pub clamped: bool,
    /// Why the box is in FAULT ([`Fault::None`] in any other state).
    pub fault: Fault,
    /// Measured chamber pressures, kPa gauge, in [[`MEASURED_MIN_KPA`], [`MEASURED_MAX_KPA`]],
    /// one per channel of the box.
    pub measured: WirePressures,
    /// Set-points being applied, kPa gauge, in [0, [`P_MAX_KPA`]]; all 0 unless ARMED. As
    /// many as `measured`.
    pub applied: WirePressures,
}

impl Status {
    /// `true` if the box applied the answered command and is applying set-points: ARMED
    /// and not STALE. An exchange that succeeds only says the box answered; a controller
    /// checks this (or the state) to know its set-points are in force.
    pub fn is_applying(&self) -> bool {
        self.state == BoxState::Armed && !self.stale
    }

    /// The box's channel count (that of `measured`).
    pub fn channels(&self) -> Channels {
        self.measured.channels()
    }

    /// The measured pressures as f64, kPa gauge.
    pub fn measured_kpa(&self) -> Pressures {
        self.measured.to_kpa()
    }

    /// The applied set-points as f64, kPa gauge.
    pub fn applied_kpa(&self) -> Pressures {
        self.applied.to_kpa()
    }

    /// The status flags byte.
    pub fn flags(&self) -> u8 {
        (if self.watchdog { STATUS_WATCHDOG } else { 0 })
            | (if self.stale { STATUS_STALE } else { 0 })
            | (if self.clamped { STATUS_CLAMPED } else { 0 })
    }

    fn check(&self) -> Result<(), WireError> {
        if self.measured.channels() != self.applied.channels() {
            return Err(WireError::StatusCounts {
                measured: self.measured.len(),
                applied: self.applied.len(),
            });
        }
        for (index, &value) in self.measured.iter().enumerate() {
            let v = f64::from(value);
            if !(value.is_finite() && (MEASURED_MIN_KPA..=MEASURED_MAX_KPA).contains(&v)) {
                return Err(WireError::Measured { index, value });
            }
        }
        for (index, &value) in self.applied.iter().enumerate() {
            if !(value.is_finite() && (0.0..=P_MAX_KPA).contains(&f64::from(value))) {
                return Err(WireError::Applied { index, value });
            }
            if self.state != BoxState::Armed && value != 0.0 {
                return Err(WireError::AppliedWhileNotArmed {
                    index,
                    value,
                    state: self.state,
                });
            }
        }
        if (self.state == BoxState::Fault) != (self.fault != Fault::None) {
            return Err(WireError::StateFault {
                state: self.state,
                fault: self.fault,
            });
        }
        Ok(())
    }

    /// The datagram (version 1 for three channels, version 2 for any other count); fails
    /// if a pressure is out of its range, `measured` and `applied` differ in count,
    /// `applied` is non-zero outside ARMED, or `state` and `fault` disagree.
    pub fn encode(&self) -> Result<Datagram, WireError> {
        self.check()?;
        let n = self.channels();
        let mut d = Datagram::zeroed(status_len(n));
        let b = d.bytes_mut();
        b[0..2].copy_from_slice(&STATUS_MAGIC);
        b[2] = version_for(n);
        b[3] = self.state.code();
        b[4..8].copy_from_slice(&self.echo.to_le_bytes());
        b[8..12].copy_from_slice(&self.box_seq.to_le_bytes());
        b[12] = self.flags();
        b[13] = self.fault.code();
        // version 1: 14..16 reserved, zero; version 2: 14 channels, 15 reserved
        if n != Channels::THREE {
            b[STATUS_CHANNELS_AT] = n.get() as u8;
        }
        b[16..24].copy_from_slice(&self.box_time_us.to_le_bytes());
        write_f32s(b, 24, &self.measured);
        write_f32s(b, 24 + 4 * n.get(), &self.applied);
        seal(b);
        Ok(d)
    }

    /// Decodes and validates a three-channel (version-1) datagram: the original protocol.
    /// A datagram of another version is refused naming `version`.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        Self::decode_for(bytes, Channels::THREE)
    }

    /// Decodes and validates a status of a box with `n` channels; another count is refused
    /// naming the field.
    pub fn decode_for(bytes: &[u8], n: Channels) -> Result<Self, WireError> {
        Self::decode_with(bytes, Accept::Only(n))
    }

    /// Decodes and validates a status of any channel count, in either version (the answer
    /// to [`ValveLink::hello`], which tells the box's count).
    pub fn decode_any(bytes: &[u8]) -> Result<Self, WireError> {
        Self::decode_with(bytes, Accept::Any)
    }

    fn decode_with(bytes: &[u8], accept: Accept) -> Result<Self, WireError> {
        let n = check_frame(bytes, &STATUS_LAYOUT, accept)?;
        let state = BoxState::from_code(bytes[3])?;
        let bits = bytes[12];
        if bits & !STATUS_FLAGS != 0 {
            return Err(WireError::UnknownStatusFlags { bits });
        }
        let fault = Fault::from_code(bytes[13])?;
        if n == Channels::THREE {
            let reserved = read_u16(bytes, 14);
            if reserved != 0 {
                return Err(WireError::Reserved { value: reserved });
            }
        } else {
            check_reserved(bytes, Kind::Status, 15..16)?;
        }
        let s = Status {
            echo: read_u32(bytes, 4),
            box_seq: read_u32(bytes, 8),
            box_time_us: read_u64(bytes, 16),
            state,
            watchdog: bits & STATUS_WATCHDOG != 0,
            stale: bits & STATUS_STALE != 0,
            clamped: bits & STATUS_CLAMPED != 0,
            fault,
            measured: read_f32s(bytes, 24, n),
            applied: read_f32s(bytes, 24 + 4 * n.get(), n),
        };
        s.check()?;
        Ok(s)
    }
}

/// `true` if sequence number `a` is newer than `b` in serial-number arithmetic (RFC 1982):
/// `0 < a − b < 2³¹` modulo 2³². Equal numbers are not newer; numbers exactly 2³¹ apart
/// are not newer either way.
///
/// ```
/// use softctl_hw::valvebox::seq_newer;
/// assert!(seq_newer(5, 4));
/// assert!(seq_newer(0, u32::MAX)); // wrapped
/// assert!(!seq_newer(u32::MAX, 0));
/// assert!(!seq_newer(4, 4));
/// ```
pub fn seq_newer(a: u32, b: u32) -> bool {
    let d = a.wrapping_sub(b);
    d != 0 && d < 1 << 31
}

/// How a [`SequenceFilter`] judged a sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Newer than every accepted one (or the first): accept.
    New,
    /// The same as the last accepted: a duplicate.
    Duplicate,
    /// Older than the last accepted: reordered or late.
    Older,
}

/// Keeps the newest accepted sequence number and judges the next ones: the receiver's
/// rule "apply only newer datagrams", wrap-around aware.
///
/// ```
/// use softctl_hw::valvebox::{SeqVerdict, SequenceFilter};
/// let mut f = SequenceFilter::new();
/// assert_eq!(f.accept(u32::MAX), SeqVerdict::New);
/// assert_eq!(f.accept(u32::MAX), SeqVerdict::Duplicate);
/// assert_eq!(f.accept(0), SeqVerdict::New); // wrapped
/// assert_eq!(f.accept(u32::MAX), SeqVerdict::Older);
/// ```
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SequenceFilter {
    last: Option<u32>,
}

impl SequenceFilter {
    /// A filter that has accepted nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The verdict on `seq`, without recording it.
    pub fn judge(&self, seq: u32) -> SeqVerdict {
        match self.last {
            None => SeqVerdict::New,
            Some(last) if seq == last => SeqVerdict::Duplicate,
            Some(last) if seq_newer(seq, last) => SeqVerdict::New,
            Some(_) => SeqVerdict::Older,
        }
    }

    /// The verdict on `seq`; a [`SeqVerdict::New`] one becomes the newest.
    pub fn accept(&mut self, seq: u32) -> SeqVerdict {
        let v = self.judge(seq);
        if v == SeqVerdict::New {
            self.last = Some(seq);
        }
        v
    }

    /// Makes `seq` the newest, whatever came before (a new session).
    pub fn restart_at(&mut self, seq: u32) {
        self.last = Some(seq);
    }

    /// The newest accepted sequence number.
    pub fn last(&self) -> Option<u32> {
        self.last
    }
}

/// The largest f32 that is not above `x` (finite): how a pressure limit goes on the wire
/// without the wire ever carrying more than the limit.
///
/// ```
/// use softctl_hw::valvebox::f32_at_most;
/// let w = f32_at_most(240.3);
/// assert!(f64::from(w) <= 240.3 && 240.3 - f64::from(w) < 1e-4);
/// ```
pub fn f32_at_most(x: f64) -> f32 {
    let f = x as f32;
    if f64::from(f) <= x {
        f
    } else if f > 0.0 {
        f32::from_bits(f.to_bits() - 1)
    } else if f == 0.0 {
        -f32::from_bits(1) // x is a tiny negative number
    } else {
        f32::from_bits(f.to_bits() + 1) // negative: one step towards −∞
    }
}

/// Set-points for the wire, one per chamber of `command`: each saturated to `[0, p_max]`
/// and rounded to f32 without ever exceeding `p_max`. (The link refuses a command whose
/// count is not the box's before it gets here.)
///
/// ```
/// use softctl_core::PressureCommand;
/// use softctl_hw::valvebox::setpoints_to_wire;
/// let c = PressureCommand::saturate([240.3, 300.0, 0.0, 17.0], 241.0).unwrap();
/// let w = setpoints_to_wire(&c, 240.3);
/// assert_eq!(w.len(), 4);
/// assert!(w.iter().all(|&v| f64::from(v) <= 240.3));
/// ```
pub fn setpoints_to_wire(command: &PressureCommand, p_max: f64) -> WirePressures {
    let limit = f32_at_most(p_max.clamp(0.0, P_MAX_KPA));
    let p = command.kpa();
    WirePressures::from_fn(command.channels(), |i| {
        (p[i].clamp(0.0, P_MAX_KPA) as f32).clamp(0.0, limit)
    })
}

/// How a [`ValveLink`] talks to its box.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkConfig {
    /// How long to wait for the status answering a command. Default 20 ms: one control
    /// period at 50 Hz, after which the answer is of no use to that step.
    pub reply_timeout: Duration,
    /// Pressure limit of the set-points sent, kPa gauge, in (0, [`P_MAX_KPA`]]. Default 241.
    pub p_max: f64,
    /// Sequence number of the first command. Default 0.
    pub first_seq: u32,
    /// The box's channel count: every command carries this many set-points (version 1 for
    /// three, version 2 otherwise) and only a status of this count is accepted. Default 3.
    /// [`ValveLink::hello`] asks the box for its count.
    pub channels: Channels,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            reply_timeout: Duration::from_millis(20),
            p_max: P_MAX_KPA,
            first_seq: 0,
            channels: Channels::THREE,
        }
    }
}

impl LinkConfig {
    /// Checks the timeout (positive, at most an hour) and the pressure limit.
    pub fn validate(&self) -> Result<(), LinkError> {
        if self.reply_timeout.is_zero() || self.reply_timeout > Duration::from_secs(3600) {
            return Err(LinkError::Config {
                field: "reply_timeout",
                reason: "must be positive and at most an hour",
            });
        }
        if !(self.p_max.is_finite() && self.p_max > 0.0 && self.p_max <= P_MAX_KPA) {
            return Err(LinkError::Config {
                field: "p_max",
                reason: "must be in (0, 241] kPa",
            });
        }
        Ok(())
    }
}

/// What a [`ValveLink`] has counted. A datagram that is not the awaited status is counted in
/// exactly one of `late`, `duplicate`, `corrupt` and `unexpected`, and never accepted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Commands sent.
    pub sent: u64,
    /// Commands answered by their status in time.
    pub answered: u64,
    /// Commands whose status did not come in time ([`LinkError::Timeout`]), that the
    /// network refused ([`LinkError::Refused`]), or that a box of another channel count
    /// answered ([`LinkError::BoxChannels`]).
    pub lost: u64,
    /// Valid statuses answering an older command than the awaited one (a reply after its
    /// timeout, or reordered).
    pub late: u64,
    /// Second copies of the status of the last answered command.
    pub duplicate: u64,
    /// Datagrams that do not decode as a status ([`WireError`]: CRC, length, magic, …).
    pub corrupt: u64,
    /// Valid statuses answering a command this link never sent (another controller).
    pub unexpected: u64,
}

/// Why a [`ValveLink`] exchange failed. Each displays as one line.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A [`LinkConfig`] field is invalid.
    #[error("valve-box link: `{field}` {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What it must be.
        reason: &'static str,
    },
    /// No valid status answered the command in time.
    #[error("valve box {addr} did not answer command {seq} within {} ms", .waited.as_millis())]
    Timeout {
        /// The box.
        addr: SocketAddr,
        /// The command's sequence number.
        seq: u32,
        /// How long the link waited.
        waited: Duration,
    },
    /// The network reported that nothing listens at the box's address (ICMP port
    /// unreachable).
    #[error(
        "valve box {addr} refused command {seq}: nothing listens there (is the box on and the address right?)"
    )]
    Refused {
        /// The box.
        addr: SocketAddr,
        /// The command's sequence number.
        seq: u32,
    },
    /// A command for another chamber count than the link's (refused, nothing sent).
    #[error(
        "valve-box link to {addr}: a command for {found} chambers, but the box has {expected} channels"
    )]
    CommandChannels {
        /// The box.
        addr: SocketAddr,
        /// The command's count.
        found: usize,
        /// The link's (the box's) count.
        expected: usize,
    },
    /// The box answered, but for another channel count than the link's.
    #[error(
        "valve box {addr} answered command {seq} for {found} channels, but the link expects {expected}"
    )]
    BoxChannels {
        /// The box.
        addr: SocketAddr,
        /// The command answered.
        seq: u32,
        /// The box's count.
        found: usize,
        /// The link's.
        expected: usize,
    },
    /// A command could not be encoded (a bug: the link saturates every set-point).
    #[error("valve-box link: {0}")]
    Wire(#[from] WireError),
    /// A socket operation failed.
    #[error("valve-box link to {addr}: cannot {op}: {source}")]
    Io {
        /// The box.
        addr: SocketAddr,
        /// What was being done ("bind", "send", "receive", …).
        op: &'static str,
        /// The error.
        source: io::Error,
    },
}

/// The controller's end of the valve-box link: one UDP socket connected to the box, one
/// command out and its status back per exchange, with a deadline; no async runtime.
///
/// Each exchange sends a command with the next sequence number and waits at most
/// [`LinkConfig::reply_timeout`] for the status whose `echo` is that number. Anything else
/// that arrives meanwhile is dropped and counted in [`LinkStats`]. Set-points are always
/// within `[0, p_max]` on the wire ([`setpoints_to_wire`]).
///
/// ```no_run
/// use softctl_core::PressureCommand;
/// use softctl_hw::valvebox::{LinkConfig, ValveLink};
/// let mut link = ValveLink::connect("192.0.2.10:5005".parse().unwrap(), LinkConfig::default())?;
/// link.reset()?;
/// assert_eq!(link.hello()?.channels().get(), 3); // the box's count: this link's
/// let status = link.set_pressures(PressureCommand::saturate([120.0, 0.0, 0.0], 241.0)?)?;
/// println!("measured {:?} kPa, state {}", status.measured, status.state);
/// link.vent()?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct ValveLink {
    socket: UdpSocket,
    addr: SocketAddr,
    config: LinkConfig,
    next_seq: u32,
    last_answered: Option<u32>,
    last_status: Option<Status>,
    last_error: Option<WireError>,
    start: Instant,
    stats: LinkStats,
}

/// Largest datagram read; anything longer is truncated and then fails the length check.
const RECV_BUF: usize = 2048;

/// What [`ValveLink`] makes of one received datagram.
enum Verdict {
    /// The awaited status.
    Answer(Status),
    /// A valid status answering the awaited command, for another channel count.
    OtherCount(Status),
    /// Anything else: counted and dropped.
    Dropped,
}

impl ValveLink {
    /// A link to the box at `addr`, from an ephemeral local port. Sends nothing.
    pub fn connect(addr: SocketAddr, config: LinkConfig) -> Result<Self, LinkError> {
        config.validate()?;
        let local: SocketAddr = if addr.is_ipv4() {
            (Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            (Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let io = |op| move |source| LinkError::Io { addr, op, source };
        let socket = UdpSocket::bind(local).map_err(io("bind a local UDP port"))?;
        // connected: the kernel delivers only the box's datagrams, and reports ICMP errors
        socket.connect(addr).map_err(io("connect"))?;
        Ok(ValveLink {
            socket,
            addr,
            next_seq: config.first_seq,
            config,
            last_answered: None,
            last_status: None,
            last_error: None,
            start: Instant::now(),
            stats: LinkStats::default(),
        })
    }

    /// Arms the box with `command` (saturated to the link's `p_max`). The box may still
    /// refuse it (a latched watchdog trip or fault, a stale sequence number after another
    /// session): see [`Status::is_applying`].
    pub fn set_pressures(&mut self, command: PressureCommand) -> Result<Status, LinkError> {
        self.exchange(CommandMode::Arm, command)
    }

    /// Vents every chamber (state VENTED). The box applies a VENT whatever its sequence
    /// number (docs/valvebox.md), so this works even after another sender's command
    /// overtook this link's numbering and made its ARMs stale.
    pub fn vent(&mut self) -> Result<Status, LinkError> {
        self.exchange(
            CommandMode::Vent,
            PressureCommand::zero(self.config.channels),
        )
    }

    /// Disarms the box (vented, state IDLE).
    pub fn disarm(&mut self) -> Result<Status, LinkError> {
        self.exchange(
            CommandMode::Disarm,
            PressureCommand::zero(self.config.channels),
        )
    }

    /// Clears a latched watchdog trip or fault (state IDLE, or FAULT if the cause persists).
    pub fn reset(&mut self) -> Result<Status, LinkError> {
        self.exchange(
            CommandMode::Reset,
            PressureCommand::zero(self.config.channels),
        )
    }

    /// Asks for the status without changing anything (does not feed the box's watchdog).
    pub fn query(&mut self) -> Result<Status, LinkError> {
        self.exchange(
            CommandMode::Query,
            PressureCommand::zero(self.config.channels),
        )
    }

    /// Asks the box what it is, changing nothing: a version-1 QUERY, which every box
    /// answers (docs/valvebox.md), a three-channel box with a version-1 status, any other
    /// with a version-2 status. The answer's [`Status::channels`] is the box's count, to be
    /// compared with the actuator's before anything is commanded; it may differ from the
    /// link's (the link's other exchanges then fail with [`LinkError::BoxChannels`]).
    pub fn hello(&mut self) -> Result<Status, LinkError> {
        let t = u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX);
        let probe = WirePressures::zeros(Channels::THREE);
        self.send_and_wait(CommandMode::Query, probe, t, true)
    }

    /// One exchange stamped with the link's clock (µs since [`ValveLink::connect`]).
    pub fn exchange(
        &mut self,
        mode: CommandMode,
        command: PressureCommand,
    ) -> Result<Status, LinkError> {
        let t = u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX);
        self.exchange_at(mode, command, t)
    }

    /// One exchange with an explicit controller timestamp, µs (for a loop that keeps its
    /// own clock, and for a stepped emulator, whose time follows these stamps). A command
    /// for another chamber count than the link's is refused before anything is sent
    /// ([`LinkError::CommandChannels`]).
    pub fn exchange_at(
        &mut self,
        mode: CommandMode,
        command: PressureCommand,
        timestamp_us: u64,
    ) -> Result<Status, LinkError> {
        if command.channels() != self.config.channels {
            return Err(LinkError::CommandChannels {
                addr: self.addr,
                found: command.channels().get(),
                expected: self.config.channels.get(),
            });
        }
        let setpoints = setpoints_to_wire(&command, self.config.p_max);
        self.send_and_wait(mode, setpoints, timestamp_us, false)
    }

    /// Sends one command and waits for its status; `any_count` takes a status of any
    /// channel count (the hello), otherwise only the link's.
    fn send_and_wait(
        &mut self,
        mode: CommandMode,
        setpoints: WirePressures,
        timestamp_us: u64,
        any_count: bool,
    ) -> Result<Status, LinkError> {
        let seq = self.next_seq;
        self.next_seq = seq.wrapping_add(1);
        let cmd = Command {
            seq,
            timestamp_us,
            mode,
            setpoints,
        };
        let bytes = cmd.encode()?;
        let addr = self.addr;
        self.stats.sent += 1;
        if let Err(e) = self.socket.send(&bytes) {
            self.stats.lost += 1;
            return Err(if e.kind() == io::ErrorKind::ConnectionRefused {
                LinkError::Refused { addr, seq }
            } else {
                LinkError::Io {
                    addr,
                    op: "send",
                    source: e,
                }
            });
        }
        let started = Instant::now();
        let deadline = started + self.config.reply_timeout;
        let mut buf = [0u8; RECV_BUF];
        loop {
            let now = Instant::now();
            if now >= deadline {
                self.stats.lost += 1;
                return Err(LinkError::Timeout {
                    addr,
                    seq,
                    waited: now - started,
                });
            }
            let set = self.socket.set_read_timeout(Some(deadline - now));
            if let Err(source) = set {
                self.stats.lost += 1;
                return Err(LinkError::Io {
                    addr,
                    op: "set the read timeout",
                    source,
                });
            }
            match self.socket.recv(&mut buf) {
                Ok(n) => match self.classify(&buf[..n.min(RECV_BUF)], Some(seq), any_count) {
                    Verdict::Answer(status) => return Ok(status),
                    Verdict::OtherCount(status) => {
                        self.stats.lost += 1;
                        return Err(LinkError::BoxChannels {
                            addr,
                            seq,
                            found: status.channels().get(),
                            expected: self.config.channels.get(),
                        });
                    }
                    Verdict::Dropped => {}
                },
                Err(e) => match e.kind() {
                    io::ErrorKind::WouldBlock
                    | io::ErrorKind::TimedOut
                    | io::ErrorKind::Interrupted => {}
                    io::ErrorKind::ConnectionRefused => {
                        self.stats.lost += 1;
                        return Err(LinkError::Refused { addr, seq });
                    }
                    _ => {
                        self.stats.lost += 1;
                        return Err(LinkError::Io {
                            addr,
                            op: "receive",
                            source: e,
                        });
                    }
                },
            }
        }
    }

    /// Judges one received datagram: the status answering `awaited` (of the link's channel
    /// count, or of any with `any_count`), the valid answer of a box with another count, or
    /// neither (counted).
    fn classify(&mut self, bytes: &[u8], awaited: Option<u32>, any_count: bool) -> Verdict {
        let decoded = if any_count {
            Status::decode_any(bytes)
        } else {
            Status::decode_for(bytes, self.config.channels)
        };
        let status = match decoded {
            Ok(s) => s,
            Err(e) => {
                // a well-formed answer for another count is a mismatch, not corruption
                if let Ok(s) = Status::decode_any(bytes)
                    && awaited == Some(s.echo)
                {
                    self.last_error = Some(e);
                    return Verdict::OtherCount(s);
                }
                self.stats.corrupt += 1;
                self.last_error = Some(e);
                return Verdict::Dropped;
            }
        };
        if awaited == Some(status.echo) {
            self.stats.answered += 1;
            self.last_answered = Some(status.echo);
            self.last_status = Some(status);
            return Verdict::Answer(status);
        }
        if self.last_answered == Some(status.echo) {
            self.stats.duplicate += 1;
        } else if seq_newer(self.next_seq, status.echo) {
            self.stats.late += 1;
        } else {
            self.stats.unexpected += 1;
        }
        Verdict::Dropped
    }

    /// Reads and counts every datagram already waiting, without blocking (a loop may call
    /// it between exchanges); returns how many there were.
    pub fn drain(&mut self) -> Result<usize, LinkError> {
        let addr = self.addr;
        let io = |op| move |source| LinkError::Io { addr, op, source };
        self.socket
            .set_nonblocking(true)
            .map_err(io("switch to non-blocking"))?;
        let mut buf = [0u8; RECV_BUF];
        let mut n_read = 0;
        let result = loop {
            match self.socket.recv(&mut buf) {
                Ok(n) => {
                    n_read += 1;
                    self.classify(&buf[..n.min(RECV_BUF)], None, false);
                }
                Err(e) => match e.kind() {
                    io::ErrorKind::WouldBlock => break Ok(n_read),
                    io::ErrorKind::Interrupted | io::ErrorKind::ConnectionRefused => {}
                    _ => break Err(io("receive")(e)),
                },
            }
        };
        self.socket
            .set_nonblocking(false)
            .map_err(io("switch back to blocking"))?;
        result
    }

    /// The counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The last accepted status.
    pub fn last_status(&self) -> Option<&Status> {
        self.last_status.as_ref()
    }

    /// Why the last datagram counted as corrupt was refused.
    pub fn last_wire_error(&self) -> Option<&WireError> {
        self.last_error.as_ref()
    }

    /// Sequence number the next command will carry.
    pub fn next_seq(&self) -> u32 {
        self.next_seq
    }

    /// The box's address.
    pub fn box_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The local address of the link's socket.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The configuration.
    pub fn config(&self) -> &LinkConfig {
        &self.config
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn layout_offsets() {
        let c = Command {
            seq: 0x0403_0201,
            timestamp_us: 0x0c0b_0a09_0807_0605,
            mode: CommandMode::Vent,
            setpoints: [1.0, 2.0, 0.0].into(),
        };
        let b = c.encode().unwrap();
        assert_eq!(&b[0..4], &[b'V', b'C', 1, FLAG_VENT]);
        assert_eq!(&b[4..8], &[1, 2, 3, 4]);
        assert_eq!(&b[8..16], &[5, 6, 7, 8, 9, 10, 11, 12]);
        assert_eq!(&b[16..20], &1.0f32.to_le_bytes());
        assert_eq!(read_u32(&b, 28), crc32(&b[..28]));
    }

    #[test]
    fn f32_rounding_never_exceeds_the_limit() {
        for p_max in [240.3, 241.0, 100.1, 1e-3, 0.1 + 0.2] {
            let w = f32_at_most(p_max);
            assert!(f64::from(w) <= p_max, "{p_max}");
            assert!(p_max - f64::from(w) < 1e-4, "{p_max}");
        }
        let c = PressureCommand::saturate([241.0, 240.99999999, 1e9], 241.0).unwrap();
        assert!(
            setpoints_to_wire(&c, 241.0)
                .iter()
                .all(|&v| f64::from(v) <= 241.0)
        );
    }

    #[test]
    fn flags_are_exclusive_and_known() {
        assert_eq!(CommandMode::from_flags(0).unwrap(), CommandMode::Disarm);
        for m in [
            CommandMode::Arm,
            CommandMode::Vent,
            CommandMode::Reset,
            CommandMode::Query,
        ] {
            assert_eq!(CommandMode::from_flags(m.flags()).unwrap(), m);
        }
        assert!(matches!(
            CommandMode::from_flags(FLAG_ARM | FLAG_VENT),
            Err(WireError::ConflictingFlags { .. })
        ));
        assert!(matches!(
            CommandMode::from_flags(0x10),
            Err(WireError::UnknownFlags { bits: 0x10 })
        ));
    }

    #[test]
    fn messages_are_one_line_and_name_the_field() {
        let errors = [
            WireError::Length {
                kind: Kind::Status,
                got: 3,
                expected: STATUS_LEN,
            },
            WireError::Magic {
                kind: Kind::Command,
                got: [0, 0xff],
                expected: COMMAND_MAGIC,
            },
            WireError::Setpoint {
                index: 2,
                value: f32::NAN,
            },
            WireError::Crc {
                kind: Kind::Command,
                got: 1,
                computed: 2,
            },
        ];
        for (e, field) in errors
            .iter()
            .zip(["52", "`magic`", "`setpoint[2]`", "`crc`"])
        {
            let s = e.to_string();
            assert!(!s.contains('\n'), "{s}");
            assert!(s.contains(field), "{s}");
        }
        assert_eq!(
            errors[1].to_string(),
            "command datagram: field `magic` is 00ff \"..\", expected 5643 \"VC\""
        );
    }
}
