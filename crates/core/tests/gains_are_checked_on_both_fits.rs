//! The transient fit (`identify::transient`, docs/stability.md "Two fits of the
//! dynamics") and its use by the gain checks, against independent computations:
//!
//! - the settling time of the fixture staircase equals the numpy reference
//!   `reference/settling_time.py` (written from the definition: 28 periods);
//! - the transient model equals the residual model fitted on explicit row ranges
//!   `[c − t_r, c + W + 1)` around every command change c (the same snapshot pairs chosen
//!   another way);
//! - the operating points carry both fits, and `assess` is the worse of the two fits
//!   assessed apart.

use softctl_core::analysis::stability::LoopPoint;
use softctl_core::analysis::tuning::{assess, operating_pressures, task};
use softctl_core::control::feedback::{FeedbackMap, Gains};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::residual::{fit_residual_model_on, residuals};
use softctl_core::identify::transient::{settling_time, since_change};
use softctl_core::identify::{IdentifySettings, identify, within_episodes};
use softctl_core::model::{LearnedModel, Provenance, RecordInfo};
use softctl_core::reference::trajectory::Kind;

fn data() -> Dataset {
    let text = include_str!("fixtures/staircase_unit1_150s.csv");
    Dataset::parse_csv("fixture", text, 0.02).unwrap()
}

fn model(d: &Dataset) -> LearnedModel {
    let settings = IdentifySettings {
        history: Some(3),
        holdout: 0.0,
        ..IdentifySettings::default()
    };
    let id = identify(d, &settings).unwrap();
    let rest = d.samples[0].tip.unwrap();
    id.into_model(
        RecordInfo {
            dt: d.dt,
            p_max: 241.0,
            rest,
        },
        Provenance::in_memory(&d.name, d.samples.len(), &settings),
    )
}

#[test]
fn the_settling_time_is_the_numpy_references() {
    let s = settling_time(&data()).expect("a staircase settles");
    // reference/settling_time.py crates/core/tests/fixtures/staircase_unit1_150s.csv → 28
    assert_eq!(s.periods, 28);
    assert!((s.seconds - 0.56).abs() < 1e-12);
    // 50 holds of 3 s: 49 steps, the larger half of them
    assert_eq!(s.steps, 25);
}

#[test]
fn the_transient_fit_is_the_fit_on_the_rows_after_each_change() {
    let d = data();
    let m = model(&d);
    let t = m
        .transient
        .as_ref()
        .expect("a staircase has a transient fit");
    let w = t.settling.periods;
    let history = m.residual.history;
    let r = residuals(&d.samples, &m.map);
    let since = since_change(&d);
    let ranges: Vec<std::ops::Range<usize>> = (0..d.samples.len())
        .filter(|&k| since[k] == 0)
        .map(|c| c.saturating_sub(history)..(c + w + 1).min(d.samples.len()))
        .collect();
    // the whole record is one episode: the ranges stay within it
    assert_eq!(within_episodes(&d, 0..d.samples.len()).len(), 1);
    let explicit = fit_residual_model_on(
        &d.samples,
        &r,
        &ranges,
        history,
        m.residual.lambda,
        d.layout.outputs,
    )
    .unwrap();
    assert_eq!(explicit.n_snapshots, t.residual.n_snapshots);
    let close = |a: &nalgebra::DMatrix<f64>, b: &nalgebra::DMatrix<f64>| {
        (a - b).amax() <= 1e-10 * a.amax().max(1.0)
    };
    assert!(close(&explicit.a, &t.residual.a));
    assert!(close(&explicit.b, &t.residual.b));
    // and it is a fit of its own: fewer snapshots, another A
    assert!(t.residual.n_snapshots * 3 < m.residual.n_snapshots);
    assert!((&t.residual.a - &m.residual.a).amax() > 1e-3);
}

#[test]
#[allow(clippy::float_cmp)] // the same eigenvalue problems either way: exactly equal
fn gains_are_assessed_on_the_worse_of_the_two_fits() {
    let d = data();
    let m = model(&d);
    let t = m.transient.as_ref().unwrap();
    let tasks = vec![task(&m, Kind::Lemniscate, 100.0).unwrap()];
    let pressures = operating_pressures(&m, &tasks);
    let points = softctl_core::analysis::tuning::operating_points(&m, &tasks);
    assert_eq!(points.len(), 2 * pressures.len());
    let whole: Vec<LoopPoint<'_>> = pressures
        .iter()
        .map(|(_, p)| LoopPoint::at_pressure(&m, FeedbackMap::Jacobian, p))
        .collect();
    let transient: Vec<LoopPoint<'_>> = whole
        .iter()
        .map(|p| LoopPoint {
            model: &t.residual,
            ..p.clone()
        })
        .collect();
    for (kp, ki) in [(1.0, 5.0), (2.0, 10.0), (3.0, 20.0)] {
        let g = Gains::diagonal(kp, ki);
        let (rho, margin) = assess(&points, &g).unwrap();
        let (rho_w, margin_w) = assess(&whole, &g).unwrap();
        let (rho_t, margin_t) = assess(&transient, &g).unwrap();
        assert_eq!(rho, rho_w.max(rho_t));
        let worse = match (margin_w, margin_t) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        assert_eq!(margin, worse);
    }
}
