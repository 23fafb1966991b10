//! The transient fit: the residual dynamics (eq. 7-11) identified a second time, on the
//! snapshots within the settling time of a command change only. Beyond the paper; used by
//! the stability analysis as a second opinion (docs/stability.md, "Two fits of the
//! dynamics").
//!
//! Why: the paper fits A and B on the whole record. A staircase record is mostly settled
//! holds, where the residual carries the slow creep, and the least-squares compromise a
//! linear model makes between the creep and the fast response after each step follows the
//! sample counts. The closed loop lives in the fast part. On the simulated six-chamber
//! actuator the whole-record fit predicted a gain margin of ×1.9 for gains that oscillate
//! on the plant; the transient fit of the same record predicts ×1.35, closer to what the
//! plant does (measured in docs/stability.md). Gains are therefore checked on both fits.
//!
//! The settling time is measured on the record itself, not assumed: for every hold of at
//! least [`MIN_HOLD`] that follows another, the tip's distance to the hold's settled value
//! (the mean over its final [`EQUILIBRIUM_WINDOW`], as for the static map), divided by the
//! step's size; over the larger half of the steps (the small ones are mostly noise), the
//! median of that ratio first falls to [`SETTLED_FRACTION`] (5 %, the usual settling band)
//! after `periods` periods. A record without such holds (ramps, chirps) has no transient fit.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::identify::dataset::Dataset;
use crate::identify::residual::ResidualModel;
use crate::identify::static_map::{EQUILIBRIUM_WINDOW, MIN_HOLD};

/// The residual dynamics fitted on the transients: the snapshot pairs whose row lies
/// within [`Settling::periods`] of a command change, with the history and ridge λ of the
/// whole-record fit.
#[derive(Debug, Clone, PartialEq)]
pub struct TransientFit {
    /// The settling time that chose the snapshots.
    pub settling: Settling,
    /// The residual model fitted on them.
    pub residual: ResidualModel,
}

/// The settling band: a step has settled when the tip is within this fraction of the
/// step's size from its settled value.
pub const SETTLED_FRACTION: f64 = 0.05;

/// Steps needed to measure a settling time (fewer: no transient fit).
pub const MIN_STEPS: usize = 10;

/// The settling time of a record's steps ([`settling_time`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Settling {
    /// Periods after a command change until the median step is within [`SETTLED_FRACTION`].
    pub periods: usize,
    /// The settling time, s.
    pub seconds: f64,
    /// Steps the median was taken over.
    pub steps: usize,
}

/// One hold: its first row and its end (exclusive), within one episode.
fn holds(data: &Dataset) -> Vec<(usize, usize)> {
    let min = (MIN_HOLD / data.dt).round() as usize;
    let mut out = Vec::new();
    for e in &data.episodes {
        let s = &data.samples[e.samples.clone()];
        let mut start = 0;
        for k in 1..=s.len() {
            if k == s.len() || s[k].command != s[start].command {
                if k - start >= min {
                    out.push((e.samples.start + start, e.samples.start + k));
                }
                start = k;
            }
        }
    }
    out
}

/// Mean of the valid tips in rows `range`, if any.
fn mean_tip(data: &Dataset, range: std::ops::Range<usize>) -> Option<Vector3<f64>> {
    let (sum, n) = data.samples[range]
        .iter()
        .filter_map(|s| s.tip)
        .fold((Vector3::zeros(), 0usize), |(a, n), t| (a + t, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// The settling time of the record's steps (see the module documentation), `None` when
/// it has fewer than [`MIN_STEPS`] steps between holds or they do not settle within the
/// shortest hold's part before its averaging window.
pub fn settling_time(data: &Dataset) -> Option<Settling> {
    let window = ((EQUILIBRIUM_WINDOW / data.dt).round() as usize).max(1);
    let hs = holds(data);
    // (step size, distances) of every hold that directly follows another one
    let mut steps: Vec<(f64, Vec<Option<f64>>)> = Vec::new();
    for pair in hs.windows(2) {
        let ((_, pe), (s, e)) = (pair[0], pair[1]);
        if pe != s {
            continue; // not adjacent (another command between, or another episode)
        }
        let (Some(before), Some(after)) = (
            mean_tip(data, pe - window..pe),
            mean_tip(data, e - window..e),
        ) else {
            continue;
        };
        let size = (after - before).norm();
        if !(size.is_finite() && size > 0.0) {
            continue;
        }
        let d = data.samples[s..e - window]
            .iter()
            .map(|x| x.tip.map(|t| (t - after).norm() / size))
            .collect();
        steps.push((size, d));
    }
    if steps.len() < 2 * MIN_STEPS {
        return None;
    }
    let mut sizes: Vec<f64> = steps.iter().map(|s| s.0).collect();
    sizes.sort_by(f64::total_cmp);
    let cut = sizes[sizes.len() / 2];
    let large: Vec<&Vec<Option<f64>>> = steps.iter().filter(|s| s.0 >= cut).map(|s| &s.1).collect();
    let len = large.iter().map(|d| d.len()).min()?;
    let mut column = Vec::with_capacity(large.len());
    for k in 0..len {
        column.clear();
        column.extend(large.iter().filter_map(|d| d[k]));
        if column.len() < MIN_STEPS {
            continue;
        }
        column.sort_by(f64::total_cmp);
        let median = column[column.len() / 2];
        if median <= SETTLED_FRACTION {
            return Some(Settling {
                periods: k.max(1),
                seconds: k.max(1) as f64 * data.dt,
                steps: large.len(),
            });
        }
    }
    None
}

/// For every row, the periods since the last command change in its episode (0 at a change
/// and at an episode's first row).
pub fn since_change(data: &Dataset) -> Vec<usize> {
    let mut since = vec![0usize; data.samples.len()];
    for e in &data.episodes {
        for k in e.samples.start + 1..e.samples.end {
            since[k] = if data.samples[k].command != data.samples[k - 1].command {
                0
            } else {
                since[k - 1].saturating_add(1)
            };
        }
    }
    since
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chambers::Pressures;
    use crate::identify::dataset::{Layout, Sample};

    /// A staircase of `holds` holds of `len` periods on a first-order tip with time
    /// constant `tau`: every step settles to 5 % after τ ln 20.
    fn first_order(dt: f64, tau: f64, holds: usize, len: usize) -> Dataset {
        let mut samples = Vec::new();
        let a = (-dt / tau).exp();
        let mut tip = 0.0f64;
        for h in 0..holds {
            let level = 50.0 + 40.0 * ((h * 7919 % 13) as f64 / 13.0);
            for _ in 0..len {
                let t = samples.len() as f64 * dt;
                samples.push(Sample {
                    t,
                    command: Pressures::three([level, 0.0, 0.0]),
                    pressure: None,
                    tip: Some(Vector3::new(tip, 0.0, 200.0)),
                });
                tip = a * tip + (1.0 - a) * level;
            }
        }
        Dataset::from_samples("first order", samples, dt, Layout::PAPER)
    }

    #[test]
    fn settling_time_of_a_first_order_staircase_is_tau_ln_20() {
        for (dt, tau) in [(0.02, 0.15), (0.02, 0.3), (0.083, 0.5)] {
            // holds long enough (8 s, e^{-16} and less left) that each is settled at its end
            let data = first_order(dt, tau, 60, (8.0 / dt) as usize);
            let s = settling_time(&data).expect("settles");
            // the distance after k periods is a^k of the step: 5 % at k = ln 20 / (dt/τ)
            let exact = (20.0f64).ln() * tau / dt;
            assert_eq!(s.periods, exact.ceil() as usize, "dt {dt} τ {tau}");
            assert!(s.steps >= MIN_STEPS);
        }
    }

    #[test]
    fn a_record_without_holds_has_no_settling_time() {
        let dt = 0.02;
        let samples = (0..5000)
            .map(|k| Sample {
                t: k as f64 * dt,
                command: Pressures::three([k as f64 * 0.01, 0.0, 0.0]),
                pressure: None,
                tip: Some(Vector3::new(k as f64 * 0.001, 0.0, 200.0)),
            })
            .collect();
        let data = Dataset::from_samples("ramp", samples, dt, Layout::PAPER);
        assert_eq!(settling_time(&data), None);
    }

    #[test]
    fn since_change_counts_from_each_change_and_episode_start() {
        let data = first_order(0.02, 0.1, 3, 4);
        assert_eq!(
            since_change(&data),
            vec![0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3]
        );
    }
}
