//! `softctl robustness`: [`softctl_lab::robustness::robustness`], rendered as markdown
//! tables (or one JSON object with `--json`).

use anyhow::Result;
use softctl_lab::robustness::{self, RobustnessSpec};

use crate::progress::Bars;

/// Runs `softctl robustness`.
pub fn run(args: RobustnessSpec) -> Result<()> {
    let r = robustness::robustness(&args, &Bars::default())?;
    if args.json {
        return outln!("{}", r.json());
    }
    crate::out::write(&r.markdown())
}
