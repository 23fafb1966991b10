//! `softctl identify` and `softctl inspect`: [`softctl_lab::identify`], rendered as the
//! summary table or, with `--json`, one JSON object.

use anyhow::Result;
use softctl_core::model::{ModelFile, Provenance};
use softctl_lab::identify::{self, IdentifySpec, InspectSpec, summary_json, summary_table};

use crate::progress::Bars;

/// Runs `softctl identify`: the table on stdout and the file written on stderr, or the
/// JSON summary alone.
pub fn run(args: IdentifySpec) -> Result<()> {
    let (_, model) = identify::identify_file(&args, &Bars::default())?;
    let file = ModelFile::from_model(&model);
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(&summary_json(&file, &args.out))?
        )?;
    } else {
        crate::out::write(&summary_table(&file))?;
        note!("wrote {}", args.out.display());
    }
    Ok(())
}

/// Runs `softctl inspect`: the model file checked ([`identify::inspect`]), its summary and
/// what it was trained on.
pub fn inspect(args: InspectSpec) -> Result<()> {
    let file = identify::inspect(&args)?;
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(&summary_json(&file, &args.model))?
        )?;
    } else {
        crate::out::write(&summary_table(&file))?;
        outln!("\n{}", trained_on(&file.provenance))?;
    }
    Ok(())
}

/// `Trained on DATASET (N rows, sha256 …), plant P, seed S`.
fn trained_on(p: &Provenance) -> String {
    format!(
        "Trained on {} ({} rows, sha256 {}…){}{}",
        p.dataset,
        p.rows,
        &p.dataset_sha256[..12.min(p.dataset_sha256.len())],
        p.plant
            .as_deref()
            .map(|s| format!(", plant {s}"))
            .unwrap_or_default(),
        p.seed.map(|s| format!(", seed {s}")).unwrap_or_default()
    )
}
