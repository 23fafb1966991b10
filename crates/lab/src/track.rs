//! `softctl track`: a reference trajectory on any plant with the paper's controller
//! (Section IV-A, Fig. 7-8, Table II) or, with `--controller mpc`, the model-predictive
//! controller (docs/mpc.md), writing `run/log.csv`, `run/summary.json` and figures.

use std::fs::File;
use std::io::LineWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::Vector3;
use serde::Serialize;
use softctl_core::control::controller::{
    ControlOutput, Controller, ControllerConfig, FeedforwardSolver, Mode, TrackingController,
};
use softctl_core::control::feedback::FeedbackMap;
use softctl_core::control::inversion::{OfflineInverter, RealTimeInverter};
use softctl_core::control::mpc::{Mpc, MpcConfig};
use softctl_core::model::LearnedModel;
use softctl_core::reference::chain::ReferenceChain;
use softctl_core::reference::obstacle::ObstacleConfig;
use softctl_core::reference::trajectory::{Kind, Trajectory, TrajectoryConfig};
use softctl_core::runtime::closed_loop::{
    ClosedLoop, DivergenceGuard, Guard, LogRow, LoopRow, RunError, RunSummary, Trip, TripReason,
};

use crate::gains::{self, Check, GainSource, GainSpec, GainsFile};
use crate::model_io::read_model;
use crate::observe::Observer;
use crate::plant_spec::{self, PlantSpec};
use crate::plot::{Chart, Series, chart};
use crate::realtime;
use crate::runlog::LogWriter;
use softctl_core::Plant;

/// Controller modes on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ModeArg {
    /// Feedforward only.
    #[cfg_attr(feature = "clap", value(name = "ff"))]
    Ff,
    /// Feedback only.
    #[cfg_attr(feature = "clap", value(name = "fb"))]
    Fb,
    /// Both (the paper's controller).
    #[cfg_attr(feature = "clap", value(name = "ff+fb"))]
    FfFb,
}

impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Ff => Mode::Ff,
            ModeArg::Fb => Mode::Fb,
            ModeArg::FfFb => Mode::FfFb,
        }
    }
}

/// Feedback maps on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum MapArg {
    /// Static-map Jacobian at the feedforward pressure (default; docs/feedback.md).
    Jacobian,
    /// The literal M = C S_z B S_u⁻¹.
    Paper,
}

/// `--obstacle-distance`: the position L is measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ObstacleDistanceArg {
    /// The measured tip (the paper).
    Tip,
    /// The nominal reference.
    Reference,
}

impl From<ObstacleDistanceArg> for softctl_core::reference::obstacle::DistanceFrom {
    fn from(a: ObstacleDistanceArg) -> Self {
        match a {
            ObstacleDistanceArg::Tip => Self::MeasuredTip,
            ObstacleDistanceArg::Reference => Self::Reference,
        }
    }
}

/// Controllers on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ControllerArg {
    /// The paper's feedforward + task-space PI (eq. 6, 12-15).
    Pi,
    /// Model-predictive control on the learned model (docs/mpc.md; beyond the paper).
    Mpc,
}

/// The MPC's settings on the command line (used with `--controller mpc`); each one not
/// given is the model's (chosen and verified on the model at identification), or the
/// default of docs/mpc.md for a model file without them.
#[derive(Debug, Clone, Copy, Default)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct MpcSpec {
    /// MPC horizon N, periods (default: the model's, 0.3 s).
    #[cfg_attr(feature = "clap", arg(long))]
    pub horizon: Option<usize>,
    /// MPC weight λ_ΔP of the command changes ‖ΔP/P_max‖², mm².
    #[cfg_attr(feature = "clap", arg(long))]
    pub mpc_lambda_dp: Option<f64>,
    /// MPC weight λ_FF of the departure from the feedforward ‖(P − P_FF)/P_max‖², mm².
    #[cfg_attr(feature = "clap", arg(long))]
    pub mpc_lambda_ff: Option<f64>,
    /// MPC rate limit per chamber, kPa/s.
    #[cfg_attr(feature = "clap", arg(long))]
    pub mpc_rate: Option<f64>,
    /// Gain of the MPC's disturbance observer in (0, 1] (1: the last one-step error).
    #[cfg_attr(feature = "clap", arg(long))]
    pub mpc_observer: Option<f64>,
}

/// A controller that measures every step (the binary may read the clock; the core may
/// not): its wall time, and the CPU time of the thread running it, which leaves out the
/// time the thread waited for a core (on a shared machine the wall time's maximum is that
/// of the scheduler, not of the controller).
#[derive(Debug)]
pub struct Timed<C> {
    /// The controller.
    pub inner: C,
    /// Wall time of each step, ns.
    pub step_ns: Vec<f64>,
    /// Thread CPU time of each step, ns.
    pub step_cpu_ns: Vec<f64>,
}

impl<C> Timed<C> {
    /// `inner` with room for `steps` measurements.
    pub fn new(inner: C, steps: usize) -> Self {
        Self {
            inner,
            step_ns: Vec::with_capacity(steps),
            step_cpu_ns: Vec::with_capacity(steps),
        }
    }
}

impl<C: TrackingController> TrackingController for Timed<C> {
    fn step(
        &mut self,
        reference: &Vector3<f64>,
        preview: &dyn Fn(usize) -> Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> ControlOutput {
        let cpu = cpu_time::ThreadTime::now();
        let start = Instant::now();
        let out = self.inner.step(reference, preview, measurement, dt);
        self.step_ns.push(start.elapsed().as_secs_f64() * 1e9);
        self.step_cpu_ns.push(cpu.elapsed().as_secs_f64() * 1e9);
        out
    }

    /// Resets the controller; the timings of the run are kept.
    fn reset(&mut self) {
        self.inner.reset();
    }

    fn preview_len(&self) -> usize {
        self.inner.preview_len()
    }
}

/// The controller chosen with `--controller`. One per run, so the variants' sizes do not
/// matter.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)]
pub enum AnyController {
    /// The paper's PI.
    Pi(Controller<Solver>),
    /// The MPC.
    Mpc(Mpc<Solver>),
}

impl AnyController {
    /// The MPC's solve counters (MPC only).
    pub fn mpc_stats(&self) -> Option<softctl_core::control::mpc::MpcStats> {
        match self {
            AnyController::Pi(_) => None,
            AnyController::Mpc(m) => Some(m.stats),
        }
    }
}

impl TrackingController for AnyController {
    fn step(
        &mut self,
        reference: &Vector3<f64>,
        preview: &dyn Fn(usize) -> Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> ControlOutput {
        match self {
            AnyController::Pi(c) => {
                TrackingController::step(c, reference, preview, measurement, dt)
            }
            AnyController::Mpc(c) => c.step(reference, preview, measurement, dt),
        }
    }

    fn reset(&mut self) {
        match self {
            AnyController::Pi(c) => TrackingController::reset(c),
            AnyController::Mpc(c) => c.reset(),
        }
    }

    fn preview_len(&self) -> usize {
        match self {
            AnyController::Pi(c) => c.preview_len(),
            AnyController::Mpc(c) => c.preview_len(),
        }
    }
}

/// Median and maximum of step times, ns (0 for none), and the index of the maximum.
pub fn median_max(times: &[f64]) -> (f64, f64, usize) {
    let Some((at, max)) = times.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) else {
        return (0.0, 0.0, 0);
    };
    let mut v = times.to_vec();
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], *max, at)
}

/// Feedforward solvers on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum InversionArg {
    /// Multi-start bounded Levenberg-Marquardt per point (the paper used fmincon for
    /// precomputed trajectories).
    Offline,
    /// Warm-started projected Gauss-Newton (the paper's real-time solver).
    Realtime,
}

/// The feedforward solver chosen with `--inversion`.
#[derive(Debug, Clone)]
pub enum Solver {
    /// Multi-start LM.
    Offline(OfflineInverter),
    /// Warm-started GN.
    Realtime(RealTimeInverter),
}

impl FeedforwardSolver for Solver {
    fn solve(
        &mut self,
        map: &softctl_core::identify::static_map::StaticMap,
        reference: &Vector3<f64>,
    ) -> softctl_core::Pressures {
        match self {
            Solver::Offline(s) => s.solve(map, reference),
            Solver::Realtime(s) => s.solve(map, reference),
        }
    }
    fn reset(&mut self) {
        match self {
            Solver::Offline(s) => FeedforwardSolver::reset(s),
            Solver::Realtime(s) => FeedforwardSolver::reset(s),
        }
    }
    fn warm_start(&mut self, previous: &softctl_core::Pressures) {
        match self {
            Solver::Offline(s) => s.warm_start(previous),
            Solver::Realtime(s) => s.warm_start(previous),
        }
    }
}

/// Arguments of `softctl track`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct TrackSpec {
    /// Model file from `softctl identify`.
    #[cfg_attr(feature = "clap", arg(long))]
    pub model: PathBuf,
    /// The plant and its supervisor (`--plant`, `--unit`, …).
    #[cfg_attr(feature = "clap", command(flatten))]
    pub plant: PlantSpec,
    /// Noise seed of the simulated plant.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub seed: u64,
    /// staircase | helix | lemniscate | circle | path:FILE.csv (columns t,x,y,z in s, mm).
    #[cfg_attr(feature = "clap", arg(long))]
    pub trajectory: String,
    /// Path speed, mm/s (circle: ignored, 0.1 Hz).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 10.0))]
    pub speed: f64,
    /// Controller: the paper's PI (default) or model-predictive control.
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "pi"))]
    pub controller: ControllerArg,
    /// The MPC's weights and horizon (with `--controller mpc`).
    #[cfg_attr(feature = "clap", command(flatten))]
    pub mpc: MpcSpec,
    /// Controller mode (PI only).
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "ff+fb"))]
    pub mode: ModeArg,
    /// The PI gains: the model's, a gains file or given ones.
    #[cfg_attr(feature = "clap", command(flatten))]
    pub gains: GainSpec,
    /// Feedback map.
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "jacobian"))]
    pub feedback_map: MapArg,
    /// Feedforward inversion of eq. (6).
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "offline"))]
    pub inversion: InversionArg,
    /// The paper's plain PI: integrate even while saturated (no anti-windup).
    #[cfg_attr(feature = "clap", arg(long))]
    pub plain_pi: bool,
    /// Stop after this many seconds even if the trajectory goes on (a real rig runs in
    /// real time).
    #[cfg_attr(feature = "clap", arg(long, value_name = "SECONDS"))]
    pub duration: Option<f64>,
    /// Output folder for log.csv, summary.json and figures.
    #[cfg_attr(feature = "clap", arg(long))]
    pub out: PathBuf,
    /// Print the summary as one JSON object on stdout.
    #[cfg_attr(feature = "clap", arg(long))]
    pub json: bool,
    /// Run without the divergence guard (which vents and stops a run whose error grows
    /// past 60 mm or oscillates; docs/stability.md). Ctrl-C still vents.
    #[cfg_attr(feature = "clap", arg(long))]
    pub no_guard: bool,
    /// Obstacle path, CSV `t,x,y,z` (s, mm): the reference is blended away from it
    /// (Section IV-B, r_in = 25 mm, r_out = 100 mm) and the log gains the columns
    /// x_obs,y_obs,z_obs,L,w,x_nom,y_nom,z_nom.
    #[cfg_attr(feature = "clap", arg(long, value_name = "FILE.csv"))]
    pub obstacle: Option<PathBuf>,
    /// Where the obstacle distance L is measured from: `reference` (the nominal reference:
    /// no loop through the plant, a continuous blended reference; default) or `tip` (the
    /// measured tip, as the paper writes it: docs/live.md shows why it jumps).
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "reference"))]
    pub obstacle_distance: ObstacleDistanceArg,
    /// Run on the wall clock at 50 Hz (the simulator then runs in real time); the summary
    /// gets the period jitter. Ctrl-C stops cleanly: vent, flush the log.
    #[cfg_attr(feature = "clap", arg(long))]
    pub realtime: bool,
    /// Real-time loop: busy-wait before each deadline, µs.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 500))]
    pub spin_us: u64,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`TrackSpec { field: …, ..Default::default() }`).
impl Default for TrackSpec {
    fn default() -> Self {
        Self {
            model: PathBuf::new(),
            plant: PlantSpec::default(),
            seed: 0,
            trajectory: String::new(),
            speed: 10.0,
            controller: ControllerArg::Pi,
            mpc: MpcSpec::default(),
            mode: ModeArg::FfFb,
            gains: GainSpec::default(),
            feedback_map: MapArg::Jacobian,
            inversion: InversionArg::Offline,
            plain_pi: false,
            duration: None,
            out: PathBuf::new(),
            json: false,
            no_guard: false,
            obstacle: None,
            obstacle_distance: ObstacleDistanceArg::Reference,
            realtime: false,
            spin_us: 500,
        }
    }
}

/// `summary.json`.
#[derive(Debug, Serialize)]
pub struct Summary {
    /// Whether the run went to its end: no trip, no failure (plant, log, a panic).
    pub complete: bool,
    /// Euclidean RMSE over the tracked part, mm (`null` when no sample was scored).
    pub rmse_mm: f64,
    /// Per-axis RMSE, mm.
    pub rmse_axis_mm: serde_json::Value,
    /// Euclidean RMSE against the noise-free tip (simulated plants only): the tracking
    /// error without the motion capture's noise, mm.
    pub rmse_true_mm: Option<f64>,
    /// RMS of the measurement noise, ‖measured − noise-free tip‖ (simulated plants only),
    /// mm: the floor under `rmse_mm`.
    pub noise_rms_mm: Option<f64>,
    /// Largest error, mm.
    pub max_error_mm: f64,
    /// Time with a saturated command, s.
    pub saturation_s: f64,
    /// Scored samples.
    pub samples: usize,
    /// Scored samples without a tip measurement.
    pub missing: usize,
    /// Trajectory.
    pub trajectory: String,
    /// Path speed, mm/s.
    pub speed_mm_s: Option<f64>,
    /// Mode.
    pub mode: String,
    /// Feedback map.
    pub feedback_map: String,
    /// Mean diagonal of K_P (the scalar of K_P = kp·I).
    pub kp: f64,
    /// Mean diagonal of K_I (the scalar of K_I = ki·I), 1/s.
    pub ki: f64,
    /// The PI gains run, rows (PI only).
    pub gains: Option<GainsFile>,
    /// Where they came from: `model`, `selected_now`, `command_line`, `{"file": …}`.
    pub gain_source: Option<GainSource>,
    /// The model's prediction for them along this path (PI with feedback only): worst
    /// ρ(A_aug), gain margin, where.
    pub stability: Option<Check>,
    /// Seconds run.
    pub duration_s: f64,
    /// Time from which errors are scored, s.
    pub scored_from_s: f64,
    /// Set when a safety trip stopped the run: `{t, code, reason}`.
    pub trip: Option<serde_json::Value>,
    /// Largest change of the controller's reference between two samples, mm (guided runs:
    /// `--obstacle` or `--realtime`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_reference_step_mm: Option<f64>,
    /// The obstacle layer's numbers (`--obstacle`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obstacle: Option<crate::guided::ObstacleStats>,
    /// Period jitter of the real-time loop (`--realtime`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jitter: Option<crate::realtime::Jitter>,
    /// Whether a signal (Ctrl-C, SIGTERM, SIGHUP) ended the run early (`--realtime`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interrupted: Option<bool>,
    /// `pi` or `mpc`.
    pub controller: String,
    /// MPC horizon, periods (MPC only).
    pub horizon: Option<usize>,
    /// ρ of the MPC's unconstrained law closed around the learned model, the worst of four
    /// references of the path (MPC only).
    pub mpc_rho: Option<f64>,
    /// Median wall time of one controller step, ns.
    pub step_ns_median: f64,
    /// Longest controller step, ns.
    pub step_ns_max: f64,
    /// When the longest step ran (loop time, s).
    pub step_ns_max_at_s: f64,
    /// Median thread CPU time of one controller step, ns (without waits for a core).
    pub step_cpu_ns_median: f64,
    /// Longest thread CPU time of a controller step, ns.
    pub step_cpu_ns_max: f64,
    /// MPC periods that sent the clamped feedforward because the QP did not solve (MPC only).
    pub qp_fallbacks: Option<usize>,
    /// The most interior-point iterations of any MPC period (MPC only).
    pub qp_iterations_max: Option<u32>,
}

/// The trajectory named on the command line, sized for `model`'s workspace, starting at
/// `rest` (the plant's measured rest pose: the static map is least accurate at the cube's
/// zero corner, where it can be several mm off).
pub fn trajectory(
    spec: &str,
    model: &LearnedModel,
    rest: Option<Vector3<f64>>,
    speed: f64,
) -> Result<Trajectory> {
    if let Some(path) = spec.strip_prefix("path:") {
        let text = crate::limits::read_text(Path::new(path), crate::limits::MAX_TEXT_BYTES)?;
        let t = Trajectory::from_path_csv(path, &text)?;
        crate::limits::run_length(&format!("the path {path}"), t.duration(), model.dt)?;
        return Ok(t);
    }
    let kind = match spec {
        "staircase" => Kind::Staircase,
        "helix" => Kind::Helix,
        "lemniscate" => Kind::Lemniscate,
        "circle" => Kind::Circle,
        other => bail!(
            "unknown trajectory `{other}`: use staircase, helix, lemniscate, circle or path:FILE.csv"
        ),
    };
    let rest = rest.unwrap_or(model.rest);
    let outputs = softctl_core::chambers::Outputs::new(model.map.outputs())
        .unwrap_or(softctl_core::chambers::Outputs::SPATIAL);
    let t = if kind == Kind::Circle {
        Trajectory::circle_for(outputs, &model.workspace, rest, 0.1)?
    } else {
        Trajectory::generate_for(
            outputs,
            kind,
            &model.workspace,
            rest,
            speed,
            &TrajectoryConfig::default(),
        )?
    };
    // a slow speed makes a long run: refused before anything is allocated for it
    crate::limits::run_length(
        &format!("the {spec} at {speed} mm/s"),
        t.duration(),
        model.dt,
    )?;
    Ok(t)
}

/// The MPC settings of `args` over the model's (or, for a model without them, the
/// defaults at the model's 0.3 s horizon), with the pressure limit `p_max` (kPa).
pub fn mpc_config(args: &MpcSpec, model: &LearnedModel, p_max: f64) -> Result<MpcConfig> {
    let d = match &model.mpc {
        Some(m) => MpcConfig {
            horizon: m.horizon,
            lambda_dp: m.lambda_dp,
            lambda_ff: m.lambda_ff,
            rate_limit: m.rate_limit,
            observer_gain: m.observer_gain,
            ..MpcConfig::default()
        },
        None => MpcConfig {
            horizon: softctl_core::analysis::tuning::mpc_horizon(model.dt),
            ..MpcConfig::default()
        },
    };
    let c = MpcConfig {
        horizon: args.horizon.unwrap_or(d.horizon),
        lambda_dp: args.mpc_lambda_dp.unwrap_or(d.lambda_dp),
        lambda_ff: args.mpc_lambda_ff.unwrap_or(d.lambda_ff),
        rate_limit: args.mpc_rate.unwrap_or(d.rate_limit),
        observer_gain: args.mpc_observer.unwrap_or(d.observer_gain),
        p_max,
        ..d
    };
    c.validate()?;
    Ok(c)
}

/// Runs one tracking experiment; returns the summary and the log rows. A run stopped by a
/// safety trip is an error (after its log, summary and figures are written). Remarks (gains
/// chosen now for a model file without them) go to `observer`.
pub fn track(args: &TrackSpec, observer: &dyn Observer) -> Result<(Summary, Vec<LoopRow>)> {
    track_on(args, observer, &mut open_spec)
}

/// How a tracking run gets its plant: from the run's [`PlantSpec`] and noise seed, a plant
/// already behind the safety supervisor ([`plant_spec::open`], or [`plant_spec::supervise`]
/// around a plant of the caller's own).
pub type PlantOpener<'a> = dyn FnMut(&PlantSpec, u64) -> Result<Box<dyn Plant>> + 'a;

/// The plant of `--plant`, supervised ([`plant_spec::open`]).
fn open_spec(spec: &PlantSpec, seed: u64) -> Result<Box<dyn Plant>> {
    plant_spec::open(spec, seed).map(|(plant, _)| plant)
}

/// [`track`] on the plant `open` returns (called once, when the checks on the model have
/// passed): for an embedding program whose plant is no `--plant` (a plant written in
/// Python). The plant must come supervised ([`plant_spec::supervise`]).
pub fn track_on(
    args: &TrackSpec,
    observer: &dyn Observer,
    open: &mut PlantOpener<'_>,
) -> Result<(Summary, Vec<LoopRow>)> {
    let (s, rows) = track_with_trips_on(args, observer, open)?;
    if let Some(t) = &s.trip {
        let code = t["code"].as_str().unwrap_or("?");
        let by = if ["interrupted", "terminated", "hangup"].contains(&code) {
            "stopped"
        } else {
            "stopped by a safety trip"
        };
        bail!(
            "run {by} at t = {:.2} s, the plant vented: {}; {} holds the log up to it",
            t["t"].as_f64().unwrap_or(f64::NAN),
            t["reason"].as_str().unwrap_or("?"),
            args.out.join("log.csv").display()
        );
    }
    Ok((s, rows))
}

/// [`track`], but a run stopped by a safety trip is returned with `Summary::trip` set (its
/// RMSE covers the run up to the trip), so a batch of runs (`reproduce`) can report it
/// and go on.
///
/// Every variant — PI or MPC, with or without an obstacle, as fast as the plant answers
/// or on the wall clock — runs through the one closed loop of the library
/// ([`ClosedLoop`]) with the same guards and writes the same log.
pub fn track_with_trips(
    args: &TrackSpec,
    observer: &dyn Observer,
) -> Result<(Summary, Vec<LoopRow>)> {
    track_with_trips_on(args, observer, &mut open_spec)
}

/// [`track_with_trips`] on the plant `open` returns (see [`track_on`]).
pub fn track_with_trips_on(
    args: &TrackSpec,
    observer: &dyn Observer,
    open: &mut PlantOpener<'_>,
) -> Result<(Summary, Vec<LoopRow>)> {
    let model = read_model(&args.model)?;
    if let Some(d) = args.duration.filter(|d| !(d.is_finite() && *d > 0.0)) {
        bail!("--duration must be a positive number of seconds, got {d}");
    }
    if args.controller == ControllerArg::Mpc && args.mode != ModeArg::FfFb {
        bail!(
            "--mode selects the parts of the PI; the MPC always uses its feedforward and its model"
        );
    }
    let (mut gains, mut gain_source) = gains::resolve(&args.gains, &model)?;
    if gain_source == GainSource::SelectedNow {
        observer.note(&format!(
            "{}: a version-1 model file without default gains; chose K_P {:.3}, K_I {:.3} from the model now (re-run `softctl identify` to store them)",
            args.model.display(),
            gains.k_p.diagonal().mean(),
            gains.k_i.diagonal().mean()
        ));
    }
    let obstacle = args
        .obstacle
        .as_deref()
        .map(crate::guided::read_obstacle)
        .transpose()?;
    let map_choice = match args.feedback_map {
        MapArg::Jacobian => FeedbackMap::Jacobian,
        MapArg::Paper => FeedbackMap::Paper,
    };
    // the run's length and what it scores, before the plant is opened: a run that would
    // end before scoring starts would report an RMSE of nothing
    let planned = trajectory(&args.trajectory, &model, Some(model.rest), args.speed)?;
    let mut planned_length = planned.duration();
    if let Some(o) = &obstacle {
        planned_length = planned_length.max(o.duration());
    }
    crate::limits::run_length("the run", planned_length, model.dt)?;
    if let Some(d) = args.duration {
        let scored_from = planned.tracking_start();
        if d <= scored_from {
            bail!(
                "--duration {d} s ends before the tracking error is scored (from {scored_from:.2} s, after the approach from the rest pose): the run would score nothing; give more than {scored_from:.2} s"
            );
        }
    }
    // the stability check on the model, along the path from the model's rest pose, before
    // the plant is even opened: refused gains send nothing
    let stability = if args.controller == ControllerArg::Pi && args.mode != ModeArg::Ff {
        let task = softctl_core::analysis::tuning::task_of(&model, &planned, &args.trajectory);
        // the model's own gains are refined on the model for this very reference (the same
        // margins; only what they are best at changes)
        let own = matches!(gain_source, GainSource::Model | GainSource::SelectedNow);
        if own
            && !args.gains.no_refine
            && args.mode == ModeArg::FfFb
            && args.feedback_map == MapArg::Jacobian
        {
            gains = refined(&args.model, &model, &task, &gains)?;
            gain_source = GainSource::RefinedForTask;
        }
        Some(gains::check(
            &model,
            &gains,
            map_choice,
            args.mode == ModeArg::Fb,
            &task,
            args.gains.allow_unstable,
        )?)
    } else {
        None
    };
    // the MPC: its unconstrained law closed around the learned model, at four references
    // of this path, before the plant is opened
    let mpc_check = if args.controller == ControllerArg::Mpc {
        let task = softctl_core::analysis::tuning::task_of(&model, &planned, &args.trajectory);
        let refs: Vec<Vector3<f64>> = softctl_core::analysis::tuning::operating_pressures(
            &model,
            std::slice::from_ref(&task),
        )
        .into_iter()
        .step_by(3)
        .map(|(r, _)| r)
        .collect();
        let config = mpc_config(&args.mpc, &model, model.p_max)?;
        let (rho, slow) =
            softctl_core::analysis::tuning::mpc_rho(&model, &config, &refs, gains::BAND, 1.0)?;
        let margin = softctl_core::analysis::tuning::DEFAULT_GAIN_MARGIN;
        let (rho_m, _) =
            softctl_core::analysis::tuning::mpc_rho(&model, &config, &refs, gains::BAND, margin)?;
        let regime = softctl_core::analysis::stability::Regime::classify(rho, slow, gains::BAND);
        if (regime != softctl_core::analysis::stability::Regime::Stable || rho_m >= 1.0)
            && !args.gains.allow_unstable
        {
            bail!(
                "refused: the model predicts this MPC {} (ρ of its unconstrained law = {rho:.3}, {rho_m:.3} with the plant's gain ×{margin}; horizon {}, λ_ΔP {}, observer {}); nothing was sent to the plant. Give --allow-unstable to run it anyway",
                match regime {
                    softctl_core::analysis::stability::Regime::Unstable => "unstable",
                    softctl_core::analysis::stability::Regime::Marginal => "marginal",
                    softctl_core::analysis::stability::Regime::Stable =>
                        "stable without its gain margin",
                },
                config.horizon,
                config.lambda_dp,
                config.observer_gain
            );
        }
        Some(rho)
    } else {
        None
    };
    let m = model.map.outputs();
    if let Some(o) = args.plant.outputs
        && o != m
    {
        bail!(
            "{} is a model of {m} tip coordinates, but --outputs {o} views the plant with {o}",
            args.model.display()
        );
    }
    // a model of a planar tip runs on the plant's planar view
    let mut plant = open(&args.plant.with_default_outputs(m), args.seed)?;
    plant_spec::same_channels(&*plant, &model, &args.model)?;
    plant_spec::same_period(&*plant, &model, &args.model)?;
    let traj = trajectory(
        &args.trajectory,
        &model,
        plant.info().initial.tip.or(Some(model.rest)),
        args.speed,
    )?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let log_path = args.out.join("log.csv");
    let mut log = LogWriter::new(
        LineWriter::new(
            File::create(&log_path)
                .with_context(|| format!("cannot write {}", log_path.display()))?,
        ),
        args.realtime,
    );
    let with_obstacle = obstacle.is_some();
    let channels = plant.info().channels();
    let header = if with_obstacle {
        softctl_core::runtime::closed_loop::obstacle_log_header_for(channels)
    } else {
        softctl_core::runtime::closed_loop::log_header(channels)
    };
    log.write_line(format!("{header}\n"))
        .with_context(|| format!("cannot write {}", log_path.display()))?;
    let config = ControllerConfig {
        mode: args.mode.into(),
        feedback_map: map_choice,
        gains: Some(gains),
        anti_windup: !args.plain_pi,
        p_max: Some(plant.p_max().min(model.p_max)),
        ..ControllerConfig::default()
    };
    let m_paper = model.residual.feedback_map_paper();
    let solver = match args.inversion {
        InversionArg::Offline => Solver::Offline(OfflineInverter::default()),
        InversionArg::Realtime => Solver::Realtime(RealTimeInverter::default()),
    };
    let dt = plant.dt();
    let mut duration = traj.duration();
    if let Some(o) = &obstacle {
        duration = duration.max(o.duration());
    }
    let mut steps = (duration / dt).ceil() as usize;
    if let Some(d) = args.duration {
        steps = steps.min((d / dt).round() as usize);
    }
    let controller = Timed::new(
        match args.controller {
            ControllerArg::Pi => {
                AnyController::Pi(Controller::new(config, model.map.clone(), m_paper, solver)?)
            }
            ControllerArg::Mpc => AnyController::Mpc(
                Mpc::new(
                    mpc_config(&args.mpc, &model, plant.p_max().min(model.p_max))?,
                    model.map.clone(),
                    &model.residual,
                    solver,
                )
                .context("cannot build the MPC")?,
            ),
        },
        steps,
    );
    let obstacle_config = ObstacleConfig {
        distance_from: args.obstacle_distance.into(),
        ..ObstacleConfig::paper()
    };
    let mut chain = ReferenceChain::new(Box::new(traj.clone()));
    if let Some(o) = obstacle.clone() {
        chain = chain.with_obstacle(Box::new(o), obstacle_config)?;
    }
    let chain = chain.with_workspace(model.workspace);
    let mut guards: Vec<Box<dyn Guard>> = vec![Box::new(crate::stop::StopGuard)];
    if !args.no_guard {
        guards.push(Box::new(DivergenceGuard::for_workspace(
            &model.workspace,
            dt,
        )));
    }
    let mut lp = ClosedLoop::new(&*plant, controller, chain, traj.tracking_start())
        .with_guard(Box::new(OwnedGuards(guards)));
    let mut rows: Vec<LoopRow> = Vec::with_capacity(steps.min(1 << 22));
    // a test hook: a panic in the middle of a run (crates/cli/tests/every_exit_vents.rs)
    let panic_after: Option<usize> = std::env::var("SOFTCTL_TEST_PANIC_AFTER_ROWS")
        .ok()
        .and_then(|v| v.parse().ok());
    let mut sink = |row: &LoopRow| -> std::io::Result<()> {
        if panic_after == Some(rows.len()) {
            panic!("SOFTCTL_TEST_PANIC_AFTER_ROWS: a panic in the middle of the run");
        }
        rows.push(*row);
        log.write_line(row.to_csv_line(with_obstacle))
    };
    let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        if args.realtime {
            let o = realtime::run_realtime(
                &mut lp,
                &mut *plant,
                Some(steps),
                Duration::from_micros(args.spin_us),
                &mut sink,
            );
            (Some(o.jitter), o.result)
        } else {
            (None, lp.run(&mut *plant, steps, &mut sink).map(|_| ()))
        }
    }));
    let mut trip = None;
    let (jitter, result) = match ran {
        Ok(done) => done,
        Err(_) => {
            // the loop's state is unknown after a panic: vent at once, then the row that
            // says why the run ended, after the last one logged
            let _ = plant.step(softctl_core::PressureCommand::zero(plant.info().channels()));
            let t = rows.last().map_or(plant.info().initial.t, |r| r.row.t + dt);
            let zero = softctl_core::Pressures::zeros(plant.info().channels());
            if let Some(last) = rows.last().copied() {
                let mut row = last;
                row.row = LogRow {
                    t,
                    tip: None,
                    p_ff: zero,
                    p_fb: zero,
                    command: zero,
                    saturated: false,
                    truth: None,
                    event: Some(TripReason::Panic),
                    ..last.row
                };
                let _ = log.write_line(row.to_csv_line(with_obstacle));
                rows.push(row);
            }
            trip = Some(Trip {
                t,
                reason: TripReason::Panic,
            });
            (None, Ok(()))
        }
    };
    let _ = plant.stop();
    let finished = log.finish();
    let mut summary: RunSummary = lp.summary();
    if let Err(RunError::Log(_)) = &result {
        trip = Some(Trip {
            t: rows.last().map_or(0.0, |r| r.row.t),
            reason: TripReason::OutputFailure,
        });
    }
    if trip.is_some() {
        summary.trip = trip;
    }
    let failure = match result {
        Ok(()) => None,
        Err(RunError::Log(e)) => {
            Some(anyhow!(e).context(format!("cannot write {}", log_path.display())))
        }
        Err(RunError::Plant { t, source }) => Some(anyhow!(source).context(format!(
            "plant failed at t = {t:.2} s, a vent was tried; {} holds what was measured before the stop",
            log_path.display()
        ))),
    };
    let failure = failure.or_else(|| {
        finished
            .err()
            .map(|e| anyhow!(e).context(format!("cannot write {}", log_path.display())))
    });
    let failure = failure.or_else(|| {
        (trip.is_some_and(|t| t.reason == TripReason::Panic)).then(|| {
            anyhow!(
                "softctl failed (a panic) at t = {:.2} s, the plant vented; {} holds the log up to it",
                trip.map_or(0.0, |t| t.t),
                log_path.display()
            )
        })
    });
    let (step_ns_median, step_ns_max, max_at) = median_max(&lp.controller.step_ns);
    let (step_cpu_ns_median, step_cpu_ns_max, _) = median_max(&lp.controller.step_cpu_ns);
    let stats = lp.controller.inner.mpc_stats();
    let interrupted = summary.trip.is_some_and(|t| t.reason.is_stop_request());
    // an RMSE of no sample is no number (null in the JSON), not 0
    let scored = |v: f64| if summary.samples > 0 { v } else { f64::NAN };
    let s = Summary {
        complete: summary.trip.is_none() && failure.is_none(),
        rmse_mm: scored(summary.rmse),
        rmse_axis_mm: serde_json::json!({ "x": scored(summary.rmse_axis.x), "y": scored(summary.rmse_axis.y), "z": scored(summary.rmse_axis.z) }),
        rmse_true_mm: summary.rmse_true,
        noise_rms_mm: summary.noise_rms,
        max_error_mm: scored(summary.max_error),
        saturation_s: summary.saturation_time,
        samples: summary.samples,
        missing: summary.missing,
        trajectory: args.trajectory.clone(),
        speed_mm_s: traj.speed(),
        mode: format!("{:?}", args.mode)
            .to_lowercase()
            .replace("fffb", "ff+fb"),
        feedback_map: format!("{:?}", args.feedback_map).to_lowercase(),
        kp: gains.k_p.diagonal().mean(),
        ki: gains.k_i.diagonal().mean(),
        gains: (args.controller == ControllerArg::Pi).then(|| GainsFile::from(&gains)),
        gain_source: (args.controller == ControllerArg::Pi).then_some(gain_source),
        stability,
        duration_s: summary.steps as f64 * dt,
        scored_from_s: traj.tracking_start(),
        trip: summary.trip.map(|t| {
            serde_json::json!({ "t": t.t, "code": t.reason.code(), "reason": t.reason.to_string() })
        }),
        max_reference_step_mm: Some(crate::guided::max_reference_step(&rows)),
        obstacle: crate::guided::obstacle_stats(&rows, &obstacle_config, dt),
        jitter,
        interrupted: args.realtime.then_some(interrupted),
        controller: format!("{:?}", args.controller).to_lowercase(),
        horizon: match &lp.controller.inner {
            AnyController::Mpc(m) => Some(m.config.horizon),
            AnyController::Pi(_) => None,
        },
        mpc_rho: mpc_check,
        step_ns_median,
        step_ns_max,
        step_ns_max_at_s: max_at as f64 * dt,
        step_cpu_ns_median,
        step_cpu_ns_max,
        qp_fallbacks: stats.map(|s| s.fallbacks),
        qp_iterations_max: stats.map(|s| s.max_iterations),
    };
    let path = args.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&s)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    if let Some(e) = failure {
        return Err(e);
    }
    if s.trip.is_none() && summary.samples == 0 {
        bail!(
            "no sample was scored (the run ended at {:.2} s, scoring starts at {:.2} s): no RMSE to report; {} holds the log",
            s.duration_s,
            s.scored_from_s,
            log_path.display()
        );
    }
    let plain: Vec<LogRow> = rows.iter().map(|r| r.row).collect();
    figures(&args.out, &plain, &args.trajectory)?;
    if with_obstacle {
        crate::guided::figure_obstacle(&args.out, &rows, &obstacle_config)?;
    }
    Ok((s, rows))
}

/// The model's gains refined for `task` ([`softctl_core::analysis::tuning::refine_for_task`]), once
/// per model file, trajectory and period in a process: the trials of a table (other noise
/// seeds, the same reference) share the result instead of searching again.
fn refined(
    path: &Path,
    model: &LearnedModel,
    task: &softctl_core::analysis::tuning::TuneTask,
    start: &softctl_core::control::feedback::Gains,
) -> Result<softctl_core::control::feedback::Gains> {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    type Key = (PathBuf, String, u64, u64);
    static CACHE: OnceLock<Mutex<HashMap<Key, softctl_core::control::feedback::Gains>>> =
        OnceLock::new();
    // the file's modification time keeps a model rewritten in place from reusing old gains
    let stamp = std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos() as u64);
    // the references themselves, by their sum (bit-exact: the same trajectory regenerated)
    let sum: nalgebra::Vector3<f64> = task.references.iter().sum();
    let key: Key = (
        path.to_path_buf(),
        format!(
            "{}:{}:{:?}",
            task.name,
            task.references.len(),
            sum.as_slice()
        ),
        stamp,
        task.score_from as u64,
    );
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(g) = cache.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
        return Ok(*g);
    }
    let (g, _) = softctl_core::analysis::tuning::refine_for_task(
        model,
        task,
        start,
        &softctl_core::analysis::tuning::default_settings(),
    )?;
    cache
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(key, g);
    Ok(g)
}

/// Several owned guards; the first that trips decides.
pub struct OwnedGuards(pub Vec<Box<dyn Guard>>);

impl std::fmt::Debug for OwnedGuards {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "OwnedGuards({} guards)", self.0.len())
    }
}

impl Guard for OwnedGuards {
    fn check(&mut self, row: &LogRow) -> Option<softctl_core::runtime::closed_loop::TripReason> {
        self.0.iter_mut().find_map(|g| g.check(row))
    }
}

/// Fig. 7 (path, desired vs measured, two projections) and Fig. 8 (x, y, z histories).
pub fn figures(dir: &Path, rows: &[LogRow], name: &str) -> Result<()> {
    type Points = Vec<(f64, f64)>;
    let pick = |a: usize, b: usize| -> (Points, Points) {
        (
            rows.iter()
                .map(|r| (r.reference[a], r.reference[b]))
                .collect(),
            rows.iter()
                .filter_map(|r| r.tip.map(|p| (p[a], p[b])))
                .collect(),
        )
    };
    for (file, a, b, xl, yl) in [
        ("path_xy.svg", 0, 1, "x [mm]", "y [mm]"),
        ("path_xz.svg", 0, 2, "x [mm]", "z [mm]"),
    ] {
        let (d, m) = pick(a, b);
        chart(
            &dir.join(file),
            &Chart {
                title: &format!("{name}: desired vs measured (cf. Fig. 7)"),
                x_label: xl,
                y_label: yl,
            },
            &[Series::line("desired", d), Series::line("measured", m)],
        )?;
    }
    let mut series = Vec::new();
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        series.push(Series::line(
            format!("{axis} desired"),
            rows.iter().map(|r| (r.t, r.reference[i])).collect(),
        ));
        series.push(Series::line(
            format!("{axis} measured"),
            rows.iter()
                .filter_map(|r| r.tip.map(|p| (r.t, p[i])))
                .collect(),
        ));
    }
    chart(
        &dir.join("history.svg"),
        &Chart {
            title: &format!("{name}: x, y, z histories (cf. Fig. 8)"),
            x_label: "t [s]",
            y_label: "position [mm]",
        },
        &series,
    )?;
    Ok(())
}
