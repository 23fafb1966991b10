//! `softctl stability`: [`softctl_lab::stability::stability`], rendered as a few lines (or
//! one JSON object with `--json`).

use anyhow::Result;
use softctl_core::analysis::stability::Regime;
use softctl_lab::stability::{self, Confusion, Screening, Single, Stability, StabilitySpec};

use crate::progress::Bars;

/// Runs `softctl stability`.
pub fn run(args: StabilitySpec) -> Result<()> {
    match stability::stability(&args, &Bars::default())? {
        Stability::Single(s) if args.json => outln!("{}", serde_json::to_string(&s)?),
        Stability::Single(s) => single(&s),
        Stability::Screen(s) if args.json => outln!("{}", s.json()),
        Stability::Screen(s) => screening(&s),
    }
}

/// ρ, the worst point, the gain margin and the largest eigenvalues of one gain set.
fn single(s: &Single) -> Result<()> {
    let op = &s.operating_point;
    let pressure: Vec<String> = op.pressure.iter().map(|p| format!("{p:.1}")).collect();
    outln!(
        "ρ(A_aug) = {:.4} ({:?}) at tip ({:.1}, {:.1}, {:.1}) mm, P = ({}) kPa",
        s.rho_a_aug,
        s.regime,
        op.tip[0],
        op.tip[1],
        op.tip[2],
        pressure.join(", ")
    )?;
    match s.gain_margin {
        Some(g) => outln!("gain margin: ×{g:.3} on both gains keeps ρ < 1")?,
        None => outln!("gain margin: none found up to ×1024")?,
    }
    let shown: Vec<String> = s
        .eigenvalues
        .iter()
        .take(6)
        .map(|e| format!("{:.4}{:+.4}i", e[0], e[1]))
        .collect();
    outln!("largest eigenvalues: {}", shown.join(", "))
}

/// The predicted regimes of a screen and, after validation, the confusion matrix.
fn screening(s: &Screening) -> Result<()> {
    let count = |r: Regime| s.sets.iter().filter(|x| x.predicted == r).count();
    outln!(
        "{} sets: predicted {} stable, {} marginal, {} unstable",
        s.drawn,
        count(Regime::Stable),
        count(Regime::Marginal),
        count(Regime::Unstable)
    )?;
    if s.validated {
        confusion(&s.confusion)?;
    }
    Ok(())
}

/// The confusion matrix and the agreement.
fn confusion(c: &Confusion) -> Result<()> {
    outln!("                     observed converging   oscillating/diverging")?;
    outln!(
        "predicted stable     {:>19}   {:>21}",
        c.stable_converging,
        c.stable_not
    )?;
    outln!(
        "predicted unstable   {:>19}   {:>21}",
        c.unstable_converging,
        c.unstable_not
    )?;
    let marginal = format!(
        "marginal ({}): {} converging, {} oscillating, {} diverging",
        c.marginal.iter().sum::<usize>(),
        c.marginal[0],
        c.marginal[1],
        c.marginal[2]
    );
    match c.agreement_scored() {
        Some(a) => outln!(
            "agreement {:.1} % of {} non-marginal sets; {marginal}",
            100.0 * a,
            c.scored()
        ),
        // a percentage of nothing is not 0 %
        None => outln!("agreement: no non-marginal set to score; {marginal}"),
    }
}
