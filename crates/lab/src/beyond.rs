//! The report's "beyond the paper" section: softctl's own defaults — the PI gains and the
//! MPC chosen on the learned model, no hand-tuning — against the paper's PI on the same
//! plant; softctl out of the box on the plant zoo (plants of other structure,
//! docs/zoo.md); and a reduced robustness study over fabricated units (the full one:
//! `softctl robustness`, docs/robustness.md).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use serde_json::json;

use crate::gains::GainSpec;
use crate::observe::Observer;
use crate::plant_spec::PlantSpec;
use crate::track;

/// The arguments of a `softctl track` run of this section.
fn run_args(
    model: &Path,
    plant: &PlantSpec,
    out: &Path,
    (name, speed, seed): (&str, f64, u64),
    controller: track::ControllerArg,
    gains: GainSpec,
) -> track::TrackSpec {
    track::TrackSpec {
        model: model.to_path_buf(),
        plant: plant.clone(),
        seed,
        trajectory: name.into(),
        speed,
        controller,
        mpc: track::MpcSpec::default(),
        mode: track::ModeArg::FfFb,
        gains,
        feedback_map: track::MapArg::Jacobian,
        inversion: track::InversionArg::Offline,
        plain_pi: false,
        duration: None,
        out: out.to_path_buf(),
        json: false,
        no_guard: false,
        obstacle: None,
        obstacle_distance: track::ObstacleDistanceArg::Reference,
        realtime: false,
        spin_us: 500,
    }
}

/// Runs the section on `model` (the reproduce model, softctl's default) and `plant`;
/// `zoo` adds the out-of-the-box table of the zoo's members (each: a `zoo_seconds` staircase,
/// identify, track), `units` fabricated units for the robustness table (0: none). The
/// runs' remarks (warnings of an identification) go to `observer`.
pub fn beyond(
    model: &Path,
    plant: &PlantSpec,
    runs: &Path,
    zoo: Option<f64>,
    units: u64,
    observer: &dyn Observer,
) -> Result<(String, serde_json::Value)> {
    let mut md = String::new();
    writeln!(
        md,
        "Not in the paper: its Discussion names these as next steps. Same plant, same trajectories, same noise seeds (1-3) as Table II.\n"
    )?;
    let mut rows = Vec::new();
    let mut notes: Vec<String> = Vec::new();
    writeln!(
        md,
        "| trajectory | PI, paper gains (2, 5) | PI, softctl's default (the model's gains for the path) | MPC (the model's) | default / paper | MPC / paper | MPC step median / max (wall) |\n|---|---|---|---|---|---|---|"
    )?;
    for (name, speed) in [("helix", 100.0), ("lemniscate", 100.0)] {
        let mut mean = [0.0f64; 3];
        let mut step = (0.0f64, 0.0f64);
        for seed in 1..=3u64 {
            for (i, (controller, gains)) in [
                (track::ControllerArg::Pi, GainSpec::diagonal(2.0, 5.0)),
                (track::ControllerArg::Pi, GainSpec::default()),
                (track::ControllerArg::Mpc, GainSpec::default()),
            ]
            .into_iter()
            .enumerate()
            {
                let out = runs.join(format!("beyond_{name}_{i}_{seed}"));
                let args = run_args(model, plant, &out, (name, speed, seed), controller, gains);
                match track::track(&args, observer) {
                    Ok((s, _)) => {
                        mean[i] += s.rmse_mm / 3.0;
                        if i == 2 {
                            step.0 = step.0.max(s.step_ns_median);
                            step.1 = step.1.max(s.step_ns_max);
                        }
                    }
                    // a run the supervisor stopped is a result, not a crash of the report
                    Err(e) => {
                        mean[i] = f64::NAN;
                        notes.push(format!(
                            "{name}, seed {seed}, controller {i}: {}",
                            crate::observe::one_line(&e)
                        ));
                    }
                }
                if seed > 1 || i != 2 {
                    let _ = std::fs::remove_dir_all(&out);
                }
            }
        }
        writeln!(
            md,
            "| {name} {speed} mm/s | {:.2} | {:.2} | **{:.2}** | {:.2} | {:.2} | {:.2} / {:.1} ms |",
            mean[0],
            mean[1],
            mean[2],
            mean[1] / mean[0],
            mean[2] / mean[0],
            step.0 / 1e6,
            step.1 / 1e6
        )?;
        rows.push(json!({"trajectory": name, "speed": speed, "pi_paper": mean[0], "pi_default": mean[1], "mpc": mean[2], "mpc_step_median_ns": step.0, "mpc_step_max_ns": step.1}));
    }
    writeln!(
        md,
        "\nsoftctl's default PI: the gains `softctl identify` chose on the learned model (least worst ratio to each task's best predicted RMSE, predicted stable with a ×{} gain margin; docs/stability.md), refined on the model for the trajectory of the run. MPC: docs/mpc.md (its weights verified on the model the same way; clarabel QP with bounds and rate limits; the maximum wall time of a step includes the scheduler of a shared 2-core machine). Run folders of seed 1: `runs/beyond_*_1`.\n",
        softctl_core::analysis::tuning::DEFAULT_GAIN_MARGIN
    )?;
    for n in &notes {
        writeln!(md, "- not scored (NaN above): {n}")?;
    }
    if !notes.is_empty() {
        writeln!(md)?;
    }
    let mut zoo_json = serde_json::Value::Null;
    if let Some(seconds) = zoo {
        writeln!(
            md,
            "### Plants of other structure: the zoo, out of the box\n\nEach member of the plant zoo (docs/zoo.md: a rigid link on a universal joint with modal dynamics, dead time, slow or hysteretic valves, another pressure range, a moved and rotated frame at 100 Hz) as a new user meets it: a {seconds:.0} s staircase, `softctl identify`, `softctl track` with no gains given. RMSE in mm; `trip:` marks a run a guard stopped. The full study (500 s, the MPC, a brute-force gain grid, the stability validation): `softctl study`, docs/zoo.md.\n"
        )?;
        let args = crate::study::StudySpec {
            plants: None,
            units: 0,
            seconds,
            grid: false,
            validate: 0,
            light: true,
            out: runs.join("zoo"),
        };
        // the members on both cores, each on its own plant and folder
        let next = std::sync::atomic::AtomicUsize::new(0);
        let names = softctl_sim::zoo::NAMES;
        let mut done: Vec<(usize, Result<crate::study::PlantResult>)> =
            std::thread::scope(|scope| {
                let handles: Vec<_> = (0..2)
                    .map(|_| {
                        let (next, args) = (&next, &args);
                        scope.spawn(move || {
                            let mut out = Vec::new();
                            loop {
                                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                                let Some(name) = names.get(i) else { break };
                                let p = format!("zoo:{name}");
                                out.push((
                                    i,
                                    crate::study::plant(
                                        args,
                                        &p,
                                        &runs.join("zoo").join(name),
                                        observer,
                                    ),
                                ));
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
        done.sort_by_key(|(i, _)| *i);
        let mut results = Vec::new();
        let mut failed = Vec::new();
        for (i, r) in done {
            match r {
                Ok(r) => results.push(r),
                Err(e) => failed.push(format!(
                    "zoo:{}: {}",
                    names[i],
                    crate::observe::one_line(&e)
                )),
            }
        }
        md.push_str(&crate::study::markdown(&results));
        for f in &failed {
            writeln!(md, "- not run: {f}")?;
        }
        writeln!(md)?;
        zoo_json = json!(results);
    }
    let mut robustness = serde_json::Value::Null;
    if units > 0 {
        let (res, _) =
            crate::robustness::experiment(units, 0, 1.0, &crate::observe::Silent, observer)?;
        writeln!(
            md,
            "### Robustness over {units} fabricated units (reduced; 20 units and drift: docs/robustness.md)\n"
        )?;
        md.push_str(&crate::robustness::markdown(&res, &[]));
        robustness = json!(res);
    }
    Ok((
        md,
        json!({"tracking": rows, "zoo": zoo_json, "robustness": robustness}),
    ))
}
