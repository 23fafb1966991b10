//! The interactive experiments of Section IV-B of Kumar & Barth on the simulator: user-guided
//! tracking of a smooth and a step-like user motion (Fig. 9: peak reference accelerations
//! 9.18 and 25.92 m/s², RMSE 10.1 and 16.8 mm) and obstacle avoidance during a 0.1 Hz
//! circle with an obstacle crossing the path four times (Fig. 10).
//!
//! Entry point: [`experiments`], which `reproduce` calls; every run is an ordinary
//! `softctl track` run (the user motions as `path:` files, the obstacle as `--obstacle`),
//! so each can be rerun by hand from the files it leaves.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::Vector3;
use serde_json::json;
use softctl_core::Plant;
use softctl_core::trajectory::{ReachableBand, Trajectory};
use softctl_core::user_motion::{UserMotionConfig, user_motion};

use crate::guided::track_guided;
use crate::model_io::read_model;
use crate::plant_spec::PlantArgs;
use crate::track::{self, InversionArg, MapArg, ModeArg};

/// The paper's user-guided results: (name, peak acceleration m/s², RMSE mm).
pub const PAPER_USER_MOTION: [(&str, f64, f64); 2] =
    [("smooth", 9.18, 10.1), ("step-like", 25.92, 16.8)];

/// Obstacle speed along its line, mm/s.
pub const OBSTACLE_SPEED: f64 = 20.0;

/// How far from the circle's centre the obstacle turns back, mm (beyond r_out of any point
/// of the circle, so the nominal reference returns between the crossings).
pub const OBSTACLE_REACH: f64 = 250.0;

fn sim_args(model: &Path, unit: u64, trajectory: String, out: PathBuf) -> track::Args {
    track::Args {
        model: model.to_path_buf(),
        plant: PlantArgs {
            plant: "sim".into(),
            unit,
            sim_params: None,
            hello_timeout: 10.0,
            step_timeout: 2.0,
            rate_limit: None,
        },
        seed: 1,
        trajectory,
        speed: 10.0,
        mode: ModeArg::FfFb,
        kp: softctl_core::feedback::DEFAULT_KP,
        ki: softctl_core::feedback::DEFAULT_KI,
        feedback_map: MapArg::Jacobian,
        // the paper's user-guided experiments ran the real-time Gauss-Newton solver
        inversion: InversionArg::Realtime,
        plain_pi: false,
        duration: None,
        out,
        json: false,
        no_guard: false,
        controller: track::ControllerArg::Pi,
        mpc: track::MpcArgs::default(),
        obstacle: None,
        obstacle_distance: track::ObstacleDistanceArg::Reference,
        realtime: false,
        spin_us: 500,
    }
}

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

/// One obstacle run: its statistics, summary, the nominal circle's largest step, its folder.
type ObstacleRun = (crate::guided::ObstacleStats, track::Summary, f64, PathBuf);

fn write_path(path: &Path, samples: &[(f64, Vector3<f64>)]) -> Result<()> {
    let mut s = String::from("t,x,y,z\n");
    for (t, p) in samples {
        writeln!(s, "{t:.4},{:.4},{:.4},{:.4}", p.x, p.y, p.z)?;
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

/// Runs the user-guided and obstacle experiments on sim unit `unit` with the model at
/// `model`; run folders go under `runs/`, the report section is appended to `md`, and the
/// numbers are returned as JSON (`user_motion`, `obstacle`).
pub fn experiments(
    md: &mut String,
    model: &Path,
    unit: u64,
    runs: &Path,
) -> Result<serde_json::Value> {
    let (_, learned) = read_model(model)?;
    let rest = {
        let sim = softctl_sim::Simulator::new(softctl_sim::SimParams::unit(unit), 1)?;
        sim.info()
            .initial
            .tip
            .unwrap_or_else(|| learned.map.predict(&Vector3::zeros()))
    };
    let band = ReachableBand::new(&learned.workspace, rest)?;
    writeln!(md, "## Section IV-B: user-guided tracking (Fig. 9)\n")?;
    writeln!(
        md,
        "Recorded-like user motions (`core/src/user_motion.rs`: seeded waypoints in the reachable band, quintic transitions, time-scaled to the paper's peak acceleration measured on the 50 Hz samples), tracked with the paper's controller at softctl's default gains (K_P = 2, K_I = 10, real-time Gauss-Newton inversion) on noise seed 1.\n"
    )?;
    writeln!(
        md,
        "| motion | peak acceleration (m/s²) | RMSE (mm) | max error (mm) | paper peak | paper RMSE |\n|---|---|---|---|---|---|"
    )?;
    let mut user = Vec::new();
    for ((name, paper_acc, paper_rmse), config) in PAPER_USER_MOTION.iter().zip([
        UserMotionConfig::paper_smooth(),
        UserMotionConfig::paper_step_like(),
    ]) {
        let dir = runs.join(format!("user_{name}"));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let motion = user_motion(&band, &config)?;
        let path = dir.join("path.csv");
        std::fs::write(&path, motion.to_path_csv())
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("    user motion: {name}");
        let mut args = sim_args(model, unit, format!("path:{}", path.display()), dir.clone());
        // a guided run, so the summary has the reference step
        args.obstacle = None;
        let (s, _) = track_guided(&args)?;
        let peak = motion.peak_acceleration / 1000.0;
        writeln!(
            md,
            "| {name} | {peak:.2} | **{:.2}** | {:.1} | {paper_acc} | {paper_rmse} |",
            s.rmse_mm, s.max_error_mm
        )?;
        user.push(json!({"motion": name, "peak_acceleration_m_s2": peak, "rmse_mm": s.rmse_mm,
            "rmse_true_mm": s.rmse_true_mm, "max_error_mm": s.max_error_mm, "saturation_s": s.saturation_s,
            "paper_peak_acceleration_m_s2": paper_acc, "paper_rmse_mm": paper_rmse,
            "time_scale": motion.time_scale, "run": dir.display().to_string()}));
    }
    writeln!(
        md,
        "\nHistories: `runs/user_smooth/history.svg`, `runs/user_step-like/history.svg`.\n"
    )?;
    // obstacle experiment, with L from the measured tip (the paper) and from the reference
    let circle = Trajectory::circle(&learned.workspace, rest, 0.1)?;
    let obstacle = obstacle_crossing_path(&circle, softctl_core::DT);
    let mut results = Vec::new();
    for (variant, folder) in [
        (track::ObstacleDistanceArg::Reference, "obstacle_circle"),
        (track::ObstacleDistanceArg::Tip, "obstacle_circle_paper_tip"),
    ] {
        let dir = runs.join(folder);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let obstacle_file = dir.join("obstacle.csv");
        write_path(&obstacle_file, &obstacle)?;
        eprintln!("    obstacle avoidance on the 0.1 Hz circle, L from the {variant:?}");
        let mut args = sim_args(model, unit, "circle".into(), dir.clone());
        args.obstacle = Some(obstacle_file);
        args.obstacle_distance = variant;
        let (s, rows) = track_guided(&args)?;
        let o = s
            .obstacle
            .context("the obstacle run reported no obstacle numbers")?;
        let nominal_step = rows
            .windows(2)
            .map(|w| (w[1].reference.nominal - w[0].reference.nominal).norm())
            .fold(0.0, f64::max);
        results.push((o, s, nominal_step, dir));
    }
    let (r_in, r_out) = (results[0].0.r_in_mm, results[0].0.r_out_mm);
    writeln!(md, "## Section IV-B: obstacle avoidance (Fig. 10)\n")?;
    writeln!(
        md,
        "0.1 Hz circle; the obstacle sweeps along X_A through the circle's centre at {OBSTACLE_SPEED} mm/s out to ±{OBSTACLE_REACH} mm and back, crossing the path four times (`runs/obstacle_circle/obstacle.csv`). r_in = {r_in} mm, r_out = {r_out} mm. softctl measures L from the nominal reference (the default): the blended reference is then a continuous function of the reference and the obstacle, and never closer than r_in to it. The paper measures L from the measured tip, the second column, which closes a loop through the plant and makes the reference jump when the tip is released (core/src/obstacle.rs and docs/live.md derive it).\n"
    )?;
    writeln!(
        md,
        "| quantity | L from the nominal reference (default) | L from the measured tip (the paper, literally) | acceptance |\n|---|---|---|---|"
    )?;
    let cell =
        |f: &dyn Fn(&ObstacleRun) -> String| format!("{} | {}", f(&results[0]), f(&results[1]));
    writeln!(
        md,
        "| smallest measured tip-obstacle distance L | {} | ≥ r_in − 5 = {:.0} mm |",
        cell(&|r| format!("**{:.1} mm**", r.0.min_distance_mm)),
        r_in - 5.0
    )?;
    writeln!(
        md,
        "| smallest distance of the noise-free tip | {} | |",
        cell(&|r| r
            .0
            .min_distance_true_mm
            .map_or("-".into(), |v| format!("{v:.1} mm")))
    )?;
    writeln!(
        md,
        "| largest \\|p_mod − p_ref\\| while the blend's L ≥ r_out | {} | 0 (nominal reference restored) |",
        cell(&|r| format!("{:.3} mm", r.0.max_deviation_beyond_r_out_mm))
    )?;
    writeln!(
        md,
        "| largest reference step between samples | {} | no discontinuity (nominal circle: {:.2} mm) |",
        cell(&|r| format!("{:.2} mm", r.1.max_reference_step_mm.unwrap_or(f64::NAN))),
        results[0].2
    )?;
    writeln!(
        md,
        "| active intervals (w > 0) | {} | |",
        cell(&|r| format!("{} ({:.1} s in all)", r.0.active_intervals, r.0.active_s))
    )?;
    writeln!(
        md,
        "| tracking RMSE against the modified reference | {} | |\n",
        cell(&|r| format!("{:.2} mm", r.1.rmse_mm))
    )?;
    writeln!(
        md,
        "![distance](runs/obstacle_circle/fig10_distance.svg)\n![positions](runs/obstacle_circle/fig10_positions.svg)\n![distance, L from the measured tip](runs/obstacle_circle_paper_tip/fig10_distance.svg)\n"
    )?;
    let obstacle_json: Vec<serde_json::Value> = results
        .iter()
        .map(|(o, s, nominal_step, dir)| {
            json!({
                "stats": o,
                "max_reference_step_mm": s.max_reference_step_mm,
                "nominal_max_reference_step_mm": nominal_step,
                "rmse_mm": s.rmse_mm,
                "run": dir.display().to_string(),
            })
        })
        .collect();
    Ok(json!({
        "user_motion": user,
        "obstacle": obstacle_json,
    }))
}
