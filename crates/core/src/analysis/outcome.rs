//! The outcome of a closed loop — converging, oscillating or diverging — classified from
//! its tracking-error history: what the stability prediction is checked against on a plant
//! (Section IV-C and Fig. 11 of Kumar & Barth). Not to be confused with the cross-validation
//! that chooses the residual history ([`crate::identify::select_history`]) or with the
//! `validate` methods that check settings.
//!
//! The rule, on the tracking error `e_k = p_ref − p` of a periodic task (the 0.1 Hz
//! circle):
//!
//! 1. **diverging** if the run was stopped by the divergence guard
//!    ([`crate::runtime::closed_loop::DivergenceGuard`]: a large error, or a large oscillation, which
//!    is what instability grows into on a plant whose pressures saturate), or if the fast
//!    part of the error (below) more than doubled from the second-last to the last period
//!    while above the oscillation threshold;
//! 2. **oscillating** if, over the last period, the fast part of the error has an RMS
//!    above [`OSCILLATION_MM`]: a sustained oscillation (a limit cycle, often with the
//!    command hitting its bounds);
//! 3. **converging** otherwise.
//!
//! The fast part is `e_k` minus its centred 1-s moving mean (vectors; its RMS is that of
//! the norm): what a tracking lag at the task's 0.1 Hz cannot produce, but an oscillating
//! loop (its unstable modes here are at 1-5 Hz) does. Measurement noise alone gives an RMS
//! of about 1.2 mm on the simulated unit; a loop on the edge of stability shows several mm.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// RMS of the fast part of the error above which a loop is oscillating, mm.
pub const OSCILLATION_MM: f64 = 2.5;

/// The observed regime.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Observed {
    /// Tracks with an error that does not oscillate.
    Converging,
    /// A sustained oscillation.
    Oscillating,
    /// Growing, or stopped by the guard.
    Diverging,
}

/// The classification and the features it used.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// The regime.
    pub observed: Observed,
    /// RMS of ‖e‖ over the last period, mm.
    pub rms_last: f64,
    /// RMS of the fast part of e over the last period, mm.
    pub oscillation: f64,
    /// Ratio of that RMS to the second-last period's.
    pub growth: f64,
    /// Whether the divergence guard stopped the run.
    pub tripped: bool,
}

/// Classifies the error history `errors` (mm, one per sample of period `dt` s, `None` on
/// a dropout), scored from `from` s, with task period `period` s.
pub fn observe(
    errors: &[Option<Vector3<f64>>],
    dt: f64,
    from: f64,
    period: f64,
    tripped: bool,
) -> Observation {
    let start = ((from / dt).ceil().max(0.0) as usize).min(errors.len());
    let e = &errors[start..];
    let half = (0.5 / dt).round().max(1.0) as usize;
    // fast part: e minus its centred moving mean over ±0.5 s (skipping dropouts)
    let fast: Vec<Option<f64>> = (0..e.len())
        .map(|k| {
            let v = e[k]?;
            let (lo, hi) = (k.saturating_sub(half), (k + half + 1).min(e.len()));
            let (s, n) = e[lo..hi]
                .iter()
                .flatten()
                .fold((Vector3::zeros(), 0usize), |(s, n), x| (s + x, n + 1));
            Some((v - s / n as f64).norm())
        })
        .collect();
    let norms: Vec<Option<f64>> = e.iter().map(|v| v.map(|v| v.norm())).collect();
    let n_period = ((period / dt).round() as usize).max(1);
    let rms = |v: &[Option<f64>]| {
        let (s, n) = v
            .iter()
            .flatten()
            .fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
        if n == 0 {
            f64::NAN
        } else {
            (s / n as f64).sqrt()
        }
    };
    let last = e.len().saturating_sub(n_period);
    let prev = last.saturating_sub(n_period);
    let rms_last = rms(&norms[last..]);
    let oscillation = rms(&fast[last..]);
    let previous = rms(&fast[prev..last]);
    let growth = if previous > 0.0 {
        oscillation / previous
    } else {
        1.0
    };
    let observed =
        if tripped || !rms_last.is_finite() || (growth > 2.0 && oscillation > OSCILLATION_MM) {
            Observed::Diverging
        } else if oscillation > OSCILLATION_MM {
            Observed::Oscillating
        } else {
            Observed::Converging
        };
    Observation {
        observed,
        rms_last,
        oscillation,
        growth,
        tripped,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 0.1 Hz tracking lag of `lag` mm plus an oscillation of `amp` mm at `f` Hz growing
    /// by `rate` per second.
    fn history(lag: f64, amp: f64, f: f64, rate: f64) -> Vec<Option<Vector3<f64>>> {
        (0..1500)
            .map(|k| {
                let t = k as f64 * 0.02;
                let w = 2.0 * std::f64::consts::PI * 0.1 * t;
                // a lag vector turning with the circle, and an oscillation along x
                let slow = Vector3::new(w.cos(), w.sin(), 0.0) * lag;
                let osc = amp * rate.powf(t) * (2.0 * std::f64::consts::PI * f * t).sin();
                Some(slow + Vector3::new(osc, 0.0, 0.0))
            })
            .collect()
    }

    #[test]
    fn a_slow_lag_converges_an_oscillation_oscillates_a_growth_diverges() {
        let o = observe(&history(3.0, 0.0, 2.0, 1.0), 0.02, 5.0, 10.0, false);
        assert_eq!(o.observed, Observed::Converging, "{o:?}");
        // a sine of amplitude 5 mm at 2 Hz has RMS 3.5 mm; the moving mean over exactly
        // two of its periods removes none of it
        let o = observe(&history(3.0, 5.0, 2.0, 1.0), 0.02, 5.0, 10.0, false);
        assert_eq!(o.observed, Observed::Oscillating, "{o:?}");
        assert!((o.growth - 1.0).abs() < 0.05, "{o:?}");
        assert!((o.oscillation - 5.0 / 2f64.sqrt()).abs() < 0.1, "{o:?}");
        // growing ×1.1 per second: ×2.6 per 10 s period
        let o = observe(&history(3.0, 1.0, 2.0, 1.1), 0.02, 5.0, 10.0, false);
        assert_eq!(o.observed, Observed::Diverging, "{o:?}");
        assert!((o.growth - 1.1f64.powi(10)).abs() < 0.3, "{o:?}");
    }

    #[test]
    fn a_trip_is_divergence_and_dropouts_are_skipped() {
        let mut h = history(3.0, 0.0, 2.0, 1.0);
        for v in h.iter_mut().step_by(7) {
            *v = None;
        }
        assert_eq!(
            observe(&h, 0.02, 5.0, 10.0, false).observed,
            Observed::Converging
        );
        assert_eq!(
            observe(&h, 0.02, 5.0, 10.0, true).observed,
            Observed::Diverging
        );
        // nothing measured at all is not taken for convergence
        let none = vec![None; 100];
        assert_eq!(
            observe(&none, 0.02, 0.0, 10.0, false).observed,
            Observed::Diverging
        );
    }
}
