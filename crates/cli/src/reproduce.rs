//! `softctl reproduce`: the paper's experiments on the built-in simulator, end to end.
//!
//! Today: the 500 s staircase training record (Section III-A, Fig. 4), its equilibria, the
//! workspace extents (Fig. 2) and a first static-map fit for d = 1-4 (Table I). Later
//! issues add identification, tracking (Tables II, III), stability and the figures.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use nalgebra::Vector3;
use serde::Serialize;
use softctl_core::static_map::{equilibria, fit_static_map, static_rmse};

use crate::collect;
use crate::plant_spec::PlantArgs;
use crate::plot::{Chart, Series, chart};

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

#[derive(Debug, Serialize)]
struct Summary {
    dataset: String,
    rows: usize,
    missing_tip_pct: f64,
    n_equilibria: usize,
    workspace_extent_mm: [f64; 3],
    paper_workspace_mm: [f64; 3],
    static_rmse_mm: Vec<StaticRow>,
}

#[derive(Debug, Serialize)]
struct StaticRow {
    degree: usize,
    x: f64,
    y: f64,
    z: f64,
    total: f64,
    paper_total: f64,
}

/// `softctl reproduce`.
pub fn run(args: Args) -> Result<()> {
    let data_dir = args.out.join("data");
    std::fs::create_dir_all(&data_dir)
        .with_context(|| format!("cannot create {}", data_dir.display()))?;
    let csv = data_dir.join("staircase.csv");
    eprintln!(
        "[1/1] staircase training record, {} s on sim unit {} → {}",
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
        },
        seed: args.seed,
        seconds: args.seconds,
        hold: 3.0,
        p_max: softctl_core::P_MAX_KPA,
        out: csv.clone(),
        quiet: args.quiet,
    })?;
    let samples = &collected.samples;
    let eq = equilibria(samples, softctl_core::DT);
    anyhow::ensure!(
        eq.len() >= 40,
        "only {} equilibria in {}: too short a record for Table I",
        eq.len(),
        csv.display()
    );
    let lo = eq
        .iter()
        .fold(Vector3::repeat(f64::INFINITY), |a, e| a.inf(&e.tip));
    let hi = eq
        .iter()
        .fold(Vector3::repeat(f64::NEG_INFINITY), |a, e| a.sup(&e.tip));
    let extent = hi - lo;
    let mut rows = Vec::new();
    for d in 1..=4 {
        let map = fit_static_map(&eq, d, 1e-4, softctl_core::P_MAX_KPA)
            .context("static-map fit failed")?;
        let r = static_rmse(&map, &eq);
        rows.push(StaticRow {
            degree: d,
            x: r.axis.x,
            y: r.axis.y,
            z: r.axis.z,
            total: r.total,
            paper_total: PAPER_TABLE_I[d - 1],
        });
    }
    let fig_dir = args.out.join("figures");
    std::fs::create_dir_all(&fig_dir)
        .with_context(|| format!("cannot create {}", fig_dir.display()))?;
    for (file, title, a, b, xl, yl) in [
        (
            "workspace_xy.svg",
            "Equilibria of the staircase, X_A-Y_A footprint (cf. Fig. 2c)",
            0,
            1,
            "x [mm]",
            "y [mm]",
        ),
        (
            "workspace_xz.svg",
            "Equilibria of the staircase, X_A-Z_A height (cf. Fig. 2b)",
            0,
            2,
            "x [mm]",
            "z [mm]",
        ),
    ] {
        let pts = eq.iter().map(|e| (e.tip[a], e.tip[b])).collect();
        chart(
            &fig_dir.join(file),
            &Chart {
                title,
                x_label: xl,
                y_label: yl,
            },
            &[Series::markers("equilibrium", pts)],
        )?;
    }
    let missing = samples.iter().filter(|s| s.tip.is_none()).count();
    let summary = Summary {
        dataset: "data/staircase.csv".into(),
        rows: samples.len(),
        missing_tip_pct: 100.0 * missing as f64 / samples.len() as f64,
        n_equilibria: eq.len(),
        workspace_extent_mm: [extent.x, extent.y, extent.z],
        paper_workspace_mm: PAPER_WORKSPACE,
        static_rmse_mm: rows,
    };
    let mut md = String::new();
    writeln!(
        md,
        "# softctl reproduce: Kumar & Barth on the simulated actuator (unit {})\n",
        args.unit
    )?;
    writeln!(
        md,
        "Training record: `{}`, {} rows ({:.0} s at 50 Hz), {:.2} % of tip samples missing (dropouts), {} equilibria.\n",
        summary.dataset,
        summary.rows,
        summary.rows as f64 * 0.02,
        summary.missing_tip_pct,
        summary.n_equilibria
    )?;
    writeln!(
        md,
        "## Workspace (Fig. 2)\n\n| | x | y | z |\n|---|---|---|---|"
    )?;
    writeln!(
        md,
        "| equilibria extent, sim | {:.0} mm | {:.0} mm | {:.0} mm |",
        extent.x, extent.y, extent.z
    )?;
    writeln!(md, "| half-ellipsoid, paper | 195 mm | 200 mm | 63 mm |\n")?;
    writeln!(
        md,
        "![footprint](figures/workspace_xy.svg) ![height](figures/workspace_xz.svg)\n"
    )?;
    writeln!(
        md,
        "## Static map RMSE (Table I), ridge λ = 1e-4, in-sample\n"
    )?;
    writeln!(
        md,
        "| d | x | y | z | total, sim | total, paper |\n|---|---|---|---|---|---|"
    )?;
    for r in &summary.static_rmse_mm {
        writeln!(
            md,
            "| {} | {:.2} | {:.2} | {:.2} | **{:.2}** | {:.2} |",
            r.degree, r.x, r.y, r.z, r.total, r.paper_total
        )?;
    }
    let report = args.out.join("README.md");
    std::fs::write(&report, &md).with_context(|| format!("cannot write {}", report.display()))?;
    let json = args.out.join("summary.json");
    std::fs::write(&json, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("cannot write {}", json.display()))?;
    println!("{md}");
    eprintln!("report in {}", args.out.display());
    Ok(())
}
