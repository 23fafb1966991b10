//! `softctl valvebox-sim`: the reference valve box (docs/valvebox.md) on UDP, running the
//! simulator's pneumatics, with fault injection for tests.
//!
//! The first line on stdout is the bound address (`127.0.0.1:PORT`), so a test or a script
//! that binds port 0 can read it; a one-line summary goes to stderr at the end. `--chambers
//! N` makes an n-channel box around an n-chamber simulator, like `serve-plant --chambers`.

use std::io::Write;
use std::net::SocketAddr;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use softctl_emu::valvebox::{BoxConfig, Clocking, Faults, ValveBoxServer, ValveBoxSim};
use softctl_sim::Simulator;

use softctl_lab::plant_spec::{self, PlantSpec};

/// Arguments of `softctl valvebox-sim`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Address to listen on; port 0 picks a free port. The bound address is printed on
    /// stdout as the first line.
    #[arg(long, default_value = "127.0.0.1:0")]
    pub bind: SocketAddr,
    /// Simulated unit: 0 is the nominal actuator, others are fabricated with scatter.
    #[arg(long, default_value_t = 0)]
    pub unit: u64,
    /// Seed of the measurement noise and of the injected faults.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Chamber count of the simulated actuator, 1 to 8 (default 3): the box's channels.
    /// Three speak version 1 of the protocol, any other count version 2
    /// (docs/valvebox.md).
    #[arg(long, value_name = "N")]
    pub chambers: Option<usize>,
    /// Simulator parameters as JSON; overrides `--unit`.
    #[arg(long, value_name = "FILE.json")]
    pub sim_params: Option<std::path::PathBuf>,
    /// Advance the simulation by the commands' timestamps instead of the wall clock.
    #[arg(long)]
    pub stepped: bool,
    /// The box's pressure limit, kPa (set-points are clamped to it).
    #[arg(long, default_value_t = softctl_core::P_MAX_KPA)]
    pub p_max: f64,
    /// Exit after this many seconds (default: run until Ctrl-C).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Fault: go deaf after N datagrams (neither apply nor answer later ones).
    #[arg(long, value_name = "N")]
    pub stop_answering_after: Option<u64>,
    /// Fault: fraction of replies not sent.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub drop: f64,
    /// Fault: fraction of replies with one byte changed.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub corrupt: f64,
    /// Fault: fraction of replies sent twice.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub duplicate: f64,
    /// Fault: fraction of replies held back and sent after the next one.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub reorder: f64,
}

/// The fault stream's seed for `--seed` (distinct from the noise stream's).
fn fault_seed(seed: u64) -> u64 {
    seed ^ 0x6661_756c_7473 // "faults"
}

/// `softctl valvebox-sim`.
pub fn run(args: Args) -> Result<()> {
    for (flag, v) in [
        ("drop", args.drop),
        ("corrupt", args.corrupt),
        ("duplicate", args.duplicate),
        ("reorder", args.reorder),
    ] {
        if !(0.0..=1.0).contains(&v) {
            bail!("--{flag} must be a fraction in [0, 1], got {v}");
        }
    }
    if !(args.p_max.is_finite() && args.p_max > 0.0 && args.p_max <= softctl_core::P_MAX_KPA) {
        bail!("--p-max must be in (0, 241] kPa, got {}", args.p_max);
    }
    let duration = match args.duration {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--duration must be a positive number of seconds, got {s}"),
    };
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
    let sim = Simulator::new(params, args.seed)?;
    let config = BoxConfig {
        p_max: args.p_max,
        clocking: if args.stepped {
            Clocking::Stepped
        } else {
            Clocking::RealTime
        },
        ..BoxConfig::default()
    };
    let valvebox = ValveBoxSim::new(sim, config)?;
    let faults = Faults {
        stop_answering_after: args.stop_answering_after,
        drop: args.drop,
        corrupt: args.corrupt,
        duplicate: args.duplicate,
        reorder: args.reorder,
        seed: fault_seed(args.seed),
    };
    let mut server = ValveBoxServer::bind(args.bind, valvebox, faults)
        .with_context(|| format!("cannot listen on {}", args.bind))?;
    let addr = server
        .local_addr()
        .context("cannot read the bound address")?;
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{addr}").context("cannot write the address to stdout")?;
    stdout
        .flush()
        .context("cannot write the address to stdout")?;
    drop(stdout);

    // SIGINT, SIGTERM and SIGHUP stop the emulator cleanly (vented) instead of killing it
    let _watch = softctl_lab::stop::Watch::new();
    let stop = softctl_lab::stop::flag();
    let s = server
        .run(stop, duration)
        .with_context(|| format!("valve-box emulator on {addr}"))?;
    note!(
        "valvebox-sim: {} datagrams, {} invalid, {} answered, {} sent, {} watchdog trips; \
         injected: {} ignored, {} dropped, {} corrupted, {} duplicated, {} reordered; \
         box time {:.3} s; {} channels; vented",
        s.received,
        s.invalid,
        s.answered,
        s.sent,
        s.watchdog_trips,
        s.injected.ignored,
        s.injected.dropped,
        s.injected.corrupted,
        s.injected.duplicated,
        s.injected.reordered,
        s.box_time_us as f64 * 1e-6,
        server.valvebox().channels()
    );
    Ok(())
}
