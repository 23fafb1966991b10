//! [`NatNetClient`]: connect to Motive, read the model definitions, receive frames.
//!
//! Plain `std::net::UdpSocket`s, no threads and no async runtime: the caller drives
//! [`NatNetClient::next_frame`], which returns a frame or a typed
//! [`NatNetError::Timeout`] within [`ClientConfig::receive_timeout`], never blocking longer.
//!
//! The exchange follows the NatNet SDK's `NatNetClient.py`:
//!
//! 1. The command socket (bound to an ephemeral port) sends NAT_CONNECT to the server's
//!    command port (1510) and waits for NAT_SERVERINFO, which names the bitstream version.
//! 2. NAT_REQUEST_MODELDEF on the same socket is answered with NAT_MODELDEF.
//! 3. Frames: with [`Transport::Unicast`] the server sends them to the address the connect
//!    came from (the command socket), and the client sends NAT_KEEPALIVE there every
//!    [`ClientConfig::keep_alive`] (1 s) so the server keeps streaming; with
//!    [`Transport::Multicast`] a data socket bound to the data port (1511) joins the group
//!    (239.255.42.99) and no keep-alive is needed.
//!
//! Datagrams that do not decode are counted ([`ClientStats`]) and skipped: one corrupt
//! datagram does not end the stream. Unicast datagrams from another host than the server
//! are ignored (peer filtering, not authentication).

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::time::{Duration, Instant};

use super::message::{self, MessageKind};
use super::{ConnectRequest, Decoder, Frame, Message, ModelDef, NatNetError, ServerInfo, Version};

/// Largest UDP payload: the receive buffer size.
const MAX_DATAGRAM: usize = 65_536;

/// Most datagrams [`NatNetClient::try_next_frame`] reads in one call.
pub const MAX_POLLED: usize = 256;

/// Frames received while waiting for a MODELDEF are kept, up to this many.
const MAX_PENDING: usize = 64;

/// How frames reach the client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// The server sends frames to this client's command socket; keep-alives keep it going.
    Unicast,
    /// The server multicasts frames to `group` on the data port.
    Multicast {
        /// The group (Motive's default [`super::MULTICAST_GROUP`], 239.255.42.99).
        group: Ipv4Addr,
        /// Local interface to join on (`0.0.0.0`: the system's choice; `127.0.0.1` for a
        /// server on this host).
        interface: Ipv4Addr,
    },
}

/// Where and how to connect.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientConfig {
    /// The Motive host.
    pub server: Ipv4Addr,
    /// Local address the sockets bind to (`0.0.0.0`: any).
    pub local: Ipv4Addr,
    /// Server command port. Default 1510.
    pub command_port: u16,
    /// Data port (multicast only). Default 1511.
    pub data_port: u16,
    /// Unicast or multicast. Default unicast.
    pub transport: Transport,
    /// Interval of NAT_KEEPALIVE in unicast. Default 1 s.
    pub keep_alive: Duration,
    /// Wait for each handshake reply (SERVERINFO, MODELDEF). Default 1 s.
    pub reply_timeout: Duration,
    /// Connect attempts before giving up. Default 3.
    pub connect_attempts: u32,
    /// Longest wait in [`NatNetClient::next_frame`]. Default 0.5 s.
    pub receive_timeout: Duration,
    /// Decode with this version instead of the one SERVERINFO announces.
    pub version_override: Option<Version>,
    /// Our name in NAT_CONNECT.
    pub client_name: String,
}

impl Default for ClientConfig {
    fn default() -> Self {
        ClientConfig {
            server: Ipv4Addr::LOCALHOST,
            local: Ipv4Addr::UNSPECIFIED,
            command_port: super::COMMAND_PORT,
            data_port: super::DATA_PORT,
            transport: Transport::Unicast,
            keep_alive: Duration::from_secs(1),
            reply_timeout: Duration::from_secs(1),
            connect_attempts: 3,
            receive_timeout: Duration::from_millis(500),
            version_override: None,
            client_name: "softctl".to_string(),
        }
    }
}

impl ClientConfig {
    /// Checks the configuration; every constructor calls it.
    pub fn validate(&self) -> Result<(), NatNetError> {
        let nonzero = |d: Duration, field| {
            if d.is_zero() {
                Err(NatNetError::Config {
                    field,
                    reason: "must be positive",
                })
            } else {
                Ok(())
            }
        };
        nonzero(self.keep_alive, "keep_alive")?;
        nonzero(self.reply_timeout, "reply_timeout")?;
        nonzero(self.receive_timeout, "receive_timeout")?;
        if self.connect_attempts == 0 {
            return Err(NatNetError::Config {
                field: "connect_attempts",
                reason: "must be at least 1",
            });
        }
        if self.command_port == 0 {
            return Err(NatNetError::Config {
                field: "command_port",
                reason: "must not be 0",
            });
        }
        if let Transport::Multicast { group, .. } = self.transport {
            if !group.is_multicast() {
                return Err(NatNetError::Config {
                    field: "transport.group",
                    reason: "is not a multicast address (224.0.0.0/4)",
                });
            }
            if self.data_port == 0 {
                return Err(NatNetError::Config {
                    field: "data_port",
                    reason: "must not be 0 for multicast",
                });
            }
        }
        if let Some(v) = self.version_override {
            v.check_supported()?;
        }
        Ok(())
    }
}

/// What the client has received so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClientStats {
    /// Frames returned by [`NatNetClient::next_frame`].
    pub frames: u64,
    /// Datagrams that did not decode (skipped).
    pub decode_errors: u64,
    /// Datagrams of other kinds, or from other hosts (ignored).
    pub ignored: u64,
    /// Keep-alives sent.
    pub keep_alives: u64,
}

/// A connected NatNet client.
pub struct NatNetClient {
    config: ClientConfig,
    command: UdpSocket,
    data: Option<UdpSocket>,
    server_addr: SocketAddr,
    server_info: ServerInfo,
    decoder: Decoder,
    model_def: Option<ModelDef>,
    pending: VecDeque<Frame>,
    last_keep_alive: Instant,
    last_decode_error: Option<String>,
    stats: ClientStats,
    buf: Vec<u8>,
}

impl std::fmt::Debug for NatNetClient {
    // not the 64 KiB receive buffer
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NatNetClient")
            .field("server_addr", &self.server_addr)
            .field("transport", &self.config.transport)
            .field("version", &self.decoder.version())
            .field("pending", &self.pending.len())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl NatNetClient {
    /// Connects: NAT_CONNECT until NAT_SERVERINFO arrives, then (multicast) joins the group.
    ///
    /// ```no_run
    /// use softctl_hw::natnet::{ClientConfig, NatNetClient};
    /// let mut client = NatNetClient::connect(ClientConfig {
    ///     server: "192.168.0.106".parse().unwrap(),
    ///     ..ClientConfig::default()
    /// })?;
    /// let models = client.request_model_def()?.clone();
    /// let frame = client.next_frame()?;
    /// # Ok::<(), softctl_hw::natnet::NatNetError>(())
    /// ```
    pub fn connect(config: ClientConfig) -> Result<NatNetClient, NatNetError> {
        config.validate()?;
        let command = UdpSocket::bind(SocketAddrV4::new(config.local, 0))
            .map_err(NatNetError::io("bind command socket"))?;
        let server_addr = SocketAddr::V4(SocketAddrV4::new(config.server, config.command_port));
        let connect = message::frame_datagram(
            MessageKind::Connect,
            &ConnectRequest {
                client_name: config.client_name.clone(),
                client_version: Version::V4_1,
                natnet_version: Version::V4_1,
                subscribed_only: false,
                requested_version: None,
            }
            .to_payload()?,
        )?;
        let mut buf = vec![0u8; MAX_DATAGRAM];
        let mut server_info = None;
        for _ in 0..config.connect_attempts {
            command
                .send_to(&connect, server_addr)
                .map_err(NatNetError::io("send NAT_CONNECT"))?;
            let deadline = Instant::now() + config.reply_timeout;
            while let Some((n, src)) = recv_until(&command, &mut buf, deadline)? {
                if src.ip() != server_addr.ip() {
                    continue;
                }
                let reply = buf.get(..n).unwrap_or_default();
                if let Ok((MessageKind::ServerInfo, payload)) = message::split(reply, false)
                    && let Ok(info) = ServerInfo::from_payload(payload, false)
                {
                    server_info = Some(info);
                    break;
                }
            }
            if server_info.is_some() {
                break;
            }
        }
        let server_info = server_info.ok_or(NatNetError::Timeout {
            what: MessageKind::ServerInfo,
            waited: config.reply_timeout * config.connect_attempts,
        })?;
        let version = config
            .version_override
            .unwrap_or(server_info.natnet_version);
        let decoder = Decoder::new(version)?;
        let data = match config.transport {
            Transport::Unicast => None,
            Transport::Multicast { group, interface } => Some(multicast_socket(
                config.local,
                config.data_port,
                group,
                interface,
            )?),
        };
        Ok(NatNetClient {
            config,
            command,
            data,
            server_addr,
            server_info,
            decoder,
            model_def: None,
            pending: VecDeque::new(),
            last_keep_alive: Instant::now(),
            last_decode_error: None,
            stats: ClientStats::default(),
            buf,
        })
    }

    /// The server's NAT_SERVERINFO.
    pub fn server_info(&self) -> &ServerInfo {
        &self.server_info
    }

    /// The bitstream version frames are decoded with.
    pub fn version(&self) -> Version {
        self.decoder.version()
    }

    /// The last MODELDEF received, if any.
    pub fn model_def(&self) -> Option<&ModelDef> {
        self.model_def.as_ref()
    }

    /// Counters of what was received.
    pub fn stats(&self) -> ClientStats {
        self.stats
    }

    /// The last decode error, one line (corrupt datagrams are skipped, this keeps why).
    pub fn last_decode_error(&self) -> Option<&str> {
        self.last_decode_error.as_deref()
    }

    /// The local address of the command socket (unicast frames arrive here).
    pub fn local_addr(&self) -> Result<SocketAddr, NatNetError> {
        self.command
            .local_addr()
            .map_err(NatNetError::io("command socket address"))
    }

    /// Asks for the data descriptions and waits for them (frames arriving meanwhile are
    /// kept for [`NatNetClient::next_frame`]).
    pub fn request_model_def(&mut self) -> Result<&ModelDef, NatNetError> {
        let request = message::empty_datagram(MessageKind::RequestModelDef);
        self.model_def = None;
        for _ in 0..self.config.connect_attempts {
            self.command
                .send_to(&request, self.server_addr)
                .map_err(NatNetError::io("send NAT_REQUEST_MODELDEF"))?;
            let deadline = Instant::now() + self.config.reply_timeout;
            while let Some((n, src)) = recv_until(&self.command, &mut self.buf, deadline)? {
                if src.ip() != self.server_addr.ip() {
                    self.stats.ignored += 1;
                    continue;
                }
                match self.decoder.decode(self.buf.get(..n).unwrap_or_default()) {
                    Ok(Message::ModelDef(m)) => {
                        return Ok(self.model_def.insert(m));
                    }
                    Ok(Message::FrameOfData(f)) => {
                        if self.pending.len() == MAX_PENDING {
                            self.pending.pop_front();
                        }
                        self.pending.push_back(*f);
                    }
                    Ok(_) => self.stats.ignored += 1,
                    Err(e) => self.note_decode_error(&e),
                }
            }
        }
        Err(NatNetError::Timeout {
            what: MessageKind::ModelDef,
            waited: self.config.reply_timeout * self.config.connect_attempts,
        })
    }

    /// The next frame, or [`NatNetError::Timeout`] after [`ClientConfig::receive_timeout`].
    /// Sends keep-alives as they fall due (unicast).
    pub fn next_frame(&mut self) -> Result<Frame, NatNetError> {
        let start = Instant::now();
        match self.next_frame_until(start + self.config.receive_timeout)? {
            Some(f) => Ok(f),
            None => Err(NatNetError::Timeout {
                what: MessageKind::FrameOfData,
                waited: start.elapsed(),
            }),
        }
    }

    /// The next frame if one arrives before `deadline`, `None` once it has passed (a loop
    /// on the mocap clock waits for a frame this way, with its own deadline). Sends
    /// keep-alives as they fall due (unicast).
    pub fn next_frame_until(&mut self, deadline: Instant) -> Result<Option<Frame>, NatNetError> {
        if let Some(f) = self.pending.pop_front() {
            self.stats.frames += 1;
            return Ok(Some(f));
        }
        loop {
            self.keep_alive_if_due()?;
            if Instant::now() >= deadline {
                return Ok(None);
            }
            let wake = match self.config.transport {
                Transport::Unicast => deadline.min(self.last_keep_alive + self.config.keep_alive),
                Transport::Multicast { .. } => deadline,
            };
            let socket = self.data.as_ref().unwrap_or(&self.command);
            let Some((n, src)) = recv_until(socket, &mut self.buf, wake)? else {
                continue;
            };
            if let Some(f) = self.accept(n, src) {
                return Ok(Some(f));
            }
        }
    }

    /// A frame that has already arrived, without waiting: `None` when none is queued (or
    /// when [`MAX_POLLED`] datagrams in a row were no frame: a flood cannot hold the caller).
    /// A loop that fell behind calls it until `None` to catch up to the newest frame.
    pub fn try_next_frame(&mut self) -> Result<Option<Frame>, NatNetError> {
        if let Some(f) = self.pending.pop_front() {
            self.stats.frames += 1;
            return Ok(Some(f));
        }
        self.keep_alive_if_due()?;
        let socket = self.data.as_ref().unwrap_or(&self.command);
        socket
            .set_nonblocking(true)
            .map_err(NatNetError::io("switch to non-blocking"))?;
        let mut polled = 0;
        let result = loop {
            if polled == MAX_POLLED {
                break Ok(None);
            }
            polled += 1;
            let socket = self.data.as_ref().unwrap_or(&self.command);
            match socket.recv_from(&mut self.buf) {
                Ok((n, src)) => {
                    if let Some(f) = self.accept(n, src) {
                        break Ok(Some(f));
                    }
                }
                Err(e) => match e.kind() {
                    ErrorKind::WouldBlock => break Ok(None),
                    ErrorKind::Interrupted
                    | ErrorKind::ConnectionRefused
                    | ErrorKind::ConnectionReset => {}
                    _ => break Err(NatNetError::io("receive")(e)),
                },
            }
        };
        let socket = self.data.as_ref().unwrap_or(&self.command);
        socket
            .set_nonblocking(false)
            .map_err(NatNetError::io("switch back to blocking"))?;
        result
    }

    /// Judges one received datagram: a frame is returned, anything else kept or counted.
    fn accept(&mut self, n: usize, src: SocketAddr) -> Option<Frame> {
        if self.data.is_none() && src.ip() != self.server_addr.ip() {
            self.stats.ignored += 1;
            return None;
        }
        match self.decoder.decode(self.buf.get(..n).unwrap_or_default()) {
            Ok(Message::FrameOfData(f)) => {
                self.stats.frames += 1;
                return Some(*f);
            }
            Ok(Message::ModelDef(m)) => self.model_def = Some(m),
            Ok(_) => self.stats.ignored += 1,
            Err(e) => self.note_decode_error(&e),
        }
        None
    }

    /// Sends NAT_DISCONNECT (best effort) and closes the sockets.
    pub fn disconnect(self) {
        drop(self);
    }

    fn keep_alive_if_due(&mut self) -> Result<(), NatNetError> {
        if self.config.transport == Transport::Unicast
            && self.last_keep_alive.elapsed() >= self.config.keep_alive
        {
            self.command
                .send_to(
                    &message::empty_datagram(MessageKind::KeepAlive),
                    self.server_addr,
                )
                .map_err(NatNetError::io("send NAT_KEEPALIVE"))?;
            self.last_keep_alive = Instant::now();
            self.stats.keep_alives += 1;
        }
        Ok(())
    }

    fn note_decode_error(&mut self, e: &NatNetError) {
        self.stats.decode_errors += 1;
        self.last_decode_error = Some(e.to_string());
    }
}

impl Drop for NatNetClient {
    fn drop(&mut self) {
        // Best effort: a server that misses it times the client out.
        let _ = self.command.send_to(
            &message::empty_datagram(MessageKind::Disconnect),
            self.server_addr,
        );
    }
}

/// One datagram before `deadline`, or `None` once it has passed.
pub(crate) fn recv_until(
    socket: &UdpSocket,
    buf: &mut [u8],
    deadline: Instant,
) -> Result<Option<(usize, SocketAddr)>, NatNetError> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        // A zero timeout would mean "block forever": never pass one.
        socket
            .set_read_timeout(Some(left.max(Duration::from_millis(1))))
            .map_err(NatNetError::io("set receive timeout"))?;
        match socket.recv_from(buf) {
            Ok(got) => return Ok(Some(got)),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock
                        | ErrorKind::TimedOut
                        | ErrorKind::Interrupted
                        | ErrorKind::ConnectionRefused
                        | ErrorKind::ConnectionReset
                ) =>
            {
                // Timeouts loop back to the deadline check; an ICMP "port unreachable"
                // from an earlier send (the server not up yet) is not fatal either.
                continue;
            }
            Err(e) => return Err(NatNetError::io("receive")(e)),
        }
    }
}

/// A socket on `port` that joined `group` on `interface`, sharing the port
/// (SO_REUSEADDR) as the SDK's clients do.
fn multicast_socket(
    local: Ipv4Addr,
    port: u16,
    group: Ipv4Addr,
    interface: Ipv4Addr,
) -> Result<UdpSocket, NatNetError> {
    use socket2::{Domain, Protocol, Socket, Type};
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
        .map_err(NatNetError::io("create data socket"))?;
    s.set_reuse_address(true)
        .map_err(NatNetError::io("set SO_REUSEADDR on data socket"))?;
    s.bind(&SocketAddr::V4(SocketAddrV4::new(local, port)).into())
        .map_err(NatNetError::io("bind data socket"))?;
    s.join_multicast_v4(&group, &interface)
        .map_err(NatNetError::io("join multicast group"))?;
    Ok(s.into())
}
