//! The training record: one row per sample, the CSV layout of docs/conventions.md
//! ("Dataset"), for any chamber count n and tip dimension m.
//!
//! Header `t[,episode],P1_cmd..Pn_cmd[,P1..Pn],x,y[,z]`, in any order, further columns
//! ignored: the `P*_cmd` columns give n (1 to 8, numbered without a gap), `z` present or not
//! gives m = 3 or 2. Row k holds the command applied from `t_k` until `t_{k+1}` and the
//! pressures (kPa gauge, optional) and tip position (mm) measured at `t_k`, before that
//! command acts. An empty tip (every coordinate) is a dropout; empty measured pressures
//! (all of them) are a sample without one.
//!
//! **Episodes.** An `episode` column splits the record into separate recordings (rows
//! with the same label, in one block); time may restart in each. Several files read with
//! [`Dataset::concat`] are episodes too. Nothing — no hold, no snapshot pair — spans two
//! episodes.
//!
//! **Period and jitter.** The period is the sidecar's (or the caller's), else the median
//! row interval. An episode whose rows are all a whole number of periods apart (within
//! [`PERIOD_TOLERANCE`]) is read as it is, each missing period a sample without a tip; an
//! episode whose intervals scatter around the period (a real log, Bruder et al.'s ran
//! from 0.054 to 0.182 s around 0.083 s) is resampled onto the period's grid from its first
//! row: the command held from the last row at or before the grid time (it was applied
//! until the next row), tip and measured pressures linearly interpolated between the two
//! rows around it when they are at most [`MAX_INTERPOLATED_PERIODS`] periods apart,
//! missing otherwise. [`Timing`] reports what was found. Only a rate that really changes
//! — the median interval over [`RATE_WINDOW`] rows more than [`RATE_TOLERANCE`] off the
//! period — is refused.

use std::collections::HashSet;
use std::io::Write;
use std::ops::Range;

use nalgebra::Vector3;

use crate::chambers::{Channels, MAX_CHANNELS, Outputs, Pressures};
use crate::identify::csv::{self, CsvError};
use crate::runtime::plant::{Measurement, PressureCommand};

/// Largest deviation of a row spacing from a whole number of periods, as a fraction of
/// the period, for an episode to be read without resampling.
pub const PERIOD_TOLERANCE: f64 = 0.01;

/// Rows over which the local rate is measured (the median of their intervals).
pub const RATE_WINDOW: usize = 25;

/// Largest deviation of the local median interval from the period, as a fraction of it:
/// beyond, the rate changes within the episode, and the record is refused.
pub const RATE_TOLERANCE: f64 = 0.2;

/// A jittered episode is interpolated only between rows at most this many periods apart;
/// grid times in a longer interval have no tip (a dropout, not a guess).
pub const MAX_INTERPOLATED_PERIODS: f64 = 2.5;

/// Largest share of a record's samples that may be missing as whole periods (rows `k · dt`
/// apart, k ≥ 2: frames a rig passed over, [`Dataset::parse_csv`]). More is refused: it is
/// more likely a record read at the wrong period (every row two periods apart) than a rig
/// that missed every other frame.
pub const MAX_MISSED_FRACTION: f64 = 0.1;

/// A number with at most six significant digits and no trailing zeros (0.009999999999999998
/// is written 0.01).
fn short(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return v.to_string();
    }
    let digits = (5 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let t = format!("{v:.digits$}");
    if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    }
}

/// Largest magnitude of a tip coordinate accepted in a dataset, mm (the actuator is some
/// 200 mm long; anything near this is an overflow or a unit error, and squared by the
/// identification it would overflow to infinity).
pub const MAX_ABS_POSITION_MM: f64 = 1e6;

/// Largest magnitude of a pressure (commanded or measured) accepted in a dataset, kPa.
pub const MAX_ABS_PRESSURE_KPA: f64 = 1e6;

/// Largest magnitude of a time accepted in a dataset, s (about 30 years).
pub const MAX_ABS_TIME_S: f64 = 1e9;

/// The dataset header of the paper's actuator (n = 3, m = 3, measured pressures), as
/// docs/conventions.md fixes it; [`Layout::header`] for any other.
pub const HEADER: &str = "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z";

const CMD: [&str; MAX_CHANNELS] = [
    "P1_cmd", "P2_cmd", "P3_cmd", "P4_cmd", "P5_cmd", "P6_cmd", "P7_cmd", "P8_cmd",
];
const MEASURED: [&str; MAX_CHANNELS] = ["P1", "P2", "P3", "P4", "P5", "P6", "P7", "P8"];
const TIP: [&str; 3] = ["x", "y", "z"];

/// What a record holds: n, m, and whether it has measured pressures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Chamber count n (the `P*_cmd` columns).
    pub channels: Channels,
    /// Tip coordinates m (`x, y` or `x, y, z`).
    pub outputs: Outputs,
    /// Whether the `P1..Pn` columns are there.
    pub measured_pressure: bool,
}

impl Layout {
    /// The paper's: three chambers, a tip in space, measured pressures.
    pub const PAPER: Self = Self {
        channels: Channels::THREE,
        outputs: Outputs::SPATIAL,
        measured_pressure: true,
    };

    /// A record of `channels` chambers and `outputs` tip coordinates with measured
    /// pressures (what `collect` writes).
    pub fn new(channels: Channels, outputs: Outputs) -> Self {
        Self {
            channels,
            outputs,
            measured_pressure: true,
        }
    }

    /// The header line, without its newline: `t,P1_cmd..Pn_cmd[,P1..Pn],x,y[,z]`.
    ///
    /// ```
    /// use softctl_core::identify::dataset::{Layout, HEADER};
    /// assert_eq!(Layout::PAPER.header(), HEADER);
    /// ```
    pub fn header(&self) -> String {
        let n = self.channels.get();
        let mut cols = vec!["t"];
        cols.extend(&CMD[..n]);
        if self.measured_pressure {
            cols.extend(&MEASURED[..n]);
        }
        cols.extend(&TIP[..self.outputs.get()]);
        cols.join(",")
    }
}

/// One row of the dataset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time of the measurement, s.
    pub t: f64,
    /// Command applied from `t` for one period, kPa gauge (or the record's input unit).
    pub command: Pressures,
    /// Measured chamber pressures at `t`, kPa gauge, when the record has them.
    pub pressure: Option<Pressures>,
    /// Measured tip position at `t`, mm, actuator frame (`z = 0` for a planar tip);
    /// `None` on a dropout.
    pub tip: Option<Vector3<f64>>,
}

impl Sample {
    /// The row made of a measurement and the command that follows it.
    pub fn new(measurement: &Measurement, command: PressureCommand) -> Self {
        Self {
            t: measurement.t,
            command: command.pressures(),
            pressure: Some(measurement.pressure),
            tip: measurement.tip,
        }
    }

    /// Formats the row in the columns of `layout.header()`, with its newline. Time to
    /// 1 µs, pressures to 1 Pa, positions to 0.1 µm: below every noise floor, so nothing
    /// measurable is rounded away.
    pub fn to_csv_line(&self, layout: &Layout) -> String {
        use std::fmt::Write as _;
        let mut s = format!("{:.6}", self.t);
        for c in self.command.iter() {
            let _ = write!(s, ",{c:.3}");
        }
        if layout.measured_pressure {
            match &self.pressure {
                Some(p) => p.iter().for_each(|p| {
                    let _ = write!(s, ",{p:.3}");
                }),
                None => (0..layout.channels.get()).for_each(|_| s.push(',')),
            }
        }
        let m = layout.outputs.get();
        match self.tip {
            Some(y) => y.iter().take(m).for_each(|v| {
                let _ = write!(s, ",{v:.4}");
            }),
            None => (0..m).for_each(|_| s.push(',')),
        }
        s.push('\n');
        s
    }
}

/// Writes a dataset row by row. Each row goes out as one complete line, so a reader — or a
/// collection that is interrupted — never sees half a row if the writer is line-buffered
/// (wrap files in [`std::io::LineWriter`]).
#[derive(Debug)]
pub struct DatasetWriter<W: Write> {
    out: W,
    layout: Layout,
    rows: usize,
}

impl<W: Write> DatasetWriter<W> {
    /// Writes the header of `layout` and returns the writer.
    pub fn new(mut out: W, layout: Layout) -> std::io::Result<Self> {
        writeln!(out, "{}", layout.header())?;
        Ok(Self {
            out,
            layout,
            rows: 0,
        })
    }

    /// Appends one row.
    pub fn push(&mut self, sample: &Sample) -> std::io::Result<()> {
        self.out
            .write_all(sample.to_csv_line(&self.layout).as_bytes())?;
        self.rows += 1;
        Ok(())
    }

    /// Number of rows written.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// One recording within a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Its label: the `episode` column's value, the file name for a whole file.
    pub label: String,
    /// The file it was read from.
    pub file: String,
    /// Its samples in [`Dataset::samples`].
    pub samples: Range<usize>,
    /// The file lines of its first and last rows (1-based, the header is line 1).
    pub lines: (usize, usize),
    /// Whether its jittered rows were resampled onto the period's grid.
    pub resampled: bool,
}

/// What the row times of a dataset showed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// The period the samples are on, s.
    pub dt: f64,
    /// Whether the period came from the caller (a sidecar, `--dt`) rather than the rows.
    pub given: bool,
    /// Row intervals looked at (within episodes).
    pub intervals: usize,
    /// Their median, s (the period when none was given).
    pub median: f64,
    /// The shortest, s.
    pub min: f64,
    /// The longest, s.
    pub max: f64,
    /// Share of the intervals more than [`PERIOD_TOLERANCE`] off a whole number of periods.
    pub off_period: f64,
    /// Episodes resampled onto the grid.
    pub resampled: usize,
    /// Grid samples without a row (missed frames, long intervals): no tip.
    pub missed: usize,
}

impl Timing {
    /// One line for a report: "period 0.083 s (median interval 0.0833 s, 0.054-0.182 s,
    /// 11 % more than 1 % off; 17 episodes resampled)".
    pub fn summary(&self) -> String {
        let mut s = format!(
            "period {} s ({}; intervals {}-{} s, median {} s, {:.1} % more than {:.0} % off a whole number of periods",
            short(self.dt),
            if self.given {
                "given"
            } else {
                "the median interval"
            },
            short(self.min),
            short(self.max),
            short(self.median),
            100.0 * self.off_period,
            100.0 * PERIOD_TOLERANCE,
        );
        if self.resampled > 0 {
            s.push_str(&format!(
                "; {} episode(s) resampled onto the period",
                self.resampled
            ));
        }
        if self.missed > 0 {
            s.push_str(&format!("; {} samples missing", self.missed));
        }
        s.push(')');
        s
    }
}

/// A dataset as read from CSV: the rows and where they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Name used in messages (usually the file path).
    pub name: String,
    /// The samples, episode after episode, each in time order on the period's grid.
    pub samples: Vec<Sample>,
    /// Sample period, s.
    pub dt: f64,
    /// n, m, measured pressures.
    pub layout: Layout,
    /// The recordings ([`Episode::samples`] tile [`Dataset::samples`]).
    pub episodes: Vec<Episode>,
    /// What the row times showed.
    pub timing: Timing,
}

/// What is wrong with a dataset file. Every variant names the file, and the line and column
/// where there is one (line 1 is the header).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DatasetError {
    /// The file's shape or a number is wrong (field count, non-numeric, non-finite or
    /// absurd value, an empty file, a repeated column).
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// The header lacks, or misnumbers, the columns a dataset needs.
    #[error(
        "{file} line 1: {what} (the header is `t[,episode],P1_cmd..Pn_cmd[,P1..Pn],x,y[,z]`, e.g. `{HEADER}`)"
    )]
    Header {
        /// File name.
        file: String,
        /// What is wrong.
        what: String,
    },
    /// An empty field where a value is required (only a whole tip, or all measured
    /// pressures, may be missing).
    #[error(
        "{file} line {line}, column {column}: empty field (only the whole tip, for a dropout, or all measured pressures may be empty)"
    )]
    MissingValue {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// Column name.
        column: &'static str,
    },
    /// Time does not increase within an episode.
    #[error("{file} line {line}: t = {t} s does not increase (previous row {previous} s){hint}")]
    TimeNotIncreasing {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// This row's time, s.
        t: f64,
        /// The previous row's time, s.
        previous: f64,
        /// A hint for a record without an `episode` column.
        hint: &'static str,
    },
    /// An episode label that comes back after another episode.
    #[error(
        "{file} line {line}: episode `{label}` comes back after another one (the rows of an episode must be together)"
    )]
    EpisodeResumed {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// The label.
        label: String,
    },
    /// Too many whole periods missing between rows ([`MAX_MISSED_FRACTION`]).
    #[error(
        "{file}: {missed} of {samples} samples missing between rows a whole number of {} s periods apart (more than {:.0} %): is the period right?",
        short(*expected),
        MAX_MISSED_FRACTION * 100.0
    )]
    TooManyMissed {
        /// File name.
        file: String,
        /// Samples missing (periods without a row).
        missed: usize,
        /// Samples with them.
        samples: usize,
        /// Expected period, s.
        expected: f64,
    },
    /// Rows not spaced by the sample period the caller gave.
    #[error(
        "{file} line {line}: rows {} s apart, expected the {} s period ({} Hz)",
        short(*spacing),
        short(*expected),
        short(1.0 / *expected)
    )]
    WrongPeriod {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// Spacing found (the median over the rows there), s.
        spacing: f64,
        /// Expected period, s.
        expected: f64,
    },
    /// The rate changes within an episode.
    #[error(
        "{file} line {line}: rows {} s apart here, against {} s over the record: the rate changes within episode `{episode}` (split the record into episodes, or resample it)",
        short(*spacing),
        short(*period)
    )]
    RateChange {
        /// File name.
        file: String,
        /// 1-based line where the local rate is off.
        line: usize,
        /// The episode.
        episode: String,
        /// The local median interval, s.
        spacing: f64,
        /// The record's period, s.
        period: f64,
    },
    /// Files that cannot be one dataset.
    #[error("{file}: {what}")]
    Mismatch {
        /// The file that differs.
        file: String,
        /// How.
        what: String,
    },
    /// A header and no data.
    #[error("{file}: no data rows after the header")]
    NoRows {
        /// File name.
        file: String,
    },
}

/// Where each column is.
struct Columns {
    t: usize,
    episode: Option<usize>,
    command: Vec<usize>,
    measured: Option<Vec<usize>>,
    tip: Vec<usize>,
    fields: usize,
    layout: Layout,
}

fn columns(file: &str, first: Option<(usize, &str)>) -> Result<Columns, DatasetError> {
    let Some((_, line)) = first else {
        return Err(CsvError::Empty {
            file: file.to_owned(),
            header: HEADER,
        }
        .into());
    };
    let names: Vec<&str> = line.split(',').map(str::trim).collect();
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(CsvError::DuplicateColumn {
                file: file.to_owned(),
                name: (*n).to_owned(),
            }
            .into());
        }
    }
    let bad = |what: String| DatasetError::Header {
        file: file.to_owned(),
        what,
    };
    let at = |name: &str| names.iter().position(|n| *n == name);
    // a numbered family `P{i}{suffix}`: every i from 1 to the largest, without a gap
    let numbered = |suffix: &str| -> Result<Vec<usize>, DatasetError> {
        let mut found: Vec<(usize, usize)> = names
            .iter()
            .enumerate()
            .filter_map(|(pos, n)| {
                let i: usize = n.strip_prefix('P')?.strip_suffix(suffix)?.parse().ok()?;
                (i >= 1).then_some((i, pos))
            })
            .collect();
        found.sort_unstable();
        let largest = found.last().map_or(0, |f| f.0);
        if let Some(gap) = (1..=largest).find(|i| !found.iter().any(|f| f.0 == *i)) {
            return Err(bad(format!(
                "column `P{gap}{suffix}` is missing but `P{largest}{suffix}` is there: the chambers are numbered 1 to n without a gap"
            )));
        }
        if largest > MAX_CHANNELS {
            return Err(bad(format!(
                "{largest} pressure channels (`P{largest}{suffix}`): softctl handles 1 to {MAX_CHANNELS}"
            )));
        }
        Ok(found.into_iter().map(|f| f.1).collect())
    };
    let t = at("t").ok_or_else(|| bad("missing column `t`".into()))?;
    let command = numbered("_cmd")?;
    if command.is_empty() {
        return Err(bad("no command column `P1_cmd`".into()));
    }
    let measured = numbered("")?;
    let measured = match measured.len() {
        0 => None,
        k if k == command.len() => Some(measured),
        k => {
            return Err(bad(format!(
                "{k} measured pressure columns for {} commanded ones: give P1..P{} or none",
                command.len(),
                command.len()
            )));
        }
    };
    let tip: Vec<Option<usize>> = TIP.iter().map(|c| at(c)).collect();
    let tip = match tip.as_slice() {
        [Some(x), Some(y), Some(z)] => vec![*x, *y, *z],
        [Some(x), Some(y), None] => vec![*x, *y],
        _ => {
            let present: Vec<&str> = TIP
                .iter()
                .zip(&tip)
                .filter_map(|(n, p)| p.map(|_| *n))
                .collect();
            return Err(bad(if present.is_empty() {
                "no tip column: the tip is `x,y` (planar) or `x,y,z`".into()
            } else {
                format!(
                    "the tip has only `{}`: it is `x,y` (planar) or `x,y,z`",
                    present.join(",")
                )
            }));
        }
    };
    let layout = Layout {
        channels: Channels::new(command.len()).map_err(|e| bad(e.to_string()))?,
        outputs: Outputs::new(tip.len()).map_err(|e| bad(e.to_string()))?,
        measured_pressure: measured.is_some(),
    };
    Ok(Columns {
        t,
        episode: at("episode"),
        command,
        measured,
        tip,
        fields: names.len(),
        layout,
    })
}

/// A row as read, before the grid.
#[derive(Debug, Clone, Copy)]
struct Row {
    line: usize,
    sample: Sample,
}

/// Reads the numbers of the columns `cols` (named `names`, bounded by `bound`) of a row
/// into `out`; `Ok(false)` when all are empty and `may_be_empty`.
#[allow(clippy::too_many_arguments)] // the row, its fields, and the group's three facts
fn group(
    file: &str,
    line: usize,
    fields: &[&str],
    cols: &[usize],
    names: &[&'static str],
    bound: (f64, &'static str),
    may_be_empty: bool,
    out: &mut [f64],
) -> Result<bool, DatasetError> {
    let mut empty = 0;
    let mut first_empty = None;
    for (j, (&c, &name)) in cols.iter().zip(names).enumerate() {
        match csv::number(file, line, name, fields[c])? {
            Some(v) => out[j] = csv::plausible(file, line, name, v, bound.0, bound.1)?,
            None => {
                empty += 1;
                first_empty.get_or_insert(name);
            }
        }
    }
    match first_empty {
        None => Ok(true),
        Some(_) if may_be_empty && empty == cols.len() => Ok(false),
        Some(column) => Err(DatasetError::MissingValue {
            file: file.to_owned(),
            line,
            column,
        }),
    }
}

/// The median of `v` (sorted in place); `None` when empty.
fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable_by(f64::total_cmp);
    let k = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[k]
    } else {
        0.5 * (v[k - 1] + v[k])
    })
}

/// Whether `interval` is a whole number ≥ 1 of periods `dt` (within the tolerance).
fn on_grid(interval: f64, dt: f64) -> bool {
    let periods = (interval / dt).round();
    periods >= 1.0 && (interval - periods * dt).abs() <= PERIOD_TOLERANCE * dt
}

impl Dataset {
    /// [`Dataset::parse_csv`] at the period the record itself shows: the median interval
    /// between rows within an episode (a record without a sidecar naming its period). A
    /// record without two rows in an episode keeps the default 0.02 s.
    pub fn parse_csv_any_period(name: &str, text: &str) -> Result<Self, DatasetError> {
        Self::parse(name, text, None)
    }

    /// Parses a dataset CSV (docs/conventions.md layout) whose period is `dt`.
    ///
    /// The header names the columns of the [module](self) layout (in any order; further
    /// columns are allowed and ignored); every row has as many fields as the header; every
    /// value is a finite number of plausible magnitude ([`MAX_ABS_POSITION_MM`],
    /// [`MAX_ABS_PRESSURE_KPA`], [`MAX_ABS_TIME_S`]); only the whole tip or all measured
    /// pressures may be empty; time increases within an episode. `name` is used in the
    /// error messages. Blank lines and a leading UTF-8 byte-order mark are skipped.
    ///
    /// **Missed samples.** Rows a whole number k ≥ 2 of periods apart are a gap in the
    /// measurements, not in time: a rig on the mocap clock passes over a frame that came
    /// while the controller was late (docs/rig.md), and the command of the row before the
    /// gap was held until the next row. The gap becomes k − 1 samples, each with that
    /// command (it was applied), no tip (nothing was measured) and the pressures of the row
    /// before (which identification does not use); so a sample stays one period, a hold
    /// keeps its real duration, and no snapshot pair spans the gap. At most
    /// [`MAX_MISSED_FRACTION`] of the samples may be missed that way. Rows that are no
    /// whole number of periods apart are resampled (module docs).
    ///
    /// ```
    /// use softctl_core::identify::dataset::{Dataset, HEADER};
    /// // 20 samples at 50 Hz; the rig passed over the one at t = 0.1 s
    /// let mut text = format!("{HEADER}\n");
    /// for k in (0..20).filter(|&k| k != 5) {
    ///     text.push_str(&format!("{:.6},10,0,0,0,0,0,1,2,200\n", k as f64 * 0.02));
    /// }
    /// let d = Dataset::parse_csv("gap.csv", &text, 0.02).unwrap();
    /// assert_eq!(d.samples.len(), 20);
    /// assert!(d.samples[5].tip.is_none());
    /// assert_eq!(d.samples[5].command, d.samples[4].command);
    /// ```
    ///
    /// ```
    /// use softctl_core::identify::dataset::Dataset;
    /// // two chambers, a planar tip, no measured pressures, two episodes
    /// let text = "t,episode,P1_cmd,P2_cmd,x,y\n0,a,1,2,,\n0.1,a,1,2,0.5,3\n0,b,4,0,1,1\n";
    /// let d = Dataset::parse_csv("mem.csv", text, 0.1).unwrap();
    /// assert_eq!((d.layout.channels.get(), d.layout.outputs.get()), (2, 2));
    /// assert_eq!(d.episodes.len(), 2);
    /// assert!(d.samples[0].tip.is_none());
    /// let err = Dataset::parse_csv("mem.csv", "t,P1_cmd,P3_cmd,x,y\n", 0.02).unwrap_err();
    /// assert!(err.to_string().starts_with("mem.csv line 1: column `P2_cmd` is missing"));
    /// ```
    pub fn parse_csv(name: &str, text: &str, dt: f64) -> Result<Self, DatasetError> {
        Self::parse(name, text, Some(dt))
    }

    fn parse(name: &str, text: &str, dt: Option<f64>) -> Result<Self, DatasetError> {
        let file = || name.to_owned();
        let mut lines = csv::lines(text);
        let cols = columns(name, lines.next())?;
        let layout = cols.layout;
        let (n, m) = (layout.channels.get(), layout.outputs.get());
        let mut fields: Vec<&str> = Vec::with_capacity(cols.fields);
        let mut rows: Vec<Row> = Vec::with_capacity(text.len() / 64);
        // (label, first row) of each episode
        let mut starts: Vec<(String, usize)> = Vec::new();
        let mut seen: HashSet<String> = HashSet::new();
        let mut buf = [0.0f64; MAX_CHANNELS];
        for (line, l) in lines {
            csv::split_fields(name, line, l, cols.fields, &mut fields)?;
            let label = cols.episode.map_or("", |c| fields[c]);
            if starts.last().is_none_or(|s| s.0 != label) {
                if !seen.insert(label.to_owned()) {
                    return Err(DatasetError::EpisodeResumed {
                        file: file(),
                        line,
                        label: label.to_owned(),
                    });
                }
                starts.push((label.to_owned(), rows.len()));
            }
            let mut t = [0.0];
            group(
                name,
                line,
                &fields,
                &[cols.t],
                &["t"],
                (MAX_ABS_TIME_S, "s"),
                false,
                &mut t,
            )?;
            let bound = (MAX_ABS_PRESSURE_KPA, "kPa");
            group(
                name,
                line,
                &fields,
                &cols.command,
                &CMD,
                bound,
                false,
                &mut buf,
            )?;
            let command = Pressures::from_fn(layout.channels, |i| buf[i]);
            let pressure = match &cols.measured {
                Some(c) => group(name, line, &fields, c, &MEASURED, bound, true, &mut buf)?
                    .then(|| Pressures::from_fn(layout.channels, |i| buf[i])),
                None => None,
            };
            let mut y = [0.0; 3];
            let bound = (MAX_ABS_POSITION_MM, "mm");
            let tip = group(name, line, &fields, &cols.tip, &TIP, bound, true, &mut y)?
                .then(|| Vector3::from(y));
            let sample = Sample {
                t: t[0],
                command,
                pressure,
                tip,
            };
            if let Some(prev) = rows
                .last()
                .filter(|_| starts.last().is_some_and(|s| s.1 < rows.len()))
                && sample.t <= prev.sample.t
            {
                return Err(DatasetError::TimeNotIncreasing {
                    file: file(),
                    line,
                    t: sample.t,
                    previous: prev.sample.t,
                    hint: if cols.episode.is_none() {
                        " (a record whose time restarts needs an `episode` column)"
                    } else {
                        ""
                    },
                });
            }
            rows.push(Row { line, sample });
        }
        if rows.is_empty() {
            return Err(DatasetError::NoRows { file: file() });
        }
        let _ = (n, m);
        let bounds: Vec<(String, Range<usize>)> = starts
            .iter()
            .enumerate()
            .map(|(i, (label, s))| {
                let end = starts.get(i + 1).map_or(rows.len(), |n| n.1);
                (label.clone(), *s..end)
            })
            .collect();
        let mut intervals: Vec<f64> = bounds
            .iter()
            .flat_map(|(_, r)| {
                rows[r.clone()]
                    .windows(2)
                    .map(|w| w[1].sample.t - w[0].sample.t)
            })
            .collect();
        let n_intervals = intervals.len();
        let (min, max) = intervals
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        let med = median(&mut intervals);
        let period = match (dt, med) {
            (Some(dt), _) => dt,
            (None, Some(med)) => med,
            (None, None) => crate::DT,
        };
        let mut samples = Vec::with_capacity(rows.len());
        let mut episodes = Vec::with_capacity(bounds.len());
        let mut missed = 0usize;
        let mut off = 0usize;
        for (label, r) in bounds {
            let ep = &rows[r];
            let first = samples.len();
            off += ep
                .windows(2)
                .filter(|w| !on_grid(w[1].sample.t - w[0].sample.t, period))
                .count();
            let regular = ep
                .windows(2)
                .all(|w| on_grid(w[1].sample.t - w[0].sample.t, period));
            if !regular {
                check_rate(name, &label, ep, period, dt.is_some())?;
            }
            let budget = text.len() / 16 + 1;
            missed += if regular {
                fill_gaps(
                    name,
                    ep,
                    period,
                    &mut samples,
                    budget.saturating_sub(missed),
                )?
            } else {
                resample(
                    name,
                    ep,
                    period,
                    &mut samples,
                    budget.saturating_sub(missed),
                )?
            };
            episodes.push(Episode {
                label: if label.is_empty() {
                    name.to_owned()
                } else {
                    label
                },
                file: name.to_owned(),
                samples: first..samples.len(),
                lines: (ep[0].line, ep[ep.len() - 1].line),
                resampled: !regular,
            });
        }
        if missed as f64 > MAX_MISSED_FRACTION * samples.len() as f64 {
            return Err(DatasetError::TooManyMissed {
                file: file(),
                missed,
                samples: samples.len(),
                expected: period,
            });
        }
        let timing = Timing {
            dt: period,
            given: dt.is_some(),
            intervals: n_intervals,
            median: med.unwrap_or(period),
            min: if n_intervals > 0 { min } else { period },
            max: if n_intervals > 0 { max } else { period },
            off_period: off as f64 / n_intervals.max(1) as f64,
            resampled: episodes.iter().filter(|e| e.resampled).count(),
            missed,
        };
        Ok(Self {
            name: name.to_owned(),
            samples,
            dt: period,
            layout,
            episodes,
            timing,
        })
    }

    /// A dataset of one episode made in memory (a collection, a test): `samples` on the
    /// grid of `dt`, all of `layout`.
    pub fn from_samples(name: &str, samples: Vec<Sample>, dt: f64, layout: Layout) -> Self {
        let len = samples.len();
        Self {
            name: name.to_owned(),
            samples,
            dt,
            layout,
            episodes: vec![Episode {
                label: name.to_owned(),
                file: name.to_owned(),
                samples: 0..len,
                lines: (2, len + 1),
                resampled: false,
            }],
            timing: Timing {
                dt,
                given: true,
                intervals: len.saturating_sub(1),
                median: dt,
                min: dt,
                max: dt,
                off_period: 0.0,
                resampled: 0,
                missed: 0,
            },
        }
    }

    /// Several datasets (files) as one: their episodes in order. They must have the same
    /// chamber count, tip dimension and period (within [`PERIOD_TOLERANCE`]; the first
    /// one's is kept).
    pub fn concat(parts: Vec<Dataset>) -> Result<Dataset, DatasetError> {
        let mut parts = parts.into_iter();
        let Some(mut out) = parts.next() else {
            return Err(DatasetError::NoRows {
                file: "(no dataset)".into(),
            });
        };
        for d in parts {
            let mismatch = |what: String| DatasetError::Mismatch {
                file: d.name.clone(),
                what,
            };
            if d.layout.channels != out.layout.channels || d.layout.outputs != out.layout.outputs {
                return Err(mismatch(format!(
                    "{} chambers and {} tip coordinates, but {} has {} and {}",
                    d.layout.channels,
                    d.layout.outputs,
                    out.name,
                    out.layout.channels,
                    out.layout.outputs
                )));
            }
            if (d.dt - out.dt).abs() > PERIOD_TOLERANCE * out.dt {
                return Err(mismatch(format!(
                    "period {} s, but {} has {} s: one dataset has one period",
                    short(d.dt),
                    out.name,
                    short(out.dt)
                )));
            }
            let offset = out.samples.len();
            out.layout.measured_pressure &= d.layout.measured_pressure;
            let t = &mut out.timing;
            let total = t.intervals + d.timing.intervals;
            t.off_period = (t.off_period * t.intervals as f64
                + d.timing.off_period * d.timing.intervals as f64)
                / total.max(1) as f64;
            t.intervals = total;
            t.min = t.min.min(d.timing.min);
            t.max = t.max.max(d.timing.max);
            t.resampled += d.timing.resampled;
            t.missed += d.timing.missed;
            out.episodes.extend(d.episodes.into_iter().map(|e| Episode {
                samples: e.samples.start + offset..e.samples.end + offset,
                ..e
            }));
            out.samples.extend(d.samples);
            out.name = format!("{} + {}", out.name, d.name);
        }
        Ok(out)
    }

    /// The samples of each episode, in order.
    pub fn episode_samples(&self) -> impl Iterator<Item = &[Sample]> {
        self.episodes
            .iter()
            .map(|e| &self.samples[e.samples.clone()])
    }
}

/// Refuses an episode whose local rate departs from `period` ([`RATE_TOLERANCE`]).
fn check_rate(
    file: &str,
    label: &str,
    ep: &[Row],
    period: f64,
    given: bool,
) -> Result<(), DatasetError> {
    let intervals: Vec<f64> = ep
        .windows(2)
        .map(|w| w[1].sample.t - w[0].sample.t)
        .collect();
    let w = RATE_WINDOW.min(intervals.len());
    let mut buf = Vec::with_capacity(w);
    let mut start = 0;
    while start + w <= intervals.len() {
        buf.clear();
        buf.extend_from_slice(&intervals[start..start + w]);
        let local = median(&mut buf).unwrap_or(period);
        if (local - period).abs() > RATE_TOLERANCE * period {
            let line = ep[start + 1].line;
            return Err(if given {
                DatasetError::WrongPeriod {
                    file: file.to_owned(),
                    line,
                    spacing: local,
                    expected: period,
                }
            } else {
                DatasetError::RateChange {
                    file: file.to_owned(),
                    line,
                    episode: if label.is_empty() {
                        file.to_owned()
                    } else {
                        label.to_owned()
                    },
                    spacing: local,
                    period,
                }
            });
        }
        if start + w == intervals.len() {
            break;
        }
        start = (start + w.div_ceil(5)).min(intervals.len() - w);
    }
    Ok(())
}

/// An episode on the grid: its rows, each gap of k ≥ 2 periods filled with k − 1 samples
/// that hold the command and have no tip. Returns the samples added that way; more than
/// `budget` is refused before they are allocated.
fn fill_gaps(
    file: &str,
    ep: &[Row],
    dt: f64,
    out: &mut Vec<Sample>,
    budget: usize,
) -> Result<usize, DatasetError> {
    let mut missed = 0;
    for (i, row) in ep.iter().enumerate() {
        if i > 0 {
            let before = ep[i - 1].sample;
            let k = ((row.sample.t - before.t) / dt).round() as usize;
            if k >= 2 {
                missed += k - 1;
                if missed > budget {
                    return Err(DatasetError::TooManyMissed {
                        file: file.to_owned(),
                        missed,
                        samples: out.len() + k - 1,
                        expected: dt,
                    });
                }
                out.extend((1..k).map(|j| Sample {
                    t: before.t + j as f64 * dt,
                    tip: None,
                    ..before
                }));
            }
        }
        out.push(row.sample);
    }
    Ok(missed)
}

/// A jittered episode resampled onto `t_0 + j dt` (module docs). Returns the grid samples
/// without a tip for want of two close rows; more than `budget` is refused before they are
/// allocated.
fn resample(
    file: &str,
    ep: &[Row],
    dt: f64,
    out: &mut Vec<Sample>,
    budget: usize,
) -> Result<usize, DatasetError> {
    let t0 = ep[0].sample.t;
    let span = ep[ep.len() - 1].sample.t - t0;
    let count = (span / dt + 1e-9).floor() as usize + 1;
    if count > 2 * ep.len() + budget {
        return Err(DatasetError::TooManyMissed {
            file: file.to_owned(),
            missed: count.saturating_sub(ep.len()),
            samples: count,
            expected: dt,
        });
    }
    let mut missed = 0;
    let mut k = 0;
    for j in 0..count {
        let t = t0 + j as f64 * dt;
        while k + 1 < ep.len() && ep[k + 1].sample.t <= t + 1e-9 * dt {
            k += 1;
        }
        let a = ep[k].sample;
        let exact = (t - a.t).abs() <= 1e-9 * dt;
        let sample = if exact || k + 1 == ep.len() {
            Sample { t, ..a }
        } else {
            let b = ep[k + 1].sample;
            let gap = b.t - a.t;
            let w = (t - a.t) / gap;
            let close = gap <= MAX_INTERPOLATED_PERIODS * dt;
            let lerp3 = |x: Vector3<f64>, y: Vector3<f64>| x + (y - x) * w;
            Sample {
                t,
                command: a.command,
                pressure: match (a.pressure, b.pressure) {
                    (Some(x), Some(y)) if close => Some(x + (y - x) * w),
                    _ => None,
                },
                tip: match (a.tip, b.tip) {
                    (Some(x), Some(y)) if close => Some(lerp3(x, y)),
                    _ => None,
                },
            }
        };
        if sample.tip.is_none() && a.tip.is_some() {
            missed += 1;
        }
        out.push(sample);
    }
    if missed > budget {
        return Err(DatasetError::TooManyMissed {
            file: file.to_owned(),
            missed,
            samples: count,
            expected: dt,
        });
    }
    Ok(missed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_format_as_design_says() {
        let m = Measurement {
            t: 0.02,
            tip: Some(Vector3::new(1.5, -2.0, 190.25)),
            pressure: Pressures::three([1.0, 2.0, 3.0]),
        };
        let c = PressureCommand::saturate([10.0, 20.0, 30.0], 241.0).unwrap();
        let line = Sample::new(&m, c).to_csv_line(&Layout::PAPER);
        assert_eq!(
            line,
            "0.020000,10.000,20.000,30.000,1.000,2.000,3.000,1.5000,-2.0000,190.2500\n"
        );
        let dropped = Sample {
            tip: None,
            ..Sample::new(&m, c)
        };
        assert!(dropped.to_csv_line(&Layout::PAPER).ends_with(",3.000,,,\n"));
        assert_eq!(dropped.to_csv_line(&Layout::PAPER).split(',').count(), 10);
    }

    const H: &str = "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z\n";

    fn parse(body: &str) -> Result<Dataset, DatasetError> {
        Dataset::parse_csv("d.csv", &format!("{H}{body}"), 0.02)
    }

    #[test]
    fn written_rows_read_back_exactly() {
        let mut w = DatasetWriter::new(Vec::new(), Layout::PAPER).unwrap();
        for k in 0..5 {
            let m = Measurement {
                t: 0.02 * k as f64,
                tip: (k != 2).then(|| Vector3::new(1.25, -3.5, 200.0 + k as f64)),
                pressure: Pressures::three([1.0, 2.0, 3.0]),
            };
            w.push(&Sample::new(
                &m,
                PressureCommand::saturate([10.5, 0.0, 241.0], 241.0).unwrap(),
            ))
            .unwrap();
        }
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        let d = Dataset::parse_csv("w.csv", &text, 0.02).unwrap();
        assert_eq!(d.samples.len(), 5);
        assert!(d.samples[2].tip.is_none());
        assert_eq!(d.samples[4].tip, Some(Vector3::new(1.25, -3.5, 204.0)));
        assert_eq!(d.samples[1].command, Pressures::three([10.5, 0.0, 241.0]));
    }

    #[test]
    fn frames_passed_over_are_missing_samples_with_the_command_held() {
        // a 120 Hz rig record, µs timestamps, that passed over 2 frames after row 10
        let dt = 1.0 / 120.0;
        let mut body = String::new();
        for k in (0..30).filter(|k| !(11..13).contains(k)) {
            let cmd = if k < 20 { 50.0 } else { 90.0 };
            body.push_str(&format!(
                "{:.6},{cmd},0,0,{k},0,0,1,2,{}\n",
                k as f64 * dt,
                200 + k
            ));
        }
        let d = Dataset::parse_csv("r.csv", &format!("{H}{body}"), dt).unwrap();
        assert_eq!(d.samples.len(), 30);
        for (k, s) in d.samples.iter().enumerate() {
            assert!((s.t - k as f64 * dt).abs() < 2e-6, "sample {k} at {}", s.t);
            assert_eq!(s.tip.is_none(), (11..13).contains(&k), "sample {k}");
        }
        let before = d.samples[10];
        for s in &d.samples[11..13] {
            assert_eq!((s.command, s.pressure), (before.command, before.pressure));
        }
        assert_eq!(d.samples[13].tip, Some(Vector3::new(1.0, 2.0, 213.0)));
    }

    #[test]
    fn every_defect_is_named() {
        let e = |body: &str| parse(body).unwrap_err().to_string();
        assert_eq!(
            Dataset::parse_csv("d.csv", "", 0.02)
                .unwrap_err()
                .to_string(),
            "d.csv: empty file, expected the header `t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z`"
        );
        assert!(matches!(
            parse("").unwrap_err(),
            DatasetError::NoRows { .. }
        ));
        assert_eq!(
            e("0,1,2,3,0,0,0,1,2\n"),
            "d.csv line 2: 9 fields, the header has 10"
        );
        assert_eq!(
            e("0,1,abc,3,0,0,0,1,2,3\n"),
            "d.csv line 2, column P2_cmd: `abc` is not a number"
        );
        assert_eq!(
            e("0,1,2,3,0,NaN,0,1,2,3\n"),
            "d.csv line 2, column P2: NaN is not a finite number"
        );
        assert_eq!(
            e("0,1,2,3,0,0,0,1,2,inf\n"),
            "d.csv line 2, column z: inf is not a finite number"
        );
        assert!(e("0,1,2,3,0,0,0,1,,3\n").starts_with("d.csv line 2, column y: empty field"));
        assert!(e("0,,2,3,0,0,0,,,\n").starts_with("d.csv line 2, column P1_cmd: empty field"));
        assert_eq!(
            e("0.02,1,2,3,0,0,0,1,2,3\n0.02,1,2,3,0,0,0,1,2,3\n"),
            "d.csv line 3: t = 0.02 s does not increase (previous row 0.02 s) (a record whose time restarts needs an `episode` column)"
        );
        assert_eq!(
            e("0,1,2,3,0,0,0,1,2,3\n0.01,1,2,3,0,0,0,1,2,3\n"),
            "d.csv line 3: rows 0.01 s apart, expected the 0.02 s period (50 Hz)"
        );
        // 1.5 periods is no whole number of them
        assert_eq!(
            e("0,1,2,3,0,0,0,1,2,3\n0.03,1,2,3,0,0,0,1,2,3\n"),
            "d.csv line 3: rows 0.03 s apart, expected the 0.02 s period (50 Hz)"
        );
        // every row two periods apart: read at the wrong period
        let every_other: String = (0..50)
            .map(|k| format!("{},1,2,3,0,0,0,1,2,3\n", f64::from(k) * 0.04))
            .collect();
        assert_eq!(
            e(&every_other),
            "d.csv: 49 of 99 samples missing between rows a whole number of 0.02 s periods apart (more than 10 %): is the period right?"
        );
        // one absurd gap is refused before it is allocated
        assert!(
            e("0,1,2,3,0,0,0,1,2,3\n100000000,1,2,3,0,0,0,1,2,3\n")
                .starts_with("d.csv: 4999999999 of 5000000000 samples missing")
        );
        let dup = Dataset::parse_csv("d.csv", "t,t,P1_cmd\n", 0.02).unwrap_err();
        assert!(matches!(
            dup,
            DatasetError::Csv(CsvError::DuplicateColumn { .. })
        ));
        // x and y alone are a planar tip: a valid header, here without rows
        let planar =
            Dataset::parse_csv("d.csv", "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y\n", 0.02).unwrap_err();
        assert_eq!(
            planar,
            DatasetError::NoRows {
                file: "d.csv".into()
            }
        );
    }

    #[test]
    fn extra_columns_crlf_and_blank_lines_are_accepted() {
        let text = "z,y,x,P3,P2,P1,P3_cmd,P2_cmd,P1_cmd,t,note\r\n3,2,1,0,0,0,9,8,7,0,a\r\n\r\n3,2,1,0,0,0,9,8,7,0.02,b\r\n";
        let d = Dataset::parse_csv("d.csv", text, 0.02).unwrap();
        assert_eq!(d.samples.len(), 2);
        assert_eq!(d.samples[1].command, Pressures::three([7.0, 8.0, 9.0]));
        assert_eq!(d.samples[1].tip, Some(Vector3::new(1.0, 2.0, 3.0)));
    }

    #[test]
    fn absurd_values_are_refused_naming_line_and_column() {
        let e = |body: &str| parse(body).unwrap_err().to_string();
        assert_eq!(
            e("0,1,2,3,0,0,0,1,2,3\n0.02,1,2,3,0,0,0,1e308,2,3\n"),
            "d.csv line 3, column x: 1e308 mm is absurd (|x| must be at most 1e6 mm)"
        );
        assert_eq!(
            e("0,1,2,3,0,-2000000,0,1,2,3\n"),
            "d.csv line 2, column P2: -2e6 kPa is absurd (|P2| must be at most 1e6 kPa)"
        );
        assert_eq!(
            e("0,1,2,3e9,0,0,0,1,2,3\n"),
            "d.csv line 2, column P3_cmd: 3e9 kPa is absurd (|P3_cmd| must be at most 1e6 kPa)"
        );
        assert!(e("1e300,1,2,3,0,0,0,1,2,3\n").starts_with("d.csv line 2, column t: 1e300 s"));
        // the bounds themselves are accepted
        assert!(parse("0,1,2,1e6,0,0,-1e6,1e6,-1e6,3\n").is_ok());
    }

    #[test]
    fn a_byte_order_mark_is_skipped() {
        let d = Dataset::parse_csv("d.csv", &format!("\u{feff}{H}0,1,2,3,0,0,0,1,2,3\n"), 0.02);
        assert_eq!(d.unwrap().samples.len(), 1);
        // only at the very start
        let e = parse("\u{feff}0,1,2,3,0,0,0,1,2,3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("column t: `\u{feff}0` is not a number"), "{e}");
    }

    #[test]
    fn writer_puts_header_first() {
        let mut w = DatasetWriter::new(Vec::new(), Layout::PAPER).unwrap();
        let m = Measurement {
            t: 0.0,
            tip: None,
            pressure: Pressures::zeros(Channels::THREE),
        };
        w.push(&Sample::new(
            &m,
            PressureCommand::zero(crate::chambers::Channels::THREE),
        ))
        .unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        assert!(text.starts_with("t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z\n0.000000,"));
    }

    /// A Bruder-like log: a 0.083 s median interval, 11 % of the intervals more than 1 %
    /// off it, from 0.054 to 0.182 s (deterministic jitter).
    fn jittered(rows: usize, label: &str) -> String {
        let mut t = 0.0;
        let mut s = String::new();
        for k in 0..rows {
            let u = (k as f64 * 0.37).sin();
            s.push_str(&format!(
                "{t:.6},{label},{:.3},{:.3},{:.3},{:.4},{:.4}\n",
                3.5 + 3.0 * u,
                3.5 - 3.0 * u,
                1.0,
                10.0 * u,
                5.0
            ));
            // every ninth interval off by up to ±35 %, one in 200 twice as long
            t += if k % 200 == 199 {
                0.182
            } else if k % 9 == 4 {
                0.083 * (1.0 + 0.35 * (k as f64).cos())
            } else {
                0.083
            };
        }
        s
    }

    #[test]
    fn a_jittered_log_is_resampled_and_its_jitter_reported() {
        let text = format!("t,episode,P1_cmd,P2_cmd,P3_cmd,x,y\n{}", jittered(600, "a"));
        let d = Dataset::parse_csv_any_period("bruder.csv", &text).unwrap();
        assert_eq!((d.layout.channels.get(), d.layout.outputs.get()), (3, 2));
        assert!(!d.layout.measured_pressure);
        assert!((d.dt - 0.083).abs() < 1e-9, "{}", d.dt);
        let tm = d.timing;
        assert_eq!(tm.resampled, 1);
        assert!(
            tm.off_period > 0.08 && tm.off_period < 0.15,
            "{}",
            tm.off_period
        );
        assert!((tm.max - 0.182).abs() < 1e-6 && tm.min < 0.06, "{tm:?}");
        assert!(tm.summary().contains("resampled"), "{}", tm.summary());
        // on the grid, and the planar tip has z = 0
        for (j, s) in d.samples.iter().enumerate() {
            assert!((s.t - j as f64 * d.dt).abs() < 1e-9);
            assert!(s.tip.is_none_or(|p| p.z == 0.0));
        }
        // the tip between two rows is their linear interpolation: x = 10 sin(0.37 k) is
        // smooth, so the grid samples stay within the rows' envelope
        assert!(
            d.samples
                .iter()
                .filter_map(|s| s.tip)
                .all(|p| p.x.abs() <= 10.0 + 1e-9)
        );
    }

    #[test]
    fn episodes_restart_time_and_several_files_join() {
        let body = format!("{}{}", jittered(50, "1"), jittered(40, "2"));
        let text = format!("t,episode,P1_cmd,P2_cmd,P3_cmd,x,y\n{body}");
        let d = Dataset::parse_csv("e.csv", &text, 0.083).unwrap();
        assert_eq!(d.episodes.len(), 2);
        assert_eq!(d.episodes[0].label, "1");
        assert_eq!(d.episodes[1].lines.0, 52);
        let again = Dataset::parse_csv("f.csv", &text, 0.083).unwrap();
        let both = Dataset::concat(vec![d.clone(), again]).unwrap();
        assert_eq!(both.episodes.len(), 4);
        assert_eq!(both.episodes[2].samples.start, d.samples.len());
        // another period or another n does not join
        let slow = Dataset::parse_csv("g.csv", &text, 0.09);
        assert!(slow.is_err() || Dataset::concat(vec![d.clone(), slow.unwrap()]).is_err());
        let two = Dataset::parse_csv("h.csv", "t,P1_cmd,P2_cmd,x,y\n0,1,2,3,4\n", 0.083).unwrap();
        let e = Dataset::concat(vec![d, two]).unwrap_err().to_string();
        assert!(
            e.starts_with("h.csv: 2 chambers and 2 tip coordinates"),
            "{e}"
        );
        // a label that comes back is refused
        let back = format!(
            "t,episode,P1_cmd,P2_cmd,P3_cmd,x,y\n{}{}{}",
            jittered(5, "1"),
            jittered(5, "2"),
            jittered(5, "1")
        );
        let e = Dataset::parse_csv("b.csv", &back, 0.083)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "b.csv line 12: episode `1` comes back after another one (the rows of an episode must be together)"
        );
        // without an episode column time may not restart, and the error says why
        let e = Dataset::parse_csv("r.csv", "t,P1_cmd,x,y\n0,1,2,3\n0.1,1,2,3\n0,1,2,3\n", 0.1)
            .unwrap_err()
            .to_string();
        assert!(
            e.ends_with("(a record whose time restarts needs an `episode` column)"),
            "{e}"
        );
    }

    #[test]
    fn layouts_that_are_not_a_dataset_are_refused_by_name() {
        let e = |h: &str| {
            Dataset::parse_csv("d.csv", &format!("{h}\n"), 0.02)
                .unwrap_err()
                .to_string()
        };
        assert!(
            e("t,P1_cmd,P3_cmd,x,y,z")
                .starts_with("d.csv line 1: column `P2_cmd` is missing but `P3_cmd` is there")
        );
        assert!(e("t,P1_cmd,x").starts_with("d.csv line 1: the tip has only `x`"));
        assert!(
            e("t,P1_cmd,P2_cmd,P1,x,y")
                .starts_with("d.csv line 1: 1 measured pressure columns for 2 commanded ones")
        );
        assert!(
            e("t,P1_cmd,P2_cmd,P3_cmd,P4_cmd,P5_cmd,P6_cmd,P7_cmd,P8_cmd,P9_cmd,x,y")
                .contains("9 pressure channels")
        );
        assert!(e("t,x,y,z").starts_with("d.csv line 1: no command column `P1_cmd`"));
        // every one of them is one line
        assert!(!e("t,P1_cmd,x").contains('\n'));
        // n = 6 with measured pressures, m = 3
        let h6 = Layout::new(Channels::new(6).unwrap(), Outputs::SPATIAL).header();
        assert_eq!(
            h6,
            "t,P1_cmd,P2_cmd,P3_cmd,P4_cmd,P5_cmd,P6_cmd,P1,P2,P3,P4,P5,P6,x,y,z"
        );
        let d = Dataset::parse_csv(
            "six.csv",
            &format!("{h6}\n0,1,2,3,4,5,6,,,,,,,1,2,3\n"),
            0.02,
        )
        .unwrap();
        assert_eq!(
            d.samples[0].command.as_slice(),
            &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
        assert!(d.samples[0].pressure.is_none());
    }

    #[test]
    fn a_rate_that_changes_within_an_episode_is_refused() {
        // 100 rows at 50 Hz, then 100 at 100 Hz
        let mut body = String::new();
        let mut t = 0.0;
        for k in 0..200 {
            body.push_str(&format!("{t:.6},1,2,3,1,2,3\n"));
            t += if k < 100 { 0.02 } else { 0.01 };
        }
        let text = format!("t,P1_cmd,P2_cmd,P3_cmd,x,y,z\n{body}");
        let e = Dataset::parse_csv_any_period("two.csv", &text)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("the rate changes within episode `two.csv`"),
            "{e}"
        );
        assert!(!e.contains('\n'));
        // with a given period, the same record is read at the wrong one somewhere
        let e = Dataset::parse_csv("two.csv", &text, 0.02)
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected the 0.02 s period"), "{e}");
    }
}
