//! Stage 5 of `reproduce`: the stability analysis of Section IV-C validated in closed loop —
//! the paper's three representative magnitudes (Fig. 11), a random screening with its
//! confusion matrix, and what softctl's default residual history (chosen from the data)
//! changes against the paper's t_r = 2. Files in
//! `stability/`: `screening.csv`, `screening.json`, `rho_map.svg`, `fig11_*.svg`.

use crate::observe::Progress;
use std::fmt::Write as _;

use anyhow::Result;
use serde_json::json;
use softctl_core::analysis::outcome::Observed;
use softctl_core::analysis::stability::Regime;
use softctl_core::control::feedback::FeedbackMap;

use super::Ctx;
use super::identification::Identified;
use crate::paper;
use crate::report::{Section, Table};
use crate::stability::{self as screen_mod, Confusion, Screened};

/// Half-width of the marginal band around ρ = 1.
const BAND: f64 = 0.02;
/// Relative spread σ of the random gain perturbation K = k (I + σN).
const SPREAD: f64 = 0.25;
/// Magnitude ranges of the screening: K_P, K_I (1/s), log-uniform.
const KP_RANGE: (f64, f64) = (1.0, 12.0);
/// See [`KP_RANGE`].
const KI_RANGE: (f64, f64) = (1.0, 15.0);

/// The sections this stage writes (anchor, title), also when it fails.
pub const SECTIONS: [(&str, &str); 2] = [
    ("stability", "Stability regimes (Section IV-C, Fig. 11)"),
    ("screening", "Stability screening and its confusion matrix"),
];

/// One of the paper's three magnitudes, as screened and run.
#[derive(Debug, Clone)]
pub struct Magnitude {
    /// Dominant K_P magnitude.
    pub kp: f64,
    /// Dominant K_I magnitude, 1/s.
    pub ki: f64,
    /// The paper's regime.
    pub paper: &'static str,
    /// Predicted regimes of the sets, e.g. "10 stable".
    pub predicted: String,
    /// ρ(A_aug) range with the default map, t_r = 2.
    pub rho_range: String,
    /// The same with the default model (t_r chosen from the data).
    pub rho_range_long: String,
    /// What the runs did, e.g. "9 converging, 0 oscillating, 1 diverging".
    pub observed: String,
    /// The commonest observation.
    pub majority: Option<Observed>,
    /// Whether the commonest observation is what the paper saw at this magnitude.
    pub same_as_paper: bool,
    /// ρ range with the literal map.
    pub rho_range_paper_map: String,
    /// What the runs with the literal map did.
    pub observed_paper_map: String,
    /// The sets, for summary.json: t_r = 2, the default model, literal map.
    pub sets: [Vec<Screened>; 3],
}

/// The stage's results.
#[derive(Debug)]
pub struct StabilityResult {
    /// The paper's three magnitudes.
    pub magnitudes: Vec<Magnitude>,
    /// The random screening with t_r = 2, validated.
    pub screened: Vec<Screened>,
    /// The same sets predicted with the default model (observations copied).
    pub screened_long: Vec<Screened>,
    /// Confusion matrix, t_r = 2.
    pub confusion: Confusion,
    /// Confusion matrix, the default model.
    pub confusion_long: Confusion,
}

/// Closed-loop runs of the stage (for its bar).
pub fn runs(ctx: &Ctx) -> usize {
    ctx.plan.screened_sets + 2 * paper::MAGNITUDES.len() * ctx.plan.sets_per_magnitude
}

fn range(v: &[Screened]) -> String {
    let (lo, hi) = v.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), s| {
        (lo.min(s.rho_a_aug), hi.max(s.rho_a_aug))
    });
    format!("{lo:.3}–{hi:.3}")
}

fn count_observed(v: &[Screened], o: Observed) -> usize {
    v.iter()
        .filter(|s| s.observed.as_ref().is_some_and(|x| x.observed == o))
        .count()
}

fn observed(v: &[Screened]) -> String {
    format!(
        "{} converging, {} oscillating, {} diverging",
        count_observed(v, Observed::Converging),
        count_observed(v, Observed::Oscillating),
        count_observed(v, Observed::Diverging)
    )
}

fn majority(v: &[Screened]) -> Option<Observed> {
    [
        Observed::Converging,
        Observed::Oscillating,
        Observed::Diverging,
    ]
    .into_iter()
    .map(|o| (o, count_observed(v, o)))
    .filter(|(_, n)| *n > 0)
    .max_by_key(|(_, n)| *n)
    .map(|(o, _)| o)
}

fn predicted(v: &[Screened]) -> String {
    let parts: Vec<String> = [Regime::Stable, Regime::Marginal, Regime::Unstable]
        .into_iter()
        .map(|r| (r, v.iter().filter(|s| s.predicted == r).count()))
        .filter(|(_, n)| *n > 0)
        .map(|(r, n)| format!("{n} {}", format!("{r:?}").to_lowercase()))
        .collect();
    parts.join(", ")
}

/// Stage 5.
pub fn run(ctx: &Ctx, ident: &Identified, bar: &dyn Progress) -> Result<StabilityResult> {
    // the paper's analysis is on its t_r = 2 model; the default model (t_r from the data)
    // predicts the same runs beside it
    let model = crate::model_io::read_model(&ident.paper_path)?;
    let long = crate::model_io::read_model(&ctx.model)?;
    let points = screen_mod::operating_points(&model, None)?;
    let points_long = screen_mod::operating_points(&long, None)?;
    let dir = ctx.out.join("stability");
    let duration = ctx.plan.validation_seconds;
    let validate = |sets: &mut [Screened], map, seed| {
        screen_mod::validate(&model, map, &ctx.plant, sets, duration, seed, ctx.jobs, bar)
    };
    // the screening: magnitudes log-uniform over K_P 1-12, K_I 1-15 (1/s), spread 0.25
    bar.set_message("random screening");
    let sets = screen_mod::draw(
        ctx.plan.screened_sets,
        KP_RANGE,
        KI_RANGE,
        SPREAD,
        ctx.seeds.screening_draw,
    );
    let mut screened =
        screen_mod::screen(&model, FeedbackMap::Jacobian, &points, &sets, BAND, false)?;
    let histories = validate(
        &mut screened,
        FeedbackMap::Jacobian,
        ctx.seeds.screening_noise,
    )?;
    let confusion = Confusion::of(&screened);
    screen_mod::write_results(&dir, &screened, Some(&histories), &confusion)?;
    let mut screened_long = screen_mod::screen(
        &long,
        FeedbackMap::Jacobian,
        &points_long,
        &sets,
        BAND,
        false,
    )?;
    for (l, s) in screened_long.iter_mut().zip(&screened) {
        l.observed = s.observed;
    }
    let confusion_long = Confusion::of(&screened_long);
    // the paper's three magnitudes, both formulations
    let mut magnitudes = Vec::new();
    for (i, &(kp, ki, paper)) in paper::MAGNITUDES.iter().enumerate() {
        bar.set_message(&format!("K_P ~ {kp}, K_I ~ {ki}"));
        let sets = screen_mod::draw(
            ctx.plan.sets_per_magnitude,
            (kp, kp),
            (ki, ki),
            SPREAD,
            ctx.seeds.magnitude_draws[i],
        );
        let mut a = screen_mod::screen(&model, FeedbackMap::Jacobian, &points, &sets, BAND, false)?;
        validate(&mut a, FeedbackMap::Jacobian, ctx.seeds.magnitude_noise[i])?;
        let b = screen_mod::screen(
            &long,
            FeedbackMap::Jacobian,
            &points_long,
            &sets,
            BAND,
            false,
        )?;
        let mut c = screen_mod::screen(&model, FeedbackMap::Paper, &points, &sets, BAND, false)?;
        validate(
            &mut c,
            FeedbackMap::Paper,
            ctx.seeds.magnitude_noise_paper_map[i],
        )?;
        magnitudes.push(Magnitude {
            kp,
            ki,
            paper,
            predicted: predicted(&a),
            rho_range: range(&a),
            rho_range_long: range(&b),
            observed: observed(&a),
            majority: majority(&a),
            same_as_paper: majority(&a) == Some(paper_observation(paper)),
            rho_range_paper_map: range(&c),
            observed_paper_map: observed(&c),
            sets: [a, b, c],
        });
    }
    Ok(StabilityResult {
        magnitudes,
        screened,
        screened_long,
        confusion,
        confusion_long,
    })
}

/// What the paper observed at a regime, as our classification names it.
fn paper_observation(regime: &str) -> Observed {
    match regime {
        "stable" => Observed::Converging,
        "marginal" => Observed::Oscillating,
        _ => Observed::Diverging,
    }
}

/// The sections: the paper's magnitudes (Fig. 11) and the screening with its confusion
/// matrix.
pub fn sections(ctx: &Ctx, r: &StabilityResult) -> Vec<Section> {
    let mut b = String::new();
    let _ = writeln!(
        b,
        "Section IV-C: random gain matrices K = k (I + {SPREAD} N) around each of the paper's three dominant magnitudes ({} sets each), ρ(A_aug) predicted from the learned model (worst of 12 operating points on the 0.1 Hz circle; marginal when |ρ − 1| ≤ {BAND}), then each set run on the plant for {:.0} s of the 0.1 Hz circle (FF+FB) and its error history classified (converging / oscillating / diverging: docs/stability.md). A run the guard finds diverging or oscillating beyond 8 mm RMS is vented and stopped early, as the paper had to. The paper gives the regime, not the ρ values; \"same\" compares its observation with our commonest one.\n",
        ctx.plan.sets_per_magnitude, ctx.plan.validation_seconds
    );
    let mut t = Table::new(
        &[
            "magnitudes K_P, K_I",
            "paper: regime",
            "ours: predicted",
            "ρ(A_aug), t_r = 2",
            "ours: observed",
            "vs paper",
            "ρ, default t_r",
            "ρ, literal `paper` map",
            "observed with it",
        ],
        9,
    );
    for m in &r.magnitudes {
        let expect = paper_observation(m.paper);
        let verdict = if m.same_as_paper {
            "same".to_string()
        } else {
            format!(
                "**differs** (paper: {})",
                format!("{expect:?}").to_lowercase()
            )
        };
        t.row([
            format!("~{}, ~{}", m.kp, m.ki),
            format!("{} ({})", m.paper, format!("{expect:?}").to_lowercase()),
            m.predicted.clone(),
            m.rho_range.clone(),
            m.observed.clone(),
            verdict,
            m.rho_range_long.clone(),
            m.rho_range_paper_map.clone(),
            m.observed_paper_map.clone(),
        ]);
    }
    let _ = writeln!(b, "{t}");
    let _ = writeln!(
        b,
        "![Fig. 11(a): a set predicted stable, its x-y path against the circle](stability/fig11_stable.svg)\n![Fig. 11(b): the set nearest ρ = 1](stability/fig11_marginal.svg)\n![Fig. 11(c): the set of largest ρ](stability/fig11_unstable.svg)\n![Fig. 11(d): the tracking-error histories of the three](stability/fig11_error.svg)\n"
    );
    let _ = writeln!(
        b,
        "The representative runs of Fig. 11 are taken from the random screening below (lowest ρ, ρ nearest 1, highest ρ). With the literal map M = C S_z B S_u⁻¹ every run saturates (docs/feedback.md), so its predictions are not validated; the default map's are."
    );
    let mut out = vec![Section::new(SECTIONS[0].0, SECTIONS[0].1, b)];

    let mut b = String::new();
    let n = r.screened.len();
    let _ = writeln!(
        b,
        "{n} random sets, magnitudes log-uniform over K_P {}-{} and K_I {}-{} 1/s, each predicted and run as above. A prediction is scored only when it is not marginal: predicted stable must converge, predicted unstable must oscillate or diverge. The paper reports no such matrix (it shows representative runs); this is the check of its claim that ρ(A_aug) predicts the regime.\n",
        KP_RANGE.0, KP_RANGE.1, KI_RANGE.0, KI_RANGE.1
    );
    let c = &r.confusion;
    let mut t = Table::new(
        &[
            "t_r = 2 (the paper's model)",
            "observed converging",
            "observed oscillating or diverging",
        ],
        1,
    );
    t.row([
        "predicted stable".into(),
        c.stable_converging.to_string(),
        c.stable_not.to_string(),
    ]);
    t.row([
        "predicted unstable".into(),
        c.unstable_converging.to_string(),
        c.unstable_not.to_string(),
    ]);
    t.row([
        "predicted marginal (not scored)".into(),
        c.marginal[0].to_string(),
        (c.marginal[1] + c.marginal[2]).to_string(),
    ]);
    let _ = writeln!(b, "{t}");
    let count = |v: &[Screened], reg: Regime| v.iter().filter(|s| s.predicted == reg).count();
    let mut t = Table::new(
        &[
            "model",
            "predicted stable / marginal / unstable",
            "stable & converging",
            "stable & not",
            "unstable & converging",
            "unstable & not",
            "agreement (non-marginal)",
        ],
        1,
    );
    for (name, v, c) in [
        ("t_r = 2 (paper)", &r.screened, &r.confusion),
        (
            "default (t_r from the data)",
            &r.screened_long,
            &r.confusion_long,
        ),
    ] {
        t.row([
            name.into(),
            format!(
                "{} / {} / {}",
                count(v, Regime::Stable),
                count(v, Regime::Marginal),
                count(v, Regime::Unstable)
            ),
            c.stable_converging.to_string(),
            c.stable_not.to_string(),
            c.unstable_converging.to_string(),
            c.unstable_not.to_string(),
            format!("**{:.1} %** of {}", 100.0 * c.agreement(), c.scored()),
        ]);
    }
    let _ = writeln!(b, "{t}");
    let _ = writeln!(
        b,
        "Where the model errs (docs/stability.md): with the paper's t_r = 2 it places the boundary too high at large K_I on the default unit (sets predicted stable that oscillate), and on plants with a longer delay chain (the zoo's dead-time and moved-frame plants) it calls up to a third of the sets it predicts stable wrongly; the history softctl chooses from the data by cross-validated prediction sees more of the delay and errs to the safe side. Sets with ρ within {BAND} of 1 whose modes there are slow real ones (an integrator settling) are predicted stable: they converge.\n"
    );
    let _ = writeln!(
        b,
        "![Screening: ρ(A_aug) over the dominant magnitudes, colour the predicted regime, cross a run that oscillated or diverged](stability/rho_map.svg)\n"
    );
    let _ = writeln!(
        b,
        "Every set: [stability/screening.csv](stability/screening.csv) (full gain matrices in [screening.json](stability/screening.json))."
    );
    out.push(Section::new(SECTIONS[1].0, SECTIONS[1].1, b));
    out
}

/// `summary.json` → `stability`.
pub fn json(r: &StabilityResult) -> serde_json::Value {
    let predicted = |v: &[Screened]| {
        let n = |reg: Regime| v.iter().filter(|s| s.predicted == reg).count();
        json!({
            "stable": n(Regime::Stable),
            "marginal": n(Regime::Marginal),
            "unstable": n(Regime::Unstable),
        })
    };
    json!({
        "screened": r.screened.len(),
        "predicted": predicted(&r.screened),
        "predicted_default_model": predicted(&r.screened_long),
        "confusion": r.confusion,
        "agreement": r.confusion.agreement(),
        "confusion_default_model": r.confusion_long,
        "agreement_default_model": r.confusion_long.agreement(),
        "paper_magnitudes": r.magnitudes.iter().map(|m| json!({
            "kp": m.kp,
            "ki": m.ki,
            "paper": m.paper,
            "predicted": m.predicted,
            "rho_range": m.rho_range,
            "rho_range_default_model": m.rho_range_long,
            "observed": m.observed,
            "majority_observed": m.majority,
            "same_as_paper": m.same_as_paper,
            "rho_range_paper_map": m.rho_range_paper_map,
            "observed_paper_map": m.observed_paper_map,
            "default": m.sets[0],
            "default_model": m.sets[1],
            "paper_map": m.sets[2],
        })).collect::<Vec<_>>(),
    })
}
