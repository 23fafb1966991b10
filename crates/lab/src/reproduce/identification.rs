//! Stages 1-2 of `reproduce`: the staircase training record (Section III-A, Fig. 4) and the
//! identification (Table I, ρ(A), the literal M, held-out prediction, the workspace of
//! Fig. 2).

use crate::observe::{Observer, Progress};
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use serde_json::json;
use softctl_core::identify::Identification;
use softctl_core::identify::dataset::Sample;
use softctl_core::model::ModelFile;

use super::Ctx;
use crate::collect::{self, Collected};
use crate::identify;
use crate::paper;
use crate::plot::{Chart, Series, chart};
use crate::report::{Section, Table, compare_json, delta, delta_pct, num};

/// The identification's results.
#[derive(Debug)]
pub struct Identified {
    /// The paper's model (d = 2, t_r = 2), as written to `model.json`.
    pub file: ModelFile,
    /// The same record identified with the paper's t_r = 2 (`stability/model_tr2.json`):
    /// what ρ(A) and the stability section compare with the paper.
    pub paper_file: ModelFile,
    /// Its path.
    pub paper_path: std::path::PathBuf,
    /// Rows of the training record.
    pub rows: usize,
    /// Rows without a tip measurement.
    pub missing: usize,
}

/// Stage 1: the staircase on the plant, `data/staircase.csv`.
pub fn collect(ctx: &Ctx, bar: &dyn Progress) -> Result<Collected> {
    collect::collect_with(
        &collect::CollectSpec {
            plant: ctx.plant.clone(),
            seed: ctx.seeds.staircase_levels,
            seconds: ctx.plan.staircase_seconds,
            hold: 3.0,
            p_max: None,
            out: ctx.out.join("data").join("staircase.csv"),
            quiet: true,
            ..Default::default()
        },
        bar,
    )
}

fn identify_args(
    ctx: &Ctx,
    history: identify::HistoryArg,
    out: std::path::PathBuf,
) -> identify::IdentifySpec {
    identify::IdentifySpec {
        data: vec![ctx.out.join("data").join("staircase.csv")],
        out,
        degree: 2,
        history,
        lambda: 1e-4,
        edmd_lambda: 1e-4,
        holdout: 0.2,
        folds: 5,
        json: false,
        ..Default::default()
    }
}

/// Stage 2: `model.json` (the default: t_r chosen from the data, the gains and the MPC
/// chosen on the model), `stability/model_tr2.json` (the paper's t_r = 2) and Figs. 2 and 4.
/// Warnings of the identification go to `observer`.
pub fn identify(
    ctx: &Ctx,
    collected: &Collected,
    bar: &dyn Progress,
    observer: &dyn Observer,
) -> Result<Identified> {
    bar.set_message("the default model (t_r from the data)");
    let (id, model) = identify::identify_file(
        &identify_args(ctx, identify::HistoryArg::Auto, ctx.model.clone()),
        observer,
    )?;
    bar.inc(1);
    // the same record with the paper's t_r = 2: ρ(A) and the stability predictions as the
    // paper computed them
    bar.set_message("t_r = 2 (the paper's)");
    let paper_path = ctx.out.join("stability").join("model_tr2.json");
    let (_, paper_model) = identify::identify_file(
        &identify_args(ctx, identify::HistoryArg::Fixed(2), paper_path.clone()),
        observer,
    )?;
    bar.inc(1);
    bar.set_message("figures");
    let fig_dir = ctx.out.join("figures");
    figure_workspace(&fig_dir, &id)?;
    figure_training(&fig_dir, &collected.samples, &id)?;
    bar.inc(1);
    Ok(Identified {
        file: ModelFile::from_model(&model),
        paper_file: ModelFile::from_model(&paper_model),
        paper_path,
        rows: collected.samples.len(),
        missing: collected.samples.iter().filter(|s| s.tip.is_none()).count(),
    })
}

/// The sections: training record (Fig. 4), Table I, the residual model (ρ(A)), the
/// workspace (Fig. 2).
pub fn sections(ctx: &Ctx, ident: &Identified) -> Vec<Section> {
    let r = &ident.file.report;
    let mut out = Vec::new();

    let mut b = String::new();
    let _ = writeln!(
        b,
        "Section III-A: {:.0} s of 3 s pressure holds drawn uniformly in [0, 241] kPa, sampled at 50 Hz; each hold's equilibrium is the mean tip position over its last 0.5 s. {:.2} % of the tip samples are missing (marker dropouts).\n",
        ident.rows as f64 * softctl_core::DT,
        100.0 * ident.missing as f64 / ident.rows.max(1) as f64
    );
    let mut t = Table::new(&["quantity", "ours", "paper", "Δ", "Δ %"], 1);
    let secs = ident.rows as f64 * softctl_core::DT;
    t.row([
        "record length (s)".into(),
        format!("{secs:.0}"),
        format!("{:.0}", paper::STAIRCASE_SECONDS),
        delta(Some(secs), paper::STAIRCASE_SECONDS, 0),
        delta_pct(Some(secs), paper::STAIRCASE_SECONDS),
    ]);
    let eq = r.n_equilibria as f64;
    t.row([
        "equilibria".into(),
        r.n_equilibria.to_string(),
        paper::EQUILIBRIA.to_string(),
        delta(Some(eq), paper::EQUILIBRIA as f64, 0),
        delta_pct(Some(eq), paper::EQUILIBRIA as f64),
    ]);
    let _ = writeln!(b, "{t}");
    let _ = writeln!(
        b,
        "![Fig. 4 (left): chamber pressures, commanded and measured, over 50 s of the training record](figures/fig4_training_pressure.svg)\n![Fig. 4 (right): tip position and the hold equilibria](figures/fig4_training_tip.svg)\n"
    );
    let _ = writeln!(b, "Record: [data/staircase.csv](data/staircase.csv).");
    out.push(Section::new(
        "training",
        "Training record (Section III-A, Fig. 4)",
        b,
    ));

    let mut b = String::new();
    let best_cv = r
        .static_cv_rmse
        .iter()
        .min_by(|a, b| a.1.total.total_cmp(&b.1.total))
        .map_or("?".to_string(), |(d, _)| d.clone());
    let _ = writeln!(
        b,
        "Static-map RMSE over the equilibria, mm, ridge λ = 1e-4 on the pressures scaled by P_max; total = √(x² + y² + z²) of the per-axis RMSEs, as the paper adds them up. Δ on the total. The 5-fold cross-validated total is ours only: it shows what the in-sample column hides, that it is lowest at d = {best_cv} and beyond that the extra terms fit the holds' hysteresis and noise.\n"
    );
    let mut t = Table::new(
        &[
            "d",
            "total, ours",
            "total, paper",
            "Δ (mm)",
            "Δ %",
            "x ours / paper",
            "y ours / paper",
            "z ours / paper",
            "5-fold CV total",
        ],
        1,
    );
    for (i, p) in paper::TABLE_I.iter().enumerate() {
        let d = (i + 1).to_string();
        let e = r.static_rmse.get(&d);
        let cv = r.static_cv_rmse.get(&d).map(|c| c.total);
        let pair = |o: Option<f64>, p: f64| format!("{} / {p:.2}", num(o, 2));
        t.row([
            d.clone(),
            format!("**{}**", num(e.map(|e| e.total), 2)),
            format!("{:.2}", p[3]),
            delta(e.map(|e| e.total), p[3], 2),
            delta_pct(e.map(|e| e.total), p[3]),
            pair(e.map(|e| e.x), p[0]),
            pair(e.map(|e| e.y), p[1]),
            pair(e.map(|e| e.z), p[2]),
            num(cv, 2),
        ]);
    }
    let _ = writeln!(b, "{t}");
    let _ = writeln!(
        b,
        "The controller uses d = 2, as the paper does. Model file: [model.json](model.json) (schema: docs/model-file.md)."
    );
    out.push(Section::new(
        "table1",
        "Table I: static map RMSE (Section III-A)",
        b,
    ));

    let mut b = String::new();
    let pr = &ident.paper_file.report;
    let _ = writeln!(
        b,
        "EDMDc on the residual r = p − Wᵀ Θ(P_cmd), normalised by the training mean and standard deviation, ridge λ = 1e-4: with the paper's t_r = 2 ({} snapshot pairs, [stability/model_tr2.json](stability/model_tr2.json)) and with the history softctl chooses from the data, t_r = {} ({} pairs, [model.json](model.json)): {}.\n",
        ident.paper_file.residual.n_snapshots,
        ident.file.residual.history,
        ident.file.residual.n_snapshots,
        r.history_selection
            .as_ref()
            .map_or("given".to_string(), |h| h.rule.clone())
    );
    let mut t = Table::new(&["quantity", "ours", "paper", "Δ", "Δ %"], 1);
    t.row([
        "ρ(A), t_r = 2".into(),
        format!("**{:.4}**", pr.rho_a),
        format!("{:.4}", paper::RHO_A),
        delta(Some(pr.rho_a), paper::RHO_A, 4),
        delta_pct(Some(pr.rho_a), paper::RHO_A),
    ]);
    t.row([
        format!("ρ(A), t_r = {} (the default)", ident.file.residual.history),
        format!("{:.4}", r.rho_a),
        "–".into(),
        "–".into(),
        "–".into(),
    ]);
    let _ = writeln!(b, "{t}");
    if let Some(h) = &r.history_selection {
        let _ = writeln!(
            b,
            "Cross-validated {}-step tip prediction RMSE by residual history (mm): {}.\n",
            h.horizon,
            h.candidates
                .iter()
                .map(|(t_r, e)| format!(
                    "t_r = {t_r}: {}",
                    e.map_or("–".into(), |e| format!("{e:.2}"))
                ))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let Some(c) = &ident.file.controller {
        let _ = writeln!(
            b,
            "The default controller chosen on the model (no plant): K_P = {:.3} I, K_I = {:.2} I, predicted ρ(A_aug) = {:.3}, gain margin ×{}; {}.\n",
            c.k_p[0][0],
            c.k_i[0][0],
            c.rho,
            c.gain_margin.map_or("–".into(), |g| format!("{g:.2}")),
            c.rule
        );
    }
    if let Some(m) = &ident.file.mpc {
        let _ = writeln!(
            b,
            "The default MPC: horizon {}, λ_ΔP = {}, observer gain {}, ρ of its unconstrained law on the model {:.3}; {}.\n",
            m.horizon, m.lambda_dp, m.observer_gain, m.rho, m.rule
        );
    }
    let m = &ident.file.feedback_map_paper;
    let _ = writeln!(
        b,
        "The literal feedback map M = C S_z B S_u⁻¹ (mm/kPa; the paper does not print its M):\n\n```"
    );
    for row in m {
        let _ = writeln!(b, "[{:10.6} {:10.6} {:10.6}]", row[0], row[1], row[2]);
    }
    let _ = writeln!(b, "```\n");
    if let Some(h) = &r.holdout {
        let _ = writeln!(
            b,
            "Prediction on the held-out last {} rows by a model fitted on the rest (RMSE, mm; the paper reports none):\n",
            h.rows
        );
        let mut t = Table::new(&["predictor", "x", "y", "z", "total"], 1);
        for (name, e) in [
            ("static map alone", &h.static_only),
            ("+ residual model, one step", &h.one_step),
            ("+ residual model, open loop", &h.open_loop),
        ] {
            t.row([
                name.into(),
                format!("{:.2}", e.x),
                format!("{:.2}", e.y),
                format!("{:.2}", e.z),
                format!("**{:.2}**", e.total),
            ]);
        }
        let _ = writeln!(b, "{t}");
    }
    out.push(Section::new(
        "residual",
        "Residual model and ρ(A) (Sections III-B, IV-C)",
        b,
    ));

    let ws = &ident.file.workspace;
    let ours = [
        2.0 * ws.semi_axes[0],
        2.0 * ws.semi_axes[1],
        ws.semi_axes[2],
    ];
    let mut b = String::new();
    let _ = writeln!(
        b,
        "Least-squares half-ellipsoid through the equilibria (Section II-B): extents along X_A and Y_A (twice the semi-axes) and height along Z_A, mm. Centre of its base plane: ({:.1}, {:.1}, {:.1}) mm.\n",
        ws.center[0], ws.center[1], ws.center[2]
    );
    let mut t = Table::new(&["extent", "ours (mm)", "paper (mm)", "Δ (mm)", "Δ %"], 1);
    for (i, name) in ["x (X_A)", "y (Y_A)", "z (Z_A, height)"].iter().enumerate() {
        t.row([
            (*name).into(),
            format!("**{:.0}**", ours[i]),
            format!("{:.0}", paper::WORKSPACE[i]),
            delta(Some(ours[i]), paper::WORKSPACE[i], 0),
            delta_pct(Some(ours[i]), paper::WORKSPACE[i]),
        ]);
    }
    let _ = writeln!(b, "{t}");
    let _ = writeln!(
        b,
        "![Fig. 2(c): workspace footprint in X_A-Y_A, equilibria and the fitted half-ellipsoid](figures/fig2_workspace_xy.svg)\n![Fig. 2(b): workspace height in X_A-Z_A](figures/fig2_workspace_xz.svg)\n![Workspace height in Y_A-Z_A](figures/fig2_workspace_yz.svg)\n"
    );
    if ctx.plan.quick {
        let _ = writeln!(
            b,
            "With the reduced staircase there are fewer equilibria, so the fit is looser than the full run's."
        );
    }
    out.push(Section::new("workspace", "Fig. 2: workspace", b));
    out
}

/// `summary.json` → `identify`: the model summary of `softctl identify --json`, and every
/// compared number with the paper's.
pub fn json(ctx: &Ctx, ident: &Identified) -> serde_json::Value {
    let r = &ident.file.report;
    let ws = &ident.file.workspace;
    let mut v = identify::summary_json(&ident.file, &ctx.model);
    let table1: Vec<serde_json::Value> = paper::TABLE_I
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let d = (i + 1).to_string();
            let e = r.static_rmse.get(&d);
            json!({
                "degree": i + 1,
                "x": compare_json(e.map(|e| e.x), p[0]),
                "y": compare_json(e.map(|e| e.y), p[1]),
                "z": compare_json(e.map(|e| e.z), p[2]),
                "total": compare_json(e.map(|e| e.total), p[3]),
                "cv_total": r.static_cv_rmse.get(&d).map(|c| c.total),
            })
        })
        .collect();
    v["table1"] = json!(table1);
    v["rho_A_default"] = json!(r.rho_a);
    v["equilibria_vs_paper"] = compare_json(Some(r.n_equilibria as f64), paper::EQUILIBRIA as f64);
    v["record_seconds"] = json!(ident.rows as f64 * softctl_core::DT);
    v["missing_tip_fraction"] = json!(ident.missing as f64 / ident.rows.max(1) as f64);
    v["workspace_vs_paper"] = json!({
        "x": compare_json(Some(2.0 * ws.semi_axes[0]), paper::WORKSPACE[0]),
        "y": compare_json(Some(2.0 * ws.semi_axes[1]), paper::WORKSPACE[1]),
        "z": compare_json(Some(ws.semi_axes[2]), paper::WORKSPACE[2]),
    });
    v["model_tr2"] = json!(ident.paper_path.display().to_string());
    v["rho_A_tr2_vs_paper"] = compare_json(Some(ident.paper_file.report.rho_a), paper::RHO_A);
    v["history_selection"] = json!(r.history_selection);
    v["controller"] = json!(ident.file.controller);
    v["mpc"] = json!(ident.file.mpc);
    v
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
            seg.iter()
                .filter_map(|s| s.pressure.map(|p| (s.t, p[i])))
                .collect(),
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
