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
    let mut out = format!(
        "{}: {} rows, {}; the model predicts with the {:?} structure (RMSE, mm)\n\n| prediction | x | y | z | total |\n|---|---:|---:|---:|---:|\n{}\n{}\n{}",
        p.data,
        p.rows,
        p.timing,
        p.structure,
        row("static map alone", &p.static_only),
        row("one step ahead", &p.one_step),
        row("open loop", &p.open_loop)
    );
    out.push_str(
        "\n\n| episode | rows | static map alone | paper, open loop | Koopman, open loop |\n|---|---:|---:|---:|---:|",
    );
    for e in &p.episodes {
        out.push_str(&format!(
            "\n| {} | {} | {:.2} | {:.2} | {} |",
            e.episode,
            e.rows,
            e.static_only.total,
            e.paper.open_loop.total,
            e.koopman
                .map_or("—".to_string(), |k| format!("{:.2}", k.open_loop.total))
        ));
    }
    outln!("{out}")
}
