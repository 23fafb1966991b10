//! The interactive experiments of Section IV-B of Kumar & Barth on any plant: user-guided
//! tracking of a smooth and a step-like user motion (Fig. 9: peak reference accelerations
//! 9.18 and 25.92 m/s², RMSE 10.1 and 16.8 mm) and obstacle avoidance during a 0.1 Hz
//! circle with an obstacle crossing the path four times (Fig. 10).
//!
//! Entry point: [`experiments`], which `reproduce` calls ([`sections`] and [`json`] give
//! its part of the report); every run is an ordinary
//! `softctl track` run (the user motions as `path:` files, the obstacle as `--obstacle`),
//! so each can be rerun by hand from the files it leaves.

use crate::observe::{Observer, Progress};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::Vector3;
use serde_json::json;
use softctl_core::reference::trajectory::{ReachableBand, Trajectory};
use softctl_core::reference::user_motion::{UserMotionConfig, user_motion};

use crate::guided::ObstacleStats;
use crate::model_io::read_model;
use crate::paper;
use crate::report::{Section, Table, compare_json, delta, delta_pct, num};
use crate::reproduce::{Ctx, parallel};
use crate::track::track_with_trips;
use crate::track::{self, InversionArg, ObstacleDistanceArg};

/// Obstacle speed along its line, mm/s.
pub const OBSTACLE_SPEED: f64 = 20.0;

/// How far from the circle's centre the obstacle turns back, mm (beyond r_out of any point
/// of the circle, so the nominal reference returns between the crossings).
pub const OBSTACLE_REACH: f64 = 250.0;

/// The report sections of these experiments (anchor, title), also when they fail.
pub const SECTIONS: [(&str, &str); 2] = [
    ("user-motion", "User-guided tracking (Section IV-B, Fig. 9)"),
    ("obstacle", "Obstacle avoidance (Section IV-B, Fig. 10)"),
];

/// Closed-loop runs of [`experiments`]: two user motions, the obstacle with L from the
/// reference and from the measured tip.
pub const RUNS: usize = 4;

/// The obstacle path of the Fig. 10 experiment for the circle `circle` (50 Hz samples):
/// a straight line through the circle's centre along X_A at the circle's height, travelled
/// at [`OBSTACLE_SPEED`] out to ±[`OBSTACLE_REACH`] and back — two passes, each crossing the
/// circle twice. Each pass is timed to meet the tip side-on: its centre is crossed when the
/// nominal reference is furthest from the line and moving against the obstacle, as a person
/// would sweep a hand across the path.
pub fn obstacle_crossing_path(circle: &Trajectory, dt: f64) -> Vec<(f64, Vector3<f64>)> {
    let ts = circle.tracking_start();
    // centre and radius from one turn (10 s at 0.1 Hz)
    let turn: Vec<Vector3<f64>> = (0..500)
        .map(|k| circle.position(ts + 1.5 + k as f64 * 0.02))
        .collect();
    let centre = turn.iter().sum::<Vector3<f64>>() / turn.len() as f64;
    // pass 1 centred at the first maximum of y after ts + 15 s; pass 2 2.5 turns later,
    // where the reference is at the opposite side and moves the other way
    let t_c1 = (0..500)
        .map(|k| ts + 15.0 + k as f64 * 0.02)
        .max_by(|a, b| {
            let ya = circle.position(*a).y;
            let yb = circle.position(*b).y;
            ya.total_cmp(&yb)
        })
        .unwrap_or(ts + 15.0);
    let t_c2 = t_c1 + 25.0;
    // the obstacle moves against the reference's x velocity at the crossing
    let d1 = -circle.velocity(t_c1).x.signum();
    let half = OBSTACLE_REACH / OBSTACLE_SPEED;
    let end = t_c2 + half + 2.0;
    let n = (end / dt).ceil() as usize;
    (0..=n)
        .map(|k| {
            let t = k as f64 * dt;
            let x = if t < t_c1 + half {
                (d1 * OBSTACLE_SPEED * (t - t_c1)).clamp(-OBSTACLE_REACH, OBSTACLE_REACH)
            } else {
                (-d1 * OBSTACLE_SPEED * (t - t_c2)).clamp(-OBSTACLE_REACH, OBSTACLE_REACH)
            };
            (t, Vector3::new(centre.x + x, centre.y, centre.z))
        })
        .collect()
}

fn write_path(path: &Path, samples: &[(f64, Vector3<f64>)]) -> Result<()> {
    let mut s = String::from("t,x,y,z\n");
    for (t, p) in samples {
        writeln!(s, "{t:.4},{:.4},{:.4},{:.4}", p.x, p.y, p.z)?;
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

/// One user-guided run (Fig. 9).
#[derive(Debug, Clone)]
pub struct UserRun {
    /// `smooth` or `step-like`.
    pub name: &'static str,
    /// Peak reference acceleration on the 50 Hz samples, m/s².
    pub peak: f64,
    /// Tracking RMSE, mm.
    pub rmse: f64,
    /// RMSE against the noise-free tip, mm (simulator only).
    pub rmse_true: Option<f64>,
    /// Largest error, mm.
    pub max_error: f64,
    /// Time with a saturated command, s.
    pub saturation: f64,
    /// The paper's peak acceleration, m/s².
    pub paper_peak: f64,
    /// The paper's RMSE, mm.
    pub paper_rmse: f64,
    /// Time scale applied to reach the peak.
    pub time_scale: f64,
    /// Run folder relative to the report.
    pub dir: String,
}

/// One obstacle run (Fig. 10).
#[derive(Debug, Clone)]
pub struct ObstacleRun {
    /// Where L is measured from.
    pub variant: ObstacleDistanceArg,
    /// The obstacle layer's numbers.
    pub stats: ObstacleStats,
    /// Largest step of the controller's reference between samples, mm.
    pub max_reference_step: Option<f64>,
    /// Largest step of the nominal circle, mm.
    pub nominal_step: f64,
    /// RMSE against the modified reference, mm.
    pub rmse: f64,
    /// Run folder relative to the report.
    pub dir: String,
}

/// The Section IV-B results.
#[derive(Debug, Clone)]
pub struct Interactive {
    /// Smooth, then step-like.
    pub user: Vec<UserRun>,
    /// L from the nominal reference (softctl's default), then from the measured tip (the
    /// paper, literally).
    pub obstacle: Vec<ObstacleRun>,
}

/// A run of the stage, prepared.
enum Job {
    User {
        name: &'static str,
        paper: (f64, f64),
        peak: f64,
        time_scale: f64,
        args: Box<track::TrackSpec>,
    },
    Obstacle {
        variant: ObstacleDistanceArg,
        args: Box<track::TrackSpec>,
    },
}

enum Done {
    User(UserRun),
    Obstacle(ObstacleRun),
}

/// Runs the user-guided and obstacle experiments on the context's plant with its model;
/// run folders go under `runs/` (`user_smooth`, `user_step-like`, `obstacle_circle`,
/// `obstacle_circle_paper_tip`), each an ordinary `softctl track` run; the runs' remarks
/// go to `observer`.
pub(crate) fn experiments(
    ctx: &Ctx,
    bar: &dyn Progress,
    observer: &dyn Observer,
) -> Result<Interactive> {
    let learned = read_model(&ctx.model)?;
    let rest = {
        let (plant, _) = crate::plant_spec::open(&ctx.plant, ctx.seeds.interactive_noise)?;
        let tip = plant.info().initial.tip;
        drop(plant);
        tip.unwrap_or_else(|| learned.map.predict(&Vector3::zeros()))
    };
    let base = |trajectory: String, out: PathBuf| {
        let mut a = ctx.track_args();
        a.seed = ctx.seeds.interactive_noise;
        a.trajectory = trajectory;
        a.out = out;
        // the paper's user-guided experiments ran the real-time Gauss-Newton solver
        a.inversion = InversionArg::Realtime;
        a
    };
    let band = ReachableBand::new(&learned.workspace, rest)?;
    let mut jobs = Vec::new();
    for (&(name, paper_acc, paper_rmse), config) in paper::USER_MOTION.iter().zip([
        UserMotionConfig::paper_smooth(),
        UserMotionConfig::paper_step_like(),
    ]) {
        let dir = ctx.runs.join(format!("user_{name}"));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let config = UserMotionConfig {
            seed: ctx.seeds.user_motion_paths,
            ..config
        };
        let motion = user_motion(&band, &config)?;
        let path = dir.join("path.csv");
        std::fs::write(&path, motion.to_path_csv())
            .with_context(|| format!("cannot write {}", path.display()))?;
        jobs.push(Job::User {
            name,
            paper: (paper_acc, paper_rmse),
            peak: motion.peak_acceleration / 1000.0,
            time_scale: motion.time_scale,
            args: Box::new(base(format!("path:{}", path.display()), dir)),
        });
    }
    let circle = Trajectory::circle(&learned.workspace, rest, 0.1)?;
    let obstacle = obstacle_crossing_path(&circle, softctl_core::DT);
    for (variant, folder) in [
        (ObstacleDistanceArg::Reference, "obstacle_circle"),
        (ObstacleDistanceArg::Tip, "obstacle_circle_paper_tip"),
    ] {
        let dir = ctx.runs.join(folder);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let obstacle_file = dir.join("obstacle.csv");
        write_path(&obstacle_file, &obstacle)?;
        let mut args = base("circle".into(), dir);
        args.obstacle = Some(obstacle_file);
        args.obstacle_distance = variant;
        jobs.push(Job::Obstacle {
            variant,
            args: Box::new(args),
        });
    }
    let rel = |p: &Path| p.strip_prefix(&ctx.out).unwrap_or(p).display().to_string();
    let done = parallel(ctx.jobs, &jobs, bar, |job| match job {
        Job::User {
            name,
            paper,
            peak,
            time_scale,
            args,
        } => {
            // a guided run, so the summary has the reference step
            let (s, _) = track_with_trips(args, observer)?;
            Ok(Done::User(UserRun {
                name,
                peak: *peak,
                rmse: s.rmse_mm,
                rmse_true: s.rmse_true_mm,
                max_error: s.max_error_mm,
                saturation: s.saturation_s,
                paper_peak: paper.0,
                paper_rmse: paper.1,
                time_scale: *time_scale,
                dir: rel(&args.out),
            }))
        }
        Job::Obstacle { variant, args } => {
            let (s, rows) = track_with_trips(args, observer)?;
            let stats = s
                .obstacle
                .context("the obstacle run reported no obstacle numbers")?;
            let nominal_step = rows
                .windows(2)
                .map(|w| (w[1].reference.nominal - w[0].reference.nominal).norm())
                .fold(0.0, f64::max);
            Ok(Done::Obstacle(ObstacleRun {
                variant: *variant,
                stats,
                max_reference_step: s.max_reference_step_mm,
                nominal_step,
                rmse: s.rmse_mm,
                dir: rel(&args.out),
            }))
        }
    })?;
    let mut out = Interactive {
        user: Vec::new(),
        obstacle: Vec::new(),
    };
    for d in done {
        match d {
            Done::User(u) => out.user.push(u),
            Done::Obstacle(o) => out.obstacle.push(o),
        }
    }
    Ok(out)
}

/// The sections: user-guided tracking (Fig. 9) and obstacle avoidance (Fig. 10).
pub fn sections(r: &Interactive) -> Vec<Section> {
    let mut b = String::new();
    let _ = writeln!(
        b,
        "Recorded-like user motions (`core/src/reference/user_motion.rs`: seeded waypoints in the reachable band, quintic transitions, time-scaled to the paper's peak acceleration measured on the 50 Hz samples), tracked with the paper's controller at softctl's default gains (the model's, refined on the model for each motion; real-time Gauss-Newton inversion) behind the same guards as every run. Δ = ours − paper.\n"
    );
    let mut t = Table::new(
        &[
            "motion",
            "peak acceleration, ours (m/s²)",
            "paper",
            "Δ",
            "RMSE, ours (mm)",
            "paper",
            "Δ (mm)",
            "Δ %",
            "vs noise-free tip",
            "max error (mm)",
        ],
        1,
    );
    for u in &r.user {
        t.row([
            u.name.into(),
            format!("{:.2}", u.peak),
            format!("{:.2}", u.paper_peak),
            delta(Some(u.peak), u.paper_peak, 2),
            format!("**{}**", num(Some(u.rmse), 2)),
            format!("{:.1}", u.paper_rmse),
            delta(Some(u.rmse), u.paper_rmse, 1),
            delta_pct(Some(u.rmse), u.paper_rmse),
            num(u.rmse_true, 2),
            format!("{:.1}", u.max_error),
        ]);
    }
    let _ = writeln!(b, "{t}");
    for u in &r.user {
        let _ = writeln!(
            b,
            "![Fig. 9: {} user motion, reference and measured x, y, z]({}/history.svg)",
            u.name, u.dir
        );
    }
    let _ = writeln!(
        b,
        "\nBoth motions stay stable (no divergence, bounded commands). Why the numbers and their order differ from the paper's: [differences](#differences). Paths: `runs/user_*/path.csv`."
    );
    let mut out = vec![Section::new(SECTIONS[0].0, SECTIONS[0].1, b)];

    let mut b = String::new();
    let (r_in, r_out, crossings) = paper::OBSTACLE;
    let _ = writeln!(
        b,
        "0.1 Hz circle; the obstacle sweeps along X_A through the circle's centre at {OBSTACLE_SPEED} mm/s out to ±{OBSTACLE_REACH} mm and back, crossing the path {crossings} times (`runs/obstacle_circle/obstacle.csv`); r_in = {r_in} mm, r_out = {r_out} mm as in the paper. softctl measures L from the nominal reference (the default): the blended reference is then a continuous function of the reference and the obstacle, never closer than r_in to it. The paper measures L from the measured tip, the second column, which closes a loop through the plant and makes the reference jump when the tip is released (core/src/reference/obstacle.rs and docs/live.md derive it). The paper gives its result in words; its column says what it reports.\n"
    );
    let mut t = Table::new(
        &[
            "quantity",
            "ours: L from the nominal reference (default)",
            "ours: L from the measured tip (the paper, literally)",
            "paper",
            "difference (default)",
        ],
        5,
    );
    if let [def, tip] = r.obstacle.as_slice() {
        let min = |o: &ObstacleRun| o.stats.min_distance_mm;
        t.row([
            "smallest measured tip-obstacle distance L (mm)".into(),
            format!("**{:.1}**", min(def)),
            format!("**{:.1}**", min(tip)),
            format!("≥ r_in = {r_in} (\"maintained the prescribed minimum separation\")"),
            if min(def) >= r_in {
                format!("met, {:+.1} mm of margin", min(def) - r_in)
            } else {
                format!("**not met**, {:+.1} mm", min(def) - r_in)
            },
        ]);
        t.row([
            "smallest distance of the noise-free tip (mm)".into(),
            num(def.stats.min_distance_true_mm, 1),
            num(tip.stats.min_distance_true_mm, 1),
            "".into(),
            "".into(),
        ]);
        t.row([
            "largest ‖p_mod − p_ref‖ while L ≥ r_out (mm)".into(),
            format!("{:.3}", def.stats.max_deviation_beyond_r_out_mm),
            format!("{:.3}", tip.stats.max_deviation_beyond_r_out_mm),
            "0 (returns to the nominal reference)".into(),
            if def.stats.max_deviation_beyond_r_out_mm < 1e-6 {
                "same".into()
            } else {
                "differs".into()
            },
        ]);
        let step = |o: &ObstacleRun| num(o.max_reference_step, 2);
        t.row([
            "largest reference step between samples (mm)".into(),
            step(def),
            step(tip),
            format!("no discontinuity (nominal circle: {:.2})", def.nominal_step),
            if def.max_reference_step.unwrap_or(f64::INFINITY) < 2.0 * def.nominal_step + 0.1 {
                "same: continuous".into()
            } else {
                "differs".into()
            },
        ]);
        t.row([
            "active intervals (w > 0)".into(),
            format!(
                "{} ({:.1} s in all)",
                def.stats.active_intervals, def.stats.active_s
            ),
            format!(
                "{} ({:.1} s in all)",
                tip.stats.active_intervals, tip.stats.active_s
            ),
            format!("{crossings} displacements"),
            format!("{:+}", def.stats.active_intervals as i64 - crossings as i64),
        ]);
        t.row([
            "tracking RMSE against the modified reference (mm)".into(),
            format!("{:.2}", def.rmse),
            format!("{:.2}", tip.rmse),
            "".into(),
            "".into(),
        ]);
    }
    let _ = writeln!(b, "{t}");
    let _ = writeln!(
        b,
        "![Fig. 10(a): positions with the obstacle, L from the nominal reference](runs/obstacle_circle/fig10_positions.svg)\n![Fig. 10(b): distance L(t) with r_in, r_out and the active intervals](runs/obstacle_circle/fig10_distance.svg)\n![Fig. 10(b) with L from the measured tip, as the paper writes it](runs/obstacle_circle_paper_tip/fig10_distance.svg)\n"
    );
    out.push(Section::new(SECTIONS[1].0, SECTIONS[1].1, b));
    out
}

/// `summary.json` → `interactive`.
pub fn json(r: &Interactive) -> serde_json::Value {
    let user: Vec<serde_json::Value> = r
        .user
        .iter()
        .map(|u| {
            json!({
                "motion": u.name,
                "peak_acceleration_m_s2": u.peak,
                "rmse_mm": u.rmse,
                "rmse_true_mm": u.rmse_true,
                "max_error_mm": u.max_error,
                "saturation_s": u.saturation,
                "paper_peak_acceleration_m_s2": u.paper_peak,
                "paper_rmse_mm": u.paper_rmse,
                "peak_vs_paper": compare_json(Some(u.peak), u.paper_peak),
                "rmse_vs_paper": compare_json(Some(u.rmse), u.paper_rmse),
                "time_scale": u.time_scale,
                "run": u.dir,
            })
        })
        .collect();
    let obstacle: Vec<serde_json::Value> = r
        .obstacle
        .iter()
        .map(|o| {
            json!({
                "distance_from": format!("{:?}", o.variant).to_lowercase(),
                "stats": o.stats,
                "min_distance_vs_r_in": compare_json(Some(o.stats.min_distance_mm), paper::OBSTACLE.0),
                "max_reference_step_mm": o.max_reference_step,
                "nominal_max_reference_step_mm": o.nominal_step,
                "rmse_mm": o.rmse,
                "run": o.dir,
            })
        })
        .collect();
    json!({ "user_motion": user, "obstacle": obstacle })
}
