//! `softctl serve-plant`: the built-in simulator over the exec-plant protocol
//! (docs/protocol.md) on stdin/stdout, so Python or MATLAB can drive it.

use std::io::{BufRead, Write};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};
use softctl_sim::Simulator;

use softctl_lab::plant_spec::{self, PlantSpec};

/// Arguments of `softctl serve-plant`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Simulated unit: 0 is the nominal actuator, others are fabricated with scatter.
    #[arg(long, default_value_t = 0)]
    pub unit: u64,
    /// Seed of the measurement noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Chamber count of the simulated actuator, 1 to 8 (default 3): its hello says
    /// `channels` and every pressure array has that many entries.
    #[arg(long, value_name = "N")]
    pub chambers: Option<usize>,
    /// Simulator parameters as JSON; overrides `--unit`.
    #[arg(long, value_name = "FILE.json")]
    pub sim_params: Option<std::path::PathBuf>,
    /// Answer no faster than real time (one step per 20 ms), like a rig would.
    #[arg(long)]
    pub realtime: bool,
}

/// Paces a plant to real time: each step returns no earlier than `dt` after the last.
struct Paced<P> {
    inner: P,
    next: Option<Instant>,
}

impl<P: Plant> Plant for Paced<P> {
    fn info(&self) -> &PlantInfo {
        self.inner.info()
    }
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        let m = self.inner.step(command)?;
        let period = Duration::from_secs_f64(self.inner.dt());
        let due = self.next.unwrap_or_else(Instant::now) + period;
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        self.next = Some(due.max(now));
        Ok(m)
    }
}

/// `softctl serve-plant`.
pub fn run(args: Args) -> Result<()> {
    let plant_args = PlantSpec {
        plant: "sim".into(),
        unit: args.unit,
        chambers: args.chambers,
        sim_params: args.sim_params.clone(),
        zoo_params: None,
        hello_timeout: 1.0,
        step_timeout: 1.0,
        rate_limit: None,
        outputs: None,
    };
    let params = plant_spec::sim_params(&plant_args)?;
    let sim = Simulator::new(params, args.seed)?
        .with_description(format!("sim unit {}, seed {}", args.unit, args.seed));
    let stdin = std::io::stdin().lock();
    let stdout = std::io::stdout().lock();
    if args.realtime {
        serve(
            Paced {
                inner: sim,
                next: None,
            },
            stdin,
            stdout,
        )
    } else {
        serve(sim, stdin, stdout)
    }
}

fn serve<P: Plant, R: BufRead, W: Write>(mut plant: P, input: R, output: W) -> Result<()> {
    softctl_emu::plant_server::serve(&mut plant, input, output).context("serve-plant")?;
    Ok(())
}
