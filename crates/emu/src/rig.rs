//! The rig emulator: the whole simulator behind the two network ends of a real rig, as
//! `softctl rig-sim` runs it and the rig tests use it.
//!
//! | end | what | built on |
//! |---|---|---|
//! | valve box | set-points in, measured pressures out, over the protocol of `docs/valvebox.md` | [`ValveBoxServer`] (the reference box on the simulator's 1 kHz pneumatics), real time |
//! | motion capture | a NatNet stream of the simulator's own noisy markers at its camera rate (50 Hz, or e.g. 120 Hz: [`Simulator::with_camera_period`]), real packet layout | [`TestServer`] (NAT_CONNECT, MODELDEF, keep-alive, unicast or multicast) |
//!
//! The box has the simulator's chamber count (n = 1..=8: a simulator built from
//! `SimParams::unit_with_channels`), and [`RigSim::rig_config`] writes it as the rig file's
//! `channels`.
//!
//! The simulator runs once, inside the valve box: its inner loop advances with the wall
//! clock, 1 ms at a time, holding the set-points the box applies. Every camera frame it
//! delivers ([`Simulator::markers`]: exposed every camera period, 20 ms unless the simulator
//! was built with another, delivered 8 ms later) is turned
//! into a NAT_FRAMEOFDATA from the box's thread and sent by the NatNet server's within a
//! few milliseconds. So a controller that closes the loop through both ends closes it
//! around the same physics, noise and dropouts as the in-process simulator.
//!
//! **What Motive would stream** ([`rig_model_def`], [`frame_of`]): two rigid bodies,
//! `base` (streaming id 1) and `tip` (id 2), of three markers each, marker sets `base`,
//! `tip` and `all`, and six labeled markers with ids 1:1-1:3 (β1-β3) and 2:1-2:3 (τ1-τ3).
//! Positions are in Motive's frame, metres: the actuator hangs from a bench, its Z_A along
//! Motive's −Y (Motive is Y-up), turned 30° about Y and offset ([`World::motive`]), so the
//! measurement's frame computation does real work. A marker the simulator drops is missing
//! from the frame; one in an occlusion burst is present, flagged occluded (Motive fills it
//! from the model). Rigid bodies are flagged untracked when one of their markers is
//! missing.
//!
//! **Faults**: the valve box's [`Faults`] (deaf after N datagrams, drop, corrupt,
//! duplicate, reorder replies); the same injector on the mocap stream (drop, duplicate,
//! reorder frames; NatNet has no checksum of its own, so a corrupted byte would pass
//! whenever the layout survives it: the stream faults leave corruption to the box's
//! CRC-protected link); and a frozen stream (no frame exposed after
//! [`RigSimConfig::freeze_after`]).

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex, PoisonError};

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use softctl_core::Channels;
use softctl_sim::{MarkerFrame, Simulator};

use softctl_hw::natnet::{
    DataSet, Frame, FrameTiming, LabeledMarker, MarkerId, MarkerSet, MarkerSetDef, ModelDef,
    RigidBody, RigidBodyDef, RigidBodyMarker, ServerInfo, Version,
};
use softctl_hw::rig::{RigConfig, TransportKind};
use softctl_hw::valvebox::{Command, CommandMode, Status, WireError};

use crate::Error;
use crate::natnet_server::{MulticastConfig, TestServer, TestServerConfig, TestServerStats};
use crate::valvebox::{
    BoxConfig, FaultInjector, Faults, Injected, Observer, ServerSummary, ServerThread,
    ValveBoxServer, ValveBoxSim,
};

/// Streaming id of the base rigid body.
pub const BASE_BODY: i32 = 1;
/// Streaming id of the tip rigid body.
pub const TIP_BODY: i32 = 2;
/// Motive's timestamp at the simulator's t = 0, s (an arbitrary uptime, as Motive's is).
pub const TIMESTAMP_AT_T0: f64 = 1000.0;
/// The NatNet server's tick rate, Hz: how often it looks for a delivered frame to send.
const NATNET_TICK_HZ: f64 = 1000.0;
/// Labeled-marker parameters of a seen marker: point-cloud solved, has model.
const SEEN: u16 = 0x02 | 0x08;
/// … and of an occluded one: the position is a model fill.
const OCCLUDED: u16 = 0x01 | 0x04 | 0x08;
/// Marker diameter, m.
const MARKER_SIZE: f32 = 0.0095;

/// Where the actuator sits in Motive's frame: `p_motive = rotation · p_actuator + origin`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct World {
    /// The actuator axes in Motive's frame (columns X_A, Y_A, Z_A).
    pub rotation: Rotation3<f64>,
    /// The actuator frame's origin (the base plate's centre) in Motive's frame, mm.
    pub origin: Vector3<f64>,
}

impl World {
    /// The emulator's rig: hanging from a bench 1.4 m up in Motive's Y-up frame, Z_A along
    /// −Y, turned 30° about Y.
    pub fn motive() -> World {
        // X_A → X, Y_A → Z, Z_A → −Y (right-handed: X × Z = −Y), then 30° about Y
        let hang = Rotation3::from_matrix_unchecked(Matrix3::new(
            1.0, 0.0, 0.0, //
            0.0, 0.0, -1.0, //
            0.0, 1.0, 0.0,
        ));
        let yaw = Rotation3::from_axis_angle(&Vector3::y_axis(), 30f64.to_radians());
        World {
            rotation: yaw * hang,
            origin: Vector3::new(250.0, 1400.0, -300.0),
        }
    }

    /// The identity: Motive's frame is the actuator frame.
    pub fn identity() -> World {
        World {
            rotation: Rotation3::identity(),
            origin: Vector3::zeros(),
        }
    }

    /// A point of the actuator frame (mm) in Motive's frame, metres as NatNet carries them.
    pub fn to_motive_m(&self, p: &Vector3<f64>) -> [f32; 3] {
        let w = (self.rotation * p + self.origin) / 1e3;
        [w.x as f32, w.y as f32, w.z as f32]
    }
}

/// The emulator's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RigSimConfig {
    /// Address both ends bind. Default 127.0.0.1.
    pub bind: Ipv4Addr,
    /// NatNet command port; 0 (default) picks a free one.
    pub natnet_port: u16,
    /// Valve-box port; 0 (default) picks a free one.
    pub valvebox_port: u16,
    /// NatNet bitstream version streamed. Default 4.1.
    pub natnet_version: Version,
    /// `None`: unicast (default); `Some`: multicast.
    pub multicast: Option<MulticastConfig>,
    /// The valve box.
    pub valvebox: BoxConfig,
    /// Faults on the box's replies.
    pub box_faults: Faults,
    /// Faults on the mocap stream: `drop`, `duplicate`, `reorder` (frames);
    /// `corrupt` and `stop_answering_after` are refused (module docs).
    pub mocap_faults: Faults,
    /// No frame exposed this long (simulated time, s) after the valve box's first datagram
    /// is streamed: a stream that freezes once a client is up and commanding, however long
    /// the client took to start.
    pub freeze_after: Option<f64>,
    /// The actuator's pose in Motive's frame. Default [`World::motive`].
    pub world: World,
}

impl Default for RigSimConfig {
    fn default() -> Self {
        RigSimConfig {
            bind: Ipv4Addr::LOCALHOST,
            natnet_port: 0,
            valvebox_port: 0,
            natnet_version: Version::V4_1,
            multicast: None,
            valvebox: BoxConfig::default(),
            box_faults: Faults::default(),
            mocap_faults: Faults::default(),
            freeze_after: None,
            world: World::motive(),
        }
    }
}

impl RigSimConfig {
    /// Checks the settings (called by [`RigSim::start`]).
    pub fn validate(&self) -> Result<(), Error> {
        self.valvebox.validate()?;
        self.box_faults.validate()?;
        self.mocap_faults.validate()?;
        if self.mocap_faults.corrupt > 0.0 {
            return Err(Error::Config {
                field: "mocap_faults.corrupt",
                value: self.mocap_faults.corrupt,
                reason: "is not emulated: NatNet has no checksum (use the box's corrupt)",
            });
        }
        if let Some(n) = self.mocap_faults.stop_answering_after {
            return Err(Error::Config {
                field: "mocap_faults.stop_answering_after",
                value: n as f64,
                reason: "is not a stream fault: use freeze_after",
            });
        }
        if let Some(t) = self.freeze_after
            && !(t.is_finite() && t >= 0.0)
        {
            return Err(Error::Config {
                field: "freeze_after",
                value: t,
                reason: "must be zero or positive seconds",
            });
        }
        Ok(())
    }
}

/// One datagram the valve box received, for a set-point log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    /// Box time when it was handled, µs since the emulator started.
    pub box_time_us: u64,
    /// The command, or why it was refused.
    pub command: Result<Command, WireError>,
    /// Whether the box answered (false: invalid, or the box had gone deaf).
    pub answered: bool,
    /// Whether the box applied it (an ARM of the box's channel count, ARMED afterwards and
    /// not stale).
    pub applied: bool,
}

/// A set-point log: called from the box's thread for every datagram it receives.
pub type SetpointLog = Box<dyn FnMut(&Received) + Send>;

/// What the emulator did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigSimSummary {
    /// The valve box's counters.
    pub valvebox: ServerSummary,
    /// The NatNet server's counters.
    pub natnet: TestServerStats,
    /// Camera frames delivered by the simulator and handed to the NatNet server.
    pub frames: u64,
    /// Frames not streamed because the stream was frozen.
    pub frozen: u64,
    /// What the mocap fault injector did.
    pub mocap_injected: Injected,
}

/// The NatNet MODELDEF of the emulated rig: rigid bodies `base` (1) and `tip` (2) with
/// their markers on a circle of `r_marker` mm (the tip's `tip_marker_height` mm above its
/// plate), and the marker sets `base`, `tip`, `all`.
pub fn rig_model_def(r_marker: f64, version: Version) -> ModelDef {
    let names = version.major >= 4;
    let body = |name: &str, id: i32| {
        let markers = (0..3)
            .map(|k| {
                let a = (120.0 * f64::from(k)).to_radians();
                RigidBodyMarker {
                    position: [
                        (r_marker * a.cos() / 1e3) as f32,
                        0.0,
                        (r_marker * a.sin() / 1e3) as f32,
                    ],
                    required_label: 0,
                    name: names.then(|| format!("{name}_{}", k + 1)),
                }
            })
            .collect();
        DataSet::RigidBody(RigidBodyDef {
            name: name.to_string(),
            id,
            parent_id: -1,
            offset: [0.0; 3],
            markers,
        })
    };
    let set = |name: &str, of: &[&str]| {
        DataSet::MarkerSet(MarkerSetDef {
            name: name.to_string(),
            marker_names: of
                .iter()
                .flat_map(|b| (1..=3).map(move |k| format!("{b}_{k}")))
                .collect(),
        })
    };
    ModelDef {
        datasets: vec![
            body("base", BASE_BODY),
            body("tip", TIP_BODY),
            set("base", &["base"]),
            set("tip", &["tip"]),
            set("all", &["base", "tip"]),
        ],
    }
}

/// The axes of three markers in the order of docs/simulator.md §4: X towards the first, Z
/// normal to their plane; `None` if degenerate.
fn marker_axes(m: &[Vector3<f64>; 3]) -> Option<UnitQuaternion<f64>> {
    let o = (m[0] + m[1] + m[2]) / 3.0;
    let x = (m[0] - o).try_normalize(1e-9)?;
    let z = (m[1] - m[0]).cross(&(m[2] - m[0])).try_normalize(1e-9)?;
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Some(UnitQuaternion::from_rotation_matrix(&r))
}

/// The NAT_FRAMEOFDATA Motive would stream for the simulator's frame `m` (module docs).
pub fn frame_of(m: &MarkerFrame, world: &World, clock_hz: u64) -> Frame {
    let mut f = Frame {
        frame_number: i32::try_from(m.number).unwrap_or(i32::MAX),
        ..Frame::default()
    };
    let rings = [(BASE_BODY, &m.base, 0usize), (TIP_BODY, &m.tip_markers, 3)];
    let mut all = Vec::with_capacity(6);
    for (body, ring, first) in rings {
        let mut positions = Vec::with_capacity(3);
        let mut complete = true;
        for (k, p) in ring.iter().enumerate() {
            let pos = world.to_motive_m(p);
            positions.push(pos);
            let dropped = m.dropped[first + k];
            let occluded = first == 3 && m.occluded[k];
            complete &= !(dropped || occluded);
            if dropped {
                continue;
            }
            f.labeled_markers.push(LabeledMarker {
                id: MarkerId::new(body as i16, k as u16 + 1),
                position: pos,
                size: MARKER_SIZE,
                params: if occluded { OCCLUDED } else { SEEN },
                residual: 0.0,
            });
        }
        all.extend_from_slice(&positions);
        f.marker_sets.push(MarkerSet {
            name: if body == BASE_BODY { "base" } else { "tip" }.to_string(),
            markers: positions,
        });
        // the body's pose: pivot at the markers' centroid, axes from the markers
        let centroid = (ring[0] + ring[1] + ring[2]) / 3.0;
        let q = marker_axes(ring)
            .map(|q| UnitQuaternion::from_rotation_matrix(&world.rotation) * q)
            .unwrap_or_else(UnitQuaternion::identity);
        f.rigid_bodies.push(RigidBody {
            id: body,
            position: world.to_motive_m(&centroid),
            orientation: [q.i as f32, q.j as f32, q.k as f32, q.w as f32],
            mean_error: 0.00015,
            params: u16::from(complete),
        });
    }
    f.marker_sets.push(MarkerSet {
        name: "all".to_string(),
        markers: all,
    });
    let stamp = m.t + TIMESTAMP_AT_T0;
    let ticks = |s: f64| (s.max(0.0) * clock_hz as f64) as u64;
    f.timing = FrameTiming {
        timestamp: stamp,
        camera_mid_exposure: ticks(stamp),
        camera_data_received: ticks(stamp + 0.006),
        transmit: ticks(stamp + 0.008),
        ..FrameTiming::default()
    };
    f
}

/// The box's observer: streams each delivered frame, logs each datagram.
struct RigObserver {
    frames: Sender<Vec<u8>>,
    version: Version,
    world: World,
    clock_hz: u64,
    freeze_after: Option<f64>,
    /// Simulated time of the box's first datagram.
    first_datagram: Option<f64>,
    last: Option<u64>,
    counts: Arc<Counts>,
    log: Option<SetpointLog>,
}

impl std::fmt::Debug for RigObserver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigObserver")
            .field("version", &self.version)
            .field("last", &self.last)
            .finish_non_exhaustive()
    }
}

#[derive(Debug, Default)]
struct Counts {
    frames: AtomicU64,
    frozen: AtomicU64,
}

impl Observer for RigObserver {
    fn received(&mut self, datagram: &[u8], valvebox: &ValveBoxSim, status: Option<&Status>) {
        self.first_datagram
            .get_or_insert_with(|| valvebox.simulator().time());
        if let Some(log) = self.log.as_mut() {
            let command = Command::decode_any(datagram);
            // a command of another count is answered, never applied
            let applied = matches!(&command, Ok(c) if c.mode == CommandMode::Arm
                && c.channels() == valvebox.channels())
                && status.is_some_and(Status::is_applying);
            log(&Received {
                box_time_us: valvebox.time_us(),
                command,
                answered: status.is_some(),
                applied,
            });
        }
    }

    fn advanced(&mut self, valvebox: &ValveBoxSim) {
        let m = valvebox.simulator().markers();
        if self.last == Some(m.number) {
            return;
        }
        self.last = Some(m.number);
        if let (Some(after), Some(t0)) = (self.freeze_after, self.first_datagram)
            && m.t >= t0 + after
        {
            self.counts.frozen.fetch_add(1, Ordering::Relaxed);
            return;
        }
        if let Ok(d) = frame_of(m, &self.world, self.clock_hz).to_datagram(self.version) {
            self.counts.frames.fetch_add(1, Ordering::Relaxed);
            // the NatNet end has stopped: nothing to stream to
            let _ = self.frames.send(d);
        }
    }
}

/// A running emulator; stops on [`RigSim::stop`] or drop.
#[derive(Debug)]
pub struct RigSim {
    natnet: Option<TestServer>,
    valvebox: Option<ServerThread>,
    natnet_addr: SocketAddr,
    valvebox_addr: SocketAddr,
    multicast: Option<MulticastConfig>,
    /// The simulator's camera period, s: the stream's frame period.
    frame_period: f64,
    /// The simulator's chamber count: the box's channels.
    channels: Channels,
    counts: Arc<Counts>,
    injected: Arc<Mutex<Injected>>,
}

impl RigSim {
    /// Starts both ends around `sim` (its state now is the rig's at power-up); `log`, if
    /// given, sees every datagram the box receives.
    ///
    /// ```
    /// use softctl_emu::rig::{RigSim, RigSimConfig};
    /// use softctl_sim::{SimParams, Simulator};
    /// let sim = Simulator::new(SimParams::default(), 0)?;
    /// let rig = RigSim::start(sim, RigSimConfig::default(), None)?;
    /// println!("NatNet on {}, valve box on {}", rig.natnet_addr(), rig.valvebox_addr());
    /// let summary = rig.stop();
    /// assert_eq!(summary.valvebox.received, 0);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn start(
        sim: Simulator,
        config: RigSimConfig,
        log: Option<SetpointLog>,
    ) -> Result<RigSim, Error> {
        config.validate()?;
        let r_marker = sim.params().mocap.r_marker * 1e3;
        let frame_period = sim.camera_period();
        let channels = sim.channels();
        let mut server_info = ServerInfo::new("softctl rig-sim", config.natnet_version);
        server_info.application_version = Version::new(3, 1, 0, 0);
        let clock_hz = server_info.high_res_clock_frequency;
        let (tx, rx): (Sender<Vec<u8>>, Receiver<Vec<u8>>) = mpsc::channel();
        let mut injector = FaultInjector::new(config.mocap_faults.clone())?;
        let injected = Arc::new(Mutex::new(Injected::default()));
        let natnet = {
            let injected = Arc::clone(&injected);
            TestServer::start_raw(
                TestServerConfig {
                    bind: config.bind,
                    command_port: config.natnet_port,
                    server_info,
                    model_def: rig_model_def(r_marker, config.natnet_version),
                    frame_rate: NATNET_TICK_HZ,
                    multicast: config.multicast.clone(),
                    ..TestServerConfig::default()
                },
                move |_tick| {
                    let mut out = Vec::new();
                    for d in rx.try_iter() {
                        out.extend(injector.outgoing(d));
                    }
                    *injected.lock().unwrap_or_else(PoisonError::into_inner) = injector.injected();
                    out
                },
            )
            .map_err(|e| Error::RigNatNet(Box::new(e)))?
        };
        let counts = Arc::new(Counts::default());
        let observer = RigObserver {
            frames: tx,
            version: config.natnet_version,
            world: config.world,
            clock_hz,
            freeze_after: config.freeze_after,
            first_datagram: None,
            last: None,
            counts: Arc::clone(&counts),
            log,
        };
        let valvebox = ValveBoxSim::new(sim, config.valvebox.clone())?;
        let addr = SocketAddr::V4(SocketAddrV4::new(config.bind, config.valvebox_port));
        let server = ValveBoxServer::bind(addr, valvebox, config.box_faults.clone())
            .and_then(|s| s.with_observer(Box::new(observer)).spawn())
            .map_err(|e| Error::RigValveBox(Box::new(e)))?;
        Ok(RigSim {
            natnet_addr: natnet.command_addr(),
            valvebox_addr: server.addr(),
            natnet: Some(natnet),
            valvebox: Some(server),
            multicast: config.multicast,
            frame_period,
            channels,
            counts,
            injected,
        })
    }

    /// The NatNet server's command address (the rig file's `natnet.server` and
    /// `natnet.command_port`).
    pub fn natnet_addr(&self) -> SocketAddr {
        self.natnet_addr
    }

    /// The valve box's address (the rig file's `valvebox.address`).
    pub fn valvebox_addr(&self) -> SocketAddr {
        self.valvebox_addr
    }

    /// The box's channel count (the simulator's chambers).
    pub fn channels(&self) -> Channels {
        self.channels
    }

    /// The period of the frames streamed, s (the simulator's camera period).
    pub fn frame_period(&self) -> f64 {
        self.frame_period
    }

    /// A rig file for this emulator, with the pressure limit `p_max` (kPa) and every other
    /// setting at its default: `dt` the stream's frame period, `channels` the box's, the
    /// markers it streams (base 1:1-1:3, tip 2:1-2:3), its addresses, unicast or its
    /// multicast group.
    pub fn rig_config(&self, p_max: f64) -> RigConfig {
        let ip = |a: SocketAddr| match a {
            SocketAddr::V4(v) => *v.ip(),
            SocketAddr::V6(_) => Ipv4Addr::LOCALHOST,
        };
        let mut c = RigConfig::new(ip(self.natnet_addr), self.valvebox_addr, p_max);
        c.dt = self.frame_period;
        c.channels = self.channels;
        c.natnet.command_port = self.natnet_addr.port();
        if let Some(m) = &self.multicast {
            c.natnet.transport = TransportKind::Multicast;
            c.natnet.multicast_group = m.group;
            c.natnet.multicast_interface = m.interface;
            c.natnet.data_port = m.port;
        }
        c
    }

    /// Frames streamed so far.
    pub fn frames(&self) -> u64 {
        self.counts.frames.load(Ordering::Relaxed)
    }

    /// Stops both ends (the box vents) and returns what they did.
    pub fn stop(mut self) -> RigSimSummary {
        self.shutdown()
    }

    fn shutdown(&mut self) -> RigSimSummary {
        let mut s = RigSimSummary::default();
        if let Some(v) = self.valvebox.take()
            && let Ok((summary, _)) = v.stop()
        {
            s.valvebox = summary;
        }
        if let Some(n) = self.natnet.take() {
            s.natnet = n.stop();
        }
        s.frames = self.counts.frames.load(Ordering::Relaxed);
        s.frozen = self.counts.frozen.load(Ordering::Relaxed);
        s.mocap_injected = *self.injected.lock().unwrap_or_else(PoisonError::into_inner);
        s
    }
}

impl Drop for RigSim {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use softctl_hw::natnet::{BaseSource, MeasureConfig, Measurer, PointSource};
    use softctl_sim::SimParams;

    fn ids(body: i16) -> [MarkerId; 3] {
        [1, 2, 3].map(|k| MarkerId::new(body, k))
    }

    #[test]
    fn a_streamed_frame_measures_as_the_simulator_does() {
        let sim = Simulator::new(SimParams::unit(2), 3).unwrap();
        let m = *sim.markers();
        let tip = m.tip.unwrap();
        let f = frame_of(&m, &World::motive(), 10_000_000);
        // through the real layout and back
        let f =
            Frame::from_datagram(&f.to_datagram(Version::V4_1).unwrap(), Version::V4_1).unwrap();
        let measurer = Measurer::new(MeasureConfig::markers(ids(1), ids(2))).unwrap();
        let got = measurer.measure(&f).tip.unwrap();
        // f32 metres at ~1.5 m keep ~0.1 µm; the frame math amplifies it a little
        assert_relative_eq!(got, tip, epsilon = 2e-3);
        // the rigid bodies give the same tip (pivot = centroid) and a tracked base
        let bodies = MeasureConfig {
            base: BaseSource::RigidBody { id: BASE_BODY },
            tip: PointSource::RigidBody {
                id: TIP_BODY,
                offset: [0.0; 3],
            },
            ..MeasureConfig::default()
        };
        let got = Measurer::new(bodies).unwrap().measure(&f).tip.unwrap();
        assert_relative_eq!(got, tip, epsilon = 2e-3);
        assert_relative_eq!(f.timing.timestamp, TIMESTAMP_AT_T0 - 0.02, epsilon = 1e-9);
    }

    #[test]
    fn dropped_and_occluded_markers_show_as_motive_shows_them() {
        let sim = Simulator::new(SimParams::default(), 0).unwrap();
        let mut m = *sim.markers();
        m.dropped[1] = true; // β2 not seen
        m.occluded[2] = true; // τ3 in a burst
        m.tip = None;
        let f = frame_of(&m, &World::identity(), 10_000_000);
        assert!(f.labeled_marker(MarkerId::new(1, 2)).is_none());
        assert!(f.labeled_marker(MarkerId::new(2, 3)).unwrap().occluded());
        assert!(!f.labeled_marker(MarkerId::new(2, 1)).unwrap().occluded());
        assert!(!f.rigid_body(BASE_BODY).unwrap().tracking_valid());
        assert!(!f.rigid_body(TIP_BODY).unwrap().tracking_valid());
        assert_eq!(f.labeled_markers.len(), 5);
        assert_eq!(f.marker_sets.len(), 3);
    }

    #[test]
    fn the_model_def_encodes_in_every_version() {
        for v in [Version::V3_0, Version::V3_1, Version::V4_0, Version::V4_1] {
            let m = rig_model_def(35.0, v);
            let back = ModelDef::from_datagram(&m.to_datagram(v).unwrap(), v).unwrap();
            assert_eq!(back.rigid_body(TIP_BODY).unwrap().markers.len(), 3);
            assert_eq!(back.marker_set("all").unwrap().marker_names.len(), 6);
        }
    }

    #[test]
    fn mocap_corruption_is_refused() {
        let c = RigSimConfig {
            mocap_faults: Faults {
                corrupt: 0.1,
                ..Faults::default()
            },
            ..RigSimConfig::default()
        };
        assert!(c.validate().is_err());
    }
}
