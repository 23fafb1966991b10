//! `softctl tune`: [`softctl_lab::tune::tune`], rendered as the tuned gains and one line per
//! task (or the report as one JSON object with `--json`).

use anyhow::Result;
use softctl_lab::tune::{self, TuneSpec};

/// Runs `softctl tune`.
pub fn run(args: TuneSpec) -> Result<()> {
    let t = tune::tune(&args)?;
    let report = &t.report;
    if args.json {
        return outln!("{}", serde_json::to_string(report)?);
    }
    let g = &t.gains;
    outln!(
        "tuned ({}, {} candidates): K_P diag ({:.3}, {:.3}, {:.3}), K_I diag ({:.3}, {:.3}, {:.3}); ρ(A_aug) = {:.4} ≤ {}",
        report.structure,
        report.evaluated,
        g.k_p[(0, 0)],
        g.k_p[(1, 1)],
        g.k_p[(2, 2)],
        g.k_i[(0, 0)],
        g.k_i[(1, 1)],
        g.k_i[(2, 2)],
        report.rho_a_aug,
        report.margin
    )?;
    if report.backoff < 1.0 {
        outln!(
            "  (the model's optimum was stopped by the guard on the plant: backed off ×{:.3})",
            report.backoff
        )?;
    }
    outln!(
        "start (K_P {}, K_I {}): predicted {:.2} mm, ρ {:.4}",
        t.start.k_p[(0, 0)],
        t.start.k_i[(0, 0)],
        t.start_predicted_rmse,
        t.start_rho
    )?;
    let shown = |v: Option<f64>| v.map_or("tripped".to_string(), |v| format!("{v:.2} mm"));
    for r in &report.tasks {
        if !args.verify {
            outln!("  {}: predicted {:.2} mm", r.name, r.predicted_mm)?;
            continue;
        }
        let ratio = match (r.measured_mm, r.measured_paper_gains_mm) {
            (Some(m), Some(p)) => format!("; ratio to paper {:.2}", m / p),
            _ => String::new(),
        };
        outln!(
            "  {}: predicted {:.2} mm; on the plant {} (paper gains {}, the model's default {}{ratio})",
            r.name,
            r.predicted_mm,
            shown(r.measured_mm),
            shown(r.measured_paper_gains_mm),
            shown(r.measured_default_gains_mm),
        )?;
    }
    Ok(())
}
