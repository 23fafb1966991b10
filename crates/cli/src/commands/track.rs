//! `softctl track`: [`softctl_lab::track::track`], rendered as one line (or the summary as
//! one JSON object with `--json`).

use anyhow::Result;
use softctl_lab::track::{self, Summary, TrackSpec};

use crate::progress::Bars;

/// Runs `softctl track`.
pub fn run(args: TrackSpec) -> Result<()> {
    let (s, _) = track::track(&args, &Bars::default())?;
    if args.json {
        outln!("{}", serde_json::to_string(&s)?)?;
    } else {
        outln!("{}", line(&s))?;
        note!("log, summary and figures in {}", args.out.display());
    }
    Ok(())
}

/// The run in one line: trajectory, controller, errors, step times.
fn line(s: &Summary) -> String {
    format!(
        "{} at {} ({}): RMSE {:.2} mm (x {:.2}, y {:.2}, z {:.2}), max {:.1} mm, saturated {:.1} s; step median {:.3} ms, longest {:.2} ms",
        s.trajectory,
        s.speed_mm_s
            .map_or("0.1 Hz".into(), |v| format!("{v} mm/s")),
        match s.horizon {
            Some(n) => format!("MPC, horizon {n}"),
            None => format!(
                "{}, {} map, K_P {}, K_I {}",
                s.mode, s.feedback_map, s.kp, s.ki
            ),
        },
        s.rmse_mm,
        s.rmse_axis_mm["x"].as_f64().unwrap_or(f64::NAN),
        s.rmse_axis_mm["y"].as_f64().unwrap_or(f64::NAN),
        s.rmse_axis_mm["z"].as_f64().unwrap_or(f64::NAN),
        s.max_error_mm,
        s.saturation_s,
        s.step_ns_median / 1e6,
        s.step_ns_max / 1e6
    )
}
