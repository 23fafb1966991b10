//! `softctl predict`: how well a model predicts a record it may never have seen (Section
//! III-B, eq. 7-12): the static map alone, the model one step ahead from the measured delay
//! state, and the model run open loop from the record's first full delay state with only
//! the record's commands, each as RMSE per axis and total.

use std::ops::Range;
use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::Serialize;
use softctl_core::identify::Structure;
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::residual::pooled_prediction_errors;
use softctl_core::model::RmseEntry;

use crate::model_io::{read_dataset, read_model};

/// Options of `softctl predict`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct PredictSpec {
    /// Model file from `softctl identify`.
    #[cfg_attr(feature = "clap", arg(long))]
    pub model: PathBuf,
    /// Dataset CSV(s) to predict (docs/conventions.md layout), recorded at the model's
    /// period; give `--data` again for more files (each file's episodes are its own).
    #[cfg_attr(feature = "clap", arg(long, required = true))]
    pub data: Vec<PathBuf>,
    /// Print one JSON object instead of a table.
    #[cfg_attr(feature = "clap", arg(long))]
    pub json: bool,
}

/// The command's defaults; the model and the data must be set.
impl Default for PredictSpec {
    fn default() -> Self {
        Self {
            model: PathBuf::new(),
            data: Vec::new(),
            json: false,
        }
    }
}

/// One structure's predictions of a stretch of record.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StructureErrors {
    /// One step ahead from the measured state, mm.
    pub one_step: RmseEntry,
    /// Open loop: the state measured once, then propagated with the commands only, mm.
    pub open_loop: RmseEntry,
    /// Samples scored one step ahead.
    pub samples: usize,
}

/// The predictions of one episode (or of all of them pooled).
#[derive(Debug, Clone, Serialize)]
pub struct EpisodePrediction {
    /// The episode's label (`all` for the pooled row).
    pub episode: String,
    /// Its rows on the period's grid.
    pub rows: usize,
    /// The static map alone, `p̂_k = Wᵀ Θ(P_cmd,k)` (eq. 1), mm.
    pub static_only: RmseEntry,
    /// The paper's structure (static map + residual dynamics, eq. 7-12).
    pub paper: StructureErrors,
    /// The Koopman structure, when the model has one.
    pub koopman: Option<StructureErrors>,
}

/// What the model predicted of the record.
#[derive(Debug, Clone, Serialize)]
pub struct Prediction {
    /// The dataset(s) predicted.
    pub data: String,
    /// Their rows on the period's grid.
    pub rows: usize,
    /// The structure that predicts for the model (`one_step`, `open_loop` are its).
    pub structure: Structure,
    /// The static map alone, `p̂_k = Wᵀ Θ(P_cmd,k)` (eq. 1), mm.
    pub static_only: RmseEntry,
    /// One step ahead, by the model's structure, mm.
    pub one_step: RmseEntry,
    /// Open loop, by the model's structure, mm.
    pub open_loop: RmseEntry,
    /// Samples scored one step ahead by the model's structure.
    pub samples: usize,
    /// All episodes pooled (each predicted from its own first measured state), then each
    /// episode alone.
    pub episodes: Vec<EpisodePrediction>,
    /// What the row times showed (the period, the jitter, any resampling).
    pub timing: String,
}

/// Predicts `spec.data` with `spec.model`, every episode on its own and all pooled. A
/// record at another period than the model's, of another chamber count or tip dimension,
/// or one with no stretch of measured tips longer than the model's history, is refused.
pub fn predict(spec: &PredictSpec) -> Result<Prediction> {
    let model = read_model(&spec.model)?;
    if spec.data.is_empty() {
        bail!("predict needs --data");
    }
    let mut parts = Vec::with_capacity(spec.data.len());
    for path in &spec.data {
        parts.push(read_dataset(path)?.0);
    }
    let data = Dataset::concat(parts)?;
    let name = data.name.clone();
    if (data.dt - model.dt).abs() > 1e-3 * model.dt {
        bail!(
            "{name} was recorded at dt = {} s, but {} was identified at dt = {} s: predict a record of the model's period",
            data.dt,
            spec.model.display(),
            model.dt
        );
    }
    let (n, m) = (model.map.channels(), model.map.outputs());
    if data.layout.channels != n || data.layout.outputs.get() != m {
        bail!(
            "{name} has {} chambers and {} tip coordinates, but {} has {n} and {m}",
            data.layout.channels,
            data.layout.outputs,
            spec.model.display()
        );
    }
    let of = |label: &str, ranges: &[Range<usize>]| {
        let e = pooled_prediction_errors(&data.samples, &model.map, &model.residual, ranges);
        let paper = StructureErrors {
            one_step: e.one_step.into(),
            open_loop: e.open_loop.into(),
            samples: e.samples,
        };
        let koopman = model.koopman.as_ref().map(|k| {
            let e = k.prediction_errors(&data.samples, ranges);
            StructureErrors {
                one_step: e.one_step.into(),
                open_loop: e.open_loop.into(),
                samples: e.samples,
            }
        });
        EpisodePrediction {
            episode: label.to_owned(),
            rows: ranges.iter().map(|r| r.len()).sum(),
            static_only: e.static_only.into(),
            paper,
            koopman,
        }
    };
    let all: Vec<Range<usize>> = data.episodes.iter().map(|e| e.samples.clone()).collect();
    let mut episodes = vec![of("all", &all)];
    if data.episodes.len() > 1 {
        episodes.extend(
            data.episodes
                .iter()
                .map(|e| of(&e.label, std::slice::from_ref(&e.samples))),
        );
    }
    let pooled = &episodes[0];
    let chosen = match (model.structure, pooled.koopman) {
        (Structure::Koopman, Some(k)) => k,
        _ => pooled.paper,
    };
    if chosen.samples == 0 {
        bail!(
            "{name}: no stretch of measured tips is longer than the model's history of {} samples: nothing to predict",
            model.residual.history
        );
    }
    Ok(Prediction {
        data: name,
        rows: data.samples.len(),
        structure: model.structure,
        static_only: pooled.static_only,
        one_step: chosen.one_step,
        open_loop: chosen.open_loop,
        samples: chosen.samples,
        timing: data.timing.summary(),
        episodes,
    })
}
