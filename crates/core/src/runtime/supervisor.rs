//! The safety supervisor between every controller and every plant (the simulator
//! included): whatever the network, the markers or the gains do, the actuator stays safe.
//!
//! [`Supervised`] wraps any [`Plant`] and enforces, on every period:
//!
//! | check | action |
//! |---|---|
//! | pressure limit | every command is clamped to `[0, p_max]` (its own limit, at most the plant's) |
//! | rate limit | each chamber's command moves at most `rate_limit · dt` per period (off by default: the staircase excitation is a step by design) |
//! | stale measurement (its time has not advanced for more than `stale_after`, 0.1 s) | the tip is withheld (`None`), so the controller holds its integral and keeps its feedforward |
//! | stale for more than `stale_vent_after` (0.5 s) | vent, [`TripReason::Stale`] |
//! | marker dropout (no tip, or a tip that is not finite or beyond ±[`MAX_TIP_MM`]) for more than `dropout_vent_after` (1 s) | vent, [`TripReason::Dropout`] |
//! | the plant fails (timeout, broken pipe, fault) | one vent command is attempted, the error is passed on |
//! | the supervisor is dropped without [`Plant::stop`] (a panic, an early return) | vent, then the plant's own stop |
//!
//! After a trip the plant has been sent 0 kPa on every chamber and every further step
//! returns [`PlantError::Tripped`]. Divergence of the loop (a growing or oscillating
//! tracking error) needs the reference and is watched in the closed loop by
//! [`crate::runtime::closed_loop::DivergenceGuard`]; Ctrl-C by [`crate::runtime::closed_loop::StopFlag`].
//!
//! Every way out of a run vents (docs/supervisor.md, "Every way out of a run"): a trip
//! here, a guard in the loop, a plant failure (one vent is tried on whatever part of the
//! link still carries it), a stop, and — through [`Drop`] — a panic or an early return
//! that never reached [`Plant::stop`].

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::chambers::Pressures;
use crate::runtime::plant::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

/// Why a run was stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TripReason {
    /// The tracking error stayed above the bound: the loop is diverging.
    Divergence {
        /// The error when it tripped, mm.
        error: f64,
        /// The bound, mm.
        bound: f64,
    },
    /// The error oscillated: the RMS of its fast part exceeded the limit.
    Oscillation {
        /// That RMS, mm.
        rms: f64,
        /// The limit, mm.
        limit: f64,
    },
    /// The measurement stopped advancing (a frozen motion-capture stream).
    Stale {
        /// For how long, s.
        seconds: f64,
    },
    /// No tip measurement (markers lost) for too long.
    Dropout {
        /// For how long, s.
        seconds: f64,
    },
    /// The operator asked to stop (Ctrl-C, SIGINT).
    Interrupted,
    /// The process was asked to end (SIGTERM: `kill`, a service manager, a job scheduler).
    Terminated,
    /// The controlling terminal or session went away (SIGHUP: a closed terminal, a dropped
    /// SSH connection).
    HangUp,
    /// The plant failed (a timeout, a protocol violation, its process ended): the run ends
    /// with the error, which is reported beside the trip.
    PlantFailure,
    /// softctl could not write its output (the run's log, standard output).
    OutputFailure,
    /// softctl itself failed (a panic: a bug).
    Panic,
}

impl TripReason {
    /// A short code for logs (no commas): `divergence`, `oscillation`, `stale`, `dropout`,
    /// `interrupted`, `terminated`, `hangup`, `plant_failure`, `output_failure`, `panic`.
    pub fn code(&self) -> &'static str {
        match self {
            TripReason::Divergence { .. } => "divergence",
            TripReason::Oscillation { .. } => "oscillation",
            TripReason::Stale { .. } => "stale",
            TripReason::Dropout { .. } => "dropout",
            TripReason::Interrupted => "interrupted",
            TripReason::Terminated => "terminated",
            TripReason::HangUp => "hangup",
            TripReason::PlantFailure => "plant_failure",
            TripReason::OutputFailure => "output_failure",
            TripReason::Panic => "panic",
        }
    }

    /// Whether the operator (or the system on the operator's behalf: a signal) stopped the
    /// run, rather than a safety check or a failure.
    pub fn is_stop_request(&self) -> bool {
        matches!(
            self,
            TripReason::Interrupted | TripReason::Terminated | TripReason::HangUp
        )
    }
}

impl std::fmt::Display for TripReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TripReason::Divergence { error, bound } => write!(
                f,
                "divergence: tracking error {error:.1} mm stayed above {bound:.1} mm"
            ),
            TripReason::Oscillation { rms, limit } => write!(
                f,
                "oscillation: fast part of the tracking error {rms:.1} mm RMS, above {limit:.1} mm"
            ),
            TripReason::Stale { seconds } => write!(
                f,
                "stale measurement: the motion capture did not advance for {seconds:.2} s"
            ),
            TripReason::Dropout { seconds } => {
                write!(f, "marker dropout: no tip measurement for {seconds:.2} s")
            }
            TripReason::Interrupted => write!(f, "interrupted by the operator (SIGINT)"),
            TripReason::Terminated => write!(f, "terminated (SIGTERM)"),
            TripReason::HangUp => write!(f, "hung up (SIGHUP: the terminal or session closed)"),
            TripReason::PlantFailure => write!(f, "the plant failed"),
            TripReason::OutputFailure => write!(f, "softctl could not write its output"),
            TripReason::Panic => write!(f, "softctl failed (a panic)"),
        }
    }
}

/// The largest |coordinate| of a tip the supervisor believes, mm (the bound the dataset
/// and path readers use, [`crate::identify::dataset::MAX_ABS_POSITION_MM`]): a finite tip beyond it
/// (a motion-capture glitch, a bridge that sends raw counts) is a dropout.
pub const MAX_TIP_MM: f64 = crate::identify::dataset::MAX_ABS_POSITION_MM;

/// Limits and timeouts of the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Pressure limit, kPa (the smaller of this and the plant's is used).
    pub p_max: f64,
    /// Largest command change per chamber, kPa/s; `None`: no rate limit.
    pub rate_limit: Option<f64>,
    /// A measurement whose time has not advanced for longer than this is stale, s.
    pub stale_after: f64,
    /// Stale for longer than this: vent and stop, s.
    pub stale_vent_after: f64,
    /// No tip for longer than this: vent and stop, s.
    pub dropout_vent_after: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            p_max: crate::P_MAX_KPA,
            rate_limit: None,
            stale_after: 0.1,
            stale_vent_after: 0.5,
            dropout_vent_after: 1.0,
        }
    }
}

/// A [`SupervisorConfig`] that cannot run; the message names the field.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SupervisorError {
    /// A limit or timeout that is not finite and positive.
    #[error("supervisor: {name} must be finite and > 0, got {value}")]
    NotPositive {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The vent comes before the measurement is even called stale.
    #[error(
        "supervisor: stale_vent_after ({stale_vent_after}) must be ≥ stale_after ({stale_after})"
    )]
    VentBeforeStale {
        /// [`SupervisorConfig::stale_vent_after`], s.
        stale_vent_after: f64,
        /// [`SupervisorConfig::stale_after`], s.
        stale_after: f64,
    },
}

impl SupervisorConfig {
    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<(), SupervisorError> {
        let positive = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(SupervisorError::NotPositive { name, value })
            }
        };
        positive("p_max", self.p_max)?;
        if let Some(r) = self.rate_limit {
            positive("rate_limit", r)?;
        }
        positive("stale_after", self.stale_after)?;
        positive("stale_vent_after", self.stale_vent_after)?;
        positive("dropout_vent_after", self.dropout_vent_after)?;
        if self.stale_vent_after < self.stale_after {
            return Err(SupervisorError::VentBeforeStale {
                stale_vent_after: self.stale_vent_after,
                stale_after: self.stale_after,
            });
        }
        Ok(())
    }
}

/// What the supervisor has done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SupervisorStats {
    /// Commands clamped to the pressure limit.
    pub clamped: usize,
    /// Commands slowed by the rate limit.
    pub rate_limited: usize,
    /// Measurements withheld as stale.
    pub stale: usize,
    /// Measurements without a tip (absurd ones included).
    pub dropouts: usize,
    /// Measurements whose tip was finite but beyond ±[`MAX_TIP_MM`], counted as dropouts.
    pub absurd: usize,
}

/// A plant behind the safety supervisor.
///
/// Dropping it without [`Plant::stop`] (a panic unwinding through the run, an early
/// return) vents the plant and stops it: the last command a plant gets from a supervised
/// session is always the vent.
#[derive(Debug)]
pub struct Supervised<P: Plant> {
    inner: P,
    config: SupervisorConfig,
    p_max: f64,
    info: PlantInfo,
    last_command: Pressures,
    last_fresh_t: f64,
    stale_for: f64,
    missing_for: f64,
    tripped: Option<TripReason>,
    stats: SupervisorStats,
    /// [`Plant::stop`] has run.
    stopped: bool,
}

impl<P: Plant> Supervised<P> {
    /// Wraps `inner`; `config` must be valid ([`SupervisorConfig::validate`]).
    pub fn new(inner: P, config: SupervisorConfig) -> Result<Self, SupervisorError> {
        config.validate()?;
        let mut info = inner.info().clone();
        let p_max = config.p_max.min(info.p_max);
        info.p_max = p_max;
        info.description = format!("{} (supervised)", info.description);
        Ok(Self {
            last_command: info.initial.pressure.map(|p| p.clamp(0.0, p_max)),
            last_fresh_t: info.initial.t,
            info,
            inner,
            config,
            p_max,
            stale_for: 0.0,
            missing_for: 0.0,
            tripped: None,
            stats: SupervisorStats::default(),
            stopped: false,
        })
    }

    /// The wrapped plant.
    pub fn inner(&self) -> &P {
        &self.inner
    }

    /// The trip, if the supervisor stopped the plant.
    pub fn tripped(&self) -> Option<TripReason> {
        self.tripped
    }

    /// Counters.
    pub fn stats(&self) -> SupervisorStats {
        self.stats
    }

    /// The command that is sent for `wanted`: clamped, then rate limited.
    fn limit(&mut self, wanted: PressureCommand) -> PressureCommand {
        let w = wanted.pressures();
        let mut c = w.map(|p| p.clamp(0.0, self.p_max));
        if c != w {
            self.stats.clamped += 1;
        }
        if let Some(rate) = self.config.rate_limit {
            let step = rate * self.info.dt;
            let limited = c.zip_map(&self.last_command, |c, last| {
                c.clamp(last - step, last + step)
            });
            if limited != c {
                self.stats.rate_limited += 1;
            }
            c = limited;
        }
        // finite and in range by construction; the fallback is the vent
        PressureCommand::checked(c, self.p_max).unwrap_or(PressureCommand::zero(c.channels()))
    }

    /// The vent: every chamber of the plant at 0 kPa.
    fn vent(&self) -> PressureCommand {
        PressureCommand::zero(self.info.channels())
    }

    /// Vents and records the trip.
    fn trip(&mut self, reason: TripReason) -> PlantError {
        let _ = self.inner.step(self.vent());
        self.last_command = Pressures::zeros(self.info.channels());
        self.tripped = Some(reason);
        PlantError::Tripped(reason)
    }
}

impl<P: Plant> Plant for Supervised<P> {
    fn info(&self) -> &PlantInfo {
        &self.info
    }

    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        if let Some(reason) = self.tripped {
            return Err(PlantError::Tripped(reason));
        }
        if command.channels() != self.info.channels() {
            // a controller built for another actuator: nothing it says can be sent
            let _ = self.inner.step(self.vent());
            self.last_command = Pressures::zeros(self.info.channels());
            return Err(PlantError::WrongChannels {
                expected: self.info.channels().get(),
                found: command.channels().get(),
            });
        }
        let sent = self.limit(command);
        let mut m = match self.inner.step(sent) {
            Ok(m) => m,
            Err(e) => {
                // the plant may still hear a vent (a timeout, a fault report); try once
                let _ = self.inner.step(self.vent());
                self.last_command = Pressures::zeros(self.info.channels());
                return Err(e);
            }
        };
        self.last_command = sent.pressures();
        let dt = self.info.dt;
        if m.t > self.last_fresh_t {
            self.last_fresh_t = m.t;
            self.stale_for = 0.0;
        } else {
            self.stale_for += dt;
        }
        if self.stale_for > self.config.stale_vent_after + 1e-9 {
            return Err(self.trip(TripReason::Stale {
                seconds: self.stale_for,
            }));
        }
        if self.stale_for > self.config.stale_after + 1e-9 {
            self.stats.stale += 1;
            m.tip = None;
        }
        if m.tip
            .is_some_and(|p| p.iter().all(|v| v.is_finite()) && p.amax() > MAX_TIP_MM)
        {
            self.stats.absurd += 1;
            m.tip = None;
        }
        if m.tip.is_some_and(|p| p.iter().all(|v| v.is_finite())) {
            self.missing_for = 0.0;
        } else {
            m.tip = None;
            self.stats.dropouts += 1;
            self.missing_for += dt;
            if self.missing_for > self.config.dropout_vent_after + 1e-9 {
                return Err(self.trip(TripReason::Dropout {
                    seconds: self.missing_for,
                }));
            }
        }
        Ok(m)
    }

    fn ground_truth(&self) -> Option<Vector3<f64>> {
        self.inner.ground_truth()
    }

    fn stop(&mut self) -> Result<(), PlantError> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        if self.tripped.is_none() {
            let _ = self.inner.step(self.vent());
        }
        self.inner.stop()
    }
}

impl<P: Plant> Drop for Supervised<P> {
    /// A session that was never stopped (a panic, an early return) is vented and stopped
    /// here; a stopped one is left alone.
    fn drop(&mut self) {
        if !self.stopped {
            let _ = self.stop();
        }
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // clamps and vents are exact
mod tests {
    use super::*;

    /// Records commands; the tip is `Some` and time advances unless told otherwise.
    #[derive(Debug)]
    struct Recorder {
        info: PlantInfo,
        sent: Vec<Vec<f64>>,
        frozen: bool,
        t: f64,
    }

    impl Recorder {
        fn new() -> Self {
            Self {
                info: PlantInfo {
                    dt: 0.02,
                    p_max: 241.0,
                    initial: Measurement {
                        t: 0.0,
                        tip: Some(Vector3::new(0.0, 0.0, 200.0)),
                        pressure: Pressures::zeros(crate::chambers::Channels::THREE),
                    },
                    description: "recorder".into(),
                },
                sent: Vec::new(),
                frozen: false,
                t: 0.0,
            }
        }
    }

    impl Plant for Recorder {
        fn info(&self) -> &PlantInfo {
            &self.info
        }
        fn step(&mut self, c: PressureCommand) -> Result<Measurement, PlantError> {
            self.sent.push(c.kpa().to_vec());
            if !self.frozen {
                self.t += 0.02;
            }
            Ok(Measurement {
                t: self.t,
                tip: Some(Vector3::new(0.0, 0.0, 200.0)),
                pressure: c.pressures(),
            })
        }
    }

    fn cmd(p: [f64; 3]) -> PressureCommand {
        PressureCommand::checked(p, 241.0).unwrap()
    }

    #[test]
    fn clamps_to_its_own_limit_and_reports_it() {
        let cfg = SupervisorConfig {
            p_max: 150.0,
            ..SupervisorConfig::default()
        };
        let mut s = Supervised::new(Recorder::new(), cfg).unwrap();
        assert_eq!(s.info().p_max, 150.0);
        s.step(cmd([200.0, 100.0, 241.0])).unwrap();
        assert_eq!(s.inner().sent[0], [150.0, 100.0, 150.0]);
        assert_eq!(s.stats().clamped, 1);
    }

    #[test]
    fn the_rate_limit_moves_each_chamber_at_most_rate_dt() {
        let cfg = SupervisorConfig {
            rate_limit: Some(500.0), // 10 kPa per 20 ms
            ..SupervisorConfig::default()
        };
        let mut s = Supervised::new(Recorder::new(), cfg).unwrap();
        for _ in 0..5 {
            s.step(cmd([241.0, 5.0, 0.0])).unwrap();
        }
        let sent = &s.inner().sent;
        assert_eq!(sent[0], [10.0, 5.0, 0.0]);
        assert_eq!(sent[4], [50.0, 5.0, 0.0]);
        for w in sent.windows(2) {
            for (a, b) in w[0].iter().zip(&w[1]) {
                assert!((b - a).abs() <= 10.0 + 1e-12);
            }
        }
    }

    #[test]
    fn a_frozen_stream_is_held_then_vented_and_stays_stopped() {
        let mut s = Supervised::new(Recorder::new(), SupervisorConfig::default()).unwrap();
        s.step(cmd([100.0; 3])).unwrap();
        s.inner.frozen = true;
        let mut held = 0;
        let err = loop {
            match s.step(cmd([100.0; 3])) {
                Ok(m) => {
                    if m.tip.is_none() {
                        held += 1;
                    }
                }
                Err(e) => break e,
            }
        };
        // stale after 0.1 s (5 periods), vented after 0.5 s (25 periods)
        assert_eq!(held, 20, "held periods");
        assert!(
            matches!(err, PlantError::Tripped(TripReason::Stale { .. })),
            "{err}"
        );
        assert_eq!(*s.inner().sent.last().unwrap(), [0.0; 3]);
        let n = s.inner().sent.len();
        assert!(matches!(
            s.step(cmd([100.0; 3])),
            Err(PlantError::Tripped(_))
        ));
        assert_eq!(s.inner().sent.len(), n, "nothing sent after a trip");
    }

    /// Writes what it is sent into a log that outlives it.
    #[derive(Debug)]
    struct Shared {
        info: PlantInfo,
        log: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
        tip: Vector3<f64>,
        t: f64,
    }

    impl Plant for Shared {
        fn info(&self) -> &PlantInfo {
            &self.info
        }
        fn step(&mut self, c: PressureCommand) -> Result<Measurement, PlantError> {
            self.log.lock().unwrap().push(format!("{:?}", c.kpa()));
            self.t += 0.02;
            Ok(Measurement {
                t: self.t,
                tip: Some(self.tip),
                pressure: c.pressures(),
            })
        }
        fn stop(&mut self) -> Result<(), PlantError> {
            self.log.lock().unwrap().push("stop".into());
            Ok(())
        }
    }

    fn shared(tip: Vector3<f64>) -> (Shared, std::sync::Arc<std::sync::Mutex<Vec<String>>>) {
        let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let plant = Shared {
            info: Recorder::new().info,
            log: log.clone(),
            tip,
            t: 0.0,
        };
        (plant, log)
    }

    #[test]
    fn a_panic_in_the_run_vents_and_stops_the_plant() {
        let (plant, log) = shared(Vector3::new(0.0, 0.0, 200.0));
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
            let mut s = Supervised::new(plant, SupervisorConfig::default()).unwrap();
            s.step(cmd([200.0; 3])).unwrap();
            panic!("a bug in the middle of a run");
        }));
        assert!(result.is_err());
        let log = log.lock().unwrap();
        assert_eq!(log.len(), 3, "{log:?}");
        assert_eq!(log[1], format!("{:?}", [0.0; 3]), "{log:?}");
        assert_eq!(log[2], "stop", "{log:?}");
    }

    #[test]
    fn a_stopped_session_is_not_stopped_again_when_dropped() {
        let (plant, log) = shared(Vector3::new(0.0, 0.0, 200.0));
        let mut s = Supervised::new(plant, SupervisorConfig::default()).unwrap();
        s.step(cmd([200.0; 3])).unwrap();
        s.stop().unwrap();
        s.stop().unwrap();
        drop(s);
        let log = log.lock().unwrap();
        assert_eq!(log.len(), 3, "{log:?}");
        assert_eq!(log[2], "stop");
    }

    #[test]
    fn a_finite_absurd_tip_is_a_dropout_and_vents_after_the_dropout_time() {
        let (plant, log) = shared(Vector3::new(0.0, 2.0e6, 200.0));
        let mut s = Supervised::new(plant, SupervisorConfig::default()).unwrap();
        let mut held = 0;
        let err = loop {
            match s.step(cmd([100.0; 3])) {
                Ok(m) => {
                    assert!(m.tip.is_none(), "an absurd tip reached the controller");
                    held += 1;
                }
                Err(e) => break e,
            }
        };
        assert!(
            matches!(err, PlantError::Tripped(TripReason::Dropout { .. })),
            "{err}"
        );
        assert_eq!(held, 50, "1 s of dropout at 50 Hz");
        assert_eq!(s.stats().absurd, 51);
        assert_eq!(
            log.lock().unwrap().last().unwrap(),
            &format!("{:?}", [0.0; 3])
        );
    }

    #[test]
    fn stop_vents_and_bad_settings_are_refused() {
        let mut s = Supervised::new(Recorder::new(), SupervisorConfig::default()).unwrap();
        s.step(cmd([100.0; 3])).unwrap();
        s.stop().unwrap();
        assert_eq!(*s.inner().sent.last().unwrap(), [0.0; 3]);
        for bad in [
            SupervisorConfig {
                rate_limit: Some(f64::NAN),
                ..SupervisorConfig::default()
            },
            SupervisorConfig {
                stale_vent_after: 0.05,
                ..SupervisorConfig::default()
            },
        ] {
            let e = Supervised::new(Recorder::new(), bad).unwrap_err();
            assert!(e.to_string().starts_with("supervisor: "), "{e}");
        }
        let e = SupervisorConfig {
            rate_limit: Some(f64::NAN),
            ..SupervisorConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(
            matches!(e, SupervisorError::NotPositive { name: "rate_limit", value } if value.is_nan()),
            "{e}"
        );
        assert_eq!(
            e.to_string(),
            "supervisor: rate_limit must be finite and > 0, got NaN"
        );
    }
}
