//! The model file: everything the controller and the stability analysis need, versioned,
//! with the training provenance (schema: docs/model-file.md).
//!
//! These are the file's own types, apart from the runtime ones
//! ([`LearnedModel`](crate::model::LearnedModel)): a field added to a runtime type does not
//! change the format, and every earlier version keeps loading (the golden version-1 file
//! `tests/fixtures/model_v1.json` is checked by `tests/golden_model_v1_loads.rs`). This
//! module holds the serde types, their validation (format, version, every shape and value)
//! and the conversion to and from the runtime model. Matrices are stored row-major as
//! arrays of rows.

use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::chambers::{Channels, Outputs, Pressures};
use crate::control::feedback::Gains;
use crate::identify::residual::ResidualModel;
use crate::identify::static_map::{Basis, Rmse, StaticMap};
use crate::identify::{HistorySelection, Identification, IdentifySettings};
use crate::model::learned::{DefaultController, DefaultMpc, LearnedModel};
use crate::reference::workspace::HalfEllipsoid;

/// The `format` field of every model file.
pub const MODEL_FORMAT: &str = "softctl-model";
/// The version this build writes. It reads this one and every earlier one
/// ([`OLDEST_MODEL_VERSION`]): a version-1 file (no rest pose, no default controller) loads
/// with the rest pose predicted by the static map at zero pressure and no stored gains.
///
/// Version 3 adds the chamber count `channels` and the tip's coordinate count `outputs`
/// (absent: 3 and 3, as every earlier file was); the shapes of the sections follow them.
/// Version 4 adds the optional `transient` section (the residual dynamics fitted on the
/// record's transients, [`crate::identify::transient`]); an earlier file has none, and its
/// gains are checked on its one fit.
pub const MODEL_VERSION: u32 = 4;
/// The oldest version this build reads.
pub const OLDEST_MODEL_VERSION: u32 = 1;

/// Why a model file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// Not JSON at all.
    #[error("not JSON: {0}")]
    NotJson(#[source] serde_json::Error),
    /// JSON, but not a model file of its version (a missing or mistyped field), or a model
    /// that cannot be written as JSON.
    #[error("not a valid model file: {0}")]
    Json(#[from] serde_json::Error),
    /// Not a softctl model.
    #[error("not a softctl model file (format `{found}`, expected `{MODEL_FORMAT}`)")]
    Format {
        /// The format field found.
        found: String,
    },
    /// Written by another version.
    #[error(
        "model file version {found} is not supported (this softctl reads versions 1 to {supported}); re-run `softctl identify`"
    )]
    Version {
        /// Version in the file.
        found: u64,
        /// Version supported.
        supported: u32,
    },
    /// The version field is missing or not a whole number.
    #[error(
        "model file has no usable version ({found}; this softctl reads versions 1 to {supported}); re-run `softctl identify`"
    )]
    BadVersion {
        /// What was found, e.g. ``no `version` field`` or ``"`version` is 1.5"``.
        found: String,
        /// Version supported.
        supported: u32,
    },
    /// A matrix or vector of the wrong size.
    #[error("model field `{field}` has shape {found}, expected {expected}")]
    Shape {
        /// Field path.
        field: &'static str,
        /// Shape found.
        found: String,
        /// Shape expected.
        expected: String,
    },
    /// A field this version requires is absent.
    #[error("model field `{field}` is missing")]
    Missing {
        /// Field path.
        field: &'static str,
    },
    /// A value that is not finite or out of range.
    #[error("model field `{field}` holds an invalid value ({value}): {reason}")]
    BadValue {
        /// Field path.
        field: &'static str,
        /// The value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
}

/// Per-axis and total RMSE, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RmseEntry {
    /// Along X_A, mm.
    pub x: f64,
    /// Along Y_A, mm.
    pub y: f64,
    /// Along Z_A, mm.
    pub z: f64,
    /// √(x² + y² + z²), mm.
    pub total: f64,
}

impl From<Rmse> for RmseEntry {
    fn from(r: Rmse) -> Self {
        Self {
            x: r.axis.x,
            y: r.axis.y,
            z: r.axis.z,
            total: r.total,
        }
    }
}

/// The static map (eq. 1-5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StaticMapSection {
    /// Degree d.
    pub degree: usize,
    /// Pressure scale of the basis, kPa.
    pub p_max: f64,
    /// Ridge λ used.
    pub lambda: f64,
    /// Exponents of (P1, …, Pn)/P_max of each basis function, in order (q entries of n).
    pub exponents: Vec<Vec<u8>>,
    /// W, q rows of m coefficients (x, y[, z]), mm.
    pub w: Vec<Vec<f64>>,
    /// The equilibria W was fitted on, rows `[P1, …, Pn, x, y[, z]]` (kPa, mm) (version 2):
    /// where the map's error was measured, which the default gains account for.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub equilibria: Vec<Vec<f64>>,
}

/// The residual model (eq. 7-11), normalised coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResidualSection {
    /// History t_r; n_z = m(t_r + 1).
    pub history: usize,
    /// Ridge λ used.
    pub lambda: f64,
    /// Snapshot pairs used.
    pub n_snapshots: usize,
    /// A, n_z rows of n_z.
    pub a: Vec<Vec<f64>>,
    /// B, n_z rows of n.
    pub b: Vec<Vec<f64>>,
    /// μ_z, n_z, mm.
    pub mu_z: Vec<f64>,
    /// Mean of the Z₂ snapshots, n_z, mm.
    pub mu_z_next: Vec<f64>,
    /// Diagonal of S_z, n_z, mm.
    pub s_z: Vec<f64>,
    /// μ_u, n, kPa.
    pub mu_u: Vec<f64>,
    /// Diagonal of S_u, n, kPa.
    pub s_u: Vec<f64>,
}

/// The transient fit (version 4): the residual model of eq. (7)-(11) fitted on the
/// snapshots within the settling time of a command change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransientSection {
    /// The settling time that chose the snapshots.
    pub settling: crate::identify::transient::Settling,
    /// The residual model fitted on them (the layout of `residual`).
    pub residual: ResidualSection,
}

/// The field names a residual section is reported under.
struct ResidualFields {
    history: &'static str,
    lambda: &'static str,
    a: &'static str,
    b: &'static str,
    mu_z: &'static str,
    mu_z_next: &'static str,
    s_z: &'static str,
    mu_u: &'static str,
    s_u: &'static str,
}

const RESIDUAL: ResidualFields = ResidualFields {
    history: "residual.history",
    lambda: "residual.lambda",
    a: "residual.a",
    b: "residual.b",
    mu_z: "residual.mu_z",
    mu_z_next: "residual.mu_z_next",
    s_z: "residual.s_z",
    mu_u: "residual.mu_u",
    s_u: "residual.s_u",
};

const TRANSIENT: ResidualFields = ResidualFields {
    history: "transient.residual.history",
    lambda: "transient.residual.lambda",
    a: "transient.residual.a",
    b: "transient.residual.b",
    mu_z: "transient.residual.mu_z",
    mu_z_next: "transient.residual.mu_z_next",
    s_z: "transient.residual.s_z",
    mu_u: "transient.residual.mu_u",
    s_u: "transient.residual.s_u",
};

impl From<&ResidualModel> for ResidualSection {
    fn from(res: &ResidualModel) -> Self {
        let nz = res.n_z();
        Self {
            history: res.history,
            lambda: res.lambda,
            n_snapshots: res.n_snapshots,
            a: (0..nz)
                .map(|i| (0..nz).map(|j| res.a[(i, j)]).collect())
                .collect(),
            b: (0..res.b.nrows())
                .map(|i| (0..res.b.ncols()).map(|j| res.b[(i, j)]).collect())
                .collect(),
            mu_z: res.mu_z.iter().copied().collect(),
            mu_z_next: res.mu_z_next.iter().copied().collect(),
            s_z: res.s_z.iter().copied().collect(),
            mu_u: res.mu_u.iter().copied().collect(),
            s_u: res.s_u.iter().copied().collect(),
        }
    }
}

impl ResidualSection {
    /// Every number finite, naming the first field that is not.
    fn check_finite(&self, f: &ResidualFields) -> Result<(), ModelError> {
        finite(f.lambda, [&self.lambda])?;
        finite(f.a, self.a.iter().flatten())?;
        finite(f.b, self.b.iter().flatten())?;
        finite(f.mu_z, &self.mu_z)?;
        finite(f.mu_z_next, &self.mu_z_next)?;
        finite(f.s_z, &self.s_z)?;
        finite(f.mu_u, &self.mu_u)?;
        finite(f.s_u, &self.s_u)
    }

    /// Checks every shape and value for `n` chambers and `m` tip coordinates and builds
    /// the residual model.
    fn to_model(
        &self,
        f: &ResidualFields,
        n: usize,
        m: usize,
    ) -> Result<ResidualModel, ModelError> {
        let r = self;
        if r.history > crate::identify::residual::MAX_HISTORY {
            return Err(ModelError::BadValue {
                field: f.history,
                value: r.history as f64,
                reason: "must be 0 to 24",
            });
        }
        let nz = m * (r.history + 1);
        shape(f.a, r.a.len(), nz, "rows")?;
        for row in &r.a {
            shape(f.a, row.len(), nz, "columns")?;
        }
        finite(f.a, r.a.iter().flatten())?;
        shape(f.b, r.b.len(), nz, "rows")?;
        for row in &r.b {
            shape(f.b, row.len(), n, "columns")?;
        }
        finite(f.b, r.b.iter().flatten())?;
        shape(f.mu_u, r.mu_u.len(), n, "entries")?;
        shape(f.s_u, r.s_u.len(), n, "entries")?;
        shape(f.mu_z, r.mu_z.len(), nz, "entries")?;
        shape(f.mu_z_next, r.mu_z_next.len(), nz, "entries")?;
        shape(f.s_z, r.s_z.len(), nz, "entries")?;
        finite(f.mu_z, r.mu_z.iter().chain(&r.mu_z_next).chain(&r.mu_u))?;
        positive(f.s_z, r.s_z.iter())?;
        positive(f.s_u, r.s_u.iter())?;
        Ok(ResidualModel {
            history: r.history,
            a: DMatrix::from_fn(nz, nz, |i, j| r.a[i][j]),
            b: DMatrix::from_fn(nz, n, |i, j| r.b[i][j]),
            mu_z: DVector::from_vec(r.mu_z.clone()),
            mu_z_next: DVector::from_vec(r.mu_z_next.clone()),
            s_z: DVector::from_vec(r.s_z.clone()),
            mu_u: DVector::from_vec(r.mu_u.clone()),
            s_u: DVector::from_vec(r.s_u.clone()),
            lambda: r.lambda,
            n_snapshots: r.n_snapshots,
        })
    }
}

/// How well the model fits (for the reader; the controller does not use it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitReport {
    /// Equilibria used.
    pub n_equilibria: usize,
    /// Table I, in-sample, degree ("1".."4") → RMSE.
    pub static_rmse: BTreeMap<String, RmseEntry>,
    /// Table I, k-fold cross-validated.
    pub static_cv_rmse: BTreeMap<String, RmseEntry>,
    /// ρ(A).
    pub rho_a: f64,
    /// Eigenvalues of A as (re, im).
    pub eigenvalues: Vec<[f64; 2]>,
    /// Held-out prediction errors (static map alone, one step, open loop), if measured.
    pub holdout: Option<HoldoutReport>,
    /// How the residual history was chosen from the data (version 2; absent when it was
    /// given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub history_selection: Option<HistorySection>,
    /// RMS of the tip measurement noise in the record, mm (version 2; absent when the
    /// record has too few settled samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<f64>,
    /// What the static map was fitted on (version 3; absent: the holds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_source: Option<crate::identify::StaticSource>,
    /// How `--structure auto` chose (version 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub structure_selection: Option<crate::identify::StructureSelection>,
}

/// Prediction errors on the held-out tail of the record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldoutReport {
    /// Rows held out.
    pub rows: usize,
    /// Static map alone.
    pub static_only: RmseEntry,
    /// One step ahead with the residual model.
    pub one_step: RmseEntry,
    /// Open-loop simulation of the residual model.
    pub open_loop: RmseEntry,
}

/// The reachable-workspace half-ellipsoid (Fig. 2) as stored.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WorkspaceSection {
    /// Centre of the ellipsoid, the centre of the base disk, mm.
    pub center: [f64; 3],
    /// Semi-axes along X_A, Y_A, Z_A, mm.
    pub semi_axes: [f64; 3],
}

/// The identification settings as stored (version 1 wrote the history as a number; version
/// 2 writes `null` when it was chosen from the data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SettingsSection {
    /// Degree d of the static map's basis.
    pub degree: usize,
    /// Residual history t_r as given (`None`: chosen from the data).
    pub history: Option<usize>,
    /// Ridge λ of the static map.
    pub lambda_static: f64,
    /// Ridge λ of EDMDc.
    pub lambda_edmd: f64,
    /// Fraction of the record held out to measure prediction errors.
    pub holdout: f64,
    /// Folds of the static map's cross-validated RMSE.
    pub folds: usize,
    /// Pressure scale P_max of the basis, kPa.
    pub p_max: f64,
}

impl From<&IdentifySettings> for SettingsSection {
    fn from(s: &IdentifySettings) -> Self {
        Self {
            degree: s.degree,
            history: s.history,
            lambda_static: s.lambda_static,
            lambda_edmd: s.lambda_edmd,
            holdout: s.holdout,
            folds: s.folds,
            p_max: s.p_max,
        }
    }
}

impl SettingsSection {
    /// The settings as identification takes them; a setting the file does not hold keeps
    /// its default.
    pub fn to_settings(&self) -> IdentifySettings {
        IdentifySettings {
            degree: self.degree,
            history: self.history,
            lambda_static: self.lambda_static,
            lambda_edmd: self.lambda_edmd,
            holdout: self.holdout,
            folds: self.folds,
            p_max: self.p_max,
        }
    }
}

/// How the residual history was chosen, as stored (version 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistorySection {
    /// The history chosen.
    pub chosen: usize,
    /// Prediction horizon, periods.
    pub horizon: usize,
    /// Contiguous folds of the record.
    pub folds: usize,
    /// Per candidate t_r, its cross-validated prediction RMSE, mm (`None`: not fitted on
    /// every fold).
    pub candidates: Vec<(usize, Option<f64>)>,
    /// The rule, in words.
    pub rule: String,
}

impl From<&HistorySelection> for HistorySection {
    fn from(h: &HistorySelection) -> Self {
        Self {
            chosen: h.chosen,
            horizon: h.horizon,
            folds: h.folds,
            candidates: h.candidates.clone(),
            rule: h.rule.clone(),
        }
    }
}

/// Where the model came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// Dataset path as given.
    pub dataset: String,
    /// SHA-256 of the dataset file's bytes, hex.
    pub dataset_sha256: String,
    /// Rows in the dataset.
    pub rows: usize,
    /// The collection seed, from the dataset's `.meta.json` when present.
    pub seed: Option<u64>,
    /// The plant, from the dataset's `.meta.json` when present.
    pub plant: Option<String>,
    /// The identification settings.
    pub settings: SettingsSection,
    /// The softctl version that wrote the file.
    pub softctl_version: String,
}

impl Provenance {
    /// The provenance of a record that never was a file (identified in memory): its name
    /// and rows, the settings, no hash (`dataset_sha256` is empty), no seed or plant.
    pub fn in_memory(name: &str, rows: usize, settings: &IdentifySettings) -> Self {
        Self {
            dataset: name.to_owned(),
            dataset_sha256: String::new(),
            rows,
            seed: None,
            plant: None,
            settings: settings.into(),
            softctl_version: env!("CARGO_PKG_VERSION").into(),
        }
    }
}

/// The default controller chosen from the model at identification (version 2):
/// `softctl track`, `serve`, `reproduce` and every other command that runs a controller use
/// it unless gains are given. Chosen by [`crate::analysis::tuning::select_default`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// K_P, 3 × 3, rows (1, in mm of correction per mm of error).
    pub k_p: [[f64; 3]; 3],
    /// K_I, 3 × 3, rows, 1/s.
    pub k_i: [[f64; 3]; 3],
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

/// The default MPC settings chosen (or checked) on the model at identification (version 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcSection {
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

/// A model file, version 2 (version 1 files read into it too: the sections that version 2
/// added are then absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// [`MODEL_VERSION`].
    pub version: u32,
    /// Sample period, s.
    pub dt: f64,
    /// Pressure limit of the actuator, kPa.
    pub p_max: f64,
    /// The chamber count n (version 3; absent: 3).
    #[serde(default = "three")]
    pub channels: usize,
    /// The tip's coordinate count m, 2 or 3 (version 3; absent: 3).
    #[serde(default = "three")]
    pub outputs: usize,
    /// eq. (1)-(5).
    pub static_map: StaticMapSection,
    /// eq. (7)-(11).
    pub residual: ResidualSection,
    /// The literal M = C S_z B S_u⁻¹, m rows of n, mm/kPa.
    pub feedback_map_paper: Vec<Vec<f64>>,
    /// The reachable-workspace half-ellipsoid (Fig. 2), mm.
    pub workspace: WorkspaceSection,
    /// The actuator's rest pose at zero pressure as measured when the data were recorded,
    /// mm (version 2): where trajectories start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest: Option<[f64; 3]>,
    /// The default controller (version 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<ControllerSection>,
    /// The default MPC settings (version 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mpc: Option<MpcSection>,
    /// The structure that predicts (version 3; absent: the paper's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub structure: Option<crate::identify::Structure>,
    /// The Koopman model, for the Koopman structure (version 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub koopman: Option<crate::identify::koopman::KoopmanModel>,
    /// The residual dynamics fitted on the record's transients (version 4; absent for a
    /// record without steps between holds): the stability analysis' second opinion.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transient: Option<TransientSection>,
    /// Fit quality.
    pub report: FitReport,
    /// Training provenance.
    pub provenance: Provenance,
}

fn three() -> usize {
    3
}

/// Checks the `format` and `version` fields before the rest is parsed, so a file of another
/// version gets a version error rather than a confusing field error. `version` is `None`
/// when the field is absent; a reader that finds a field which is not a whole number reports
/// [`ModelError::BadVersion`] itself, with the text found.
pub fn check_header(format: Option<&str>, version: Option<u64>) -> Result<(), ModelError> {
    match format {
        Some(MODEL_FORMAT) => {}
        other => {
            return Err(ModelError::Format {
                found: other.unwrap_or("<missing>").to_owned(),
            });
        }
    }
    match version {
        Some(v) if (OLDEST_MODEL_VERSION as u64..=MODEL_VERSION as u64).contains(&v) => Ok(()),
        Some(found) => Err(ModelError::Version {
            found,
            supported: MODEL_VERSION,
        }),
        None => Err(ModelError::BadVersion {
            found: "no `version` field".into(),
            supported: MODEL_VERSION,
        }),
    }
}

fn shape(field: &'static str, found: usize, expected: usize, what: &str) -> Result<(), ModelError> {
    if found == expected {
        Ok(())
    } else {
        Err(ModelError::Shape {
            field,
            found: format!("{found} {what}"),
            expected: format!("{expected} {what}"),
        })
    }
}

fn finite<'a>(
    field: &'static str,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<(), ModelError> {
    match values.into_iter().find(|v| !v.is_finite()) {
        Some(&v) => Err(ModelError::BadValue {
            field,
            value: v,
            reason: "must be finite",
        }),
        None => Ok(()),
    }
}

fn positive<'a>(
    field: &'static str,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<(), ModelError> {
    match values.into_iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        Some(&v) => Err(ModelError::BadValue {
            field,
            value: v,
            reason: "must be positive",
        }),
        None => Ok(()),
    }
}

impl ModelFile {
    /// Reads a model file's JSON: format and version first, so that a file of another
    /// version gets a version error rather than a confusing field error, then the fields.
    /// The values are checked by [`to_model`](Self::to_model).
    pub fn from_json(text: &str) -> Result<Self, ModelError> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(ModelError::NotJson)?;
        let format = value.get("format").and_then(|v| v.as_str());
        let version = value.get("version");
        // the format first, then the version: a version that is there but is not a whole
        // number (1.5, "1") is named as found rather than as a missing one
        check_header(format, Some(u64::from(MODEL_VERSION)))?;
        if let Some(v) = version.filter(|v| v.as_u64().is_none()) {
            return Err(ModelError::BadVersion {
                found: format!("`version` is {v}"),
                supported: MODEL_VERSION,
            });
        }
        check_header(format, version.and_then(|v| v.as_u64()))?;
        Ok(serde_json::from_value(value)?)
    }

    /// The file as pretty JSON with a final newline, refused if any number is not finite
    /// ([`check_finite`](Self::check_finite)).
    pub fn to_json(&self) -> Result<String, ModelError> {
        self.check_finite()?;
        Ok(serde_json::to_string_pretty(self)? + "\n")
    }

    /// The file of a runtime model, at this build's version.
    pub fn from_model(model: &LearnedModel) -> Self {
        let map = &model.map;
        let res = &model.residual;
        let rest = model.rest;
        let (n, m) = (map.channels().get(), map.outputs());
        let rows = |a: &DMatrix<f64>| -> Vec<Vec<f64>> {
            (0..a.nrows())
                .map(|i| (0..a.ncols()).map(|j| a[(i, j)]).collect())
                .collect()
        };
        Self {
            format: MODEL_FORMAT.into(),
            version: MODEL_VERSION,
            dt: model.dt,
            p_max: model.p_max,
            channels: n,
            outputs: m,
            static_map: StaticMapSection {
                degree: map.basis.degree(),
                p_max: map.p_max,
                lambda: model.provenance.settings.lambda_static,
                exponents: map
                    .basis
                    .exponents()
                    .iter()
                    .map(|e| e[..n].to_vec())
                    .collect(),
                w: rows(&map.w),
                equilibria: model
                    .equilibria
                    .iter()
                    .map(|(p, x)| p.iter().chain(&x.as_slice()[..m]).copied().collect())
                    .collect(),
            },
            residual: ResidualSection::from(res),
            feedback_map_paper: rows(&res.feedback_map_paper()),
            workspace: WorkspaceSection {
                center: model.workspace.center,
                semi_axes: model.workspace.semi_axes,
            },
            rest: Some([rest.x, rest.y, rest.z]),
            controller: model.controller.as_ref().map(ControllerSection::from),
            mpc: model.mpc.as_ref().map(MpcSection::from),
            structure: (model.structure != crate::identify::Structure::Paper)
                .then_some(model.structure),
            koopman: model.koopman.clone(),
            transient: model.transient.as_ref().map(|t| TransientSection {
                settling: t.settling,
                residual: ResidualSection::from(&t.residual),
            }),
            report: model.report.clone(),
            provenance: model.provenance.clone(),
        }
    }

    /// Checks that every number of the file is finite, naming the first field that is not.
    ///
    /// JSON has no NaN or infinity (serde_json writes them as `null`, which no reader takes
    /// back as a number), so a writer calls this before serialising: a model with a
    /// non-finite number is refused, never written.
    ///
    /// ```
    /// # use softctl_core::model::ModelFile;
    /// fn write(file: &ModelFile) -> Result<(), softctl_core::model::ModelError> {
    ///     file.check_finite()?;
    ///     // … serialise …
    ///     Ok(())
    /// }
    /// ```
    pub fn check_finite(&self) -> Result<(), ModelError> {
        finite("dt", [&self.dt])?;
        finite("p_max", [&self.p_max])?;
        let sm = &self.static_map;
        finite("static_map.p_max", [&sm.p_max])?;
        finite("static_map.lambda", [&sm.lambda])?;
        finite("static_map.w", sm.w.iter().flatten())?;
        finite("static_map.equilibria", sm.equilibria.iter().flatten())?;
        self.residual.check_finite(&RESIDUAL)?;
        if let Some(t) = &self.transient {
            finite("transient.settling.seconds", [&t.settling.seconds])?;
            t.residual.check_finite(&TRANSIENT)?;
        }
        finite(
            "feedback_map_paper",
            self.feedback_map_paper.iter().flatten(),
        )?;
        finite(
            "workspace",
            self.workspace
                .center
                .iter()
                .chain(&self.workspace.semi_axes),
        )?;
        let rep = &self.report;
        let rmse = |e: &RmseEntry| [e.x, e.y, e.z, e.total];
        let table: Vec<f64> = rep.static_rmse.values().flat_map(rmse).collect();
        finite("report.static_rmse", &table)?;
        let table: Vec<f64> = rep.static_cv_rmse.values().flat_map(rmse).collect();
        finite("report.static_cv_rmse", &table)?;
        finite("report.rho_a", [&rep.rho_a])?;
        finite("report.eigenvalues", rep.eigenvalues.iter().flatten())?;
        if let Some(h) = &rep.holdout {
            let all: Vec<f64> = [h.static_only, h.one_step, h.open_loop]
                .iter()
                .flat_map(rmse)
                .collect();
            finite("report.holdout", &all)?;
        }
        if let Some(n) = &rep.noise {
            finite("report.noise", [n])?;
        }
        if let Some(h) = &rep.history_selection {
            finite(
                "report.history_selection",
                h.candidates.iter().filter_map(|c| c.1.as_ref()),
            )?;
        }
        if let Some(r) = &self.rest {
            finite("rest", r)?;
        }
        if let Some(k) = &self.koopman {
            finite("koopman.a", k.a.iter())?;
            finite("koopman.b", k.b.iter())?;
            finite(
                "koopman.normalisation",
                k.mu_y.iter().chain(&k.s_y).chain(&k.mu_u).chain(&k.s_u),
            )?;
        }
        if let Some(c) = &self.controller {
            finite("controller.k_p", c.k_p.iter().flatten())?;
            finite("controller.k_i", c.k_i.iter().flatten())?;
            finite("controller.rho", [&c.rho])?;
            finite("controller.gain_margin", c.gain_margin.iter())?;
            finite(
                "controller.predicted_rmse",
                c.predicted_rmse.iter().map(|p| &p.1),
            )?;
        }
        if let Some(m) = &self.mpc {
            finite(
                "mpc",
                [
                    &m.lambda_dp,
                    &m.lambda_ff,
                    &m.rate_limit,
                    &m.observer_gain,
                    &m.rho,
                ],
            )?;
            finite("mpc.predicted_rmse", m.predicted_rmse.iter().map(|p| &p.1))?;
        }
        let st = &self.provenance.settings;
        finite(
            "provenance.settings",
            [&st.lambda_static, &st.lambda_edmd, &st.holdout, &st.p_max],
        )?;
        Ok(())
    }

    /// Checks format, version, every shape and every value, and builds the runtime model.
    pub fn to_model(&self) -> Result<LearnedModel, ModelError> {
        check_header(Some(&self.format), Some(self.version as u64))?;
        positive("dt", [&self.dt])?;
        positive("p_max", [&self.p_max])?;
        let sm = &self.static_map;
        if !(1..=6).contains(&sm.degree) {
            return Err(ModelError::BadValue {
                field: "static_map.degree",
                value: sm.degree as f64,
                reason: "must be 1 to 6",
            });
        }
        positive("static_map.p_max", [&sm.p_max])?;
        let channels = Channels::new(self.channels).map_err(|_| ModelError::BadValue {
            field: "channels",
            value: self.channels as f64,
            reason: "must be 1 to 8",
        })?;
        let outputs = Outputs::new(self.outputs).map_err(|_| ModelError::BadValue {
            field: "outputs",
            value: self.outputs as f64,
            reason: "must be 2 or 3",
        })?;
        let (n, m) = (channels.get(), outputs.get());
        let q = Basis::size(n, sm.degree);
        if q > crate::identify::static_map::MAX_BASIS {
            return Err(ModelError::BadValue {
                field: "static_map.degree",
                value: sm.degree as f64,
                reason: "gives more basis functions than softctl fits for this chamber count",
            });
        }
        let basis = Basis::new(channels, sm.degree);
        shape(
            "static_map.exponents",
            sm.exponents.len(),
            basis.len(),
            "basis functions",
        )?;
        if sm
            .exponents
            .iter()
            .zip(basis.exponents())
            .any(|(a, b)| a.as_slice() != &b[..n])
        {
            return Err(ModelError::Shape {
                field: "static_map.exponents",
                found: "another basis order".into(),
                expected: format!("the graded order of degree {}", sm.degree),
            });
        }
        shape("static_map.w", sm.w.len(), basis.len(), "rows")?;
        for row in &sm.w {
            shape(
                "static_map.w",
                row.len(),
                m,
                "columns (the tip coordinates)",
            )?;
        }
        finite("static_map.w", sm.w.iter().flatten())?;
        for row in &sm.equilibria {
            shape("static_map.equilibria", row.len(), n + m, "columns")?;
        }
        finite("static_map.equilibria", sm.equilibria.iter().flatten())?;
        let residual = self.residual.to_model(&RESIDUAL, n, m)?;
        let transient = match &self.transient {
            Some(t) => {
                if t.residual.history != self.residual.history {
                    return Err(ModelError::Shape {
                        field: "transient.residual.history",
                        found: t.residual.history.to_string(),
                        expected: format!("the residual's {}", self.residual.history),
                    });
                }
                positive("transient.settling.seconds", [&t.settling.seconds])?;
                Some(crate::identify::transient::TransientFit {
                    settling: t.settling,
                    residual: t.residual.to_model(&TRANSIENT, n, m)?,
                })
            }
            None => None,
        };
        shape(
            "feedback_map_paper",
            self.feedback_map_paper.len(),
            m,
            "rows",
        )?;
        for row in &self.feedback_map_paper {
            shape("feedback_map_paper", row.len(), n, "columns")?;
        }
        finite(
            "feedback_map_paper",
            self.feedback_map_paper.iter().flatten(),
        )?;
        let ws = HalfEllipsoid::new(
            Vector3::from(self.workspace.center),
            Vector3::from(self.workspace.semi_axes),
        )
        .map_err(|_| ModelError::BadValue {
            field: "workspace",
            value: self
                .workspace
                .semi_axes
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min),
            reason: "centre must be finite and semi-axes positive",
        })?;
        let w = DMatrix::from_fn(basis.len(), m, |i, j| sm.w[i][j]);
        let map = StaticMap {
            basis,
            w,
            p_max: sm.p_max,
        };
        if self.version >= 2 && self.rest.is_none() {
            return Err(ModelError::Missing { field: "rest" });
        }
        let rest = match self.rest {
            Some(r) => {
                finite("rest", r.iter())?;
                Vector3::from(r)
            }
            None => map.predict(&Pressures::zeros(channels)),
        };
        let controller = match &self.controller {
            Some(c) => {
                finite("controller.k_p", c.k_p.iter().flatten())?;
                finite("controller.k_i", c.k_i.iter().flatten())?;
                Some(DefaultController::from(c))
            }
            None => None,
        };
        if let Some(m) = &self.mpc {
            finite(
                "mpc",
                [m.lambda_dp, m.lambda_ff, m.rate_limit, m.observer_gain].iter(),
            )?;
        }
        Ok(LearnedModel {
            map,
            residual,
            transient,
            workspace: ws,
            dt: self.dt,
            p_max: self.p_max,
            rest,
            controller,
            mpc: self.mpc.as_ref().map(DefaultMpc::from),
            noise: self.report.noise,
            structure: match (self.structure, &self.koopman) {
                (Some(crate::identify::Structure::Auto), _) => {
                    return Err(ModelError::BadValue {
                        field: "structure",
                        value: f64::NAN,
                        reason: "must be `paper` or `koopman` (auto is resolved when identifying)",
                    });
                }
                (Some(crate::identify::Structure::Koopman), None) => {
                    return Err(ModelError::Missing { field: "koopman" });
                }
                (s, _) => s.unwrap_or_default(),
            },
            koopman: match &self.koopman {
                Some(k) if k.channels != channels || k.outputs != outputs => {
                    return Err(ModelError::Shape {
                        field: "koopman",
                        found: format!("{} chambers, {} outputs", k.channels, k.outputs),
                        expected: format!("the file's {n} and {m}"),
                    });
                }
                k => k.clone(),
            },
            equilibria: sm
                .equilibria
                .iter()
                .map(|e| {
                    (
                        Pressures::from_fn(channels, |i| e[i]),
                        Vector3::from_fn(|i, _| if i < m { e[n + i] } else { 0.0 }),
                    )
                })
                .collect(),
            report: self.report.clone(),
            provenance: self.provenance.clone(),
        })
    }
}

fn rows(m: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)]))
}

impl From<&DefaultController> for ControllerSection {
    fn from(c: &DefaultController) -> Self {
        Self {
            k_p: rows(&c.gains.k_p),
            k_i: rows(&c.gains.k_i),
            rho: c.rho,
            gain_margin: c.gain_margin,
            predicted_rmse: c.predicted_rmse.clone(),
            rule: c.rule.clone(),
        }
    }
}

impl From<&ControllerSection> for DefaultController {
    fn from(c: &ControllerSection) -> Self {
        let m = |a: &[[f64; 3]; 3]| nalgebra::Matrix3::from_fn(|i, j| a[i][j]);
        Self {
            gains: Gains {
                k_p: m(&c.k_p),
                k_i: m(&c.k_i),
            },
            rho: c.rho,
            gain_margin: c.gain_margin,
            predicted_rmse: c.predicted_rmse.clone(),
            rule: c.rule.clone(),
        }
    }
}

impl From<&DefaultMpc> for MpcSection {
    fn from(m: &DefaultMpc) -> Self {
        Self {
            horizon: m.horizon,
            lambda_dp: m.lambda_dp,
            lambda_ff: m.lambda_ff,
            rate_limit: m.rate_limit,
            observer_gain: m.observer_gain,
            rho: m.rho,
            predicted_rmse: m.predicted_rmse.clone(),
            rule: m.rule.clone(),
        }
    }
}

impl From<&MpcSection> for DefaultMpc {
    fn from(m: &MpcSection) -> Self {
        Self {
            horizon: m.horizon,
            lambda_dp: m.lambda_dp,
            lambda_ff: m.lambda_ff,
            rate_limit: m.rate_limit,
            observer_gain: m.observer_gain,
            rho: m.rho,
            predicted_rmse: m.predicted_rmse.clone(),
            rule: m.rule.clone(),
        }
    }
}

impl FitReport {
    /// The report of an identification.
    pub fn of(id: &Identification) -> Self {
        let entry = |f: fn(&crate::identify::TableRow) -> Option<Rmse>| {
            id.table
                .iter()
                .filter_map(|r| f(r).map(|v| (r.degree.to_string(), RmseEntry::from(v))))
                .collect()
        };
        Self {
            n_equilibria: id.equilibria.len(),
            static_rmse: entry(|r| Some(r.in_sample)),
            static_cv_rmse: entry(|r| r.cross_validated),
            rho_a: id.rho_a,
            eigenvalues: id.eigenvalues.iter().map(|l| [l.re, l.im]).collect(),
            holdout: id.holdout.map(|h| HoldoutReport {
                rows: id.holdout_rows,
                static_only: h.static_only.into(),
                one_step: h.one_step.into(),
                open_loop: h.open_loop.into(),
            }),
            history_selection: id.history_selection.as_ref().map(HistorySection::from),
            noise: id.noise,
            static_source: Some(id.static_source),
            structure_selection: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small valid model: degree 1, history 0.
    fn small() -> ModelFile {
        let rmse = serde_json::json!({"x": 1.0, "y": 1.0, "z": 1.0, "total": 1.7});
        serde_json::from_value(serde_json::json!({
            "format": "softctl-model", "version": 1, "dt": 0.02, "p_max": 241.0,
            "static_map": {"degree": 1, "p_max": 241.0, "lambda": 1e-4,
                "exponents": [[0,0,0],[1,0,0],[0,1,0],[0,0,1]],
                "w": [[0.0,0.0,200.0],[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]},
            "residual": {"history": 0, "lambda": 1e-4, "n_snapshots": 10,
                "a": [[0.5,0.0,0.0],[0.0,0.5,0.0],[0.0,0.0,0.5]],
                "b": [[0.1,0.0,0.0],[0.0,0.1,0.0],[0.0,0.0,0.1]],
                "mu_z": [0.0,0.0,0.0], "mu_z_next": [0.0,0.0,0.0], "s_z": [1.0,1.0,1.0],
                "mu_u": [100.0,100.0,100.0], "s_u": [50.0,50.0,50.0]},
            "feedback_map_paper": [[0.1,0.0,0.0],[0.0,0.1,0.0],[0.0,0.0,0.1]],
            "workspace": {"center": [0.0,0.0,190.0], "semi_axes": [50.0,50.0,30.0]},
            "report": {"n_equilibria": 20, "static_rmse": {"1": rmse},
                "static_cv_rmse": {"1": rmse}, "rho_a": 0.5,
                "eigenvalues": [[0.5,0.0],[0.5,0.0],[0.5,0.0]],
                "holdout": {"rows": 10, "static_only": rmse, "one_step": rmse, "open_loop": rmse}},
            "provenance": {"dataset": "d.csv", "dataset_sha256": "00", "rows": 100,
                "seed": null, "plant": null, "settings": IdentifySettings::default(),
                "softctl_version": "0"}
        }))
        .unwrap()
    }

    #[test]
    fn the_writer_check_names_every_non_finite_field() {
        let ok = small();
        ok.check_finite().unwrap();
        ok.to_model().unwrap();
        type Spoil = fn(&mut ModelFile);
        let cases: [(&str, Spoil); 6] = [
            ("static_map.w", |m| m.static_map.w[2][1] = f64::NAN),
            ("residual.a", |m| m.residual.a[1][2] = f64::INFINITY),
            ("residual.mu_z_next", |m| m.residual.mu_z_next[0] = f64::NAN),
            ("report.rho_a", |m| m.report.rho_a = f64::NAN),
            ("report.holdout", |m| {
                if let Some(h) = &mut m.report.holdout {
                    h.open_loop.total = f64::INFINITY;
                }
            }),
            ("report.static_cv_rmse", |m| {
                if let Some(e) = m.report.static_cv_rmse.get_mut("1") {
                    e.y = f64::NEG_INFINITY;
                }
            }),
        ];
        for (field, spoil) in cases {
            let mut m = small();
            spoil(&mut m);
            let e = m.check_finite().unwrap_err();
            assert!(
                matches!(e, ModelError::BadValue { field: f, .. } if f == field),
                "{field}: {e}"
            );
            assert!(e.to_string().contains("must be finite"), "{e}");
        }
    }

    #[test]
    fn the_transient_fit_round_trips_and_is_checked_under_its_own_names() {
        let mut file = small();
        file.version = MODEL_VERSION;
        file.rest = Some([0.0, 0.0, 190.0]);
        let mut residual = file.residual.clone();
        residual.a[0][0] = 0.7; // a fit of its own
        file.transient = Some(TransientSection {
            settling: crate::identify::transient::Settling {
                periods: 25,
                seconds: 0.5,
                steps: 80,
            },
            residual,
        });
        let model = file.to_model().unwrap();
        let t = model.transient.as_ref().expect("read");
        assert_eq!(t.settling.periods, 25);
        assert!((t.residual.a[(0, 0)] - 0.7).abs() < 1e-15);
        assert!((model.residual.a[(0, 0)] - 0.5).abs() < 1e-15);
        // written back: the same section, the same text
        let again = ModelFile::from_model(&model);
        assert_eq!(again.transient, file.transient);
        let text = again.to_json().unwrap();
        assert_eq!(
            ModelFile::from_json(&text).unwrap().to_json().unwrap(),
            text
        );
        // its errors name its own fields
        let mut bad = file.clone();
        bad.transient.as_mut().unwrap().residual.b[1].pop();
        let e = bad.to_model().unwrap_err().to_string();
        assert!(e.contains("transient.residual.b"), "{e}");
        let mut bad = file.clone();
        bad.transient.as_mut().unwrap().residual.s_u[0] = f64::NAN;
        let e = bad.check_finite().unwrap_err().to_string();
        assert!(e.contains("transient.residual.s_u"), "{e}");
        let mut bad = file.clone();
        bad.transient.as_mut().unwrap().residual.history = 1;
        let e = bad.to_model().unwrap_err().to_string();
        assert!(e.contains("transient.residual.history"), "{e}");
        // a file without one reads without one
        file.transient = None;
        assert!(file.to_model().unwrap().transient.is_none());
    }

    #[test]
    fn header_check_names_format_and_version() {
        assert!(check_header(Some("softctl-model"), Some(1)).is_ok());
        assert!(matches!(
            check_header(Some("x"), Some(1)),
            Err(ModelError::Format { found }) if found == "x"
        ));
        assert_eq!(
            check_header(Some("softctl-model"), Some(7))
                .unwrap_err()
                .to_string(),
            "model file version 7 is not supported (this softctl reads versions 1 to 4); re-run `softctl identify`"
        );
        assert!(matches!(
            check_header(None, None),
            Err(ModelError::Format { .. })
        ));
        assert_eq!(
            check_header(Some("softctl-model"), None)
                .unwrap_err()
                .to_string(),
            "model file has no usable version (no `version` field; this softctl reads versions 1 to 4); re-run `softctl identify`"
        );
    }
}
