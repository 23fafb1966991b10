//! `softctl identify`: the static map, the EDMDc residual model and the workspace from a
//! staircase dataset (Section III-A, III-B, Table I, Fig. 2), written as a model file.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::Vector3;
use serde_json::json;
use softctl_core::analysis::tuning::{SelectError, default_settings, select_default};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::{Identification, IdentifySettings, Structure, identify};
use softctl_core::model::{LearnedModel, ModelFile, Provenance, RecordInfo};

use crate::collect::meta_path;
use crate::model_io::{read_dataset, sha256_hex, write_model};
use crate::observe::Observer;

/// Arguments of `softctl identify`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct IdentifySpec {
    /// Dataset CSV (docs/datasets.md): a staircase record, or any record of the
    /// header-defined layout. Give `--data` again for more files: each file's episodes are
    /// its own, all files must share the chamber count, the tip dimension and the period,
    /// and the last episodes are held out as with one file.
    #[cfg_attr(feature = "clap", arg(long, required = true))]
    pub data: Vec<PathBuf>,
    /// Model file to write.
    #[cfg_attr(feature = "clap", arg(long))]
    pub out: PathBuf,
    /// Degree d of the static map (1-6; paper: 2).
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 2))]
    pub degree: usize,
    /// Residual history t_r: `auto` (default) chooses it from the data by cross-validated
    /// multi-step prediction (docs/identification.md); a number 0-24 fixes it (the paper's
    /// is 2).
    #[cfg_attr(feature = "clap", arg(long, default_value = "auto"))]
    pub history: HistoryArg,
    /// Ridge λ of the static map (scaled basis).
    #[cfg_attr(
        feature = "clap",
        arg(long, default_value_t = 1e-4, allow_negative_numbers = true)
    )]
    pub lambda: f64,
    /// Ridge λ of EDMDc (normalised coordinates).
    #[cfg_attr(
        feature = "clap",
        arg(long, default_value_t = 1e-4, allow_negative_numbers = true)
    )]
    pub edmd_lambda: f64,
    /// Fraction of the record, at its end, used to measure prediction errors (0: none).
    #[cfg_attr(
        feature = "clap",
        arg(long, default_value_t = 0.2, allow_negative_numbers = true)
    )]
    pub holdout: f64,
    /// Folds of the cross-validated static-map RMSE.
    #[cfg_attr(feature = "clap", arg(long, default_value_t = 5))]
    pub folds: usize,
    /// Print one JSON summary on stdout instead of the table.
    #[cfg_attr(feature = "clap", arg(long))]
    pub json: bool,
    /// The model structure: `paper` (static map + EDMDc residual, Kumar & Barth), `koopman`
    /// (direct EDMDc on delay-embedded outputs and inputs with a polynomial lift, Bruder et
    /// al.; it predicts, the controllers use the paper's parts), or `auto` (the one with
    /// the lower cross-validated open-loop prediction error over held-out episodes).
    #[cfg_attr(feature = "clap", arg(long, value_enum, default_value = "paper"))]
    pub structure: StructureArg,
    /// Input range and unit of the pressure columns: the P_max the basis scales by
    /// (default: the sidecar's `p_max`, else 241 kPa). Any unit works if it is used
    /// throughout (Bruder et al.'s inputs are in [0, 7]).
    #[cfg_attr(feature = "clap", arg(long, value_name = "P_MAX"))]
    pub p_max: Option<f64>,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`IdentifySpec { field: …, ..Default::default() }`).
impl Default for IdentifySpec {
    fn default() -> Self {
        Self {
            data: Vec::new(),
            out: PathBuf::new(),
            degree: 2,
            history: HistoryArg::Auto,
            lambda: 1e-4,
            edmd_lambda: 1e-4,
            holdout: 0.2,
            folds: 5,
            json: false,
            structure: StructureArg::Paper,
            p_max: None,
        }
    }
}

/// `--history`: `auto` or a history of 0-24 periods.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HistoryArg {
    /// Chosen from the data.
    Auto,
    /// Fixed.
    Fixed(usize),
}

impl HistoryArg {
    /// As [`IdentifySettings::history`] takes it.
    pub fn setting(self) -> Option<usize> {
        match self {
            HistoryArg::Auto => None,
            HistoryArg::Fixed(h) => Some(h),
        }
    }
}

impl std::str::FromStr for HistoryArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "auto" {
            return Ok(HistoryArg::Auto);
        }
        match s.parse::<usize>() {
            Ok(h) if h <= softctl_core::identify::residual::MAX_HISTORY => Ok(HistoryArg::Fixed(h)),
            _ => Err(format!(
                "`{s}` is not `auto` or a history of 0 to {} periods",
                softctl_core::identify::residual::MAX_HISTORY
            )),
        }
    }
}

/// Identification, the model file and its default controller: the one path from a
/// record to a model (`identify`, `serve` without a model file, `robustness`).
///
/// The default PI gains are chosen from the learned model itself
/// ([`select_default`]); when no set keeps the margins the file is written without them
/// and the reason is returned beside it. A model without a default MPC (none predicted
/// stable) is told to `observer` as a warning.
pub fn learn(
    data: &Dataset,
    settings: &IdentifySettings,
    rest: Vector3<f64>,
    provenance: Provenance,
    observer: &dyn Observer,
) -> Result<(Identification, LearnedModel, Option<SelectError>)> {
    let id = identify(data, settings)
        .with_context(|| format!("cannot identify a model from {}", data.name))?;
    let record = RecordInfo {
        dt: data.dt,
        p_max: id.map.p_max,
        rest,
    };
    let mut model = id.clone().into_model(record, provenance);
    let no_default = match select_default(&model, &default_settings()) {
        Ok(c) => {
            model.controller = Some(c);
            None
        }
        Err(e) => Some(e),
    };
    // the MPC's default weights, verified on the model (none when none is predicted stable)
    model.mpc = match softctl_core::analysis::tuning::select_mpc(&model) {
        Ok(m) => Some(m),
        Err(e) => {
            observer.note(&format!("warning: no default MPC for this model: {e}"));
            None
        }
    };
    Ok((id, model, no_default))
}

/// The files of `--data`, as provenance and messages name them (`a.csv + b.csv`).
fn dataset_names(paths: &[PathBuf]) -> String {
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    names.join(" + ")
}

/// Reads every `--data` file and joins them ([`Dataset::concat`]: each file's episodes
/// are its own). The hash is of the files' bytes in order (for one file, its own hash);
/// the sidecars must agree on the pressure limit, and the first file's rest pose is used.
/// A file's resampling or missed rows are noted as they are read.
fn read_datasets(
    paths: &[PathBuf],
    observer: &dyn Observer,
) -> Result<(Dataset, Vec<u8>, crate::model_io::DatasetMeta)> {
    let Some(first) = paths.first() else {
        anyhow::bail!("identify needs --data");
    };
    let mut parts = Vec::with_capacity(paths.len());
    let mut bytes = Vec::new();
    let mut meta: Option<crate::model_io::DatasetMeta> = None;
    for path in paths {
        let (d, b, m) = read_dataset(path)?;
        let t = &d.timing;
        if t.resampled > 0 || t.missed > 0 {
            observer.note(&format!("{}: {}", path.display(), t.summary()));
        }
        if let (Some(first_meta), Some(p)) = (&meta, m.p_max)
            && let Some(q) = first_meta.p_max
            && (p - q).abs() > 1e-9 * q.abs().max(1.0)
        {
            anyhow::bail!(
                "{} was recorded with p_max {p} kPa (its .meta.json), but {} with {q}: one model has one pressure range (give --p-max to set it)",
                path.display(),
                first.display()
            );
        }
        match &mut meta {
            None => meta = Some(m),
            Some(first_meta) => {
                first_meta.p_max = first_meta.p_max.or(m.p_max);
            }
        }
        bytes.extend_from_slice(&b);
        parts.push(d);
    }
    let data = Dataset::concat(parts)?;
    Ok((data, bytes, meta.unwrap_or_default()))
}

/// Seed and plant from a dataset's sidecar, when it has one.
fn provenance_from_meta(data: &Path) -> (Option<u64>, Option<String>) {
    let Ok(text) = std::fs::read_to_string(meta_path(data)) else {
        return (None, None);
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return (None, None);
    };
    let seed = v.get("seed").and_then(|s| s.as_u64());
    let plant = v
        .get("plant")
        .map(|p| match p.get("kind").and_then(|k| k.as_str()) {
            Some("sim") => format!(
                "sim unit {}, noise seed {}",
                p.get("unit").and_then(|u| u.as_u64()).unwrap_or(0),
                p.get("noise_seed").and_then(|u| u.as_u64()).unwrap_or(0)
            ),
            Some("zoo") => format!(
                "zoo:{}, noise seed {}",
                p.get("name").and_then(|n| n.as_str()).unwrap_or("?"),
                p.get("noise_seed").and_then(|u| u.as_u64()).unwrap_or(0)
            ),
            Some("exec") => format!(
                "exec: {}",
                p.get("command").and_then(|c| c.as_str()).unwrap_or("?")
            ),
            _ => p.to_string(),
        });
    (seed, plant)
}

/// Runs identification on a dataset file and writes the model; returns both. Warnings (no
/// default MPC, no default controller) go to `observer` as they arise.
pub fn identify_file(
    args: &IdentifySpec,
    observer: &dyn Observer,
) -> Result<(Identification, LearnedModel)> {
    let max = crate::limits::MAX_FOLDS;
    if !(2..=max).contains(&args.folds) {
        anyhow::bail!("--folds must be within 2 to {max}, got {}", args.folds);
    }
    let (data, bytes, meta) = read_datasets(&args.data, observer)?;
    // every field is set today; a setting added to the library keeps its default here
    #[allow(clippy::needless_update)]
    let settings = IdentifySettings {
        degree: args.degree,
        history: args.history.setting(),
        lambda_static: args.lambda,
        lambda_edmd: args.edmd_lambda,
        holdout: args.holdout,
        folds: args.folds,
        p_max: args.p_max.or(meta.p_max).unwrap_or(softctl_core::P_MAX_KPA),
        ..IdentifySettings::default()
    };
    let rest = meta
        .rest
        .or_else(|| data.samples.first().and_then(|s| s.tip))
        .unwrap_or_else(Vector3::zeros);
    let (seed, plant) = match args.data.as_slice() {
        [one] => provenance_from_meta(one),
        _ => (None, None),
    };
    let provenance = Provenance {
        dataset: dataset_names(&args.data),
        dataset_sha256: sha256_hex(&bytes),
        rows: data.samples.len(),
        seed,
        plant,
        settings: (&settings).into(),
        softctl_version: env!("CARGO_PKG_VERSION").into(),
    };
    let (id, mut model, no_default) = learn(&data, &settings, rest, provenance, observer)?;
    with_structure(&mut model, &data, &settings, args.structure.into())?;
    // a fold without an equilibrium is no fold: its cross-validated RMSE would be the
    // smaller folds' under another name
    let n_eq = model.report.n_equilibria;
    if args.folds > n_eq {
        anyhow::bail!(
            "--folds {} is more than the {n_eq} equilibria of {}: every fold needs one; nothing was written",
            args.folds,
            dataset_names(&args.data)
        );
    }
    if let Some(e) = no_default {
        observer.note(&format!(
            "warning: {} has no default controller: {e}; give --kp/--ki to the commands that run one",
            args.out.display()
        ));
    }
    write_model(&args.out, &model)?;
    Ok((id, model))
}

/// `--structure` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum StructureArg {
    /// The paper's.
    #[default]
    Paper,
    /// Bruder et al.'s Koopman model.
    Koopman,
    /// Chosen by cross-validation.
    Auto,
}

impl From<StructureArg> for Structure {
    fn from(s: StructureArg) -> Self {
        match s {
            StructureArg::Paper => Structure::Paper,
            StructureArg::Koopman => Structure::Koopman,
            StructureArg::Auto => Structure::Auto,
        }
    }
}

/// Adds the Koopman model to `model` when `structure` asks for it (for `auto`, when the
/// cross-validation picks it; the selection is recorded in the report either way).
pub fn with_structure(
    model: &mut LearnedModel,
    data: &Dataset,
    settings: &IdentifySettings,
    structure: Structure,
) -> Result<()> {
    use softctl_core::identify::koopman::{KoopmanSettings, fit_koopman};
    use softctl_core::identify::{select_structure, within_episodes};
    let koopman = KoopmanSettings::default();
    let chosen = match structure {
        Structure::Paper => return Ok(()),
        Structure::Koopman => Structure::Koopman,
        Structure::Auto => {
            let sel = select_structure(data, settings, model.residual.history, &koopman)
                .context("--structure auto")?;
            let chosen = sel.chosen;
            model.report.structure_selection = Some(sel);
            chosen
        }
    };
    if chosen == Structure::Koopman {
        let all = within_episodes(data, 0..data.samples.len());
        let k = fit_koopman(&data.samples, &all, data.layout.outputs, &koopman)
            .with_context(|| format!("cannot identify a Koopman model from {}", data.name))?;
        model.koopman = Some(k);
        model.structure = Structure::Koopman;
    }
    Ok(())
}

/// The `--json` summary (docs/conventions.md, "Commands": `n_equilibria`, `static`, `rho_A`, `M`, and more).
pub fn summary_json(file: &ModelFile, model_path: &Path) -> serde_json::Value {
    let r = &file.report;
    let ws = &file.workspace;
    json!({
        "model": model_path.display().to_string(),
        "n_equilibria": r.n_equilibria,
        "degree": file.static_map.degree,
        "history": file.residual.history,
        "static": r.static_rmse,
        "static_cv": r.static_cv_rmse,
        "rho_A": r.rho_a,
        "eigenvalues": r.eigenvalues,
        "M": file.feedback_map_paper,
        "holdout": r.holdout,
        "workspace": {
            "center": ws.center,
            "semi_axes": ws.semi_axes,
            "extents": [2.0 * ws.semi_axes[0], 2.0 * ws.semi_axes[1], ws.semi_axes[2]],
        },
        "n_snapshots": file.residual.n_snapshots,
        "channels": file.channels,
        "outputs": file.outputs,
        "static_source": r.static_source,
        "transient": transient_summary(file).map(|(t, rho)| json!({
            "settling_s": t.settling.seconds,
            "settling_periods": t.settling.periods,
            "steps": t.settling.steps,
            "n_snapshots": t.residual.n_snapshots,
            "rho_A": rho,
        })),
    })
}

/// The file's transient fit and its ρ(A), if it has one.
fn transient_summary(
    file: &ModelFile,
) -> Option<(&softctl_core::model::TransientSection, Option<f64>)> {
    let t = file.transient.as_ref()?;
    let n = t.residual.a.len();
    let a = nalgebra::DMatrix::from_fn(n, n, |i, j| {
        t.residual.a[i].get(j).copied().unwrap_or(f64::NAN)
    });
    Some((t, softctl_core::linalg::spectral_radius(&a).ok()))
}

/// The human-readable report.
pub fn summary_table(file: &ModelFile) -> String {
    use std::fmt::Write;
    let r = &file.report;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} chambers, {} tip coordinates; {} equilibria ({}), {} snapshot pairs (history t_r = {})\n",
        file.channels,
        file.outputs,
        r.n_equilibria,
        r.static_source
            .unwrap_or(softctl_core::identify::StaticSource::Holds)
            .describe(),
        file.residual.n_snapshots,
        file.residual.history
    );
    let _ = writeln!(
        s,
        "Static map RMSE (Table I), mm        in-sample                        {}-fold CV",
        file.provenance.settings.folds
    );
    let _ = writeln!(
        s,
        "  d      x      y      z   total    paper      x      y      z   total"
    );
    let paper = [21.71, 12.89, 10.63, 9.45];
    for (d, e) in &r.static_rmse {
        let p = d
            .parse::<usize>()
            .ok()
            .and_then(|d| paper.get(d - 1))
            .map_or("-".into(), |v| format!("{v:.2}"));
        let _ = write!(
            s,
            "  {d} {:6.2} {:6.2} {:6.2} {:7.2} {:>8}",
            e.x, e.y, e.z, e.total, p
        );
        match r.static_cv_rmse.get(d) {
            Some(c) => {
                let _ = writeln!(s, " {:6.2} {:6.2} {:6.2} {:7.2}", c.x, c.y, c.z, c.total);
            }
            None => s.push('\n'),
        }
    }
    let _ = writeln!(s, "\nResidual model: ρ(A) = {:.4} (paper 0.9540)", r.rho_a);
    if let Some((t, rho)) = transient_summary(file) {
        let _ = writeln!(
            s,
            "Transient fit, the gain checks' second opinion (docs/stability.md): the {} snapshot pairs within {:.2} s of a command change (the record's settling time, median of {} steps), ρ(A) = {}",
            t.residual.n_snapshots,
            t.settling.seconds,
            t.settling.steps,
            rho.map_or("n/a".into(), |r| format!("{r:.4}"))
        );
    }
    let m = &file.feedback_map_paper;
    let _ = writeln!(s, "Literal feedback map M = C S_z B S_u⁻¹ [mm/kPa]:");
    for row in m {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:10.6}")).collect();
        let _ = writeln!(s, "  [{}]", cells.join(" "));
    }
    if let Some(h) = &r.holdout {
        let _ = writeln!(
            s,
            "\nPrediction on the held-out last {} rows (model fitted on the rest), RMSE mm:",
            h.rows
        );
        let _ = writeln!(s, "  static map alone        {:6.2}", h.static_only.total);
        let _ = writeln!(s, "  + residual, one step    {:6.2}", h.one_step.total);
        let _ = writeln!(s, "  + residual, open loop   {:6.2}", h.open_loop.total);
    }
    let ws = &file.workspace;
    let _ = writeln!(
        s,
        "\nWorkspace half-ellipsoid: centre ({:.1}, {:.1}, {:.1}) mm, dimensions {:.0} × {:.0} × {:.0} mm (paper 195 × 200 × 63)",
        ws.center[0],
        ws.center[1],
        ws.center[2],
        2.0 * ws.semi_axes[0],
        2.0 * ws.semi_axes[1],
        ws.semi_axes[2]
    );
    s
}

/// Arguments of `softctl inspect`.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct InspectSpec {
    /// Model file written by `softctl identify`.
    #[cfg_attr(feature = "clap", arg(long))]
    pub model: PathBuf,
    /// Print one JSON summary on stdout instead of the table.
    #[cfg_attr(feature = "clap", arg(long))]
    pub json: bool,
}

/// The command's defaults; a required option (a path, a trajectory) is empty and must be
/// set (`InspectSpec { field: …, ..Default::default() }`).
impl Default for InspectSpec {
    fn default() -> Self {
        Self {
            model: PathBuf::new(),
            json: false,
        }
    }
}

/// `softctl inspect`: reads a model file and validates it (format, version, every shape);
/// [`summary_table`] and [`summary_json`] render it.
pub fn inspect(args: &InspectSpec) -> Result<ModelFile> {
    Ok(ModelFile::from_model(&crate::model_io::read_model(
        &args.model,
    )?))
}
