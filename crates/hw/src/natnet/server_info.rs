//! [`ServerInfo`]: NAT_SERVERINFO, the server's answer to a connect.
//!
//! Layout (NatNet 3.0 and later, 279 bytes; `serverinfo_packet_v3.bin`):
//!
//! | payload offset | field |
//! |---|---|
//! | 0 | `char application_name[256]`: text to the first NUL (Motive leaves stale bytes after it) |
//! | 256 | `u8 application_version[4]` |
//! | 260 | `u8 natnet_version[4]`: the bitstream version frames are encoded in |
//! | 264 | `u64 high_res_clock_frequency`: ticks per second of the frame timestamps |
//! | 272 | `u16 data_port` |
//! | 274 | `u8 is_multicast` |
//! | 275 | `u8 multicast_group[4]` |

use std::net::Ipv4Addr;

use super::message::{self, MessageKind};
use super::{NatNetError, Version};

/// A decoded NAT_SERVERINFO.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerInfo {
    /// Server application (`Motive`).
    pub application_name: String,
    /// Server application version (Motive 2.1.0.0).
    pub application_version: Version,
    /// NatNet bitstream version of the frames it sends.
    pub natnet_version: Version,
    /// Ticks per second of the high-resolution timestamps in frames and echo responses.
    pub high_res_clock_frequency: u64,
    /// UDP port of the data stream (1511 by default).
    pub data_port: u16,
    /// Whether the server streams multicast (otherwise unicast to each connected client).
    pub multicast: bool,
    /// Multicast group (239.255.42.99 by default).
    pub multicast_group: Ipv4Addr,
}

impl ServerInfo {
    /// Decodes a payload (after the header). `strict` refuses trailing bytes.
    pub fn from_payload(payload: &[u8], strict: bool) -> Result<ServerInfo, NatNetError> {
        let policy = if strict {
            natnet::ParsePolicy::Strict
        } else {
            natnet::ParsePolicy::Compatible
        };
        let s = natnet::ServerInfo::parse_payload_with_policy(payload, policy)
            .map_err(|e| NatNetError::from_crate(MessageKind::ServerInfo, e))?;
        Ok(ServerInfo {
            application_name: s.application_name,
            application_version: Version::from_natnet(s.server_version),
            natnet_version: Version::from_natnet(s.protocol_version),
            high_res_clock_frequency: s.high_res_clock_frequency,
            data_port: s.connection.data_port,
            multicast: s.connection.multicast,
            multicast_group: Ipv4Addr::from(s.connection.multicast_group),
        })
    }

    /// Decodes a whole datagram (strict).
    ///
    /// ```
    /// use softctl_hw::natnet::{ServerInfo, Version};
    /// let info = ServerInfo::new("Motive", Version::V4_1);
    /// let back = ServerInfo::from_datagram(&info.to_datagram().unwrap()).unwrap();
    /// assert_eq!(back, info);
    /// ```
    pub fn from_datagram(datagram: &[u8]) -> Result<ServerInfo, NatNetError> {
        match message::split(datagram, true)? {
            (MessageKind::ServerInfo, payload) => ServerInfo::from_payload(payload, true),
            (found, _) => Err(NatNetError::UnexpectedMessage {
                expected: MessageKind::ServerInfo,
                found,
            }),
        }
    }

    /// A server `name` speaking `version`, with Motive's defaults: 1511, multicast
    /// 239.255.42.99, a 10 MHz clock.
    pub fn new(name: &str, version: Version) -> ServerInfo {
        ServerInfo {
            application_name: name.to_string(),
            application_version: Version::new(3, 1, 0, 0),
            natnet_version: version,
            high_res_clock_frequency: 10_000_000,
            data_port: 1511,
            multicast: true,
            multicast_group: Ipv4Addr::new(239, 255, 42, 99),
        }
    }

    /// The payload (279 bytes; the name NUL-padded, so stale bytes after it are not kept).
    pub fn to_payload(&self) -> Result<Vec<u8>, NatNetError> {
        let s = natnet::ServerInfo {
            application_name: self.application_name.clone(),
            server_version: self.application_version.to_natnet(),
            protocol_version: self.natnet_version.to_natnet(),
            high_res_clock_frequency: self.high_res_clock_frequency,
            connection: natnet::ConnectionInfo {
                data_port: self.data_port,
                multicast: self.multicast,
                multicast_group: self.multicast_group.octets(),
            },
        };
        s.to_payload()
            .map_err(|e| NatNetError::from_crate(MessageKind::ServerInfo, e))
    }

    /// The whole datagram.
    pub fn to_datagram(&self) -> Result<Vec<u8>, NatNetError> {
        message::frame_datagram(MessageKind::ServerInfo, &self.to_payload()?)
    }

    /// Converts a tick count or difference of the server clock to seconds (`None` when
    /// the frequency is 0).
    pub fn ticks_to_seconds(&self, ticks: u64) -> Option<f64> {
        // Precision: u64 → f64 is exact below 2^53 ticks (28 years at 10 MHz).
        (self.high_res_clock_frequency > 0)
            .then(|| ticks as f64 / self.high_res_clock_frequency as f64)
    }
}
