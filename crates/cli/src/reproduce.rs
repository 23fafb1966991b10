//! `softctl reproduce`: the paper's experiments on the built-in simulator, end to end.
//!
//! 1. the 500 s staircase training record (Section III-A, Fig. 4);
//! 2. identification: Table I with cross-validation, ρ(A), the literal M, held-out
//!    prediction errors and the workspace half-ellipsoid (Section III-B, Fig. 2).
//!
//! Later issues add tracking (Tables II, III), stability and interactive experiments.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use softctl_core::dataset::Sample;
use softctl_core::identify::Identification;
use softctl_core::model::ModelFile;

use crate::collect;
use crate::identify;
use crate::plant_spec::PlantArgs;
use crate::plot::{Chart, Series, chart};
use crate::stability;
use crate::track::{self, MapArg, ModeArg};

/// Arguments of `softctl reproduce`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Report folder.
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// Simulated unit (0 = nominal).
    #[arg(long, default_value_t = 0)]
    pub unit: u64,
    /// Seed of the staircase and the measurement noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Length of the training staircase, s (the paper's is 500).
    #[arg(long, default_value_t = 500.0)]
    pub seconds: f64,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// The paper's Table I total RMSE, mm, for d = 1..4.
pub const PAPER_TABLE_I: [f64; 4] = [21.71, 12.89, 10.63, 9.45];
/// The paper's workspace half-ellipsoid, mm (x, y, z).
pub const PAPER_WORKSPACE: [f64; 3] = [195.0, 200.0, 63.0];
/// The paper's ρ(A).
pub const PAPER_RHO_A: f64 = 0.954;

/// Table II of the paper: trajectory, speed (mm/s), average RMSE (mm) over three trials.
pub const PAPER_TABLE_II: [(&str, f64, f64); 5] = [
    ("helix", 10.0, 1.09),
    ("helix", 100.0, 9.47),
    ("lemniscate", 10.0, 1.36),
    ("lemniscate", 100.0, 6.60),
    ("staircase", 6.5, 1.79),
];

/// Table III of the paper: trajectory, speed, RMSE (mm) for FF only, FB only, FF+FB.
pub const PAPER_TABLE_III: [(&str, f64, [f64; 3]); 3] = [
    ("helix", 25.0, [18.43, 7.14, 2.14]),
    ("lemniscate", 25.0, [19.81, 6.57, 2.37]),
    ("staircase", 6.5, [20.67, 5.14, 1.94]),
];

/// Noise seeds of the three trials of every table row.
pub const TRIAL_SEEDS: [u64; 3] = [1, 2, 3];

/// The tracking run of a table row, before its seed and output folder are set.
fn row_args(
    model: &Path,
    unit: u64,
    name: &str,
    speed: f64,
    mode: ModeArg,
    map: MapArg,
) -> track::Args {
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
        seed: 0,
        trajectory: name.into(),
        speed,
        controller: track::ControllerArg::Pi,
        mpc: track::MpcArgs::default(),
        mode,
        kp: softctl_core::feedback::DEFAULT_KP,
        ki: softctl_core::feedback::DEFAULT_KI,
        feedback_map: map,
        inversion: track::InversionArg::Offline,
        plain_pi: false,
        duration: None,
        out: PathBuf::new(),
        json: false,
        // the literal map's loop saturates and chatters, and FB only oscillates for about
        // 1.5 s after the start (docs/tracking.md); they run to the end unguarded so their
        // RMSE is comparable (the guard would stop both, as a rig should)
        no_guard: map == MapArg::Paper || mode == ModeArg::Fb,
        obstacle: None,
        obstacle_distance: track::ObstacleDistanceArg::Reference,
        realtime: false,
        spin_us: 500,
    }
}

/// Mean RMSE over the trials, its three values, and the mean RMSE against the noise-free
/// tip; trial 1's run folder is kept as `dir`, the others removed.
fn trials(row: &track::Args, dir: &Path) -> Result<(f64, [f64; 3], f64, f64)> {
    let mut r = [0.0; 3];
    let mut truth = 0.0;
    let mut noise = 0.0;
    for (i, &seed) in TRIAL_SEEDS.iter().enumerate() {
        let out = if i == 0 {
            dir.to_path_buf()
        } else {
            PathBuf::from(format!("{}.trial{}", dir.display(), i + 1))
        };
        let args = track::Args {
            seed,
            out: out.clone(),
            ..row.clone()
        };
        let summary = track::track(&args)?.0;
        r[i] = summary.rmse_mm;
        truth += summary.rmse_true_mm.unwrap_or(f64::NAN) / 3.0;
        noise += summary.noise_rms_mm.unwrap_or(f64::NAN) / 3.0;
        if i > 0 {
            let _ = std::fs::remove_dir_all(&out);
        }
    }
    Ok((r.iter().sum::<f64>() / 3.0, r, truth, noise))
}

fn tables(
    md: &mut String,
    model: &Path,
    unit: u64,
    runs: &Path,
    rows: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<()> {
    writeln!(
        md,
        "## Table II: reference tracking, RMSE (mm), mean of 3 trials (noise seeds 1-3), K_P = {}, K_I = {} (softctl's default, chosen by least predicted ρ(A_aug); the paper's K_P = 2, K_I = 5 beside it)\n",
        softctl_core::feedback::DEFAULT_KP,
        softctl_core::feedback::DEFAULT_KI
    )?;
    writeln!(
        md,
        "| trajectory | speed (mm/s) | default map (Jacobian) | trials | vs noise-free tip | measurement noise | paper's gains (2, 5) | literal `paper` map | paper |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    let mut t2 = Vec::new();
    for (name, speed, paper) in PAPER_TABLE_II {
        let tag = format!("{name}_{speed}");
        eprintln!("    Table II: {name} at {speed} mm/s");
        let (mean, r, truth, noise) = trials(
            &row_args(model, unit, name, speed, ModeArg::FfFb, MapArg::Jacobian),
            &runs.join(format!("table2_{tag}")),
        )?;
        let (mean_p, ..) = trials(
            &row_args(model, unit, name, speed, ModeArg::FfFb, MapArg::Paper),
            &runs.join(format!("table2_paper_{tag}")),
        )?;
        let (mean_g, ..) = trials(
            &track::Args {
                kp: 2.0,
                ki: 5.0,
                ..row_args(model, unit, name, speed, ModeArg::FfFb, MapArg::Jacobian)
            },
            &runs.join(format!("table2_gains25_{tag}")),
        )?;
        writeln!(
            md,
            "| {name} | {speed} | **{mean:.2}** | {:.2} / {:.2} / {:.2} | {truth:.2} | {noise:.2} | {mean_g:.2} | {mean_p:.2} | {paper:.2} |",
            r[0], r[1], r[2]
        )?;
        t2.push(serde_json::json!({"trajectory": name, "speed": speed, "rmse_mm": mean, "trials": r, "rmse_true_mm": truth, "noise_rms_mm": noise, "rmse_paper_gains_mm": mean_g, "rmse_paper_map_mm": mean_p, "paper": paper}));
    }
    writeln!(
        md,
        "\nThe measured tip carries the simulated motion capture's noise, about 0.8 mm per axis in x and y (the base-marker frame is recomputed every frame and its tilt noise is amplified by the 200 mm lever arm, SIMULATOR.md §4): about 1.1 mm of any RMSE at low speed is measurement noise (column \"measurement noise\": the RMS of measured − noise-free tip over the same runs; the errors add in quadrature, so no controller can score below it as measured). The column \"vs noise-free tip\" scores the same runs against what a perfect motion capture would have seen (the simulator knows it): the tracking itself, without the noise of its measurement. Run logs and figures (Fig. 7-8) of trial 1: `runs/`.\n"
    )?;
    writeln!(md, "## Table III: ablation, RMSE (mm), mean of 3 trials\n")?;
    writeln!(
        md,
        "| trajectory | speed (mm/s) | FF only | FB only | FF+FB | paper FF / FB / FF+FB |\n|---|---|---|---|---|---|"
    )?;
    let mut t3 = Vec::new();
    for (name, speed, paper) in PAPER_TABLE_III {
        let mut m = [0.0; 3];
        for (i, (mode, tag)) in [
            (ModeArg::Ff, "ff"),
            (ModeArg::Fb, "fb"),
            (ModeArg::FfFb, "fffb"),
        ]
        .into_iter()
        .enumerate()
        {
            eprintln!("    Table III: {name} at {speed} mm/s, {tag}");
            m[i] = trials(
                &row_args(model, unit, name, speed, mode, MapArg::Jacobian),
                &runs.join(format!("table3_{name}_{speed}_{tag}")),
            )?
            .0;
        }
        let order = if m[2] < m[1] && m[1] < m[0] {
            ""
        } else {
            " (order differs)"
        };
        writeln!(
            md,
            "| {name} | {speed} | {:.2} | {:.2} | **{:.2}**{order} | {:.2} / {:.2} / {:.2} |",
            m[0], m[1], m[2], paper[0], paper[1], paper[2]
        )?;
        t3.push(serde_json::json!({"trajectory": name, "speed": speed, "ff": m[0], "fb": m[1], "ff_fb": m[2], "paper": paper}));
    }
    writeln!(md)?;
    rows.insert("table2".into(), serde_json::Value::Array(t2));
    rows.insert("table3".into(), serde_json::Value::Array(t3));
    Ok(())
}

fn figure_workspace(dir: &Path, id: &Identification) -> Result<()> {
    let ws = &id.workspace;
    let (c, s) = (ws.center, ws.semi_axes);
    let ring: Vec<(f64, f64)> = (0..=180)
        .map(|i| {
            let t = i as f64 / 180.0 * std::f64::consts::TAU;
            (c[0] + s[0] * t.cos(), c[1] + s[1] * t.sin())
        })
        .collect();
    let dome = |a: usize| -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = (0..=90)
            .map(|i| {
                let t = i as f64 / 90.0 * std::f64::consts::PI;
                (c[a] + s[a] * t.cos(), c[2] + s[2] * t.sin())
            })
            .collect();
        v.push(v[0]);
        v
    };
    let pts = |a: usize, b: usize| {
        id.equilibria
            .iter()
            .map(|e| (e.tip[a], e.tip[b]))
            .collect::<Vec<_>>()
    };
    chart(
        &dir.join("fig2_workspace_xy.svg"),
        &Chart {
            title: "Fig. 2(c): workspace footprint, X_A-Y_A",
            x_label: "x [mm]",
            y_label: "y [mm]",
        },
        &[
            Series::markers("equilibria", pts(0, 1)),
            Series::line("fitted half-ellipsoid", ring),
        ],
    )?;
    chart(
        &dir.join("fig2_workspace_xz.svg"),
        &Chart {
            title: "Fig. 2(b): workspace height, X_A-Z_A",
            x_label: "x [mm]",
            y_label: "z [mm]",
        },
        &[
            Series::markers("equilibria", pts(0, 2)),
            Series::line("fitted half-ellipsoid", dome(0)),
        ],
    )?;
    chart(
        &dir.join("fig2_workspace_yz.svg"),
        &Chart {
            title: "Workspace height, Y_A-Z_A",
            x_label: "y [mm]",
            y_label: "z [mm]",
        },
        &[
            Series::markers("equilibria", pts(1, 2)),
            Series::line("fitted half-ellipsoid", dome(1)),
        ],
    )?;
    Ok(())
}

fn figure_training(dir: &Path, samples: &[Sample], id: &Identification) -> Result<()> {
    // a 50 s segment, as the paper's Fig. 4
    let (t0, t1) = (50.0, 100.0);
    let seg: Vec<&Sample> = samples.iter().filter(|s| s.t >= t0 && s.t < t1).collect();
    let mut pressure = Vec::new();
    for i in 0..3 {
        pressure.push(Series::line(
            format!("P{} command", i + 1),
            seg.iter().map(|s| (s.t, s.command[i])).collect(),
        ));
    }
    for i in 0..3 {
        pressure.push(Series::line(
            format!("P{} measured", i + 1),
            seg.iter().map(|s| (s.t, s.pressure[i])).collect(),
        ));
    }
    chart(
        &dir.join("fig4_training_pressure.svg"),
        &Chart {
            title: "Fig. 4 (left): staircase pressures, 50 s of the training record",
            x_label: "t [s]",
            y_label: "pressure [kPa]",
        },
        &pressure,
    )?;
    let mut tip = Vec::new();
    for (i, name) in ["x", "y", "z"].iter().enumerate() {
        tip.push(Series::line(
            *name,
            seg.iter()
                .filter_map(|s| s.tip.map(|p| (s.t, p[i])))
                .collect(),
        ));
    }
    for (i, name) in ["x", "y", "z"].iter().enumerate() {
        let marks = id
            .equilibria
            .iter()
            .filter_map(|e| {
                // the equilibrium is the mean over the hold's last 0.5 s: mark its centre
                let end =
                    samples.get(e.first_row)?.t + hold_length(samples, e.first_row) as f64 * 0.02;
                (end > t0 && end <= t1).then_some((end - 0.25, e.tip[i]))
            })
            .collect();
        tip.push(Series::markers(format!("{name} equilibrium"), marks));
    }
    chart(
        &dir.join("fig4_training_tip.svg"),
        &Chart {
            title: "Fig. 4 (right): tip position and hold equilibria",
            x_label: "t [s]",
            y_label: "tip [mm]",
        },
        &tip,
    )?;
    Ok(())
}

fn hold_length(samples: &[Sample], first: usize) -> usize {
    let c = samples[first].command;
    samples[first..]
        .iter()
        .take_while(|s| s.command == c)
        .count()
}

fn report(
    md: &mut String,
    args: &Args,
    rows: usize,
    missing: usize,
    file: &ModelFile,
) -> Result<()> {
    let r = &file.report;
    writeln!(
        md,
        "# softctl reproduce: Kumar & Barth on the simulated actuator (unit {})\n",
        args.unit
    )?;
    writeln!(
        md,
        "Training record `data/staircase.csv`: {rows} rows ({:.0} s at 50 Hz, 3 s holds uniform in [0, 241] kPa), {:.2} % of tip samples missing (marker dropouts), {} equilibria (paper: 161).\n",
        rows as f64 * 0.02,
        100.0 * missing as f64 / rows as f64,
        r.n_equilibria
    )?;
    writeln!(
        md,
        "![pressures](figures/fig4_training_pressure.svg)\n![tip](figures/fig4_training_tip.svg)\n"
    )?;
    writeln!(md, "## Table I: static map RMSE, mm (ridge λ = 1e-4)\n")?;
    writeln!(
        md,
        "| d | x | y | z | total | paper total | 5-fold CV total |\n|---|---|---|---|---|---|---|"
    )?;
    for (d, e) in &r.static_rmse {
        let paper = d
            .parse::<usize>()
            .ok()
            .and_then(|d| PAPER_TABLE_I.get(d - 1))
            .copied()
            .unwrap_or(f64::NAN);
        let cv = r
            .static_cv_rmse
            .get(d)
            .map_or("-".to_string(), |c| format!("{:.2}", c.total));
        writeln!(
            md,
            "| {d} | {:.2} | {:.2} | {:.2} | **{:.2}** | {paper:.2} | {cv} |",
            e.x, e.y, e.z, e.total
        )?;
    }
    writeln!(
        md,
        "\nCross-validation shows what the in-sample column hides: beyond d = 3 the extra terms fit the hysteresis noise of the holds.\n"
    )?;
    writeln!(
        md,
        "## Residual model (EDMDc, t_r = {}, {} snapshot pairs)\n",
        file.residual.history, file.residual.n_snapshots
    )?;
    writeln!(md, "ρ(A) = **{:.4}** (paper: {PAPER_RHO_A}).\n", r.rho_a)?;
    let m = &file.feedback_map_paper;
    writeln!(
        md,
        "Literal feedback map M = C S_z B S_u⁻¹ (mm/kPa):\n\n```"
    )?;
    for row in m {
        writeln!(md, "[{:10.6} {:10.6} {:10.6}]", row[0], row[1], row[2])?;
    }
    writeln!(md, "```\n")?;
    if let Some(h) = &r.holdout {
        writeln!(
            md,
            "Prediction on the held-out last {} rows by a model fitted on the rest (RMSE, mm):\n",
            h.rows
        )?;
        writeln!(
            md,
            "| predictor | x | y | z | total |\n|---|---|---|---|---|"
        )?;
        for (name, e) in [
            ("static map alone", &h.static_only),
            ("+ residual model, one step", &h.one_step),
            ("+ residual model, open loop", &h.open_loop),
        ] {
            writeln!(
                md,
                "| {name} | {:.2} | {:.2} | {:.2} | **{:.2}** |",
                e.x, e.y, e.z, e.total
            )?;
        }
        writeln!(md)?;
    }
    let ws = &file.workspace;
    writeln!(md, "## Fig. 2: workspace\n")?;
    writeln!(md, "| | x | y | z |\n|---|---|---|---|")?;
    writeln!(
        md,
        "| fitted half-ellipsoid | {:.0} mm | {:.0} mm | {:.0} mm |",
        2.0 * ws.semi_axes[0],
        2.0 * ws.semi_axes[1],
        ws.semi_axes[2]
    )?;
    let [px, py, pz] = PAPER_WORKSPACE;
    writeln!(md, "| paper | {px:.0} mm | {py:.0} mm | {pz:.0} mm |\n")?;
    writeln!(
        md,
        "Centre of the base plane: ({:.1}, {:.1}, {:.1}) mm.\n",
        ws.center[0], ws.center[1], ws.center[2]
    )?;
    writeln!(
        md,
        "![footprint](figures/fig2_workspace_xy.svg)\n![height](figures/fig2_workspace_xz.svg)\n"
    )?;
    writeln!(md, "Model file: `model.json` (schema: docs/model-file.md).")?;
    Ok(())
}

/// Gain sets screened and validated in closed loop by `reproduce`.
pub const SCREENED_SETS: usize = 200;

/// The paper's representative magnitudes (Section IV-C, Fig. 11) and its regimes.
pub const PAPER_MAGNITUDES: [(f64, f64, &str); 3] = [
    (2.0, 10.0, "stable"),
    (5.0, 5.0, "marginal"),
    (10.0, 1.0, "unstable"),
];

fn stability_section(
    md: &mut String,
    args: &Args,
    model_path: &Path,
    extra: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<()> {
    use softctl_core::feedback::FeedbackMap;
    use softctl_core::stability::Regime;
    let dir = args.out.join("stability");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let (_, model) = crate::model_io::read_model(model_path)?;
    // the same record with a longer residual history, to show what t_r does to the
    // prediction (the controller does not use the residual model: its runs are the same)
    let long_path = dir.join("model_tr5.json");
    identify::identify_file(&identify::Args {
        data: args.out.join("data").join("staircase.csv"),
        out: long_path.clone(),
        degree: 2,
        history: 5,
        lambda: 1e-4,
        edmd_lambda: 1e-4,
        holdout: 0.2,
        folds: 5,
        json: false,
    })?;
    let (_, long) = crate::model_io::read_model(&long_path)?;
    let points = stability::operating_points(&model, None)?;
    let points_long = stability::operating_points(&long, None)?;
    let plant = PlantArgs {
        plant: "sim".into(),
        unit: args.unit,
        sim_params: None,
        hello_timeout: 10.0,
        step_timeout: 2.0,
        rate_limit: None,
    };
    let band = 0.02;
    let validate =
        |sets: &mut [stability::Screened], map, seed| -> Result<Vec<stability::History>> {
            let bar = if args.quiet {
                indicatif::ProgressBar::hidden()
            } else {
                crate::progress::bar(sets.len() as u64, "    closed-loop runs")
            };
            let h = stability::validate(&model, map, &plant, sets, 30.0, seed, &bar);
            bar.finish_and_clear();
            h
        };
    // the screening: magnitudes log-uniform over K_P 1-12, K_I 1-15 (1/s), spread 0.25
    let sets = stability::draw(SCREENED_SETS, (1.0, 12.0), (1.0, 15.0), 0.25, args.seed);
    let mut screened = stability::screen(&model, FeedbackMap::Jacobian, &points, &sets, band)?;
    let histories = validate(&mut screened, FeedbackMap::Jacobian, 1000)?;
    let confusion = stability::Confusion::of(&screened);
    stability::write_results(&dir, &screened, Some(&histories), &confusion)?;
    let mut long_screened =
        stability::screen(&long, FeedbackMap::Jacobian, &points_long, &sets, band)?;
    for (l, s) in long_screened.iter_mut().zip(&screened) {
        l.observed = s.observed;
    }
    let confusion_long = stability::Confusion::of(&long_screened);
    // the paper's three magnitudes, 10 random sets each, both formulations
    let mut per_magnitude = Vec::new();
    writeln!(
        md,
        "## Stability (Section IV-C, Fig. 11): predicted ρ(A_aug) against the closed loop\n"
    )?;
    writeln!(
        md,
        "Every gain set is run on the simulated unit for 30 s of the 0.1 Hz circle (FF+FB), its error history classified (converging / oscillating / diverging: docs/stability.md), and a run the guard finds diverging or oscillating beyond 8 mm RMS is vented and stopped early, as the paper had to. ρ is the worst over 12 operating points on the circle.\n"
    )?;
    writeln!(
        md,
        "| magnitudes K_P, K_I | paper | ρ default map (t_r = 2) | ρ (t_r = 5) | observed, 10 sets | ρ literal `paper` map | observed with it |\n|---|---|---|---|---|---|---|"
    )?;
    for (i, (kp, ki, paper)) in PAPER_MAGNITUDES.iter().enumerate() {
        let sets = stability::draw(10, (*kp, *kp), (*ki, *ki), 0.25, args.seed + 10 + i as u64);
        let mut a = stability::screen(&model, FeedbackMap::Jacobian, &points, &sets, band)?;
        validate(&mut a, FeedbackMap::Jacobian, 2000 + 100 * i as u64)?;
        let b = stability::screen(&long, FeedbackMap::Jacobian, &points_long, &sets, band)?;
        let mut c = stability::screen(&model, FeedbackMap::Paper, &points, &sets, band)?;
        validate(&mut c, FeedbackMap::Paper, 3000 + 100 * i as u64)?;
        let range = |v: &[stability::Screened]| {
            let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), s| {
                (lo.min(s.rho_a_aug), hi.max(s.rho_a_aug))
            });
            format!("{lo:.3}–{hi:.3}")
        };
        let observed = |v: &[stability::Screened]| {
            use softctl_core::validation::Observed;
            let n = |o: Observed| {
                v.iter()
                    .filter(|s| s.observed.as_ref().is_some_and(|x| x.observed == o))
                    .count()
            };
            format!(
                "{} conv. / {} osc. / {} div.",
                n(Observed::Converging),
                n(Observed::Oscillating),
                n(Observed::Diverging)
            )
        };
        writeln!(
            md,
            "| ~{kp}, ~{ki} | {paper} | {} | {} | {} | {} | {} |",
            range(&a),
            range(&b),
            observed(&a),
            range(&c),
            observed(&c)
        )?;
        per_magnitude.push(serde_json::json!({
            "kp": kp, "ki": ki, "paper": paper,
            "default": a, "default_tr5": b, "paper_map": c,
        }));
    }
    let count =
        |v: &[stability::Screened], r: Regime| v.iter().filter(|s| s.predicted == r).count();
    writeln!(
        md,
        "\n### Screening: {SCREENED_SETS} random sets, K_P ~ 1-12, K_I ~ 1-15 (log-uniform magnitudes, K = k (I + 0.25 N))\n"
    )?;
    writeln!(
        md,
        "| model | predicted stable / marginal / unstable | stable & converging | stable & not | unstable & converging | unstable & not | agreement (non-marginal) |\n|---|---|---|---|---|---|---|"
    )?;
    for (name, v, c) in [
        ("t_r = 2 (paper)", &screened, &confusion),
        ("t_r = 5", &long_screened, &confusion_long),
    ] {
        writeln!(
            md,
            "| {name} | {} / {} / {} | {} | {} | {} | {} | **{:.1} %** of {} |",
            count(v, Regime::Stable),
            count(v, Regime::Marginal),
            count(v, Regime::Unstable),
            c.stable_converging,
            c.stable_not,
            c.unstable_converging,
            c.unstable_not,
            100.0 * c.agreement(),
            c.scored()
        )?;
    }
    writeln!(
        md,
        "\nWhere the simulator disagrees: with the paper's t_r = 2 the model places the boundary about half a K_P unit too high at large K_I (sets predicted stable that oscillate); t_r = 5 captures more of the actuator's delay chain (tube, valve, one frame of camera latency) and errs the other way, conservatively. Sets with ρ within 0.02 of 1 are not scored; most of them are low-K_I sets whose slowest mode is the integrator's, which converge.\n"
    )?;
    writeln!(
        md,
        "![rho map](stability/rho_map.svg)\n![stable](stability/fig11_stable.svg)\n![marginal](stability/fig11_marginal.svg)\n![unstable](stability/fig11_unstable.svg)\n![errors](stability/fig11_error.svg)\n"
    )?;
    extra.insert(
        "stability".into(),
        serde_json::json!({
            "screened": SCREENED_SETS,
            "confusion": confusion,
            "agreement": confusion.agreement(),
            "confusion_tr5": confusion_long,
            "agreement_tr5": confusion_long.agreement(),
            "paper_magnitudes": per_magnitude,
        }),
    );
    Ok(())
}

/// `softctl reproduce`.
pub fn run(args: Args) -> Result<()> {
    let data_dir = args.out.join("data");
    let fig_dir = args.out.join("figures");
    for d in [&data_dir, &fig_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let csv = data_dir.join("staircase.csv");
    eprintln!(
        "[1/4] staircase training record, {} s on sim unit {} → {}",
        args.seconds,
        args.unit,
        csv.display()
    );
    let collected = collect::collect(&collect::Args {
        plant: PlantArgs {
            plant: "sim".into(),
            unit: args.unit,
            sim_params: None,
            hello_timeout: 10.0,
            step_timeout: 2.0,
            rate_limit: None,
        },
        seed: args.seed,
        seconds: args.seconds,
        hold: 3.0,
        p_max: softctl_core::P_MAX_KPA,
        out: csv.clone(),
        quiet: args.quiet,
    })?;
    let model_path = args.out.join("model.json");
    eprintln!("[2/4] identification → {}", model_path.display());
    let (id, file) = identify::identify_file(&identify::Args {
        data: csv,
        out: model_path.clone(),
        degree: 2,
        history: 2,
        lambda: 1e-4,
        edmd_lambda: 1e-4,
        holdout: 0.2,
        folds: 5,
        json: false,
    })?;
    figure_workspace(&fig_dir, &id)?;
    figure_training(&fig_dir, &collected.samples, &id)?;
    let rows = collected.samples.len();
    let missing = collected.samples.iter().filter(|s| s.tip.is_none()).count();
    let mut md = String::new();
    report(&mut md, &args, rows, missing, &file)?;
    eprintln!("[3/4] tracking: Tables II and III");
    let runs = args.out.join("runs");
    std::fs::create_dir_all(&runs).with_context(|| format!("cannot create {}", runs.display()))?;
    let mut extra = serde_json::Map::new();
    tables(&mut md, &model_path, args.unit, &runs, &mut extra)?;
    eprintln!("[4/4] stability: screening and its validation in closed loop (Fig. 11)");
    stability_section(&mut md, &args, &model_path, &mut extra)?;
    eprintln!("    interactive: user-guided motion and obstacle avoidance (Section IV-B)");
    let interactive = crate::interactive::experiments(&mut md, &model_path, args.unit, &runs)?;
    extra.insert("interactive".into(), interactive);
    eprintln!("    beyond the paper: MPC, tuned gains, robustness over units");
    let plant = PlantArgs {
        unit: args.unit,
        ..PlantArgs::default()
    };
    let (body, beyond) = crate::beyond::beyond(
        &model_path,
        &args.out.join("stability").join("model_tr5.json"),
        &plant,
        &runs,
        4,
    )?;
    md.push_str("## Beyond the paper: MPC, stability-constrained tuning, robustness (issue 9)\n\n");
    md.push_str(&body);
    extra.insert("beyond".into(), beyond);
    let path = args.out.join("README.md");
    std::fs::write(&path, &md).with_context(|| format!("cannot write {}", path.display()))?;
    let json = args.out.join("summary.json");
    let mut summary = serde_json::Map::new();
    summary.insert(
        "identify".into(),
        identify::summary_json(&file, &model_path),
    );
    summary.extend(extra);
    std::fs::write(&json, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", json.display()))?;
    println!("{md}");
    eprintln!("report in {}", args.out.display());
    Ok(())
}
