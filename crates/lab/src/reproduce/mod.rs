//! `softctl reproduce`: every experiment of Kumar & Barth on one plant, end to end, written
//! as a report a reviewer can check: `index.html` (one offline page), `README.md` (the same
//! text), `summary.json` (every number of every table) and the raw logs beside them.
//!
//! The stages, each with its progress bar and its wall time in the report:
//!
//! 1. staircase collection (Section III-A, Fig. 4) → `data/staircase.csv`;
//! 2. identification: Table I, ρ(A), the workspace (Fig. 2) → `model.json` (softctl's
//!    default: the residual history chosen from the data, the gains and the MPC chosen on
//!    the model), and the paper's t_r = 2 model → `stability/model_tr2.json`;
//! 3. Table II with Figs. 7-8 → `runs/table2_*`;
//! 4. Table III (ablation) → `runs/table3_*`;
//! 5. stability: the paper's three magnitudes, the random screening and its closed-loop
//!    validation, the confusion matrix, Fig. 11 → `stability/`;
//! 6. Section IV-B: user-guided motions (Fig. 9) and the obstacle (Fig. 10) →
//!    `runs/user_*`, `runs/obstacle_*`;
//! 7. the report itself.
//!
//! Everything is deterministic given `--seed` (and `--unit`): [`Seeds`] derives every seed
//! from it. `--quick` runs the reduced [`Plan::quick`]. `--plant exec:…` runs every stage on
//! an external plant (one run at a time, since it may be one rig); columns that need the
//! simulator's noise-free tip then say `n/a`.
//!
//! The report is a list of [`crate::report::Section`]s; that module says how to add one.

mod identification;
mod stability;
mod tracking;

use crate::observe::{Observer, Progress};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use serde_json::json;

use crate::plant_spec::PlantSpec;
use crate::report::{Report, Section, Table, num};

/// Arguments of `softctl reproduce`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct ReproduceSpec {
    /// Report folder (created; files of an earlier report in it are overwritten).
    #[cfg_attr(feature = "clap", arg(long, default_value = "report"))]
    pub out: PathBuf,
    /// The plant every stage runs on (`--plant sim --unit N` by default, or
    /// `--plant exec:COMMAND`).
    #[cfg_attr(feature = "clap", command(flatten))]
    pub plant: PlantSpec,
    /// Seed every other seed is derived from (staircase levels, noise, gain draws, user
    /// motions; the report lists them all).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub seed: u64,
    /// Reduced run for CI (≤ 10 s): 150 s staircase, 1 trial per table row, 30 screened
    /// gain sets, 3 per magnitude. The report says what it reduced.
    #[cfg_attr(feature = "clap", arg(long))]
    pub quick: bool,
    /// Length of the training staircase, s (default: the paper's 500, 150 with --quick).
    #[cfg_attr(feature = "clap", arg(long))]
    pub seconds: Option<f64>,
    /// No progress bars (the stage times are still printed).
    #[cfg_attr(feature = "clap", arg(long))]
    pub quiet: bool,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`ReproduceSpec { field: …, ..Default::default() }`).
impl Default for ReproduceSpec {
    fn default() -> Self {
        Self {
            out: PathBuf::from("report"),
            plant: PlantSpec::default(),
            seed: 0,
            quick: false,
            seconds: None,
            quiet: false,
        }
    }
}

/// How much of the paper a run reproduces.
#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    /// Whether this is the reduced `--quick` plan.
    pub quick: bool,
    /// Length of the staircase training record, s.
    pub staircase_seconds: f64,
    /// Noise seeds (trials) per row of Tables II and III.
    pub trials: usize,
    /// Random gain sets screened and validated in closed loop.
    pub screened_sets: usize,
    /// Random gain sets at each of the paper's three magnitudes.
    pub sets_per_magnitude: usize,
    /// Length of each validation run on the 0.1 Hz circle, s.
    pub validation_seconds: f64,
}

impl Plan {
    /// The paper's experiment sizes: 500 s staircase, 3 trials, 200 screened sets, 10 per
    /// magnitude, 30 s validation runs.
    pub fn full() -> Self {
        Self {
            quick: false,
            staircase_seconds: crate::paper::STAIRCASE_SECONDS,
            trials: 3,
            screened_sets: 200,
            sets_per_magnitude: 10,
            validation_seconds: 30.0,
        }
    }

    /// `--quick`: 150 s staircase, 1 trial, 30 screened sets, 3 per magnitude; every
    /// experiment and figure is still there.
    pub fn quick() -> Self {
        Self {
            quick: true,
            staircase_seconds: 150.0,
            trials: 1,
            screened_sets: 30,
            sets_per_magnitude: 3,
            ..Self::full()
        }
    }

    /// What this plan reduces against [`Plan::full`], one Markdown paragraph.
    pub fn describe(&self) -> String {
        let full = Self::full();
        if !self.quick && same(self.staircase_seconds, full.staircase_seconds) {
            return "Full run: every experiment at the paper's size.".into();
        }
        let mut parts = Vec::new();
        if !same(self.staircase_seconds, full.staircase_seconds) {
            parts.push(format!(
                "a {:.0} s staircase instead of {:.0} s (fewer equilibria, so Table I and the workspace are noisier)",
                self.staircase_seconds, full.staircase_seconds
            ));
        }
        if self.trials != full.trials {
            parts.push(format!(
                "{} trial per row of Tables II and III instead of {}",
                self.trials, full.trials
            ));
        }
        if self.screened_sets != full.screened_sets {
            parts.push(format!(
                "{} screened gain sets instead of {}",
                self.screened_sets, full.screened_sets
            ));
        }
        if self.sets_per_magnitude != full.sets_per_magnitude {
            parts.push(format!(
                "{} gain sets per magnitude instead of {}",
                self.sets_per_magnitude, full.sets_per_magnitude
            ));
        }
        format!(
            "**Reduced run{}**: {}. Every experiment, table and figure is still produced; the numbers are less averaged. Run without `--quick` for the full reproduction.",
            if self.quick { " (`--quick`)" } else { "" },
            parts.join("; ")
        )
    }
}

/// Whether two settings (seconds, mm/s) are the same number.
fn same(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

/// Every seed of a reproduction, derived from `--seed` s so that s = 0 is the report the
/// documentation quotes and another s gives independent streams.
#[derive(Debug, Clone, Serialize)]
pub struct Seeds {
    /// `--seed`.
    pub seed: u64,
    /// Staircase levels (s).
    pub staircase_levels: u64,
    /// Measurement noise of the staircase collection (s XOR a constant, as `collect`).
    pub staircase_noise: u64,
    /// Noise seeds of the trials of Tables II and III (10000 s + 1, 2, 3).
    pub trials: Vec<u64>,
    /// Draw of the screened gain sets (s).
    pub screening_draw: u64,
    /// Noise of the screening validation runs: this + the set's index (10000 s + 1000).
    pub screening_noise: u64,
    /// Draws of the sets at the paper's three magnitudes (s + 10, 11, 12).
    pub magnitude_draws: [u64; 3],
    /// Noise of their runs with the default map: + the set's index (10000 s + 2000, 2100,
    /// 2200).
    pub magnitude_noise: [u64; 3],
    /// Noise of their runs with the literal map (10000 s + 3000, 3100, 3200).
    pub magnitude_noise_paper_map: [u64; 3],
    /// Waypoints of the generated user motions (s + 1).
    pub user_motion_paths: u64,
    /// Noise of the Section IV-B runs (10000 s + 1).
    pub interactive_noise: u64,
}

impl Seeds {
    /// The seeds of `--seed seed` for a plan of `trials` trials.
    pub fn new(seed: u64, trials: usize) -> Self {
        let base = seed.wrapping_mul(10_000);
        Self {
            seed,
            staircase_levels: seed,
            staircase_noise: crate::collect::noise_seed(seed),
            trials: (1..=trials as u64).map(|i| base + i).collect(),
            screening_draw: seed,
            screening_noise: base + 1000,
            magnitude_draws: [seed + 10, seed + 11, seed + 12],
            magnitude_noise: [base + 2000, base + 2100, base + 2200],
            magnitude_noise_paper_map: [base + 3000, base + 3100, base + 3200],
            user_motion_paths: seed + 1,
            interactive_noise: base + 1,
        }
    }
}

/// What every stage needs: where things go, the plant, the plan and the seeds.
#[derive(Debug, Clone)]
pub(crate) struct Ctx {
    /// The report folder.
    pub out: PathBuf,
    /// `out/runs`.
    pub runs: PathBuf,
    /// `out/model.json`: softctl's default model (t_r chosen from the data).
    pub model: PathBuf,
    /// The plant of every stage.
    pub plant: PlantSpec,
    /// Sizes.
    pub plan: Plan,
    /// Seeds.
    pub seeds: Seeds,
    /// Closed-loop runs at once (cores on the simulator, 1 on an exec plant).
    pub jobs: usize,
    /// Whether the plant knows its noise-free tip (the built-in simulator).
    pub ground_truth: bool,
}

impl Ctx {
    /// The plant and noise seed as a `track` run needs them.
    pub fn track_args(&self) -> crate::track::TrackSpec {
        crate::track::TrackSpec {
            model: self.model.clone(),
            plant: self.plant.clone(),
            seed: 0,
            trajectory: String::new(),
            speed: 10.0,
            mode: crate::track::ModeArg::FfFb,
            gains: crate::gains::GainSpec::default(),
            feedback_map: crate::track::MapArg::Jacobian,
            inversion: crate::track::InversionArg::Offline,
            plain_pi: false,
            controller: crate::track::ControllerArg::Pi,
            mpc: crate::track::MpcSpec::default(),
            duration: None,
            out: PathBuf::new(),
            json: false,
            no_guard: false,
            obstacle: None,
            obstacle_distance: crate::track::ObstacleDistanceArg::Reference,
            realtime: false,
            spin_us: 500,
        }
    }
}

/// Runs `f` on every item with up to `jobs` threads and returns the results in item order,
/// advancing `bar` once per item. Every item is independent (own plant, own seed), so the
/// results do not depend on `jobs`.
pub(crate) fn parallel<T: Sync, R: Send>(
    jobs: usize,
    items: &[T],
    bar: &dyn Progress,
    f: impl Fn(&T) -> Result<R> + Sync,
) -> Result<Vec<R>> {
    let next = AtomicUsize::new(0);
    let mut done: Vec<(usize, Result<R>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..jobs.clamp(1, items.len().max(1)))
            .map(|_| {
                let (next, f) = (&next, &f);
                scope.spawn(move || {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(i) else { break };
                        out.push((i, f(item)));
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
    if done.len() != items.len() {
        bail!("a worker thread panicked");
    }
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

/// The wall time of one stage.
#[derive(Debug, Clone, Serialize)]
pub struct StageTime {
    /// Stage name.
    pub name: String,
    /// Wall time, s.
    pub seconds: f64,
}

/// Stage bars and times.
struct Stages<'a> {
    total: usize,
    observer: &'a dyn Observer,
    times: Vec<StageTime>,
    started: Instant,
}

impl Stages<'_> {
    /// The next stage's progress of `len` steps, and its start.
    fn start(&self, name: &str, len: u64) -> (Box<dyn Progress>, Instant) {
        let label = format!("[{}/{}] {name}", self.times.len() + 1, self.total);
        (self.observer.begin(&label, len), Instant::now())
    }

    /// Records the stage's time and tells the observer.
    fn finish(&mut self, name: &str, bar: Box<dyn Progress>, start: Instant) {
        drop(bar);
        let seconds = start.elapsed().as_secs_f64();
        self.observer
            .stage_done(self.times.len() + 1, self.total, name, seconds);
        self.times.push(StageTime {
            name: name.into(),
            seconds,
        });
    }
}

/// The software version: `CARGO_PKG_VERSION`, and the git commit when the binary was built
/// from a checkout (crates/cli/build.rs; `-dirty` with uncommitted changes).
pub fn software_version() -> String {
    match option_env!("SOFTCTL_GIT_COMMIT") {
        Some(c) if !c.is_empty() => format!("softctl {} (git {c})", env!("CARGO_PKG_VERSION")),
        _ => format!(
            "softctl {} (no git commit: not built from a git checkout)",
            env!("CARGO_PKG_VERSION")
        ),
    }
}

/// A finished reproduction: where its report is and what it lacks.
#[derive(Debug, Clone)]
pub struct Reproduced {
    /// Wall time of the whole run, s.
    pub total_seconds: f64,
    /// The report's page, `<out>/index.html` (beside `README.md` and `summary.json`).
    pub index: PathBuf,
    /// The stages or runs that failed (the report says what is missing); empty for a
    /// complete report.
    pub failures: Vec<String>,
}

/// `softctl reproduce`: every stage, the report written under `--out`; progress, stage
/// times and remarks to `observer`. A stage that fails after the model exists is reported
/// in the page and in [`Reproduced::failures`], not as an error.
pub fn reproduce(args: &ReproduceSpec, observer: &dyn Observer) -> Result<Reproduced> {
    let started = Instant::now();
    let mut plan = if args.quick {
        Plan::quick()
    } else {
        Plan::full()
    };
    if let Some(s) = args.seconds {
        if !(s.is_finite() && s >= 30.0) {
            bail!("--seconds must be at least 30 (the staircase needs holds to fit), got {s}");
        }
        plan.staircase_seconds = s;
    }
    let seeds = Seeds::new(args.seed, plan.trials);
    let ctx = Ctx {
        runs: args.out.join("runs"),
        model: args.out.join("model.json"),
        out: args.out.clone(),
        jobs: crate::stability::jobs_for(&args.plant),
        ground_truth: args.plant.plant == "sim" || args.plant.plant.starts_with("zoo:"),
        plant: args.plant.clone(),
        plan,
        seeds,
    };
    for d in ["data", "figures", "runs", "stability"] {
        let d = ctx.out.join(d);
        std::fs::create_dir_all(&d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let mut stages = Stages {
        total: 8,
        observer,
        times: Vec::new(),
        started,
    };
    let mut summary = serde_json::Map::new();

    let name = "staircase collection";
    let (bar, t) = stages.start(name, 0);
    let collected = identification::collect(&ctx, bar.as_ref())?;
    stages.finish(name, bar, t);

    let name = "identification";
    let (bar, t) = stages.start(name, 3);
    let ident = identification::identify(&ctx, &collected, bar.as_ref(), observer)?;
    stages.finish(name, bar, t);

    let name = "Table II (tracking)";
    let (bar, t) = stages.start(name, tracking::table2_runs(&ctx) as u64);
    let table2 = tracking::table2(&ctx, bar.as_ref(), observer)?;
    stages.finish(name, bar, t);

    let name = "Table III (ablation)";
    let (bar, t) = stages.start(name, tracking::table3_runs(&ctx) as u64);
    let table3 = tracking::table3(&ctx, bar.as_ref(), observer)?;
    stages.finish(name, bar, t);

    let name = "stability (Section IV-C)";
    let (bar, t) = stages.start(name, stability::runs(&ctx) as u64);
    // a stage that fails after the model exists is reported in the page, not fatal
    let stab = stability::run(&ctx, &ident, bar.as_ref()).map_err(|e| crate::observe::one_line(&e));
    stages.finish(name, bar, t);

    let name = "user motion and obstacle (Section IV-B)";
    let (bar, t) = stages.start(name, crate::interactive::RUNS as u64);
    let inter = crate::interactive::experiments(&ctx, bar.as_ref(), observer)
        .map_err(|e| crate::observe::one_line(&e));
    stages.finish(name, bar, t);

    // beyond the paper: MPC, tuned PI, robustness over fabricated units; not in
    // the --quick plan (its MPC runs alone take longer than the whole quick budget)
    let name = "beyond the paper (MPC, tuning, robustness)";
    let (bar, t) = stages.start(name, 1);
    let beyond = if ctx.plan.quick {
        None
    } else {
        // the robustness over fabricated units is `softctl robustness` (docs/robustness.md):
        // with the zoo beside the default unit this section stays within the run's minute
        let units = 0;
        // a failure here is a 'Not run' section, not a lost report
        Some(
            crate::beyond::beyond(
                &ctx.model,
                &ctx.plant,
                &ctx.runs,
                Some(300.0),
                units,
                observer,
            )
            .unwrap_or_else(|e| {
                (
                    format!("Not run: {}\n", crate::observe::one_line(&e)),
                    serde_json::json!({ "error": crate::observe::one_line(&e) }),
                )
            }),
        )
    };
    stages.finish(name, bar, t);

    let name = "report";
    let (bar, t) = stages.start(name, 1);
    let mut report = Report::new(format!(
        "softctl reproduce: Kumar & Barth on {}",
        plant_name(&ctx)
    ));
    report.intro = format!(
        "Every table and every figure of the results of Kumar & Barth, *Control-Oriented Learning for Dynamic Tracking and Stability Analysis of Soft Pneumatic Actuators*, reproduced by `softctl reproduce` on {}, and set beside the paper's published numbers. Throughout, **Δ = ours − paper** in the quantity's unit and **Δ % = (ours − paper) / paper**. Raw logs (CSV) and every number of the tables (`summary.json`) sit beside this page.\n\n{}\n",
        plant_name(&ctx),
        ctx.plan.describe()
    );
    // placeholder for the run section, filled once every stage time is known
    report.push(Section::new("run", "", ""));
    report.push(differences(
        &ctx,
        &ident,
        &table2,
        stab.as_ref().ok(),
        inter.as_ref().ok(),
    ));
    for s in identification::sections(&ctx, &ident) {
        report.push(s);
    }
    report.push(tracking::table2_section(&ctx, &table2));
    report.push(tracking::table3_section(&table3));
    let not_run = |ids: &[(&str, &str)], e: &str| -> Vec<Section> {
        ids.iter()
            .map(|(id, title)| {
                Section::new(*id, *title, format!("**Not run**: the stage failed: {e}\n"))
            })
            .collect()
    };
    let mut failures = Vec::new();
    match &stab {
        Ok(r) => stability::sections(&ctx, r),
        Err(e) => {
            failures.push(format!("stability: {e}"));
            not_run(&stability::SECTIONS, e)
        }
    }
    .into_iter()
    .for_each(|s| report.push(s));
    match &inter {
        Ok(r) => crate::interactive::sections(r),
        Err(e) => {
            failures.push(format!("Section IV-B: {e}"));
            not_run(&crate::interactive::SECTIONS, e)
        }
    }
    .into_iter()
    .for_each(|s| report.push(s));
    let failed_runs = table2
        .iter()
        .flat_map(|r| r.notes.concat())
        .chain(table3.iter().flat_map(|r| r.notes.concat()))
        .filter(|n| n.contains(": did not run: "))
        .count();
    if failed_runs > 0 {
        failures.push(format!(
            "{failed_runs} tracking runs of Tables II-III did not run (listed under the tables)"
        ));
    }
    match &beyond {
        Some((body, json)) => {
            report.push(Section::new(
                "beyond",
                "Beyond the paper: MPC, stability-constrained tuning, robustness",
                body.clone(),
            ));
            summary.insert("beyond".into(), json.clone());
        }
        None => report.push(Section::new(
            "beyond",
            "Beyond the paper: MPC, stability-constrained tuning, robustness",
            "Not run in the `--quick` plan; `softctl reproduce` without `--quick` runs it, and `softctl robustness` the full 20-unit study (docs/robustness.md).\n",
        )),
    }
    report.push(files_section(&ctx)?);
    summary.insert("software".into(), json!(software_version()));
    summary.insert("plant".into(), plant_json(&ctx));
    summary.insert("plan".into(), serde_json::to_value(&ctx.plan)?);
    summary.insert("seeds".into(), serde_json::to_value(&ctx.seeds)?);
    summary.insert("identify".into(), identification::json(&ctx, &ident));
    summary.insert("table2".into(), tracking::table2_json(&table2));
    summary.insert("table3".into(), tracking::table3_json(&table3));
    summary.insert(
        "stability".into(),
        stab.as_ref()
            .map_or_else(|e| json!({ "error": e }), stability::json),
    );
    summary.insert(
        "interactive".into(),
        inter
            .as_ref()
            .map_or_else(|e| json!({ "error": e }), crate::interactive::json),
    );
    summary.insert("failures".into(), json!(failures));
    if !failures.is_empty() {
        let _ = write!(
            report.intro,
            "\n> **Incomplete report.** {}.\n",
            failures.join("; ")
        );
    }
    // the report stage's own time covers everything but writing the three files
    stages.finish(name, bar, t);
    let total = stages.started.elapsed().as_secs_f64();
    report.sections[0] = run_section(&ctx, &stages.times, total);
    summary.insert("stages".into(), serde_json::to_value(&stages.times)?);
    summary.insert("total_seconds".into(), json!(total));
    write(&ctx.out.join("README.md"), &report.to_markdown())?;
    write(&ctx.out.join("index.html"), &report.to_html())?;
    write(
        &ctx.out.join("summary.json"),
        &(serde_json::to_string_pretty(&summary)? + "\n"),
    )?;
    Ok(Reproduced {
        total_seconds: total,
        index: ctx.out.join("index.html"),
        failures,
    })
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn plant_name(ctx: &Ctx) -> String {
    if ctx.plant.plant == "sim" {
        match &ctx.plant.sim_params {
            Some(p) => format!("the simulated actuator with parameters {}", p.display()),
            None => format!("the simulated actuator, unit {}", ctx.plant.unit),
        }
    } else {
        format!("the external plant `{}`", ctx.plant.plant)
    }
}

fn plant_json(ctx: &Ctx) -> serde_json::Value {
    json!({
        "plant": ctx.plant.plant,
        "unit": (ctx.plant.plant == "sim").then_some(ctx.plant.unit),
        "sim_params": ctx.plant.sim_params.as_ref().map(|p| p.display().to_string()),
        "ground_truth": ctx.ground_truth,
        "jobs": ctx.jobs,
    })
}

/// The first section: software, plant, seeds, plan and the wall time of each stage.
fn run_section(ctx: &Ctx, times: &[StageTime], total: f64) -> Section {
    let mut b = String::new();
    let mut t = Table::new(&["item", "value"], 2);
    t.row(["software".into(), software_version()]);
    t.row(["plant".into(), plant_name(ctx)]);
    if ctx.plant.plant == "sim" {
        t.row([
            "simulated unit".into(),
            match &ctx.plant.sim_params {
                Some(p) => format!("parameters from `{}`", p.display()),
                None => format!(
                    "{} ({})",
                    ctx.plant.unit,
                    if ctx.plant.unit == 0 {
                        "the nominal actuator of docs/simulator.md §7"
                    } else {
                        "a fabricated unit within the tolerances of docs/simulator.md §5"
                    }
                ),
            },
        ]);
    }
    t.row([
        "noise-free tip (ground truth)".into(),
        if ctx.ground_truth {
            "yes (the simulator's)".into()
        } else {
            "no: columns that need it say n/a".into()
        },
    ]);
    t.row([
        "closed-loop runs at once".into(),
        format!(
            "{}{}",
            ctx.jobs,
            if ctx.jobs == 1 && ctx.plant.plant != "sim" {
                " (an exec plant may be one rig)"
            } else {
                " (one simulator per run; results do not depend on it)"
            }
        ),
    ]);
    let mut cmd = format!(
        "softctl reproduce --seed {} --plant '{}'",
        ctx.seeds.seed, ctx.plant.plant
    );
    if ctx.plant.plant == "sim" {
        match &ctx.plant.sim_params {
            Some(p) => {
                let _ = write!(cmd, " --sim-params {}", p.display());
            }
            None => {
                let _ = write!(cmd, " --unit {}", ctx.plant.unit);
            }
        }
    }
    if ctx.plan.quick {
        cmd.push_str(" --quick");
    }
    let default_seconds = if ctx.plan.quick {
        Plan::quick().staircase_seconds
    } else {
        Plan::full().staircase_seconds
    };
    if !same(ctx.plan.staircase_seconds, default_seconds) {
        let _ = write!(cmd, " --seconds {}", ctx.plan.staircase_seconds);
    }
    t.row(["rerun with".into(), format!("`{cmd}`")]);
    let _ = writeln!(b, "{t}");
    let _ = writeln!(b, "### Seeds\n");
    let s = &ctx.seeds;
    let list = |v: &[u64]| {
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut t = Table::new(&["stream", "seed"], 1);
    t.row(["`--seed`".into(), s.seed.to_string()]);
    t.row(["staircase levels".into(), s.staircase_levels.to_string()]);
    t.row([
        "staircase measurement noise".into(),
        s.staircase_noise.to_string(),
    ]);
    t.row(["Tables II and III trials (noise)".into(), list(&s.trials)]);
    t.row(["screening: gain draw".into(), s.screening_draw.to_string()]);
    t.row([
        "screening: run noise (+ set index)".into(),
        s.screening_noise.to_string(),
    ]);
    t.row([
        "paper's magnitudes: gain draws".into(),
        list(&s.magnitude_draws),
    ]);
    t.row([
        "paper's magnitudes: run noise, default / literal map (+ set index)".into(),
        format!(
            "{} / {}",
            list(&s.magnitude_noise),
            list(&s.magnitude_noise_paper_map)
        ),
    ]);
    t.row([
        "user-motion waypoints".into(),
        s.user_motion_paths.to_string(),
    ]);
    t.row([
        "Section IV-B run noise".into(),
        s.interactive_noise.to_string(),
    ]);
    let _ = writeln!(b, "{t}");
    let _ = writeln!(b, "### Wall time of each stage\n");
    let mut t = Table::new(&["stage", "wall time (s)"], 1);
    for (i, st) in times.iter().enumerate() {
        t.row([
            format!("{}. {}", i + 1, st.name),
            format!("{:.1}", st.seconds),
        ]);
    }
    t.row(["**total**".into(), format!("**{total:.1}**")]);
    let _ = writeln!(
        b,
        "{t}\nOn {} core(s); the time of the build is not included. The last stage's time excludes writing the three report files.",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    Section::new("run", "The run: software, plant, seeds, time", b)
}

/// "Where the simulation differs from the paper": the honest explanations of each section,
/// collected in one place, with this run's numbers.
fn differences(
    ctx: &Ctx,
    ident: &identification::Identified,
    table2: &[tracking::Table2Row],
    stab: Option<&stability::StabilityResult>,
    inter: Option<&crate::interactive::Interactive>,
) -> Section {
    let mut b = String::new();
    let _ = writeln!(
        b,
        "The paper ran a physical actuator with OptiTrack motion capture; this report runs {}. Where the numbers differ, this is why (each point links to its section).\n",
        plant_name(ctx)
    );
    // 1. the noise floor of the low-speed rows
    if let Some(h) = table2
        .iter()
        .find(|r| r.trajectory == "helix" && same(r.speed, 10.0))
    {
        let _ = writeln!(
            b,
            "- **The low-speed rows of Table II sit on a measurement-noise floor** ([Table II](#table2)). The simulated motion capture recomputes the base-marker frame every frame, and its tilt noise is amplified by the 200 mm lever arm (docs/simulator.md §4): the measured tip carries {} mm RMS of noise, and errors add in quadrature, so no controller can score below it *as measured*. Helix at 10 mm/s: {} mm measured against the paper's 1.09 mm, but {} mm against the noise-free tip (column \"vs noise-free tip\"). A rig that calibrates the fixed base frame once removes most of this noise (docs/tracking.md).",
            num(h.noise, 2),
            num(Some(h.rmse), 2),
            num(h.rmse_true, 2)
        );
    }
    // 2. the marginal magnitude
    if let Some(m) = stab.and_then(|s| s.magnitudes.get(1)) {
        let oscillating =
            m.majority == Some(softctl_core::analysis::outcome::Observed::Oscillating);
        let _ = writeln!(
            b,
            "- **K_P ~ 5, K_I ~ 5 is {}** ([stability](#stability)). The paper predicted ρ(A_aug) ≈ 1 and saw sustained oscillation; here these sets have ρ {} and their runs were {}. The simulated actuator's delay chain (one camera frame of latency, the fill and exhaust pneumatics, a 4 ms sensor delay) puts the real boundary near K_P ≈ 2.5-3 at K_I ≈ 10; the paper's t_r = 2 residual model sees only part of that delay and places the boundary about half a K_P unit too high, while the history softctl chooses from the data sees more of it and errs to the safe side (docs/stability.md). {}",
            if oscillating {
                "marginal, as in the paper"
            } else {
                "unstable here, not marginal"
            },
            m.rho_range,
            m.observed,
            if stab.is_some_and(|s| {
                s.magnitudes
                    .iter()
                    .enumerate()
                    .all(|(i, m)| i == 1 || m.same_as_paper)
            }) {
                "The other two magnitudes behave as in the paper."
            } else {
                "The other two magnitudes: see the table."
            }
        );
    }
    // 3. L from the measured tip
    let obstacle = inter.map_or(&[][..], |i| i.obstacle.as_slice());
    if let [def, tip] = obstacle {
        let _ = writeln!(
            b,
            "- **The obstacle distance L is measured from the nominal reference, not from the measured tip** ([Fig. 10](#obstacle)). Taken literally (L from the measured tip), the blend closes a loop through the plant: the reference jumps when the tip is released at L = r_out (largest step {} mm per sample against {} mm for the nominal circle) and the tip comes within {} mm of the obstacle (r_in = {} mm). Measured from the nominal reference, the blended reference is continuous (largest step {} mm) and the tip stays {} mm away, which is what the paper reports (core/src/reference/obstacle.rs and docs/live.md derive it). Both are in the table.",
            num(tip.max_reference_step, 2),
            num(Some(def.nominal_step), 2),
            num(Some(tip.stats.min_distance_mm), 1),
            tip.stats.r_in_mm,
            num(def.max_reference_step, 2),
            num(Some(def.stats.min_distance_mm), 1),
        );
    }
    // 4. the order of the user motions
    if let Some([smooth, step]) = inter.map(|i| i.user.as_slice()) {
        let reversed = smooth.rmse > step.rmse;
        let _ = writeln!(
            b,
            "- **The user motions are generated, not recorded{}** ([Fig. 9](#user-motion)). There is no handheld marker, so the motions are seeded waypoints joined by quintic transitions, time-scaled to the paper's peak accelerations ({:.2} and {:.2} m/s² against 9.18 and 25.92). To reach 9 m/s² a smooth motion must keep moving quickly across the band (a ±60 mm sinusoid needs 2 Hz), whereas the step-like one holds still most of the time and its error comes from short jumps (RMSE {} and {} mm against the paper's 10.1 and 16.8 mm{}). The paper's hand motions are not published, so the shapes, not only the numbers, differ (docs/live.md).",
            if reversed {
                ", and their order is the paper's reversed"
            } else {
                ""
            },
            smooth.peak,
            step.peak,
            num(Some(smooth.rmse), 1),
            num(Some(step.rmse), 1),
            if reversed {
                "; here the smooth one is the harder"
            } else {
                ""
            },
        );
    }
    // 5. gains and the feedback map
    let _ = writeln!(
        b,
        "- **Gains and feedback map.** The paper ran K_P = 2, K_I = 5 with M = C S_z B S_u⁻¹ taken literally. On the simulator that literal M is about 100× smaller than the static map's pressure-to-tip Jacobian, so M⁺ saturates every command (column \"literal `paper` map\" of Table II); softctl's default M is that Jacobian at the feedforward pressure (docs/feedback.md), and its default gains are chosen on the learned model by `softctl identify` (least worst ratio to each task's best predicted RMSE, predicted stable with a ×1.5 gain margin) and refined on the model for each trajectory (docs/stability.md). The paper's gains are run beside them (column \"paper's gains (2, 5)\")."
    );
    // 6. the static map's z axis
    let z = |d: &str| ident.file.report.static_rmse.get(d).map(|e| e.z);
    let _ = writeln!(
        b,
        "- **Table I splits its error differently between the axes** ([Table I](#table1)). The totals are close, but the simulated z error is {} mm at d = 1 and {} mm at d = 4 against the paper's 17.37 and 5.62 mm: the rig's z error stays near 5.6 mm from d = 2 on, a floor the simulated actuator does not have, and its x and y errors make up the difference.",
        num(z("1"), 2),
        num(z("4"), 2)
    );
    if !ctx.ground_truth {
        let _ = writeln!(
            b,
            "- **This plant has no ground truth**: every column that scores against the noise-free tip says n/a."
        );
    }
    Section::new(
        "differences",
        "Where the simulation differs from the paper",
        b,
    )
}

/// The raw data: every CSV log beside the report, linked.
fn files_section(ctx: &Ctx) -> Result<Section> {
    let mut b = String::from(
        "Every number above comes from these files (paths relative to this page). Logs are CSV with a header row; the dataset layout is that of docs/conventions.md, run logs are `softctl track`'s (docs/tracking.md).\n\n",
    );
    let mut t = Table::new(&["file", "what"], 2);
    t.row([
        "[summary.json](summary.json)".into(),
        "every number of every table, with the paper's and Δ".into(),
    ]);
    t.row([
        "[data/staircase.csv](data/staircase.csv)".into(),
        "the staircase training record (+ `.meta.json`: plant, seed, excitation)".into(),
    ]);
    t.row([
        "[model.json](model.json)".into(),
        "the identified model (docs/model-file.md)".into(),
    ]);
    t.row([
        "[stability/screening.csv](stability/screening.csv)".into(),
        "every screened gain set: magnitudes, ρ(A_aug), predicted and observed regime".into(),
    ]);
    t.row([
        "[stability/screening.json](stability/screening.json)".into(),
        "the same with the full gain matrices".into(),
    ]);
    let mut dirs: Vec<String> = std::fs::read_dir(&ctx.runs)
        .with_context(|| format!("cannot list {}", ctx.runs.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("log.csv").exists())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    dirs.sort();
    for d in &dirs {
        t.row([
            format!("[runs/{d}/log.csv](runs/{d}/log.csv)"),
            format!("run log (+ [summary.json](runs/{d}/summary.json))"),
        ]);
    }
    let _ = writeln!(b, "{t}");
    Ok(Section::new("files", "Raw data", b))
}
