//! `softctl predict`: how well a model predicts a record it may never have seen (Section
//! III-B, eq. 7-12): the static map alone, the model one step ahead from the measured delay
//! state, and the model run open loop from the record's first full delay state with only
//! the record's commands, each as RMSE per axis and total.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::Serialize;
use softctl_core::identify::residual::prediction_errors;
use softctl_core::model::RmseEntry;

use crate::model_io::{read_dataset, read_model};

/// Options of `softctl predict`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct PredictSpec {
    /// Model file from `softctl identify`.
    #[cfg_attr(feature = "clap", arg(long))]
    pub model: PathBuf,
    /// Dataset CSV to predict (docs/conventions.md layout), recorded at the model's period.
    #[cfg_attr(feature = "clap", arg(long))]
    pub data: PathBuf,
    /// Print one JSON object instead of a table.
    #[cfg_attr(feature = "clap", arg(long))]
    pub json: bool,
}

/// The command's defaults; the model and the data must be set.
impl Default for PredictSpec {
    fn default() -> Self {
        Self {
            model: PathBuf::new(),
            data: PathBuf::new(),
            json: false,
        }
    }
}

/// What the model predicted of the record.
#[derive(Debug, Clone, Serialize)]
pub struct Prediction {
    /// The dataset predicted.
    pub data: String,
    /// Its rows.
    pub rows: usize,
    /// The static map alone, `p̂_k = Wᵀ Θ(P_cmd,k)` (eq. 1), mm.
    pub static_only: RmseEntry,
    /// One step ahead from the measured delay state (eq. 12), mm.
    pub one_step: RmseEntry,
    /// Open loop: the delay state measured once, then propagated with the commands, mm.
    pub open_loop: RmseEntry,
    /// Samples scored one step ahead.
    pub samples: usize,
}

/// Predicts `spec.data` with `spec.model`. A record at another period than the model's, or
/// one with no stretch of measured tips longer than the model's history, is refused.
pub fn predict(spec: &PredictSpec) -> Result<Prediction> {
    let model = read_model(&spec.model)?;
    let (data, _, _) = read_dataset(&spec.data)?;
    let name = spec.data.display().to_string();
    if (data.dt - model.dt).abs() > 1e-9 * model.dt {
        bail!(
            "{name} was recorded at dt = {} s, but {} was identified at dt = {} s: predict a record of the model's period",
            data.dt,
            spec.model.display(),
            model.dt
        );
    }
    let e = prediction_errors(
        &data.samples,
        &model.map,
        &model.residual,
        0..data.samples.len(),
    );
    if e.samples == 0 {
        bail!(
            "{name}: no stretch of measured tips is longer than the model's history of {} samples: nothing to predict",
            model.residual.history
        );
    }
    Ok(Prediction {
        data: name,
        rows: data.samples.len(),
        static_only: e.static_only.into(),
        one_step: e.one_step.into(),
        open_loop: e.open_loop.into(),
        samples: e.samples,
    })
}
