//! The report's "beyond the paper" section (issue 9): MPC on the learned model and
//! stability-constrained gain tuning against the paper's PI on the default unit, and a
//! reduced robustness study over fabricated units (the full one: `softctl robustness`,
//! docs/robustness.md).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use nalgebra::Vector3;
use serde_json::json;
use softctl_core::feedback::Gains;
use softctl_core::tuning::{TuneSettings, tune};

use crate::model_io::read_model;
use crate::plant_spec::PlantArgs;
use crate::track;

/// Runs the section: `model` is the reproduce model (t_r = 2), `model5` the same record
/// identified with t_r = 5; `units` fabricated units for the robustness table (0: none).
pub fn beyond(
    model: &Path,
    model5: &Path,
    plant: &PlantArgs,
    runs: &Path,
    units: u64,
) -> Result<(String, serde_json::Value)> {
    let (_, learned) = read_model(model)?;
    let (_, learned5) = read_model(model5)?;
    let mut md = String::new();
    writeln!(
        md,
        "Not in the paper: its Discussion names these as next steps. Same plant, same trajectories, same noise seeds (1-3) as Table II.\n"
    )?;
    // tuning on the t_r = 5 model, verified and backed off on the plant (softctl tune)
    let rest = {
        let (p, _) = crate::plant_spec::open(plant, 1)?;
        p.info()
            .initial
            .tip
            .unwrap_or_else(|| learned.map.predict(&Vector3::zeros()))
    };
    let tasks = crate::tune::tasks(&learned5, "helix:100,lemniscate:100", rest)?;
    let points = crate::tune::points(&learned5, &tasks);
    let tuned = tune(
        &learned5,
        &points,
        &tasks,
        &Gains::default_jacobian(),
        &TuneSettings::default(),
    )?;
    let (g, backoff) = crate::tune::back_off(&tuned.best.gains, 8, |g| {
        let mut any = false;
        for t in &tasks {
            any |= crate::tune::verify(&learned, plant, t, g)?.1;
        }
        Ok(any)
    })?;
    let mut rho = 0.0f64;
    for p in &points {
        rho = rho.max(p.rho(&g)?);
    }
    let (kp, ki) = (g.k_p.diagonal().mean(), g.k_i.diagonal().mean());
    // the four controllers on both trajectories, 3 seeds, through `softctl track`
    let mut rows = Vec::new();
    let mut notes: Vec<String> = Vec::new();
    writeln!(
        md,
        "| trajectory | PI, paper gains (2, 5) | PI, default (2, 10) | PI, tuned ({kp:.2}, {ki:.1}) | MPC (N = 15) | tuned / paper | MPC / paper | MPC step median / max (wall) |\n|---|---|---|---|---|---|---|---|"
    )?;
    for (name, speed) in [("helix", 100.0), ("lemniscate", 100.0)] {
        let mut mean = [0.0f64; 4];
        let mut step = (0.0f64, 0.0f64);
        for seed in 1..=3u64 {
            for (i, (ctl, kp_i, ki_i)) in [
                (track::ControllerArg::Pi, 2.0, 5.0),
                (
                    track::ControllerArg::Pi,
                    softctl_core::feedback::DEFAULT_KP,
                    softctl_core::feedback::DEFAULT_KI,
                ),
                (track::ControllerArg::Pi, kp, ki),
                (track::ControllerArg::Mpc, 0.0, 0.0),
            ]
            .into_iter()
            .enumerate()
            {
                let out = runs.join(format!("beyond_{name}_{i}_{seed}"));
                let args = track::Args {
                    model: model.to_path_buf(),
                    plant: plant.clone(),
                    seed,
                    trajectory: name.into(),
                    speed,
                    controller: ctl,
                    mpc: track::MpcArgs::default(),
                    mode: track::ModeArg::FfFb,
                    gains: crate::gains::GainArgs::diagonal(kp_i, ki_i),
                    feedback_map: track::MapArg::Jacobian,
                    inversion: track::InversionArg::Offline,
                    plain_pi: false,
                    duration: None,
                    out: out.clone(),
                    json: false,
                    no_guard: false,
                    obstacle: None,
                    obstacle_distance: track::ObstacleDistanceArg::Reference,
                    realtime: false,
                    spin_us: 500,
                };
                match track::track(&args) {
                    Ok((s, _)) => {
                        mean[i] += s.rmse_mm / 3.0;
                        if i == 3 {
                            step.0 = step.0.max(s.step_ns_median);
                            step.1 = step.1.max(s.step_ns_max);
                        }
                    }
                    // a run the supervisor stopped is a result, not a crash of the report
                    Err(e) => {
                        mean[i] = f64::NAN;
                        notes.push(format!("{name}, seed {seed}, controller {i}: {e:#}"));
                    }
                }
                if seed > 1 || i != 3 {
                    let _ = std::fs::remove_dir_all(&out);
                }
            }
        }
        writeln!(
            md,
            "| {name} {speed} mm/s | {:.2} | {:.2} | {:.2} | **{:.2}** | {:.2} | {:.2} | {:.2} / {:.1} ms |",
            mean[0],
            mean[1],
            mean[2],
            mean[3],
            mean[2] / mean[0],
            mean[3] / mean[0],
            step.0 / 1e6,
            step.1 / 1e6
        )?;
        rows.push(json!({"trajectory": name, "speed": speed, "pi_paper": mean[0], "pi_default": mean[1], "pi_tuned": mean[2], "mpc": mean[3], "mpc_step_median_ns": step.0, "mpc_step_max_ns": step.1}));
    }
    writeln!(
        md,
        "\nTuned gains: `softctl tune` on the t_r = 5 model of the same record (predicted ρ(A_aug) {rho:.3} ≤ 0.98, ρ(1.3 K) < 1), verified on the plant{}. The acceptance of issue 9: MPC ≤ 0.7× and tuned PI ≤ 0.85× the paper's PI. MPC: docs/mpc.md (horizon 15 at 50 Hz, clarabel QP with bounds and 2000 kPa/s rate limits; the maximum wall time of a step includes the scheduler of a shared 2-core machine). Run folders of seed 1: `runs/beyond_*_1`.\n",
        if backoff < 1.0 {
            format!(" and backed off ×{backoff:.2} until the guard stopped no run")
        } else {
            String::new()
        }
    )?;
    for n in &notes {
        writeln!(md, "- not scored (NaN above): {n}")?;
    }
    if !notes.is_empty() {
        writeln!(md)?;
    }
    let mut robustness = serde_json::Value::Null;
    if units > 0 {
        let bar = indicatif::ProgressBar::hidden();
        let (res, _) = crate::robustness::experiment(units, 0, 1.0, &bar)?;
        writeln!(
            md,
            "### Robustness over {units} fabricated units (reduced; 20 units and drift: docs/robustness.md)\n"
        )?;
        md.push_str(&crate::robustness::markdown(&res, &[]));
        robustness = json!(res);
    }
    Ok((
        md,
        json!({"gains_tuned": {"kp": kp, "ki": ki, "rho": rho, "backoff": backoff}, "tracking": rows, "robustness": robustness}),
    ))
}
