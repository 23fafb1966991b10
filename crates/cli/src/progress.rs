//! Progress bars for long work (indicatif), one style everywhere.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps labelled `msg`, drawn on stderr (hidden when stderr is not a
/// terminal, so logs and `--json` output stay clean).
pub fn bar(len: u64, msg: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len}, {elapsed} elapsed, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(msg.to_string());
    bar
}

/// The bar of one stage of a multi-stage command (`[2/6] identification [===> ] 1/3`),
/// or a hidden bar when `quiet`. The stage's current item is shown with
/// [`ProgressBar::set_message`], after the counts.
pub fn stage(index: usize, total: usize, name: &str, len: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {elapsed}, eta {eta} {wide_msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("[{index}/{total}] {name}"));
    bar
}
