//! The staircase pressure excitation used to collect training data (Kumar & Barth,
//! Section III-A, Fig. 4): each chamber's command is drawn independently and uniformly in
//! `[p_min, p_max]` and held for `hold` seconds.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::chambers::{Channels, Pressures};

/// Settings of a staircase excitation. Times in s, pressures in kPa gauge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StaircaseConfig {
    /// Length of the record, s (paper: 500).
    pub seconds: f64,
    /// Hold time of each level, s (paper: 3).
    pub hold: f64,
    /// Lowest level, kPa.
    pub p_min: f64,
    /// Highest level, kPa (paper: 241).
    pub p_max: f64,
    /// Seed of the level draw.
    pub seed: u64,
    /// Chamber count: one level per chamber per hold (absent in a sidecar: 3).
    #[serde(default = "three")]
    pub channels: Channels,
}

fn three() -> Channels {
    Channels::THREE
}

impl Default for StaircaseConfig {
    fn default() -> Self {
        Self {
            seconds: 500.0,
            hold: 3.0,
            p_min: 0.0,
            p_max: crate::P_MAX_KPA,
            seed: 0,
            channels: Channels::THREE,
        }
    }
}

/// A staircase setting that makes no sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExcitationError {
    /// Duration not positive or not finite.
    #[error("duration must be a positive number of seconds, got {0}")]
    BadDuration(f64),
    /// Hold not positive, not finite, or shorter than one sample.
    #[error("hold must be at least one sample period ({dt} s), got {hold}")]
    BadHold {
        /// The hold, s.
        hold: f64,
        /// The sample period, s.
        dt: f64,
    },
    /// Hold longer than the whole run.
    #[error("hold ({hold} s) is longer than the run ({seconds} s)")]
    HoldLongerThanRun {
        /// The hold, s.
        hold: f64,
        /// The run, s.
        seconds: f64,
    },
    /// The pressure range is empty or not finite.
    #[error("pressure range [{p_min}, {p_max}] kPa is not a valid interval")]
    BadRange {
        /// Lower bound, kPa.
        p_min: f64,
        /// Upper bound, kPa.
        p_max: f64,
    },
}

impl StaircaseConfig {
    /// Checks the settings against the sample period `dt`.
    pub fn validate(&self, dt: f64) -> Result<(), ExcitationError> {
        if !(self.seconds.is_finite() && self.seconds > 0.0) {
            return Err(ExcitationError::BadDuration(self.seconds));
        }
        if !(self.hold.is_finite() && self.hold >= dt * (1.0 - 1e-9)) {
            return Err(ExcitationError::BadHold {
                hold: self.hold,
                dt,
            });
        }
        if self.hold > self.seconds {
            return Err(ExcitationError::HoldLongerThanRun {
                hold: self.hold,
                seconds: self.seconds,
            });
        }
        if !(self.p_min.is_finite()
            && self.p_max.is_finite()
            && self.p_min >= 0.0
            && self.p_min <= self.p_max)
        {
            return Err(ExcitationError::BadRange {
                p_min: self.p_min,
                p_max: self.p_max,
            });
        }
        Ok(())
    }
}

/// A staircase of pressure levels, sampled at `dt`.
///
/// ```
/// use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
/// let s = Staircase::new(&StaircaseConfig { seconds: 9.0, hold: 3.0, ..Default::default() }, 0.02).unwrap();
/// assert_eq!(s.len(), 450);
/// assert_eq!(s.command(0), s.command(149));
/// assert_ne!(s.command(149), s.command(150));
/// ```
#[derive(Debug, Clone)]
pub struct Staircase {
    levels: Vec<Pressures>,
    hold_samples: usize,
    samples: usize,
}

impl Staircase {
    /// Draws the levels: `ceil(samples / hold_samples)` of them, each of the
    /// `config.channels` chambers independently uniform in `[p_min, p_max]` (chamber 1
    /// first), from a ChaCha8 stream seeded with `config.seed` (portable: the same seed
    /// gives the same staircase on every machine).
    pub fn new(config: &StaircaseConfig, dt: f64) -> Result<Self, ExcitationError> {
        config.validate(dt)?;
        let samples = (config.seconds / dt).round() as usize;
        let hold_samples = ((config.hold / dt).round() as usize).max(1);
        let n_levels = samples.div_ceil(hold_samples);
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let span = config.p_max - config.p_min;
        let levels = (0..n_levels)
            .map(|_| {
                Pressures::from_fn(config.channels, |_| {
                    config.p_min + span * rng.random::<f64>()
                })
            })
            .collect();
        Ok(Self {
            levels,
            hold_samples,
            samples,
        })
    }

    /// Number of samples in the record.
    pub fn len(&self) -> usize {
        self.samples
    }

    /// Whether the record has no samples.
    pub fn is_empty(&self) -> bool {
        self.samples == 0
    }

    /// Number of samples per hold.
    pub fn hold_samples(&self) -> usize {
        self.hold_samples
    }

    /// The levels, one per hold, kPa.
    pub fn levels(&self) -> &[Pressures] {
        &self.levels
    }

    /// The command applied from sample `k` to `k + 1`, kPa.
    pub fn command(&self, k: usize) -> Pressures {
        self.levels[(k / self.hold_samples).min(self.levels.len() - 1)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_uniform_in_range() {
        let cfg = StaircaseConfig {
            seconds: 3000.0,
            hold: 3.0,
            seed: 11,
            ..Default::default()
        };
        let s = Staircase::new(&cfg, 0.02).unwrap();
        assert_eq!(s.levels().len(), 1000);
        let all: Vec<f64> = s.levels().iter().flatten().copied().collect();
        assert!(all.iter().all(|&p| (0.0..=241.0).contains(&p)));
        // mean of U(0, 241) is 120.5 with standard error 241/sqrt(12*3000) = 1.27 kPa
        let mean = all.iter().sum::<f64>() / all.len() as f64;
        assert!((mean - 120.5).abs() < 5.0, "mean {mean}");
        // quarter counts near 750 each (binomial sd ~ 24)
        for q in 0..4 {
            let lo = 241.0 * q as f64 / 4.0;
            let n = all.iter().filter(|&&p| p >= lo && p < lo + 60.25).count();
            assert!((n as f64 - 750.0).abs() < 120.0, "quarter {q}: {n}");
        }
    }

    #[test]
    fn same_seed_same_levels_other_seed_other_levels() {
        let cfg = StaircaseConfig {
            seconds: 30.0,
            ..Default::default()
        };
        let a = Staircase::new(&cfg, 0.02).unwrap();
        let b = Staircase::new(&cfg, 0.02).unwrap();
        let c = Staircase::new(&StaircaseConfig { seed: 1, ..cfg }, 0.02).unwrap();
        assert_eq!(a.levels(), b.levels());
        assert_ne!(a.levels(), c.levels());
    }

    #[test]
    fn refuses_nonsense() {
        let ok = StaircaseConfig::default();
        let bad = |c: StaircaseConfig| c.validate(0.02).unwrap_err();
        assert!(matches!(
            bad(StaircaseConfig {
                seconds: -1.0,
                ..ok.clone()
            }),
            ExcitationError::BadDuration(_)
        ));
        assert!(matches!(
            bad(StaircaseConfig {
                seconds: f64::NAN,
                ..ok.clone()
            }),
            ExcitationError::BadDuration(_)
        ));
        assert!(matches!(
            bad(StaircaseConfig {
                hold: 0.0,
                ..ok.clone()
            }),
            ExcitationError::BadHold { .. }
        ));
        assert!(matches!(
            bad(StaircaseConfig {
                hold: 600.0,
                ..ok.clone()
            }),
            ExcitationError::HoldLongerThanRun { .. }
        ));
        assert!(matches!(
            bad(StaircaseConfig {
                p_min: 10.0,
                p_max: 5.0,
                ..ok
            }),
            ExcitationError::BadRange { .. }
        ));
    }
}
