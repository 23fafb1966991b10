//! The divergence guard that tells instability from hard tracking (core/src/runtime/guard.rs)
//! stops every diverging gain set of the stability validation, and no later than the
//! guard it replaced did (measured: 107 of 200 sets, 79 of them earlier, by up to 10 s).
//!
//! The validation of reproduce: 200 random sets `K = k (I + 0.25 N)`, K_P ~ 1-12,
//! K_I ~ 1-15, each run 30 s on the 0.1 Hz circle of the default simulated unit. Every run
//! here is recorded *without* a guard; both guards then read the same rows, so the first
//! row each would have tripped on is exactly when it would have stopped that run live. The
//! old guard is kept below as it was (`closed_loop::DivergenceGuard::standard()` at commit
//! 0963ecb: 60 mm for 10 samples, or a fast-part RMS over 8 mm for 50 samples against a
//! 10-sample mean, persisting 50 samples).

use std::collections::VecDeque;

use nalgebra::Vector3;
use rand::SeedableRng;
use softctl_core::analysis::stability::draw_gains;
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::inversion::{OfflineInverter, Precomputed};
use softctl_core::identify::dataset::{Dataset, Sample};
use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
use softctl_core::identify::{IdentifySettings, identify};
use softctl_core::model::{LearnedModel, Provenance, RecordInfo};
use softctl_core::reference::trajectory::Trajectory;
use softctl_core::runtime::closed_loop::{DivergenceGuard, Guard, LogRow, run};
use softctl_core::{Plant, PressureCommand};
use softctl_sim::{SimParams, Simulator};

/// The guard before this one, verbatim in its logic.
struct OldGuard {
    above: usize,
    oscillating: usize,
    recent: VecDeque<Vector3<f64>>,
    fast: VecDeque<f64>,
}

impl OldGuard {
    fn new() -> Self {
        Self {
            above: 0,
            oscillating: 0,
            recent: VecDeque::new(),
            fast: VecDeque::new(),
        }
    }

    fn check(&mut self, row: &LogRow) -> bool {
        let (bound, hold, limit, window, mean_window, persist) = (60.0, 10, 8.0, 50, 10, 50);
        let Some(p) = row.tip else { return false };
        let error = (row.reference - p).norm();
        if error.is_nan() || error > bound {
            self.above += 1;
        } else {
            self.above = 0;
        }
        if self.above >= hold {
            return true;
        }
        let e = row.reference - p;
        if self.recent.len() == mean_window {
            let mean = self.recent.iter().sum::<Vector3<f64>>() / self.recent.len() as f64;
            if self.fast.len() == window {
                self.fast.pop_front();
            }
            self.fast.push_back((e - mean).norm_squared());
            self.recent.pop_front();
        }
        self.recent.push_back(e);
        if self.fast.len() == window {
            let rms = (self.fast.iter().sum::<f64>() / window as f64).sqrt();
            if rms > limit {
                self.oscillating += 1;
            } else {
                self.oscillating = 0;
            }
            if self.oscillating >= persist {
                return true;
            }
        }
        false
    }
}

fn model() -> LearnedModel {
    let config = StaircaseConfig {
        seconds: 300.0,
        hold: 3.0,
        p_min: 0.0,
        p_max: 241.0,
        seed: 0,
        ..StaircaseConfig::default()
    };
    let stairs = Staircase::new(&config, 0.02).unwrap();
    let mut sim = Simulator::new(SimParams::unit(0), 1).unwrap();
    let mut m = sim.info().initial;
    let mut samples = Vec::new();
    for k in 0..stairs.len() {
        let c = PressureCommand::saturate(stairs.command(k), 241.0).unwrap();
        samples.push(Sample::new(&m, c));
        m = sim.step(c).unwrap();
    }
    let rest = samples[0].tip.unwrap();
    let data = Dataset::from_samples(
        "staircase",
        samples,
        0.02,
        softctl_core::identify::dataset::Layout::PAPER,
    );
    let settings = IdentifySettings {
        history: Some(2),
        holdout: 0.0,
        ..IdentifySettings::default()
    };
    let id = identify(&data, &settings).unwrap();
    let provenance = Provenance::in_memory(&data.name, data.samples.len(), &settings);
    let record = RecordInfo {
        dt: 0.02,
        p_max: 241.0,
        rest,
    };
    id.into_model(record, provenance)
}

#[test]
fn every_set_the_old_guard_stopped_is_stopped_no_later() {
    let model = model();
    let dt = 0.02;
    let probe = Simulator::new(SimParams::unit(0), 0).unwrap();
    let rest = probe.info().initial.tip.unwrap();
    let circle = Trajectory::circle(&model.workspace, rest, 0.1).unwrap();
    let steps = (30.0 / dt) as usize;
    let refs: Vec<Vector3<f64>> = (0..steps)
        .map(|k| model.workspace.project(&circle.position(k as f64 * dt)))
        .collect();
    let ff = Precomputed::new(&model.map, &refs, OfflineInverter::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let (mut stopped_old, mut later, mut missed) = (0, Vec::new(), Vec::new());
    let mut only_new = Vec::new();
    let mut first_new: Vec<usize> = Vec::new();
    for set in 0..200 {
        let kp = (1f64.ln() + (12f64.ln() - 1f64.ln()) * rand::Rng::random::<f64>(&mut rng)).exp();
        let ki = (1f64.ln() + (15f64.ln() - 1f64.ln()) * rand::Rng::random::<f64>(&mut rng)).exp();
        let gains = draw_gains(&mut rng, kp, ki, 0.25);
        let mut plant = Simulator::new(SimParams::unit(0), 1000 + set).unwrap();
        let mut c = Controller::new(
            ControllerConfig {
                gains: Some(gains),
                ..ControllerConfig::default()
            },
            model.map.clone(),
            model.residual.feedback_map_paper(),
            ff.clone(),
        )
        .unwrap();
        let mut rows = Vec::new();
        let reference = |t: f64| refs[((t / dt).round() as usize).min(steps - 1)];
        run(
            &mut plant,
            &mut c,
            &reference,
            steps,
            0.0,
            None,
            &mut |r: &LogRow| -> Result<(), std::convert::Infallible> {
                rows.push(*r);
                Ok(())
            },
        )
        .unwrap();
        let mut old = OldGuard::new();
        let mut new = DivergenceGuard::for_workspace(&model.workspace, dt);
        let k_old = rows.iter().position(|r| old.check(r));
        let k_new = rows.iter().position(|r| new.check(r).is_some());
        if let (None, Some(k)) = (k_old, k_new) {
            // stopped by the new guard only: what the run did, by the validation's rule
            let errors: Vec<Option<Vector3<f64>>> = rows
                .iter()
                .map(|r| r.tip.map(|p| r.reference - p))
                .collect();
            let o = softctl_core::analysis::outcome::observe(
                &errors,
                dt,
                circle.tracking_start(),
                10.0,
                false,
            );
            only_new.push((set, kp, ki, k, o.observed, o.oscillation));
        }
        if let Some(k_old) = k_old {
            stopped_old += 1;
            match k_new {
                Some(k_new) if k_new <= k_old => first_new.push(k_old - k_new),
                Some(k_new) => later.push((set, kp, ki, k_old, k_new)),
                None => missed.push((set, kp, ki, k_old)),
            }
        }
    }
    // the validation has diverging sets to stop (about a third at these magnitudes)
    assert!(stopped_old > 30, "only {stopped_old} sets diverged");
    assert!(
        missed.is_empty(),
        "not stopped by the new guard: {missed:?}"
    );
    assert!(
        later.is_empty(),
        "stopped later than by the old guard: {later:?}"
    );
    let earlier = first_new.iter().filter(|d| **d > 0).count();
    eprintln!(
        "{stopped_old} sets stopped by the old guard; the new one stops all, {earlier} earlier (by up to {} periods)",
        first_new.iter().max().unwrap_or(&0)
    );
    eprintln!("stopped by the new guard only: {only_new:?}");
    // the new guard is stricter on the circle (a 7.1 mm floor against 8 mm): it also stops
    // sets that oscillate without diverging, and at most one set in the 200 whose start-up
    // transient rings above the floor for a second before it converges
    let converging = only_new
        .iter()
        .filter(|s| s.4 == softctl_core::analysis::outcome::Observed::Converging)
        .count();
    assert!(converging <= 1, "converging sets stopped: {only_new:?}");
}
