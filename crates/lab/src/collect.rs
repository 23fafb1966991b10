//! `softctl collect`: the staircase excitation of Section III-A on any plant, written as the
//! dataset CSV of docs/conventions.md and its `<file>.meta.json` sidecar.

use crate::observe::{Observer, Progress};
use std::fs::OpenOptions;
use std::io::LineWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use softctl_core::identify::dataset::{DatasetWriter, Layout, Sample};
use softctl_core::identify::excitation::{
    CommandSequence, Excitation, ExcitationKind, Staircase, StaircaseConfig,
};
use softctl_core::runtime::closed_loop::TripReason;
use softctl_core::{Measurement, Plant, PlantError, PressureCommand};

use crate::plant_spec::{self, PlantRecord, PlantSpec};

/// Arguments of `softctl collect`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct CollectSpec {
    /// The plant and its supervisor (`--plant`, `--unit`, …).
    #[cfg_attr(feature = "clap", command(flatten))]
    pub plant: PlantSpec,
    /// The excitation: `staircase` (the paper's holds), `ramps` (linear ramps between the
    /// same random levels, no holds), `prbs` (each chamber at 0 or P_max, redrawn every
    /// hold) or `chirp` (a sine sweep per chamber, each at its own rate).
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "staircase"))]
    pub excitation: ExcitationArg,
    /// Seed of the staircase levels (and of the simulator's measurement noise).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 0))]
    pub seed: u64,
    /// Length of the record, s.
    #[cfg_attr(
        feature = "clap",
        arg(long, default_value_t = 500.0, allow_negative_numbers = true)
    )]
    pub seconds: f64,
    /// Hold time of each pressure level, s.
    #[cfg_attr(
        feature = "clap",
        arg(long, default_value_t = 3.0, allow_negative_numbers = true)
    )]
    pub hold: f64,
    /// Highest pressure level, kPa (the lowest is 0). Default: the plant's own limit (its
    /// `hello`, its rig file, 241 kPa for the simulator); more than that is refused.
    #[cfg_attr(feature = "clap", arg(long))]
    pub p_max: Option<f64>,
    /// Output dataset CSV; the metadata goes to `<out>.meta.json`.
    #[cfg_attr(feature = "clap", arg(long))]
    pub out: PathBuf,
    /// No progress bar.
    #[cfg_attr(feature = "clap", arg(long))]
    pub quiet: bool,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`CollectSpec { field: …, ..Default::default() }`).
/// `--excitation` on the command line ([`ExcitationKind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ExcitationArg {
    /// Holds (the paper's).
    #[default]
    Staircase,
    /// Ramps between random levels.
    Ramps,
    /// A random binary sequence.
    Prbs,
    /// A sine sweep.
    Chirp,
}

impl From<ExcitationArg> for ExcitationKind {
    fn from(a: ExcitationArg) -> Self {
        match a {
            ExcitationArg::Staircase => ExcitationKind::Staircase,
            ExcitationArg::Ramps => ExcitationKind::Ramps,
            ExcitationArg::Prbs => ExcitationKind::Prbs,
            ExcitationArg::Chirp => ExcitationKind::Chirp,
        }
    }
}

impl Default for CollectSpec {
    fn default() -> Self {
        Self {
            plant: PlantSpec::default(),
            excitation: ExcitationArg::Staircase,
            seed: 0,
            seconds: 500.0,
            hold: 3.0,
            p_max: None,
            out: PathBuf::new(),
            quiet: false,
        }
    }
}

/// The sidecar `<file>.meta.json`.
#[derive(Debug, Serialize)]
pub struct Meta {
    /// Always "softctl-dataset".
    pub format: &'static str,
    /// Version of this metadata layout.
    pub version: u32,
    /// The CSV header.
    pub columns: String,
    /// Sample period, s: the plant's.
    pub dt: f64,
    /// The plant's pressure limit, kPa.
    pub p_max: f64,
    /// The tip measured before the first command (the rest pose at zero pressure), mm;
    /// `null` if that sample had no tip.
    pub rest: Option<[f64; 3]>,
    /// Rows written.
    pub rows: usize,
    /// Whether the whole planned record was measured.
    pub complete: bool,
    /// Why the record ended early, if it did.
    pub stopped: Option<String>,
    /// The code of what ended it early (`interrupted`, `terminated`, `hangup`,
    /// `plant_failure`, `output_failure`; the `trip:` codes of a run log), if anything did.
    pub trip: Option<&'static str>,
    /// The seed given on the command line.
    pub seed: u64,
    /// The plant.
    pub plant: PlantRecord,
    /// The excitation.
    pub excitation: ExcitationRecord,
    /// The softctl version that wrote the file.
    pub softctl_version: &'static str,
}

/// The excitation in the metadata.
#[derive(Debug, Serialize)]
pub struct ExcitationRecord {
    /// `staircase`, `ramps`, `prbs` or `chirp`.
    pub kind: ExcitationKind,
    /// The staircase settings.
    #[serde(flatten)]
    pub config: StaircaseConfig,
    /// Number of levels drawn.
    pub levels: usize,
}

/// Summary of a finished collection, for `reproduce`.
#[derive(Debug)]
pub struct Collected {
    /// The rows as measured.
    pub samples: Vec<Sample>,
    /// The metadata as written.
    pub meta: Meta,
}

/// Path of the sidecar of `csv`: `<csv>.meta.json`.
pub fn meta_path(csv: &Path) -> PathBuf {
    let mut s = csv.as_os_str().to_owned();
    s.push(".meta.json");
    PathBuf::from(s)
}

pub use crate::limits::{MAX_RECORD_SAMPLES, MAX_RECORD_SECONDS};

fn write_meta(path: &Path, meta: &Meta) -> Result<()> {
    let text = serde_json::to_string_pretty(meta)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

/// Staircase noise seed for the simulator, derived from the collection seed so the level
/// draw and the measurement noise are independent streams.
pub fn noise_seed(seed: u64) -> u64 {
    seed ^ 0x6e6f_6973_6521_u64
}

/// Runs the collection; on an interruption or a plant failure the CSV holds every row
/// measured so far, the metadata says why it stopped, and the error is returned.
pub fn collect(args: &CollectSpec, observer: &dyn Observer) -> Result<Collected> {
    let bar = observer.begin(&format!("collect {}", args.out.display()), 0);
    collect_with(args, bar.as_ref())
}

/// How a collection gets its plant: from the run's [`PlantSpec`] and noise seed, a plant
/// already behind the safety supervisor and what the sidecar records about it
/// ([`plant_spec::open`], or [`plant_spec::supervise`] around a plant of the caller's own
/// with [`PlantRecord::Embedded`](crate::plant_spec::PlantRecord::Embedded)).
pub type PlantOpener<'a> = dyn FnMut(
        &crate::plant_spec::PlantSpec,
        u64,
    ) -> Result<(Box<dyn Plant>, crate::plant_spec::PlantRecord)>
    + 'a;

/// [`collect`] on the plant `open` returns (called once, after the settings are checked):
/// for an embedding program whose plant is no `--plant` (a plant written in Python).
pub fn collect_on(
    args: &CollectSpec,
    observer: &dyn Observer,
    open: &mut PlantOpener<'_>,
) -> Result<Collected> {
    let bar = observer.begin(&format!("collect {}", args.out.display()), 0);
    collect_with_on(args, bar.as_ref(), open)
}

/// [`collect`] reporting progress on `bar` (its length is set to the number of samples,
/// `args.quiet` is not consulted), for `reproduce`'s stage bar.
pub fn collect_with(args: &CollectSpec, bar: &dyn Progress) -> Result<Collected> {
    collect_with_on(args, bar, &mut |spec, seed| plant_spec::open(spec, seed))
}

/// [`collect_with`] on the plant `open` returns (see [`collect_on`]).
pub fn collect_with_on(
    args: &CollectSpec,
    bar: &dyn Progress,
    open: &mut PlantOpener<'_>,
) -> Result<Collected> {
    let mut config = StaircaseConfig {
        seconds: args.seconds,
        hold: args.hold,
        p_min: 0.0,
        p_max: args.p_max.unwrap_or(softctl_core::P_MAX_KPA),
        seed: args.seed,
        channels: softctl_core::Channels::THREE,
    };
    // the settings are checked before the plant is opened (at the default period; the
    // staircase is built again at the plant's own period and range once it is up)
    if !(args.seconds.is_finite() && args.seconds <= MAX_RECORD_SECONDS) {
        bail!(
            "--seconds {} is too long: a record is at most {MAX_RECORD_SECONDS} s (24 h)",
            args.seconds
        );
    }
    Staircase::new(&config, softctl_core::DT).context("bad staircase")?;
    // open the output before starting anything, so an unwritable path fails at once; but
    // truncate it only once the plant is up, so a plant that fails to start neither leaves
    // an empty file behind nor wipes an earlier dataset of the same name
    let existed = args.out.exists();
    let cannot_write = || format!("cannot write {}", args.out.display());
    let file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(&args.out)
        .with_context(cannot_write)?;
    let meta_file = meta_path(&args.out);
    let outputs = args.plant.outputs()?;
    let (mut plant, plant_record) = match open(&args.plant, noise_seed(args.seed)) {
        Ok(opened) => opened,
        Err(e) => {
            drop(file);
            if !existed {
                let _ = std::fs::remove_file(&args.out);
            }
            return Err(e);
        }
    };
    let dt = plant.dt();
    let plant_p_max = plant.p_max();
    if let Some(p) = args.p_max.filter(|p| *p > plant_p_max) {
        let _ = plant.stop();
        drop(file);
        if !existed {
            let _ = std::fs::remove_file(&args.out);
        }
        bail!(
            "--p-max {p} kPa is above the plant's limit of {plant_p_max} kPa: its levels would be clamped, not drawn"
        );
    }
    let planned = args.seconds / dt;
    if planned > MAX_RECORD_SAMPLES as f64 {
        let _ = plant.stop();
        drop(file);
        if !existed {
            let _ = std::fs::remove_file(&args.out);
        }
        bail!(
            "--seconds {} at the plant's period of {dt} s is {planned:.0} samples; a record is at most {MAX_RECORD_SAMPLES} samples ({:.0} s at this period)",
            args.seconds,
            MAX_RECORD_SAMPLES as f64 * dt
        );
    }
    config.p_max = args.p_max.unwrap_or(plant_p_max);
    config.channels = plant.info().channels();
    let staircase = match Excitation::new(args.excitation.into(), &config, dt) {
        Ok(s) => s,
        Err(e) => {
            let _ = plant.stop();
            return Err(anyhow::Error::new(e)
                .context(format!("bad staircase at the plant's period of {dt} s")));
        }
    };
    file.set_len(0).with_context(cannot_write)?;
    // a tip in space, or its planar view (--outputs 2)
    let layout = Layout::new(plant.info().channels(), outputs);
    let mut meta = Meta {
        format: "softctl-dataset",
        version: 1,
        columns: layout.header(),
        dt,
        p_max: plant_p_max,
        rest: plant.info().initial.tip.map(|p| [p.x, p.y, p.z]),
        rows: 0,
        complete: false,
        stopped: Some("collection in progress".into()),
        trip: None,
        seed: args.seed,
        plant: plant_record,
        excitation: ExcitationRecord {
            kind: staircase.kind(),
            config: config.clone(),
            levels: staircase.staircase().levels().len(),
        },
        softctl_version: env!("CARGO_PKG_VERSION"),
    };
    // from here on a signal stops the loop cleanly (the plant holds a signal watch)
    write_meta(&meta_file, &meta)?;
    let mut writer = DatasetWriter::new(LineWriter::new(file), layout)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let out = args.out.display().to_string();
    let start = plant.info().initial;
    let Recording {
        samples,
        interrupted,
    } = record(
        plant.as_mut(),
        &staircase,
        start,
        plant_p_max.min(config.p_max),
        |sample| {
            writer
                .push(sample)
                .with_context(|| format!("cannot write {out}"))
        },
        bar,
    );
    let (mut failure, mut trip) = match interrupted {
        Some(Interrupted { trip, error }) => (Some(error), Some(trip)),
        None => (None, None),
    };
    let _ = plant.stop();
    let finished = writer
        .finish()
        .with_context(|| format!("cannot write {}", args.out.display()));
    if let (Err(e), None) = (finished, &failure) {
        failure = Some(e);
        trip = Some(TripReason::OutputFailure);
    }
    meta.rows = samples.len();
    meta.complete = failure.is_none();
    meta.stopped = failure.as_ref().map(crate::observe::one_line);
    meta.trip = trip.map(|t| t.code());
    write_meta(&meta_file, &meta)?;
    match failure {
        None => Ok(Collected { samples, meta }),
        Some(e) => Err(e.context(format!(
            "{} holds the {} rows measured before the stop",
            args.out.display(),
            meta.rows
        ))),
    }
}

/// A staircase recorded on a plant, in memory.
#[derive(Debug)]
pub struct Recording {
    /// The samples measured, `(measurement_k, command_k)` (docs/conventions.md), in order.
    pub samples: Vec<Sample>,
    /// Why the recording ended before the staircase did, if it did.
    pub interrupted: Option<Interrupted>,
}

/// The early end of a recording: the trip reason the log and the sidecar name, and the
/// error that says what happened.
#[derive(Debug)]
pub struct Interrupted {
    /// A stop request, the plant's own trip, a plant failure or a failed write.
    pub trip: TripReason,
    /// What happened, with its causes.
    pub error: anyhow::Error,
}

/// The one staircase loop of every collection (`softctl collect`, the live view's start-up
/// model, the robustness units): commands `staircase` on `plant` from the measurement
/// `start`, each saturated to `[0, p_max]`, hands every sample to `sink` before the command
/// is applied, and stops at a stop request ([`crate::stop`]), a plant error or a failed
/// `sink`. The plant is left running: stopping it is the caller's.
pub fn record(
    plant: &mut dyn Plant,
    staircase: &dyn CommandSequence,
    start: Measurement,
    p_max: f64,
    mut sink: impl FnMut(&Sample) -> Result<()>,
    progress: &dyn Progress,
) -> Recording {
    progress.set_length(staircase.samples() as u64);
    let mut samples = Vec::with_capacity(staircase.samples());
    let mut measurement = start;
    let mut interrupted = None;
    for k in 0..staircase.samples() {
        let stopped = |trip: TripReason| Interrupted {
            trip,
            error: anyhow::anyhow!(
                "{trip} after {k} of {} samples, the plant vented",
                staircase.samples()
            ),
        };
        if let Some(reason) = crate::stop::pending() {
            interrupted = Some(stopped(reason));
            break;
        }
        let command = match PressureCommand::saturate(staircase.command_at(k), p_max) {
            Ok(c) => c,
            Err(e) => {
                interrupted = Some(Interrupted {
                    trip: TripReason::PlantFailure,
                    error: e.into(),
                });
                break;
            }
        };
        let sample = Sample::new(&measurement, command);
        if let Err(error) = sink(&sample) {
            interrupted = Some(Interrupted {
                trip: TripReason::OutputFailure,
                error,
            });
            break;
        }
        samples.push(sample);
        match plant.step(command) {
            Ok(m) => measurement = m,
            Err(PlantError::Tripped(reason)) if reason.is_stop_request() => {
                interrupted = Some(stopped(reason));
                break;
            }
            Err(e) => {
                let trip = match e {
                    PlantError::Tripped(reason) => reason,
                    _ => TripReason::PlantFailure,
                };
                let error = anyhow::Error::new(e)
                    .context(format!("plant failed at t = {:.2} s", measurement.t));
                interrupted = Some(Interrupted { trip, error });
                break;
            }
        }
        if k % 250 == 0 {
            progress.set_position(k as u64);
        }
    }
    progress.set_position(samples.len() as u64);
    Recording {
        samples,
        interrupted,
    }
}
