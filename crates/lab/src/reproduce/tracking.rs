//! Stages 3-4 of `reproduce`: reference tracking, Table II with Figs. 7-8 (Section IV-A),
//! and the ablation of Table III. Every run is an ordinary `softctl track` run whose folder
//! (`runs/table2_*`, `runs/table3_*`: log.csv, summary.json, figures) is kept for trial 1.

use crate::observe::{Observer, Progress};
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use serde_json::json;

use super::{Ctx, parallel};
use crate::paper;
use crate::report::{Section, Table, compare_json, delta, delta_pct, num};
use crate::track::{self, MapArg, ModeArg};

/// One row of Table II: the default controller, and the same row with the paper's gains
/// and with the literal feedback map.
#[derive(Debug, Clone)]
pub struct Table2Row {
    /// Trajectory name.
    pub trajectory: &'static str,
    /// Path speed, mm/s.
    pub speed: f64,
    /// The paper's RMSE, mm.
    pub paper: f64,
    /// Mean RMSE over the trials, mm (default map and gains).
    pub rmse: f64,
    /// Each trial's RMSE, mm.
    pub trials: Vec<f64>,
    /// Mean RMSE against the noise-free tip, mm (simulator only).
    pub rmse_true: Option<f64>,
    /// Mean RMS of the measurement noise, mm (simulator only).
    pub noise: Option<f64>,
    /// Mean RMSE with the paper's gains K_P = 2, K_I = 5, mm.
    pub paper_gains: f64,
    /// Mean RMSE with the literal map M = C S_z B S_u⁻¹, mm.
    pub paper_map: f64,
    /// Trial 1's run folder, relative to the report.
    pub dir: String,
    /// Runs that tripped or failed: default, paper's gains, literal map.
    pub notes: [Vec<String>; 3],
}

/// One row of Table III: RMSE (mm) of FF only, FB only and FF+FB, each the mean of the
/// trials.
#[derive(Debug, Clone)]
pub struct Table3Row {
    /// Trajectory name.
    pub trajectory: &'static str,
    /// Path speed, mm/s.
    pub speed: f64,
    /// The paper's FF, FB, FF+FB.
    pub paper: [f64; 3],
    /// Ours.
    pub rmse: [f64; 3],
    /// Runs that tripped or failed: FF, FB, FF+FB.
    pub notes: [Vec<String>; 3],
}

/// One `track` run of a table: which row and variant it belongs to.
struct Job {
    row: usize,
    variant: usize,
    trial: usize,
    args: track::TrackSpec,
}

/// What one run measured; `note` says why a run did not finish (a safety trip: its RMSE
/// covers the run up to it) or could not run at all (RMSE NaN).
#[derive(Debug, Clone)]
struct Measured {
    rmse: f64,
    rmse_true: Option<f64>,
    noise: Option<f64>,
    note: Option<String>,
}

/// The diagonal of the model's stored gains (K_P, K_I), for the report's text ("?" when
/// the model file cannot be read here).
pub(crate) fn model_gains(ctx: &Ctx) -> (String, String) {
    match crate::model_io::read_model(&ctx.model) {
        Ok(m) => m.default_gains().map_or(("?".into(), "?".into()), |g| {
            (
                format!("{:.2}", g.k_p.diagonal().mean()),
                format!("{:.2}", g.k_i.diagonal().mean()),
            )
        }),
        Err(_) => ("?".into(), "?".into()),
    }
}

fn row_args(
    ctx: &Ctx,
    name: &str,
    speed: f64,
    mode: ModeArg,
    map: MapArg,
    gains: Option<(f64, f64)>,
) -> track::TrackSpec {
    let mut a = ctx.track_args();
    a.trajectory = name.into();
    a.speed = speed;
    a.mode = mode;
    a.feedback_map = map;
    if let Some((kp, ki)) = gains {
        a.gains = crate::gains::GainSpec::diagonal(kp, ki);
    }
    // the literal map's loop saturates and chatters, and FB only oscillates for about
    // 1.5 s after the start (docs/tracking.md); they run to the end unguarded so their
    // RMSE is comparable (the guard would stop both, as a rig should)
    a.no_guard = map == MapArg::Paper || mode == ModeArg::Fb;
    // the same two are the paper's comparisons, run whatever the model predicts for them
    a.gains.allow_unstable = a.no_guard;
    a
}

/// The jobs of every trial of every (row, variant): trial 1 writes into `dir`, the others
/// into `dir.trialN`, removed once measured.
fn jobs(ctx: &Ctx, rows: &[Vec<(track::TrackSpec, PathBuf)>]) -> Vec<Job> {
    let mut out = Vec::new();
    for (row, variants) in rows.iter().enumerate() {
        for (variant, (args, dir)) in variants.iter().enumerate() {
            for (trial, &seed) in ctx.seeds.trials.iter().enumerate() {
                let out_dir = if trial == 0 {
                    dir.clone()
                } else {
                    PathBuf::from(format!("{}.trial{}", dir.display(), trial + 1))
                };
                out.push(Job {
                    row,
                    variant,
                    trial,
                    args: track::TrackSpec {
                        seed,
                        out: out_dir,
                        ..args.clone()
                    },
                });
            }
        }
    }
    out
}

/// Runs every job; a run that trips or fails is recorded, not fatal, so one bad gain or
/// unit does not cost the rest of the report.
fn run_jobs(
    ctx: &Ctx,
    jobs: &[Job],
    bar: &dyn Progress,
    observer: &dyn Observer,
) -> Result<Vec<Measured>> {
    parallel(ctx.jobs, jobs, bar, |job| {
        let who = format!(
            "{} at {} mm/s, {}, {} map, {}, trial {} (seed {})",
            job.args.trajectory,
            job.args.speed,
            match job.args.mode {
                ModeArg::Ff => "FF only",
                ModeArg::Fb => "FB only",
                ModeArg::FfFb => "FF+FB",
            },
            match job.args.feedback_map {
                MapArg::Jacobian => "default (Jacobian)",
                MapArg::Paper => "literal `paper`",
            },
            match (job.args.gains.kp, job.args.gains.ki) {
                (Some(kp), Some(ki)) => format!("K_P {kp} K_I {ki}"),
                _ => "the model's gains".into(),
            },
            job.trial + 1,
            job.args.seed
        );
        let m = match track::track_with_trips(&job.args, observer) {
            Ok((s, _)) => Measured {
                rmse: s.rmse_mm,
                rmse_true: s.rmse_true_mm,
                noise: s.noise_rms_mm,
                note: s.trip.map(|t| {
                    format!(
                        "{who}: stopped by the safety supervisor at t = {:.1} s ({}); its RMSE covers the run up to the trip",
                        t["t"].as_f64().unwrap_or(f64::NAN),
                        t["reason"].as_str().unwrap_or("?")
                    )
                }),
            },
            Err(e) => Measured {
                rmse: f64::NAN,
                rmse_true: None,
                noise: None,
                note: Some(format!("{who}: did not run: {}", crate::observe::one_line(&e))),
            },
        };
        if job.trial > 0 {
            let _ = std::fs::remove_dir_all(&job.args.out);
        }
        Ok(m)
    })
}

/// The notes of (row, variant).
fn notes_of(jobs: &[Job], measured: &[Measured], row: usize, variant: usize) -> Vec<String> {
    jobs.iter()
        .zip(measured)
        .filter(|(j, _)| j.row == row && j.variant == variant)
        .filter_map(|(_, m)| m.note.clone())
        .collect()
}

/// `v` as a cell, marked † when a run behind it tripped or failed.
fn cell(v: Option<f64>, noted: bool) -> String {
    format!("{}{}", num(v, 2), if noted { " †" } else { "" })
}

/// The footnote under a table listing every run that tripped or failed.
fn footnote(notes: &[String]) -> String {
    if notes.is_empty() {
        return String::new();
    }
    let mut s = String::from("† Runs that did not finish normally:\n\n");
    for n in notes {
        let _ = writeln!(s, "- {n}");
    }
    s.push('\n');
    s
}

/// Mean over the trials of (row, variant).
fn mean_of(
    jobs: &[Job],
    measured: &[Measured],
    row: usize,
    variant: usize,
    f: impl Fn(&Measured) -> Option<f64>,
) -> Option<f64> {
    let v: Vec<Option<f64>> = jobs
        .iter()
        .zip(measured)
        .filter(|(j, _)| j.row == row && j.variant == variant)
        .map(|(_, m)| f(m))
        .collect();
    let n = v.len() as f64;
    v.into_iter()
        .sum::<Option<f64>>()
        .map(|s| s / n)
        .filter(|m| m.is_finite())
}

fn tag(name: &str, speed: f64) -> String {
    format!("{name}_{speed}")
}

/// Runs of Table II (for the stage bar).
pub fn table2_runs(ctx: &Ctx) -> usize {
    paper::TABLE_II.len() * 3 * ctx.seeds.trials.len()
}

/// Runs of Table III.
pub fn table3_runs(ctx: &Ctx) -> usize {
    paper::TABLE_III.len() * 3 * ctx.seeds.trials.len()
}

/// Stage 3: Table II, three variants per row; the runs' remarks go to `observer`.
pub fn table2(ctx: &Ctx, bar: &dyn Progress, observer: &dyn Observer) -> Result<Vec<Table2Row>> {
    let rows: Vec<Vec<(track::TrackSpec, PathBuf)>> = paper::TABLE_II
        .iter()
        .map(|&(name, speed, _)| {
            let t = tag(name, speed);
            vec![
                (
                    row_args(ctx, name, speed, ModeArg::FfFb, MapArg::Jacobian, None),
                    ctx.runs.join(format!("table2_{t}")),
                ),
                (
                    row_args(
                        ctx,
                        name,
                        speed,
                        ModeArg::FfFb,
                        MapArg::Jacobian,
                        Some(paper::GAINS),
                    ),
                    ctx.runs.join(format!("table2_gains25_{t}")),
                ),
                (
                    row_args(ctx, name, speed, ModeArg::FfFb, MapArg::Paper, None),
                    ctx.runs.join(format!("table2_paper_{t}")),
                ),
            ]
        })
        .collect();
    let jobs = jobs(ctx, &rows);
    let m = run_jobs(ctx, &jobs, bar, observer)?;
    Ok(paper::TABLE_II
        .iter()
        .enumerate()
        .map(|(i, &(trajectory, speed, p))| {
            let trials = jobs
                .iter()
                .zip(&m)
                .filter(|(j, _)| j.row == i && j.variant == 0)
                .map(|(_, m)| m.rmse)
                .collect();
            Table2Row {
                trajectory,
                speed,
                paper: p,
                rmse: mean_of(&jobs, &m, i, 0, |m| Some(m.rmse)).unwrap_or(f64::NAN),
                trials,
                rmse_true: mean_of(&jobs, &m, i, 0, |m| m.rmse_true),
                noise: mean_of(&jobs, &m, i, 0, |m| m.noise),
                paper_gains: mean_of(&jobs, &m, i, 1, |m| Some(m.rmse)).unwrap_or(f64::NAN),
                paper_map: mean_of(&jobs, &m, i, 2, |m| Some(m.rmse)).unwrap_or(f64::NAN),
                dir: format!("runs/table2_{}", tag(trajectory, speed)),
                notes: [0, 1, 2].map(|v| notes_of(&jobs, &m, i, v)),
            }
        })
        .collect())
}

/// Stage 4: Table III, FF only, FB only, FF+FB per row; the runs' remarks go to `observer`.
pub fn table3(ctx: &Ctx, bar: &dyn Progress, observer: &dyn Observer) -> Result<Vec<Table3Row>> {
    let rows: Vec<Vec<(track::TrackSpec, PathBuf)>> = paper::TABLE_III
        .iter()
        .map(|&(name, speed, _)| {
            [
                (ModeArg::Ff, "ff"),
                (ModeArg::Fb, "fb"),
                (ModeArg::FfFb, "fffb"),
            ]
            .into_iter()
            .map(|(mode, t)| {
                (
                    row_args(ctx, name, speed, mode, MapArg::Jacobian, None),
                    ctx.runs.join(format!("table3_{}_{t}", tag(name, speed))),
                )
            })
            .collect()
        })
        .collect();
    let jobs = jobs(ctx, &rows);
    let m = run_jobs(ctx, &jobs, bar, observer)?;
    Ok(paper::TABLE_III
        .iter()
        .enumerate()
        .map(|(i, &(trajectory, speed, paper))| Table3Row {
            trajectory,
            speed,
            paper,
            rmse: [0, 1, 2].map(|v| mean_of(&jobs, &m, i, v, |m| Some(m.rmse)).unwrap_or(f64::NAN)),
            notes: [0, 1, 2].map(|v| notes_of(&jobs, &m, i, v)),
        })
        .collect())
}

/// The Table II section, with Figs. 7 and 8 of the paper's three low-speed rows.
pub fn table2_section(ctx: &Ctx, rows: &[Table2Row]) -> Section {
    let n = ctx.seeds.trials.len();
    let trials = if n == 1 {
        "1 trial".to_string()
    } else {
        format!("mean of {n} trials")
    };
    let mut b = String::new();
    let _ = writeln!(
        b,
        "RMSE of ‖p_ref − p‖ (mm) over the tracked part of each run, {trials} (noise seeds {}), FF+FB with softctl's default feedback map (the static map's Jacobian, docs/feedback.md) and softctl's default gains: those `softctl identify` chose on the learned model (K_P = {}, K_I = {}), refined on the model for each row's trajectory within the same margins (each run's gains are in its summary.json; docs/stability.md). Δ on the RMSE. Beside it, the same rows with the paper's gains K_P = 2, K_I = 5 and with the literal map M = C S_z B S_u⁻¹.\n",
        ctx.seeds
            .trials
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        model_gains(ctx).0,
        model_gains(ctx).1
    );
    let mut t = Table::new(
        &[
            "trajectory",
            "speed (mm/s)",
            "ours",
            "paper",
            "Δ (mm)",
            "Δ %",
            "trials",
            "vs noise-free tip",
            "measurement noise",
            "paper's gains (2, 5)",
            "literal `paper` map",
        ],
        1,
    );
    for r in rows {
        t.row([
            r.trajectory.into(),
            format!("{}", r.speed),
            format!("**{}**", cell(Some(r.rmse), !r.notes[0].is_empty())),
            format!("{:.2}", r.paper),
            delta(Some(r.rmse), r.paper, 2),
            delta_pct(Some(r.rmse), r.paper),
            r.trials
                .iter()
                .map(|v| num(Some(*v), 2))
                .collect::<Vec<_>>()
                .join(" / "),
            num(r.rmse_true, 2),
            num(r.noise, 2),
            cell(Some(r.paper_gains), !r.notes[1].is_empty()),
            cell(Some(r.paper_map), !r.notes[2].is_empty()),
        ]);
    }
    let _ = writeln!(b, "{t}");
    let notes: Vec<String> = rows.iter().flat_map(|r| r.notes.concat()).collect();
    b.push_str(&footnote(&notes));
    let _ = writeln!(
        b,
        "\"measurement noise\" is the RMS of measured − noise-free tip over the same runs, and \"vs noise-free tip\" scores the same runs against what a perfect motion capture would have seen; both need the simulator's ground truth. The errors add in quadrature, so at low speed about {} mm of the measured RMSE is the motion capture's noise, which no controller can remove (see [differences](#differences)).\n",
        num(rows.first().and_then(|r| r.noise), 1)
    );
    let _ = writeln!(
        b,
        "### Figs. 7-8: the paper's three low-speed rows (trial 1)\n\nDesired and measured tip paths (Fig. 7, here as two projections) and x, y, z histories (Fig. 8) for the staircase (6.5 mm/s), helix (10 mm/s) and lemniscate (10 mm/s).\n"
    );
    for (name, speed) in [("staircase", 6.5), ("helix", 10.0), ("lemniscate", 10.0)] {
        let d = format!("runs/table2_{}", tag(name, speed));
        let _ = writeln!(
            b,
            "![Fig. 7: {name} at {speed} mm/s, desired vs measured, X_A-Y_A]({d}/path_xy.svg)\n![Fig. 7: {name} at {speed} mm/s, X_A-Z_A]({d}/path_xz.svg)\n![Fig. 8: {name} at {speed} mm/s, x, y, z histories]({d}/history.svg)\n"
        );
    }
    let _ = writeln!(
        b,
        "The 100 mm/s rows: [helix]({}/history.svg), [lemniscate]({}/history.svg); every run's log and figures are in its folder under `runs/` ([raw data](#files)).",
        format_args!("runs/table2_{}", tag("helix", 100.0)),
        format_args!("runs/table2_{}", tag("lemniscate", 100.0)),
    );
    Section::new("table2", "Table II: reference tracking (Section IV-A)", b)
}

/// The Table III section.
pub fn table3_section(rows: &[Table3Row]) -> Section {
    let mut b = String::new();
    let _ = writeln!(
        b,
        "RMSE (mm) of the controller's parts alone and together, default map and gains, same trials as Table II. Δ = ours − paper per column, mm. FB only and the literal map run without the divergence guard so their RMSE is comparable (docs/tracking.md).\n"
    );
    let mut t = Table::new(
        &[
            "trajectory",
            "speed (mm/s)",
            "FF only: ours",
            "paper",
            "Δ",
            "FB only: ours",
            "paper",
            "Δ",
            "FF+FB: ours",
            "paper",
            "Δ",
            "paper's order FF > FB > FF+FB",
        ],
        1,
    );
    for r in rows {
        let mut cells = vec![r.trajectory.to_string(), format!("{}", r.speed)];
        for i in 0..3 {
            let v = cell(Some(r.rmse[i]), !r.notes[i].is_empty());
            let v = if i == 2 { format!("**{v}**") } else { v };
            cells.push(v);
            cells.push(format!("{:.2}", r.paper[i]));
            cells.push(delta(Some(r.rmse[i]), r.paper[i], 2));
        }
        let order = r.rmse[2] < r.rmse[1] && r.rmse[1] < r.rmse[0];
        cells.push(if order { "yes" } else { "no" }.into());
        t.row(cells);
    }
    let _ = writeln!(b, "{t}");
    let notes: Vec<String> = rows.iter().flat_map(|r| r.notes.concat()).collect();
    b.push_str(&footnote(&notes));
    let lower = rows
        .iter()
        .all(|r| r.rmse[0] < r.paper[0] && r.rmse[1] < r.paper[1]);
    let _ = writeln!(
        b,
        "The paper's finding is the order of the three (right-hand column): feedback matters more than feedforward, and both together are best.{} FB only has no feedforward pressure to linearise at and inverts the Jacobian at the pressure-cube centre; near the rest pose it oscillates for about 1.5 s after the start (docs/tracking.md).",
        if lower {
            " The parts alone score lower than on the rig on every row; the paper's rig is not available to say which of its properties (hysteresis, drift, marker noise) costs the feedforward the difference."
        } else {
            ""
        }
    );
    Section::new("table3", "Table III: ablation", b)
}

/// `summary.json` → `table2`.
pub fn table2_json(rows: &[Table2Row]) -> serde_json::Value {
    json!(
        rows.iter()
            .map(|r| json!({
                "trajectory": r.trajectory,
                "speed": r.speed,
                "rmse_mm": r.rmse,
                "paper": r.paper,
                "vs_paper": compare_json(Some(r.rmse), r.paper),
                "trials": r.trials,
                "rmse_true_mm": r.rmse_true,
                "noise_rms_mm": r.noise,
                "rmse_paper_gains_mm": r.paper_gains,
                "rmse_paper_map_mm": r.paper_map,
                "run": r.dir,
                "notes": r.notes.concat(),
            }))
            .collect::<Vec<_>>()
    )
}

/// `summary.json` → `table3`.
pub fn table3_json(rows: &[Table3Row]) -> serde_json::Value {
    json!(
        rows.iter()
            .map(|r| json!({
                "trajectory": r.trajectory,
                "speed": r.speed,
                "ff": r.rmse[0],
                "fb": r.rmse[1],
                "ff_fb": r.rmse[2],
                "paper": r.paper,
                "vs_paper": {
                    "ff": compare_json(Some(r.rmse[0]), r.paper[0]),
                    "fb": compare_json(Some(r.rmse[1]), r.paper[1]),
                    "ff_fb": compare_json(Some(r.rmse[2]), r.paper[2]),
                },
                "order_as_paper": r.rmse[2] < r.rmse[1] && r.rmse[1] < r.rmse[0],
                "notes": r.notes.concat(),
            }))
            .collect::<Vec<_>>()
    )
}
