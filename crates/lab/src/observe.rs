//! Progress of long work, for whoever runs it: the CLI draws bars (indicatif), a notebook
//! may print or call back, a test shows nothing ([`Silent`]). The experiments report through
//! these traits and never draw anything themselves.

/// One piece of long work in progress. Ends when dropped.
pub trait Progress: Send + Sync {
    /// The number of steps, once it is known.
    fn set_length(&self, _len: u64) {}
    /// `n` more steps are done.
    fn inc(&self, _n: u64) {}
    /// `done` steps are done in all.
    fn set_position(&self, _done: u64) {}
    /// What is being done now (a plant's name, a gain set).
    fn set_message(&self, _msg: &str) {}
}

/// Whoever watches the experiments: starts a [`Progress`] for each long piece of work and
/// hears the end of each stage of a multi-stage run.
pub trait Observer: Send + Sync {
    /// Long work labelled `label` begins, `len` steps (0 when not known yet).
    fn begin(&self, label: &str, len: u64) -> Box<dyn Progress>;
    /// Stage `index` of `total` (from 1), `name`, took `seconds` of wall time.
    fn stage_done(&self, _index: usize, _total: usize, _name: &str, _seconds: f64) {}
    /// A remark for the operator (a fallback taken, a run that did not finish).
    fn note(&self, _text: &str) {}
}

/// Shows nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Progress for Silent {}

impl Observer for Silent {
    fn begin(&self, _: &str, _: u64) -> Box<dyn Progress> {
        Box::new(Silent)
    }
}

/// An error and its causes as one line, `context: cause: cause`, as an operator reads it
/// and as the logs and reports record it. A cause whose text its parent already ends with
/// (an error that quotes its source, as thiserror's `"{0}"` wrappers do) is not repeated.
pub fn one_line(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for c in e.chain() {
        let text = c.to_string();
        if !parts.last().is_some_and(|p| p.ends_with(&text)) {
            parts.push(text);
        }
    }
    parts.join(": ")
}
