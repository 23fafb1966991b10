//! `softctl study`: [`softctl_lab::study::study`], its markdown table on stdout (the same
//! as `study.md`).

use anyhow::Result;
use softctl_lab::study::{self, StudySpec};

use crate::progress::Bars;

/// Runs `softctl study`.
pub fn run(args: StudySpec) -> Result<()> {
    crate::out::write(&study::study(&args, &Bars::default())?.markdown)
}
