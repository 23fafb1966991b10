//! `softctl bench`: speed of the pieces that must be fast, measured on this machine.
//! (criterion benches in each crate measure the same with statistics.)

use std::time::Instant;

use anyhow::Result;
use serde::Serialize;
use softctl_core::{Plant, PressureCommand};
use softctl_sim::{SimParams, Simulator};

/// Arguments of `softctl bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Simulated seconds per simulator run.
    #[arg(long, default_value_t = 100.0)]
    pub sim_seconds: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    /// Simulated seconds per wall-clock second, full 1 kHz physics, one core (median of 5).
    sim_realtime_factor: f64,
    /// Wall time per 50 Hz plant step, ns (median of 5 runs).
    sim_step_ns: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Simulated seconds per wall second of the default unit under a staircase.
pub fn sim_realtime_factor(seconds: f64) -> Result<f64> {
    let mut sim = Simulator::new(SimParams::default(), 0)?;
    let steps = (seconds / sim.dt()).round() as usize;
    let levels = [
        [0.0, 0.0, 0.0],
        [200.0, 30.0, 120.0],
        [50.0, 241.0, 10.0],
        [141.0, 141.0, 141.0],
    ];
    let start = Instant::now();
    for k in 0..steps {
        let cmd = PressureCommand::saturate(levels[(k / 150) % levels.len()], 241.0)?;
        std::hint::black_box(sim.step(cmd)?);
    }
    Ok(seconds / start.elapsed().as_secs_f64())
}

/// `softctl bench`.
pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        args.sim_seconds.is_finite() && args.sim_seconds > 0.0,
        "--sim-seconds must be positive"
    );
    let runs: Vec<f64> = (0..5)
        .map(|_| sim_realtime_factor(args.sim_seconds))
        .collect::<Result<_>>()?;
    let factor = median(runs);
    let report = Report {
        sim_realtime_factor: factor,
        sim_step_ns: 0.02 / factor * 1e9,
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "simulator, full 1 kHz physics: {:.0}x real time ({:.1} µs per 20 ms plant step)",
            factor,
            report.sim_step_ns / 1e3
        );
        println!("  (500 s staircase in {:.2} s)", 500.0 / factor);
    }
    Ok(())
}
