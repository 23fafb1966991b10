//! `softctl track`: a reference trajectory on any plant with the paper's controller
//! (Section IV-A, Fig. 7-8, Table II), writing `run/log.csv`, `run/summary.json` and figures.

use std::fs::File;
use std::io::{LineWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use serde::Serialize;
use softctl_core::closed_loop::{
    DivergenceGuard, Guard, Guards, LOG_HEADER, LogRow, RunSummary, StopFlag, run_guarded,
};
use softctl_core::controller::FeedforwardSolver;
use softctl_core::controller::{Controller, ControllerConfig, Mode};
use softctl_core::feedback::{FeedbackMap, Gains};
use softctl_core::inversion::{OfflineInverter, RealTimeInverter};
use softctl_core::model::LearnedModel;
use softctl_core::trajectory::{Kind, Trajectory, TrajectoryConfig};

use crate::model_io::read_model;
use crate::plant_spec::{self, PlantArgs};
use crate::plot::{Chart, Series, chart};

/// Controller modes on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// Feedforward only.
    #[value(name = "ff")]
    Ff,
    /// Feedback only.
    #[value(name = "fb")]
    Fb,
    /// Both (the paper's controller).
    #[value(name = "ff+fb")]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MapArg {
    /// Static-map Jacobian at the feedforward pressure (default; docs/feedback.md).
    Jacobian,
    /// The literal M = C S_z B S_u⁻¹.
    Paper,
}

/// `--obstacle-distance`: the position L is measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObstacleDistanceArg {
    /// The measured tip (the paper).
    Tip,
    /// The nominal reference.
    Reference,
}

impl From<ObstacleDistanceArg> for softctl_core::obstacle::DistanceFrom {
    fn from(a: ObstacleDistanceArg) -> Self {
        match a {
            ObstacleDistanceArg::Tip => Self::MeasuredTip,
            ObstacleDistanceArg::Reference => Self::Reference,
        }
    }
}

/// Feedforward solvers on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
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
        map: &softctl_core::static_map::StaticMap,
        reference: &Vector3<f64>,
    ) -> Vector3<f64> {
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
}

/// Arguments of `softctl track`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Model file from `softctl identify`.
    #[arg(long)]
    pub model: PathBuf,
    #[command(flatten)]
    pub plant: PlantArgs,
    /// Noise seed of the simulated plant.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// staircase | helix | lemniscate | circle | path:FILE.csv (columns t,x,y,z in s, mm).
    #[arg(long)]
    pub trajectory: String,
    /// Path speed, mm/s (circle: ignored, 0.1 Hz).
    #[arg(long, default_value_t = 10.0)]
    pub speed: f64,
    /// Controller mode.
    #[arg(long, value_enum, default_value = "ff+fb")]
    pub mode: ModeArg,
    /// Proportional gain (K_P = kp·I; default: least predicted ρ(A_aug), docs/stability.md).
    #[arg(long, default_value_t = softctl_core::feedback::DEFAULT_KP, allow_negative_numbers = true)]
    pub kp: f64,
    /// Integral gain (K_I = ki·I), 1/s (the paper's tracking runs used 5).
    #[arg(long, default_value_t = softctl_core::feedback::DEFAULT_KI, allow_negative_numbers = true)]
    pub ki: f64,
    /// Feedback map.
    #[arg(long, value_enum, default_value = "jacobian")]
    pub feedback_map: MapArg,
    /// Feedforward inversion of eq. (6).
    #[arg(long, value_enum, default_value = "offline")]
    pub inversion: InversionArg,
    /// The paper's plain PI: integrate even while saturated (no anti-windup).
    #[arg(long)]
    pub plain_pi: bool,
    /// Output folder for log.csv, summary.json and figures.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Run without the divergence guard (which vents and stops a run whose error grows
    /// past 60 mm or oscillates; docs/stability.md). Ctrl-C still vents.
    #[arg(long)]
    pub no_guard: bool,
    /// Obstacle path, CSV `t,x,y,z` (s, mm): the reference is blended away from it
    /// (Section IV-B, r_in = 25 mm, r_out = 100 mm) and the log gains the columns
    /// x_obs,y_obs,z_obs,L,w,x_nom,y_nom,z_nom.
    #[arg(long, value_name = "FILE.csv")]
    pub obstacle: Option<PathBuf>,
    /// Where the obstacle distance L is measured from: `reference` (the nominal reference:
    /// no loop through the plant, a continuous blended reference; default) or `tip` (the
    /// measured tip, as the paper writes it: docs/live.md shows why it jumps).
    #[arg(long, value_enum, default_value = "reference")]
    pub obstacle_distance: ObstacleDistanceArg,
    /// Run on the wall clock at 50 Hz (the simulator then runs in real time); the summary
    /// gets the period jitter. Ctrl-C stops cleanly: vent, flush the log.
    #[arg(long)]
    pub realtime: bool,
    /// Real-time loop: busy-wait before each deadline, µs.
    #[arg(long, default_value_t = 500)]
    pub spin_us: u64,
}

/// `summary.json`.
#[derive(Debug, Serialize)]
pub struct Summary {
    /// Euclidean RMSE over the tracked part, mm.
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
    /// K_P (scalar × I).
    pub kp: f64,
    /// K_I (scalar × I).
    pub ki: f64,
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
    /// Whether Ctrl-C ended the run early (`--realtime`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interrupted: Option<bool>,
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
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {path}"))?;
        return Ok(Trajectory::from_path_csv(path, &text)?);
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
    let rest = rest.unwrap_or_else(|| model.map.predict(&Vector3::zeros()));
    let t = if kind == Kind::Circle {
        Trajectory::circle(&model.workspace, rest, 0.1)?
    } else {
        Trajectory::generate(
            kind,
            &model.workspace,
            rest,
            speed,
            &TrajectoryConfig::default(),
        )?
    };
    Ok(t)
}

/// Runs one tracking experiment; returns the summary and the log rows. A run stopped by a
/// safety trip is an error (after its log, summary and figures are written).
pub fn track(args: &Args) -> Result<(Summary, Vec<LogRow>)> {
    let (s, rows) = track_with_trips(args)?;
    if let Some(t) = &s.trip {
        bail!(
            "run stopped at t = {:.2} s by a safety trip, the plant vented: {}; {} holds the log up to it",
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
pub fn track_with_trips(args: &Args) -> Result<(Summary, Vec<LogRow>)> {
    if args.obstacle.is_some() || args.realtime {
        let (s, rows) = crate::guided::track_guided(args)?;
        return Ok((s, rows.into_iter().map(|r| r.row).collect()));
    }
    let (_, model) = read_model(&args.model)?;
    for (name, v) in [("kp", args.kp), ("ki", args.ki)] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("--{name} must be a finite number ≥ 0, got {v}");
        }
    }
    let (mut plant, _) = plant_spec::open(&args.plant, args.seed)?;
    let traj = trajectory(
        &args.trajectory,
        &model,
        plant.info().initial.tip,
        args.speed,
    )?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let log_path = args.out.join("log.csv");
    let mut log = LineWriter::new(
        File::create(&log_path).with_context(|| format!("cannot write {}", log_path.display()))?,
    );
    writeln!(log, "{LOG_HEADER}")
        .with_context(|| format!("cannot write {}", log_path.display()))?;
    let config = ControllerConfig {
        mode: args.mode.into(),
        feedback_map: match args.feedback_map {
            MapArg::Jacobian => FeedbackMap::Jacobian,
            MapArg::Paper => FeedbackMap::Paper,
        },
        gains: Gains::diagonal(args.kp, args.ki),
        anti_windup: !args.plain_pi,
        p_max: plant.p_max().min(model.p_max),
        ..ControllerConfig::default()
    };
    let m_paper = model.residual.feedback_map_paper();
    let solver = match args.inversion {
        InversionArg::Offline => Solver::Offline(OfflineInverter::default()),
        InversionArg::Realtime => Solver::Realtime(RealTimeInverter::default()),
    };
    let mut controller = Controller::new(config, model.map.clone(), m_paper, solver);
    let steps = (traj.duration() / plant.dt()).ceil() as usize;
    let mut rows = Vec::with_capacity(steps);
    let reference = |t: f64| traj.position(t);
    let mut divergence = DivergenceGuard::standard();
    let mut stop = StopFlag(crate::collect::interrupt_flag());
    let mut guards: Vec<&mut dyn Guard> = vec![&mut stop];
    if !args.no_guard {
        guards.push(&mut divergence);
    }
    let mut guards = Guards(guards);
    let summary: RunSummary = run_guarded(
        &mut *plant,
        &mut controller,
        &reference,
        steps,
        traj.tracking_start(),
        Some(&model.workspace),
        &mut |row: &LogRow| -> std::io::Result<()> {
            rows.push(*row);
            log.write_all(row.to_csv_line().as_bytes())
        },
        Some(&mut guards),
    )
    .with_context(|| {
        format!(
            "{} holds what was measured before the stop",
            log_path.display()
        )
    })?;
    let _ = plant.stop();
    log.flush()?;
    let s = Summary {
        rmse_mm: summary.rmse,
        rmse_axis_mm: serde_json::json!({ "x": summary.rmse_axis.x, "y": summary.rmse_axis.y, "z": summary.rmse_axis.z }),
        rmse_true_mm: summary.rmse_true,
        noise_rms_mm: summary.noise_rms,
        max_error_mm: summary.max_error,
        saturation_s: summary.saturation_time,
        samples: summary.samples,
        missing: summary.missing,
        trajectory: args.trajectory.clone(),
        speed_mm_s: traj.speed(),
        mode: format!("{:?}", args.mode)
            .to_lowercase()
            .replace("fffb", "ff+fb"),
        feedback_map: format!("{:?}", args.feedback_map).to_lowercase(),
        kp: args.kp,
        ki: args.ki,
        duration_s: summary.steps as f64 * plant.dt(),
        scored_from_s: traj.tracking_start(),
        trip: summary.trip.map(|t| {
            serde_json::json!({ "t": t.t, "code": t.reason.code(), "reason": t.reason.to_string() })
        }),
        max_reference_step_mm: None,
        obstacle: None,
        jitter: None,
        interrupted: None,
    };
    let path = args.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&s)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    figures(&args.out, &rows, &args.trajectory)?;
    Ok((s, rows))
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

/// `softctl track`.
pub fn run_cli(args: Args) -> Result<()> {
    let (s, _) = track(&args)?;
    if args.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!(
            "{} at {} ({}, {} map, K_P {}, K_I {}): RMSE {:.2} mm (x {:.2}, y {:.2}, z {:.2}), max {:.1} mm, saturated {:.1} s",
            s.trajectory,
            s.speed_mm_s
                .map_or("0.1 Hz".into(), |v| format!("{v} mm/s")),
            s.mode,
            s.feedback_map,
            s.kp,
            s.ki,
            s.rmse_mm,
            s.rmse_axis_mm["x"].as_f64().unwrap_or(f64::NAN),
            s.rmse_axis_mm["y"].as_f64().unwrap_or(f64::NAN),
            s.rmse_axis_mm["z"].as_f64().unwrap_or(f64::NAN),
            s.max_error_mm,
            s.saturation_s
        );
        eprintln!("log, summary and figures in {}", args.out.display());
    }
    Ok(())
}
