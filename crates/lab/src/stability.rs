//! `softctl stability`: ρ(A_aug) of the learned closed loop for given gains, its
//! eigenvalues and gain margin; random gain screening; and the validation of the
//! predictions on the plant (Section IV-C, Fig. 11, the appendix of Kumar & Barth).

use crate::observe::{Observer, Progress};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use softctl_core::analysis::outcome::{Observation, Observed, observe};
use softctl_core::analysis::stability::{LoopPoint, Regime, draw_gains};
use softctl_core::control::controller::{Controller, ControllerConfig, FeedforwardSolver};
use softctl_core::control::feedback::{FeedbackMap, Gains};
use softctl_core::control::inversion::{OfflineInverter, Precomputed};
use softctl_core::model::LearnedModel;
use softctl_core::reference::trajectory::Trajectory;
use softctl_core::runtime::closed_loop::{DivergenceGuard, LogRow, run_guarded};

use crate::model_io::read_model;
use crate::plant_spec::{self, PlantSpec};
use crate::plot::{Chart, Series, chart};
use crate::track::MapArg;

/// Arguments of `softctl stability`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct StabilitySpec {
    /// Model file from `softctl identify`.
    #[cfg_attr(feature = "clap", arg(long))]
    pub model: PathBuf,
    /// Proportional gain (K_P = kp·I; default: the model's gains); with --screen, the
    /// dominant magnitude.
    #[cfg_attr(feature = "clap", arg(long, allow_negative_numbers = true))]
    pub kp: Option<f64>,
    /// Integral gain (K_I = ki·I), 1/s (default: the model's); with --screen, the dominant
    /// magnitude.
    #[cfg_attr(feature = "clap", arg(long, allow_negative_numbers = true))]
    pub ki: Option<f64>,
    /// Full 3 × 3 gains from a JSON file `{"kp": [[…],[…],[…]], "ki": [[…],[…],[…]]}`
    /// (rows), instead of --kp/--ki.
    #[cfg_attr(feature = "clap", arg(long, conflicts_with_all = ["kp", "ki"]))]
    pub gains: Option<PathBuf>,
    /// Feedback map of the loop analysed.
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "jacobian"))]
    pub feedback_map: MapArg,
    /// Operating point: a tip position `x,y,z` (mm), linearised at its feedforward
    /// pressure. Default: the worst of 12 points along the 0.1 Hz circle of Section IV-C.
    #[cfg_attr(feature = "clap", arg(long))]
    pub at: Option<String>,
    /// Half-width of the marginal band around ρ = 1.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0.02))]
    pub band: f64,
    /// Screen this many random gain sets `K = k (I + σN)` (Section IV-C).
    #[cfg_attr(feature = "clap", arg(long))]
    pub screen: Option<usize>,
    /// Dominant magnitudes drawn log-uniformly over `lo:hi` for K_P (default: --kp only).
    #[cfg_attr(feature = "clap", arg(long))]
    pub kp_range: Option<String>,
    /// Dominant magnitudes drawn log-uniformly over `lo:hi` for K_I (default: --ki only).
    #[cfg_attr(feature = "clap", arg(long))]
    pub ki_range: Option<String>,
    /// Relative spread σ of the random perturbation.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0.25))]
    pub spread: f64,
    /// Seed of the gain draws (and the first plant noise seed with --validate).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub seed: u64,
    /// Run every screened set on the plant (0.1 Hz circle) and compare.
    #[cfg_attr(feature = "clap", arg(long, requires = "screen"))]
    pub validate: bool,
    /// The plant and its supervisor (`--plant`, `--unit`, …).
    #[cfg_attr(feature = "clap", command(flatten))]
    pub plant: PlantSpec,
    /// Seconds each validation run lasts (diverging runs stop early).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 30.0))]
    pub duration: f64,
    /// Output folder for screening/validation results and figures.
    #[cfg_attr(feature = "clap", arg(long))]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[cfg_attr(feature = "clap", arg(long))]
    pub json: bool,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`StabilitySpec { field: …, ..Default::default() }`).
impl Default for StabilitySpec {
    fn default() -> Self {
        Self {
            model: PathBuf::new(),
            kp: None,
            ki: None,
            gains: None,
            feedback_map: MapArg::Jacobian,
            at: None,
            band: 0.02,
            screen: None,
            kp_range: None,
            ki_range: None,
            spread: 0.25,
            seed: 0,
            validate: false,
            plant: PlantSpec::default(),
            duration: 30.0,
            out: None,
            json: false,
        }
    }
}

pub use crate::gains::GainsFile;

fn parse_point(s: &str) -> Result<Vector3<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--at `{s}`: expected x,y,z in mm"))?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        bail!("--at `{s}`: expected three finite numbers x,y,z in mm");
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

fn parse_range(s: &str, name: &str) -> Result<(f64, f64)> {
    let (a, b) = s
        .split_once(':')
        .with_context(|| format!("--{name} `{s}`: expected lo:hi"))?;
    let (lo, hi): (f64, f64) = (
        a.trim()
            .parse()
            .with_context(|| format!("--{name} `{s}`: lo is not a number"))?,
        b.trim()
            .parse()
            .with_context(|| format!("--{name} `{s}`: hi is not a number"))?,
    );
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
        bail!("--{name} `{s}`: need 0 < lo ≤ hi");
    }
    Ok((lo, hi))
}

/// An operating point: a tip position and its feedforward pressure.
#[derive(Debug, Clone, Serialize)]
pub struct Operating {
    /// Tip, mm.
    pub tip: [f64; 3],
    /// Feedforward pressure, kPa.
    pub pressure: Vec<f64>,
}

/// The 0.1 Hz circle of the validation, sized for `model`, from `rest`.
pub fn validation_circle(model: &LearnedModel, rest: Vector3<f64>) -> Result<Trajectory> {
    Ok(Trajectory::circle(&model.workspace, rest, 0.1)?)
}

/// Operating points: `at` alone, or 12 points along one turn of the validation circle.
pub fn operating_points(model: &LearnedModel, at: Option<Vector3<f64>>) -> Result<Vec<Operating>> {
    let tips: Vec<Vector3<f64>> = match at {
        Some(p) => vec![p],
        None => {
            let c = validation_circle(model, model.rest)?;
            (0..12)
                .map(|i| c.position(c.tracking_start() + f64::from(i) * 10.0 / 12.0))
                .collect()
        }
    };
    let mut solver = OfflineInverter::default();
    Ok(tips
        .iter()
        .map(|t| {
            let p = solver.solve(&model.map, t);
            Operating {
                tip: [t.x, t.y, t.z],
                pressure: p.as_slice().to_vec(),
            }
        })
        .collect())
}

/// The analysis of one gain set over the operating points: the worst one decides.
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    /// ρ(A_aug) at the worst operating point.
    pub rho_a_aug: f64,
    /// Regime predicted.
    pub regime: Regime,
    /// ρ at every operating point, in order.
    pub rho_per_point: Vec<f64>,
    /// The worst point.
    pub worst: Operating,
    /// Gain margin: the largest factor on both gains keeping ρ < 1 at every point
    /// (`null`: none found up to 1024).
    pub gain_margin: Option<f64>,
}

fn loop_point<'a>(model: &'a LearnedModel, map: FeedbackMap, op: &Operating) -> LoopPoint<'a> {
    // the operating pressures come from this model's inversion: its chamber count
    let p = softctl_core::Pressures::from_slice(&op.pressure)
        .unwrap_or_else(|_| softctl_core::Pressures::zeros(model.map.channels()));
    LoopPoint::at_pressure(model, map, &p)
}

/// The worse of two regimes (unstable over marginal over stable).
fn worse(a: Regime, b: Regime) -> Regime {
    let rank = |r: Regime| match r {
        Regime::Stable => 0,
        Regime::Marginal => 1,
        Regime::Unstable => 2,
    };
    if rank(b) > rank(a) { b } else { a }
}

/// ρ of `gains` at every point; the worst decides (the regime: the worst point's, with
/// slow real modes near 1 counted stable, `Regime::classify`).
pub fn analyse(
    model: &LearnedModel,
    map: FeedbackMap,
    points: &[Operating],
    gains: &Gains,
    band: f64,
    with_margin: bool,
) -> Result<Analysis> {
    let mut rho = Vec::with_capacity(points.len());
    let mut regime = Regime::Stable;
    for op in points {
        let (r, slow) = loop_point(model, map, op).rho_and_slow(gains, band)?;
        rho.push(r);
        regime = worse(regime, Regime::classify(r, slow, band));
    }
    let (worst_i, &worst) = rho
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .context("no operating point")?;
    let gain_margin = if with_margin {
        let mut m: Option<f64> = None;
        for op in points {
            if let Some(g) = loop_point(model, map, op).gain_margin(gains)? {
                m = Some(m.map_or(g, |x| x.min(g)));
            }
        }
        m
    } else {
        None
    };
    Ok(Analysis {
        rho_a_aug: worst,
        regime,
        rho_per_point: rho.clone(),
        worst: points[worst_i].clone(),
        gain_margin,
    })
}

/// One screened gain set.
#[derive(Debug, Clone, Serialize)]
pub struct Screened {
    /// Index in the draw.
    pub index: usize,
    /// Dominant K_P magnitude.
    pub kp_mag: f64,
    /// Dominant K_I magnitude.
    pub ki_mag: f64,
    /// The gains.
    pub gains: GainsFile,
    /// Worst ρ(A_aug) over the operating points.
    #[serde(rename = "rho_A_aug")]
    pub rho_a_aug: f64,
    /// Predicted regime.
    pub predicted: Regime,
    /// The smallest gain margin over the operating points (computed when asked, for
    /// screens of at most [`MARGIN_SCREEN_LIMIT`] sets: `stability --validate`, `study`;
    /// `None` otherwise or when no bound was found up to ×1024).
    pub gain_margin: Option<f64>,
    /// What the plant did (with --validate).
    pub observed: Option<Observation>,
}

/// Screens up to this many sets also get their gain margin (about 0.1 s per set on two
/// cores).
pub const MARGIN_SCREEN_LIMIT: usize = 2000;

/// Draws `n` gain sets: magnitudes log-uniform over the ranges, then `K = k (I + σN)`.
pub fn draw(
    n: usize,
    kp: (f64, f64),
    ki: (f64, f64),
    spread: f64,
    seed: u64,
) -> Vec<(f64, f64, Gains)> {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let log_uniform = |(lo, hi): (f64, f64), rng: &mut ChaCha8Rng| {
        if hi > lo {
            (lo.ln() + rng.random::<f64>() * (hi.ln() - lo.ln())).exp()
        } else {
            lo
        }
    };
    (0..n)
        .map(|_| {
            let a = log_uniform(kp, &mut rng);
            let b = log_uniform(ki, &mut rng);
            (a, b, draw_gains(&mut rng, a, b, spread))
        })
        .collect()
}

/// Screens gain sets: worst ρ over the points for each, in parallel over the cores.
pub fn screen(
    model: &LearnedModel,
    map: FeedbackMap,
    points: &[Operating],
    sets: &[(f64, f64, Gains)],
    band: f64,
    with_margins: bool,
) -> Result<Vec<Screened>> {
    let gains: Vec<Gains> = sets.iter().map(|s| s.2).collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut worst = vec![0.0f64; sets.len()];
    let mut regimes = vec![Regime::Stable; sets.len()];
    let loops: Vec<_> = points.iter().map(|op| loop_point(model, map, op)).collect();
    for lp in &loops {
        for ((w, reg), r) in worst
            .iter_mut()
            .zip(regimes.iter_mut())
            .zip(lp.rho_and_slow_many(&gains, band, threads))
        {
            let (rho, slow) = r?;
            *w = w.max(rho);
            *reg = worse(*reg, Regime::classify(rho, slow, band));
        }
    }
    let margins: Vec<Option<f64>> = if with_margins && sets.len() <= MARGIN_SCREEN_LIMIT {
        let chunk = gains.len().div_ceil(threads).max(1);
        let loops = &loops;
        std::thread::scope(|scope| {
            let handles: Vec<_> = gains
                .chunks(chunk)
                .map(|part| {
                    scope.spawn(move || {
                        part.iter()
                            .map(|g| {
                                let mut m: Option<f64> = None;
                                for lp in loops {
                                    if let Ok(Some(v)) = lp.gain_margin(g) {
                                        m = Some(m.map_or(v, |x: f64| x.min(v)));
                                    }
                                }
                                m
                            })
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_default())
                .collect()
        })
    } else {
        vec![None; sets.len()]
    };
    Ok(sets
        .iter()
        .zip(worst)
        .zip(margins)
        .zip(regimes)
        .enumerate()
        .map(
            |(index, ((((kp_mag, ki_mag, g), rho), gain_margin), predicted))| Screened {
                gain_margin,
                index,
                kp_mag: *kp_mag,
                ki_mag: *ki_mag,
                gains: GainsFile::from(g),
                rho_a_aug: rho,
                predicted,
                observed: None,
            },
        )
        .collect())
}

/// The error history of one validation run, for Fig. 11.
#[derive(Debug, Clone)]
pub struct History {
    /// (t, ‖e‖) pairs, s and mm.
    pub error: Vec<(f64, f64)>,
    /// (t, x, y) of the tip, mm.
    pub tip: Vec<(f64, f64, f64)>,
    /// (t, x, y) of the reference, mm.
    pub reference: Vec<(f64, f64, f64)>,
}

/// The period of the validation circle (0.1 Hz), the window its error is classified over, s.
pub const CLASSIFY_PERIOD_S: f64 = 10.0;

/// Runs every screened set on the plant: the 0.1 Hz circle for `duration` s, FF+FB with
/// the set's gains, the standard divergence guard (vent and stop), and classifies
/// the error history. Noise seed `seed + index`. Up to `jobs` runs at once (each on its
/// own plant: use 1 for an exec plant that is one rig, [`jobs_for`]). Returns the
/// histories in order.
#[allow(clippy::too_many_arguments)]
pub fn validate(
    model: &LearnedModel,
    map: FeedbackMap,
    plant: &PlantSpec,
    sets: &mut [Screened],
    duration: f64,
    seed: u64,
    jobs: usize,
    bar: &dyn Progress,
) -> Result<Vec<History>> {
    // the length of each run, before the plant is opened: bounded, and long enough to
    // classify (one full period of the circle after its approach from the rest pose)
    let settle = validation_circle(model, model.rest)?.tracking_start();
    let needed = settle + CLASSIFY_PERIOD_S;
    if !(duration.is_finite() && duration >= needed) {
        bail!(
            "a validation run of {duration} s (--duration) ends before one {CLASSIFY_PERIOD_S} s period of the circle after its approach ({settle:.1} s) is observed: nothing would be classified; give at least {:.0} s",
            needed.ceil()
        );
    }
    crate::limits::run_length("a validation run (--duration)", duration, model.dt)?;
    // the reference and its feedforward are the same for every run: solve eq. (6) once
    let (mut probe, _) = plant_spec::open(plant, seed)?;
    let dt = probe.dt();
    let p_max = probe.p_max().min(model.p_max);
    let rest = probe
        .info()
        .initial
        .tip
        .unwrap_or_else(|| model.map.predict(&Vector3::zeros()));
    let _ = probe.stop();
    drop(probe);
    let circle = validation_circle(model, rest)?;
    let steps = (duration / dt).ceil() as usize;
    let refs: Vec<Vector3<f64>> = (0..steps)
        .map(|k| model.workspace.project(&circle.position(k as f64 * dt)))
        .collect();
    let ff = Precomputed::new(&model.map, &refs, OfflineInverter::default());
    let settle_from = circle.tracking_start();
    let next = AtomicUsize::new(0);
    let threads = jobs.max(1);
    let results: Vec<Result<(usize, Observation, History)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads.min(sets.len()).max(1))
            .map(|_| {
                let ff = ff.clone();
                let (next, refs, sets) = (&next, &refs, &*sets);
                scope.spawn(move || {
                    let mut out = Vec::new();
                    loop {
                        // a signal ends the batch (the run in progress has tripped on it)
                        if crate::stop::pending().is_some() {
                            break;
                        }
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(set) = sets.get(i) else { break };
                        out.push(
                            run_one(
                                model,
                                map,
                                plant,
                                &set.gains.to_gains(),
                                ff.clone(),
                                refs,
                                seed.wrapping_add(i as u64),
                                p_max,
                                settle_from,
                            )
                            .map(|(o, h)| (i, o, h)),
                        );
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
        bail!(
            "validation stopped by {}: {reason}, the plant vented",
            crate::stop::name(reason)
        );
    }
    let mut histories: Vec<Option<History>> = vec![None; sets.len()];
    for r in results {
        let (i, o, h) = r?;
        sets[i].observed = Some(o);
        histories[i] = Some(h);
    }
    histories
        .into_iter()
        .enumerate()
        .map(|(i, h)| h.with_context(|| format!("validation run {i} did not finish")))
        .collect()
}

/// How many closed-loop runs may share the plant at once: one per core on the built-in
/// simulator and the zoo (each run has its own instance), one on an exec plant (which may
/// be a single rig behind a bridge).
pub fn jobs_for(plant: &PlantSpec) -> usize {
    if plant.plant == "sim" || plant.plant.starts_with("zoo:") {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        1
    }
}

#[allow(clippy::too_many_arguments)]
fn run_one(
    model: &LearnedModel,
    map: FeedbackMap,
    plant_args: &PlantSpec,
    gains: &Gains,
    ff: Precomputed<OfflineInverter>,
    refs: &[Vector3<f64>],
    seed: u64,
    p_max: f64,
    settle_from: f64,
) -> Result<(Observation, History)> {
    let (mut plant, _) = plant_spec::open(plant_args, seed)?;
    let config = ControllerConfig {
        feedback_map: map,
        gains: Some(*gains),
        p_max: Some(p_max),
        ..ControllerConfig::default()
    };
    let mut c = Controller::new(
        config,
        model.map.clone(),
        model.residual.feedback_map_paper(),
        ff,
    )?;
    let dt = plant.dt();
    let mut guard = DivergenceGuard::for_workspace(&model.workspace, dt);
    let mut rows: Vec<LogRow> = Vec::with_capacity(refs.len());
    let reference = |t: f64| {
        let k = ((t / dt).round() as usize).min(refs.len() - 1);
        refs[k]
    };
    let summary = run_guarded(
        &mut *plant,
        &mut c,
        &reference,
        refs.len(),
        0.0,
        None,
        &mut |row: &LogRow| -> std::io::Result<()> {
            rows.push(*row);
            Ok(())
        },
        Some(&mut guard),
    )?;
    let _ = plant.stop();
    // a run a signal stopped is no observation of the gains
    crate::stop::stop_if_requested()?;
    let errors: Vec<Option<Vector3<f64>>> = rows
        .iter()
        .map(|r| r.tip.map(|p| r.reference - p))
        .collect();
    let obs = observe(
        &errors,
        dt,
        settle_from,
        CLASSIFY_PERIOD_S,
        summary.trip.is_some(),
    );
    let history = History {
        error: rows
            .iter()
            .filter_map(|r| r.tip.map(|p| (r.t, (r.reference - p).norm())))
            .collect(),
        tip: rows
            .iter()
            .filter_map(|r| r.tip.map(|p| (r.t, p.x, p.y)))
            .collect(),
        reference: rows
            .iter()
            .map(|r| (r.t, r.reference.x, r.reference.y))
            .collect(),
    };
    Ok((obs, history))
}

/// Predicted × observed counts, over the sets whose prediction is not marginal.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Confusion {
    /// Predicted stable, observed converging.
    pub stable_converging: usize,
    /// Predicted stable, observed oscillating or diverging.
    pub stable_not: usize,
    /// Predicted unstable, observed converging.
    pub unstable_converging: usize,
    /// Predicted unstable, observed oscillating or diverging.
    pub unstable_not: usize,
    /// Marginal predictions (not scored), by what was observed: converging, oscillating,
    /// diverging.
    pub marginal: [usize; 3],
}

impl Confusion {
    /// Counts the validated sets.
    pub fn of(sets: &[Screened]) -> Self {
        let mut c = Self::default();
        for s in sets {
            let Some(o) = &s.observed else { continue };
            let converged = o.observed == Observed::Converging;
            match (s.predicted, converged) {
                (Regime::Stable, true) => c.stable_converging += 1,
                (Regime::Stable, false) => c.stable_not += 1,
                (Regime::Unstable, true) => c.unstable_converging += 1,
                (Regime::Unstable, false) => c.unstable_not += 1,
                (Regime::Marginal, _) => {
                    c.marginal[match o.observed {
                        Observed::Converging => 0,
                        Observed::Oscillating => 1,
                        Observed::Diverging => 2,
                    }] += 1;
                }
            }
        }
        c
    }

    /// Non-marginal sets scored.
    pub fn scored(&self) -> usize {
        self.stable_converging + self.stable_not + self.unstable_converging + self.unstable_not
    }

    /// Fraction of scored sets where prediction and observation agree (0 when none was
    /// scored; [`Confusion::agreement_scored`] tells the two apart).
    pub fn agreement(&self) -> f64 {
        (self.stable_converging + self.unstable_not) as f64 / self.scored().max(1) as f64
    }

    /// [`Confusion::agreement`], or `None` when no set was scored.
    pub fn agreement_scored(&self) -> Option<f64> {
        (self.scored() > 0).then(|| self.agreement())
    }
}

/// One gain set analysed (`stability` without `--screen`; its `--json` object).
#[derive(Debug, Clone, Serialize)]
pub struct Single {
    /// ρ(A_aug) at the worst operating point.
    #[serde(rename = "rho_A_aug")]
    pub rho_a_aug: f64,
    /// Regime predicted.
    pub regime: Regime,
    /// The feedback map analysed (`jacobian`, `paper`).
    pub feedback_map: String,
    /// Gain margin (`null`: none found up to ×1024).
    pub gain_margin: Option<f64>,
    /// Eigenvalues of A_aug at the worst point, `[re, im]`, largest modulus first.
    pub eigenvalues: Vec<[f64; 2]>,
    /// The worst operating point.
    pub operating_point: Operating,
    /// ρ at every operating point, in order.
    pub rho_per_point: Vec<f64>,
    /// The gains analysed.
    pub gains: GainsFile,
}

/// A screen of random gain sets (`stability --screen N`), validated on the plant with
/// `--validate`.
#[derive(Debug, Clone)]
pub struct Screening {
    /// Sets drawn (`N`).
    pub drawn: usize,
    /// The screened sets, with what the plant did after validation.
    pub sets: Vec<Screened>,
    /// Predicted × observed (all zero without validation).
    pub confusion: Confusion,
    /// Whether the sets were run on the plant.
    pub validated: bool,
}

impl Screening {
    /// `screening.json` and `stability --screen --json`: the sets, the confusion matrix and
    /// the agreement.
    pub fn json(&self) -> serde_json::Value {
        screening_json(&self.sets, &self.confusion)
    }
}

/// What `softctl stability` found.
#[derive(Debug, Clone)]
pub enum Stability {
    /// One gain set (no `--screen`).
    Single(Single),
    /// Random gain sets (`--screen`).
    Screen(Screening),
}

/// `softctl stability`: analyses one gain set, or screens random ones (and validates them
/// on the plant, progress to `observer`), writing the results under `--out`.
pub fn stability(args: &StabilitySpec, observer: &dyn Observer) -> Result<Stability> {
    let model = read_model(&args.model)?;
    let map = match args.feedback_map {
        MapArg::Jacobian => FeedbackMap::Jacobian,
        MapArg::Paper => FeedbackMap::Paper,
    };
    if !(args.band.is_finite() && (0.0..1.0).contains(&args.band)) {
        bail!("--band must be in [0, 1), got {}", args.band);
    }
    let at = args.at.as_deref().map(parse_point).transpose()?;
    let points = operating_points(&model, at)?;
    let given = crate::gains::GainSpec {
        kp: args.kp,
        ki: args.ki,
        gains: args.gains.clone(),
        allow_unstable: true,
        no_refine: true,
    };
    let (gains, _) = crate::gains::resolve(&given, &model)?;
    let Some(n) = args.screen else {
        let a = analyse(&model, map, &points, &gains, args.band, true)?;
        let lp = loop_point(&model, map, &a.worst);
        let eig = softctl_core::linalg::eigenvalues(&lp.matrix(&gains))?;
        let mut eig: Vec<[f64; 2]> = eig.iter().map(|l| [l.re, l.im]).collect();
        eig.sort_by(|a, b| (b[0].hypot(b[1])).total_cmp(&a[0].hypot(a[1])));
        return Ok(Stability::Single(Single {
            rho_a_aug: a.rho_a_aug,
            regime: a.regime,
            feedback_map: format!("{:?}", args.feedback_map).to_lowercase(),
            gain_margin: a.gain_margin,
            eigenvalues: eig,
            operating_point: a.worst,
            rho_per_point: a.rho_per_point,
            gains: GainsFile::from(&gains),
        }));
    };
    if n == 0 {
        bail!("--screen needs at least 1 gain set");
    }
    if n > crate::limits::MAX_SCREEN_SETS {
        bail!(
            "--screen {n}: at most {} gain sets are screened",
            crate::limits::MAX_SCREEN_SETS
        );
    }
    if !(args.spread.is_finite() && args.spread >= 0.0) {
        bail!("--spread must be finite and ≥ 0, got {}", args.spread);
    }
    let (kp0, ki0) = (gains.k_p.diagonal().mean(), gains.k_i.diagonal().mean());
    let kp = match &args.kp_range {
        Some(s) => parse_range(s, "kp-range")?,
        None => (kp0, kp0),
    };
    let ki = match &args.ki_range {
        Some(s) => parse_range(s, "ki-range")?,
        None => (ki0, ki0),
    };
    let sets = draw(n, kp, ki, args.spread, args.seed);
    let mut screened = screen(&model, map, &points, &sets, args.band, args.validate)?;
    let mut histories = None;
    if args.validate {
        let bar = observer.begin("validating", n as u64);
        histories = Some(validate(
            &model,
            map,
            &args.plant,
            &mut screened,
            args.duration,
            args.seed,
            jobs_for(&args.plant),
            bar.as_ref(),
        )?);
        drop(bar);
    }
    let confusion = Confusion::of(&screened);
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        write_results(dir, &screened, histories.as_deref(), &confusion)?;
    }
    Ok(Stability::Screen(Screening {
        drawn: n,
        sets: screened,
        confusion,
        validated: args.validate,
    }))
}

/// The screening's JSON: `{sets, confusion, agreement}`.
pub fn screening_json(sets: &[Screened], confusion: &Confusion) -> serde_json::Value {
    serde_json::json!({ "sets": sets, "confusion": confusion, "agreement": confusion.agreement_scored() })
}

/// `screening.json`, `screening.csv`, the ρ-vs-magnitude figure and, after validation,
/// Fig. 11 and the error histories.
pub fn write_results(
    dir: &Path,
    sets: &[Screened],
    histories: Option<&[History]>,
    confusion: &Confusion,
) -> Result<()> {
    let path = dir.join("screening.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&screening_json(sets, confusion))? + "\n",
    )
    .with_context(|| format!("cannot write {}", path.display()))?;
    let path = dir.join("screening.csv");
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?,
    );
    writeln!(
        f,
        "index,kp,ki,rho,gain_margin,predicted,observed,rms_last,oscillation,growth,tripped"
    )?;
    for s in sets {
        let o = s.observed.as_ref();
        writeln!(
            f,
            "{},{:.4},{:.4},{:.6},{},{:?},{},{},{},{},{}",
            s.index,
            s.kp_mag,
            s.ki_mag,
            s.rho_a_aug,
            s.gain_margin.map_or(String::new(), |m| format!("{m:.4}")),
            s.predicted,
            o.map_or(String::new(), |o| format!("{:?}", o.observed)),
            o.map_or(String::new(), |o| format!("{:.3}", o.rms_last)),
            o.map_or(String::new(), |o| format!("{:.3}", o.oscillation)),
            o.map_or(String::new(), |o| format!("{:.3}", o.growth)),
            o.map_or(String::new(), |o| o.tripped.to_string()),
        )?;
    }
    f.flush()?;
    rho_map_figure(&dir.join("rho_map.svg"), sets)?;
    if let Some(h) = histories {
        fig11(dir, sets, h)?;
    }
    Ok(())
}

/// ρ over the dominant magnitudes: one marker per set, coloured by predicted regime (and
/// shaped by what was observed, after validation).
fn rho_map_figure(path: &Path, sets: &[Screened]) -> Result<()> {
    let root = SVGBackend::new(path, (720, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let (kp_lo, kp_hi) = bounds(sets.iter().map(|s| s.kp_mag));
    let (ki_lo, ki_hi) = bounds(sets.iter().map(|s| s.ki_mag));
    let mut ch = ChartBuilder::on(&root)
        .caption(
            "Screening: colour = predicted regime; dot = converged, cross = oscillated or diverged",
            ("sans-serif", 16),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((kp_lo..kp_hi).log_scale(), (ki_lo..ki_hi).log_scale())?;
    ch.configure_mesh()
        .x_desc("K_P magnitude")
        .y_desc("K_I magnitude [1/s]")
        .draw()?;
    let colour = |r: Regime| match r {
        Regime::Stable => RGBColor(30, 120, 200),
        Regime::Marginal => RGBColor(230, 160, 0),
        Regime::Unstable => RGBColor(200, 40, 40),
    };
    for regime in [Regime::Stable, Regime::Marginal, Regime::Unstable] {
        let c = colour(regime);
        let pts: Vec<&Screened> = sets.iter().filter(|s| s.predicted == regime).collect();
        ch.draw_series(pts.iter().map(|s| {
            let converged = s
                .observed
                .as_ref()
                .map(|o| o.observed == Observed::Converging);
            match converged {
                Some(false) => {
                    EmptyElement::at((s.kp_mag, s.ki_mag))
                        + Cross::new((0, 0), 5, c.stroke_width(2))
                        + EmptyElement::at((0, 0))
                }
                _ => {
                    EmptyElement::at((s.kp_mag, s.ki_mag))
                        + Cross::new((0, 0), 0, c.stroke_width(0))
                        + EmptyElement::at((0, 0))
                }
            }
        }))?;
        ch.draw_series(
            pts.iter()
                .filter(|s| {
                    s.observed
                        .as_ref()
                        .is_none_or(|o| o.observed == Observed::Converging)
                })
                .map(|s| Circle::new((s.kp_mag, s.ki_mag), 4, c.filled())),
        )?
        .label(format!("predicted {regime:?}").to_lowercase())
        .legend(move |(x, y)| Circle::new((x, y), 4, c.filled()));
    }
    ch.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()?;
    root.present()?;
    Ok(())
}

fn bounds(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v.fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
    if lo.is_finite() && hi > lo {
        (lo / 1.15, hi * 1.15)
    } else {
        let x = if lo.is_finite() { lo } else { 1.0 };
        (x / 2.0, x * 2.0)
    }
}

/// Fig. 11: one representative run per predicted regime, as the paper's panels (a) ρ < 1,
/// (b) ρ ≈ 1, (c) ρ > 1 (its x-y path against the circle), and the error histories of all
/// three (d).
fn fig11(dir: &Path, sets: &[Screened], histories: &[History]) -> Result<()> {
    let mut picks: Vec<(Regime, usize)> = Vec::new();
    for want in [Regime::Stable, Regime::Marginal, Regime::Unstable] {
        // the most typical set of the regime: lowest ρ, nearest 1, highest ρ
        let of = sets.iter().filter(|s| s.predicted == want);
        let pick = match want {
            Regime::Stable => of.min_by(|a, b| a.rho_a_aug.total_cmp(&b.rho_a_aug)),
            Regime::Marginal => of.min_by(|a, b| {
                (a.rho_a_aug - 1.0)
                    .abs()
                    .total_cmp(&(b.rho_a_aug - 1.0).abs())
            }),
            Regime::Unstable => of.max_by(|a, b| a.rho_a_aug.total_cmp(&b.rho_a_aug)),
        };
        if let Some(s) = pick {
            picks.push((want, s.index));
        }
    }
    let mut errors = Vec::new();
    for (want, i) in &picks {
        let name = format!("{want:?}").to_lowercase();
        let h = &histories[*i];
        let s = &sets[*i];
        let seen = s.observed.as_ref().map_or("not run".to_string(), |o| {
            format!("{:?}", o.observed).to_lowercase()
        });
        chart(
            &dir.join(format!("fig11_{name}.svg")),
            &Chart {
                title: &format!(
                    "predicted {name} (ρ = {:.3}, K_P ~ {:.1}, K_I ~ {:.1}), observed {seen} (cf. Fig. 11)",
                    s.rho_a_aug, s.kp_mag, s.ki_mag
                ),
                x_label: "x [mm]",
                y_label: "y [mm]",
            },
            &[
                Series::line("desired", h.reference.iter().map(|p| (p.1, p.2)).collect()),
                Series::line("measured", h.tip.iter().map(|p| (p.1, p.2)).collect()),
            ],
        )?;
        errors.push(Series::line(
            format!("predicted {name}, ρ = {:.3}: {seen}", s.rho_a_aug),
            h.error.clone(),
        ));
    }
    chart(
        &dir.join("fig11_error.svg"),
        &Chart {
            title: "Tracking error ‖e‖ of the representative runs (cf. Fig. 11d)",
            x_label: "t [s]",
            y_label: "‖e‖ [mm]",
        },
        &errors,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agreement_of_no_scored_set_is_none_not_zero() {
        let none = Confusion {
            marginal: [2, 1, 0],
            ..Confusion::default()
        };
        assert_eq!(none.scored(), 0);
        assert_eq!(none.agreement_scored(), None);
        let some = Confusion {
            stable_converging: 3,
            unstable_converging: 1,
            ..Confusion::default()
        };
        assert_eq!(some.agreement_scored(), Some(0.75));
    }
}
