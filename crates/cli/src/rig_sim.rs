//! `softctl rig-sim`: a whole rig on loopback — the simulator behind the reference valve box
//! (docs/valvebox.md) and a NatNet stream of its own markers (docs/natnet.md), in real
//! time, with faults for tests and demos (docs/rig.md).
//!
//! The first two lines on stdout are the bound addresses, `natnet IP:PORT` and
//! `valvebox IP:PORT`; `--write-config FILE` writes the matching rig file before they are
//! printed. A one-line summary goes to stderr at the end. `--rate` sets Motive's frame
//! rate (50 Hz by default; 120 Hz is Motive's own default), and with it the rig file's `dt`;
//! `--chambers N` the actuator's chamber count (3 by default), and with it the box's
//! channels and the rig file's `channels`.

use std::fs::File;
use std::io::{LineWriter, Write};
use std::net::Ipv4Addr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use softctl_core::Channels;
use softctl_emu::natnet_server::MulticastConfig;
use softctl_emu::rig::{Received, RigSim, RigSimConfig, SetpointLog};
use softctl_emu::valvebox::{BoxConfig, Faults};
use softctl_hw::natnet::Version;
use softctl_hw::valvebox::CommandMode;
use softctl_sim::Simulator;

use softctl_lab::plant_spec::{self, PlantSpec};

/// Arguments of `softctl rig-sim`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Address both ends listen on.
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: Ipv4Addr,
    /// NatNet command port (Motive's is 1510); 0 picks a free one.
    #[arg(long, default_value_t = 0)]
    pub natnet_port: u16,
    /// Valve-box port; 0 picks a free one.
    #[arg(long, default_value_t = 0)]
    pub valvebox_port: u16,
    /// NatNet bitstream version streamed: 3.0, 3.1, 4.0 or 4.1.
    #[arg(long, default_value = "4.1")]
    pub natnet_version: String,
    /// Multicast the frames to 239.255.42.99 on this data port (via the --bind interface)
    /// instead of unicast.
    #[arg(long, value_name = "PORT")]
    pub multicast_port: Option<u16>,
    /// Motive's camera frame rate, Hz, in [1, 500]: the NatNet stream's rate (the simulator's
    /// cameras expose every 1/RATE s) and the written rig file's `dt = 1/RATE`. Motive's
    /// default is 120.
    #[arg(long, value_name = "HZ", default_value_t = 50.0)]
    pub rate: f64,
    /// Simulated unit: 0 is the nominal actuator, others are fabricated with scatter.
    #[arg(long, default_value_t = 0)]
    pub unit: u64,
    /// Seed of the measurement noise and of the injected faults.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Chamber count of the simulated actuator, 1 to 8 (default 3): the valve box's channels
    /// (version 2 of its protocol for any count but three, docs/valvebox.md) and the written
    /// rig file's `channels`.
    #[arg(long, value_name = "N")]
    pub chambers: Option<usize>,
    /// Simulator parameters as JSON; overrides `--unit`.
    #[arg(long, value_name = "FILE.json")]
    pub sim_params: Option<PathBuf>,
    /// The valve box's pressure limit, kPa (set-points are clamped to it); also the
    /// `limits.p_max` of the written rig file.
    #[arg(long, default_value_t = softctl_core::P_MAX_KPA)]
    pub p_max: f64,
    /// Exit after this many seconds (default: run until Ctrl-C).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Write a rig file for this emulator (its addresses, its markers) here.
    #[arg(long, value_name = "FILE.toml")]
    pub write_config: Option<PathBuf>,
    /// Log every datagram the valve box receives, one CSV line each, flushed per line:
    /// `box_time,seq,mode,P1,…,Pn,answered,applied,error` (n the box's channels; the
    /// set-points of a command for another count are left empty).
    #[arg(long, value_name = "FILE.csv")]
    pub log_setpoints: Option<PathBuf>,
    /// Fault: stream no mocap frame exposed this many seconds after the valve box's first
    /// datagram (a stream that freezes once the client is up).
    #[arg(long, value_name = "SECONDS")]
    pub freeze_mocap_after: Option<f64>,
    /// Fault: exit abruptly after this many seconds, without venting (a crash).
    #[arg(long, value_name = "SECONDS")]
    pub die_after: Option<f64>,
    /// Fault: the valve box goes deaf after N datagrams.
    #[arg(long, value_name = "N")]
    pub stop_answering_after: Option<u64>,
    /// Fault: fraction of valve-box replies not sent.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub drop: f64,
    /// Fault: fraction of valve-box replies with one byte changed.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub corrupt: f64,
    /// Fault: fraction of valve-box replies sent twice.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub duplicate: f64,
    /// Fault: fraction of valve-box replies held back and sent after the next one.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub reorder: f64,
    /// Fault: fraction of mocap frames not sent.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub mocap_drop: f64,
    /// Fault: fraction of mocap frames sent twice.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub mocap_duplicate: f64,
    /// Fault: fraction of mocap frames held back and sent after the next one.
    #[arg(long, default_value_t = 0.0, value_name = "FRACTION")]
    pub mocap_reorder: f64,
}

fn seconds(flag: &str, v: Option<f64>) -> Result<Option<Duration>> {
    match v {
        None => Ok(None),
        Some(s) if s.is_finite() && s >= 0.0 => Ok(Some(Duration::from_secs_f64(s))),
        Some(s) => bail!("--{flag} must be zero or a positive number of seconds, got {s}"),
    }
}

fn version(s: &str) -> Result<Version> {
    Ok(match s {
        "3.0" => Version::V3_0,
        "3.1" => Version::V3_1,
        "4.0" => Version::V4_0,
        "4.1" => Version::V4_1,
        other => bail!("--natnet-version must be 3.0, 3.1, 4.0 or 4.1, got {other}"),
    })
}

/// One line of the set-point log of a box with `n` channels: 6 + n fields.
fn log_line(r: &Received, n: Channels) -> String {
    let t = r.box_time_us as f64 * 1e-6;
    let empty = ",".repeat(n.get());
    match &r.command {
        Ok(c) => {
            let mode = match c.mode {
                CommandMode::Disarm => "DISARM",
                CommandMode::Arm => "ARM",
                CommandMode::Vent => "VENT",
                CommandMode::Reset => "RESET",
                CommandMode::Query => "QUERY",
            };
            let p: String = if c.channels() == n {
                c.setpoints.iter().map(|p| format!("{p},")).collect()
            } else {
                // a command for another count (a hello QUERY): not the box's set-points
                empty
            };
            format!(
                "{t:.3},{},{mode},{p}{},{},\n",
                c.seq,
                u8::from(r.answered),
                u8::from(r.applied)
            )
        }
        // the reason may hold commas: keep the line at 6 + n fields
        Err(e) => format!(",,,{empty}0,0,{}\n", e.to_string().replace(',', ";")),
    }
}

/// Header of the set-point log of a box with `n` channels.
pub fn log_header(n: Channels) -> String {
    let p: String = (1..=n.get()).map(|i| format!("P{i},")).collect();
    format!("box_time,seq,mode,{p}answered,applied,error")
}

/// `softctl rig-sim`.
pub fn run(args: Args) -> Result<()> {
    let duration = seconds("duration", args.duration)?;
    let die_after = seconds("die-after", args.die_after)?;
    if let Some(t) = args
        .freeze_mocap_after
        .filter(|t| !(t.is_finite() && *t >= 0.0))
    {
        bail!("--freeze-mocap-after must be zero or a positive number of seconds, got {t}");
    }
    for (flag, v) in [
        ("drop", args.drop),
        ("corrupt", args.corrupt),
        ("duplicate", args.duplicate),
        ("reorder", args.reorder),
        ("mocap-drop", args.mocap_drop),
        ("mocap-duplicate", args.mocap_duplicate),
        ("mocap-reorder", args.mocap_reorder),
    ] {
        if !(0.0..=1.0).contains(&v) {
            bail!("--{flag} must be a fraction in [0, 1], got {v}");
        }
    }
    if !(args.p_max.is_finite() && args.p_max > 0.0 && args.p_max <= softctl_core::P_MAX_KPA) {
        bail!("--p-max must be in (0, 241] kPa, got {}", args.p_max);
    }
    let params = plant_spec::sim_params(&PlantSpec {
        unit: args.unit,
        chambers: args.chambers,
        sim_params: args.sim_params.clone(),
        ..PlantSpec::default()
    })?;
    let channels = params.channels();
    if !(args.rate.is_finite() && (1.0..=500.0).contains(&args.rate)) {
        bail!("--rate must be in [1, 500] Hz, got {}", args.rate);
    }
    let sim = Simulator::with_camera_period(params, args.seed, 1.0 / args.rate)?;
    let config = RigSimConfig {
        bind: args.bind,
        natnet_port: args.natnet_port,
        valvebox_port: args.valvebox_port,
        natnet_version: version(&args.natnet_version)?,
        multicast: args.multicast_port.map(|port| MulticastConfig {
            port,
            interface: args.bind,
            ..MulticastConfig::default()
        }),
        valvebox: BoxConfig {
            p_max: args.p_max,
            ..BoxConfig::default()
        },
        box_faults: Faults {
            stop_answering_after: args.stop_answering_after,
            drop: args.drop,
            corrupt: args.corrupt,
            duplicate: args.duplicate,
            reorder: args.reorder,
            seed: args.seed ^ 0x6661_756c_7473, // "faults"
        },
        mocap_faults: Faults {
            drop: args.mocap_drop,
            duplicate: args.mocap_duplicate,
            reorder: args.mocap_reorder,
            seed: args.seed ^ 0x006d_6f63_6170, // "mocap"
            ..Faults::default()
        },
        freeze_after: args.freeze_mocap_after,
        ..RigSimConfig::default()
    };
    let log_error: Arc<Mutex<Option<String>>> = Arc::default();
    let log: Option<SetpointLog> = match &args.log_setpoints {
        None => None,
        Some(path) => {
            let mut w = LineWriter::new(
                File::create(path).with_context(|| format!("cannot write {}", path.display()))?,
            );
            writeln!(w, "{}", log_header(channels))
                .with_context(|| format!("cannot write {}", path.display()))?;
            let failed = Arc::clone(&log_error);
            let shown = path.display().to_string();
            Some(Box::new(move |r: &Received| {
                if let Err(e) = w.write_all(log_line(r, channels).as_bytes()) {
                    let mut f = failed.lock().unwrap_or_else(PoisonError::into_inner);
                    f.get_or_insert_with(|| format!("cannot write {shown}: {e}"));
                }
            }))
        }
    };
    let rig = RigSim::start(sim, config, log).context("cannot start the rig emulator")?;
    if let Some(path) = &args.write_config {
        let text = rig.rig_config(args.p_max).to_toml();
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "natnet {}", rig.natnet_addr())
        .and_then(|()| writeln!(stdout, "valvebox {}", rig.valvebox_addr()))
        .and_then(|()| stdout.flush())
        .context("cannot write the addresses to stdout")?;
    drop(stdout);

    // SIGINT, SIGTERM and SIGHUP stop the emulator cleanly (vented) instead of killing it
    let _watch = softctl_lab::stop::Watch::new();
    let stop = softctl_lab::stop::flag();
    let start = Instant::now();
    while !stop.load(Ordering::SeqCst) && duration.is_none_or(|d| start.elapsed() < d) {
        if die_after.is_some_and(|d| start.elapsed() >= d) {
            note!(
                "rig-sim: dying on purpose after {:.2} s (--die-after), the box not vented",
                start.elapsed().as_secs_f64()
            );
            // a crash: no vent, no summary, sockets closed by the OS
            std::process::exit(3);
        }
        if let Some(e) = log_error
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take()
        {
            drop(rig);
            bail!(e);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let s = rig.stop();
    note!(
        "rig-sim: {} frames streamed ({} withheld as frozen; mocap faults: {} dropped, {} \
         duplicated, {} reordered); valve box: {} datagrams, {} invalid, {} answered, {} \
         watchdog trips (faults: {} ignored, {} dropped, {} corrupted, {} duplicated, {} \
         reordered); {:.3} s; vented",
        s.frames,
        s.frozen,
        s.mocap_injected.dropped,
        s.mocap_injected.duplicated,
        s.mocap_injected.reordered,
        s.valvebox.received,
        s.valvebox.invalid,
        s.valvebox.answered,
        s.valvebox.watchdog_trips,
        s.valvebox.injected.ignored,
        s.valvebox.injected.dropped,
        s.valvebox.injected.corrupted,
        s.valvebox.injected.duplicated,
        s.valvebox.injected.reordered,
        s.valvebox.box_time_us as f64 * 1e-6
    );
    Ok(())
}
