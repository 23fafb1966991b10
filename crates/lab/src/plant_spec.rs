//! `--plant sim|zoo:NAME|exec:COMMAND|rig:FILE.toml`: which plant a command talks to.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use softctl_core::runtime::supervisor::{Supervised, SupervisorConfig};
use softctl_core::{Plant, PlantError, PressureCommand};
use softctl_hw::{ExecConfig, ExecPlant, RigConfig, RigPlant};
use softctl_sim::zoo::{NAMES, ZooParams, ZooPlant};
use softctl_sim::{SimParams, Simulator};

/// The plant options every plant-driving command shares.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct PlantSpec {
    /// `sim` (the built-in simulator), `zoo:NAME` (a simulated actuator of another
    /// structure, docs/zoo.md: modal, deadtime, slowvalve, hysteretic, lowpressure, topframe,
    /// stiff4hz), `exec:COMMAND` (any process speaking the JSON-lines protocol of
    /// docs/protocol.md, run with `sh -c`) or `rig:FILE.toml` (a real rig: OptiTrack NatNet
    /// and a valve box, docs/rig.md).
    #[cfg_attr(feature = "clap", arg(long, default_value = "sim"))]
    pub plant: String,
    /// Simulated unit: 0 is the nominal actuator, any other number a differently
    /// fabricated one within the tolerances of docs/simulator.md §5 (sim only).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub unit: u64,
    /// Chamber count of the simulated actuator, 1 to 8, evenly spaced on the bellows circle
    /// (docs/simulator.md §1; sim only; default 3, the paper's).
    #[cfg_attr(feature = "clap", arg(long, value_name = "N"))]
    pub chambers: Option<usize>,
    /// Simulator parameters as JSON (the layout `softctl characterize --dump-params` writes);
    /// overrides `--unit` (sim only).
    #[cfg_attr(feature = "clap", arg(long, value_name = "FILE.json"))]
    pub sim_params: Option<PathBuf>,
    /// Zoo knobs as JSON: any subset of the fields of `ZooParams` (docs/zoo.md), laid over
    /// the member `--plant zoo:NAME` names (zoo only).
    #[cfg_attr(feature = "clap", arg(long, value_name = "FILE.json"))]
    pub zoo_params: Option<PathBuf>,
    /// Seconds to wait for an exec plant's hello line.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 10.0))]
    pub hello_timeout: f64,
    /// Seconds to wait for an exec plant's answer to each step.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 2.0))]
    pub step_timeout: f64,
    /// Safety supervisor: largest command change per chamber, kPa/s (default: none, the
    /// staircase excitation is a step by design; set one on a real rig).
    #[cfg_attr(feature = "clap", arg(long, value_name = "KPA_PER_S"))]
    pub rate_limit: Option<f64>,
    /// Tip coordinates the plant reports: 3, the tip in space, or 2, a planar view (x and y
    /// as measured, z = 0: docs/conventions.md "Outputs"). Default: 3 for `collect`; the
    /// model's for the commands that run one.
    #[cfg_attr(feature = "clap", arg(long, value_name = "M"))]
    pub outputs: Option<usize>,
}

impl PlantSpec {
    /// The same plant viewed with `outputs` tip coordinates unless the options name some
    /// (a command that runs a model of a planar tip views the plant as planar).
    pub fn with_default_outputs(&self, outputs: usize) -> Self {
        Self {
            outputs: self.outputs.or(Some(outputs)),
            ..self.clone()
        }
    }

    /// The tip coordinates the plant is viewed with ([`PlantSpec::outputs`], default 3).
    pub fn outputs(&self) -> Result<softctl_core::chambers::Outputs> {
        let m = self.outputs.unwrap_or(3);
        softctl_core::chambers::Outputs::new(m).map_err(|_| {
            anyhow::anyhow!("--outputs {m}: a tip has 2 (x, y) or 3 (x, y, z) coordinates")
        })
    }
}

impl Default for PlantSpec {
    fn default() -> Self {
        Self {
            plant: "sim".into(),
            unit: 0,
            chambers: None,
            sim_params: None,
            zoo_params: None,
            hello_timeout: 10.0,
            step_timeout: 2.0,
            rate_limit: None,
            outputs: None,
        }
    }
}

/// What the metadata records about the plant.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum PlantRecord {
    /// The built-in simulator.
    Sim {
        /// Unit number (0 = nominal).
        unit: u64,
        /// Seed of the measurement-noise stream.
        noise_seed: u64,
        /// Every parameter of the simulated unit.
        params: Box<SimParams>,
    },
    /// A member of the plant zoo (crates/sim/src/zoo, docs/zoo.md).
    Zoo {
        /// The member named on the command line.
        name: String,
        /// Seed of the measurement-noise stream.
        noise_seed: u64,
        /// Every knob of the plant run (after `--zoo-params`).
        params: Box<ZooParams>,
    },
    /// An external process.
    Exec {
        /// The command line.
        command: String,
    },
    /// A plant handed in by the program that embeds softctl (a plant written in Python:
    /// docs/python.md), as it describes itself.
    Embedded {
        /// The plant's own description (its `PlantInfo::description`).
        description: String,
    },
    /// A rig: NatNet motion capture and a valve box.
    Rig {
        /// The rig file as given.
        file: String,
        /// Motive's command address.
        natnet: String,
        /// The valve box's address.
        valvebox: String,
        /// The pressure limit the plant sends within, kPa.
        p_max: f64,
        /// The set-point rate limit of the file, kPa/s (for the supervisor).
        rate_limit: Option<f64>,
    },
}

/// Loads simulator parameters for `args`.
pub fn sim_params(args: &PlantSpec) -> Result<SimParams> {
    let params = match &args.sim_params {
        Some(path) => {
            let text = crate::limits::read_text(path, crate::limits::MAX_TEXT_BYTES)?;
            serde_json::from_str::<SimParams>(&text)
                .with_context(|| format!("{} is not a simulator parameter file", path.display()))?
        }
        None => match args.chambers {
            None => SimParams::unit(args.unit),
            Some(n) => SimParams::unit_with_channels(
                args.unit,
                softctl_core::Channels::new(n).map_err(|e| anyhow::anyhow!("--chambers: {e}"))?,
            ),
        },
    };
    if let Some(n) = args.chambers
        && n != params.channels().get()
    {
        bail!(
            "--chambers {n}, but the simulator parameters have {} chambers",
            params.channels()
        );
    }
    params
        .validate()
        .with_context(|| "invalid simulator parameters".to_string())?;
    Ok(params)
}

/// Lays the JSON object `over` onto `base`, recursively: objects merge key by key, any
/// other value replaces.
fn overlay(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => overlay(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// The knobs of zoo member `name`, with `--zoo-params` laid over them, validated.
pub fn zoo_params(name: &str, args: &PlantSpec) -> Result<ZooParams> {
    let params = ZooParams::named(name)?;
    let params = match &args.zoo_params {
        Some(path) => {
            let text = crate::limits::read_text(path, crate::limits::MAX_TEXT_BYTES)?;
            let over: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("{} is not JSON", path.display()))?;
            if !over.is_object() {
                bail!("{} must hold a JSON object of zoo knobs", path.display());
            }
            let mut merged = serde_json::to_value(&params)?;
            overlay(&mut merged, over);
            serde_json::from_value::<ZooParams>(merged)
                .with_context(|| format!("{} is not a zoo parameter file", path.display()))?
        }
        None => params,
    };
    params
        .validate()
        .with_context(|| "invalid zoo parameters".to_string())?;
    Ok(params)
}

fn seconds(name: &str, v: f64) -> Result<std::time::Duration> {
    if !(v.is_finite() && v > 0.0) {
        bail!("--{name} must be a positive number of seconds, got {v}");
    }
    Ok(std::time::Duration::from_secs_f64(v))
}

/// The periods softctl runs a loop at, s: 1 kHz to 1 Hz.
pub const PERIOD_RANGE: std::ops::RangeInclusive<f64> = 0.001..=1.0;

/// A supervised plant that hears the signals ([`crate::signals`]): while it is open a
/// SIGINT, SIGTERM or SIGHUP does not kill the process; from the first one on every step
/// sends the vent instead of its command and fails with [`PlantError::Tripped`] naming the
/// signal, so a command that drives the plant stops at its next period, whatever loop it
/// runs (the closed loop's own guard usually trips first, with the same reason).
#[derive(Debug)]
struct Signalled<P: Plant> {
    inner: P,
    _watch: crate::stop::Watch,
}

impl<P: Plant> Plant for Signalled<P> {
    fn info(&self) -> &softctl_core::PlantInfo {
        self.inner.info()
    }

    fn step(&mut self, command: PressureCommand) -> Result<softctl_core::Measurement, PlantError> {
        if let Some(reason) = crate::stop::pending() {
            let _ = self
                .inner
                .step(PressureCommand::zero(self.inner.info().channels()));
            return Err(PlantError::Tripped(reason));
        }
        self.inner.step(command)
    }

    fn ground_truth(&self) -> Option<nalgebra::Vector3<f64>> {
        self.inner.ground_truth()
    }

    fn stop(&mut self) -> Result<(), PlantError> {
        self.inner.stop()
    }
}

/// Opens the plant behind the safety supervisor (core/src/runtime/supervisor.rs: pressure and
/// rate limits, stale and lost measurements → hold, then vent; a session dropped without
/// its stop is vented) and the signals (a SIGINT, SIGTERM or SIGHUP vents it and fails its
/// next step, [`crate::signals`]); `noise_seed` seeds the simulator's measurement noise.
pub fn open(args: &PlantSpec, noise_seed: u64) -> Result<(Box<dyn Plant>, PlantRecord)> {
    // watch from before the plant starts, so a signal during its start-up is not lost
    let watch = crate::stop::Watch::new();
    let (plant, record) = open_unsupervised(args, noise_seed)?;
    // a rig file's `limits.rate_limit` stands when the command line gives none
    let file_rate = match &record {
        PlantRecord::Rig { rate_limit, .. } => *rate_limit,
        _ => None,
    };
    let plant = supervise_watched(plant, args.rate_limit.or(file_rate), watch)?;
    Ok((plant, record))
}

/// Puts a plant opened by the caller (a plant written in Python, another embedding's own)
/// behind the same safety supervisor and signals as [`open`] does: the period checked
/// against [`PERIOD_RANGE`], pressure and rate limits (`rate_limit`, kPa/s), stale and lost
/// measurements → hold, then vent; a session dropped without its stop is vented.
pub fn supervise(plant: Box<dyn Plant>, rate_limit: Option<f64>) -> Result<Box<dyn Plant>> {
    supervise_watched(plant, rate_limit, crate::stop::Watch::new())
}

fn supervise_watched(
    plant: Box<dyn Plant>,
    rate_limit: Option<f64>,
    watch: crate::stop::Watch,
) -> Result<Box<dyn Plant>> {
    let dt = plant.dt();
    if !PERIOD_RANGE.contains(&dt) {
        bail!(
            "the plant's period dt = {dt} s is outside [{}, {}] s (1 kHz to 1 Hz)",
            PERIOD_RANGE.start(),
            PERIOD_RANGE.end()
        );
    }
    let config = SupervisorConfig {
        rate_limit,
        ..SupervisorConfig::default()
    };
    let supervised = Supervised::new(plant, config)?;
    Ok(Box::new(Signalled {
        inner: supervised,
        _watch: watch,
    }))
}

/// Opens the plant itself, without the supervisor (for `serve-plant` and tests), in the
/// view `--outputs` asks for.
pub fn open_unsupervised(
    args: &PlantSpec,
    noise_seed: u64,
) -> Result<(Box<dyn Plant>, PlantRecord)> {
    args.outputs()?;
    let (plant, record) = open_plant(args, noise_seed)?;
    Ok((view(plant, args)?, record))
}

/// `plant` in the view `--outputs` asks for: itself, or its planar view for 2 (any plant,
/// a plant written in Python too; docs/conventions.md "Outputs").
pub fn view(plant: Box<dyn Plant>, args: &PlantSpec) -> Result<Box<dyn Plant>> {
    Ok(
        if args.outputs()? == softctl_core::chambers::Outputs::PLANAR {
            Box::new(softctl_core::runtime::plant::PlanarView::new(plant))
        } else {
            plant
        },
    )
}

/// The plant of `args`, as it measures.
fn open_plant(args: &PlantSpec, noise_seed: u64) -> Result<(Box<dyn Plant>, PlantRecord)> {
    if args.zoo_params.is_some() && !args.plant.starts_with("zoo:") {
        bail!("--zoo-params applies to --plant zoo:NAME only");
    }
    if args.chambers.is_some() && args.plant != "sim" {
        bail!(
            "--chambers applies to --plant sim only (another plant says how many chambers it has)"
        );
    }
    if args.plant == "sim" {
        let params = sim_params(args)?;
        let sim = Simulator::new(params.clone(), noise_seed)?
            .with_description(format!("sim unit {}, noise seed {noise_seed}", args.unit));
        return Ok((
            Box::new(sim),
            PlantRecord::Sim {
                unit: args.unit,
                noise_seed,
                params: Box::new(params),
            },
        ));
    }
    if let Some(name) = args.plant.strip_prefix("zoo:") {
        if !NAMES.contains(&name) {
            bail!(
                "unknown zoo plant `{name}`: use one of {}",
                NAMES
                    .iter()
                    .map(|n| format!("zoo:{n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        let params = zoo_params(name, args)?;
        let mut description = format!("zoo:{name}, noise seed {noise_seed}");
        if let Some(path) = &args.zoo_params {
            description.push_str(&format!(", knobs from {}", path.display()));
        }
        let plant = ZooPlant::new(params.clone(), noise_seed)?.with_description(description);
        return Ok((
            Box::new(plant),
            PlantRecord::Zoo {
                name: name.to_owned(),
                noise_seed,
                params: Box::new(params),
            },
        ));
    }
    if let Some(command) = args.plant.strip_prefix("exec:") {
        if command.trim().is_empty() {
            bail!("--plant exec: needs a command, e.g. --plant 'exec:python3 rig.py'");
        }
        let config = ExecConfig {
            hello_timeout: seconds("hello-timeout", args.hello_timeout)?,
            step_timeout: seconds("step-timeout", args.step_timeout)?,
            // any period: the plant's `dt` is the loop's (checked against PERIOD_RANGE)
            expected_dt: None,
            ..ExecConfig::default()
        };
        let plant = ExecPlant::spawn(command, config)?;
        return Ok((
            Box::new(plant),
            PlantRecord::Exec {
                command: command.to_owned(),
            },
        ));
    }
    if let Some(file) = args.plant.strip_prefix("rig:") {
        if file.trim().is_empty() {
            bail!("--plant rig: needs a rig file, e.g. --plant rig:rig.toml (docs/rig.md)");
        }
        let text =
            crate::limits::read_text(std::path::Path::new(file), crate::limits::MAX_TEXT_BYTES)
                .context("cannot read the rig file")?;
        let config = RigConfig::from_toml(&text, file)?;
        let plant = RigPlant::open(&config, file)?;
        let n = &config.natnet;
        return Ok((
            Box::new(plant),
            PlantRecord::Rig {
                file: file.to_owned(),
                natnet: format!("{}:{}", n.server, n.command_port),
                valvebox: config.valvebox.address.to_string(),
                p_max: config.p_max(),
                rate_limit: config.limits.rate_limit,
            },
        ));
    }
    bail!(
        "unknown plant `{}`: use `sim`, `zoo:NAME`, `exec:COMMAND` or `rig:FILE.toml`",
        args.plant
    )
}

/// Refuses a model of another chamber count than the plant's (a rig's comes from its valve
/// box), before any set-point is sent: nothing a controller built on it says fits.
pub fn same_channels(
    plant: &dyn Plant,
    model: &softctl_core::model::LearnedModel,
    path: &std::path::Path,
) -> Result<()> {
    let (a, b) = (plant.info().channels(), model.map.channels());
    if a != b {
        bail!(
            "{} is a model of {b} chambers, but the plant has {a} pressure channels: identify a model from a record of this plant (nothing was sent to the plant)",
            path.display()
        );
    }
    Ok(())
}

/// Refuses a model identified at another period than the plant runs at: its residual
/// model, its gains and its stability prediction are per period of *its* record.
pub fn same_period(
    plant: &dyn Plant,
    model: &softctl_core::model::LearnedModel,
    path: &std::path::Path,
) -> Result<()> {
    let (a, b) = (plant.dt(), model.dt);
    if (a - b).abs() > 1e-6 * b {
        bail!(
            "{} was identified at dt = {b} s, but the plant runs at dt = {a} s: identify a model from a record of this plant",
            path.display()
        );
    }
    Ok(())
}
