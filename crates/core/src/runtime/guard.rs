//! The divergence guard: stops a closed loop that diverges or oscillates on its own, and
//! lets a stable loop that tracks a hard reference badly run to its end.
//!
//! The paper had to stop unstable runs by hand "to prevent actuator damage" (Section
//! IV-C). An unstable loop on a pneumatic actuator rarely grows without bound: its
//! pressures saturate and it settles into a limit cycle at the loop's crossover
//! frequency, a few hertz, whatever the reference does. A stable loop on a slow or lightly
//! damped plant can have a large tracking error too — a feedforward-only run of a 100 mm/s
//! lemniscate lags by 20-30 mm — but that error is the reference's, filtered by the plant.
//! The guard tells the two apart by comparing the error's fast part with the reference's.
//!
//! | symbol | meaning | default |
//! |---|---|---|
//! | `e_k` | tracking error `p_ref − p` of a measured sample, mm | – |
//! | `HP` | second-order Butterworth high-pass at `f_c` (bilinear, prewarped at the run's `dt`) | `f_c` = 1 Hz |
//! | `s_e`, `s_r` | RMS over the last `W` measured samples of ‖HP(e)‖ and ‖HP(p_ref)‖, mm | `W` = 1 s |
//! | `σ̂` | measurement noise: the smallest windowed RMS of ‖Δ²e‖/√6 seen so far (white noise has var(Δ²) = 6σ²; a smooth error has almost none) | – |
//! | `L` | workspace scale: the mean lateral semi-axis of the fitted half-ellipsoid, mm | – |
//!
//! It trips (the closed loop then vents the plant and logs the reason) when
//! - **divergence**: ‖e‖ > `bound` = 0.6 `L` for 0.2 s (60 mm on the paper's actuator), or
//! - **oscillation**: `s_e > max(floor, κ s_r)` and not decaying (`s_e` at least 0.7 of its
//!   value one window earlier) for 1 s without a break, with `floor = max(0.07 L, 4 σ̂)`
//!   and `κ = 2`. A stable loop's fast error is the reference's
//!   fast part filtered by the loop; its gain above `f_c` stays below κ for the smooth
//!   references of the paper (measured on every zoo plant, docs/stability.md). An unstable
//!   loop's is its own.
//!
//! All times are in seconds, so the same guard runs at any period.

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::reference::workspace::HalfEllipsoid;
use crate::runtime::closed_loop::{Guard, LogRow};
use crate::runtime::supervisor::TripReason;

/// A second-order Butterworth high-pass on three axes (direct form II transposed).
#[derive(Debug, Clone, PartialEq)]
struct HighPass {
    b: [f64; 3],
    a: [f64; 2],
    state: [[f64; 2]; 3],
    started: bool,
}

impl HighPass {
    /// Cut-off `fc` Hz at period `dt` s (bilinear transform, prewarped).
    fn new(fc: f64, dt: f64) -> Self {
        // H(s) = s² / (s² + √2 ω s + ω²), ω prewarped: K = tan(π fc dt)
        let k = (std::f64::consts::PI * fc * dt).tan();
        let q = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + q * k + k * k);
        Self {
            b: [norm, -2.0 * norm, norm],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - q * k + k * k) * norm],
            state: [[0.0; 2]; 3],
            started: false,
        }
    }

    fn step(&mut self, x: &Vector3<f64>) -> Vector3<f64> {
        if !self.started {
            // start in the steady state of the first sample: a reference that starts at
            // (0, 0, 200) mm is not a step from zero
            self.started = true;
            for i in 0..3 {
                self.state[i] = [-self.b[0] * x[i], self.b[2] * x[i]];
            }
        }
        Vector3::from_fn(|i, _| {
            let s = &mut self.state[i];
            let y = self.b[0] * x[i] + s[0];
            s[0] = self.b[1] * x[i] - self.a[0] * y + s[1];
            s[1] = self.b[2] * x[i] - self.a[1] * y;
            y
        })
    }
}

/// A running mean of the last `n` values.
#[derive(Debug, Clone, PartialEq)]
struct Window {
    values: VecDeque<f64>,
    sum: f64,
    n: usize,
}

impl Window {
    fn new(n: usize) -> Self {
        Self {
            values: VecDeque::with_capacity(n + 1),
            sum: 0.0,
            n: n.max(1),
        }
    }
    fn push(&mut self, v: f64) {
        self.values.push_back(v);
        self.sum += v;
        if self.values.len() > self.n {
            self.sum -= self.values.pop_front().unwrap_or(0.0);
        }
    }
    fn full(&self) -> bool {
        self.values.len() == self.n
    }
    fn mean(&self) -> f64 {
        // the running sum of non-negative values cannot go below 0 but for rounding
        (self.sum / self.values.len().max(1) as f64).max(0.0)
    }
}

/// The settings of a [`DivergenceGuard`], in mm and s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardSettings {
    /// Error bound of the divergence test, mm.
    pub bound: f64,
    /// How long the error must stay above it, s.
    pub hold: f64,
    /// Oscillation floor from the workspace, mm (`0.07 L`).
    pub floor: f64,
    /// Multiple of the measurement noise in the floor.
    pub noise_factor: f64,
    /// κ: the error's fast part may be this many times the reference's.
    pub reference_factor: f64,
    /// Cut-off of the high-pass, Hz.
    pub cutoff: f64,
    /// Window of the RMS, s.
    pub window: f64,
    /// How long the oscillation must last, s.
    pub persist: f64,
    /// An oscillation trips only while its RMS is at least this fraction of the RMS one
    /// window earlier: a stable loop's transient (pulling in from rest, ringing after a
    /// step) decays, a self-sustained oscillation does not.
    pub decay: f64,
}

impl GuardSettings {
    /// The settings for a workspace of mean lateral semi-axis `scale` mm (module docs). The
    /// floor (0.07 L, 7.1 mm on the paper's actuator) and the decay test were set on the
    /// 200-set validation of the default unit (tests/guard_stops_diverging_sets_no_later.rs):
    /// every set the old 8 mm guard stopped is stopped at the same period or earlier (79 of
    /// 107 earlier), and of the sets that converge one in 200 is stopped, for the ringing of
    /// its start-up transient.
    pub fn for_scale(scale: f64) -> Self {
        Self {
            bound: 0.6 * scale,
            hold: 0.2,
            floor: 0.07 * scale,
            noise_factor: 4.0,
            reference_factor: 2.0,
            cutoff: 1.0,
            window: 1.0,
            persist: 1.0,
            decay: 0.7,
        }
    }
}

/// Stops a diverging or self-oscillating loop (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct DivergenceGuard {
    settings: GuardSettings,
    hold: usize,
    persist: usize,
    above: usize,
    oscillating: usize,
    hp_e: HighPass,
    hp_r: HighPass,
    fast_e: Window,
    fast_r: Window,
    second: Window,
    history: [Option<Vector3<f64>>; 2],
    noise_var: Option<f64>,
    /// The RMS of the fast error over the last window, one entry per sample.
    rms_history: VecDeque<f64>,
}

impl DivergenceGuard {
    /// The guard of a task in `workspace` at period `dt` s (module docs).
    pub fn for_workspace(workspace: &HalfEllipsoid, dt: f64) -> Self {
        let [a, b, _] = workspace.semi_axes;
        Self::new(GuardSettings::for_scale(0.5 * (a + b)), dt)
    }

    /// A guard with these settings at period `dt` s.
    pub fn new(settings: GuardSettings, dt: f64) -> Self {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.02 };
        let samples = |s: f64| ((s / dt).round() as usize).max(1);
        // the high-pass must stay below Nyquist
        let cutoff = settings.cutoff.min(0.4 / dt);
        let w = samples(settings.window);
        Self {
            settings,
            hold: samples(settings.hold),
            persist: samples(settings.persist),
            above: 0,
            oscillating: 0,
            hp_e: HighPass::new(cutoff, dt),
            hp_r: HighPass::new(cutoff, dt),
            fast_e: Window::new(w),
            fast_r: Window::new(w),
            second: Window::new(w),
            history: [None; 2],
            noise_var: None,
            rms_history: VecDeque::with_capacity(w + 1),
        }
    }

    /// The settings.
    pub fn settings(&self) -> &GuardSettings {
        &self.settings
    }

    /// The oscillation limit now, mm: `max(floor, 4 σ̂, κ s_r)`.
    pub fn limit(&self) -> f64 {
        let s = &self.settings;
        let noise = self.noise_var.map_or(0.0, f64::sqrt) * s.noise_factor;
        s.floor
            .max(noise)
            .max(s.reference_factor * self.fast_r.mean().sqrt())
    }

    /// The noise estimate σ̂ so far, mm (`None` before a full window).
    pub fn noise(&self) -> Option<f64> {
        self.noise_var.map(f64::sqrt)
    }
}

impl Guard for DivergenceGuard {
    fn check(&mut self, row: &LogRow) -> Option<TripReason> {
        let p = row.tip?;
        let e = row.reference - p;
        let error = e.norm();
        // a NaN error counts as above the bound
        if error.is_nan() || error > self.settings.bound {
            self.above += 1;
        } else {
            self.above = 0;
        }
        if self.above >= self.hold {
            return Some(TripReason::Divergence {
                error,
                bound: self.settings.bound,
            });
        }
        if !error.is_finite() {
            return None;
        }
        // the fast parts of the error and of the reference
        let fe = self.hp_e.step(&e);
        let fr = self.hp_r.step(&row.reference);
        self.fast_e.push(fe.norm_squared());
        self.fast_r.push(fr.norm_squared());
        // the noise: Δ²e of consecutive measured samples
        if let [Some(e1), Some(e2)] = self.history {
            let d2 = e - 2.0 * e1 + e2;
            self.second.push(d2.norm_squared() / 6.0);
            if self.second.full() {
                let v = self.second.mean();
                self.noise_var = Some(self.noise_var.map_or(v, |n| n.min(v)));
            }
        }
        self.history = [Some(e), self.history[0]];
        if !self.fast_e.full() {
            return None;
        }
        let rms = self.fast_e.mean().sqrt();
        let limit = self.limit();
        // the RMS one window earlier (none yet: not decaying)
        let earlier = if self.rms_history.len() == self.fast_e.n {
            self.rms_history.pop_front()
        } else {
            None
        };
        self.rms_history.push_back(rms);
        let sustained = earlier.is_none_or(|r| rms >= self.settings.decay * r);
        if rms > limit && sustained {
            self.oscillating += 1;
        } else {
            self.oscillating = 0;
        }
        (self.oscillating >= self.persist).then_some(TripReason::Oscillation { rms, limit })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn the_high_pass_has_the_butterworth_gain() {
        // |H(jω)| = (f/fc)² / √(1 + (f/fc)⁴) for the analogue prototype; the bilinear
        // transform prewarped at fc matches it exactly at fc (−3 dB) and closely below
        // Nyquist/4
        let dt = 0.02;
        for f in [0.25, 0.5, 1.0, 2.0, 4.0] {
            let mut hp = HighPass::new(1.0, dt);
            let n = 20_000;
            let (mut sx, mut sy) = (0.0, 0.0);
            for k in 0..n {
                let x = (2.0 * std::f64::consts::PI * f * k as f64 * dt).sin();
                let y = hp.step(&Vector3::new(x, 0.0, 0.0))[0];
                if k > n / 2 {
                    sx += x * x;
                    sy += y * y;
                }
            }
            let gain = (sy / sx).sqrt();
            // the digital filter's exact gain: evaluate H(z) at z = e^{jωdt}
            let hp = HighPass::new(1.0, dt);
            let w = 2.0 * std::f64::consts::PI * f * dt;
            let z = nalgebra::Complex::new(w.cos(), w.sin());
            let z1 = z.inv();
            let num = hp.b[0] + hp.b[1] * z1 + hp.b[2] * z1 * z1;
            let den = 1.0 + hp.a[0] * z1 + hp.a[1] * z1 * z1;
            assert_relative_eq!(gain, (num / den).norm(), max_relative = 2e-3);
            if (f - 1.0_f64).abs() < 1e-12 {
                assert_relative_eq!(gain, std::f64::consts::FRAC_1_SQRT_2, max_relative = 2e-3);
            }
        }
    }

    fn row(reference: Vector3<f64>, tip: Vector3<f64>) -> LogRow {
        LogRow {
            t: 0.0,
            reference,
            tip: Some(tip),
            p_ff: crate::chambers::Pressures::zeros(crate::chambers::Channels::THREE),
            p_fb: crate::chambers::Pressures::zeros(crate::chambers::Channels::THREE),
            command: crate::chambers::Pressures::zeros(crate::chambers::Channels::THREE),
            saturated: false,
            truth: None,
            event: None,
        }
    }

    #[test]
    fn a_lagging_tip_on_a_fast_reference_is_not_an_oscillation() {
        // the tip follows a 0.4 Hz, 60 mm circle 0.3 s late: 30 mm of error, all the
        // reference's
        let mut g = DivergenceGuard::new(GuardSettings::for_scale(100.0), 0.02);
        let circle = |t: f64| {
            let w = 2.0 * std::f64::consts::PI * 0.4 * t;
            Vector3::new(60.0 * w.cos(), 60.0 * w.sin(), 200.0)
        };
        for k in 0..3000 {
            let t = k as f64 * 0.02;
            assert_eq!(g.check(&row(circle(t), circle(t - 0.3))), None, "k = {k}");
        }
    }

    #[test]
    fn a_three_hertz_limit_cycle_trips_within_two_seconds() {
        let mut g = DivergenceGuard::new(GuardSettings::for_scale(100.0), 0.02);
        let r = Vector3::new(0.0, 0.0, 200.0);
        let mut tripped = None;
        for k in 0..500 {
            let t = k as f64 * 0.02;
            let osc = 20.0 * (2.0 * std::f64::consts::PI * 3.0 * t).sin();
            if let Some(reason) = g.check(&row(r, r + Vector3::new(osc, 0.0, 0.0))) {
                tripped = Some((k, reason));
                break;
            }
        }
        let (k, reason) = tripped.expect("tripped");
        assert!(matches!(reason, TripReason::Oscillation { .. }), "{reason}");
        // a full window (the 50th sample, k = 49) then 50 samples above the limit: k = 98,
        // 1.96 s after the start
        assert_eq!(k, 98, "tripped at sample {k}");
    }

    #[test]
    fn the_noise_raises_the_floor() {
        // white noise of σ = 5 mm per axis: ‖HP(e)‖ is about 8 mm RMS, above the
        // workspace floor of 5 mm, but the noise term (4 σ̂ ≈ 35 mm) keeps it from tripping
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = Normal::new(0.0, 5.0).unwrap();
        let mut g = DivergenceGuard::new(GuardSettings::for_scale(100.0), 0.02);
        let r = Vector3::new(0.0, 0.0, 200.0);
        for _ in 0..2000 {
            let tip = r + Vector3::from_fn(|_, _| n.sample(&mut rng));
            assert_eq!(g.check(&row(r, tip)), None);
        }
        let sigma = g.noise().unwrap();
        // the vector noise has σ √3 = 8.66 mm; the minimum over 2000 overlapping 1 s windows
        // sits below it (by about 3 standard errors of a 150-degree-of-freedom estimate: an
        // oscillation can only raise a window's value, so the quietest one is the noise)
        assert!((6.0..9.0).contains(&sigma), "σ̂ = {sigma}");
    }

    #[test]
    fn a_growing_error_trips_the_bound_after_the_hold() {
        let mut g = DivergenceGuard::new(GuardSettings::for_scale(100.0), 0.02);
        let r = Vector3::new(0.0, 0.0, 200.0);
        let mut at = None;
        for k in 0..200 {
            let off = 1.05f64.powi(k);
            if let Some(reason) = g.check(&row(r, r + Vector3::new(off, 0.0, 0.0))) {
                at = Some((k, reason));
                break;
            }
        }
        let (k, reason) = at.unwrap();
        // 60 mm first exceeded at k = 84 (1.05^84 = 60.2), ten samples in a row: 93
        assert_eq!(k, 93, "{reason}");
        assert!(matches!(reason, TripReason::Divergence { .. }));
    }
}
