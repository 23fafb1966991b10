//! The NatNet message envelope: ids, the 4-byte header, [`Message`] and its [`Decoder`],
//! and the small client/server messages (connect, discovery, keep-alive, echo, requests).
//!
//! Every NatNet datagram is `u16 message id, u16 payload length, payload`, little-endian.
//! Message ids (NatNet SDK `NatNetTypes.h`): 0 NAT_CONNECT (called NAT_PING before 3.0),
//! 1 NAT_SERVERINFO, 2 NAT_REQUEST, 3 NAT_RESPONSE, 4 NAT_REQUEST_MODELDEF, 5 NAT_MODELDEF,
//! 6 NAT_REQUEST_FRAMEOFDATA, 7 NAT_FRAMEOFDATA, 8 NAT_MESSAGESTRING, 9 NAT_DISCONNECT,
//! 10 NAT_KEEPALIVE, 11 NAT_DISCONNECTBYTIMEOUT, 12 NAT_ECHOREQUEST, 13 NAT_ECHORESPONSE,
//! 14 NAT_DISCOVERY, 100 NAT_UNRECOGNIZED_REQUEST.

use std::fmt;

use super::cursor::{Cursor, Writer};
use super::{Frame, ModelDef, NatNetError, ServerInfo, Version};

/// Length of the message header: id and payload length, two `u16`.
pub const HEADER_LEN: usize = 4;

/// Largest payload the header's `u16` length can declare.
pub const MAX_PAYLOAD: usize = u16::MAX as usize;

/// Width of the sender name field in NAT_CONNECT, NAT_DISCOVERY and NAT_SERVERINFO.
pub const NAME_FIELD: usize = 256;

/// The payload of a NatNet 3.x connect: name, application version, NatNet version.
pub const CONNECT_PAYLOAD: usize = NAME_FIELD + 8;

/// The payload of a connect that carries the 4.x options (flag, requested bitstream, NUL).
pub const CONNECT_OPTIONS_PAYLOAD: usize = CONNECT_PAYLOAD + 6;

/// Which message a datagram is (its header's id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// Not a message: the 4-byte header itself (a datagram too short to have one).
    Header,
    /// 0, NAT_CONNECT (NAT_PING before NatNet 3.0).
    Connect,
    /// 1, NAT_SERVERINFO.
    ServerInfo,
    /// 2, NAT_REQUEST (a command string).
    Request,
    /// 3, NAT_RESPONSE.
    Response,
    /// 4, NAT_REQUEST_MODELDEF.
    RequestModelDef,
    /// 5, NAT_MODELDEF.
    ModelDef,
    /// 6, NAT_REQUEST_FRAMEOFDATA.
    RequestFrameOfData,
    /// 7, NAT_FRAMEOFDATA.
    FrameOfData,
    /// 8, NAT_MESSAGESTRING.
    MessageString,
    /// 9, NAT_DISCONNECT.
    Disconnect,
    /// 10, NAT_KEEPALIVE.
    KeepAlive,
    /// 11, NAT_DISCONNECTBYTIMEOUT.
    DisconnectByTimeout,
    /// 12, NAT_ECHOREQUEST.
    EchoRequest,
    /// 13, NAT_ECHORESPONSE.
    EchoResponse,
    /// 14, NAT_DISCOVERY.
    Discovery,
    /// 100, NAT_UNRECOGNIZED_REQUEST.
    UnrecognizedRequest,
    /// Any other id.
    Unknown(u16),
}

impl MessageKind {
    /// The kind of message id `id`.
    pub fn from_id(id: u16) -> MessageKind {
        match id {
            0 => MessageKind::Connect,
            1 => MessageKind::ServerInfo,
            2 => MessageKind::Request,
            3 => MessageKind::Response,
            4 => MessageKind::RequestModelDef,
            5 => MessageKind::ModelDef,
            6 => MessageKind::RequestFrameOfData,
            7 => MessageKind::FrameOfData,
            8 => MessageKind::MessageString,
            9 => MessageKind::Disconnect,
            10 => MessageKind::KeepAlive,
            11 => MessageKind::DisconnectByTimeout,
            12 => MessageKind::EchoRequest,
            13 => MessageKind::EchoResponse,
            14 => MessageKind::Discovery,
            100 => MessageKind::UnrecognizedRequest,
            other => MessageKind::Unknown(other),
        }
    }

    /// The wire id (`Header` has none and gives `u16::MAX`).
    pub fn id(self) -> u16 {
        match self {
            MessageKind::Header => u16::MAX,
            MessageKind::Connect => 0,
            MessageKind::ServerInfo => 1,
            MessageKind::Request => 2,
            MessageKind::Response => 3,
            MessageKind::RequestModelDef => 4,
            MessageKind::ModelDef => 5,
            MessageKind::RequestFrameOfData => 6,
            MessageKind::FrameOfData => 7,
            MessageKind::MessageString => 8,
            MessageKind::Disconnect => 9,
            MessageKind::KeepAlive => 10,
            MessageKind::DisconnectByTimeout => 11,
            MessageKind::EchoRequest => 12,
            MessageKind::EchoResponse => 13,
            MessageKind::Discovery => 14,
            MessageKind::UnrecognizedRequest => 100,
            MessageKind::Unknown(id) => id,
        }
    }
}

impl fmt::Display for MessageKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = match self {
            MessageKind::Header => "NatNet header",
            MessageKind::Connect => "NAT_CONNECT",
            MessageKind::ServerInfo => "NAT_SERVERINFO",
            MessageKind::Request => "NAT_REQUEST",
            MessageKind::Response => "NAT_RESPONSE",
            MessageKind::RequestModelDef => "NAT_REQUEST_MODELDEF",
            MessageKind::ModelDef => "NAT_MODELDEF",
            MessageKind::RequestFrameOfData => "NAT_REQUEST_FRAMEOFDATA",
            MessageKind::FrameOfData => "NAT_FRAMEOFDATA",
            MessageKind::MessageString => "NAT_MESSAGESTRING",
            MessageKind::Disconnect => "NAT_DISCONNECT",
            MessageKind::KeepAlive => "NAT_KEEPALIVE",
            MessageKind::DisconnectByTimeout => "NAT_DISCONNECTBYTIMEOUT",
            MessageKind::EchoRequest => "NAT_ECHOREQUEST",
            MessageKind::EchoResponse => "NAT_ECHORESPONSE",
            MessageKind::Discovery => "NAT_DISCOVERY",
            MessageKind::UnrecognizedRequest => "NAT_UNRECOGNIZED_REQUEST",
            MessageKind::Unknown(id) => return write!(f, "message id {id}"),
        };
        f.write_str(name)
    }
}

/// Splits a datagram into its kind and payload.
///
/// The header's `u16` length must match the payload: a longer declaration is a truncated
/// datagram; a shorter one leaves trailing bytes, an error when `strict` and cut off
/// otherwise. Payloads over 65 535 bytes (a large MODELDEF) wrap the length field, so
/// there the declared length must equal the payload length modulo 65 536.
pub fn split(datagram: &[u8], strict: bool) -> Result<(MessageKind, &[u8]), NatNetError> {
    let mut c = Cursor::new(datagram, MessageKind::Header);
    let header: [u8; HEADER_LEN] = c.array()?;
    let kind = MessageKind::from_id(u16::from_le_bytes([header[0], header[1]]));
    let declared = usize::from(u16::from_le_bytes([header[2], header[3]]));
    let payload = datagram.get(HEADER_LEN..).unwrap_or_default();
    let available = payload.len();
    let mismatch = NatNetError::DeclaredLength {
        message: kind,
        declared,
        available,
    };
    if available > MAX_PAYLOAD {
        return if available % (MAX_PAYLOAD + 1) == declared {
            Ok((kind, payload))
        } else {
            Err(mismatch)
        };
    }
    if declared > available || (strict && declared < available) {
        return Err(mismatch);
    }
    Ok((kind, payload.get(..declared).unwrap_or_default()))
}

/// A header and payload: one datagram. Payloads over 65 535 bytes are refused.
pub fn frame_datagram(kind: MessageKind, payload: &[u8]) -> Result<Vec<u8>, NatNetError> {
    let len = u16::try_from(payload.len()).map_err(|_| NatNetError::TooLong {
        message: kind,
        field: "payload",
        length: payload.len(),
        max: MAX_PAYLOAD,
    })?;
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(&kind.id().to_le_bytes());
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(payload);
    Ok(out)
}

/// An empty-payload datagram of `kind` (keep-alive, request-modeldef, disconnect, ...).
pub fn empty_datagram(kind: MessageKind) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN);
    out.extend_from_slice(&kind.id().to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out
}

/// NAT_CONNECT (or NAT_DISCOVERY, same layout): the client introduces itself.
///
/// Layout: `char name[256]`, `u8 version[4]` (the client application), `u8 natnet[4]`
/// (its NatNet library) — 264 bytes, as in `connect_packet_v3.bin`. NatNet 4.x clients
/// may append `u8 subscribed_only`, `u8 requested_bitstream[4]` and a NUL (270 bytes,
/// `NatNetClient.py`), asking a 4.x server for another bitstream version. An empty
/// payload (the SDK's `PacketClient.cpp` sends one) reads as all zeros.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ConnectRequest {
    /// The client's name (`NatNetLib` for the SDK's library).
    pub client_name: String,
    /// The client application's version.
    pub client_version: Version,
    /// The client's NatNet version.
    pub natnet_version: Version,
    /// NatNet 4.x: only send data the client subscribed to.
    pub subscribed_only: bool,
    /// NatNet 4.x: the bitstream version asked for (`None`: the server's own).
    pub requested_version: Option<Version>,
}

impl ConnectRequest {
    /// A connect as NaturalPoint's NatNetLib 3.0 sends it (`connect_packet_v3.bin`).
    ///
    /// ```
    /// use softctl_hw::natnet::{ConnectRequest, Version};
    /// let c = ConnectRequest::natnet_lib(Version::V3_0);
    /// assert_eq!(c.to_payload().unwrap().len(), 264);
    /// ```
    pub fn natnet_lib(version: Version) -> ConnectRequest {
        ConnectRequest {
            client_name: "NatNetLib".to_string(),
            client_version: version,
            natnet_version: version,
            subscribed_only: false,
            requested_version: None,
        }
    }

    fn decode(payload: &[u8], kind: MessageKind) -> Result<ConnectRequest, NatNetError> {
        if payload.is_empty() {
            return Ok(ConnectRequest::default());
        }
        let mut c = Cursor::new(payload, kind);
        let client_name = c.fixed_cstr(NAME_FIELD)?;
        let client_version = Version::from_bytes(c.array()?);
        let natnet_version = Version::from_bytes(c.array()?);
        let (subscribed_only, requested_version) = if c.remaining() >= 5 {
            let flag = c.u8()? != 0;
            let v = Version::from_bytes(c.array()?);
            (flag, (v != Version::default()).then_some(v))
        } else {
            (false, None)
        };
        Ok(ConnectRequest {
            client_name,
            client_version,
            natnet_version,
            subscribed_only,
            requested_version,
        })
    }

    /// The payload: 264 bytes, or 270 with the 4.x options when any is set.
    pub fn to_payload(&self) -> Result<Vec<u8>, NatNetError> {
        let mut w = Writer::new();
        w.fixed_cstr(
            &self.client_name,
            NAME_FIELD,
            MessageKind::Connect,
            "client name",
        )?;
        w.bytes(&self.client_version.to_bytes());
        w.bytes(&self.natnet_version.to_bytes());
        if self.subscribed_only || self.requested_version.is_some() {
            w.u8(u8::from(self.subscribed_only));
            w.bytes(&self.requested_version.unwrap_or_default().to_bytes());
            w.u8(0);
        }
        Ok(w.into_vec())
    }
}

/// NAT_ECHOREQUEST: a client clock sample for the server to echo (clock alignment).
/// Payload: `u64` client timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EchoRequest {
    /// Client timestamp, client clock ticks.
    pub client_timestamp: u64,
}

/// NAT_ECHORESPONSE: the echoed client timestamp and the server's receive time.
/// Payload: `u64` request timestamp, `u64` server timestamp (server high-resolution ticks,
/// SERVERINFO's `high_res_clock_frequency` per second).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EchoResponse {
    /// The client timestamp from the request.
    pub request_timestamp: u64,
    /// The server's timestamp, server ticks.
    pub server_timestamp: u64,
}

/// A decoded NatNet datagram.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Message {
    /// NAT_CONNECT.
    Connect(ConnectRequest),
    /// NAT_DISCOVERY (a connect broadcast to find servers).
    Discovery(ConnectRequest),
    /// NAT_SERVERINFO.
    ServerInfo(ServerInfo),
    /// NAT_REQUEST_MODELDEF.
    RequestModelDef,
    /// NAT_MODELDEF.
    ModelDef(ModelDef),
    /// NAT_REQUEST_FRAMEOFDATA.
    RequestFrameOfData,
    /// NAT_FRAMEOFDATA (boxed: far larger than the other variants).
    FrameOfData(Box<Frame>),
    /// NAT_KEEPALIVE.
    KeepAlive,
    /// NAT_DISCONNECT.
    Disconnect,
    /// NAT_ECHOREQUEST.
    EchoRequest(EchoRequest),
    /// NAT_ECHORESPONSE.
    EchoResponse(EchoResponse),
    /// NAT_REQUEST: a command string (`TestRequest`, `Bitstream`, ...).
    Request(String),
    /// NAT_RESPONSE: a 4-byte result code or a string, kept as bytes.
    Response(Vec<u8>),
    /// NAT_MESSAGESTRING.
    MessageString(String),
    /// NAT_UNRECOGNIZED_REQUEST.
    UnrecognizedRequest,
    /// Any other message, kept verbatim.
    Other {
        /// Message id.
        id: u16,
        /// Payload.
        payload: Vec<u8>,
    },
}

impl Message {
    /// The message's kind.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Connect(_) => MessageKind::Connect,
            Message::Discovery(_) => MessageKind::Discovery,
            Message::ServerInfo(_) => MessageKind::ServerInfo,
            Message::RequestModelDef => MessageKind::RequestModelDef,
            Message::ModelDef(_) => MessageKind::ModelDef,
            Message::RequestFrameOfData => MessageKind::RequestFrameOfData,
            Message::FrameOfData(_) => MessageKind::FrameOfData,
            Message::KeepAlive => MessageKind::KeepAlive,
            Message::Disconnect => MessageKind::Disconnect,
            Message::EchoRequest(_) => MessageKind::EchoRequest,
            Message::EchoResponse(_) => MessageKind::EchoResponse,
            Message::Request(_) => MessageKind::Request,
            Message::Response(_) => MessageKind::Response,
            Message::MessageString(_) => MessageKind::MessageString,
            Message::UnrecognizedRequest => MessageKind::UnrecognizedRequest,
            Message::Other { id, .. } => MessageKind::from_id(*id),
        }
    }

    /// Encodes the message as one datagram in the layout of `version` (which matters for
    /// NAT_MODELDEF and NAT_FRAMEOFDATA only).
    pub fn to_datagram(&self, version: Version) -> Result<Vec<u8>, NatNetError> {
        let kind = self.kind();
        let payload = match self {
            Message::Connect(c) | Message::Discovery(c) => c.to_payload()?,
            Message::ServerInfo(s) => s.to_payload()?,
            Message::ModelDef(m) => m.to_payload(version)?,
            Message::FrameOfData(f) => f.to_payload(version)?,
            Message::RequestModelDef
            | Message::RequestFrameOfData
            | Message::KeepAlive
            | Message::Disconnect
            | Message::UnrecognizedRequest => Vec::new(),
            Message::EchoRequest(e) => e.client_timestamp.to_le_bytes().to_vec(),
            Message::EchoResponse(e) => {
                let mut w = Writer::new();
                w.u64(e.request_timestamp);
                w.u64(e.server_timestamp);
                w.into_vec()
            }
            Message::Request(s) | Message::MessageString(s) => {
                let mut w = Writer::new();
                w.cstr(s, kind, "string")?;
                w.into_vec()
            }
            Message::Response(b) => b.clone(),
            Message::Other { payload, .. } => payload.clone(),
        };
        frame_datagram(kind, &payload)
    }
}

/// Decodes datagrams of one NatNet bitstream version.
///
/// Strict by default: trailing bytes, a non-zero end-of-data marker and a length that
/// disagrees with the header are errors, so a stream decoded with the wrong version fails
/// loudly instead of yielding shifted values. [`Decoder::lenient`] accepts them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decoder {
    version: Version,
    strict: bool,
}

impl Decoder {
    /// A strict decoder for `version` (refused unless 3.0, 3.1, 4.0 or 4.1).
    ///
    /// ```
    /// use softctl_hw::natnet::{Decoder, Message, Version};
    /// let d = Decoder::new(Version::V3_0).unwrap();
    /// assert_eq!(d.decode(&[10, 0, 0, 0]).unwrap(), Message::KeepAlive);
    /// assert!(d.decode(&[7, 0, 200, 0, 1]).is_err()); // truncated frame: an error, no panic
    /// ```
    pub fn new(version: Version) -> Result<Decoder, NatNetError> {
        version.check_supported()?;
        Ok(Decoder {
            version,
            strict: true,
        })
    }

    /// The same decoder, tolerant of trailing bytes and a non-zero end marker.
    pub fn lenient(self) -> Decoder {
        Decoder {
            strict: false,
            ..self
        }
    }

    /// The bitstream version.
    pub fn version(&self) -> Version {
        self.version
    }

    /// Whether trailing bytes are refused.
    pub fn is_strict(&self) -> bool {
        self.strict
    }

    /// Decodes one datagram.
    pub fn decode(&self, datagram: &[u8]) -> Result<Message, NatNetError> {
        let (kind, payload) = split(datagram, self.strict)?;
        let empty = |m: Message| -> Result<Message, NatNetError> {
            if self.strict && !payload.is_empty() {
                Err(NatNetError::TrailingBytes {
                    message: kind,
                    remaining: payload.len(),
                })
            } else {
                Ok(m)
            }
        };
        match kind {
            MessageKind::Connect => Ok(Message::Connect(ConnectRequest::decode(payload, kind)?)),
            MessageKind::Discovery => {
                Ok(Message::Discovery(ConnectRequest::decode(payload, kind)?))
            }
            MessageKind::ServerInfo => Ok(Message::ServerInfo(ServerInfo::from_payload(
                payload,
                self.strict,
            )?)),
            MessageKind::ModelDef => Ok(Message::ModelDef(ModelDef::from_payload(
                payload,
                self.version,
                self.strict,
            )?)),
            MessageKind::FrameOfData => Ok(Message::FrameOfData(Box::new(Frame::from_payload(
                payload,
                self.version,
                self.strict,
            )?))),
            MessageKind::RequestModelDef => empty(Message::RequestModelDef),
            MessageKind::RequestFrameOfData => empty(Message::RequestFrameOfData),
            MessageKind::KeepAlive => empty(Message::KeepAlive),
            MessageKind::Disconnect => empty(Message::Disconnect),
            MessageKind::UnrecognizedRequest => empty(Message::UnrecognizedRequest),
            MessageKind::EchoRequest => {
                let mut c = Cursor::new(payload, kind);
                let client_timestamp = c.u64()?;
                if self.strict {
                    c.finish()?;
                }
                Ok(Message::EchoRequest(EchoRequest { client_timestamp }))
            }
            MessageKind::EchoResponse => {
                let mut c = Cursor::new(payload, kind);
                let request_timestamp = c.u64()?;
                let server_timestamp = c.u64()?;
                if self.strict {
                    c.finish()?;
                }
                Ok(Message::EchoResponse(EchoResponse {
                    request_timestamp,
                    server_timestamp,
                }))
            }
            MessageKind::Request => Ok(Message::Request(Cursor::new(payload, kind).cstr()?)),
            MessageKind::MessageString => {
                Ok(Message::MessageString(Cursor::new(payload, kind).cstr()?))
            }
            MessageKind::Response => Ok(Message::Response(payload.to_vec())),
            MessageKind::Header | MessageKind::DisconnectByTimeout | MessageKind::Unknown(_) => {
                Ok(Message::Other {
                    id: kind.id(),
                    payload: payload.to_vec(),
                })
            }
        }
    }
}
