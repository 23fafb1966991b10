//! The OptiTrack-like motion capture (docs/simulator.md §4): three base and three tip markers,
//! per-marker noise, i.i.d. dropouts and occlusion bursts, and the tip position computed in
//! the actuator frame the base markers define (docs/conventions.md, "The actuator frame").
//!
//! Frame: `o = mean(β)`, `x̂ = (β1 − o)/‖·‖`, `ẑ = n̂((β2 − β1) × (β3 − β1))`, `ŷ = ẑ × x̂`;
//! output `y = R_bᵀ (mean(τ) − o)` with `R_b = [x̂ ŷ ẑ]`.

use nalgebra::{Matrix3, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::params::Mocap;

/// Frame period of the cameras, s (docs/simulator.md §4: 50 Hz). [`MocapRig::with_frame_period`]
/// runs them at another rate (a Motive stream at 120 Hz in `softctl rig-sim --rate 120`).
pub const FRAME_PERIOD: f64 = 0.02;

/// One camera frame as the cameras saw it: the noisy markers in the base frame, m, which
/// of them were missing, and the tip the frame gives (docs/simulator.md §4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exposure {
    /// Base markers β1, β2, β3 with noise, m.
    pub base: [Vector3<f64>; 3],
    /// Tip markers τ1, τ2, τ3 with noise, m.
    pub tip_markers: [Vector3<f64>; 3],
    /// i.i.d. dropouts: marker not seen, in the order β1, β2, β3, τ1, τ2, τ3.
    pub dropped: [bool; 6],
    /// Tip markers τ1, τ2, τ3 inside an occlusion burst.
    pub occluded: [bool; 3],
    /// `R_bᵀ(mean(τ) − o)` from the noisy markers, m; `None` if any marker is dropped or
    /// occluded.
    pub tip: Option<Vector3<f64>>,
}

/// The marker layout of one unit and the dropout process.
#[derive(Debug, Clone)]
pub struct MocapRig {
    /// Base markers in the base frame, m (placement errors included).
    base: [Vector3<f64>; 3],
    /// Tip markers in the tip-plate frame (origin at the top face centre), m.
    tip: [Vector3<f64>; 3],
    sigma: f64,
    drop: f64,
    p_start: f64,
    p_stop: f64,
    occluded: [bool; 3],
}

impl MocapRig {
    /// Builds the rig from the mocap parameters: markers 120° apart at radius `r_marker`
    /// (marker 1 on +X), tip markers `tip_marker_height` above the tip plate; cameras at
    /// [`FRAME_PERIOD`].
    pub fn new(p: &Mocap) -> Self {
        Self::with_frame_period(p, FRAME_PERIOD)
    }

    /// As [`MocapRig::new`] with cameras exposing every `period` s. The dropout
    /// probability is per marker and frame (docs/simulator.md §4); the occlusion bursts are
    /// specified in seconds (`occ_rate` per s, mean length `occ_len` s), so their per-frame
    /// start and stop probabilities scale with the period.
    pub fn with_frame_period(p: &Mocap, period: f64) -> Self {
        let at = |k: usize, z: f64, err: &[f64; 3]| {
            let a = (120.0 * k as f64).to_radians();
            Vector3::new(
                p.r_marker * a.cos() + err[0],
                p.r_marker * a.sin() + err[1],
                z + err[2],
            )
        };
        Self {
            base: std::array::from_fn(|k| at(k, 0.0, &p.base_marker_error[k])),
            tip: std::array::from_fn(|k| at(k, p.tip_marker_height, &p.tip_marker_error[k])),
            sigma: p.sigma,
            drop: p.drop,
            p_start: p.occ_rate * period,
            p_stop: (period / p.occ_len).min(1.0),
            occluded: [false; 3],
        }
    }

    /// One camera frame: the tip position in the actuator frame, m, or `None` when a marker
    /// is missing (dropout or occlusion burst). `tip` and `r` are the tip plate's pose.
    pub fn expose<R: Rng>(
        &mut self,
        tip: &Vector3<f64>,
        r: &Matrix3<f64>,
        rng: &mut R,
    ) -> Option<Vector3<f64>> {
        self.expose_markers(tip, r, rng).tip
    }

    /// One camera frame with its raw markers: what [`MocapRig::expose`] returns, plus the
    /// noisy marker positions and which markers were missing. The same random draws as
    /// [`MocapRig::expose`], in the same order, so either gives the same stream.
    pub fn expose_markers<R: Rng>(
        &mut self,
        tip: &Vector3<f64>,
        r: &Matrix3<f64>,
        rng: &mut R,
    ) -> Exposure {
        let mut noise = || -> Vector3<f64> {
            if self.sigma > 0.0 {
                let n: [f64; 3] = std::array::from_fn(|_| rng.sample(StandardNormal));
                Vector3::from(n) * self.sigma
            } else {
                Vector3::zeros()
            }
        };
        let tau: [Vector3<f64>; 3] = std::array::from_fn(|k| tip + r * self.tip[k] + noise());
        let beta: [Vector3<f64>; 3] = std::array::from_fn(|k| self.base[k] + noise());
        let y = frame_position(&beta, &tau);
        // draw i decides marker i of β1, β2, β3, τ1, τ2, τ3
        let dropped: [bool; 6] = std::array::from_fn(|_| rng.random::<f64>() < self.drop);
        for k in 0..3 {
            let u: f64 = rng.random();
            self.occluded[k] = if self.occluded[k] {
                u >= self.p_stop
            } else {
                u < self.p_start
            };
        }
        let missing = dropped.iter().chain(&self.occluded).any(|&m| m);
        Exposure {
            base: beta,
            tip_markers: tau,
            dropped,
            occluded: self.occluded,
            tip: (!missing).then_some(y),
        }
    }

    /// The noise-free, dropout-free measurement of the same pose, m.
    pub fn ideal(&self, tip: &Vector3<f64>, r: &Matrix3<f64>) -> Vector3<f64> {
        let tau: [Vector3<f64>; 3] = std::array::from_fn(|k| tip + r * self.tip[k]);
        frame_position(&self.base, &tau)
    }
}

/// Tip position `R_bᵀ(mean(τ) − o)` in the frame defined by the base markers `beta`.
pub fn frame_position(beta: &[Vector3<f64>; 3], tau: &[Vector3<f64>; 3]) -> Vector3<f64> {
    let o = (beta[0] + beta[1] + beta[2]) / 3.0;
    let ex = (beta[0] - o).normalize();
    let ez = (beta[1] - beta[0]).cross(&(beta[2] - beta[0])).normalize();
    let ey = ez.cross(&ex);
    let rb = Matrix3::from_columns(&[ex, ey, ez]);
    rb.transpose() * ((tau[0] + tau[1] + tau[2]) / 3.0 - o)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::SimParams;
    use approx::assert_relative_eq;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn ideal_markers_give_the_plate_point_plus_marker_height() {
        let rig = MocapRig::new(&SimParams::default().mocap);
        let r = crate::kinematics::rotation(0.4, -0.1);
        let tip = Vector3::new(0.01, -0.02, 0.18);
        assert_relative_eq!(
            rig.ideal(&tip, &r),
            tip + r.column(2) * 0.006,
            epsilon = 1e-15
        );
    }

    #[test]
    fn frame_is_invariant_to_moving_the_whole_rig() {
        // rotate and translate every marker rigidly: the measured tip must not change
        let beta = [
            Vector3::new(0.035, 0.001, 0.0),
            Vector3::new(-0.017, 0.03, 0.0005),
            Vector3::new(-0.018, -0.031, -0.0003),
        ];
        let tau = [
            Vector3::new(0.05, 0.0, 0.19),
            Vector3::new(0.0, 0.04, 0.2),
            Vector3::new(0.01, -0.03, 0.195),
        ];
        let y = frame_position(&beta, &tau);
        let rot = crate::kinematics::rotation(0.7, 1.1);
        let shift = Vector3::new(1.0, -2.0, 0.5);
        let mv = |v: &Vector3<f64>| rot * v + shift;
        let y2 = frame_position(&beta.each_ref().map(mv), &tau.each_ref().map(mv));
        assert_relative_eq!(y, y2, epsilon = 1e-12);
    }

    #[test]
    fn dropout_rates_match_the_spec() {
        // valid fraction ≈ (1 − p)^6 × (fraction of time no tip marker is occluded);
        // occlusion duty per marker ≈ rate · len = 1/1200
        let mut rig = MocapRig::new(&SimParams::default().mocap);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (tip, r) = (Vector3::new(0.0, 0.0, 0.2), Matrix3::identity());
        let n = 200_000;
        let valid = (0..n)
            .filter(|_| rig.expose(&tip, &r, &mut rng).is_some())
            .count() as f64
            / n as f64;
        let expect = (1.0f64 - 0.002).powi(6) * (1.0 - 3.0 / 1200.0);
        assert!(
            (valid - expect).abs() < 0.002,
            "valid {valid} expected {expect}"
        );
    }

    #[test]
    fn occlusion_bursts_last_the_same_seconds_at_any_frame_rate() {
        // a burst every 2 s of mean 100 ms per marker: duty ≈ 0.1 / 2.1, bursts ≈ 0.1 s long
        let mut p = SimParams::default().mocap;
        p.drop = 0.0;
        p.occ_rate = 0.5;
        let (tip, r) = (Vector3::new(0.0, 0.0, 0.2), Matrix3::identity());
        for hz in [50.0, 120.0] {
            let mut rig = MocapRig::with_frame_period(&p, 1.0 / hz);
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let n = (20_000.0 * hz) as usize;
            let (mut occluded, mut bursts, mut was) = (0usize, 0usize, false);
            for _ in 0..n {
                let now = rig.expose_markers(&tip, &r, &mut rng).occluded[0];
                occluded += usize::from(now);
                bursts += usize::from(now && !was);
                was = now;
            }
            let duty = occluded as f64 / n as f64;
            let length = occluded as f64 / hz / bursts as f64;
            assert!((duty - 0.1 / 2.1).abs() < 0.006, "{hz} Hz: duty {duty}");
            assert!(
                (length - 0.1).abs() < 0.012,
                "{hz} Hz: bursts of {length} s"
            );
        }
    }

    #[test]
    fn marker_noise_averages_to_sigma_over_root_3_per_axis() {
        // with the tip at the frame origin the lever arm of the frame's tilt noise vanishes:
        // the tip is the mean of 3 markers, the origin the mean of 3 more, so sd = σ √(2/3)
        let mut p = SimParams::default().mocap;
        p.drop = 0.0;
        p.occ_rate = 0.0;
        let mut rig = MocapRig::new(&p);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (tip, r) = (Vector3::new(0.0, 0.0, -0.006), Matrix3::identity());
        let xs: Vec<f64> = (0..20_000)
            .map(|_| rig.expose(&tip, &r, &mut rng).unwrap().x)
            .collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
        let expect = 0.15e-3 * (2.0f64 / 3.0).sqrt();
        assert!(
            (sd - expect).abs() < 0.1 * expect,
            "sd {sd} expected about {expect}"
        );
    }
}
