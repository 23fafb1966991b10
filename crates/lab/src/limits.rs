//! The bounds on sizes and durations every command checks before it allocates anything or
//! opens a plant (docs/supervisor.md, "Bounded inputs"). Each is far beyond what an
//! experiment needs and well within this machine's memory; an input beyond one is refused
//! with a message that names the bound, instead of an allocation failure, an abort or a run
//! of days.

use std::path::Path;

use anyhow::{Context, Result, bail};

/// The longest record `collect` takes, s (24 h).
pub const MAX_RECORD_SECONDS: f64 = 86_400.0;

/// The most samples a record may have, at any period (24 h at 50 Hz is 4.32 million; at a
/// plant's 1 kHz the bound is 5000 s): about 440 MB in memory and 400 MB of CSV.
pub const MAX_RECORD_SAMPLES: usize = 5_000_000;

/// The largest dataset file `identify` reads, bytes (1 GiB: a record of
/// [`MAX_RECORD_SAMPLES`] rows is about 400 MB).
pub const MAX_DATASET_BYTES: u64 = 1 << 30;

/// The longest header line read before a dataset is recognised, bytes.
pub const MAX_HEADER_BYTES: u64 = 64 << 10;

/// The largest other input file (model, path, obstacle, parameters, gains, rig file), bytes
/// (256 MiB: a path of a million rows is about 40 MB).
pub const MAX_TEXT_BYTES: u64 = 256 << 20;

/// The longest closed-loop run (`track`, a validation run), s (6 h; the log of every row
/// is also kept in memory for the summary and figures).
pub const MAX_RUN_SECONDS: f64 = 21_600.0;

/// The most periods of one run, at any period (6 h at 50 Hz).
pub const MAX_RUN_STEPS: usize = 1_080_000;

/// The most folds of a cross-validation (`identify --folds`).
pub const MAX_FOLDS: usize = 100;

/// The most gain sets `stability --screen` draws.
pub const MAX_SCREEN_SETS: usize = 100_000;

/// The most units `robustness` fabricates (each one a 500 s record, two identifications
/// and two dozen runs: about half a minute).
pub const MAX_UNITS: u64 = 1000;

/// The longest drift `robustness --drift-hours` simulates, h.
pub const MAX_DRIFT_HOURS: f64 = 24.0;

/// Refuses a run of `seconds` (what it is: `what`) longer than [`MAX_RUN_SECONDS`].
pub fn run_seconds(what: &str, seconds: f64) -> Result<()> {
    if !(seconds.is_finite() && seconds <= MAX_RUN_SECONDS) {
        bail!("{what} lasts {seconds} s; a run is at most {MAX_RUN_SECONDS} s (6 h)");
    }
    Ok(())
}

/// Refuses a run of `seconds` (what it is: `what`) longer than [`MAX_RUN_SECONDS`] or of
/// more than [`MAX_RUN_STEPS`] periods of `dt` s.
pub fn run_length(what: &str, seconds: f64, dt: f64) -> Result<()> {
    run_seconds(what, seconds)?;
    let steps = seconds / dt;
    if steps > MAX_RUN_STEPS as f64 {
        bail!(
            "{what} lasts {seconds} s, {steps:.0} periods of {dt} s; a run is at most {MAX_RUN_STEPS} periods ({:.0} s at this period)",
            MAX_RUN_STEPS as f64 * dt
        );
    }
    Ok(())
}

/// Reads a file of at most `limit` bytes: the size is checked before anything is read (a
/// sparse file of gigabytes costs nothing to refuse), and again while reading (a file that
/// grows, a pipe).
pub fn read_bytes(path: &Path, limit: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    if let Ok(m) = file.metadata()
        && m.is_file()
        && m.len() > limit
    {
        bail!(
            "{} is {} bytes; at most {limit} bytes ({}) are read",
            path.display(),
            m.len(),
            human(limit)
        );
    }
    let mut bytes = Vec::new();
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("cannot read {}", path.display()))?;
    if bytes.len() as u64 > limit {
        bail!(
            "{} is larger than {limit} bytes ({}), the most that is read",
            path.display(),
            human(limit)
        );
    }
    Ok(bytes)
}

/// `bytes` of `path` as text; an error names the line of the first byte that is not UTF-8.
pub fn utf8<'a>(path: &Path, bytes: &'a [u8]) -> Result<&'a str> {
    std::str::from_utf8(bytes).map_err(|e| {
        let at = e.valid_up_to();
        let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
        anyhow::anyhow!(
            "{} line {line}: not UTF-8 text (invalid byte 0x{:02x} at byte offset {at})",
            path.display(),
            bytes[at]
        )
    })
}

/// [`read_bytes`] as text ([`utf8`]).
pub fn read_text(path: &Path, limit: u64) -> Result<String> {
    let bytes = read_bytes(path, limit)?;
    utf8(path, &bytes)?;
    Ok(String::from_utf8(bytes).unwrap_or_default())
}

/// `limit` in MiB or GiB.
fn human(bytes: u64) -> String {
    if bytes >= 1 << 30 {
        format!("{} GiB", bytes >> 30)
    } else {
        format!("{} MiB", bytes >> 20)
    }
}
