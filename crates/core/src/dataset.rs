//! The training record: one row per 50 Hz sample, CSV layout fixed by DESIGN.md.
//!
//! Header `t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z`. Row k holds the command applied from
//! `t_k` until `t_{k+1}` and the pressures (kPa gauge) and tip position (mm) measured at
//! `t_k`, before that command acts. A missing tip measurement is an empty field.

use std::io::Write;

use nalgebra::Vector3;

use crate::plant::{Measurement, PressureCommand};

/// The dataset header, exactly as DESIGN.md fixes it.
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
