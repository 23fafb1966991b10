//! `softctl study`: softctl out of the box on many plants — the zoo of plants of other
//! structure and fabricated units of the simulator — as a new user runs it: collect 500 s →
//! identify → track with no gains given. Optionally a brute-force grid of diagonal PI gains
//! per plant (the best a hand-tuner could find) and the validation of the stability
//! prediction with random diagonal gain sets (docs/zoo.md, docs/stability.md).
//!
//! Per plant it records: the chosen residual history and gains; the PI's RMSE on the helix
//! at 10 mm/s and the lemniscate at 100 mm/s (and whether a guard tripped); feedforward
//! alone on the lemniscate at 100 mm/s (it must never trip); the MPC at 100 mm/s beside the
//! PI; with `--grid`, the grid's best per task and the ratio; with `--validate N`, the
//! confusion matrix of N random diagonal sets, a set counting as predicted stable when it
//! is with the default gain margin.

use crate::observe::Observer;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use softctl_core::analysis::outcome::Observed;
use softctl_core::analysis::stability::Regime;
use softctl_core::analysis::tuning::DEFAULT_GAIN_MARGIN;
use softctl_core::control::feedback::FeedbackMap;

use crate::gains::GainSpec;
use crate::plant_spec::PlantSpec;
use crate::track::{self, ControllerArg, ModeArg};

/// Arguments of `softctl study`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct StudySpec {
    /// Plants, comma separated (`sim`, `zoo:NAME`, `exec:…`; default: the seven zoo
    /// members and the nominal simulator).
    #[cfg_attr(feature = "clap", arg(long))]
    pub plants: Option<String>,
    /// Fabricated simulator units 1..=N added to the plants.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub units: u64,
    /// Seconds of staircase per plant.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 500.0))]
    pub seconds: f64,
    /// Also run the brute-force grid of diagonal PI gains (7 × 7) on both tasks.
    #[cfg_attr(feature = "clap", arg(long))]
    pub grid: bool,
    /// Also validate the stability prediction with this many random diagonal gain sets.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub validate: usize,
    /// Only the PI runs (helix 10, lemniscate 100, feedforward alone): no MPC.
    #[cfg_attr(feature = "clap", arg(long))]
    pub light: bool,
    /// Output folder: study.json and study.md, one subfolder per plant.
    #[cfg_attr(feature = "clap", arg(long))]
    pub out: PathBuf,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`StudySpec { field: …, ..Default::default() }`).
impl Default for StudySpec {
    fn default() -> Self {
        Self {
            plants: None,
            units: 0,
            seconds: 500.0,
            grid: false,
            validate: 0,
            light: false,
            out: PathBuf::new(),
        }
    }
}

/// One tracking result.
#[derive(Debug, Clone, Serialize)]
pub struct Run {
    /// RMSE, mm (up to the trip when one stopped the run).
    pub rmse: f64,
    /// The trip code, if a guard or the supervisor stopped the run.
    pub trip: Option<String>,
}

/// The grid's best on one task.
#[derive(Debug, Clone, Serialize)]
pub struct GridBest {
    /// The best RMSE of a run that did not trip, mm.
    pub rmse: f64,
    /// Its gains (K_P, K_I).
    pub gains: (f64, f64),
    /// Out-of-the-box RMSE / best.
    pub ratio: f64,
}

/// The validation of the stability prediction on one plant.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Validation {
    /// Sets run.
    pub sets: usize,
    /// Predicted stable with the default gain margin, and converged.
    pub stable_converging: usize,
    /// Predicted stable with the margin, and oscillated or diverged.
    pub stable_not: usize,
    /// Predicted unstable, and converged.
    pub unstable_converging: usize,
    /// Predicted unstable, and oscillated or diverged.
    pub unstable_not: usize,
    /// Predicted stable without the margin or marginal (not scored), by outcome:
    /// converging, oscillating, diverging.
    pub unscored: [usize; 3],
}

/// Everything measured on one plant.
#[derive(Debug, Clone, Serialize)]
pub struct PlantResult {
    /// The plant.
    pub plant: String,
    /// The residual history chosen.
    pub history: usize,
    /// The model's default gains (K_P, K_I), diagonal means.
    pub gains: (f64, f64),
    /// Their predicted ρ(A_aug) and gain margin.
    pub rho: f64,
    /// Gain margin.
    pub gain_margin: Option<f64>,
    /// PI, helix 10 mm/s.
    pub helix_10: Run,
    /// PI, lemniscate 100 mm/s.
    pub lemniscate_100: Run,
    /// Feedforward alone, lemniscate 100 mm/s.
    pub ff_lemniscate_100: Run,
    /// PI, helix 100 mm/s (not with `--light`).
    pub helix_100: Option<Run>,
    /// MPC, helix 100 mm/s (not with `--light`).
    pub mpc_helix_100: Option<Run>,
    /// MPC, lemniscate 100 mm/s (not with `--light`).
    pub mpc_lemniscate_100: Option<Run>,
    /// The grid's best on helix 10 and lemniscate 100 (with `--grid`).
    pub grid: Option<(GridBest, GridBest)>,
    /// The validation (with `--validate`).
    pub validation: Option<Validation>,
    /// Seconds of wall time for this plant.
    pub seconds: f64,
}

/// The grid of `--grid`.
pub const GRID_KP: [f64; 7] = [0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2];
/// The grid of `--grid`, 1/s.
pub const GRID_KI: [f64; 7] = [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0];

fn run_track(a: &track::TrackSpec, observer: &dyn Observer) -> Result<Run> {
    let (s, _) = track::track_with_trips(a, observer)?;
    Ok(Run {
        rmse: s.rmse_mm,
        trip: s.trip.and_then(|t| t["code"].as_str().map(str::to_owned)),
    })
}

/// The study of one plant; remarks of its identification and runs go to `observer`.
pub fn plant(
    args: &StudySpec,
    plant: &str,
    dir: &std::path::Path,
    observer: &dyn Observer,
) -> Result<PlantResult> {
    let started = std::time::Instant::now();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // `sim:N` is the simulator's fabricated unit N
    let plant_args = match plant.strip_prefix("sim:") {
        Some(u) => PlantSpec {
            plant: "sim".into(),
            unit: u
                .parse()
                .with_context(|| format!("`{plant}`: not a unit number"))?,
            ..PlantSpec::default()
        },
        None => PlantSpec {
            plant: plant.into(),
            ..PlantSpec::default()
        },
    };
    let data = dir.join("data.csv");
    crate::collect::collect_with(
        &crate::collect::CollectSpec {
            plant: plant_args.clone(),
            seed: 0,
            seconds: args.seconds,
            hold: 3.0,
            p_max: None,
            out: data.clone(),
            quiet: true,
            ..Default::default()
        },
        &crate::observe::Silent,
    )?;
    let model = dir.join("model.json");
    let (_, file) = crate::identify::identify_file(
        &crate::identify::IdentifySpec {
            data: vec![data],
            out: model.clone(),
            degree: 2,
            history: crate::identify::HistoryArg::Auto,
            lambda: 1e-4,
            edmd_lambda: 1e-4,
            holdout: 0.2,
            folds: 5,
            json: false,
            ..Default::default()
        },
        observer,
    )?;
    let c = file
        .controller
        .as_ref()
        .context("identify chose no default controller")?;
    let base = track::TrackSpec {
        model: model.clone(),
        plant: plant_args.clone(),
        seed: 1,
        trajectory: String::new(),
        speed: 10.0,
        controller: ControllerArg::Pi,
        mpc: track::MpcSpec::default(),
        mode: ModeArg::FfFb,
        gains: GainSpec::default(),
        feedback_map: track::MapArg::Jacobian,
        inversion: track::InversionArg::Offline,
        plain_pi: false,
        duration: None,
        out: PathBuf::new(),
        json: false,
        no_guard: false,
        obstacle: None,
        obstacle_distance: track::ObstacleDistanceArg::Reference,
        realtime: false,
        spin_us: 500,
    };
    let with = |name: &str, traj: &str, speed: f64, f: &dyn Fn(&mut track::TrackSpec)| {
        let mut a = base.clone();
        a.trajectory = traj.into();
        a.speed = speed;
        a.out = dir.join(name);
        f(&mut a);
        run_track(&a, observer)
    };
    let helix_10 = with("helix_10", "helix", 10.0, &|_| {})?;
    let lemniscate_100 = with("lemniscate_100", "lemniscate", 100.0, &|_| {})?;
    let ff_lemniscate_100 = with("ff_lemniscate_100", "lemniscate", 100.0, &|a| {
        a.mode = ModeArg::Ff;
    })?;
    let mpc = |a: &mut track::TrackSpec| a.controller = ControllerArg::Mpc;
    let (helix_100, mpc_helix_100, mpc_lemniscate_100) = if args.light {
        (None, None, None)
    } else {
        (
            Some(with("helix_100", "helix", 100.0, &|_| {})?),
            Some(with("mpc_helix_100", "helix", 100.0, &mpc)?),
            Some(with("mpc_lemniscate_100", "lemniscate", 100.0, &mpc)?),
        )
    };
    let grid = if args.grid {
        let mut best = [(f64::INFINITY, (0.0, 0.0)); 2];
        for (t, (traj, speed)) in [("helix", 10.0), ("lemniscate", 100.0)].iter().enumerate() {
            for kp in GRID_KP {
                for ki in GRID_KI {
                    let r = with("grid", traj, *speed, &|a| {
                        a.gains = GainSpec {
                            allow_unstable: true,
                            ..GainSpec::diagonal(kp, ki)
                        };
                    })?;
                    if r.trip.is_none() && r.rmse < best[t].0 {
                        best[t] = (r.rmse, (kp, ki));
                    }
                }
            }
        }
        let _ = std::fs::remove_dir_all(dir.join("grid"));
        let gb = |(rmse, gains): (f64, (f64, f64)), oob: &Run| GridBest {
            rmse,
            gains,
            ratio: oob.rmse / rmse,
        };
        Some((gb(best[0], &helix_10), gb(best[1], &lemniscate_100)))
    } else {
        None
    };
    let validation = if args.validate > 0 {
        Some(validate(&model, &plant_args, args.validate)?)
    } else {
        None
    };
    Ok(PlantResult {
        plant: plant.into(),
        history: file.residual.history,
        gains: (c.gains.k_p[(0, 0)], c.gains.k_i[(0, 0)]),
        rho: c.rho,
        gain_margin: c.gain_margin,
        helix_10,
        lemniscate_100,
        ff_lemniscate_100,
        helix_100,
        mpc_helix_100,
        mpc_lemniscate_100,
        grid,
        validation,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// `n` random diagonal sets (K_P 0.05-5, K_I 0.1-40 1/s, log-uniform), predicted and run on
/// the 0.1 Hz circle for 30 s each.
fn validate(model: &std::path::Path, plant: &PlantSpec, n: usize) -> Result<Validation> {
    let m = crate::model_io::read_model(model)?;
    let points = crate::stability::operating_points(&m, None)?;
    let sets = crate::stability::draw(n, (0.05, 5.0), (0.1, 40.0), 0.0, 7);
    let mut screened =
        crate::stability::screen(&m, FeedbackMap::Jacobian, &points, &sets, 0.02, true)?;
    crate::stability::validate(
        &m,
        FeedbackMap::Jacobian,
        plant,
        &mut screened,
        30.0,
        7,
        crate::stability::jobs_for(plant),
        &crate::observe::Silent,
    )?;
    let mut v = Validation {
        sets: screened.len(),
        ..Validation::default()
    };
    for s in &screened {
        let Some(o) = &s.observed else { continue };
        let converged = o.observed == Observed::Converging;
        let robust =
            s.predicted == Regime::Stable && s.gain_margin.is_none_or(|g| g >= DEFAULT_GAIN_MARGIN);
        match (robust, s.predicted, converged) {
            (true, _, true) => v.stable_converging += 1,
            (true, _, false) => v.stable_not += 1,
            (false, Regime::Unstable, true) => v.unstable_converging += 1,
            (false, Regime::Unstable, false) => v.unstable_not += 1,
            (false, _, _) => {
                v.unscored[match o.observed {
                    Observed::Converging => 0,
                    Observed::Oscillating => 1,
                    Observed::Diverging => 2,
                }] += 1;
            }
        }
    }
    Ok(v)
}

fn cell(r: &Run) -> String {
    match &r.trip {
        Some(code) => format!("trip:{code} ({:.2})", r.rmse),
        None => format!("{:.2}", r.rmse),
    }
}

fn cell_opt(r: &Option<Run>) -> String {
    r.as_ref().map_or("–".into(), cell)
}

/// The study as a Markdown table (the MPC and grid columns only when they were run).
pub fn markdown(results: &[PlantResult]) -> String {
    let mut s = String::new();
    let mpc = results.iter().any(|r| r.mpc_lemniscate_100.is_some());
    let grid = results.iter().any(|r| r.grid.is_some());
    let _ = write!(
        s,
        "| plant | t_r | K_P, K_I (ρ, margin) | helix 10 | lemniscate 100 | FF lemniscate 100 |"
    );
    if mpc {
        let _ = write!(s, " MPC helix / lemniscate 100 (PI) |");
    }
    if grid {
        let _ = write!(s, " grid best helix 10 / lemniscate 100 (ratio) |");
    }
    let _ = writeln!(
        s,
        "\n|---|---:|---|---:|---:|---:|{}{}",
        if mpc { "---|" } else { "" },
        if grid { "---|" } else { "" }
    );
    for r in results {
        let _ = write!(
            s,
            "| {} | {} | {:.3}, {:.2} ({:.3}, ×{}) | {} | {} | {} |",
            r.plant,
            r.history,
            r.gains.0,
            r.gains.1,
            r.rho,
            r.gain_margin.map_or("–".into(), |g| format!("{g:.2}")),
            cell(&r.helix_10),
            cell(&r.lemniscate_100),
            cell(&r.ff_lemniscate_100),
        );
        if mpc {
            let _ = write!(
                s,
                " {} / {} ({} / {}) |",
                cell_opt(&r.mpc_helix_100),
                cell_opt(&r.mpc_lemniscate_100),
                cell_opt(&r.helix_100),
                cell(&r.lemniscate_100),
            );
        }
        if grid {
            let g = r.grid.as_ref().map_or("–".into(), |(h, l)| {
                format!(
                    "{:.2} at ({}, {}) ({:.2}×) / {:.2} at ({}, {}) ({:.2}×)",
                    h.rmse, h.gains.0, h.gains.1, h.ratio, l.rmse, l.gains.0, l.gains.1, l.ratio
                )
            });
            let _ = write!(s, " {g} |");
        }
        s.push('\n');
    }
    if results.iter().any(|r| r.validation.is_some()) {
        let _ = writeln!(
            s,
            "\n| plant | sets | predicted stable (×{DEFAULT_GAIN_MARGIN} margin): converged / not | predicted unstable: converged / not | not scored (converged, oscillating, diverging) |\n|---|---:|---|---|---|"
        );
        for r in results {
            if let Some(v) = &r.validation {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} / {} | {} / {} | {:?} |",
                    r.plant,
                    v.sets,
                    v.stable_converging,
                    v.stable_not,
                    v.unstable_converging,
                    v.unstable_not,
                    v.unscored
                );
            }
        }
    }
    s
}

/// What `softctl study` measured.
#[derive(Debug, Clone)]
pub struct Study {
    /// Per plant, in order (also `study.json`).
    pub results: Vec<PlantResult>,
    /// [`markdown`] of the results (also `study.md`).
    pub markdown: String,
}

/// `softctl study`: every plant in turn, `study.json` rewritten after each, `study.md` at
/// the end; progress and remarks to `observer`.
pub fn study(args: &StudySpec, observer: &dyn Observer) -> Result<Study> {
    if !(args.seconds.is_finite() && (60.0..=3600.0).contains(&args.seconds)) {
        bail!(
            "--seconds must be within 60 to 3600 s, got {}",
            args.seconds
        );
    }
    if args.units > 100 || args.validate > 1000 {
        bail!("--units is at most 100 and --validate at most 1000");
    }
    let mut plants: Vec<String> = match &args.plants {
        Some(list) => list.split(',').map(|p| p.trim().to_owned()).collect(),
        None => softctl_sim::zoo::NAMES
            .iter()
            .map(|n| format!("zoo:{n}"))
            .chain(std::iter::once("sim".to_owned()))
            .collect(),
    };
    plants.extend((1..=args.units).map(|u| format!("sim:{u}")));
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let bar = observer.begin("study", plants.len() as u64);
    let mut results = Vec::new();
    for p in &plants {
        bar.set_message(p);
        let dir = args.out.join(p.replace([':', '/'], "_"));
        let r = plant(args, p, &dir, observer).with_context(|| format!("plant {p}"))?;
        results.push(r);
        bar.inc(1);
        std::fs::write(
            args.out.join("study.json"),
            serde_json::to_string_pretty(&results)? + "\n",
        )?;
    }
    drop(bar);
    let md = markdown(&results);
    std::fs::write(args.out.join("study.md"), &md)?;
    Ok(Study {
        results,
        markdown: md,
    })
}
