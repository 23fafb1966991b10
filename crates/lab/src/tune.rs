//! `softctl tune`: stability-constrained gain tuning on the learned model, then verified on
//! the plant (beyond the paper; core/src/analysis/tuning.rs has the method).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use serde::Serialize;
use softctl_core::Plant;
use softctl_core::analysis::stability::LoopPoint;
use softctl_core::analysis::tuning::{self, Structure, TuneSettings, TuneTask};
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::{OfflineInverter, Precomputed};
use softctl_core::model::LearnedModel;
use softctl_core::runtime::closed_loop::{DivergenceGuard, LogRow, run_guarded};

use crate::model_io::read_model;
use crate::plant_spec::{self, PlantSpec};
use crate::stability::GainsFile;

/// Gain structures on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum StructureArg {
    /// K_P = k_p I, K_I = k_i I.
    Diagonal,
    /// All 18 entries.
    Full,
}

/// Arguments of `softctl tune`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct TuneSpec {
    /// Model file from `softctl identify`.
    #[cfg_attr(feature = "clap", arg(long))]
    pub model: PathBuf,
    /// Trajectories to tune on, `name:speed` (mm/s), comma separated.
    #[cfg_attr(
        feature = "clap",
        arg(long, default_value = "helix:100,lemniscate:100")
    )]
    pub trajectories: String,
    /// Diagonal or full gains.
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "diagonal"))]
    pub structure: StructureArg,
    /// ρ(A_aug) must stay at or below this.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0.98))]
    pub margin: f64,
    /// The gains scaled by this factor must still give ρ(A_aug) < 1 (robustness to model
    /// error; 1 turns it off).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 1.3))]
    pub gain_margin: f64,
    /// Run the tuned gains and the paper's (K_P 2, K_I 5) on the plant, three noise seeds
    /// each, and compare.
    #[cfg_attr(feature = "clap", arg(long))]
    pub verify: bool,
    /// The plant and its supervisor (`--plant`, `--unit`, …).
    #[cfg_attr(feature = "clap", command(flatten))]
    pub plant: PlantSpec,
    /// Write the tuned gains as a gains file (`softctl stability --gains`).
    #[cfg_attr(feature = "clap", arg(long))]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[cfg_attr(feature = "clap", arg(long))]
    pub json: bool,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`TuneSpec { field: …, ..Default::default() }`).
impl Default for TuneSpec {
    fn default() -> Self {
        Self {
            model: PathBuf::new(),
            trajectories: "helix:100,lemniscate:100".into(),
            structure: StructureArg::Diagonal,
            margin: 0.98,
            gain_margin: 1.3,
            verify: false,
            plant: PlantSpec::default(),
            out: None,
            json: false,
        }
    }
}

/// The tasks named on the command line, sized for `model`, starting from `rest` (the
/// model's rest pose, measured when its data were recorded).
pub fn tasks(model: &LearnedModel, spec: &str, rest: Vector3<f64>) -> Result<Vec<TuneTask>> {
    spec.split(',')
        .map(|item| {
            let (name, speed) = item
                .split_once(':')
                .with_context(|| format!("--trajectories `{item}`: expected name:speed"))?;
            let speed: f64 = speed
                .trim()
                .parse()
                .with_context(|| format!("--trajectories `{item}`: speed is not a number"))?;
            let traj = crate::track::trajectory(name.trim(), model, Some(rest), speed)?;
            Ok(softctl_core::analysis::tuning::task_of(
                model,
                &traj,
                &format!("{}_{speed}", name.trim()),
            ))
        })
        .collect()
}

/// Twelve operating points spread over the tasks' references, at their feedforward.
pub fn points<'a>(model: &'a LearnedModel, tasks: &[TuneTask]) -> Vec<LoopPoint<'a>> {
    softctl_core::analysis::tuning::operating_points(model, tasks)
}

/// One gain set on the plant: mean RMSE over noise seeds 1-3 and whether any run tripped.
pub fn verify(
    model: &LearnedModel,
    plant: &PlantSpec,
    task: &TuneTask,
    gains: &Gains,
) -> Result<(f64, bool)> {
    let ff = Precomputed::new(&model.map, &task.references, OfflineInverter::default());
    let (mut sum, mut tripped) = (0.0, false);
    for seed in 1..=3u64 {
        let (mut p, _) = plant_spec::open(plant, seed)?;
        let (rmse, t) = run_on(&mut *p, model, task, gains, ff.clone())?;
        let _ = p.stop();
        tripped |= t;
        sum += rmse / 3.0;
    }
    Ok((sum, tripped))
}

/// One run of `task` on `plant` (which may have run before), FF+FB with `gains` and the
/// feedforward `ff`, behind the standard divergence guard: the RMSE and whether it tripped.
pub fn run_on(
    plant: &mut dyn Plant,
    model: &LearnedModel,
    task: &TuneTask,
    gains: &Gains,
    ff: Precomputed<OfflineInverter>,
) -> Result<(f64, bool)> {
    let dt = plant.dt();
    let mut c = Controller::new(
        ControllerConfig {
            gains: Some(*gains),
            p_max: Some(plant.p_max().min(model.p_max)),
            ..ControllerConfig::default()
        },
        model.map.clone(),
        model.residual.feedback_map_paper(),
        ff,
    )?;
    let refs = &task.references;
    let reference = |t: f64| refs[((t / dt).round() as usize).min(refs.len() - 1)];
    let mut guard = DivergenceGuard::for_workspace(&model.workspace, dt);
    let s = run_guarded(
        plant,
        &mut c,
        &reference,
        refs.len(),
        task.score_from as f64 * dt,
        None,
        &mut |_: &LogRow| -> Result<(), std::convert::Infallible> { Ok(()) },
        Some(&mut guard),
    )?;
    // a run a signal stopped is no verdict on the gains
    crate::stop::stop_if_requested()?;
    Ok((s.rmse, s.trip.is_some()))
}

/// Verify-and-back-off: tries `gains`, then both gains × 0.9 each time `stopped` says the
/// guard stopped a run on the plant, at most `tries` times; returns the last gains tried
/// and their factor (the model's stability boundary is not the plant's).
pub fn back_off(
    gains: &Gains,
    tries: usize,
    mut stopped: impl FnMut(&Gains) -> Result<bool>,
) -> Result<(Gains, f64)> {
    let mut factor = 1.0;
    for i in 0..tries.max(1) {
        let g = Gains {
            k_p: gains.k_p * factor,
            k_i: gains.k_i * factor,
        };
        if !stopped(&g)? || i + 1 == tries.max(1) {
            return Ok((g, factor));
        }
        factor *= 0.9;
    }
    Ok((*gains, factor))
}

/// One task of a [`Report`].
#[derive(Debug, Clone, Serialize)]
pub struct TaskReport {
    /// The task, `name_speed`.
    pub name: String,
    /// RMSE the model predicts with the tuned gains, mm.
    pub predicted_mm: f64,
    /// Not computed (NaN, `null` in the JSON).
    pub predicted_start_mm: f64,
    /// RMSE on the plant with the tuned gains, mean of three seeds (`--verify`; `None`
    /// when a run was stopped), mm.
    pub measured_mm: Option<f64>,
    /// The same with the paper's gains (`None`: stopped or not verified), mm.
    pub measured_paper_gains_mm: Option<f64>,
    /// The same with the model's default gains (`None`: stopped or not verified), mm.
    pub measured_default_gains_mm: Option<f64>,
    /// Whether a run of the tuned gains was stopped by the guard (`--verify`).
    pub tripped: Option<bool>,
}

/// What `softctl tune` found: the `--json` object.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The tuned gains (also written to `--out`).
    pub gains: GainsFile,
    /// Factor applied to the model's optimum after verification (1: none needed).
    pub backoff: f64,
    /// Worst ρ(A_aug) of the tuned gains.
    #[serde(rename = "rho_A_aug")]
    pub rho_a_aug: f64,
    /// The ρ bound asked for.
    pub margin: f64,
    /// `diagonal` or `full`.
    pub structure: String,
    /// Candidates evaluated.
    pub evaluated: usize,
    /// Per task.
    pub tasks: Vec<TaskReport>,
}

/// The result of [`tune`]: the report and the gains it started from.
#[derive(Debug, Clone)]
pub struct Tuned {
    /// The report (`--json`).
    pub report: Report,
    /// The tuned gains (backed off when the plant needed it).
    pub gains: Gains,
    /// The gains the search started from: the model's.
    pub start: Gains,
    /// The start's predicted RMSE, mm (the search's score).
    pub start_predicted_rmse: f64,
    /// The start's worst ρ(A_aug).
    pub start_rho: f64,
}

/// `softctl tune`: tunes on the model, verifies on the plant with `--verify` (backing off
/// a set the guard stops), writes the gains to `--out`.
pub fn tune(args: &TuneSpec) -> Result<Tuned> {
    let model = read_model(&args.model)?;
    if !(args.margin.is_finite() && args.margin > 0.0 && args.margin < 1.0) {
        bail!("--margin must be in (0, 1), got {}", args.margin);
    }
    // no plant unless --verify: the rest pose is the model's, measured at collection
    let tasks = tasks(&model, &args.trajectories, model.rest)?;
    let points = points(&model, &tasks);
    if !(args.gain_margin.is_finite() && args.gain_margin >= 1.0) {
        bail!("--gain-margin must be ≥ 1, got {}", args.gain_margin);
    }
    let settings = TuneSettings {
        margin: args.margin,
        gain_margin: args.gain_margin,
        structure: match args.structure {
            StructureArg::Diagonal => Structure::Diagonal,
            StructureArg::Full => Structure::Full,
        },
        ..TuneSettings::default()
    };
    let (start, _) = crate::gains::model_gains(&model)?;
    let mut result = tuning::tune(&model, &points, &tasks, &start, &settings)?;
    // verification: every task, three noise seeds; a set the guard stops is backed off
    // (both gains × 0.9) until none is stopped — the model's boundary is not the plant's
    let mut backoff = 1.0;
    let mut measured: Vec<Option<(f64, bool)>> = vec![None; tasks.len()];
    if args.verify {
        let (g, factor) = back_off(&result.best.gains, 8, |g| {
            measured = tasks
                .iter()
                .map(|t| verify(&model, &args.plant, t, g).map(Some))
                .collect::<Result<_>>()?;
            Ok(measured
                .iter()
                .any(|m| m.is_some_and(|(_, tripped)| tripped)))
        })?;
        backoff = factor;
        if backoff < 1.0 {
            let mut rho = 0.0f64;
            for p in &points {
                rho = rho.max(p.rho(&g)?);
            }
            result.best.gains = g;
            result.best.rho = rho;
            let predicted = softctl_core::analysis::tuning::predict(&model, &tasks, &g);
            for (p, v) in result.per_task.iter_mut().zip(predicted) {
                p.1 = v;
            }
        }
    }
    let mut reports = Vec::new();
    for (i, task) in tasks.iter().enumerate() {
        let mut r = TaskReport {
            name: task.name.clone(),
            predicted_mm: result.per_task[i].1,
            predicted_start_mm: f64::NAN,
            measured_mm: measured[i].map(|m| m.0),
            measured_paper_gains_mm: None,
            measured_default_gains_mm: None,
            tripped: measured[i].map(|m| m.1),
        };
        if args.verify {
            // a set the guard stopped has no RMSE to compare: it is reported as tripped
            let (paper, paper_tripped) = verify(&model, &args.plant, task, &Gains::paper())?;
            let (default, default_tripped) = verify(&model, &args.plant, task, &start)?;
            r.measured_paper_gains_mm = (!paper_tripped).then_some(paper);
            r.measured_default_gains_mm = (!default_tripped).then_some(default);
            if r.tripped == Some(true) {
                r.measured_mm = None;
            }
        }
        reports.push(r);
    }
    let report = Report {
        gains: GainsFile::from(&result.best.gains),
        backoff,
        rho_a_aug: result.best.rho,
        margin: args.margin,
        structure: format!("{:?}", args.structure).to_lowercase(),
        evaluated: result.evaluated,
        tasks: reports,
    };
    if let Some(path) = &args.out {
        std::fs::write(path, serde_json::to_string_pretty(&report.gains)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(Tuned {
        report,
        gains: result.best.gains,
        start,
        start_predicted_rmse: result.start.predicted_rmse,
        start_rho: result.start.rho,
    })
}
