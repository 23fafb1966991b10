//! Identification, end to end (Section III-A and III-B of Kumar & Barth): staircase record
//! → equilibria → static map W (eq. 1-5, Table I) → residuals → EDMDc A, B (eq. 7-11) →
//! literal M → workspace half-ellipsoid (Fig. 2), with held-out prediction errors.

use std::ops::Range;

use nalgebra::{Complex, DMatrix};
use serde::{Deserialize, Serialize};

use crate::identify::dataset::Dataset;
use crate::identify::dataset::Sample;
use crate::identify::residual::{
    MAX_HISTORY, PredictionErrors, ResidualError, ResidualModel, fit_residual_model_on,
    multi_step_rmse, residuals,
};
use crate::identify::static_map::{
    Equilibrium, Rmse, StaticMap, StaticMapError, cross_validated_rmse, equilibria, fit_static_map,
    static_rmse,
};
use crate::reference::workspace::{HalfEllipsoid, WorkspaceError, fit_half_ellipsoid};

/// Settings of an identification (docs/conventions.md defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentifySettings {
    /// Degree d of the static map's basis (paper: 2).
    pub degree: usize,
    /// Residual history t_r: a number fixes it (the paper's is 2); `None` chooses it from
    /// the data by cross-validated multi-step prediction ([`select_history`]).
    pub history: Option<usize>,
    /// Ridge λ of the static map, in the scaled basis (paper: 1e-4).
    pub lambda_static: f64,
    /// Ridge λ of EDMDc, in normalised coordinates (paper: 1e-4).
    pub lambda_edmd: f64,
    /// Fraction of the record, at its end, held out to measure prediction errors; the
    /// returned model is fitted on the whole record regardless. 0 disables.
    pub holdout: f64,
    /// Folds of the static map's cross-validated RMSE.
    pub folds: usize,
    /// Pressure scale P_max of the basis, kPa.
    pub p_max: f64,
}

impl Default for IdentifySettings {
    fn default() -> Self {
        Self {
            degree: 2,
            history: None,
            lambda_static: 1e-4,
            lambda_edmd: 1e-4,
            holdout: 0.2,
            folds: 5,
            p_max: crate::P_MAX_KPA,
        }
    }
}

/// Why identification failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// The static map could not be fitted.
    #[error("static map: {0}")]
    StaticMap(#[from] StaticMapError),
    /// The residual model could not be fitted.
    #[error("residual model: {0}")]
    Residual(#[from] ResidualError),
    /// The workspace could not be fitted.
    #[error("workspace: {0}")]
    Workspace(#[from] WorkspaceError),
    /// The head of the record kept for the hold-out check cannot be identified on its own
    /// (the model of the whole record could be): too few holds before the split.
    #[error(
        "hold-out check (model refitted on the first {rows} of {total} rows; holdout = {fraction}, 0 skips the check): {source}"
    )]
    Holdout {
        /// Rows of the head.
        rows: usize,
        /// Rows of the record.
        total: usize,
        /// The hold-out fraction.
        fraction: f64,
        /// Why the head could not be identified.
        #[source]
        source: Box<IdentifyError>,
    },
    /// An episode too short for the residual history.
    #[error(
        "{file} lines {}-{}: episode `{episode}` has {samples} samples, fewer than the {} a residual history of {history} needs",
        lines.0,
        lines.1,
        history + 2
    )]
    ShortEpisode {
        /// The episode's label.
        episode: String,
        /// Its file.
        file: String,
        /// Its first and last lines.
        lines: (usize, usize),
        /// Its samples.
        samples: usize,
        /// The history t_r.
        history: usize,
    },
    /// A setting out of range.
    #[error("setting `{name}` = {value} is invalid: {reason}")]
    BadSetting {
        /// Name of the setting.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
}

/// One row of Table I.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableRow {
    /// Degree d.
    pub degree: usize,
    /// In-sample RMSE (the paper's Table I), mm.
    pub in_sample: Rmse,
    /// k-fold cross-validated RMSE, mm (`None` if too few equilibria for the folds).
    pub cross_validated: Option<Rmse>,
}

/// Everything identification produces.
#[derive(Debug, Clone)]
pub struct Identification {
    /// The static map of the chosen degree.
    pub map: StaticMap,
    /// The residual model.
    pub residual: ResidualModel,
    /// The reachable-workspace half-ellipsoid.
    pub workspace: HalfEllipsoid,
    /// The equilibria used.
    pub equilibria: Vec<Equilibrium>,
    /// Table I for d = 1-4 (degrees the equilibria cannot support are left out).
    pub table: Vec<TableRow>,
    /// Eigenvalues of A.
    pub eigenvalues: Vec<Complex<f64>>,
    /// ρ(A).
    pub rho_a: f64,
    /// The literal M = C S_z B S_u⁻¹, mm/kPa (m × n).
    pub m_paper: DMatrix<f64>,
    /// Where the static map's points came from.
    pub static_source: StaticSource,
    /// Prediction errors on the held-out end of the record, of a model fitted on the rest.
    pub holdout: Option<PredictionErrors>,
    /// Rows in the hold-out.
    pub holdout_rows: usize,
    /// How the residual history was chosen (`None` when it was given).
    pub history_selection: Option<HistorySelection>,
    /// RMS of the tip measurement noise, mm ([`measurement_noise`]).
    pub noise: Option<f64>,
    /// The residual dynamics fitted on the transients only, the stability analysis' second
    /// opinion (`None` for a record without steps between holds).
    pub transient: Option<crate::identify::transient::TransientFit>,
}

/// Where the static map's equilibria came from (item 3 of the identification: a record
/// without holds has none).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StaticSource {
    /// The holds of a staircase: each hold's settled tip (the paper's).
    Holds,
    /// A record without enough holds (ramps, random steps, chirps): every sample whose
    /// command changed by at most [`QUASI_STATIC_RATE`] of P_max per second over the last
    /// [`QUASI_STATIC_WINDOW`] s, an equilibrium of its own.
    QuasiStatic,
    /// Too few quasi-static samples either: every sample with a tip. The map then fits the
    /// mean response along the record, lag included; the residual model carries the rest.
    AllSamples,
}

impl StaticSource {
    /// In words, for a report.
    pub fn describe(self) -> &'static str {
        match self {
            StaticSource::Holds => "the holds' settled tips",
            StaticSource::QuasiStatic => "the quasi-static samples (the record has too few holds)",
            StaticSource::AllSamples => {
                "every sample (the record has too few holds and too few quasi-static samples)"
            }
        }
    }
}

/// Largest command rate of a quasi-static sample, as a fraction of P_max per second.
pub const QUASI_STATIC_RATE: f64 = 0.05;

/// The window over which a quasi-static sample's command must have been slow, s.
pub const QUASI_STATIC_WINDOW: f64 = 0.5;

/// The equilibria of a record, episode by episode, and where they came from: the holds
/// when there are enough for a map of `degree` (one more than its basis, as
/// [`fit_static_map`] needs), else the quasi-static samples (when there are four times
/// the basis), else every sample.
pub fn static_points(
    data: &Dataset,
    range: Range<usize>,
    degree: usize,
    p_max: f64,
) -> (Vec<Equilibrium>, StaticSource) {
    static_points_on(data, &within_episodes(data, range), degree, p_max)
}

/// [`static_points`] on several stretches of the record (each within one episode).
pub fn static_points_on(
    data: &Dataset,
    parts: &[Range<usize>],
    degree: usize,
    p_max: f64,
) -> (Vec<Equilibrium>, StaticSource) {
    let mut eq = Vec::new();
    for r in parts {
        for mut e in equilibria(&data.samples[r.clone()], data.dt) {
            e.first_row += r.start;
            eq.push(e);
        }
    }
    let q = crate::identify::static_map::Basis::size(data.layout.channels.get(), degree);
    // a record that is mostly holds (a staircase) is fitted on its holds however few:
    // its samples between holds are transients, not equilibria
    let min_hold = (crate::identify::static_map::MIN_HOLD / data.dt).round() as usize;
    let held: usize = parts
        .iter()
        .map(|r| {
            let s = &data.samples[r.clone()];
            let mut held = 0;
            let mut start = 0;
            for k in 1..=s.len() {
                if k == s.len() || s[k].command != s[start].command {
                    if k - start >= min_hold {
                        held += k - start;
                    }
                    start = k;
                }
            }
            held
        })
        .sum();
    let total: usize = parts.iter().map(|r| r.len()).sum();
    if eq.len() > q || 2 * held >= total {
        return (eq, StaticSource::Holds);
    }
    let window = (QUASI_STATIC_WINDOW / data.dt).round().max(1.0) as usize;
    let limit = QUASI_STATIC_RATE * p_max * QUASI_STATIC_WINDOW;
    let point = |k: usize| {
        let s = &data.samples[k];
        s.tip.map(|tip| Equilibrium {
            command: s.command,
            tip,
            first_row: k,
            samples: 1,
        })
    };
    let mut quasi = Vec::new();
    for r in parts {
        for k in r.start + window..r.end {
            let moved = (data.samples[k].command - data.samples[k - window].command).amax();
            let steady = (k - window..k)
                .all(|j| (data.samples[j + 1].command - data.samples[j].command).amax() <= limit);
            if moved <= limit && steady {
                quasi.extend(point(k));
            }
        }
    }
    if quasi.len() > 4 * q {
        return (quasi, StaticSource::QuasiStatic);
    }
    let all = parts
        .iter()
        .flat_map(|r| r.clone())
        .filter_map(point)
        .collect();
    (all, StaticSource::AllSamples)
}

/// `range` cut at the episode boundaries of `data`: the stretches of it that lie within
/// one episode each, so that no hold, snapshot pair or fold spans two recordings.
pub fn within_episodes(data: &Dataset, range: Range<usize>) -> Vec<Range<usize>> {
    data.episodes
        .iter()
        .map(|e| e.samples.start.max(range.start)..e.samples.end.min(range.end))
        .filter(|r| r.start < r.end)
        .collect()
}

/// RMS (Euclidean) of the tip measurement noise of a record, mm: from the second
/// differences `Δ²p_k = p_k − 2p_{k−1} + p_{k−2}` of measured tips inside holds (the same
/// command for the three rows, at least 1 s into the hold, so the tip is settled), as
/// `σ² = E‖Δ²p‖² / 6` (white noise has var(Δ²) = 6σ²; a settled tip has almost none).
/// `None` without 100 such triples.
pub fn measurement_noise(samples: &[Sample], dt: f64) -> Option<f64> {
    let settle = (1.0 / dt).round() as usize;
    let (mut sum, mut n, mut run) = (0.0, 0usize, 0usize);
    for k in 0..samples.len() {
        if k > 0 && samples[k].command == samples[k - 1].command {
            run += 1;
        } else {
            run = 0;
        }
        if run < settle.max(2) {
            continue;
        }
        if let (Some(a), Some(b), Some(c)) =
            (samples[k].tip, samples[k - 1].tip, samples[k - 2].tip)
        {
            sum += (a - 2.0 * b + c).norm_squared() / 6.0;
            n += 1;
        }
    }
    (n >= 100).then(|| (sum / n as f64).sqrt())
}

/// How [`select_history`] chose the residual history t_r: every candidate's
/// cross-validated multi-step prediction error and the rule that picked one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistorySelection {
    /// The history chosen.
    pub chosen: usize,
    /// Prediction horizon, periods.
    pub horizon: usize,
    /// Contiguous folds of the record.
    pub folds: usize,
    /// Per candidate t_r, the total tip RMSE of its `horizon`-step predictions on the
    /// held-out folds, mm (`None`: the candidate could not be fitted on every fold).
    pub candidates: Vec<(usize, Option<f64>)>,
    /// The rule, in words.
    pub rule: String,
}

/// Relative slack of the history rule: the smallest t_r within this fraction of the best
/// cross-validated error is chosen. It is 0 — the best is chosen — because a slack of 2 %
/// picked t_r = 3 on the zoo's slow-valve plant, whose stability prediction then erred on
/// the unsafe side (docs/stability.md, the validation on the plant zoo).
pub const HISTORY_SLACK: f64 = 0.0;

/// Chooses the residual history t_r from the data (the paper's fixed t_r = 2 sees
/// too little of a longer delay). The record is cut into `folds` contiguous blocks (and
/// every block at the record's episode boundaries); for every candidate t_r in `0..=max`,
/// the residual model (eq. 9-11) is fitted on all blocks but one and scored on the one left
/// out by its `horizon`-step-ahead prediction of the tip as the controller's loop sees it
/// ([`multi_step_rmse`]); the score is the RMS over the folds. The smallest t_r whose score
/// is within [`HISTORY_SLACK`] of the best is chosen.
#[allow(clippy::too_many_arguments)]
pub fn select_history(
    data: &Dataset,
    r: &[Option<nalgebra::Vector3<f64>>],
    map: &StaticMap,
    max: usize,
    horizon: usize,
    folds: usize,
    lambda: f64,
) -> Result<HistorySelection, IdentifyError> {
    let samples = &data.samples;
    let outputs = data.layout.outputs;
    let n = samples.len();
    let folds = folds.clamp(2, 20);
    let blocks: Vec<Vec<Range<usize>>> = (0..folds)
        .map(|i| within_episodes(data, i * n / folds..(i + 1) * n / folds))
        .collect();
    let stride = (horizon / 2).max(1);
    let mut candidates = Vec::new();
    let mut first_error: Option<ResidualError> = None;
    for h in 0..=max.min(MAX_HISTORY) {
        let mut sum = 0.0;
        let mut ok = true;
        for (i, test) in blocks.iter().enumerate() {
            let train: Vec<_> = blocks
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .flat_map(|(_, b)| b.iter().cloned())
                .collect();
            let score = match fit_residual_model_on(samples, r, &train, h, lambda, outputs) {
                Ok(m) => pooled(test.iter().filter_map(|t| {
                    multi_step_rmse(samples, r, map, &m, t.clone(), horizon, stride)
                        .map(|e| (e, t.len()))
                }))
                .filter(|e| e.is_finite()),
                Err(e) => {
                    first_error.get_or_insert(e);
                    None
                }
            };
            match score {
                Some(e) => sum += e * e,
                None => {
                    ok = false;
                    break;
                }
            }
        }
        candidates.push((h, ok.then(|| (sum / folds as f64).sqrt())));
    }
    let best = candidates
        .iter()
        .filter_map(|c| c.1)
        .fold(f64::INFINITY, f64::min);
    if !best.is_finite() {
        // no candidate could be fitted on every fold: the first reason why
        return Err(IdentifyError::Residual(first_error.unwrap_or(
            ResidualError::TooFewSnapshots {
                found: 0,
                needed: 1,
                history: 0,
            },
        )));
    }
    let chosen = candidates
        .iter()
        .find(|c| c.1.is_some_and(|e| e <= best * (1.0 + HISTORY_SLACK)))
        .map_or(0, |c| c.0);
    Ok(HistorySelection {
        chosen,
        horizon,
        folds,
        candidates,
        rule: if HISTORY_SLACK > 0.0 {
            format!(
                "the smallest t_r whose {folds}-fold cross-validated {horizon}-step tip prediction RMSE is within {:.0} % of the best ({best:.3} mm)",
                100.0 * HISTORY_SLACK
            )
        } else {
            format!(
                "the t_r of the least {folds}-fold cross-validated {horizon}-step tip prediction RMSE ({best:.3} mm)"
            )
        },
    })
}

/// The total RMSE over several stretches, each weighted by its length (`None` for none).
fn pooled(parts: impl Iterator<Item = (Rmse, usize)>) -> Option<f64> {
    let (mut se, mut w) = (0.0, 0usize);
    for (e, len) in parts {
        se += e.total * e.total * len as f64;
        w += len;
    }
    (w > 0).then(|| (se / w as f64).sqrt())
}

fn check(
    name: &'static str,
    value: f64,
    ok: bool,
    reason: &'static str,
) -> Result<(), IdentifyError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(IdentifyError::BadSetting {
            name,
            value,
            reason,
        })
    }
}

/// Identifies the model of the paper from a record: n chambers and m tip coordinates as
/// its [`Layout`](crate::identify::dataset::Layout) says, its episodes apart.
pub fn identify(data: &Dataset, s: &IdentifySettings) -> Result<Identification, IdentifyError> {
    check(
        "degree",
        s.degree as f64,
        (1..=6).contains(&s.degree),
        "must be 1 to 6",
    )?;
    if let Some(h) = s.history {
        check(
            "history",
            h as f64,
            h <= MAX_HISTORY,
            "must be 0 to 24 (the residual history t_r, in periods)",
        )?;
    }
    check(
        "holdout",
        s.holdout,
        (0.0..0.9).contains(&s.holdout),
        "must be in [0, 0.9)",
    )?;
    check("folds", s.folds as f64, s.folds >= 2, "must be at least 2")?;
    if !(s.lambda_edmd.is_finite() && s.lambda_edmd >= 0.0) {
        return Err(ResidualError::BadLambda(s.lambda_edmd).into());
    }
    check("p_max", s.p_max, s.p_max > 0.0, "must be positive")?;
    let samples = &data.samples;
    let outputs = data.layout.outputs;
    let all = 0..samples.len();
    let (eq, static_source) = static_points(data, all.clone(), s.degree, s.p_max);
    let map = fit_static_map(&eq, s.degree, s.lambda_static, s.p_max, outputs)?;
    let mut table = Vec::new();
    for d in 1..=4 {
        match fit_static_map(&eq, d, s.lambda_static, s.p_max, outputs) {
            Ok(m) => table.push(TableRow {
                degree: d,
                in_sample: static_rmse(&m, &eq),
                cross_validated: cross_validated_rmse(
                    &eq,
                    d,
                    s.lambda_static,
                    s.p_max,
                    outputs,
                    s.folds,
                )
                .ok(),
            }),
            // a row of Table I the data cannot support is left out; only the degree asked
            // for must fit (it did, above)
            Err(
                StaticMapError::TooFewEquilibria { .. }
                | StaticMapError::BasisTooLarge { .. }
                | StaticMapError::RankDeficient { .. },
            ) if d != s.degree => {}
            Err(e) => return Err(e.into()),
        }
    }
    let r = residuals(samples, &map);
    let (history, history_selection) = match s.history {
        Some(h) => (h, None),
        None => {
            let sel = select_history(
                data,
                &r,
                &map,
                auto_history_max(data.dt),
                history_horizon(data.dt),
                5,
                s.lambda_edmd,
            )?;
            (sel.chosen, Some(sel))
        }
    };
    if let Some(e) = data.episodes.iter().find(|e| e.samples.len() < history + 2) {
        return Err(IdentifyError::ShortEpisode {
            episode: e.label.clone(),
            file: e.file.clone(),
            lines: e.lines,
            samples: e.samples.len(),
            history,
        });
    }
    let parts = within_episodes(data, all.clone());
    let residual = fit_residual_model_on(samples, &r, &parts, history, s.lambda_edmd, outputs)?;
    let transient = crate::identify::transient::settling_time(data).and_then(|settling| {
        let since = crate::identify::transient::since_change(data);
        crate::identify::residual::fit_residual_model_where(
            samples,
            &r,
            &parts,
            history,
            s.lambda_edmd,
            outputs,
            &|k| since[k] < settling.periods,
        )
        .ok()
        .map(|residual| crate::identify::transient::TransientFit { settling, residual })
    });
    let workspace = fit_workspace(&eq, outputs)?;
    // held-out prediction: refit everything on the head of the record, test on its tail
    let split = holdout_split(data, s.holdout);
    let (holdout, holdout_rows) = if s.holdout > 0.0 && split + 2 < samples.len() {
        let in_head = |e: IdentifyError| IdentifyError::Holdout {
            rows: split,
            total: samples.len(),
            fraction: s.holdout,
            source: Box::new(e),
        };
        let (eq_head, _) = static_points(data, 0..split, s.degree, s.p_max);
        let map_head = fit_static_map(&eq_head, s.degree, s.lambda_static, s.p_max, outputs)
            .map_err(|e| in_head(e.into()))?;
        let r_head = residuals(samples, &map_head);
        let head = within_episodes(data, 0..split);
        let model_head =
            fit_residual_model_on(samples, &r_head, &head, history, s.lambda_edmd, outputs)
                .map_err(|e| in_head(e.into()))?;
        let tail = within_episodes(data, split..samples.len());
        (
            Some(crate::identify::residual::pooled_prediction_errors(
                samples,
                &map_head,
                &model_head,
                &tail,
            )),
            samples.len() - split,
        )
    } else {
        (None, 0)
    };
    let eigenvalues = residual.eigenvalues()?;
    Ok(Identification {
        rho_a: eigenvalues.iter().map(|l| l.norm()).fold(0.0, f64::max),
        m_paper: residual.feedback_map_paper(),
        static_source,
        eigenvalues,
        map,
        residual,
        workspace,
        equilibria: eq,
        table,
        holdout,
        holdout_rows,
        history_selection,
        noise: measurement_noise(samples, data.dt),
        transient,
    })
}

/// The first held-out row: with several episodes, the last ⌈holdout · E⌉ of them (at
/// least one, never all) are held out whole; a single recording keeps its tail.
fn holdout_split(data: &Dataset, holdout: f64) -> usize {
    let e = data.episodes.len();
    if e >= 2 {
        let held = ((holdout * e as f64).ceil() as usize).clamp(1, e - 1);
        data.episodes[e - held].samples.start
    } else {
        ((data.samples.len() as f64) * (1.0 - holdout)).round() as usize
    }
}

/// The workspace of the equilibria's tips: the half-ellipsoid of Fig. 2 for a tip in
/// space, the covering ellipse in the plane for a planar one
/// ([`fit_planar_workspace`](crate::reference::workspace::fit_planar_workspace)).
fn fit_workspace(
    eq: &[Equilibrium],
    outputs: crate::chambers::Outputs,
) -> Result<HalfEllipsoid, IdentifyError> {
    let tips: Vec<_> = eq.iter().map(|e| e.tip).collect();
    Ok(if outputs.get() == 2 {
        crate::reference::workspace::fit_planar_workspace(&tips)?
    } else {
        fit_half_ellipsoid(&tips)?
    })
}

/// The longest history [`identify`] tries: 0.2 s of record (10 periods at 50 Hz), at least
/// 2 and at most [`MAX_HISTORY`].
pub fn auto_history_max(dt: f64) -> usize {
    ((0.2 / dt).round() as usize).clamp(2, MAX_HISTORY)
}

/// The prediction horizon of [`select_history`] in [`identify`]: 0.5 s of record, the
/// time scale on which a tracking loop's stability is decided.
pub fn history_horizon(dt: f64) -> usize {
    ((0.5 / dt).round() as usize).max(2)
}

/// The model structure of an identification (docs/identification.md, "Two structures").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Structure {
    /// The paper's: the static map W (eq. 1-5) plus the EDMDc residual model (eq. 7-11).
    #[default]
    Paper,
    /// A direct EDMDc on delay-embedded outputs and inputs with a polynomial lift, after
    /// Bruder et al. ([`crate::identify::koopman`]): it predicts; the controllers, the
    /// stability analysis and the default gains still use the paper's parts of the model.
    Koopman,
    /// The one of the two with the lower cross-validated open-loop prediction error over
    /// held-out episodes ([`select_structure`]).
    Auto,
}

/// How [`select_structure`] chose: each structure's cross-validated open-loop RMSE.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StructureSelection {
    /// The structure chosen (never `Auto`).
    pub chosen: Structure,
    /// Folds: held-out episodes (or, for one recording, contiguous blocks).
    pub folds: usize,
    /// Whether the folds are whole episodes.
    pub by_episode: bool,
    /// The paper structure's pooled open-loop RMSE on the held-out folds, mm (`None`: it
    /// could not be fitted on every fold).
    pub paper: Option<f64>,
    /// The Koopman structure's, mm.
    pub koopman: Option<f64>,
}

/// Chooses the structure by cross-validated open-loop prediction: the episodes are dealt
/// round-robin into `min(E, 5)` folds (a record of one episode is cut into 5 contiguous
/// blocks); each fold is predicted open loop (from its first measured state, with its
/// commands only) by each structure fitted on the other folds, and the errors are pooled
/// over all predicted samples. The lower wins; a tie goes to the paper's.
pub fn select_structure(
    data: &Dataset,
    s: &IdentifySettings,
    history: usize,
    koopman: &crate::identify::koopman::KoopmanSettings,
) -> Result<StructureSelection, IdentifyError> {
    let e = data.episodes.len();
    let (folds, by_episode): (Vec<Vec<Range<usize>>>, bool) = if e >= 2 {
        let k = e.min(5);
        let mut f = vec![Vec::new(); k];
        for (i, ep) in data.episodes.iter().enumerate() {
            f[i % k].push(ep.samples.clone());
        }
        (f, true)
    } else {
        let n = data.samples.len();
        (
            (0..5)
                .map(|i| within_episodes(data, i * n / 5..(i + 1) * n / 5))
                .collect(),
            false,
        )
    };
    let outputs = data.layout.outputs;
    let (mut paper, mut koop) = ((0.0, 0usize, true), (0.0, 0usize, true));
    for (i, test) in folds.iter().enumerate() {
        let train: Vec<Range<usize>> = folds
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .flat_map(|(_, f)| f.iter().cloned())
            .collect();
        let paper_fit = (|| -> Result<PredictionErrors, IdentifyError> {
            let (eq, _) = static_points_on(data, &train, s.degree, s.p_max);
            let map = fit_static_map(&eq, s.degree, s.lambda_static, s.p_max, outputs)?;
            let r = residuals(&data.samples, &map);
            let model =
                fit_residual_model_on(&data.samples, &r, &train, history, s.lambda_edmd, outputs)?;
            Ok(crate::identify::residual::pooled_prediction_errors(
                &data.samples,
                &map,
                &model,
                test,
            ))
        })();
        add(&mut paper, paper_fit.ok());
        let koopman_fit =
            crate::identify::koopman::fit_koopman(&data.samples, &train, outputs, koopman)
                .ok()
                .map(|m| m.prediction_errors(&data.samples, test));
        add(&mut koop, koopman_fit);
    }
    let score = |(se, n, ok): (f64, usize, bool)| (ok && n > 0).then(|| (se / n as f64).sqrt());
    let (paper, koopman) = (score(paper), score(koop));
    let chosen = match (paper, koopman) {
        (Some(p), Some(k)) if k < p => Structure::Koopman,
        (None, Some(_)) => Structure::Koopman,
        _ => Structure::Paper,
    };
    Ok(StructureSelection {
        chosen,
        folds: folds.len(),
        by_episode,
        paper,
        koopman,
    })
}

/// Adds a fold's open-loop errors to a pooled (Σ e², samples, every fold fitted) score.
fn add(acc: &mut (f64, usize, bool), e: Option<PredictionErrors>) {
    match e {
        Some(e) if e.samples > 0 && e.open_loop.total.is_finite() => {
            acc.0 += e.open_loop.total * e.open_loop.total * e.samples as f64;
            acc.1 += e.samples;
        }
        _ => acc.2 = false,
    }
}
