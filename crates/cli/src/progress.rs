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
