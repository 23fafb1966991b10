//! Which PI gains a command runs, and the refusal of gains the model predicts unstable.
//!
//! Every command that runs a controller takes the gains stored in the model file (chosen
//! from the learned model at identification, `core/src/analysis/tuning.rs` `select_default`)
//! unless the user gives `--kp`/`--ki` (scaled identities) or `--gains FILE.json` (the file
//! `softctl tune --out` writes). Before any pressure is applied the gains are checked on
//! the model along the path about to run: a set predicted unstable or marginal
//! (ρ(A_aug) ≥ 1 − band) is refused with ρ in the message unless `--allow-unstable` is
//! given by name.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use softctl_core::analysis::stability::{LoopPoint, Regime};
use softctl_core::analysis::tuning::{
    TuneTask, default_settings, operating_pressures, select_default,
};
use softctl_core::control::feedback::{FeedbackMap, Gains};
use softctl_core::model::LearnedModel;

/// The gain options of every controller-running command.
#[derive(Debug, Clone, Default)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct GainSpec {
    /// Proportional gain, K_P = kp·I (default: the model's gains, chosen from the learned
    /// model at identification).
    #[cfg_attr(feature = "clap", arg(long, allow_negative_numbers = true))]
    pub kp: Option<f64>,
    /// Integral gain, K_I = ki·I, 1/s (default: the model's).
    #[cfg_attr(feature = "clap", arg(long, allow_negative_numbers = true))]
    pub ki: Option<f64>,
    /// Full 3 × 3 gains from a JSON file `{"kp": [[…]×3], "ki": [[…]×3]}` (rows; the file
    /// `softctl tune --out` writes), instead of --kp/--ki.
    #[cfg_attr(feature = "clap", arg(long, value_name = "FILE.json", conflicts_with_all = ["kp", "ki"]))]
    pub gains: Option<PathBuf>,
    /// Run gains that the model predicts unstable or marginal (by default they are refused
    /// before any pressure is applied).
    #[cfg_attr(feature = "clap", arg(long))]
    pub allow_unstable: bool,
    /// Use the model's stored gains as they are, without refining them on the model for
    /// the trajectory of the run.
    #[cfg_attr(feature = "clap", arg(long))]
    pub no_refine: bool,
}

impl GainSpec {
    /// Scaled-identity gains given on the command line, as `reproduce` and tests set them.
    pub fn diagonal(kp: f64, ki: f64) -> Self {
        Self {
            kp: Some(kp),
            ki: Some(ki),
            ..Self::default()
        }
    }
}

/// A gains file: `{"kp": [[…],[…],[…]], "ki": [[…],[…],[…]]}`, rows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsFile {
    /// K_P rows.
    pub kp: [[f64; 3]; 3],
    /// K_I rows, 1/s.
    pub ki: [[f64; 3]; 3],
}

impl From<&Gains> for GainsFile {
    fn from(g: &Gains) -> Self {
        let rows = |m: &Matrix3<f64>| std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]));
        Self {
            kp: rows(&g.k_p),
            ki: rows(&g.k_i),
        }
    }
}

impl GainsFile {
    /// The gains.
    pub fn to_gains(self) -> Gains {
        Gains {
            k_p: Matrix3::from_fn(|i, j| self.kp[i][j]),
            k_i: Matrix3::from_fn(|i, j| self.ki[i][j]),
        }
    }
}

/// Reads a gains file; every entry must be finite.
pub fn read_gains(path: &Path) -> Result<Gains> {
    let text = crate::limits::read_text(path, crate::limits::MAX_TEXT_BYTES)?;
    let f: GainsFile = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a gains file", path.display()))?;
    for (name, m) in [("kp", f.kp), ("ki", f.ki)] {
        for (i, row) in m.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                if !v.is_finite() {
                    bail!("{}: {name}[{i}][{j}] is not finite", path.display());
                }
            }
        }
    }
    Ok(f.to_gains())
}

/// Where the gains of a run came from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GainSource {
    /// Stored in the model file at identification.
    Model,
    /// Chosen from the model now (a version-1 model file stores none).
    SelectedNow,
    /// `--kp`/`--ki` (with the model's for the one not given).
    CommandLine,
    /// `--gains FILE`.
    File(String),
    /// The model's gains refined on the model for the trajectory of the run.
    RefinedForTask,
}

/// The model's own gains: stored in the file, or chosen from it now for a file that has
/// none (version 1).
pub fn model_gains(model: &LearnedModel) -> Result<(Gains, GainSource)> {
    if let Some(g) = model.default_gains() {
        return Ok((g, GainSource::Model));
    }
    let c = select_default(model, &default_settings()).context(
        "the model file stores no default gains and none could be chosen from it; give --kp and --ki",
    )?;
    Ok((c.gains, GainSource::SelectedNow))
}

/// The gains `args` ask for on `model`.
pub fn resolve(args: &GainSpec, model: &LearnedModel) -> Result<(Gains, GainSource)> {
    for (name, v) in [("kp", args.kp), ("ki", args.ki)] {
        if let Some(v) = v.filter(|v| !(v.is_finite() && *v >= 0.0)) {
            bail!("--{name} must be a finite number ≥ 0, got {v}");
        }
    }
    if let Some(path) = &args.gains {
        return Ok((
            read_gains(path)?,
            GainSource::File(path.display().to_string()),
        ));
    }
    match (args.kp, args.ki) {
        (Some(kp), Some(ki)) => Ok((Gains::diagonal(kp, ki), GainSource::CommandLine)),
        (None, None) => model_gains(model),
        (kp, ki) => {
            let (g, _) = model_gains(model)?;
            Ok((
                Gains {
                    k_p: kp.map_or(g.k_p, |v| Matrix3::identity() * v),
                    k_i: ki.map_or(g.k_i, |v| Matrix3::identity() * v),
                },
                GainSource::CommandLine,
            ))
        }
    }
}

/// The stability check of a run's gains on the model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Check {
    /// Worst ρ(A_aug) over the operating points of the path.
    pub rho: f64,
    /// Smallest gain margin over them (`None`: no bound up to ×1024).
    pub gain_margin: Option<f64>,
    /// The tip (mm) of the worst point.
    pub worst_at: [f64; 3],
    /// The regime predicted (the worst over the points).
    pub regime: Regime,
}

/// Half-width of the marginal band around ρ = 1 (docs/stability.md): a set with
/// ρ(A_aug) ≥ 1 − band is refused unless `--allow-unstable`, but for one whose modes in
/// the band are all slow real ones with ρ < 1 (an integrator settling slowly; it converges).
pub const BAND: f64 = 0.02;

/// Checks `gains` on `model` along `task` (FF+FB or FB-only with the default map, or the
/// `paper` formulation) and refuses a set predicted unstable or marginal unless `allow`.
pub fn check(
    model: &LearnedModel,
    gains: &Gains,
    formulation: FeedbackMap,
    fb_only: bool,
    task: &TuneTask,
    allow: bool,
) -> Result<Check> {
    let centre = softctl_core::analysis::stability::map_jacobian(
        model,
        &softctl_core::Pressures::repeat(model.map.channels(), 0.5 * model.p_max),
    );
    let points: Vec<(LoopPoint<'_>, Vector3<f64>)> =
        operating_pressures(model, std::slice::from_ref(task))
            .into_iter()
            .flat_map(|(tip, p)| {
                let centre = &centre;
                // every fit of the dynamics the model has (the whole record's, the transients')
                LoopPoint::at_pressure_each(model, formulation, &p)
                    .into_iter()
                    .map(move |mut point| {
                        if fb_only {
                            // FB only inverts the Jacobian at the centre of the pressure cube
                            point.m = centre.clone();
                        }
                        (point, tip)
                    })
            })
            .collect();
    let mut worst = (f64::NEG_INFINITY, [0.0; 3], 0usize);
    let mut regime = Regime::Stable;
    for (i, (p, tip)) in points.iter().enumerate() {
        let (rho, slow) = p.rho_and_slow(gains, BAND)?;
        let r = Regime::classify(rho, slow, BAND);
        if r != Regime::Stable && (regime == Regime::Stable || r == Regime::Unstable) {
            regime = r;
        }
        if rho > worst.0 {
            worst = (rho, [tip.x, tip.y, tip.z], i);
        }
    }
    // the gain margin at the worst point (a hundred eigenvalue problems per point)
    let gain_margin = points[worst.2].0.gain_margin(gains)?;
    let c = Check {
        rho: worst.0,
        gain_margin,
        worst_at: worst.1,
        regime,
    };
    if c.regime != Regime::Stable && !allow {
        bail!(
            "refused: the model predicts these gains {} (ρ(A_aug) = {:.3} ≥ {:.2} at tip ({:.1}, {:.1}, {:.1}) mm{}); nothing was sent to the plant. Give --allow-unstable to run them anyway",
            if c.regime == Regime::Unstable {
                "unstable"
            } else {
                "marginal"
            },
            c.rho,
            1.0 - BAND,
            c.worst_at[0],
            c.worst_at[1],
            c.worst_at[2],
            c.gain_margin
                .map_or(String::new(), |m| format!(", gain margin ×{m:.2}"))
        );
    }
    Ok(c)
}
