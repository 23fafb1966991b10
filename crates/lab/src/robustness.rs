//! `softctl robustness`: identify and track on many fabricated units, and the effect of slow
//! material drift with and without re-identification (beyond the paper).
//!
//! Per unit (`SimParams::unit(u)`, a different fabricated actuator within docs/simulator.md §5's
//! tolerances): a 500 s staircase on noise seed `u`, identification as `softctl identify`
//! does it (t_r chosen from the data, the default gains chosen on the model), then the
//! 100 mm/s helix and lemniscate, FF+FB, noise seeds 1-3, with the paper's gains, the
//! model's default gains, and gains tuned on that unit's model for these two paths
//! (`softctl tune`, verified on the unit and backed off if the guard stops them).
//!
//! Drift: a unit with the spec's largest drift (aging a_age = 0.03, rest-length wander
//! σ = 0.75 mm, docs/simulator.md §5) is identified at t = 0, then run for an hour of
//! staircase; then it tracks with the old model and with a model re-identified on the last
//! 500 s.

use crate::observe::{Observer, Progress, Silent};
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result};
use nalgebra::Vector3;
use serde::Serialize;
use softctl_core::analysis::tuning::{TuneSettings, TuneTask, tune};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::{OfflineInverter, Precomputed};
use softctl_core::identify::IdentifySettings;
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
use softctl_core::model::{LearnedModel, Provenance};
use softctl_core::runtime::closed_loop::{DivergenceGuard, LogRow};
use softctl_core::{Plant, PressureCommand};
use softctl_sim::{SimParams, Simulator};

use crate::plant_spec::PlantSpec;

/// Arguments of `softctl robustness`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct RobustnessSpec {
    /// Fabricated units 1..=N.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 20))]
    pub units: u64,
    /// Units (from 1) also run through an hour of drift.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 4))]
    pub drift_units: u64,
    /// Hours of drift.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 1.0))]
    pub drift_hours: f64,
    /// Print one JSON object on stdout.
    #[cfg_attr(feature = "clap", arg(long))]
    pub json: bool,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`RobustnessSpec { field: …, ..Default::default() }`).
impl Default for RobustnessSpec {
    fn default() -> Self {
        Self {
            units: 20,
            drift_units: 4,
            drift_hours: 1.0,
            json: false,
        }
    }
}

/// Tracking RMSEs of one unit, mm: per trajectory, per controller.
#[derive(Debug, Clone, Serialize)]
pub struct UnitResult {
    /// Unit number.
    pub unit: u64,
    /// Trajectory names.
    pub tasks: Vec<String>,
    /// PI, the paper's gains (K_P 2, K_I 5).
    pub pi_paper: Vec<f64>,
    /// PI, softctl's default gains (K_P 2, K_I 10).
    pub pi_default: Vec<f64>,
    /// PI, gains tuned on this unit's model.
    pub pi_tuned: Vec<f64>,
    /// MPC on this unit's model (default settings, docs/mpc.md).
    pub mpc: Vec<f64>,
    /// The tuned gains' diagonal means (K_P, K_I).
    pub tuned: (f64, f64),
    /// Runs the guard stopped, by controller (paper, default, tuned, MPC).
    pub trips: [usize; 4],
}

/// Drift result of one unit: RMSE after the drift, old model vs re-identified, mm.
#[derive(Debug, Clone, Serialize)]
pub struct DriftResult {
    /// Unit number.
    pub unit: u64,
    /// Trajectory names.
    pub tasks: Vec<String>,
    /// Before the drift, with the fresh model.
    pub before: Vec<f64>,
    /// After the drift, with the model identified before it.
    pub after_old_model: Vec<f64>,
    /// After the drift, with a model re-identified on the last 500 s.
    pub after_reidentified: Vec<f64>,
    /// The unit's stiffness after the drift relative to new (aging), 1.
    pub stiffness_ratio: f64,
}

/// A staircase record of `seconds` on `sim` (which keeps running), through the one
/// recording loop of [`crate::collect::record`], its times from the record's start.
fn staircase(sim: &mut Simulator, seconds: f64, seed: u64) -> Result<Dataset> {
    let stairs = Staircase::new(
        &StaircaseConfig {
            seconds,
            seed,
            ..StaircaseConfig::default()
        },
        sim.dt(),
    )?;
    // the record starts one period after the drift so far: the unit is vented meanwhile
    let start = sim.step(PressureCommand::zero(sim.info().channels()))?;
    let t0 = start.t;
    let p_max = sim.p_max();
    let recording = crate::collect::record(sim, &stairs, start, p_max, |_| Ok(()), &Silent);
    if let Some(end) = recording.interrupted {
        return Err(end.error);
    }
    let mut samples = recording.samples;
    for s in &mut samples {
        s.t -= t0;
    }
    Ok(Dataset::from_samples(
        "robustness",
        samples,
        sim.dt(),
        softctl_core::identify::dataset::Layout::new(
            sim.info().channels(),
            softctl_core::chambers::Outputs::SPATIAL,
        ),
    ))
}

/// Identifies a runtime model from `data` with residual history `history` (`None`: chosen
/// from the data), its default gains included, through the one path of `identify`; its
/// warnings go to `observer`.
fn model_of(
    data: &Dataset,
    history: Option<usize>,
    observer: &dyn Observer,
) -> Result<LearnedModel> {
    let settings = IdentifySettings {
        history,
        holdout: 0.0,
        ..IdentifySettings::default()
    };
    let rest = data
        .samples
        .first()
        .and_then(|s| s.tip)
        .context("the record's first row has no tip: no rest pose")?;
    let provenance = Provenance::in_memory(&data.name, data.samples.len(), &settings);
    let (_, model, _) = crate::identify::learn(data, &settings, rest, provenance, observer)?;
    Ok(model)
}

/// Mean RMSE over noise seeds 1-3 of `task` on a fresh `unit` with `gains`, and the trips.
fn track(model: &LearnedModel, unit: u64, task: &TuneTask, gains: &Gains) -> Result<(f64, usize)> {
    let plant = PlantSpec {
        unit,
        ..PlantSpec::default()
    };
    let (mut sum, mut trips) = (0.0, 0);
    for seed in 1..=3 {
        let (rmse, tripped) = track_on(
            &mut *crate::plant_spec::open(&plant, seed)?.0,
            model,
            task,
            gains,
        )?;
        sum += rmse / 3.0;
        trips += usize::from(tripped);
    }
    Ok((sum, trips))
}

/// Mean RMSE over noise seeds 1-3 of `task` on a fresh `unit` with the MPC, and the trips.
fn track_mpc(model: &LearnedModel, unit: u64, task: &TuneTask) -> Result<(f64, usize)> {
    use softctl_core::control::mpc::{Mpc, MpcConfig};
    let plant = PlantSpec {
        unit,
        ..PlantSpec::default()
    };
    let (mut sum, mut trips) = (0.0, 0);
    for seed in 1..=3 {
        let (mut p, _) = crate::plant_spec::open(&plant, seed)?;
        let dt = p.dt();
        let mut c = Mpc::new(
            MpcConfig {
                p_max: p.p_max().min(model.p_max),
                ..MpcConfig::default()
            },
            model.map.clone(),
            &model.residual,
            OfflineInverter::default(),
        )?;
        let refs = &task.references;
        let reference = |t: f64| refs[((t / dt).round() as usize).min(refs.len() - 1)];
        let mut guard = DivergenceGuard::for_workspace(&model.workspace, dt);
        let s = softctl_core::runtime::closed_loop::run_tracking(
            &mut *p,
            &mut c,
            &reference,
            refs.len(),
            task.score_from as f64 * dt,
            None,
            &mut |_: &LogRow| -> Result<(), std::convert::Infallible> { Ok(()) },
            Some(&mut guard),
        )?;
        crate::stop::stop_if_requested()?;
        sum += s.rmse / 3.0;
        trips += usize::from(s.trip.is_some());
    }
    Ok((sum, trips))
}

/// One run of `task` on `plant` (which may have run before: drift), FF+FB with `gains`.
fn track_on(
    plant: &mut dyn Plant,
    model: &LearnedModel,
    task: &TuneTask,
    gains: &Gains,
) -> Result<(f64, bool)> {
    let ff = Precomputed::new(&model.map, &task.references, OfflineInverter::default());
    crate::tune::run_on(plant, model, task, gains, ff)
}

/// Tunes on `model5` for `tasks` and verifies on the unit, backing off ×0.9 until no run
/// is stopped by the guard (as `softctl tune --verify`).
fn tuned_gains(
    model5: &LearnedModel,
    model: &LearnedModel,
    unit: u64,
    tasks: &[TuneTask],
) -> Result<Gains> {
    let points = crate::tune::points(model5, tasks);
    let r = tune(
        model5,
        &points,
        tasks,
        &model5
            .default_gains()
            .unwrap_or_else(Gains::default_jacobian),
        &TuneSettings::default(),
    )?;
    let (g, _) = crate::tune::back_off(&r.best.gains, 12, |g| {
        let mut any = false;
        for t in tasks {
            any |= track(model, unit, t, g)?.1 > 0;
        }
        Ok(any)
    })?;
    Ok(g)
}

/// The trajectories of the experiment, sized for `model`, from the unit's rest pose.
fn tasks_for(model: &LearnedModel, unit: u64) -> Result<Vec<TuneTask>> {
    let plant = PlantSpec {
        unit,
        ..PlantSpec::default()
    };
    let (p, _) = crate::plant_spec::open(&plant, 1)?;
    let rest = p
        .info()
        .initial
        .tip
        .unwrap_or_else(|| model.map.predict(&Vector3::zeros()));
    crate::tune::tasks(model, "helix:100,lemniscate:100", rest)
}

/// One unit of the experiment; warnings of its identification go to `observer`.
pub fn unit(u: u64, observer: &dyn Observer) -> Result<UnitResult> {
    let mut sim = Simulator::new(SimParams::unit(u), u)?;
    let data = staircase(&mut sim, 500.0, u)?;
    let model = model_of(&data, None, observer)?;
    let tasks = tasks_for(&model, u)?;
    let tuned = tuned_gains(&model, &model, u, &tasks)?;
    let default = model
        .default_gains()
        .context("identification chose no default gains for this unit")?;
    let mut r = UnitResult {
        unit: u,
        tasks: tasks.iter().map(|t| t.name.clone()).collect(),
        pi_paper: Vec::new(),
        pi_default: Vec::new(),
        pi_tuned: Vec::new(),
        mpc: Vec::new(),
        tuned: (tuned.k_p.diagonal().mean(), tuned.k_i.diagonal().mean()),
        trips: [0; 4],
    };
    for t in &tasks {
        for (i, g) in [Gains::paper(), default, tuned].iter().enumerate() {
            let (rmse, trips) = track(&model, u, t, g)?;
            r.trips[i] += trips;
            match i {
                0 => r.pi_paper.push(rmse),
                1 => r.pi_default.push(rmse),
                _ => r.pi_tuned.push(rmse),
            }
        }
        let (rmse, trips) = track_mpc(&model, u, t)?;
        r.mpc.push(rmse);
        r.trips[3] += trips;
    }
    Ok(r)
}

/// Drift on one unit: identify, run `hours` of staircase, track with the old model and a
/// re-identified one (default gains); warnings of the identifications go to `observer`.
pub fn drift(u: u64, hours: f64, observer: &dyn Observer) -> Result<DriftResult> {
    let mut params = SimParams::unit(u);
    // drift is off in a unit by default (datasets stay comparable); here the spec's
    // upper values: a_age = 0.03 (U(0, 0.03)), rest-length wander σ = 0.75 mm, τ = 120 s
    params.drift.a_age = 0.03;
    params.drift.wander_sigma = 0.75e-3;
    let mut sim = Simulator::new(params.clone(), 100 + u)?;
    let data = staircase(&mut sim, 500.0, u)?;
    let model = model_of(&data, None, observer)?;
    let tasks = tasks_for(&model, u)?;
    let g = model
        .default_gains()
        .context("identification chose no default gains for this unit")?;
    let before = tasks
        .iter()
        .map(|t| track_on(&mut sim, &model, t, &g).map(|r| r.0))
        .collect::<Result<Vec<_>>>()?;
    // the hour of use: a staircase, the material aging and wandering meanwhile
    let _ = staircase(&mut sim, hours * 3600.0 - 500.0, 1000 + u)?;
    let recent = staircase(&mut sim, 500.0, 2000 + u)?;
    let fresh = model_of(&recent, None, observer)?;
    let after_old_model = tasks
        .iter()
        .map(|t| track_on(&mut sim, &model, t, &g).map(|r| r.0))
        .collect::<Result<Vec<_>>>()?;
    // the same references (sized by the first model), so the two columns compare
    let after_reidentified = tasks
        .iter()
        .map(|t| track_on(&mut sim, &fresh, t, &g).map(|r| r.0))
        .collect::<Result<Vec<_>>>()?;
    let t = sim.time();
    let a = &params.drift;
    Ok(DriftResult {
        unit: u,
        tasks: tasks.iter().map(|t| t.name.clone()).collect(),
        before,
        after_old_model,
        after_reidentified,
        stiffness_ratio: 1.0 - a.a_age * (1.0 + t / a.t_age).ln(),
    })
}

/// Median and 90th percentile (nearest rank).
pub fn median_p90(v: &[f64]) -> (f64, f64) {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let rank = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
    (rank(0.5), rank(0.9))
}

/// The whole experiment: units `1..=units` and drift on `1..=drift_units`, in parallel over
/// the cores; progress on `bar`, the warnings of the identifications to `observer`.
pub fn experiment(
    units: u64,
    drift_units: u64,
    hours: f64,
    bar: &dyn Progress,
    observer: &dyn Observer,
) -> Result<(Vec<UnitResult>, Vec<DriftResult>)> {
    let jobs: Vec<(bool, u64)> = (1..=units)
        .map(|u| (false, u))
        .chain((1..=drift_units).map(|u| (true, u)))
        .collect();
    let next = AtomicUsize::new(0);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    type Done = Result<(Option<UnitResult>, Option<DriftResult>)>;
    let mut done: Vec<(usize, Done)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                let (next, jobs) = (&next, &jobs);
                scope.spawn(move || {
                    let mut out = Vec::new();
                    loop {
                        // a signal stops the batch between units (the runs of the unit in
                        // progress have tripped on it and vented)
                        if crate::stop::pending().is_some() {
                            break;
                        }
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&(is_drift, u)) = jobs.get(i) else {
                            break;
                        };
                        let r = if is_drift {
                            drift(u, hours, observer).map(|d| (None, Some(d)))
                        } else {
                            unit(u, observer).map(|r| (Some(r), None))
                        };
                        out.push((i, r.with_context(|| format!("unit {u}"))));
                        bar.inc(1);
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    if let Some(reason) = crate::stop::pending() {
        anyhow::bail!(
            "stopped by {}: {reason}, after {} of {} units",
            crate::stop::name(reason),
            done.len(),
            jobs.len()
        );
    }
    done.sort_by_key(|d| d.0);
    let (mut units_out, mut drift_out) = (Vec::new(), Vec::new());
    for (_, r) in done {
        let (a, b) = r?;
        units_out.extend(a);
        drift_out.extend(b);
    }
    Ok((units_out, drift_out))
}

/// What `softctl robustness` measured.
#[derive(Debug, Clone)]
pub struct Robustness {
    /// The fabricated units.
    pub units: Vec<UnitResult>,
    /// The drift experiments.
    pub drift: Vec<DriftResult>,
}

impl Robustness {
    /// `robustness --json`: `{units, drift}`.
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({ "units": self.units, "drift": self.drift })
    }

    /// The results as markdown tables ([`markdown`]).
    pub fn markdown(&self) -> String {
        markdown(&self.units, &self.drift)
    }
}

/// `softctl robustness`: the units and the drift experiments, progress and warnings to
/// `observer`.
pub fn robustness(args: &RobustnessSpec, observer: &dyn Observer) -> Result<Robustness> {
    use crate::limits::{MAX_DRIFT_HOURS, MAX_UNITS};
    // bounded before anything is allocated: the job list alone is 16 bytes a unit
    anyhow::ensure!(
        (1..=MAX_UNITS).contains(&args.units),
        "--units must be within 1 to {MAX_UNITS}, got {}",
        args.units
    );
    anyhow::ensure!(
        args.drift_units <= MAX_UNITS,
        "--drift-units must be at most {MAX_UNITS}, got {}",
        args.drift_units
    );
    anyhow::ensure!(
        args.drift_hours.is_finite() && args.drift_hours * 3600.0 > 500.0,
        "--drift-hours must exceed the 500 s re-identification record"
    );
    anyhow::ensure!(
        args.drift_hours <= MAX_DRIFT_HOURS,
        "--drift-hours {} is too long: at most {MAX_DRIFT_HOURS} h of drift are simulated",
        args.drift_hours
    );
    let bar = observer.begin("units", args.units + args.drift_units);
    let (units, drift) = experiment(
        args.units,
        args.drift_units,
        args.drift_hours,
        bar.as_ref(),
        observer,
    )?;
    drop(bar);
    Ok(Robustness { units, drift })
}

/// The results as markdown tables.
pub fn markdown(units: &[UnitResult], drift: &[DriftResult]) -> String {
    use std::fmt::Write as _;
    let mut md = String::new();
    let Some(first) = units.first() else {
        return md;
    };
    let _ = writeln!(
        md,
        "| trajectory | PI, paper gains: median / p90 | PI, default gains | PI, tuned per unit | MPC | runs stopped (paper / default / tuned / MPC) |\n|---|---|---|---|---|---|"
    );
    for (i, name) in first.tasks.iter().enumerate() {
        let col = |f: &dyn Fn(&UnitResult) -> f64| {
            let v: Vec<f64> = units.iter().map(f).collect();
            let (m, p) = median_p90(&v);
            format!("{m:.2} / {p:.2}")
        };
        let trips = |k: usize| units.iter().map(|u| u.trips[k]).sum::<usize>();
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} / {} / {} / {} of {} |",
            col(&|u| u.pi_paper[i]),
            col(&|u| u.pi_default[i]),
            col(&|u| u.pi_tuned[i]),
            col(&|u| u.mpc[i]),
            trips(0),
            trips(1),
            trips(2),
            trips(3),
            3 * units.len()
        );
    }
    let _ = writeln!(
        md,
        "\n{} units, RMSE in mm, mean of noise seeds 1-3 per unit; tuned gains K_P {:.2}-{:.2}, K_I {:.1}-{:.1}.\n",
        units.len(),
        units
            .iter()
            .map(|u| u.tuned.0)
            .fold(f64::INFINITY, f64::min),
        units.iter().map(|u| u.tuned.0).fold(0.0, f64::max),
        units
            .iter()
            .map(|u| u.tuned.1)
            .fold(f64::INFINITY, f64::min),
        units.iter().map(|u| u.tuned.1).fold(0.0, f64::max),
    );
    if !drift.is_empty() {
        let _ = writeln!(
            md,
            "| unit | stiffness after drift | trajectory | before | after, old model | after, re-identified |\n|---|---|---|---|---|---|"
        );
        for d in drift {
            for (i, name) in d.tasks.iter().enumerate() {
                let _ = writeln!(
                    md,
                    "| {} | {:.3} | {name} | {:.2} | {:.2} | {:.2} |",
                    d.unit,
                    d.stiffness_ratio,
                    d.before[i],
                    d.after_old_model[i],
                    d.after_reidentified[i]
                );
            }
        }
    }
    md
}
