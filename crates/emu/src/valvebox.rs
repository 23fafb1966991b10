//! The reference valve box: the firmware of `docs/valvebox.md` around the simulator's
//! pneumatics, served over UDP, as `softctl valvebox-sim` runs it and the tests use it.
//!
//! Three layers, each usable alone:
//!
//! | type | what |
//! |---|---|
//! | [`ValveBoxSim`] | the box: state machine, sequence filter, watchdog, fault checks, and the simulator's 1 kHz inner pressure loop ([`Simulator::step_inner_kpa`]: PI, spool, tube delay, ISO 6358 valve flow, chamber, sensor); no I/O, time passed in |
//! | [`FaultInjector`] | seeded faults on the box's side of the network: go deaf after N datagrams, drop, corrupt, duplicate or reorder replies |
//! | [`ValveBoxServer`] | the UDP loop: real time (the simulation follows the wall clock) or stepped (it follows the commands' timestamps) |
//! | [`Observer`] | sees the box from the server's thread: every datagram and every advance of the clock (the rig emulator streams the simulator's markers and logs the set-points from here) |
//!
//! The physics is the simulator's, not a copy: the box holds a [`Simulator`] and advances it
//! one inner step (1 ms) at a time with the set-points it applies. The box has as many
//! channels as the simulator has chambers (n = 1..=8, `SimParams::unit_with_channels`): three
//! speak version 1 of the protocol, any other count version 2 (docs/valvebox.md). It applies
//! commands of its own count only, except a VENT (an emergency stop from any tool), and
//! answers every valid command, of any count, with a status of its own: so the first answer
//! a controller gets tells it the box's count (its hello). It reports the sensor
//! reading at the valve end (docs/simulator.md §3), which is what a real box measures; that
//! reading lags the chamber by the tube's transport delay (τ63 of a 0 → 120 kPa step: 42 ms
//! at the sensor, 37 ms in the chamber, docs/simulator.md).
//!
//! Venting is emulated by a 0 kPa set-point of the inner PI, which drives the spool to full
//! exhaust while the chamber is above atmosphere; a real box opens the exhaust fully.

use std::fmt;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use softctl_sim::Simulator;

use softctl_core::chambers::{Channels, Pressures};
use softctl_hw::valvebox::{
    BoxState, Command, CommandMode, Fault, MEASURED_MAX_KPA, MEASURED_MIN_KPA, P_MAX_KPA,
    SeqVerdict, SequenceFilter, Status, WATCHDOG_US, WirePressures, f32_at_most,
};

use crate::Error;
use crate::inbox::Inbox;

/// Inner-loop period of the simulator, µs.
pub const TICK_US: u64 = 1000;

/// How the box's clock advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clocking {
    /// The caller advances the box ([`ValveBoxSim::advance_to`]); [`ValveBoxServer`] does so
    /// from the wall clock.
    RealTime,
    /// Each applied command first advances the box by the controller time elapsed since the
    /// previous applied command (its `timestamp` minus the previous one's), so a test runs
    /// at any speed and the result does not depend on the machine's load.
    Stepped,
}

/// The box's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxConfig {
    /// The box's own pressure limit, kPa gauge, in (0, 241]: set-points are clamped to it.
    pub p_max: f64,
    /// Watchdog period, µs: armed and no applied command for this long → vent. Default
    /// [`WATCHDOG_US`] (200 ms).
    pub watchdog_us: u64,
    /// A measured pressure above `p_max` by more than this is an overpressure fault, kPa.
    /// Default 30.
    pub overpressure_margin: f64,
    /// How the clock advances. Default [`Clocking::RealTime`].
    pub clocking: Clocking,
    /// Stepped clocking: the longest advance one command may cause, µs (a bogus timestamp
    /// must not stall the box). Default 10 s.
    pub max_step_us: u64,
}

impl Default for BoxConfig {
    fn default() -> Self {
        BoxConfig {
            p_max: P_MAX_KPA,
            watchdog_us: WATCHDOG_US,
            overpressure_margin: 30.0,
            clocking: Clocking::RealTime,
            max_step_us: 10_000_000,
        }
    }
}

impl BoxConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), Error> {
        if !(self.p_max.is_finite() && self.p_max > 0.0 && self.p_max <= P_MAX_KPA) {
            return Err(Error::Config {
                field: "p_max",
                value: self.p_max,
                reason: "must be in (0, 241] kPa",
            });
        }
        if self.watchdog_us < TICK_US {
            return Err(Error::Config {
                field: "watchdog_us",
                value: self.watchdog_us as f64,
                reason: "must be at least one inner step (1000 µs)",
            });
        }
        if !(self.overpressure_margin.is_finite() && self.overpressure_margin >= 0.0) {
            return Err(Error::Config {
                field: "overpressure_margin",
                value: self.overpressure_margin,
                reason: "must be zero or positive",
            });
        }
        if self.max_step_us < TICK_US {
            return Err(Error::Config {
                field: "max_step_us",
                value: self.max_step_us as f64,
                reason: "must be at least one inner step (1000 µs)",
            });
        }
        Ok(())
    }
}

/// The emulated valve box: the firmware's rules of `docs/valvebox.md` over the simulator.
///
/// ```
/// use softctl_hw::valvebox::{BoxState, Command, CommandMode};
/// use softctl_emu::valvebox::{BoxConfig, Clocking, ValveBoxSim};
/// use softctl_sim::{SimParams, Simulator};
/// let sim = Simulator::new(SimParams::default(), 0).unwrap();
/// let config = BoxConfig { clocking: Clocking::Stepped, ..BoxConfig::default() };
/// let mut vb = ValveBoxSim::new(sim, config).unwrap();
/// let mut status = None;
/// for k in 0..100u32 {
///     let c = Command { seq: k, timestamp_us: u64::from(k) * 1000, mode: CommandMode::Arm, setpoints: [120.0, 0.0, 0.0].into() };
///     status = Some(vb.handle(&c.encode().unwrap()).unwrap());
/// }
/// let s = status.unwrap();
/// assert_eq!(s.state, BoxState::Armed);
/// assert!(s.measured[0] > 80.0); // 99 ms into a 0 → 120 kPa step
/// ```
#[derive(Debug, Clone)]
pub struct ValveBoxSim {
    sim: Simulator,
    config: BoxConfig,
    state: BoxState,
    watchdog_latched: bool,
    fault: Fault,
    seq: SequenceFilter,
    /// Inner steps taken since boot.
    steps: u64,
    /// Box time the clock has been advanced to, µs (≥ steps · 1 ms, < (steps + 1) · 1 ms).
    clock_us: u64,
    /// Box time of the last applied command, µs.
    last_applied_us: u64,
    /// Controller timestamp of the last applied command (stepped clocking).
    last_controller_us: Option<u64>,
    /// The box's channel count (the simulator's chambers).
    channels: Channels,
    /// What the inner loop tracks now, kPa gauge.
    setpoint: Pressures,
    applied: WirePressures,
    clamped: bool,
    box_seq: u32,
    watchdog_trips: u64,
}

impl ValveBoxSim {
    /// A box around `sim` (the simulator's state at hand-over is the box's boot), IDLE and
    /// vented.
    pub fn new(sim: Simulator, config: BoxConfig) -> Result<Self, Error> {
        config.validate()?;
        let channels = sim.channels();
        Ok(ValveBoxSim {
            sim,
            config,
            state: BoxState::Idle,
            watchdog_latched: false,
            fault: Fault::None,
            seq: SequenceFilter::new(),
            steps: 0,
            clock_us: 0,
            last_applied_us: 0,
            last_controller_us: None,
            channels,
            setpoint: Pressures::zeros(channels),
            applied: WirePressures::zeros(channels),
            clamped: false,
            box_seq: 0,
            watchdog_trips: 0,
        })
    }

    /// Box time, µs since boot: the time of the current measurement.
    pub fn time_us(&self) -> u64 {
        self.steps * TICK_US
    }

    /// The state.
    pub fn state(&self) -> BoxState {
        self.state
    }

    /// The fault, [`Fault::None`] unless the state is FAULT.
    pub fn fault(&self) -> Fault {
        self.fault
    }

    /// Whether a watchdog trip is latched.
    pub fn watchdog_latched(&self) -> bool {
        self.watchdog_latched
    }

    /// How often the watchdog has tripped since boot.
    pub fn watchdog_trips(&self) -> u64 {
        self.watchdog_trips
    }

    /// The box's channel count (the simulator's chambers): the count of every status it
    /// sends and of every command it applies.
    pub fn channels(&self) -> Channels {
        self.channels
    }

    /// The set-points applied now, kPa gauge (0 unless ARMED).
    pub fn applied_kpa(&self) -> Pressures {
        self.applied.to_kpa()
    }

    /// The simulator inside.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// The settings.
    pub fn config(&self) -> &BoxConfig {
        &self.config
    }

    /// The sensor readings, kPa gauge.
    pub fn measured_kpa(&self) -> Pressures {
        self.sim.sensor_readings_kpa()
    }

    /// Advances the box to time `t_us` (µs since boot) in whole inner steps, holding the
    /// applied set-points; the watchdog and the fault checks run before every step. A time
    /// in the past does nothing.
    pub fn advance_to(&mut self, t_us: u64) {
        self.clock_us = self.clock_us.max(t_us);
        while (self.steps + 1) * TICK_US <= self.clock_us {
            self.supervise();
            self.sim.step_inner_kpa(self.setpoint);
            self.steps += 1;
        }
        self.supervise();
    }

    /// Vents all chambers and goes VENTED (a local stop: the emulator shutting down).
    pub fn vent(&mut self) {
        if self.state != BoxState::Fault {
            self.state = BoxState::Vented;
        }
        self.release();
    }

    fn release(&mut self) {
        self.setpoint = Pressures::zeros(self.channels);
        self.applied = WirePressures::zeros(self.channels);
        self.clamped = false;
    }

    /// The checks the firmware runs every millisecond: watchdog, sensor range, overpressure.
    fn supervise(&mut self) {
        if self.state == BoxState::Armed
            && self.time_us().saturating_sub(self.last_applied_us) >= self.config.watchdog_us
        {
            self.state = BoxState::Vented;
            self.watchdog_latched = true;
            self.watchdog_trips += 1;
            self.release();
        }
        if let Some(fault) = self.detect_fault()
            && self.state != BoxState::Fault
        {
            self.state = BoxState::Fault;
            self.fault = fault;
            self.release();
        }
    }

    fn detect_fault(&self) -> Option<Fault> {
        let m = self.measured_kpa();
        if m.iter()
            .any(|v| !(v.is_finite() && (MEASURED_MIN_KPA..=MEASURED_MAX_KPA).contains(v)))
        {
            return Some(Fault::Sensor);
        }
        if m.iter()
            .any(|&v| v > self.config.p_max + self.config.overpressure_margin)
        {
            return Some(Fault::Overpressure);
        }
        None
    }

    /// Handles one datagram at the box's current time and returns the status to send back;
    /// an invalid datagram ([`Error::Wire`], any [`WireError`](softctl_hw::valvebox::WireError))
    /// changes nothing and gets no answer.
    ///
    /// The rules of `docs/valvebox.md`: QUERY only reports. VENT is applied whatever its
    /// sequence number (venting can only make the box safer, and a controller whose
    /// numbering was overtaken — a spoofed or stray command from another sender — must
    /// still be able to vent); an old one does not move the numbering. RESET is applied if
    /// its sequence number is newer, or, when the box is not ARMED, if it is not the last
    /// applied one (a new controller session starts its own numbering). Any other command
    /// is applied only if its sequence number is newer than the last applied one; otherwise
    /// the status says STALE. An applied command feeds the watchdog; while a watchdog trip
    /// or a fault is latched, only RESET changes the state.
    ///
    /// A command for another channel count than the box's is not applied, nor recorded in
    /// the numbering, but answered with the box's status, whose count tells the sender it
    /// has the wrong box (a controller's hello); only a VENT of another count is applied, as
    /// an old VENT is (it vents, the numbering is untouched). The status is always of the
    /// box's own count.
    pub fn handle(&mut self, datagram: &[u8]) -> Result<Status, Error> {
        let cmd = Command::decode_any(datagram)?;
        if cmd.channels() != self.channels {
            if cmd.mode == CommandMode::Vent {
                self.vent_out_of_sequence();
            }
            return Ok(self.status(cmd.seq, false));
        }
        let stale = match cmd.mode {
            CommandMode::Query => false,
            CommandMode::Vent if self.seq.judge(cmd.seq) != SeqVerdict::New => {
                self.vent_out_of_sequence();
                false
            }
            // not a duplicate: a copy of an old RESET must not clear a later latch
            CommandMode::Reset
                if self.state != BoxState::Armed
                    && self.seq.judge(cmd.seq) != SeqVerdict::Duplicate =>
            {
                self.seq.restart_at(cmd.seq);
                self.apply(&cmd);
                false
            }
            _ => match self.seq.accept(cmd.seq) {
                SeqVerdict::New => {
                    self.apply(&cmd);
                    false
                }
                SeqVerdict::Duplicate | SeqVerdict::Older => true,
            },
        };
        Ok(self.status(cmd.seq, stale))
    }

    /// A VENT whose sequence number is not newer: vents (unless latched, which is vented
    /// already) without touching the numbering or the stepped clock, whose timestamps it
    /// cannot be trusted to continue.
    fn vent_out_of_sequence(&mut self) {
        self.supervise();
        if !(self.watchdog_latched || self.state == BoxState::Fault) {
            self.state = BoxState::Vented;
            self.release();
        }
    }

    fn apply(&mut self, cmd: &Command) {
        if self.config.clocking == Clocking::Stepped {
            let dt = match self.last_controller_us {
                Some(prev) => cmd
                    .timestamp_us
                    .saturating_sub(prev)
                    .min(self.config.max_step_us),
                None => 0,
            };
            self.last_controller_us = Some(cmd.timestamp_us);
            self.advance_to(self.clock_us + dt);
        } else {
            self.supervise();
        }
        self.last_applied_us = self.time_us();
        match cmd.mode {
            CommandMode::Query => {}
            CommandMode::Reset => {
                self.watchdog_latched = false;
                self.release();
                match self.detect_fault() {
                    Some(f) => {
                        self.state = BoxState::Fault;
                        self.fault = f;
                    }
                    None => {
                        self.state = BoxState::Idle;
                        self.fault = Fault::None;
                    }
                }
            }
            _ if self.watchdog_latched || self.state == BoxState::Fault => {}
            CommandMode::Disarm => {
                self.state = BoxState::Idle;
                self.release();
            }
            CommandMode::Vent => {
                self.state = BoxState::Vented;
                self.release();
            }
            CommandMode::Arm => {
                // the box's own limit, whatever the controller believes; as an f32 at or
                // below it, so that the reported `applied` never exceeds it
                let p_max = f64::from(f32_at_most(self.config.p_max));
                let mut clamped = false;
                for i in 0..self.channels.get() {
                    let v = f64::from(cmd.setpoints[i]);
                    let c = v.clamp(0.0, p_max);
                    clamped |= c < v;
                    self.setpoint[i] = c;
                    self.applied[i] = c as f32;
                }
                self.clamped = clamped;
                self.state = BoxState::Armed;
            }
        }
    }

    fn status(&mut self, echo: u32, stale: bool) -> Status {
        let box_seq = self.box_seq;
        self.box_seq = self.box_seq.wrapping_add(1);
        let reading = self.measured_kpa();
        let measured = WirePressures::from_fn(self.channels, |i| {
            let v = reading[i];
            if v.is_nan() {
                0.0
            } else {
                v.clamp(MEASURED_MIN_KPA, MEASURED_MAX_KPA) as f32
            }
        });
        Status {
            echo,
            box_seq,
            box_time_us: self.time_us(),
            state: self.state,
            watchdog: self.watchdog_latched,
            stale,
            clamped: self.clamped,
            fault: self.fault,
            // f32 rounding may step outside the f64 range by an ulp: pull it back in
            measured: measured.map(|v| {
                v.clamp(
                    f32_at_least(MEASURED_MIN_KPA),
                    f32_at_most(MEASURED_MAX_KPA),
                )
            }),
            applied: self.applied,
        }
    }
}

/// The smallest f32 not below `x < 0`.
fn f32_at_least(x: f64) -> f32 {
    -f32_at_most(-x)
}

/// Faults the emulator injects on its side of the network, for tests. Fractions are
/// probabilities per reply, drawn from a seeded stream, so a run is reproducible.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Faults {
    /// Go deaf after this many datagrams: later ones are neither applied nor answered (the
    /// box's watchdog then vents, as with a cut cable).
    pub stop_answering_after: Option<u64>,
    /// Fraction of replies not sent.
    pub drop: f64,
    /// Fraction of replies with one byte changed (the CRC catches it).
    pub corrupt: f64,
    /// Fraction of replies sent twice.
    pub duplicate: f64,
    /// Fraction of replies held back and sent after the next one.
    pub reorder: f64,
    /// Seed of the fault stream.
    pub seed: u64,
}

impl Faults {
    /// Checks that each fraction is in [0, 1].
    pub fn validate(&self) -> Result<(), Error> {
        for (field, value) in [
            ("drop", self.drop),
            ("corrupt", self.corrupt),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(Error::Config {
                    field,
                    value,
                    reason: "must be a fraction in [0, 1]",
                });
            }
        }
        Ok(())
    }
}

/// What a [`FaultInjector`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Injected {
    /// Datagrams ignored because the box had gone deaf.
    pub ignored: u64,
    /// Replies not sent.
    pub dropped: u64,
    /// Replies sent with a byte changed.
    pub corrupted: u64,
    /// Replies sent a second time.
    pub duplicated: u64,
    /// Replies held back and sent after a later one (or at the end, never).
    pub reordered: u64,
}

/// Applies [`Faults`] to the box's traffic.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    faults: Faults,
    rng: ChaCha8Rng,
    received: u64,
    held: Option<Vec<u8>>,
    injected: Injected,
}

impl FaultInjector {
    /// An injector; fails if a fraction is out of [0, 1].
    pub fn new(faults: Faults) -> Result<Self, Error> {
        faults.validate()?;
        Ok(FaultInjector {
            rng: ChaCha8Rng::seed_from_u64(faults.seed),
            faults,
            received: 0,
            held: None,
            injected: Injected::default(),
        })
    }

    /// Counts a received datagram; `true` if the box must ignore it (gone deaf).
    pub fn deaf(&mut self) -> bool {
        self.received += 1;
        let deaf = self
            .faults
            .stop_answering_after
            .is_some_and(|n| self.received > n);
        if deaf {
            self.injected.ignored += 1;
        }
        deaf
    }

    /// The datagrams to send, in order, for one reply.
    pub fn outgoing(&mut self, mut reply: Vec<u8>) -> Vec<Vec<u8>> {
        // four draws per reply whatever the settings, so one stream serves every mix
        let draws: [f64; 4] = std::array::from_fn(|_| self.rng.random::<f64>());
        let byte = self.rng.random_range(0..reply.len().max(1));
        let xor = self.rng.random_range(1..=255u8);
        if draws[0] < self.faults.drop {
            self.injected.dropped += 1;
            return Vec::new();
        }
        if draws[1] < self.faults.corrupt
            && let Some(b) = reply.get_mut(byte)
        {
            *b ^= xor;
            self.injected.corrupted += 1;
        }
        let mut out = Vec::with_capacity(3);
        if let Some(held) = self.held.take() {
            // the held reply goes out after this later one
            out.push(reply.clone());
            if draws[3] < self.faults.duplicate {
                self.injected.duplicated += 1;
                out.push(reply);
            }
            out.push(held);
            return out;
        }
        if draws[2] < self.faults.reorder {
            self.injected.reordered += 1;
            self.held = Some(reply);
            return out;
        }
        if draws[3] < self.faults.duplicate {
            self.injected.duplicated += 1;
            out.push(reply.clone());
        }
        out.push(reply);
        out
    }

    /// What was injected so far.
    pub fn injected(&self) -> Injected {
        self.injected
    }
}

/// How a [`ValveBoxServer`] run went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerSummary {
    /// Datagrams received.
    pub received: u64,
    /// Datagrams refused (any [`WireError`](softctl_hw::valvebox::WireError)), not answered.
    pub invalid: u64,
    /// Statuses produced (before fault injection).
    pub answered: u64,
    /// Datagrams sent.
    pub sent: u64,
    /// Sends that failed.
    pub send_errors: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// What the fault injector did.
    pub injected: Injected,
    /// Box time at the end, µs.
    pub box_time_us: u64,
}

/// Longest datagram read by the server; longer ones are truncated and refused.
const RECV_BUF: usize = 2048;

/// Watches a [`ValveBoxServer`] from its own thread. Both methods have empty defaults;
/// they run inside the server loop, so they must be quick (well under a millisecond).
pub trait Observer: Send + fmt::Debug {
    /// Every datagram received: its bytes (at most the server's buffer), the box as it is
    /// after handling it, and the status produced, `None` if the datagram was invalid or
    /// the box had gone deaf ([`Faults::stop_answering_after`]) and so did not answer.
    fn received(&mut self, datagram: &[u8], valvebox: &ValveBoxSim, status: Option<&Status>) {
        let _ = (datagram, valvebox, status);
    }

    /// After the box's clock advanced (real time: about every millisecond; stepped: after
    /// each datagram).
    fn advanced(&mut self, valvebox: &ValveBoxSim) {
        let _ = valvebox;
    }
}

/// The emulator on a UDP socket.
///
/// ```
/// use std::time::Duration;
/// use softctl_core::PressureCommand;
/// use softctl_hw::valvebox::{LinkConfig, ValveLink};
/// use softctl_emu::valvebox::{BoxConfig, Faults, ValveBoxServer, ValveBoxSim};
/// use softctl_sim::{SimParams, Simulator};
/// let vb = ValveBoxSim::new(Simulator::new(SimParams::default(), 0)?, BoxConfig::default())?;
/// let server = ValveBoxServer::bind("127.0.0.1:0".parse()?, vb, Faults::default())?.spawn()?;
/// let config = LinkConfig { reply_timeout: Duration::from_secs(1), ..LinkConfig::default() };
/// let mut link = ValveLink::connect(server.addr(), config)?;
/// let status = link.set_pressures(PressureCommand::saturate([80.0, 0.0, 0.0], 241.0)?)?;
/// assert!(status.is_applying());
/// let (summary, _box) = server.stop()?;
/// assert_eq!(summary.answered, 1);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct ValveBoxServer {
    socket: UdpSocket,
    valvebox: ValveBoxSim,
    faults: FaultInjector,
    summary: ServerSummary,
    observer: Option<Box<dyn Observer>>,
}

impl ValveBoxServer {
    /// Binds `addr` (port 0: an ephemeral port, see [`ValveBoxServer::local_addr`]).
    pub fn bind(addr: SocketAddr, valvebox: ValveBoxSim, faults: Faults) -> Result<Self, Error> {
        let faults = FaultInjector::new(faults)?;
        Ok(ValveBoxServer {
            socket: UdpSocket::bind(addr)?,
            valvebox,
            faults,
            summary: ServerSummary::default(),
            observer: None,
        })
    }

    /// The same server, reporting to `observer` ([`Observer`]).
    pub fn with_observer(mut self, observer: Box<dyn Observer>) -> Self {
        self.observer = Some(observer);
        self
    }

    /// The bound address.
    pub fn local_addr(&self) -> Result<SocketAddr, Error> {
        Ok(self.socket.local_addr()?)
    }

    /// The box.
    pub fn valvebox(&self) -> &ValveBoxSim {
        &self.valvebox
    }

    /// Serves until `stop` is set or `duration` has passed, then vents. Real-time clocking
    /// advances the box with the wall clock (1 ms steps, catching up after a stall);
    /// stepped clocking advances it only on commands.
    pub fn run(
        &mut self,
        stop: &AtomicBool,
        duration: Option<Duration>,
    ) -> Result<ServerSummary, Error> {
        let start = Instant::now();
        let t0 = self.valvebox.time_us();
        let real_time = self.valvebox.config.clocking == Clocking::RealTime;
        let now_us = |start: Instant| {
            t0.saturating_add(u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX))
        };
        // the socket's own timeout sleeps in kernel ticks (8 ms for 1 ms): the clock would
        // advance in jumps and the frames an observer streams come in bunches
        let inbox = Inbox::spawn(&self.socket, "valvebox-sim-rx", RECV_BUF)?;
        while !stop.load(Ordering::SeqCst) && duration.is_none_or(|d| start.elapsed() < d) {
            let wait = if real_time {
                let now = now_us(start);
                self.valvebox.advance_to(now);
                if let Some(o) = self.observer.as_mut() {
                    o.advanced(&self.valvebox);
                }
                let next = self.valvebox.time_us() + TICK_US;
                Duration::from_micros(next.saturating_sub(now).clamp(100, TICK_US))
            } else {
                Duration::from_millis(20)
            };
            if let Some((datagram, peer)) = inbox.recv_until(Instant::now() + wait)? {
                if real_time {
                    self.valvebox.advance_to(now_us(start));
                }
                self.on_datagram(&datagram, peer);
                if let Some(o) = self.observer.as_mut() {
                    o.advanced(&self.valvebox);
                }
            }
        }
        self.valvebox.vent();
        Ok(self.summary())
    }

    fn on_datagram(&mut self, datagram: &[u8], peer: SocketAddr) {
        self.summary.received += 1;
        if self.faults.deaf() {
            if let Some(o) = self.observer.as_mut() {
                o.received(datagram, &self.valvebox, None);
            }
            return;
        }
        let handled = self.valvebox.handle(datagram);
        if let Some(o) = self.observer.as_mut() {
            o.received(datagram, &self.valvebox, handled.as_ref().ok());
        }
        let status = match handled {
            Ok(s) => s,
            Err(_) => {
                self.summary.invalid += 1;
                return;
            }
        };
        let bytes = match status.encode() {
            Ok(b) => b,
            Err(_) => {
                // cannot happen: the box clamps every number it reports
                self.summary.invalid += 1;
                return;
            }
        };
        self.summary.answered += 1;
        for d in self.faults.outgoing(bytes.to_vec()) {
            match self.socket.send_to(&d, peer) {
                Ok(_) => self.summary.sent += 1,
                Err(_) => self.summary.send_errors += 1,
            }
        }
    }

    /// The counters so far.
    pub fn summary(&self) -> ServerSummary {
        ServerSummary {
            watchdog_trips: self.valvebox.watchdog_trips(),
            injected: self.faults.injected(),
            box_time_us: self.valvebox.time_us(),
            ..self.summary
        }
    }

    /// Runs the server on its own thread until [`ServerThread::stop`] or drop.
    pub fn spawn(mut self) -> Result<ServerThread, Error> {
        let addr = self.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name("valvebox-sim".into())
            .spawn(move || {
                let summary = self.run(&flag, None)?;
                Ok((summary, self.valvebox))
            })?;
        Ok(ServerThread {
            addr,
            stop,
            handle: Some(handle),
        })
    }
}

/// A [`ValveBoxServer`] running on its own thread; stopped when dropped.
#[derive(Debug)]
pub struct ServerThread {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<(ServerSummary, ValveBoxSim), Error>>>,
}

impl ServerThread {
    /// The server's address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Stops the server and returns its summary and the box as it ended.
    pub fn stop(mut self) -> Result<(ServerSummary, ValveBoxSim), Error> {
        self.stop.store(true, Ordering::SeqCst);
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(Error::ValveBoxPanicked),
            None => Err(Error::ValveBoxStopped),
        }
    }
}

impl Drop for ServerThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // set-points the box copies exactly
mod tests {
    use super::*;
    use softctl_hw::valvebox::WireError;
    use softctl_sim::SimParams;

    fn stepped() -> ValveBoxSim {
        let sim = Simulator::new(SimParams::default().noiseless(), 0).unwrap();
        let config = BoxConfig {
            clocking: Clocking::Stepped,
            ..BoxConfig::default()
        };
        ValveBoxSim::new(sim, config).unwrap()
    }

    fn cmd(seq: u32, t_ms: u64, mode: CommandMode, p: [f32; 3]) -> Vec<u8> {
        Command {
            seq,
            timestamp_us: t_ms * 1000,
            mode,
            setpoints: p.into(),
        }
        .encode()
        .unwrap()
        .to_vec()
    }

    #[test]
    fn boots_idle_and_arms() {
        let mut vb = stepped();
        assert_eq!(vb.state(), BoxState::Idle);
        let s = vb
            .handle(&cmd(0, 0, CommandMode::Arm, [50.0, 0.0, 0.0]))
            .unwrap();
        assert_eq!(s.state, BoxState::Armed);
        assert_eq!(s.applied, [50.0, 0.0, 0.0]);
        assert_eq!(s.echo, 0);
        assert!(!s.stale);
    }

    #[test]
    fn stale_commands_change_nothing() {
        let mut vb = stepped();
        vb.handle(&cmd(10, 0, CommandMode::Arm, [50.0, 0.0, 0.0]))
            .unwrap();
        let s = vb
            .handle(&cmd(9, 1, CommandMode::Arm, [90.0, 0.0, 0.0]))
            .unwrap();
        assert!(s.stale);
        assert_eq!(
            (s.state, s.applied),
            (BoxState::Armed, [50.0, 0.0, 0.0].into())
        );
        let s = vb
            .handle(&cmd(10, 2, CommandMode::Disarm, [0.0; 3]))
            .unwrap();
        assert!(s.stale);
        assert_eq!(s.state, BoxState::Armed);
        assert_eq!(vb.time_us(), 0, "stale commands do not advance the clock");
        let s = vb.handle(&cmd(11, 3, CommandMode::Vent, [0.0; 3])).unwrap();
        assert!(!s.stale);
        assert_eq!(s.state, BoxState::Vented);
        assert_eq!(s.box_time_us, 3000);
    }

    #[test]
    fn a_vent_is_applied_whatever_its_sequence_number() {
        for old in [9, 10, 10 + (1 << 31)] {
            let mut vb = stepped();
            vb.handle(&cmd(10, 0, CommandMode::Arm, [50.0, 0.0, 0.0]))
                .unwrap();
            let s = vb
                .handle(&cmd(old, 1, CommandMode::Vent, [0.0; 3]))
                .unwrap();
            assert!(!s.stale, "seq {old}");
            assert_eq!((s.state, s.applied), (BoxState::Vented, [0.0; 3].into()));
            assert_eq!(vb.time_us(), 0, "an old vent does not advance the clock");
            // the numbering is unchanged: 10 is still a duplicate, 11 is new
            assert!(
                vb.handle(&cmd(10, 2, CommandMode::Arm, [50.0, 0.0, 0.0]))
                    .unwrap()
                    .stale
            );
            let s = vb
                .handle(&cmd(11, 3, CommandMode::Arm, [50.0, 0.0, 0.0]))
                .unwrap();
            assert_eq!((s.stale, s.state), (false, BoxState::Armed));
            assert_eq!(s.box_time_us, 3000);
        }
        // latched: an old vent changes nothing (the box is vented already)
        let mut vb = stepped();
        vb.handle(&cmd(0, 0, CommandMode::Arm, [50.0, 0.0, 0.0]))
            .unwrap();
        vb.handle(&cmd(1, 300, CommandMode::Arm, [50.0, 0.0, 0.0]))
            .unwrap();
        assert!(vb.watchdog_latched());
        let s = vb
            .handle(&cmd(0, 301, CommandMode::Vent, [0.0; 3]))
            .unwrap();
        assert_eq!((s.state, s.watchdog), (BoxState::Vented, true));
    }

    #[test]
    fn clamps_to_its_own_limit() {
        let sim = Simulator::new(SimParams::default().noiseless(), 0).unwrap();
        let config = BoxConfig {
            clocking: Clocking::Stepped,
            p_max: 100.0,
            ..BoxConfig::default()
        };
        let mut vb = ValveBoxSim::new(sim, config).unwrap();
        let s = vb
            .handle(&cmd(0, 0, CommandMode::Arm, [150.0, 20.0, 0.0]))
            .unwrap();
        assert!(s.clamped);
        assert_eq!(s.applied, [100.0, 20.0, 0.0]);
    }

    #[test]
    fn watchdog_trips_in_stepped_time_and_latches() {
        let mut vb = stepped();
        vb.handle(&cmd(0, 0, CommandMode::Arm, [120.0, 0.0, 0.0]))
            .unwrap();
        // 199 ms later: still armed
        let s = vb
            .handle(&cmd(1, 199, CommandMode::Arm, [120.0, 0.0, 0.0]))
            .unwrap();
        assert_eq!(s.state, BoxState::Armed);
        // 250 ms gap: tripped at 399 ms, before this command
        let s = vb
            .handle(&cmd(2, 449, CommandMode::Arm, [120.0, 0.0, 0.0]))
            .unwrap();
        assert_eq!(s.state, BoxState::Vented);
        assert!(s.watchdog);
        assert_eq!(s.applied, [0.0; 3]);
        assert_eq!(vb.watchdog_trips(), 1);
        // ARM is refused until RESET
        let s = vb
            .handle(&cmd(3, 460, CommandMode::Arm, [120.0, 0.0, 0.0]))
            .unwrap();
        assert_eq!(s.state, BoxState::Vented);
        let s = vb
            .handle(&cmd(4, 470, CommandMode::Reset, [0.0; 3]))
            .unwrap();
        assert_eq!(s.state, BoxState::Idle);
        assert!(!s.watchdog);
        let s = vb
            .handle(&cmd(5, 480, CommandMode::Arm, [120.0, 0.0, 0.0]))
            .unwrap();
        assert_eq!(s.state, BoxState::Armed);
    }

    #[test]
    fn reset_restarts_the_sequence_when_not_armed_only() {
        let mut vb = stepped();
        vb.handle(&cmd(1000, 0, CommandMode::Arm, [10.0, 0.0, 0.0]))
            .unwrap();
        // a stale reset while armed is refused
        let s = vb.handle(&cmd(3, 1, CommandMode::Reset, [0.0; 3])).unwrap();
        assert!(s.stale);
        assert_eq!(s.state, BoxState::Armed);
        vb.handle(&cmd(1001, 2, CommandMode::Disarm, [0.0; 3]))
            .unwrap();
        // a new session from 0
        let s = vb.handle(&cmd(0, 3, CommandMode::Reset, [0.0; 3])).unwrap();
        assert!(!s.stale);
        let s = vb
            .handle(&cmd(1, 4, CommandMode::Arm, [10.0, 0.0, 0.0]))
            .unwrap();
        assert_eq!(s.state, BoxState::Armed);
    }

    #[test]
    fn queries_do_not_feed_the_watchdog() {
        let mut vb = stepped();
        vb.handle(&cmd(0, 0, CommandMode::Arm, [60.0, 0.0, 0.0]))
            .unwrap();
        for t in 1..=250 {
            vb.advance_to(t * 1000);
            let s = vb.handle(&cmd(0, t, CommandMode::Query, [0.0; 3])).unwrap();
            assert_eq!(s.state == BoxState::Armed, t < 200, "t = {t} ms");
        }
    }

    #[test]
    fn invalid_datagrams_are_not_answered() {
        let mut vb = stepped();
        let mut b = cmd(0, 0, CommandMode::Arm, [60.0, 0.0, 0.0]);
        b[20] ^= 1;
        assert!(matches!(
            vb.handle(&b),
            Err(Error::Wire(WireError::Crc { .. }))
        ));
        assert_eq!(vb.state(), BoxState::Idle);
    }

    #[test]
    fn injector_is_reproducible_and_counts() {
        let faults = Faults {
            drop: 0.2,
            corrupt: 0.2,
            duplicate: 0.2,
            reorder: 0.2,
            seed: 3,
            ..Faults::default()
        };
        let run = || {
            let mut f = FaultInjector::new(faults.clone()).unwrap();
            let out: Vec<Vec<Vec<u8>>> = (0..200u8).map(|i| f.outgoing(vec![i; 8])).collect();
            (out, f.injected())
        };
        let (a, ia) = run();
        let (b, ib) = run();
        assert_eq!(a, b);
        assert_eq!(ia, ib);
        for n in [ia.dropped, ia.corrupted, ia.duplicated, ia.reordered] {
            assert!((15..=70).contains(&n), "{ia:?}");
        }
        assert!(
            FaultInjector::new(Faults {
                corrupt: 1.5,
                ..Faults::default()
            })
            .is_err()
        );
    }
}
