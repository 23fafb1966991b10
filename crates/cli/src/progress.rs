//! The CLI's [`Observer`]: indicatif bars on stderr, one style everywhere (hidden when stderr
//! is not a terminal, so logs and `--json` output stay clean), and the stage times of a
//! multi-stage command as lines on stderr.

use indicatif::{ProgressBar, ProgressStyle};
use softctl_lab::observe::{Observer, Progress, Silent};

/// Bars on stderr, or nothing when `quiet`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Bars {
    /// Draw no bars (stage times are still printed).
    pub quiet: bool,
}

/// One bar, cleared when dropped.
#[derive(Debug)]
struct Bar(ProgressBar);

impl Drop for Bar {
    fn drop(&mut self) {
        self.0.finish_and_clear();
    }
}

impl Progress for Bar {
    fn set_length(&self, len: u64) {
        self.0.set_length(len);
    }
    fn inc(&self, n: u64) {
        self.0.inc(n);
    }
    fn set_position(&self, done: u64) {
        self.0.set_position(done);
    }
    fn set_message(&self, msg: &str) {
        self.0.set_message(msg.to_owned());
    }
}

impl Observer for Bars {
    fn begin(&self, label: &str, len: u64) -> Box<dyn Progress> {
        if self.quiet {
            return Box::new(Silent);
        }
        let bar = ProgressBar::new(len);
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} {elapsed}, eta {eta} {wide_msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(label.to_owned());
        Box::new(Bar(bar))
    }

    fn stage_done(&self, index: usize, total: usize, name: &str, seconds: f64) {
        note!("[{index}/{total}] {name}: {seconds:.1} s");
    }

    fn note(&self, text: &str) {
        note!("{text}");
    }
}
