//! The live session's model: a model file, or one identified at start-up from a staircase on
//! the simulated unit (as `reproduce` does, in memory).

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use softctl_core::Plant;
use softctl_core::identify::IdentifySettings;
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
use softctl_core::model::LearnedModel;

use super::LiveSpec;
use crate::model_io::read_model;
use crate::observe::{Observer, Silent};

/// Identifies a model from a `seconds` staircase on the simulated unit `unit`, in memory,
/// through the one recording loop ([`crate::collect::record`]) and the one path from a
/// record to a model ([`crate::identify::learn`]); its remarks go to `observer`.
pub fn identify_on_simulator(
    unit: u64,
    seed: u64,
    seconds: f64,
    observer: &dyn Observer,
) -> Result<LearnedModel> {
    let mut sim = softctl_sim::Simulator::new(
        softctl_sim::SimParams::unit(unit),
        crate::collect::noise_seed(seed),
    )?;
    let (dt, p_max) = (sim.dt(), sim.p_max());
    let config = StaircaseConfig {
        seconds,
        seed,
        p_max,
        ..StaircaseConfig::default()
    };
    let staircase = Staircase::new(&config, dt).context("bad staircase")?;
    let start = sim.info().initial;
    let recording = crate::collect::record(&mut sim, &staircase, start, p_max, |_| Ok(()), &Silent);
    if let Some(end) = recording.interrupted {
        return Err(end.error.context("the start-up staircase stopped"));
    }
    let data = Dataset::from_samples(
        &format!("{seconds} s staircase on sim unit {unit}"),
        recording.samples,
        dt,
        softctl_core::identify::dataset::Layout::new(
            sim.info().channels(),
            softctl_core::chambers::Outputs::SPATIAL,
        ),
    );
    let settings = IdentifySettings {
        holdout: 0.0,
        ..IdentifySettings::default()
    };
    let rest = start.tip.unwrap_or_else(Vector3::zeros);
    let provenance = softctl_core::model::Provenance {
        seed: Some(seed),
        plant: Some(format!("sim unit {unit}")),
        ..softctl_core::model::Provenance::in_memory(&data.name, data.samples.len(), &settings)
    };
    let (_, model, _) = crate::identify::learn(&data, &settings, rest, provenance, observer)
        .context("cannot identify the start-up model")?;
    Ok(model)
}

/// The session's model and a note of where it came from: `spec.model`, or — on the
/// simulator only — one identified from a `spec.identify_seconds` staircase on
/// `spec.plant.unit` (announced to `observer`).
pub(super) fn acquire(spec: &LiveSpec, observer: &dyn Observer) -> Result<(LearnedModel, String)> {
    if let Some(path) = &spec.model {
        return Ok((read_model(path)?, format!("model {}", path.display())));
    }
    if spec.plant.plant != "sim" {
        bail!(
            "--plant {} needs --model: a model is identified on the fly only for the simulator",
            spec.plant.plant
        );
    }
    if !(spec.identify_seconds.is_finite() && (30.0..=3600.0).contains(&spec.identify_seconds)) {
        bail!(
            "--identify-seconds must be within 30 to 3600 s, got {}",
            spec.identify_seconds
        );
    }
    observer.note(&format!(
        "no --model: identifying one from a {} s simulated staircase on unit {}",
        spec.identify_seconds, spec.plant.unit
    ));
    Ok((
        identify_on_simulator(spec.plant.unit, spec.seed, spec.identify_seconds, observer)?,
        format!(
            "identified at start-up from a {} s staircase on sim unit {}",
            spec.identify_seconds, spec.plant.unit
        ),
    ))
}
