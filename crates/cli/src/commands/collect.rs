//! `softctl collect`: [`softctl_lab::collect::collect`], then one line on stderr saying what
//! was written.

use anyhow::Result;
use softctl_lab::collect::{self, CollectSpec, meta_path};

use crate::progress::Bars;

/// Runs `softctl collect` (bars unless `--quiet`).
pub fn run(args: CollectSpec) -> Result<()> {
    let done = collect::collect(&args, &Bars { quiet: args.quiet })?;
    let valid = done.samples.iter().filter(|s| s.tip.is_some()).count();
    note!(
        "wrote {} ({} rows, {:.1} s, {} levels, {:.2} % tip samples missing) and {}",
        args.out.display(),
        done.meta.rows,
        done.meta.rows as f64 * done.meta.dt,
        done.meta.excitation.levels,
        100.0 * (done.meta.rows - valid) as f64 / done.meta.rows.max(1) as f64,
        meta_path(&args.out).display()
    );
    Ok(())
}
