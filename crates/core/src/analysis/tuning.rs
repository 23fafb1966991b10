//! Stability-constrained gain tuning (beyond the paper; its Discussion names it): choose
//! K_P, K_I that minimise the *model-predicted* tracking error on chosen trajectories,
//! subject to ρ(A_aug) ≤ a margin, before anything runs on the plant.
//!
//! The prediction closes the real [`Controller`] around [`LearnedPlant`]
//! ([`crate::analysis::learned_plant`]), the learned model run as a plant: `p_{k+1} = f(P_k) + C ẑ_{k+1}`, with `ẑ_{k+1}` the EDMDc model's
//! one-step prediction from the residual history and the command, and the history updated
//! by its definition `r_{k+1} = p_{k+1} − f(P_{k+1})` (the causal reading of
//! docs/stability.md, the one A_aug is built on). It includes the nonlinear static map and
//! the pressure bounds; it has no measurement noise and no hysteresis the model does not
//! know.
//!
//! A candidate is admissible when ρ(A_aug) ≤ `margin` *and* the same gains scaled by
//! `gain_margin` still give ρ < 1: the model's boundary is not the plant's, so the optimum
//! must keep a distance from it.
//!
//! The search, on the log of the gains:
//! 1. a grid over diagonal magnitudes (`K_P = k_p I`, `K_I = k_i I`), keeping the sets
//!    with ρ ≤ margin;
//! 2. from the best, a pattern search (halving steps) on (log k_p, log k_i) inside the
//!    grid's box, any step that breaks the margins rejected;
//! 3. for [`Structure::Full`], a seeded random search over all 18 entries around the best
//!    diagonal set, accepting only improvements within the margin.

use nalgebra::{Matrix3, Vector3};

use crate::chambers::Pressures;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::analysis::stability::LoopPoint;
use crate::control::controller::FeedforwardSolver;
use crate::control::controller::{Controller, ControllerConfig};
use crate::control::feedback::Gains;
use crate::control::inversion::{OfflineInverter, Precomputed};
use crate::linalg::EigenError;
use crate::model::LearnedModel;
use crate::reference::trajectory::{Kind, Trajectory, TrajectoryConfig};
use crate::runtime::closed_loop::run;

/// The learned model as a plant lives in [`crate::analysis::learned_plant`]; its old paths
/// here keep compiling.
pub use crate::analysis::learned_plant::{
    LearnedPlant, STATIC_ERROR_BANDWIDTHS, STATIC_ERROR_GRID, StaticError,
};

/// One trajectory to tune on: its reference at every period and where scoring starts.
#[derive(Debug, Clone)]
pub struct TuneTask {
    /// Name, for reports.
    pub name: String,
    /// The (projected) reference of every period, mm.
    pub references: Vec<Vector3<f64>>,
    /// First scored period.
    pub score_from: usize,
}

/// A task with its feedforward solved once.
#[derive(Debug, Clone)]
struct Prepared {
    task: TuneTask,
    ff: Precomputed<OfflineInverter>,
}

/// Which gains are searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Structure {
    /// `K_P = k_p I`, `K_I = k_i I`.
    Diagonal,
    /// All 18 entries.
    Full,
}

/// Settings of [`tune`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TuneSettings {
    /// ρ(A_aug) must stay at or below this (default 0.98).
    pub margin: f64,
    /// The gains scaled by this factor must still give ρ(A_aug) < 1 (default 1.3): a
    /// robustness margin against model error. On the default simulated unit the paper's
    /// t_r = 2 model puts the stability boundary about 20-30 % too high in K_P
    /// (docs/stability.md), so a set on the model's edge would oscillate on the plant.
    pub gain_margin: f64,
    /// Diagonal or full gains.
    pub structure: Structure,
    /// Grid of K_P magnitudes: `lo, hi, n` (log-spaced).
    pub kp_grid: (f64, f64, usize),
    /// Grid of K_I magnitudes, 1/s.
    pub ki_grid: (f64, f64, usize),
    /// Random-search iterations for full gains.
    pub full_iterations: usize,
    /// Seed of the random search.
    pub seed: u64,
    /// What is minimised.
    pub objective: Objective,
    /// RMS (Euclidean) of the tip measurement noise, mm, the predicted loop is measured with
    /// ([`LearnedPlant::with_noise`]): gains that amplify the noise pay for it, and a
    /// predicted RMSE has the measured RMSE's floor.
    pub noise: f64,
}

impl Default for TuneSettings {
    fn default() -> Self {
        Self {
            margin: 0.98,
            gain_margin: 1.3,
            structure: Structure::Diagonal,
            kp_grid: (0.5, 5.0, 8),
            ki_grid: (1.0, 30.0, 8),
            full_iterations: 150,
            seed: 0,
            objective: Objective::Rms,
            noise: 0.0,
        }
    }
}

/// A candidate's scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    /// The gains.
    pub gains: Gains,
    /// Worst ρ(A_aug) over the operating points.
    pub rho: f64,
    /// Model-predicted RMSE over all tasks (RMS of the per-task RMSEs), mm; infinite when
    /// the model loop blew up or the set breaks the margins.
    pub predicted_rmse: f64,
    /// The value of the search's objective ([`Objective`]); infinite when the set breaks
    /// the margins.
    pub objective: f64,
}

/// What [`tune`] minimises over the admissible gains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The RMS of the tasks' predicted RMSEs.
    Rms,
    /// The worst ratio of a task's predicted RMSE to the best any admissible grid
    /// candidate predicts for that task: gains that are nowhere far from the best, rather
    /// than best on the hardest task alone.
    WorstRatio,
}

/// What [`tune`] found.
#[derive(Debug, Clone)]
pub struct TuneResult {
    /// The best set.
    pub best: Scored,
    /// Its predicted RMSE per task, mm.
    pub per_task: Vec<(String, f64)>,
    /// The starting point for comparison (the given gains).
    pub start: Scored,
    /// Candidates evaluated.
    pub evaluated: usize,
}

/// Tunes gains for `tasks` on `model`, ρ checked at every `points` (the worst decides).
/// `start` is scored too and returned for comparison.
pub fn tune(
    model: &LearnedModel,
    points: &[LoopPoint<'_>],
    tasks: &[TuneTask],
    start: &Gains,
    settings: &TuneSettings,
) -> Result<TuneResult, EigenError> {
    let prepared: Vec<Prepared> = tasks
        .iter()
        .map(|t| Prepared {
            ff: Precomputed::new(&model.map, &t.references, OfflineInverter::default()),
            task: t.clone(),
        })
        .collect();
    let static_error = StaticError::fit(model, &model.equilibria);
    let mut evaluated = 0usize;
    // every candidate's predicted RMSE per task (empty when it breaks the margins)
    let mut evaluate = |g: &Gains| -> Result<(f64, Vec<f64>), EigenError> {
        evaluated += 1;
        let mut rho = 0.0f64;
        let mut rho_scaled = 0.0f64;
        let scaled = Gains {
            k_p: g.k_p * settings.gain_margin,
            k_i: g.k_i * settings.gain_margin,
        };
        // stable in the sense of the regimes: ρ ≤ margin, or ρ < 1 with only slow real
        // modes above it (an integrator converging slowly), at every point
        let band = 1.0 - settings.margin;
        let mut stable = true;
        for p in points {
            let (r, slow) = p.rho_and_slow(g, band)?;
            rho = rho.max(r);
            stable &= crate::analysis::stability::Regime::classify(r, slow, band)
                == crate::analysis::stability::Regime::Stable;
            if !stable {
                // inadmissible: the other points cannot change that (the ρ reported for
                // the best and the start sets is recomputed over every point below)
                break;
            }
            rho_scaled = rho_scaled.max(p.rho(&scaled)?);
            if rho_scaled >= 1.0 {
                break;
            }
        }
        let per = if stable && rho_scaled < 1.0 {
            per_task(model, static_error.as_ref(), settings.noise, &prepared, g)
        } else {
            Vec::new()
        };
        Ok((rho, per))
    };
    let logspace = |(lo, hi, n): (f64, f64, usize)| -> Vec<f64> {
        let n = n.max(2);
        (0..n)
            .map(|i| (lo.ln() + (hi.ln() - lo.ln()) * i as f64 / (n - 1) as f64).exp())
            .collect()
    };
    // 1. the grid; its admissible candidates fix each task's best, the normaliser of the
    //    worst-ratio objective
    let mut grid = Vec::new();
    for kp in logspace(settings.kp_grid) {
        for ki in logspace(settings.ki_grid) {
            let g = Gains::diagonal(kp, ki);
            let (rho, per) = evaluate(&g)?;
            grid.push((g, rho, per));
        }
    }
    // the predicted RMSEs include the measurement noise the loop was simulated with
    let mut best_per_task = vec![f64::INFINITY; tasks.len()];
    for (_, _, per) in &grid {
        for (b, v) in best_per_task.iter_mut().zip(per) {
            if v.is_finite() {
                *b = b.min(*v);
            }
        }
    }
    let objective = |per: &[f64]| -> f64 {
        if per.len() != tasks.len() || per.iter().any(|v| !v.is_finite()) {
            return f64::INFINITY;
        }
        match settings.objective {
            Objective::Rms => rms(per),
            Objective::WorstRatio => per
                .iter()
                .zip(&best_per_task)
                .map(|(v, b)| v / b)
                .fold(0.0, f64::max),
        }
    };
    let scored = |g: &Gains, rho: f64, per: &[f64]| Scored {
        gains: *g,
        rho,
        predicted_rmse: if per.is_empty() {
            f64::INFINITY
        } else {
            rms(per)
        },
        objective: objective(per),
    };
    let (rho0, per0) = evaluate(start)?;
    let start_score = Scored {
        predicted_rmse: rms(&per_task(
            model,
            static_error.as_ref(),
            settings.noise,
            &prepared,
            start,
        )),
        ..scored(start, rho0, &per0)
    };
    let mut best = scored(start, rho0, &per0);
    for (g, rho, per) in &grid {
        let s = scored(g, *rho, per);
        if s.objective < best.objective {
            best = s;
        }
    }
    // 2. pattern search on the diagonal magnitudes (log steps)
    let diag = |g: &Gains| (g.k_p.diagonal().mean(), g.k_i.diagonal().mean());
    let (mut lkp, mut lki) = {
        let (a, b) = diag(&best.gains);
        (a.max(1e-6).ln(), b.max(1e-6).ln())
    };
    let mut step = 0.25;
    while step > 0.01 && best.objective.is_finite() {
        let mut moved = false;
        for (dp, di) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
            // the search stays inside the grid's box
            let inside = |v: f64, (lo, hi, _): (f64, f64, usize)| {
                (lo.ln() - 1e-12..=hi.ln() + 1e-12).contains(&v)
            };
            if !inside(lkp + dp, settings.kp_grid) || !inside(lki + di, settings.ki_grid) {
                continue;
            }
            let g = Gains::diagonal((lkp + dp).exp(), (lki + di).exp());
            let (rho, per) = evaluate(&g)?;
            let s = scored(&g, rho, &per);
            if s.objective < best.objective {
                best = s;
                lkp += dp;
                lki += di;
                moved = true;
                break;
            }
        }
        if !moved {
            step /= 2.0;
        }
    }
    // 3. full gains: random perturbations of every entry around the best
    if settings.structure == Structure::Full {
        let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
        let mut sigma = 0.2;
        for _ in 0..settings.full_iterations {
            let mut perturb = |m: &Matrix3<f64>, scale: f64| {
                Matrix3::from_fn(|i, j| {
                    let n: f64 = StandardNormal.sample(&mut rng);
                    m[(i, j)] + sigma * scale * n
                })
            };
            let g = Gains {
                k_p: perturb(&best.gains.k_p, lkp.exp()),
                k_i: perturb(&best.gains.k_i, lki.exp()),
            };
            let (rho, per) = evaluate(&g)?;
            let s = scored(&g, rho, &per);
            if s.objective < best.objective {
                best = s;
            } else if rng.random::<f64>() < 0.1 {
                sigma = (sigma * 0.8).max(0.02);
            }
        }
    }
    // the worst ρ over every point, for the two sets reported (a candidate's evaluation
    // stops at its first inadmissible point)
    let worst = |g: &Gains| -> Result<f64, EigenError> {
        points.iter().try_fold(0.0f64, |w, p| Ok(w.max(p.rho(g)?)))
    };
    best.rho = worst(&best.gains)?;
    let mut start_score = start_score;
    start_score.rho = worst(start)?;
    let per = per_task(
        model,
        static_error.as_ref(),
        settings.noise,
        &prepared,
        &best.gains,
    );
    Ok(TuneResult {
        per_task: tasks.iter().map(|t| t.name.clone()).zip(per).collect(),
        best,
        start: start_score,
        evaluated,
    })
}

/// One task of the default selection: `kind` at `speed` mm/s, sized for the model's
/// workspace and starting at its rest pose (as `softctl track` generates it), every
/// reference projected onto the workspace.
pub fn task(
    model: &LearnedModel,
    kind: Kind,
    speed: f64,
) -> Result<TuneTask, crate::reference::trajectory::TrajectoryError> {
    let traj = Trajectory::generate_for(
        crate::chambers::Outputs::new(model.map.outputs())
            .unwrap_or(crate::chambers::Outputs::SPATIAL),
        kind,
        &model.workspace,
        model.rest,
        speed,
        &TrajectoryConfig::default(),
    )?;
    Ok(task_of(
        model,
        &traj,
        &format!("{kind:?}_{speed}").to_lowercase(),
    ))
}

/// `traj` sampled at the model's period as a task named `name`.
pub fn task_of(model: &LearnedModel, traj: &Trajectory, name: &str) -> TuneTask {
    let dt = model.dt;
    let n = (traj.duration() / dt).ceil() as usize;
    TuneTask {
        name: name.to_owned(),
        references: (0..n)
            .map(|k| model.workspace.project(&traj.position(k as f64 * dt)))
            .collect(),
        score_from: (traj.tracking_start() / dt).ceil() as usize,
    }
}

/// Twelve operating points spread over the tasks' references: each reference (mm) with
/// its feedforward pressure (kPa).
pub fn operating_pressures(
    model: &LearnedModel,
    tasks: &[TuneTask],
) -> Vec<(Vector3<f64>, Pressures)> {
    let all: Vec<&Vector3<f64>> = tasks.iter().flat_map(|t| &t.references).collect();
    let mut solver = OfflineInverter::default();
    if all.is_empty() {
        let p = Pressures::repeat(model.map.channels(), 0.5 * model.p_max);
        return vec![(model.map.predict(&p), p)];
    }
    (0..12)
        .map(|i| {
            let r = *all[i * (all.len() - 1) / 11];
            (r, solver.solve(&model.map, &r))
        })
        .collect()
}

/// The loops at [`operating_pressures`] (the default formulation's M = J(P_FF)), each
/// with every fit of the residual dynamics the model has ([`LoopPoint::at_pressure_each`]):
/// a tracking loop must be locally stable everywhere on its path, on both fits.
pub fn operating_points<'a>(model: &'a LearnedModel, tasks: &[TuneTask]) -> Vec<LoopPoint<'a>> {
    operating_pressures(model, tasks)
        .iter()
        .flat_map(|(_, p)| {
            LoopPoint::at_pressure_each(model, crate::control::feedback::FeedbackMap::Jacobian, p)
        })
        .collect()
}

/// The worst ρ(A_aug) of `gains` over `points` and the smallest gain margin (`None` when
/// no point has a bound up to 1024).
pub fn assess(points: &[LoopPoint<'_>], gains: &Gains) -> Result<(f64, Option<f64>), EigenError> {
    let mut rho = 0.0f64;
    let mut margin: Option<f64> = None;
    for p in points {
        rho = rho.max(p.rho(gains)?);
        if let Some(m) = p.gain_margin(gains)? {
            margin = Some(margin.map_or(m, |v: f64| v.min(m)));
        }
    }
    Ok((rho, margin))
}

/// Why no default controller could be chosen.
#[derive(Debug, thiserror::Error)]
pub enum SelectError {
    /// The tasks cannot be built in the model's workspace from its rest pose.
    #[error("cannot build the selection's trajectories: {0}")]
    Trajectory(#[from] crate::reference::trajectory::TrajectoryError),
    /// An eigenvalue computation failed.
    #[error(transparent)]
    Eigen(#[from] EigenError),
    /// The MPC could not be built.
    #[error("MPC: {0}")]
    Mpc(#[source] crate::control::mpc::MpcError),
    /// The MPC loop could not be linearised.
    #[error("MPC loop: {0}")]
    Linearize(#[source] crate::analysis::linearize::LinearizeError),
    /// No MPC weights tried are predicted stable on the model.
    #[error("no MPC weights tried are predicted stable on the model ({tried})")]
    MpcUnstable {
        /// The weights tried and their ρ.
        tried: String,
    },
    /// Nothing in the search keeps the margins.
    #[error(
        "no diagonal gains with K_P in [{kp_lo}, {kp_hi}] and K_I in [{ki_lo}, {ki_hi}] 1/s are predicted stable with ρ(A_aug) ≤ {margin} and a gain margin of ×{gain_margin}: the learned loop is not robustly stable anywhere in the search (ρ(A) of the residual model {rho_a:.3})"
    )]
    NoneAdmissible {
        /// Smallest K_P searched.
        kp_lo: f64,
        /// Largest K_P searched.
        kp_hi: f64,
        /// Smallest K_I searched, 1/s.
        ki_lo: f64,
        /// Largest K_I searched, 1/s.
        ki_hi: f64,
        /// The ρ bound.
        margin: f64,
        /// The gain margin required.
        gain_margin: f64,
        /// ρ(A) of the residual model.
        rho_a: f64,
    },
}

/// The settings of the default selection: the search of [`tune`] over a wide grid
/// (K_P 0.05-5, K_I 0.1-40 1/s) for the least worst ratio to each task's best
/// ([`Objective::WorstRatio`]), predicted stable (ρ(A_aug) ≤ 0.98, or < 1 with only slow
/// real modes above 0.98: [`crate::analysis::stability::Regime::classify`]) with a gain margin of
/// [`DEFAULT_GAIN_MARGIN`]. The robustness is the gain margin's: a ρ close to 1 from a slow
/// integrator is slow convergence, which the objective already weighs, not a risk.
pub fn default_settings() -> TuneSettings {
    TuneSettings {
        margin: 0.98,
        gain_margin: DEFAULT_GAIN_MARGIN,
        structure: Structure::Diagonal,
        kp_grid: (0.05, 5.0, 10),
        ki_grid: (0.1, 40.0, 10),
        full_iterations: 0,
        seed: 0,
        objective: Objective::WorstRatio,
        noise: 0.0,
    }
}

/// The robustness margin of the default gains: the same gains scaled by this factor must
/// still be predicted stable (docs/stability.md: chosen from the stability validation on
/// the plant zoo).
pub const DEFAULT_GAIN_MARGIN: f64 = 1.5;

/// The trajectories the default gains are chosen on: the helix and the lemniscate of
/// Table II at 10 and 100 mm/s.
pub const SELECTION_TASKS: [(Kind, f64); 4] = [
    (Kind::Helix, 10.0),
    (Kind::Helix, 100.0),
    (Kind::Lemniscate, 10.0),
    (Kind::Lemniscate, 100.0),
];

/// Chooses the default controller of `model` from the model alone (no plant): the
/// diagonal gains that minimise the objective of `settings` on [`SELECTION_TASKS`] within
/// its margins ([`tune`]), with their ρ(A_aug) and gain margin. The measurement noise of
/// the objective is the model's (estimated from its record) unless `settings` sets one.
pub fn select_default(
    model: &LearnedModel,
    settings: &TuneSettings,
) -> Result<crate::model::DefaultController, SelectError> {
    let mut settings = *settings;
    if settings.noise == 0.0 {
        settings.noise = model.noise.unwrap_or(0.0);
    }
    let settings = &settings;
    let tasks = SELECTION_TASKS
        .iter()
        .map(|&(kind, speed)| task(model, kind, speed))
        .collect::<Result<Vec<_>, _>>()?;
    let points = operating_points(model, &tasks);
    let start = Gains::diagonal(settings.kp_grid.0, settings.ki_grid.0);
    let result = tune(model, &points, &tasks, &start, settings)?;
    if !result.best.predicted_rmse.is_finite() {
        return Err(SelectError::NoneAdmissible {
            kp_lo: settings.kp_grid.0,
            kp_hi: settings.kp_grid.1,
            ki_lo: settings.ki_grid.0,
            ki_hi: settings.ki_grid.1,
            margin: settings.margin,
            gain_margin: settings.gain_margin,
            rho_a: model.residual.spectral_radius().unwrap_or(f64::NAN),
        });
    }
    let g = result.best.gains;
    let (rho, gain_margin) = assess(&points, &g)?;
    Ok(crate::model::DefaultController {
        gains: g,
        rho,
        gain_margin,
        predicted_rmse: result.per_task,
        rule: format!(
            "{} on {} ({} candidates, diagonal K_P in [{}, {}], K_I in [{}, {}] 1/s, measurement noise {:.2} mm) with ρ(A_aug) ≤ {} and ρ(×{} gains) < 1 at 12 points on the paths{}",
            match settings.objective {
                Objective::Rms => "least RMS of the model-predicted RMSEs",
                Objective::WorstRatio => {
                    "least worst ratio of a model-predicted RMSE to that task's best"
                }
            },
            tasks
                .iter()
                .map(|t| t.name.as_str())
                .collect::<Vec<_>>()
                .join(" and "),
            result.evaluated,
            settings.kp_grid.0,
            settings.kp_grid.1,
            settings.ki_grid.0,
            settings.ki_grid.1,
            settings.noise,
            settings.margin,
            settings.gain_margin,
            match &model.transient {
                Some(t) => format!(
                    ", on both fits of the dynamics (the whole record's and the transients', {:.2} s after each command change)",
                    t.settling.seconds
                ),
                None => String::new(),
            }
        ),
    })
}

/// The model's gains refined for one task (the reference about to run is known):
/// [`tune`] on that task alone, with the margins of `settings` (the default selection's:
/// the robustness does not change, only what the gains are best at). Returns the gains and
/// their predicted RMSE, mm; `start` (the model's general default) when nothing
/// admissible predicts better.
pub fn refine_for_task(
    model: &LearnedModel,
    task: &TuneTask,
    start: &Gains,
    settings: &TuneSettings,
) -> Result<(Gains, f64), EigenError> {
    let mut settings = *settings;
    settings.objective = Objective::Rms;
    if settings.noise == 0.0 {
        settings.noise = model.noise.unwrap_or(0.0);
    }
    let tasks = std::slice::from_ref(task);
    let points = operating_points(model, tasks);
    let result = tune(model, &points, tasks, start, &settings)?;
    Ok((result.best.gains, result.best.predicted_rmse))
}

/// The spectral radius of the unconstrained `config` MPC closed around the learned model
/// ([`crate::analysis::linearize`]) at each reference of `references` (mm), with the plant's response
/// to command changes scaled by `gain` (1: the model itself; a gain margin otherwise): the
/// worst, and whether every point's modes within `band` of the unit circle are slow real
/// ones.
pub fn mpc_rho(
    model: &LearnedModel,
    config: &crate::control::mpc::MpcConfig,
    references: &[Vector3<f64>],
    band: f64,
    gain: f64,
) -> Result<(f64, bool), SelectError> {
    let mut mpc = crate::control::mpc::Mpc::new(
        *config,
        model.map.clone(),
        &model.residual,
        OfflineInverter::default(),
    )
    .map_err(SelectError::Mpc)?;
    mpc.set_unconstrained(true);
    let (mut worst, mut slow_all) = (0.0f64, true);
    for r in references {
        let lin = crate::analysis::linearize::closed_loop_jacobian_with_gain(
            model, &mut mpc, r, 3000, gain,
        )
        .map_err(SelectError::Linearize)?;
        let (rho, slow) = crate::analysis::stability::rho_and_slow_of(&lin.jacobian, band)?;
        worst = worst.max(rho);
        if rho >= 1.0 - band {
            slow_all &= slow;
        }
    }
    Ok((worst, slow_all))
}

/// The MPC horizon for a model of period `dt`: 0.3 s (15 periods at 50 Hz, the tuned
/// default of docs/mpc.md), at least 10 and at most 50 periods.
pub fn mpc_horizon(dt: f64) -> usize {
    ((0.3 / dt).round() as usize).clamp(10, 50)
}

/// Chooses the default MPC of `model` on the model: the default weights of docs/mpc.md at
/// a 0.3 s horizon, verified predicted stable (ρ of the unconstrained law ≤ 0.98, or < 1
/// with slow real modes only) with the PI's gain margin (the plant's response to command
/// changes × [`DEFAULT_GAIN_MARGIN`] still stable) at four references along the selection's
/// paths; each time it is not, λ_ΔP × 3 and the observer gain ÷ 2 (slower, smoother), at
/// most four times.
pub fn select_mpc(model: &LearnedModel) -> Result<crate::model::DefaultMpc, SelectError> {
    let tasks = SELECTION_TASKS
        .iter()
        .map(|&(kind, speed)| task(model, kind, speed))
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<Vector3<f64>> = operating_pressures(model, &tasks)
        .into_iter()
        .step_by(3)
        .map(|(r, _)| r)
        .collect();
    let band = 0.02;
    let mut config = crate::control::mpc::MpcConfig {
        horizon: mpc_horizon(model.dt),
        p_max: model.p_max,
        ..crate::control::mpc::MpcConfig::default()
    };
    let mut tried = Vec::new();
    for attempt in 0..5 {
        let (rho, slow) = mpc_rho(model, &config, &refs, band, 1.0)?;
        let (rho_m, _) = mpc_rho(model, &config, &refs, band, DEFAULT_GAIN_MARGIN)?;
        tried.push(format!(
            "λ_ΔP {:.0}, L {:.3}: ρ {rho:.4}, ρ with the plant's gain ×{DEFAULT_GAIN_MARGIN} {rho_m:.4}",
            config.lambda_dp, config.observer_gain
        ));
        let stable = crate::analysis::stability::Regime::classify(rho, slow, band)
            == crate::analysis::stability::Regime::Stable
            && rho_m < 1.0;
        if stable {
            return Ok(crate::model::DefaultMpc {
                horizon: config.horizon,
                lambda_dp: config.lambda_dp,
                lambda_ff: config.lambda_ff,
                rate_limit: config.rate_limit,
                observer_gain: config.observer_gain,
                rho,
                predicted_rmse: Vec::new(),
                rule: format!(
                    "the default weights (docs/mpc.md) at a {:.2} s horizon, verified on the model: ρ of the unconstrained MPC law closed around the learned dynamics at {} references on the selection's paths ({}){}",
                    config.horizon as f64 * model.dt,
                    refs.len(),
                    tried.join("; "),
                    if attempt > 0 {
                        ", backed off ×3 on λ_ΔP and ÷2 on the observer gain per attempt"
                    } else {
                        ""
                    }
                ),
            });
        }
        config.lambda_dp *= 3.0;
        config.observer_gain *= 0.5;
    }
    Err(SelectError::MpcUnstable {
        tried: tried.join("; "),
    })
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The model-predicted RMSE (mm) of every task with `gains` (FF+FB, the default map).
pub fn predict(model: &LearnedModel, tasks: &[TuneTask], gains: &Gains) -> Vec<f64> {
    let s = StaticError::fit(model, &model.equilibria);
    tasks
        .iter()
        .map(|t| {
            let ff = Precomputed::new(&model.map, &t.references, OfflineInverter::default());
            predicted_rmse(model, s.as_ref(), model.noise.unwrap_or(0.0), t, ff, gains)
        })
        .collect()
}

/// The model-predicted RMSE of every task with `gains`.
fn per_task(
    model: &LearnedModel,
    s: Option<&StaticError>,
    noise: f64,
    tasks: &[Prepared],
    gains: &Gains,
) -> Vec<f64> {
    tasks
        .iter()
        .map(|t| predicted_rmse(model, s, noise, &t.task, t.ff.clone(), gains))
        .collect()
}

/// The model-predicted RMSE of `task` with `gains` (FF+FB, the default map), mm; infinite
/// if the model loop failed.
fn predicted_rmse(
    model: &LearnedModel,
    static_error: Option<&StaticError>,
    noise: f64,
    task: &TuneTask,
    ff: Precomputed<OfflineInverter>,
    gains: &Gains,
) -> f64 {
    let plant = match static_error {
        Some(s) => LearnedPlant::with_static_error(model, s, 5.0),
        None => LearnedPlant::new(model, 5.0),
    };
    // the same noise stream for every candidate: their differences are the gains'
    let mut plant = plant.with_noise(noise, 1);
    // gains that are not finite predict nothing: no candidate
    let Ok(mut c) = Controller::new(
        ControllerConfig {
            gains: Some(*gains),
            p_max: Some(model.p_max),
            ..ControllerConfig::default()
        },
        model.map.clone(),
        model.residual.feedback_map_paper(),
        ff,
    ) else {
        return f64::INFINITY;
    };
    let dt = model.dt;
    let refs = &task.references;
    let reference = |t: f64| refs[((t / dt).round() as usize).min(refs.len() - 1)];
    let summary = run(
        &mut plant,
        &mut c,
        &reference,
        refs.len(),
        task.score_from as f64 * dt,
        None,
        &mut |_| -> Result<(), std::convert::Infallible> { Ok(()) },
    );
    match summary {
        Ok(s) if s.rmse.is_finite() => s.rmse,
        _ => f64::INFINITY,
    }
}
