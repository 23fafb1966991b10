//! The learned model in its runtime form: what the controller, the reference layers and
//! the analysis read, built from an [`Identification`] or from a model file's JSON.

use nalgebra::Vector3;

use crate::control::feedback::Gains;
use crate::identify::Identification;
use crate::identify::residual::ResidualModel;
use crate::identify::static_map::StaticMap;
use crate::model::file::{FitReport, ModelError, ModelFile, Provenance};
use crate::reference::workspace::HalfEllipsoid;

/// The default PI chosen from the model at identification
/// ([`crate::analysis::tuning::select_default`]): every command that runs a controller uses
/// it unless gains are given.
#[derive(Debug, Clone, PartialEq)]
pub struct DefaultController {
    /// The gains.
    pub gains: Gains,
    /// Worst predicted ρ(A_aug) over the operating points (default formulation).
    pub rho: f64,
    /// The factor on both gains at which the predicted loop loses stability (`None`: none
    /// found up to 1024).
    pub gain_margin: Option<f64>,
    /// Model-predicted RMSE per task, mm.
    pub predicted_rmse: Vec<(String, f64)>,
    /// How the gains were chosen, in words.
    pub rule: String,
}

/// The default MPC settings chosen (or checked) on the model at identification
/// ([`crate::analysis::tuning::select_mpc`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DefaultMpc {
    /// Horizon N, periods.
    pub horizon: usize,
    /// λ_ΔP, mm².
    pub lambda_dp: f64,
    /// λ_FF, mm².
    pub lambda_ff: f64,
    /// Rate limit, kPa/s.
    pub rate_limit: f64,
    /// Disturbance observer gain in (0, 1].
    pub observer_gain: f64,
    /// Spectral radius of the unconstrained MPC law closed around the learned model.
    pub rho: f64,
    /// Model-predicted RMSE per task, mm.
    pub predicted_rmse: Vec<(String, f64)>,
    /// How the settings were chosen, in words.
    pub rule: String,
}

/// What the record says about the actuator beyond its samples: the period, the pressure
/// limit and the rest pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordInfo {
    /// Sample period of the record, s.
    pub dt: f64,
    /// The actuator's pressure limit, kPa.
    pub p_max: f64,
    /// The rest pose at zero pressure, measured at collection, mm.
    pub rest: Vector3<f64>,
}

/// The runtime form of a model: everything the controller and the stability analysis
/// need, plus the fit report and the provenance the file keeps for its reader.
///
/// ```
/// # fn main() -> Result<(), softctl_core::model::ModelError> {
/// let text = include_str!("../../tests/fixtures/model_v1.json");
/// let model = softctl_core::model::LearnedModel::from_json(text)?;
/// let again = softctl_core::model::LearnedModel::from_json(&model.to_json()?)?;
/// assert_eq!(again.map.w, model.map.w);
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct LearnedModel {
    /// Static map (eq. 1-5).
    pub map: StaticMap,
    /// Residual model (eq. 7-11).
    pub residual: ResidualModel,
    /// The residual dynamics fitted on the record's transients only (version 4; `None`
    /// for a record without steps between holds, or a file of an earlier version): the
    /// stability analysis checks gains on both fits (docs/stability.md).
    pub transient: Option<crate::identify::transient::TransientFit>,
    /// Workspace (Fig. 2).
    pub workspace: HalfEllipsoid,
    /// Sample period, s.
    pub dt: f64,
    /// Pressure limit, kPa.
    pub p_max: f64,
    /// The rest pose at zero pressure, mm: measured at collection (version 2), or the
    /// static map's prediction at zero pressure for a version-1 file.
    pub rest: Vector3<f64>,
    /// The default PI stored with the model, if any (version 2).
    pub controller: Option<DefaultController>,
    /// The default MPC settings stored with the model, if any (version 2).
    pub mpc: Option<DefaultMpc>,
    /// RMS of the tip measurement noise of the record, mm, if known (version 2).
    pub noise: Option<f64>,
    /// The equilibria of the record, (pressure kPa, tip mm) (version 2; empty for version 1).
    pub equilibria: Vec<(crate::chambers::Pressures, Vector3<f64>)>,
    /// The structure that predicts: the paper's, or the Koopman model beside it (version 3).
    /// The controllers and the stability analysis use the paper's parts either way.
    pub structure: crate::identify::Structure,
    /// The Koopman model (version 3; `None` for the paper structure).
    pub koopman: Option<crate::identify::koopman::KoopmanModel>,
    /// How well the model fits (Table I, ρ(A), held-out errors); read by people, not by
    /// the controller.
    pub report: FitReport,
    /// Where the model came from.
    pub provenance: Provenance,
}

impl LearnedModel {
    /// Reads a model file's JSON: format and version first (a file of another version gets
    /// a version error, not a field error), then every field, shape and value.
    pub fn from_json(text: &str) -> Result<Self, ModelError> {
        ModelFile::from_json(text)?.to_model()
    }

    /// The model file's JSON (pretty, with a final newline). Refused if any number is not
    /// finite: JSON would write it as `null`, which no reader takes back.
    pub fn to_json(&self) -> Result<String, ModelError> {
        ModelFile::from_model(self).to_json()
    }

    /// The default PI gains stored with the model, if any.
    pub fn default_gains(&self) -> Option<Gains> {
        self.controller.as_ref().map(|c| c.gains)
    }
}

impl Identification {
    /// The runtime model of this identification, with no default controller yet
    /// ([`crate::analysis::tuning::select_default`] chooses one from it).
    pub fn into_model(self, record: RecordInfo, provenance: Provenance) -> LearnedModel {
        let report = FitReport::of(&self);
        LearnedModel {
            equilibria: self.equilibria.iter().map(|e| (e.command, e.tip)).collect(),
            map: self.map,
            residual: self.residual,
            transient: self.transient,
            workspace: self.workspace,
            dt: record.dt,
            p_max: record.p_max,
            rest: record.rest,
            controller: None,
            mpc: None,
            noise: self.noise,
            structure: crate::identify::Structure::Paper,
            koopman: None,
            report,
            provenance,
        }
    }
}
