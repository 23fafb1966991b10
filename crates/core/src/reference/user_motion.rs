//! Recorded-like user motion for the user-guided experiments of Section IV-B of Kumar &
//! Barth (Fig. 9): a smooth and a step-like hand motion, with peak reference accelerations
//! of 9.18 and 25.92 m/s² in the paper (RMSE 10.1 and 16.8 mm).
//!
//! Without a handheld marker, the paths are generated deterministically from a seed:
//! random waypoints `q_j` inside the [`ReachableBand`] joined by quintic smoothstep
//! transitions,
//!
//! ```text
//! p(t) = q_0 + Σ_j (q_j − q_{j−1}) σ((t − t_j) / T + ½),   σ(u) = 10u³ − 15u⁴ + 6u⁵ on [0, 1]
//! ```
//!
//! with transition times `t_j` spaced by `Δ` and one transition length `T` for all of them.
//! Because every transition has the same `T` and the `t_j` increase, the weights of the
//! `q_j` in `p(t)` are non-negative and sum to one: `p(t)` is a convex combination of
//! waypoints, so it stays inside the band (convex: a flat floor under a concave ceiling,
//! inside an ellipse) and the projection never acts on it.
//!
//! | style | `Δ` (base) | `T` (base) | looks like |
//! |---|---|---|---|
//! | [`MotionStyle::Smooth`] | 0.5 s | 1.0 s (transitions overlap) | continuous wandering |
//! | [`MotionStyle::StepLike`] | 1.0 s | 0.12 s | holds and quick jumps |
//!
//! Both time constants are then scaled by one factor `s` (accelerations scale as `1/s²`)
//! until the *measured* peak acceleration — the largest `‖p_{k+1} − 2p_k + p_{k−1}‖ / dt²`
//! over the 50 Hz samples, as one would measure it from motion capture — is the target to
//! 0.5 %. The first `hold` seconds stay at the first waypoint.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::reference::trajectory::ReachableBand;

/// The kind of user motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotionStyle {
    /// Continuous wandering (the paper's smooth motion, 9.18 m/s² peak).
    Smooth,
    /// Holds and quick jumps (the paper's step-like motion, 25.92 m/s² peak).
    StepLike,
}

/// Settings of a generated user motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UserMotionConfig {
    /// Style.
    pub style: MotionStyle,
    /// Seed of the waypoints.
    pub seed: u64,
    /// Length of the path after the hold, s.
    pub seconds: f64,
    /// Hold at the first waypoint before the motion, s.
    pub hold: f64,
    /// Target peak acceleration, mm/s² (the paper: 9180 smooth, 25920 step-like).
    pub peak_acceleration: f64,
    /// Sample period, s.
    pub dt: f64,
}

impl UserMotionConfig {
    /// The paper's smooth motion: 9.18 m/s² peak, 30 s.
    pub fn paper_smooth() -> Self {
        Self {
            style: MotionStyle::Smooth,
            seed: 1,
            seconds: 30.0,
            hold: 2.0,
            peak_acceleration: 9180.0,
            dt: crate::DT,
        }
    }

    /// The paper's step-like motion: 25.92 m/s² peak, 30 s.
    pub fn paper_step_like() -> Self {
        Self {
            style: MotionStyle::StepLike,
            peak_acceleration: 25920.0,
            ..Self::paper_smooth()
        }
    }

    /// Checks every field is finite and positive (the hold may be 0).
    pub fn validate(&self) -> Result<(), UserMotionError> {
        for (field, value, ok) in [
            (
                "seconds",
                self.seconds,
                self.seconds > 0.0 && self.seconds <= 3600.0,
            ),
            ("hold", self.hold, self.hold >= 0.0 && self.hold <= 3600.0),
            (
                "peak_acceleration",
                self.peak_acceleration,
                self.peak_acceleration > 0.0,
            ),
            ("dt", self.dt, self.dt > 0.0 && self.dt <= 1.0),
        ] {
            if !(value.is_finite() && ok) {
                return Err(UserMotionError::BadConfig { field, value });
            }
        }
        Ok(())
    }
}

/// Why a user motion could not be generated.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UserMotionError {
    /// A setting out of range.
    #[error("user motion: {field} = {value} is out of range")]
    BadConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The band is too small to move in (all waypoints coincide).
    #[error("user motion: the reachable band leaves no room to move")]
    NoRoom,
}

/// A generated path: 50 Hz samples and the measured peak acceleration.
#[derive(Debug, Clone, PartialEq)]
pub struct UserMotion {
    /// `(t, p)` samples, s and mm.
    pub samples: Vec<(f64, Vector3<f64>)>,
    /// Measured peak acceleration of the samples, mm/s².
    pub peak_acceleration: f64,
    /// The time scale `s` applied to the base time constants.
    pub time_scale: f64,
}

impl UserMotion {
    /// The samples as a path file, `t,x,y,z` (s, mm), one row a line.
    pub fn to_path_csv(&self) -> String {
        let mut s = String::from(crate::reference::trajectory::PATH_HEADER);
        s.push('\n');
        for (t, p) in &self.samples {
            s.push_str(&format!("{t:.6},{:.4},{:.4},{:.4}\n", p.x, p.y, p.z));
        }
        s
    }
}

/// The largest `‖p_{k+1} − 2p_k + p_{k−1}‖ / dt²` of uniformly sampled positions (mm, s),
/// mm/s²; 0 for fewer than three samples.
pub fn peak_acceleration(positions: &[Vector3<f64>], dt: f64) -> f64 {
    positions
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).norm() / (dt * dt))
        .fold(0.0, f64::max)
}

fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
}

/// A uniform random point of the band (rejection from its bounding box, then the band's
/// centre if 1000 draws all miss).
fn waypoint(band: &ReachableBand, rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let ws = band.workspace();
    let (x0, y0) = band.axis();
    let r = crate::reference::trajectory::RADIAL_FRACTION;
    let (a, b) = (ws.semi_axes[0] * r, ws.semi_axes[1] * r);
    let top = band.ceiling(x0, y0);
    for _ in 0..1000 {
        let p = Vector3::new(
            x0 + a * rng.random_range(-1.0..1.0),
            y0 + b * rng.random_range(-1.0..1.0),
            rng.random_range(band.floor()..top.max(band.floor() + 1e-9)),
        );
        if band.contains(&p) {
            return p;
        }
    }
    Vector3::new(x0, y0, 0.5 * (band.floor() + top))
}

/// Samples the waypoint path with time scale `s`.
fn sample(
    waypoints: &[Vector3<f64>],
    base_interval: f64,
    base_transition: f64,
    s: f64,
    config: &UserMotionConfig,
) -> Vec<(f64, Vector3<f64>)> {
    let n = ((config.hold + config.seconds) / config.dt).round() as usize;
    let (interval, transition) = (base_interval * s, base_transition * s);
    (0..=n)
        .map(|k| {
            let t = k as f64 * config.dt;
            let mut p = waypoints[0];
            for (j, w) in waypoints.windows(2).enumerate() {
                // transition j is centred at t_j = hold + T/2 + j Δ
                let tj = config.hold + 0.5 * transition + j as f64 * interval;
                let u = (t - tj) / transition + 0.5;
                if u <= 0.0 {
                    break;
                }
                p += (w[1] - w[0]) * smoothstep(u);
            }
            (t, p)
        })
        .collect()
}

/// Generates a user motion in `band` (see the module doc).
///
/// ```
/// use nalgebra::Vector3;
/// use softctl_core::reference::trajectory::ReachableBand;
/// use softctl_core::reference::user_motion::{UserMotionConfig, user_motion};
/// use softctl_core::reference::workspace::HalfEllipsoid;
/// let ws = HalfEllipsoid::new(Vector3::new(0.1, 1.1, 173.4), Vector3::new(102.0, 102.0, 64.0)).unwrap();
/// let band = ReachableBand::new(&ws, Vector3::new(0.0, 0.0, 202.0)).unwrap();
/// let m = user_motion(&band, &UserMotionConfig::paper_step_like()).unwrap();
/// assert!((m.peak_acceleration / 25920.0 - 1.0).abs() < 0.005);
/// assert!(m.samples.iter().all(|(_, p)| band.contains(p)));
/// ```
pub fn user_motion(
    band: &ReachableBand,
    config: &UserMotionConfig,
) -> Result<UserMotion, UserMotionError> {
    config.validate()?;
    let (base_interval, base_transition) = match config.style {
        MotionStyle::Smooth => (0.5, 1.0),
        MotionStyle::StepLike => (1.0, 0.12),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    // enough waypoints for the shortest time scale the search may try (s ≥ 0.05)
    let count = (config.seconds / (base_interval * 0.05)).ceil() as usize + 2;
    let count = count.min(200_000);
    let waypoints: Vec<Vector3<f64>> = (0..count).map(|_| waypoint(band, &mut rng)).collect();
    let measure = |s: f64| {
        let samples = sample(&waypoints, base_interval, base_transition, s, config);
        let positions: Vec<Vector3<f64>> = samples.iter().map(|x| x.1).collect();
        (peak_acceleration(&positions, config.dt), samples)
    };
    // accelerations scale as 1/s²: fixed-point steps s ← s·√(a/a*), then bisection on
    // the sampled value if the fixed point oscillates (sampling makes it not exactly 1/s²)
    let mut s = 1.0;
    // (time scale, measured peak, samples) of the closest try
    type Try = (f64, f64, Vec<(f64, Vector3<f64>)>);
    let mut best: Option<Try> = None;
    for _ in 0..40 {
        let (a, samples) = measure(s);
        if a.is_nan() || a <= 0.0 {
            return Err(UserMotionError::NoRoom);
        }
        let err = (a / config.peak_acceleration - 1.0).abs();
        if best
            .as_ref()
            .is_none_or(|b| err < (b.1 / config.peak_acceleration - 1.0).abs())
        {
            best = Some((s, a, samples));
        }
        if err < 0.005 {
            break;
        }
        s = (s * (a / config.peak_acceleration).sqrt()).clamp(0.05, 100.0);
    }
    let (time_scale, peak, samples) = best.ok_or(UserMotionError::NoRoom)?;
    Ok(UserMotion {
        samples,
        peak_acceleration: peak,
        time_scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::workspace::HalfEllipsoid;

    fn band() -> ReachableBand {
        let ws = HalfEllipsoid::new(
            Vector3::new(0.1, 1.1, 173.4),
            Vector3::new(102.0, 102.0, 64.0),
        )
        .unwrap();
        ReachableBand::new(&ws, Vector3::new(0.0, 0.0, 202.0)).unwrap()
    }

    #[test]
    fn both_styles_hit_their_peak_and_stay_in_the_band() {
        for config in [
            UserMotionConfig::paper_smooth(),
            UserMotionConfig::paper_step_like(),
        ] {
            let m = user_motion(&band(), &config).unwrap();
            let rel = m.peak_acceleration / config.peak_acceleration - 1.0;
            assert!(
                rel.abs() < 0.005,
                "{:?}: {}",
                config.style,
                m.peak_acceleration
            );
            assert!(m.samples.iter().all(|(_, p)| band().contains(p)));
            assert_eq!(m.samples.len(), 1601);
            // the hold: the first 2 s stand still
            assert_eq!(m.samples[0].1, m.samples[99].1);
        }
    }

    #[test]
    fn same_seed_same_path_other_seed_other_path() {
        let c = UserMotionConfig::paper_smooth();
        let a = user_motion(&band(), &c).unwrap();
        assert_eq!(a, user_motion(&band(), &c).unwrap());
        let b = user_motion(&band(), &UserMotionConfig { seed: 2, ..c }).unwrap();
        assert_ne!(a.samples, b.samples);
    }

    #[test]
    fn bad_settings_are_refused() {
        for c in [
            UserMotionConfig {
                seconds: f64::NAN,
                ..UserMotionConfig::paper_smooth()
            },
            UserMotionConfig {
                peak_acceleration: -1.0,
                ..UserMotionConfig::paper_smooth()
            },
            UserMotionConfig {
                dt: 0.0,
                ..UserMotionConfig::paper_smooth()
            },
        ] {
            assert!(matches!(
                user_motion(&band(), &c),
                Err(UserMotionError::BadConfig { .. })
            ));
        }
    }

    #[test]
    fn the_step_like_motion_is_mostly_holds() {
        let m = user_motion(&band(), &UserMotionConfig::paper_step_like()).unwrap();
        let still = m
            .samples
            .windows(2)
            .filter(|w| (w[1].1 - w[0].1).norm() < 1e-6)
            .count();
        assert!(still as f64 > 0.6 * m.samples.len() as f64, "{still}");
    }
}
