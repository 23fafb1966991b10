//! `softctl reproduce`: [`softctl_lab::reproduce::reproduce`] with the stage bars, then
//! where the report is; an incomplete report ends in an error.

use anyhow::{Result, bail};
use softctl_lab::reproduce::{self, ReproduceSpec};

use crate::progress::Bars;

/// Runs `softctl reproduce`.
pub fn run(args: ReproduceSpec) -> Result<()> {
    let r = reproduce::reproduce(&args, &Bars { quiet: args.quiet })?;
    note!(
        "reproduce: {:.1} s in all; open {}",
        r.total_seconds,
        r.index.display()
    );
    if !r.failures.is_empty() {
        bail!(
            "the report is incomplete ({}); it says what is missing",
            r.failures.join("; ")
        );
    }
    Ok(())
}
