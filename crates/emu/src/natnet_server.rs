//! [`TestServer`]: a NatNet server for tests and demos, speaking the real packet layout.
//!
//! It answers on its command socket the way Motive does:
//!
//! | request | answer |
//! |---|---|
//! | NAT_CONNECT (NAT_PING) | NAT_SERVERINFO; a unicast server starts streaming to the sender |
//! | NAT_DISCOVERY | NAT_SERVERINFO |
//! | NAT_KEEPALIVE | none; keeps the sender's unicast stream alive |
//! | NAT_REQUEST_MODELDEF | NAT_MODELDEF |
//! | NAT_REQUEST_FRAMEOFDATA | the last frame sent (NAT_UNRECOGNIZED_REQUEST before the first) |
//! | NAT_ECHOREQUEST | NAT_ECHORESPONSE with the server clock |
//! | NAT_DISCONNECT | none; stops streaming to the sender |
//! | anything else | NAT_UNRECOGNIZED_REQUEST (undecodable datagrams are counted and dropped) |
//!
//! and streams frames at [`TestServerConfig::frame_rate`], produced by a callback: unicast
//! to every client heard from within [`TestServerConfig::client_timeout`], or multicast
//! to the group. [`TestServer::start_raw`] takes raw datagrams instead, for fault
//! injection (corrupt, reordered, missing, frozen frames).
//!
//! Loopback only by design: it binds 127.0.0.1 by default, and multicast leaves through
//! the 127.0.0.1 interface with TTL 0 (delivered on this host, never transmitted).
//! A background thread runs it (and one reads its command socket, `crate::inbox`);
//! [`TestServer::stop`] (or drop) ends them within ~30 ms.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use softctl_hw::natnet::message::{self, MessageKind};
use softctl_hw::natnet::{
    DATA_PORT, Decoder, EchoResponse, Frame, MULTICAST_GROUP, Message, ModelDef, ServerInfo,
    Version,
};

use crate::Error;
use crate::inbox::Inbox;

/// Longest the server loop sleeps between checks of the stop flag.
const POLL: Duration = Duration::from_millis(20);

/// Most frames sent at once to catch up after a stall.
const MAX_CATCH_UP: u32 = 4;

/// How a [`TestServer`] streams.
#[derive(Debug, Clone, PartialEq)]
pub struct MulticastConfig {
    /// Group. Default 239.255.42.99.
    pub group: Ipv4Addr,
    /// Data port. `0` is refused (the client must know it). Default 1511.
    pub port: u16,
    /// Interface the datagrams leave by. Default 127.0.0.1.
    pub interface: Ipv4Addr,
    /// Multicast TTL. Default 0: looped back to this host only.
    pub ttl: u32,
}

impl Default for MulticastConfig {
    fn default() -> Self {
        MulticastConfig {
            group: MULTICAST_GROUP,
            port: DATA_PORT,
            interface: Ipv4Addr::LOCALHOST,
            ttl: 0,
        }
    }
}

/// What a [`TestServer`] serves.
#[derive(Debug, Clone, PartialEq)]
pub struct TestServerConfig {
    /// Address of the command socket. Default 127.0.0.1.
    pub bind: Ipv4Addr,
    /// Command port; 0 (the default) picks a free one, see [`TestServer::command_addr`].
    pub command_port: u16,
    /// The NAT_SERVERINFO answer. Its `natnet_version` is the layout of everything
    /// encoded; its `multicast` flag and data port are set from `multicast` at start.
    pub server_info: ServerInfo,
    /// The NAT_MODELDEF answer.
    pub model_def: ModelDef,
    /// Frames per second. Default 120 (Motive's default rate).
    pub frame_rate: f64,
    /// `None`: unicast (the default); `Some`: multicast.
    pub multicast: Option<MulticastConfig>,
    /// A unicast client silent (no connect or keep-alive) this long stops receiving
    /// frames. Default 3 s.
    pub client_timeout: Duration,
}

impl Default for TestServerConfig {
    fn default() -> Self {
        let mut server_info = ServerInfo::new("softctl-testserver", Version::V4_1);
        server_info.multicast = false;
        TestServerConfig {
            bind: Ipv4Addr::LOCALHOST,
            command_port: 0,
            server_info,
            model_def: ModelDef::default(),
            frame_rate: 120.0,
            multicast: None,
            client_timeout: Duration::from_secs(3),
        }
    }
}

impl TestServerConfig {
    /// Checks the configuration (called by [`TestServer::start`]).
    pub fn validate(&self) -> Result<(), Error> {
        self.server_info.natnet_version.check_supported()?;
        if !(self.frame_rate.is_finite() && self.frame_rate > 0.0 && self.frame_rate <= 10_000.0) {
            return Err(Error::NatNetConfig {
                field: "frame_rate",
                reason: "must be in (0, 10000] Hz",
            });
        }
        if self.client_timeout.is_zero() {
            return Err(Error::NatNetConfig {
                field: "client_timeout",
                reason: "must be positive",
            });
        }
        if let Some(m) = &self.multicast {
            if !m.group.is_multicast() {
                return Err(Error::NatNetConfig {
                    field: "multicast.group",
                    reason: "is not a multicast address (224.0.0.0/4)",
                });
            }
            if m.port == 0 {
                return Err(Error::NatNetConfig {
                    field: "multicast.port",
                    reason: "must not be 0",
                });
            }
        }
        Ok(())
    }
}

/// Counters of a [`TestServer`]'s traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TestServerStats {
    /// NAT_CONNECT received.
    pub connects: u64,
    /// NAT_KEEPALIVE received.
    pub keep_alives: u64,
    /// NAT_REQUEST_MODELDEF received.
    pub model_def_requests: u64,
    /// NAT_ECHOREQUEST received.
    pub echo_requests: u64,
    /// NAT_DISCONNECT received.
    pub disconnects: u64,
    /// Command datagrams that did not decode.
    pub bad_requests: u64,
    /// Frame ticks (callback calls).
    pub ticks: u64,
    /// Data datagrams sent (one per client per datagram in unicast).
    pub datagrams_sent: u64,
}

/// A running test server; stops on [`TestServer::stop`] or drop.
#[derive(Debug)]
pub struct TestServer {
    command_addr: SocketAddr,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<TestServerStats>>,
    thread: Option<JoinHandle<()>>,
}

/// The raw-datagram callback: for tick `k` (0, 1, ...), the datagrams to send.
type RawSource = Box<dyn FnMut(u64) -> Vec<Vec<u8>> + Send>;

impl TestServer {
    /// Starts a server that sends `frames(k)` at tick `k`, encoded in the server's
    /// version; `None` sends nothing that tick (a dropped frame).
    ///
    /// ```
    /// use softctl_emu::natnet_server::{TestServer, TestServerConfig};
    /// use softctl_hw::natnet::{ClientConfig, Frame, NatNetClient};
    /// let server = TestServer::start(TestServerConfig::default(), |k| {
    ///     Some(Frame { frame_number: k as i32, ..Frame::default() })
    /// })?;
    /// let mut client = NatNetClient::connect(ClientConfig {
    ///     command_port: server.command_addr().port(),
    ///     ..ClientConfig::default()
    /// })?;
    /// let f = client.next_frame()?;
    /// assert!(f.frame_number >= 0);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn start<F>(config: TestServerConfig, mut frames: F) -> Result<TestServer, Error>
    where
        F: FnMut(u64) -> Option<Frame> + Send + 'static,
    {
        let version = config.server_info.natnet_version;
        TestServer::start_raw(config, move |k| match frames(k) {
            // A frame the layout cannot carry is a bug in the test: send nothing, the
            // client's timeout shows it.
            Some(f) => f.to_datagram(version).map(|d| vec![d]).unwrap_or_default(),
            None => Vec::new(),
        })
    }

    /// Starts a server that sends the raw datagrams `datagrams(k)` at tick `k`.
    pub fn start_raw<F>(mut config: TestServerConfig, datagrams: F) -> Result<TestServer, Error>
    where
        F: FnMut(u64) -> Vec<Vec<u8>> + Send + 'static,
    {
        config.validate()?;
        config.server_info.multicast = config.multicast.is_some();
        if let Some(m) = &config.multicast {
            config.server_info.multicast_group = m.group;
            config.server_info.data_port = m.port;
        }
        let version = config.server_info.natnet_version;
        let command = UdpSocket::bind(SocketAddrV4::new(config.bind, config.command_port))
            .map_err(io_error("bind test server command socket"))?;
        let command_addr = command
            .local_addr()
            .map_err(io_error("test server command address"))?;
        let data = match &config.multicast {
            Some(m) => Some(multicast_sender(config.bind, m)?),
            None => None,
        };
        // Encode the answers once: a model that cannot be encoded fails here, not later.
        let server_info = config.server_info.to_datagram()?;
        let model_def = config.model_def.to_datagram(version)?;
        let state = ServerLoop {
            decoder: Decoder::new(version)?.lenient(),
            command,
            data,
            multicast: config.multicast.clone(),
            server_info,
            model_def,
            period: Duration::from_secs_f64(1.0 / config.frame_rate),
            client_timeout: config.client_timeout,
            clock_hz: config.server_info.high_res_clock_frequency,
            clients: Vec::new(),
            last_frame: None,
            source: Box::new(datagrams),
        };
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(TestServerStats::default()));
        let thread = {
            let stop = Arc::clone(&stop);
            let stats = Arc::clone(&stats);
            std::thread::Builder::new()
                .name("natnet-testserver".to_string())
                .spawn(move || state.run(&stop, &stats))
                .map_err(io_error("spawn test server thread"))?
        };
        Ok(TestServer {
            command_addr,
            stop,
            stats,
            thread: Some(thread),
        })
    }

    /// The command socket's address (send NAT_CONNECT here).
    pub fn command_addr(&self) -> SocketAddr {
        self.command_addr
    }

    /// The counters so far.
    pub fn stats(&self) -> TestServerStats {
        *self.stats.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Stops the server and returns its final counters.
    pub fn stop(mut self) -> TestServerStats {
        self.shutdown();
        self.stats()
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            // A panic in the server thread is a test bug; its counters still stand.
            let _ = t.join();
        }
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// The server thread's state.
struct ServerLoop {
    decoder: Decoder,
    command: UdpSocket,
    data: Option<UdpSocket>,
    multicast: Option<MulticastConfig>,
    server_info: Vec<u8>,
    model_def: Vec<u8>,
    period: Duration,
    client_timeout: Duration,
    clock_hz: u64,
    /// Unicast clients and when each was last heard from.
    clients: Vec<(SocketAddr, Instant)>,
    last_frame: Option<Vec<u8>>,
    source: RawSource,
}

impl ServerLoop {
    fn run(mut self, stop: &AtomicBool, stats: &Mutex<TestServerStats>) {
        let start = Instant::now();
        let mut tick: u64 = 0;
        // the socket's own timeout sleeps in kernel ticks (8 ms for 1 ms): a 1 kHz tick
        // would go out at 125 Hz, frames in bunches (crate::inbox)
        let Ok(inbox) = Inbox::spawn(&self.command, "natnet-testserver-rx", 65_536) else {
            return;
        };
        while !stop.load(Ordering::Relaxed) {
            let next = start
                + self
                    .period
                    .saturating_mul(u32::try_from(tick).unwrap_or(u32::MAX));
            let wake = next.min(Instant::now() + POLL);
            // Socket errors end the server (the client then times out, as with a dead Motive).
            let Ok(got) = inbox.recv_until(wake) else {
                return;
            };
            if let Some((datagram, src)) = got {
                self.answer(&datagram, src, start, stats);
            }
            let mut sent = 0;
            while Instant::now()
                >= start
                    + self
                        .period
                        .saturating_mul(u32::try_from(tick).unwrap_or(u32::MAX))
                && sent < MAX_CATCH_UP
            {
                self.send_tick(tick, stats);
                tick += 1;
                sent += 1;
            }
        }
    }

    fn answer(
        &mut self,
        datagram: &[u8],
        src: SocketAddr,
        start: Instant,
        stats: &Mutex<TestServerStats>,
    ) {
        let mut s = stats.lock().unwrap_or_else(PoisonError::into_inner);
        let reply = match self.decoder.decode(datagram) {
            Err(_) => {
                s.bad_requests += 1;
                None
            }
            Ok(Message::Connect(_)) => {
                s.connects += 1;
                self.heard(src);
                Some(self.server_info.clone())
            }
            Ok(Message::Discovery(_)) => Some(self.server_info.clone()),
            Ok(Message::KeepAlive) => {
                s.keep_alives += 1;
                self.heard(src);
                None
            }
            Ok(Message::RequestModelDef) => {
                s.model_def_requests += 1;
                Some(self.model_def.clone())
            }
            Ok(Message::RequestFrameOfData) => Some(
                self.last_frame
                    .clone()
                    .unwrap_or_else(|| message::empty_datagram(MessageKind::UnrecognizedRequest)),
            ),
            Ok(Message::EchoRequest(e)) => {
                s.echo_requests += 1;
                let elapsed = start.elapsed().as_secs_f64();
                // Ticks of the announced clock since the server started.
                let server_timestamp = (elapsed * self.clock_hz as f64) as u64;
                Message::EchoResponse(EchoResponse {
                    request_timestamp: e.client_timestamp,
                    server_timestamp,
                })
                .to_datagram(self.decoder.version())
                .ok()
            }
            Ok(Message::Disconnect) => {
                s.disconnects += 1;
                self.clients.retain(|(a, _)| *a != src);
                None
            }
            Ok(_) => Some(message::empty_datagram(MessageKind::UnrecognizedRequest)),
        };
        drop(s);
        if let Some(r) = reply {
            // A client that went away: nothing to do (UDP).
            let _ = self.command.send_to(&r, src);
        }
    }

    fn heard(&mut self, src: SocketAddr) {
        let now = Instant::now();
        match self.clients.iter_mut().find(|(a, _)| *a == src) {
            Some(c) => c.1 = now,
            None => self.clients.push((src, now)),
        }
    }

    fn send_tick(&mut self, tick: u64, stats: &Mutex<TestServerStats>) {
        let datagrams = (self.source)(tick);
        let now = Instant::now();
        let timeout = self.client_timeout;
        self.clients
            .retain(|(_, t)| now.duration_since(*t) < timeout);
        let mut sent = 0;
        for d in &datagrams {
            match (&self.data, &self.multicast) {
                (Some(sock), Some(m)) => {
                    let to = SocketAddrV4::new(m.group, m.port);
                    sent += u64::from(sock.send_to(d, to).is_ok());
                }
                _ => {
                    for (addr, _) in &self.clients {
                        sent += u64::from(self.command.send_to(d, addr).is_ok());
                    }
                }
            }
        }
        if let Some(last) = datagrams.into_iter().last() {
            self.last_frame = Some(last);
        }
        let mut s = stats.lock().unwrap_or_else(PoisonError::into_inner);
        s.ticks += 1;
        s.datagrams_sent += sent;
    }
}

/// Wraps an I/O error with the operation that failed.
fn io_error(op: &'static str) -> impl FnOnce(std::io::Error) -> Error {
    move |source| Error::NatNetIo { op, source }
}

/// A sending socket for `m`, leaving by its interface with its TTL.
fn multicast_sender(bind: Ipv4Addr, m: &MulticastConfig) -> Result<UdpSocket, Error> {
    use socket2::{Domain, Protocol, Socket, Type};
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
        .map_err(io_error("create test server data socket"))?;
    s.set_multicast_if_v4(&m.interface)
        .map_err(io_error("set multicast interface"))?;
    s.set_multicast_ttl_v4(m.ttl)
        .map_err(io_error("set multicast TTL"))?;
    s.set_multicast_loop_v4(true)
        .map_err(io_error("set multicast loop"))?;
    s.bind(&SocketAddr::V4(SocketAddrV4::new(bind, 0)).into())
        .map_err(io_error("bind test server data socket"))?;
    Ok(s.into())
}
