//! `softctl predict`: [`softctl_lab::predict`], rendered as a table or one JSON object.

use anyhow::Result;
use softctl_core::model::RmseEntry;
use softctl_lab::predict::{self, PredictSpec};

/// Runs `softctl predict`.
pub fn run(args: PredictSpec) -> Result<()> {
    let p = predict::predict(&args)?;
    if args.json {
        return outln!("{}", serde_json::to_string(&p)?);
    }
    let row = |name: &str, r: &RmseEntry| {
        format!(
            "| {name} | {:.2} | {:.2} | {:.2} | {:.2} |",
            r.x, r.y, r.z, r.total
        )
    };
    outln!(
        "{}: {} rows, {} scored one step ahead (RMSE, mm)\n\n| prediction | x | y | z | total |\n|---|---:|---:|---:|---:|\n{}\n{}\n{}",
        p.data,
        p.rows,
        p.samples,
        row("static map alone", &p.static_only),
        row("one step ahead", &p.one_step),
        row("open loop", &p.open_loop)
    )
}
