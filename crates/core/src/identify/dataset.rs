//! The training record: one row per sample (50 Hz unless the record says otherwise), CSV
//! layout fixed by docs/conventions.md.
//!
//! Header `t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z`. Row k holds the command applied from
//! `t_k` until `t_{k+1}` and the pressures (kPa gauge) and tip position (mm) measured at
//! `t_k`, before that command acts. A missing tip measurement is an empty field.

use std::io::Write;

use nalgebra::Vector3;

use crate::identify::csv::{self, CsvError};
use crate::runtime::plant::{Measurement, PressureCommand};

/// The ten columns of a dataset, in order.
pub const COLUMNS: [&str; 10] = [
    "t", "P1_cmd", "P2_cmd", "P3_cmd", "P1", "P2", "P3", "x", "y", "z",
];

/// Largest deviation of a row spacing from the sample period, as a fraction of it.
pub const PERIOD_TOLERANCE: f64 = 0.01;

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

/// The bound and unit of column `j` of [`COLUMNS`].
fn bound(j: usize) -> (f64, &'static str) {
    match j {
        0 => (MAX_ABS_TIME_S, "s"),
        1..=6 => (MAX_ABS_PRESSURE_KPA, "kPa"),
        _ => (MAX_ABS_POSITION_MM, "mm"),
    }
}

/// The dataset header, exactly as docs/conventions.md fixes it.
pub const HEADER: &str = "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z";

/// One row of the dataset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time of the measurement, s.
    pub t: f64,
    /// Command applied from `t` for one period, kPa gauge.
    pub command: Vector3<f64>,
    /// Measured chamber pressures at `t`, kPa gauge.
    pub pressure: Vector3<f64>,
    /// Measured tip position at `t`, mm, actuator frame; `None` on a dropout.
    pub tip: Option<Vector3<f64>>,
}

impl Sample {
    /// The row made of a measurement and the command that follows it.
    pub fn new(measurement: &Measurement, command: PressureCommand) -> Self {
        Self {
            t: measurement.t,
            command: command.as_vector(),
            pressure: measurement.pressure,
            tip: measurement.tip,
        }
    }

    /// Formats the row as one CSV line with its newline. Time to 1 µs, pressures to 1 Pa,
    /// positions to 0.1 µm: below every noise floor, so nothing measurable is rounded away.
    pub fn to_csv_line(&self) -> String {
        let c = &self.command;
        let p = &self.pressure;
        let mut s = format!(
            "{:.6},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},",
            self.t, c[0], c[1], c[2], p[0], p[1], p[2]
        );
        match self.tip {
            Some(y) => s.push_str(&format!("{:.4},{:.4},{:.4}\n", y[0], y[1], y[2])),
            None => s.push_str(",,\n"),
        }
        s
    }
}

/// Writes a dataset row by row. Each row goes out as one complete line, so a reader — or a
/// collection that is interrupted — never sees half a row if the writer is line-buffered
/// (wrap files in [`std::io::LineWriter`]).
#[derive(Debug)]
pub struct DatasetWriter<W: Write> {
    out: W,
    rows: usize,
}

impl<W: Write> DatasetWriter<W> {
    /// Writes the header and returns the writer.
    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "{HEADER}")?;
        Ok(Self { out, rows: 0 })
    }

    /// Appends one row.
    pub fn push(&mut self, sample: &Sample) -> std::io::Result<()> {
        self.out.write_all(sample.to_csv_line().as_bytes())?;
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

/// A dataset as read from CSV: the rows and where they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Name used in messages (usually the file path).
    pub name: String,
    /// The rows, in time order.
    pub samples: Vec<Sample>,
    /// Sample period, s.
    pub dt: f64,
}

/// What is wrong with a dataset file. Every variant names the file, and the line and column
/// where there is one (line 1 is the header).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DatasetError {
    /// The file's shape or a number is wrong (header, field count, non-numeric,
    /// non-finite or absurd value).
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// An empty field where a value is required (only a whole tip, x, y and z together, may
    /// be missing).
    #[error(
        "{file} line {line}, column {column}: empty field (only x, y and z may be empty, all three together, for a missing tip measurement)"
    )]
    MissingValue {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// Column name.
        column: &'static str,
    },
    /// Time does not increase.
    #[error("{file} line {line}: t = {t} s does not increase (previous row {previous} s)")]
    TimeNotIncreasing {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// This row's time, s.
        t: f64,
        /// The previous row's time, s.
        previous: f64,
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
    /// Rows not spaced by the sample period.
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
        /// Spacing found, s.
        spacing: f64,
        /// Expected period, s.
        expected: f64,
    },
    /// A header and no data.
    #[error("{file}: no data rows after the header")]
    NoRows {
        /// File name.
        file: String,
    },
}

impl Dataset {
    /// [`Dataset::parse_csv`] at the period the record itself shows: the spacing of its
    /// first two rows (a record without a sidecar naming its period; every later spacing is
    /// held to it as usual). A record of one row keeps the default 0.02 s.
    pub fn parse_csv_any_period(name: &str, text: &str) -> Result<Self, DatasetError> {
        let mut lines = csv::lines(text);
        let header = csv::header(name, lines.next(), &COLUMNS, HEADER)?;
        let mut fields: Vec<&str> = Vec::with_capacity(header.fields);
        let mut t = Vec::with_capacity(2);
        for (line, l) in lines.take(2) {
            csv::split(name, line, l, &header, &mut fields)?;
            if let Some(v) = csv::number(name, line, COLUMNS[0], fields[header.index[0]])? {
                t.push(v);
            }
        }
        let dt = match t.as_slice() {
            [a, b] if b > a => b - a,
            _ => crate::DT,
        };
        Self::parse_csv(name, text, dt)
    }

    /// Parses a dataset CSV (docs/conventions.md layout) whose rows must be `dt` apart.
    ///
    /// The header must hold the ten columns of [`HEADER`] (in any order; further columns
    /// are allowed and ignored); every row has as many fields as the header; every value
    /// is a finite number of plausible magnitude ([`MAX_ABS_POSITION_MM`],
    /// [`MAX_ABS_PRESSURE_KPA`], [`MAX_ABS_TIME_S`]); only the tip (x, y, z together) may be
    /// empty; time increases by
    /// `dt` (within [`PERIOD_TOLERANCE`]). `name` is used in the error messages. Blank
    /// lines and a leading UTF-8 byte-order mark are skipped.
    ///
    /// **Missed samples.** Rows a whole number k ≥ 2 of periods apart are a gap in the
    /// measurements, not in time: a rig on the mocap clock passes over a frame that came
    /// while the controller was late (docs/rig.md), and the command of the row before the
    /// gap was held until the next row. The gap becomes k − 1 samples, each with that
    /// command (it was applied), no tip (nothing was measured) and the pressures of the row
    /// before (which identification does not use); so a sample stays one period, a hold
    /// keeps its real duration, and no snapshot pair spans the gap. At most
    /// [`MAX_MISSED_FRACTION`] of the samples may be missed that way.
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
    /// let text = "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z\n0,1,2,3,0,0,0,,,\n0.02,1,2,3,1,1,1,0.5,0,200\n";
    /// let d = Dataset::parse_csv("mem.csv", text, 0.02).unwrap();
    /// assert_eq!(d.samples.len(), 2);
    /// assert!(d.samples[0].tip.is_none());
    /// let err = Dataset::parse_csv("mem.csv", "t,P1_cmd\n", 0.02).unwrap_err();
    /// assert_eq!(err.to_string(), "mem.csv line 1: missing column `P2_cmd` (the header must be `t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z`)");
    /// ```
    pub fn parse_csv(name: &str, text: &str, dt: f64) -> Result<Self, DatasetError> {
        let file = || name.to_owned();
        let mut lines = csv::lines(text);
        let header = csv::header(name, lines.next(), &COLUMNS, HEADER)?;
        let mut samples = Vec::with_capacity(text.len() / 64);
        let mut fields: Vec<&str> = Vec::with_capacity(header.fields);
        let mut values = [0.0f64; 10];
        let mut missed = 0usize;
        for (line, l) in lines {
            csv::split(name, line, l, &header, &mut fields)?;
            let mut empty = [false; 10];
            for j in 0..10 {
                match csv::number(name, line, COLUMNS[j], fields[header.index[j]])? {
                    Some(v) => {
                        let (limit, unit) = bound(j);
                        values[j] = csv::plausible(name, line, COLUMNS[j], v, limit, unit)?;
                    }
                    None => empty[j] = true,
                }
            }
            let tip_missing = empty[7] && empty[8] && empty[9];
            if let Some(j) = (0..10).find(|&j| empty[j] && !(j >= 7 && tip_missing)) {
                return Err(DatasetError::MissingValue {
                    file: file(),
                    line,
                    column: COLUMNS[j],
                });
            }
            let t = values[0];
            if let Some(prev) = samples.last().map(|s: &Sample| s.t) {
                if t <= prev {
                    return Err(DatasetError::TimeNotIncreasing {
                        file: file(),
                        line,
                        t,
                        previous: prev,
                    });
                }
                let periods = ((t - prev) / dt).round();
                if periods < 1.0 || ((t - prev) - periods * dt).abs() > PERIOD_TOLERANCE * dt {
                    return Err(DatasetError::WrongPeriod {
                        file: file(),
                        line,
                        spacing: t - prev,
                        expected: dt,
                    });
                }
                // whole periods without a row: the command before them was held
                if periods >= 2.0 {
                    let before = *samples.last().unwrap_or_else(|| unreachable!());
                    let k = periods as usize;
                    missed += k - 1;
                    // a row is at least 18 bytes, so a record that can pass the check
                    // below misses at most len/162 samples: refuse ten times as many
                    // before allocating them
                    if missed > text.len() / 16 + 1 {
                        return Err(DatasetError::TooManyMissed {
                            file: file(),
                            missed,
                            samples: samples.len() + k - 1,
                            expected: dt,
                        });
                    }
                    samples.extend((1..k).map(|j| Sample {
                        t: before.t + j as f64 * dt,
                        tip: None,
                        ..before
                    }));
                }
            }
            samples.push(Sample {
                t,
                command: Vector3::new(values[1], values[2], values[3]),
                pressure: Vector3::new(values[4], values[5], values[6]),
                tip: (!tip_missing).then(|| Vector3::new(values[7], values[8], values[9])),
            });
        }
        if samples.is_empty() {
            return Err(DatasetError::NoRows { file: file() });
        }
        if missed as f64 > MAX_MISSED_FRACTION * samples.len() as f64 {
            return Err(DatasetError::TooManyMissed {
                file: file(),
                missed,
                samples: samples.len(),
                expected: dt,
            });
        }
        Ok(Self {
            name: name.to_owned(),
            samples,
            dt,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_format_as_design_says() {
        let m = Measurement {
            t: 0.02,
            tip: Some(Vector3::new(1.5, -2.0, 190.25)),
            pressure: Vector3::new(1.0, 2.0, 3.0),
        };
        let c = PressureCommand::saturate([10.0, 20.0, 30.0], 241.0).unwrap();
        let line = Sample::new(&m, c).to_csv_line();
        assert_eq!(
            line,
            "0.020000,10.000,20.000,30.000,1.000,2.000,3.000,1.5000,-2.0000,190.2500\n"
        );
        let dropped = Sample {
            tip: None,
            ..Sample::new(&m, c)
        };
        assert!(dropped.to_csv_line().ends_with(",3.000,,,\n"));
        assert_eq!(dropped.to_csv_line().split(',').count(), 10);
    }

    const H: &str = "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z\n";

    fn parse(body: &str) -> Result<Dataset, DatasetError> {
        Dataset::parse_csv("d.csv", &format!("{H}{body}"), 0.02)
    }

    #[test]
    fn written_rows_read_back_exactly() {
        let mut w = DatasetWriter::new(Vec::new()).unwrap();
        for k in 0..5 {
            let m = Measurement {
                t: 0.02 * k as f64,
                tip: (k != 2).then(|| Vector3::new(1.25, -3.5, 200.0 + k as f64)),
                pressure: Vector3::new(1.0, 2.0, 3.0),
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
        assert_eq!(d.samples[1].command, Vector3::new(10.5, 0.0, 241.0));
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
            "d.csv line 3: t = 0.02 s does not increase (previous row 0.02 s)"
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
        let missing =
            Dataset::parse_csv("d.csv", "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y\n", 0.02).unwrap_err();
        assert_eq!(
            missing,
            DatasetError::Csv(CsvError::MissingColumn {
                file: "d.csv".into(),
                name: "z",
                header: HEADER,
            })
        );
    }

    #[test]
    fn extra_columns_crlf_and_blank_lines_are_accepted() {
        let text = "z,y,x,P3,P2,P1,P3_cmd,P2_cmd,P1_cmd,t,note\r\n3,2,1,0,0,0,9,8,7,0,a\r\n\r\n3,2,1,0,0,0,9,8,7,0.02,b\r\n";
        let d = Dataset::parse_csv("d.csv", text, 0.02).unwrap();
        assert_eq!(d.samples.len(), 2);
        assert_eq!(d.samples[1].command, Vector3::new(7.0, 8.0, 9.0));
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
        let mut w = DatasetWriter::new(Vec::new()).unwrap();
        let m = Measurement {
            t: 0.0,
            tip: None,
            pressure: Vector3::zeros(),
        };
        w.push(&Sample::new(&m, PressureCommand::ZERO)).unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        assert!(text.starts_with("t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z\n0.000000,"));
    }
}
