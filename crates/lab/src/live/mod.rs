//! The live session of Section IV-B of Kumar & Barth: the paper's controller on the wall
//! clock, steered by an operator (the virtual marker, an obstacle, a trajectory picked on
//! the fly), what `softctl serve` shows in a browser.
//!
//! [`LiveSession::start`] takes the model (`--model`, or one identified in memory from a
//! staircase on the simulated unit, [`identify_on_simulator`]), checks the gains on it,
//! opens the plant on a control thread of its own and runs the loop there at the plant's
//! period ([`crate::realtime::Pacer`]): reference chain (virtual marker or a trajectory →
//! obstacle blending → projection onto the workspace) → the paper's controller → the plant,
//! through the one [`ClosedLoop`](softctl_core::runtime::closed_loop::ClosedLoop). The loop
//! starts vented and idle: nothing is commanded until [`LiveControls::start_control`].
//!
//! The front end never touches the loop's state: it sends commands through
//! [`LiveControls`] (a cloneable handle, any thread) and hears every period's
//! [`LiveState`] — or a [`LiveEvent::Fault`] — through the sink given to `start`, called on
//! the control thread (it must not block). Every row goes to `OUT/log.csv` (the columns of
//! `track --obstacle`'s log, the rows while vented and idle included).
//!
//! Every way out vents (docs/supervisor.md): a stop request ([`crate::stop`]) or
//! [`LiveSession::stop`] is a trip row of the log, a plant or log failure a fault (the
//! session's end is then decided by the loop, [`LiveControls::ended`]), a panic of the
//! control thread the supervisor's vent on drop. [`LiveSession::stop`] says which
//! ([`LiveEnd`]).

mod control;
mod model;

use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use serde::Serialize;
use softctl_core::control::feedback::Gains;
use softctl_core::reference::chain::SharedPoint;
use softctl_core::reference::obstacle::ObstacleConfig;
use softctl_core::reference::trajectory::{ReachableBand, Trajectory};
use softctl_core::reference::workspace::HalfEllipsoid;
use softctl_core::runtime::closed_loop::{TripReason, obstacle_log_header_for};

pub use model::identify_on_simulator;

use crate::gains::GainSpec;
use crate::observe::Observer;
use crate::plant_spec::PlantSpec;
use crate::realtime::Jitter;
use crate::runlog::LogWriter;
use crate::track::ObstacleDistanceArg;
use control::{Command, EndCell, Thread};

/// What a live session runs: the options of `softctl serve` that are not the web server's.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct LiveSpec {
    /// The plant and its supervisor (`--plant`, `--unit`, …).
    #[cfg_attr(feature = "clap", command(flatten))]
    pub plant: PlantSpec,
    /// Noise seed of the simulated plant.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub seed: u64,
    /// Model file from `softctl identify`; without it a model is identified at start-up
    /// from a simulated staircase of `--identify-seconds` on unit `--unit`.
    #[cfg_attr(feature = "clap", arg(long))]
    pub model: Option<PathBuf>,
    /// Length of the start-up staircase when no `--model` is given, s.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 300.0))]
    pub identify_seconds: f64,
    /// Where the obstacle distance L is measured from (`reference`, default; `tip`: as the
    /// paper writes it).
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "reference"))]
    pub obstacle_distance: ObstacleDistanceArg,
    /// The PI gains: the model's, a gains file or given ones.
    #[cfg_attr(feature = "clap", command(flatten))]
    pub gains: GainSpec,
    /// Busy-wait before each deadline, µs.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 500))]
    pub spin_us: u64,
    /// Speed of the helix, lemniscate and staircase, mm/s.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 20.0))]
    pub speed: f64,
    /// Folder for the session's `log.csv` (the columns of `track --obstacle`'s log; the
    /// rows while vented and idle included).
    #[cfg_attr(feature = "clap", arg(long, default_value = "serve-run"))]
    pub out: PathBuf,
}

impl Default for LiveSpec {
    fn default() -> Self {
        Self {
            plant: PlantSpec::default(),
            seed: 0,
            model: None,
            identify_seconds: 300.0,
            obstacle_distance: ObstacleDistanceArg::Reference,
            gains: GainSpec::default(),
            spin_us: 500,
            speed: 20.0,
            out: PathBuf::from("serve-run"),
        }
    }
}

impl LiveSpec {
    /// Refuses options that cannot run before anything is done ([`LiveSession::start`]
    /// checks them too; the model's own options are checked when it is acquired).
    pub fn validate(&self) -> Result<()> {
        if !(self.speed.is_finite() && self.speed > 0.0) {
            bail!(
                "--speed must be a positive number of mm/s, got {}",
                self.speed
            );
        }
        Ok(())
    }
}

/// Where the reference comes from: the virtual marker or a trajectory whose clock starts
/// when it is picked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// The virtual marker the operator drags.
    Marker,
    /// The paper's 0.1 Hz circle.
    Circle,
    /// A helix at the session's speed.
    Helix,
    /// A lemniscate at the session's speed.
    Lemniscate,
    /// A staircase at the session's speed.
    Staircase,
}

impl Source {
    /// Every source, the marker first.
    pub const ALL: [Source; 5] = [
        Source::Marker,
        Source::Circle,
        Source::Helix,
        Source::Lemniscate,
        Source::Staircase,
    ];

    /// Its name: `marker`, `circle`, `helix`, `lemniscate`, `staircase`.
    pub fn name(self) -> &'static str {
        match self {
            Source::Marker => "marker",
            Source::Circle => "circle",
            Source::Helix => "helix",
            Source::Lemniscate => "lemniscate",
            Source::Staircase => "staircase",
        }
    }

    /// The source named `name`, if there is one.
    pub fn from_name(name: &str) -> Option<Source> {
        Source::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// One period of the live loop, as the front end shows it (mm, kPa, s; docs/live.md).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveState {
    /// Time of the measurement, s.
    pub t: f64,
    /// The measured tip (`None` on a dropout).
    pub tip: Option<[f64; 3]>,
    /// The nominal reference (the marker or the trajectory).
    pub reference: [f64; 3],
    /// The reference after obstacle blending.
    pub modified: [f64; 3],
    /// The reference projected onto the workspace: what the controller tracks.
    pub projected: [f64; 3],
    /// The obstacle, if one is placed.
    pub obstacle: Option<[f64; 3]>,
    /// The paper's L: distance of the measured tip to the obstacle.
    #[serde(rename = "L")]
    pub distance: Option<f64>,
    /// The blend weight w.
    pub w: f64,
    /// The commanded pressures, one per chamber.
    pub pressure: Vec<f64>,
    /// The measured pressures, one per chamber.
    pub pressure_measured: Vec<f64>,
    /// |projected reference − tip|.
    pub error: Option<f64>,
    /// Whether control is on (false: vented).
    pub running: bool,
    /// The reference source.
    pub source: Source,
    /// The safety trip that stopped control, until the next start.
    pub trip: Option<String>,
    /// Period jitter of the last window of 50 periods (from the 50th period on).
    pub jitter: Option<Jitter>,
}

/// What the control thread tells the front end. Handed to the sink by reference, one at a
/// time, so the variants' sizes do not matter.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum LiveEvent {
    /// The state after one period.
    State(LiveState),
    /// The loop ended with a failure (its message); the session's end is decided.
    Fault(String),
}

/// What a started session is: for the front end's greeting.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveFacts {
    /// The plant's period, s.
    pub dt: f64,
    /// The largest pressure commanded: the plant's and the model's smaller one, kPa.
    pub p_max: f64,
    /// The model's workspace.
    pub workspace: HalfEllipsoid,
    /// The rest pose: the plant's first tip, or the model's prediction at 0 kPa.
    pub rest: Vector3<f64>,
    /// Where the marker starts: in the middle of the reachable band above the rest pose.
    pub marker: Vector3<f64>,
    /// The obstacle layer's settings.
    pub obstacle: ObstacleConfig,
    /// Where the obstacle distance is measured from.
    pub obstacle_distance: ObstacleDistanceArg,
    /// The plant's description.
    pub plant: String,
    /// Where the model came from (a file, or the start-up identification).
    pub model: String,
    /// The gains the loop runs.
    pub gains: Gains,
    /// Worst ρ(A_aug) of those gains on the model, on the circle from the rest pose.
    pub rho: f64,
}

/// A command could not be handed to the control loop (it is busy or has ended); the
/// command was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("control loop busy or stopped; message dropped")]
pub struct Dropped;

/// The operator's handle on a running session: cloneable, for any thread. Each command acts
/// at the start of the next period.
#[derive(Debug, Clone)]
pub struct LiveControls {
    commands: mpsc::SyncSender<Command>,
    end: EndCell,
}

impl LiveControls {
    fn send(&self, command: Command) -> Result<(), Dropped> {
        self.commands.try_send(command).map_err(|_| Dropped)
    }

    /// Moves the virtual marker (mm, actuator frame); it becomes the reference source.
    pub fn set_marker(&self, p: Vector3<f64>) -> Result<(), Dropped> {
        self.send(Command::Marker(p))
    }

    /// Places or moves the obstacle (mm), or removes it with `None`.
    pub fn set_obstacle(&self, p: Option<Vector3<f64>>) -> Result<(), Dropped> {
        self.send(Command::Obstacle(p))
    }

    /// Picks the reference source; a trajectory starts now. One that cannot be built in
    /// the model's workspace leaves the marker as the source.
    pub fn set_source(&self, source: Source) -> Result<(), Dropped> {
        self.send(Command::Source(source))
    }

    /// Starts control (resets the controller's integral; clears a trip). Nothing while
    /// control is on.
    pub fn start_control(&self) -> Result<(), Dropped> {
        self.send(Command::Start)
    }

    /// Stops control: the chambers are vented (0 kPa) until the next start.
    pub fn stop_control(&self) -> Result<(), Dropped> {
        self.send(Command::Stop)
    }

    /// Why the session ends, once decided ([`LiveSession::stop`], a failure or a panic of
    /// the loop): the front end should then call [`LiveSession::stop`].
    pub fn ended(&self) -> Option<TripReason> {
        control::end_reason(&self.end)
    }
}

/// How a live session ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// Asked to ([`LiveSession::stop`], a stop request, a trip that ended the session):
    /// the log's last row holds the reason and the vent.
    Stopped(TripReason),
    /// The plant or the log failed (the message); a vent was tried.
    Fault(String),
    /// The control thread panicked; the supervisor vented and stopped the plant on drop.
    Panicked,
}

/// The end of a live session.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveEnd {
    /// How it ended.
    pub ending: Ending,
    /// The session's log file.
    pub log: PathBuf,
    /// Whether every row reached the log file and it was flushed without an error
    /// (`false` after a panic, where the writer was not finished).
    pub log_complete: bool,
    /// Whether the plant session ended cleanly (its last vent and `stop` answered).
    pub plant_stopped: bool,
}

/// A live session running on its control thread (module docs).
#[derive(Debug)]
pub struct LiveSession {
    controls: LiveControls,
    facts: LiveFacts,
    log: PathBuf,
    control: Option<JoinHandle<Thread>>,
}

impl LiveSession {
    /// Acquires the model (notes for the operator go to `observer`), checks the gains on it,
    /// creates `spec.out/log.csv`, opens the plant on the control thread and returns once
    /// it is up, vented and idle, with the marker at its start. `sink` hears every period
    /// from then on, on the control thread.
    pub fn start(
        spec: &LiveSpec,
        observer: &dyn Observer,
        sink: impl FnMut(&LiveEvent) + Send + 'static,
    ) -> Result<LiveSession> {
        spec.validate()?;
        let (model, model_note) = model::acquire(spec, observer)?;
        // the gains, checked on the model before the plant is opened (on the circle the
        // live view offers, from the model's rest pose)
        let (gains, _) = crate::gains::resolve(&spec.gains, &model)?;
        let circle = Trajectory::circle(&model.workspace, model.rest, 0.1)?;
        let check = crate::gains::check(
            &model,
            &gains,
            softctl_core::control::feedback::FeedbackMap::Jacobian,
            false,
            &softctl_core::analysis::tuning::task_of(&model, &circle, "circle"),
            spec.gains.allow_unstable,
        )?;
        let (cmd_tx, cmd_rx) = mpsc::sync_channel(256);
        let (ready_tx, ready_rx) = mpsc::sync_channel(1);
        let end: EndCell = Arc::new(Mutex::new(None));
        let marker = SharedPoint::new(None);
        let obstacle = SharedPoint::new(None);
        std::fs::create_dir_all(&spec.out)
            .with_context(|| format!("cannot create {}", spec.out.display()))?;
        let log_path = spec.out.join("log.csv");
        let mut log = LogWriter::new(
            std::io::LineWriter::new(
                std::fs::File::create(&log_path)
                    .with_context(|| format!("cannot write {}", log_path.display()))?,
            ),
            true,
        );
        log.write_line(format!(
            "{}\n",
            obstacle_log_header_for(model.map.channels())
        ))
        .with_context(|| format!("cannot write {}", log_path.display()))?;
        let obstacle_config = ObstacleConfig {
            distance_from: spec.obstacle_distance.into(),
            ..ObstacleConfig::paper()
        };
        let ctx = control::Context {
            gains,
            log,
            model: model.clone(),
            spec: spec.clone(),
            obstacle_config,
            marker: marker.clone(),
            obstacle,
            commands: cmd_rx,
            sink: Box::new(sink),
            end: end.clone(),
            ready: ready_tx,
        };
        let control = std::thread::Builder::new()
            .name("softctl-control".into())
            .spawn(move || control::run(ctx))
            .context("cannot start the control thread")?;
        let info = match ready_rx.recv() {
            Ok(Ok(info)) => info,
            Ok(Err(e)) => {
                let _ = control.join();
                bail!("{e}");
            }
            Err(_) => {
                let _ = control.join();
                bail!("the control thread ended before the plant was up");
            }
        };
        let rest = info
            .initial
            .tip
            .unwrap_or_else(|| model.map.predict(&Vector3::zeros()));
        // the marker starts in the middle of the reachable band above the rest pose
        let marker_start = ReachableBand::new(&model.workspace, rest)
            .map(|b| {
                let (x, y) = b.axis();
                Vector3::new(x, y, 0.5 * (b.floor() + b.ceiling(x, y)))
            })
            .unwrap_or(rest);
        let _ = marker.set(Some(marker_start));
        let facts = LiveFacts {
            dt: info.dt,
            p_max: info.p_max.min(model.p_max),
            workspace: model.workspace,
            rest,
            marker: marker_start,
            obstacle: obstacle_config,
            obstacle_distance: spec.obstacle_distance,
            plant: info.description.clone(),
            model: model_note,
            gains,
            rho: check.rho,
        };
        Ok(LiveSession {
            controls: LiveControls {
                commands: cmd_tx,
                end,
            },
            facts,
            log: log_path,
            control: Some(control),
        })
    }

    /// What the session runs (for the front end's greeting).
    pub fn facts(&self) -> &LiveFacts {
        &self.facts
    }

    /// A handle for the operator's commands.
    pub fn controls(&self) -> LiveControls {
        self.controls.clone()
    }

    /// Why the session ends, once decided ([`LiveControls::ended`]).
    pub fn ended(&self) -> Option<TripReason> {
        self.controls.ended()
    }

    /// The session's log file, `OUT/log.csv`.
    pub fn log_path(&self) -> &std::path::Path {
        &self.log
    }

    /// Ends the session for `reason` (a stop request pending in [`crate::stop`] takes its
    /// place), unless its end was already decided: the loop logs the trip row and vents,
    /// the plant session is stopped, the log finished. Waits for the control thread and
    /// says how the session ended.
    pub fn stop(mut self, reason: TripReason) -> LiveEnd {
        self.finish(reason)
    }

    fn finish(&mut self, reason: TripReason) -> LiveEnd {
        control::end_with(&self.controls.end, crate::stop::pending().unwrap_or(reason));
        let outcome = match self.control.take().map(JoinHandle::join) {
            Some(Ok(outcome)) => outcome,
            Some(Err(_)) | None => Thread {
                ending: Ending::Panicked,
                log_complete: false,
                plant_stopped: false,
            },
        };
        LiveEnd {
            ending: outcome.ending,
            log: self.log.clone(),
            log_complete: outcome.log_complete,
            plant_stopped: outcome.plant_stopped,
        }
    }
}

impl Drop for LiveSession {
    /// A session dropped without [`LiveSession::stop`] is stopped as an interruption: the
    /// loop vents, and the log says so.
    fn drop(&mut self) {
        if self.control.is_some() {
            let _ = self.finish(TripReason::Interrupted);
        }
    }
}
