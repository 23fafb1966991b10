//! [`RigPlant`]: NatNet motion capture in, valve-box set-points out, on the mocap clock.
//!
//! **Start-up** ([`RigPlant::open`]), in this order, each failure one line:
//!
//! 0. the valve box's channel count must be the rig file's `channels`, or the plant refuses
//!    to start before anything is commanded. For a rig of another count than three, the
//!    plant asks first (a QUERY, which changes nothing: [`ValveLink::hello`]). For three
//!    channels the RESET below is the first datagram, as it always was: a three-channel box
//!    applies it, a box of another count answers it, without applying it, with a status
//!    of its own count, which is refused;
//! 1. the valve box: RESET (clears a latch left by an earlier session, vents, IDLE; an IDLE
//!    box runs no watchdog, so the plant may sit idle until its first step);
//! 2. NatNet: connect, read the model definitions;
//! 3. the base calibration: `natnet.calibration_frames` frames with every base marker are
//!    averaged into the actuator frame ([`crate::natnet::BaseCalibration`]); the frames'
//!    timestamps give Motive's frame period, which must divide `dt`;
//! 4. every configured marker and rigid body must be in the model definitions or in those
//!    frames, else an error naming the field and the id; the box must still be IDLE;
//! 5. the next new frame is the initial measurement, `t = 0`.
//!
//! **A step** ([`Plant::step`]):
//!
//! 1. ARM with the set-point (saturated to the limit, as every [`ValveLink`] command); a
//!    command for another chamber count than the rig's fails the step
//!    ([`PlantError::WrongChannels`]) and vents. An
//!    unanswered command is sent again, up to `valvebox.attempts` times; then the step fails
//!    with [`PlantError::Timeout`]. A box that reports FAULT, a tripped watchdog, a stale
//!    sequence number or any state but ARMED fails it with [`PlantError::Fault`].
//! 2. Wait for the next *new* frame: frame number above the last one's (a duplicate or a
//!    reordered older frame is ignored) and timestamp at least `dt` minus half a frame period
//!    after it (Motive may stream at a multiple of 1/dt). Frames that queued up while the
//!    caller was busy were exposed before the command: they are passed over before the ARM
//!    is sent, so the answer is always a frame that arrived after the command left.
//! 3. Measure: the tip in the actuator frame, mm (`None` on a dropout, an occluded marker,
//!    or a tip farther than `natnet.max_tip_distance` from the origin); `t` is the frame's
//!    timestamp minus the initial frame's.
//! 4. QUERY the box for the pressures measured now (at the frame, not at the command); if it
//!    does not answer in time, the ARM answer's pressures stand in.
//!
//! No new frame within `natnet.frame_timeout`: the step returns a **stale** measurement, the
//! last frame's `t` and no tip, so the consumer (the supervisor) sees that time did not
//! advance. No new frame for `natnet.lost_after`: [`PlantError::Timeout`], the stream is
//! frozen. Every failure vents the box (best effort) before it is returned; so do
//! [`Plant::stop`] and dropping the plant.

use std::collections::HashSet;
use std::net::{SocketAddr, SocketAddrV4};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use softctl_core::chambers::{Channels, Pressures};
use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

use super::{RigConfig, RigError, TransportKind};
use crate::natnet::{
    ClientConfig, ClientStats, Frame, MarkerId, Measurer, MessageKind, ModelDef, NatNetClient,
    NatNetError, Transport,
};
use crate::valvebox::{BoxState, LinkConfig, LinkError, LinkStats, Status, ValveLink};

/// Longest wait for the first frame after the calibration, s.
const FIRST_FRAME_S: f64 = 1.0;
/// Frames tried for an initial measurement with a tip before one without is accepted.
const FIRST_FRAME_TRIES: usize = 10;
/// Most queued frames read in one catch-up (a flood cannot hold a step).
const MAX_CATCH_UP: usize = 1000;
/// Wait before a second RESET when the first was refused as stale (the box's watchdog
/// vents a box left armed by a dead session within 0.2 s), s.
const RESET_RETRY_S: f64 = 0.25;

/// What a [`RigPlant`] counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RigStats {
    /// Steps taken.
    pub steps: u64,
    /// Steps that returned a new frame.
    pub frames: u64,
    /// Steps that returned a stale measurement (no new frame in time).
    pub stale: u64,
    /// Measurements without a tip (dropouts, stale steps included).
    pub dropouts: u64,
    /// Tips refused for being farther than `natnet.max_tip_distance` from the origin.
    pub implausible: u64,
    /// Newer frames passed over to catch up to the newest.
    pub skipped: u64,
    /// Frames that were not newer than the last one (duplicated or reordered), ignored.
    pub old: u64,
    /// ARM commands sent again because the box's answer did not come in time.
    pub resent: u64,
    /// Pressure queries that were not answered in time.
    pub query_lost: u64,
}

#[derive(Debug, Clone, PartialEq)]
enum State {
    /// Serving steps; `armed` once the first ARM was applied.
    Running { armed: bool },
    /// Stopped by [`Plant::stop`]: vented.
    Stopped,
    /// A step failed (and vented); the message says why.
    Failed(String),
}

/// A real rig as a [`Plant`]: NatNet motion capture and a valve box (module docs).
///
/// ```no_run
/// use softctl_core::{Plant, PressureCommand};
/// use softctl_hw::rig::{RigConfig, RigPlant};
/// let text = std::fs::read_to_string("rig.toml")?;
/// let config = RigConfig::from_toml(&text, "rig.toml")?;
/// let mut rig = RigPlant::open(&config, "rig.toml")?;
/// let m = rig.step(PressureCommand::saturate([20.0, 20.0, 20.0], rig.p_max())?)?;
/// println!("t = {} s, tip {:?} mm, pressures {:?} kPa", m.t, m.tip, m.pressure);
/// rig.stop()?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct RigPlant {
    config: RigConfig,
    server: SocketAddr,
    client: NatNetClient,
    measurer: Measurer,
    link: ValveLink,
    info: PlantInfo,
    /// Number and Motive timestamp of the last new frame.
    last_number: i32,
    last_stamp: f64,
    /// Motive timestamp of the initial frame (t = 0).
    t0: f64,
    /// When the last new frame arrived.
    last_arrival: Instant,
    /// Motive's frame period, s (from the calibration frames).
    frame_period: f64,
    pressure: Pressures,
    handheld: Option<Vector3<f64>>,
    state: State,
    stats: RigStats,
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

impl RigPlant {
    /// Starts the rig: the valve box reset, NatNet connected, the markers checked, the base
    /// calibrated, the first frame measured (module docs). `file` names the configuration
    /// in errors (`rig.toml`).
    pub fn open(config: &RigConfig, file: &str) -> Result<RigPlant, RigError> {
        config.validate(file)?;
        let measurer =
            Measurer::new(config.measure_config()).map_err(|source| RigError::Measure {
                file: file.to_string(),
                source,
            })?;
        // 1. the valve box
        let addr = config.valvebox.address;
        let mut link = ValveLink::connect(
            addr,
            LinkConfig {
                reply_timeout: secs(config.valvebox.reply_timeout),
                p_max: config.p_max(),
                first_seq: 0,
                channels: config.channels,
            },
        )
        .map_err(|source| RigError::Link { addr, source })?;
        if config.channels != Channels::THREE {
            hello(&mut link, config, file)?;
        }
        reset(&mut link, config.valvebox.attempts).map_err(|e| match e {
            RigError::Link {
                source: LinkError::BoxChannels { found, .. },
                ..
            } => RigError::Channels {
                file: file.to_string(),
                configured: config.channels.get(),
                addr,
                found,
            },
            e => e,
        })?;
        // 2. NatNet
        let n = &config.natnet;
        let server = SocketAddr::V4(SocketAddrV4::new(n.server, n.command_port));
        let natnet = |op| move |source| RigError::NatNet { server, op, source };
        let mut client = NatNetClient::connect(ClientConfig {
            server: n.server,
            local: n.local,
            command_port: n.command_port,
            data_port: n.data_port,
            transport: match n.transport {
                TransportKind::Unicast => Transport::Unicast,
                TransportKind::Multicast => Transport::Multicast {
                    group: n.multicast_group,
                    interface: n.multicast_interface,
                },
            },
            receive_timeout: secs(n.frame_timeout),
            ..ClientConfig::default()
        })
        .map_err(natnet("connect"))?;
        let models = client
            .request_model_def()
            .map_err(natnet("read the model definitions"))?
            .clone();
        // 3. the base calibration, noting what the frames carry
        let mut calibration = measurer
            .calibration(n.calibration_frames)
            .map_err(natnet("start the base calibration"))?;
        let started = Instant::now();
        let budget = (n.calibration_frames as f64 * config.dt * 3.0 + 1.0).max(2.0);
        let deadline = started + secs(budget);
        let mut seen = Seen::default();
        let mut last: Option<i32> = None;
        while !calibration.is_complete() {
            let Some(f) = client
                .next_frame_until(deadline)
                .map_err(natnet("receive frames"))?
            else {
                break;
            };
            if last.is_some_and(|l| f.frame_number <= l) {
                continue;
            }
            last = Some(f.frame_number);
            seen.add(&f);
            calibration.add(&f);
        }
        // 4. every configured id is somewhere
        check_ids(config, file, &models, &seen)?;
        if !calibration.is_complete() {
            return Err(RigError::Calibration {
                server,
                frames: calibration.frames(),
                needed: calibration.needed(),
                seconds: started.elapsed().as_secs_f64(),
            });
        }
        let base = calibration
            .finish()
            .map_err(natnet("calibrate the base frame"))?;
        let measurer = measurer.with_base(base);
        let frame_period = frame_period(&seen.stamps, config.dt, server)?;
        // the box may have latched a fault meanwhile (a chamber still above its limit when
        // the RESET came): say so now rather than at the first step
        let status = match link.query() {
            Ok(s) if s.state == BoxState::Idle => s,
            Ok(s) => {
                return Err(RigError::Box {
                    addr,
                    reason: if s.state == BoxState::Fault {
                        format!(
                            "reports FAULT ({}) again after the RESET: clear the cause first \
                             (docs/valvebox.md)",
                            s.fault
                        )
                    } else {
                        format!("is {} before the first command, expected IDLE", s.state)
                    },
                });
            }
            Err(source) => return Err(RigError::Link { addr, source }),
        };
        // 5. the initial measurement
        let mut plant = RigPlant {
            config: config.clone(),
            server,
            client,
            measurer,
            link,
            info: PlantInfo {
                dt: config.dt,
                p_max: config.p_max(),
                initial: Measurement {
                    t: 0.0,
                    tip: None,
                    pressure: status.measured_kpa(),
                },
                description: format!(
                    "rig {file}: NatNet {server}, valve box {addr}, p_max {} kPa",
                    config.p_max()
                ),
            },
            last_number: last.unwrap_or(i32::MIN),
            last_stamp: f64::NEG_INFINITY,
            t0: 0.0,
            last_arrival: Instant::now(),
            frame_period,
            pressure: status.measured_kpa(),
            handheld: None,
            state: State::Running { armed: false },
            stats: RigStats::default(),
        };
        let deadline = Instant::now() + secs(FIRST_FRAME_S);
        let mut first = None;
        for _ in 0..FIRST_FRAME_TRIES {
            match plant.next_new_frame(deadline) {
                Ok(Some(f)) => {
                    let tip = plant.measure(&f);
                    first = Some((f, tip));
                    if tip.is_some() {
                        break;
                    }
                }
                Ok(None) => break,
                Err(e) => return Err(natnet("wait for the first frame")(e)),
            }
        }
        let Some((f, tip)) = first else {
            return Err(natnet("wait for the first frame")(NatNetError::Timeout {
                what: MessageKind::FrameOfData,
                waited: secs(FIRST_FRAME_S),
            }));
        };
        plant.t0 = f.timing.timestamp;
        plant.last_stamp = f.timing.timestamp;
        plant.info.initial.tip = tip;
        plant.stats = RigStats::default();
        Ok(plant)
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &RigConfig {
        &self.config
    }

    /// Counters of what happened so far.
    pub fn stats(&self) -> RigStats {
        self.stats
    }

    /// The valve-box link's counters (lost, late, duplicate, corrupt answers).
    pub fn link_stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// The NatNet client's counters (frames, decode errors, keep-alives).
    pub fn natnet_stats(&self) -> ClientStats {
        self.client.stats()
    }

    /// Motive's frame period measured during the calibration, s.
    pub fn frame_period(&self) -> f64 {
        self.frame_period
    }

    /// The user's handheld marker in the actuator frame at the last new frame, mm, when
    /// configured and visible (a live reference or obstacle source).
    pub fn handheld(&self) -> Option<Vector3<f64>> {
        self.handheld
    }

    /// The calibrated base frame (the actuator frame in Motive's), if calibrated.
    pub fn base_frame(&self) -> Option<&crate::natnet::ActuatorFrame> {
        self.measurer.calibrated_base()
    }

    /// The tip of a frame, mm, after the plausibility gate.
    fn measure(&mut self, f: &Frame) -> Option<Vector3<f64>> {
        let m = self.measurer.measure(f);
        self.handheld = m.handheld;
        match m.tip {
            Some(tip) if tip.norm() <= self.config.natnet.max_tip_distance => Some(tip),
            Some(_) => {
                self.stats.implausible += 1;
                None
            }
            None => None,
        }
    }

    /// The next frame newer than the last (number and timestamp), caught up to the newest
    /// queued one; `None` at `deadline`.
    fn next_new_frame(&mut self, deadline: Instant) -> Result<Option<Frame>, NatNetError> {
        let spacing = self.config.dt - 0.5 * self.frame_period;
        let mut best = loop {
            let Some(f) = self.client.next_frame_until(deadline)? else {
                return Ok(None);
            };
            if self.is_new(&f, spacing) {
                break f;
            }
            self.stats.old += 1;
        };
        for _ in 0..MAX_CATCH_UP {
            let Some(f) = self.client.try_next_frame()? else {
                break;
            };
            if f.frame_number > best.frame_number && f.timing.timestamp.is_finite() {
                best = f;
                self.stats.skipped += 1;
            } else {
                self.stats.old += 1;
            }
        }
        self.last_number = best.frame_number;
        self.last_stamp = best.timing.timestamp;
        self.last_arrival = Instant::now();
        Ok(Some(best))
    }

    /// Reads every frame already queued and notes the newest as seen, without returning it.
    fn pass_queued(&mut self) -> Result<(), NatNetError> {
        for _ in 0..MAX_CATCH_UP {
            let Some(f) = self.client.try_next_frame()? else {
                break;
            };
            if f.frame_number > self.last_number && f.timing.timestamp.is_finite() {
                self.last_number = f.frame_number;
                self.last_stamp = f.timing.timestamp;
                self.last_arrival = Instant::now();
                self.stats.skipped += 1;
            } else {
                self.stats.old += 1;
            }
        }
        Ok(())
    }

    fn is_new(&self, f: &Frame, spacing: f64) -> bool {
        f.frame_number > self.last_number
            && f.timing.timestamp.is_finite()
            && f.timing.timestamp - self.last_stamp >= spacing
    }

    /// Vents the box (best effort) and remembers the failure.
    fn fail(&mut self, e: PlantError) -> PlantError {
        let _ = self.link.vent();
        self.state = State::Failed(e.to_string());
        e
    }

    /// ARM with `command`, sent again while unanswered; checks the box's state.
    fn arm(&mut self, command: PressureCommand) -> Result<Status, PlantError> {
        let addr = self.link.box_addr();
        let attempts = self.config.valvebox.attempts;
        for attempt in 0..attempts {
            match self.link.set_pressures(command) {
                Ok(s) => return self.check(&s).map(|()| s),
                Err(LinkError::Timeout { .. }) => {
                    if attempt + 1 < attempts {
                        self.stats.resent += 1;
                    }
                }
                Err(e @ LinkError::Refused { .. }) => {
                    return Err(self.fail(PlantError::disconnected_by("", e)));
                }
                Err(e) => return Err(self.fail(PlantError::disconnected_by("", e))),
            }
        }
        let seconds = self.config.valvebox.reply_timeout * f64::from(attempts);
        Err(self.fail(PlantError::Timeout {
            seconds,
            context: format!(
                "valve box {addr} stopped answering: {attempts} commands in a row unanswered \
                 (last seq {}); its watchdog vents it",
                self.link.next_seq().wrapping_sub(1)
            ),
        }))
    }

    fn check(&mut self, s: &Status) -> Result<(), PlantError> {
        let addr = self.link.box_addr();
        let reason = if s.state == BoxState::Fault {
            format!(
                "valve box {addr} reports FAULT ({}) and vented every chamber",
                s.fault
            )
        } else if s.watchdog {
            format!(
                "valve box {addr}: its watchdog tripped (no command for 200 ms) and vented every \
                 chamber; it stays vented until the next session's RESET"
            )
        } else if s.stale {
            format!(
                "valve box {addr} did not apply command {}: its sequence number is stale (is \
                 another controller talking to the box?)",
                s.echo
            )
        } else if s.state != BoxState::Armed {
            format!(
                "valve box {addr} is {} after an ARM command (vented by someone else?)",
                s.state
            )
        } else {
            if let State::Running { armed } = &mut self.state {
                *armed = true;
            }
            return Ok(());
        };
        Err(self.fail(PlantError::Fault(reason)))
    }
}

/// The box's hello (a QUERY, sent again while unanswered): its channel count must be the
/// rig file's. Nothing but this QUERY has reached the box when it refuses.
fn hello(link: &mut ValveLink, config: &RigConfig, file: &str) -> Result<Status, RigError> {
    let addr = link.box_addr();
    let mut last_err = None;
    for _ in 0..config.valvebox.attempts {
        match link.hello() {
            Ok(s) if s.channels() == config.channels => return Ok(s),
            Ok(s) => {
                return Err(RigError::Channels {
                    file: file.to_string(),
                    configured: config.channels.get(),
                    addr,
                    found: s.channels().get(),
                });
            }
            Err(e @ LinkError::Timeout { .. }) => last_err = Some(e),
            Err(source) => return Err(RigError::Link { addr, source }),
        }
    }
    Err(match last_err {
        Some(source) => RigError::Link { addr, source },
        None => RigError::Box {
            addr,
            reason: "no QUERY was sent (valvebox.attempts is 0)".into(),
        },
    })
}

/// RESET, sent again while unanswered; once more after a pause if refused as stale.
fn reset(link: &mut ValveLink, attempts: u32) -> Result<Status, RigError> {
    let addr = link.box_addr();
    let mut stale_once = false;
    loop {
        let mut last_err = None;
        let mut status = None;
        for _ in 0..attempts {
            match link.reset() {
                Ok(s) => {
                    status = Some(s);
                    break;
                }
                Err(e @ LinkError::Timeout { .. }) => last_err = Some(e),
                Err(source) => return Err(RigError::Link { addr, source }),
            }
        }
        let s = match (status, last_err) {
            (Some(s), _) => s,
            (None, Some(source)) => return Err(RigError::Link { addr, source }),
            (None, None) => {
                return Err(RigError::Box {
                    addr,
                    reason: "no RESET was sent (valvebox.attempts is 0)".into(),
                });
            }
        };
        if s.stale && !stale_once {
            stale_once = true;
            std::thread::sleep(secs(RESET_RETRY_S));
            continue;
        }
        return match (s.stale, s.state) {
            (true, _) => Err(RigError::Box {
                addr,
                reason: "is ARMED by another controller (its RESET was refused as stale); stop \
                         that controller first"
                    .into(),
            }),
            (false, BoxState::Fault) => Err(RigError::Box {
                addr,
                reason: format!(
                    "reports FAULT ({}) even after a RESET: clear the cause first (docs/valvebox.md)",
                    s.fault
                ),
            }),
            (false, BoxState::Idle) => Ok(s),
            (false, other) => Err(RigError::Box {
                addr,
                reason: format!("is {other} after a RESET, expected IDLE"),
            }),
        };
    }
}

/// What the calibration frames carried.
#[derive(Debug, Default)]
struct Seen {
    markers: HashSet<MarkerId>,
    bodies: HashSet<i32>,
    stamps: Vec<f64>,
    frames: usize,
}

impl Seen {
    fn add(&mut self, f: &Frame) {
        self.frames += 1;
        self.markers.extend(f.labeled_markers.iter().map(|m| m.id));
        self.bodies.extend(f.rigid_bodies.iter().map(|b| b.id));
        self.stamps.push(f.timing.timestamp);
    }
}

/// Every configured marker and rigid body is in the model definitions or was seen.
fn check_ids(
    config: &RigConfig,
    file: &str,
    models: &ModelDef,
    seen: &Seen,
) -> Result<(), RigError> {
    let bodies: Vec<_> = models.rigid_bodies().collect();
    let known = if bodies.is_empty() {
        "no rigid bodies".to_string()
    } else {
        let list: Vec<String> = bodies
            .iter()
            .map(|b| format!("{} `{}` ({} markers)", b.id, b.name, b.markers.len()))
            .collect();
        format!("rigid bodies {}", list.join(", "))
    };
    let defined_marker = |id: &MarkerId| {
        bodies.iter().any(|b| {
            b.id == i32::from(id.model)
                && id.marker >= 1
                && usize::from(id.marker) <= b.markers.len()
        })
    };
    let n = &config.natnet;
    let mut markers: Vec<(&'static str, MarkerId)> = Vec::new();
    for (field, ids) in [
        ("natnet.base_markers", n.base_markers.as_deref()),
        ("natnet.tip_markers", n.tip_markers.as_deref()),
        (
            "natnet.handheld_marker",
            n.handheld_marker.as_slice().into(),
        ),
    ] {
        markers.extend(ids.unwrap_or_default().iter().map(|&id| (field, id)));
    }
    if let Some((field, id)) = markers
        .into_iter()
        .find(|(_, id)| !defined_marker(id) && !seen.markers.contains(id))
    {
        return Err(RigError::Missing {
            file: file.to_string(),
            field,
            what: "marker",
            id: format!("\"{id}\""),
            known,
            frames: seen.frames,
        });
    }
    for (field, id) in [
        ("natnet.base_rigid_body", n.base_rigid_body),
        ("natnet.tip_rigid_body", n.tip_rigid_body),
    ] {
        if let Some(id) = id
            && !bodies.iter().any(|b| b.id == id)
            && !seen.bodies.contains(&id)
        {
            return Err(RigError::Missing {
                file: file.to_string(),
                field,
                what: "rigid body",
                id: id.to_string(),
                known,
                frames: seen.frames,
            });
        }
    }
    Ok(())
}

/// Motive's frame period from the calibration frames' timestamps (median spacing), s; it
/// must divide `dt` (within 10 %), or the loop would not run at `dt`.
fn frame_period(stamps: &[f64], dt: f64, server: SocketAddr) -> Result<f64, RigError> {
    let mut d: Vec<f64> = stamps
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    if d.is_empty() {
        return Err(RigError::FrameRate {
            server,
            reason: "the frames' timestamps do not advance; cannot tell the frame rate".into(),
        });
    }
    d.sort_by(f64::total_cmp);
    let period = d[d.len() / 2];
    let ratio = dt / period;
    if ratio.round() < 1.0 || (ratio - ratio.round()).abs() > 0.1 {
        // dt as written in a rig file is often 1/120 = 0.008333…: six digits are plenty
        let dt_short = format!("{dt:.6}");
        let dt_short = dt_short.trim_end_matches('0').trim_end_matches('.');
        return Err(RigError::FrameRate {
            server,
            reason: format!(
                "Motive streams every {:.2} ms ({:.1} Hz); dt = {dt_short} s needs {:.1} Hz or \
                 a multiple of it (set Motive's camera frame rate, or the rig file's dt to \
                 {:.6} s for this stream)",
                period * 1e3,
                1.0 / period,
                1.0 / dt,
                period
            ),
        });
    }
    Ok(period)
}

impl Plant for RigPlant {
    fn info(&self) -> &PlantInfo {
        &self.info
    }

    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        match &self.state {
            State::Running { .. } => {}
            State::Stopped => return Err(PlantError::disconnected("the rig was stopped")),
            State::Failed(why) => {
                return Err(PlantError::disconnected(format!(
                    "the rig failed earlier: {why}"
                )));
            }
        }
        if command.channels() != self.info.channels() {
            // a controller for another actuator: nothing it says can be sent
            let e = PlantError::WrongChannels {
                expected: self.info.channels().get(),
                found: command.channels().get(),
            };
            return Err(self.fail(e));
        }
        self.stats.steps += 1;
        // 0. frames that queued up while the caller was busy were exposed before this
        //    command: pass over them, so the answer is a frame exposed after it
        if let Err(e) = self.pass_queued() {
            let e = PlantError::disconnected_by(format!("NatNet server {}", self.server), e);
            return Err(self.fail(e));
        }
        // 1. the set-point
        let status = self.arm(command)?;
        self.pressure = status.measured_kpa();
        // 2. the next new frame
        let deadline = Instant::now() + secs(self.config.natnet.frame_timeout);
        let frame = match self.next_new_frame(deadline) {
            Ok(f) => f,
            Err(e) => {
                let e = PlantError::disconnected_by(format!("NatNet server {}", self.server), e);
                return Err(self.fail(e));
            }
        };
        let Some(frame) = frame else {
            // stale: t does not advance
            let silent = self.last_arrival.elapsed().as_secs_f64();
            if silent >= self.config.natnet.lost_after {
                let e = PlantError::Timeout {
                    seconds: self.config.natnet.lost_after,
                    context: format!(
                        "mocap stream frozen: no new NatNet frame from {} for {silent:.2} s \
                         (last frame {} at t = {:.3} s)",
                        self.server,
                        self.last_number,
                        self.last_stamp - self.t0
                    ),
                };
                return Err(self.fail(e));
            }
            self.stats.stale += 1;
            self.stats.dropouts += 1;
            return Ok(Measurement {
                t: self.last_stamp - self.t0,
                tip: None,
                pressure: self.pressure,
            });
        };
        // 3. the tip
        let tip = self.measure(&frame);
        self.stats.frames += 1;
        self.stats.dropouts += u64::from(tip.is_none());
        // 4. the pressures now
        match self.link.query() {
            Ok(s) => self.pressure = s.measured_kpa(),
            Err(LinkError::Timeout { .. }) => self.stats.query_lost += 1,
            Err(e) => return Err(self.fail(PlantError::disconnected_by("", e))),
        }
        Ok(Measurement {
            t: frame.timing.timestamp - self.t0,
            tip,
            pressure: self.pressure,
        })
    }

    fn stop(&mut self) -> Result<(), PlantError> {
        if !matches!(self.state, State::Running { .. }) {
            return Ok(());
        }
        self.state = State::Stopped;
        let mut last = None;
        for _ in 0..self.config.valvebox.attempts {
            match self.link.vent() {
                Ok(_) => return Ok(()),
                Err(e) => last = Some(e),
            }
        }
        Err(match last {
            Some(e) => PlantError::disconnected_by("could not vent the valve box", e),
            None => PlantError::disconnected("could not vent the valve box: no attempt"),
        })
    }
}

impl Drop for RigPlant {
    fn drop(&mut self) {
        if let State::Running { .. } = self.state {
            // best effort; the box's own watchdog vents it within 200 ms anyway
            let _ = self.link.vent();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn server() -> SocketAddr {
        "127.0.0.1:1510".parse().unwrap()
    }

    #[test]
    fn the_frame_period_must_divide_dt() {
        let at = |hz: f64, n: usize| (0..n).map(|k| k as f64 / hz).collect::<Vec<_>>();
        let p = frame_period(&at(50.0, 20), 0.02, server()).unwrap();
        assert!((p - 0.02).abs() < 1e-9);
        let p = frame_period(&at(100.0, 20), 0.02, server()).unwrap();
        assert!((p - 0.01).abs() < 1e-9);
        let e = frame_period(&at(120.0, 20), 0.02, server()).unwrap_err();
        assert!(e.to_string().contains("120.0 Hz"), "{e}");
        assert!(e.to_string().contains("dt to 0.008333 s"), "{e}");
        // any period: a 120 Hz stream at dt = 1/120, or at 240 Hz (every other frame)
        let p = frame_period(&at(120.0, 20), 1.0 / 120.0, server()).unwrap();
        assert!((p - 1.0 / 120.0).abs() < 1e-9);
        let p = frame_period(&at(240.0, 20), 1.0 / 120.0, server()).unwrap();
        assert!((p - 1.0 / 240.0).abs() < 1e-9);
        let e = frame_period(&at(50.0, 20), 1.0 / 120.0, server()).unwrap_err();
        assert!(
            e.to_string().contains("dt = 0.008333 s needs 120.0 Hz"),
            "{e}"
        );
        let e = frame_period(&at(30.0, 20), 0.02, server()).unwrap_err();
        assert!(e.to_string().contains("needs 50.0 Hz"), "{e}");
        assert!(frame_period(&[1.0, 1.0, 1.0], 0.02, server()).is_err());
        assert!(frame_period(&[], 0.02, server()).is_err());
        // a dropped frame or two does not move the median
        let mut s = at(50.0, 30);
        s.remove(7);
        s.remove(15);
        assert!((frame_period(&s, 0.02, server()).unwrap() - 0.02).abs() < 1e-9);
    }
}
