//! The staircase pressure excitation used to collect training data (Kumar & Barth,
//! Section III-A, Fig. 4): each chamber's command is drawn independently and uniformly in
//! `[p_min, p_max]` and held for `hold` seconds.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::chambers::{Channels, MAX_CHANNELS, Pressures};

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

/// A sequence of pressure commands, one per sample: what a collection applies.
pub trait CommandSequence {
    /// Number of samples.
    fn samples(&self) -> usize;
    /// The command applied from sample `k` to `k + 1`, kPa.
    fn command_at(&self, k: usize) -> Pressures;
}

impl CommandSequence for Staircase {
    fn samples(&self) -> usize {
        self.len()
    }
    fn command_at(&self, k: usize) -> Pressures {
        self.command(k)
    }
}

impl CommandSequence for Excitation {
    fn samples(&self) -> usize {
        self.len()
    }
    fn command_at(&self, k: usize) -> Pressures {
        self.command(k)
    }
}

/// The excitations `collect` can apply (docs/identification.md, "Data without holds").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ExcitationKind {
    /// The paper's: each chamber's level held for `hold` s (equilibria for the static map).
    #[default]
    Staircase,
    /// Linear ramps between the staircase's levels, one every `hold` s, as Bruder et al.
    /// recorded: no holds, the static map is fitted on quasi-static samples.
    Ramps,
    /// A random binary sequence: each chamber at `p_min` or `p_max`, redrawn every `hold` s
    /// (the staircase's level above or below the middle of the range).
    Prbs,
    /// A linear sine sweep per chamber from 1/record to 1/(2 hold) Hz about the middle of
    /// the range, chamber i phase-shifted by 2π i/n.
    Chirp,
}

/// The chirp's per-chamber sweep rates, relative to the first chamber's: √p / √2 for the
/// first eight primes p. Square roots of distinct primes have no rational relation, so no
/// sum or difference of two rates equals another's: every product of two chambers' sines
/// (the degree-2 basis functions) has its own frequencies.
pub const CHIRP_RATES: [f64; MAX_CHANNELS] = [
    1.0,
    1.224_744_871_391_589,
    1.581_138_830_084_19,
    1.870_828_693_386_971,
    2.345_207_879_911_714,
    2.549_509_756_796_392,
    2.915_475_947_422_65,
    3.082_207_001_484_488,
];

/// An excitation of any [`ExcitationKind`], sampled at the period it was built for. Its
/// levels are those of the [`Staircase`] of the same settings, so one seed gives the same
/// random draws whatever the kind.
#[derive(Debug, Clone)]
pub struct Excitation {
    kind: ExcitationKind,
    stairs: Staircase,
    config: StaircaseConfig,
    dt: f64,
}

impl Excitation {
    /// The excitation `kind` with `config` at period `dt`.
    pub fn new(
        kind: ExcitationKind,
        config: &StaircaseConfig,
        dt: f64,
    ) -> Result<Self, ExcitationError> {
        Ok(Self {
            kind,
            stairs: Staircase::new(config, dt)?,
            config: config.clone(),
            dt,
        })
    }

    /// The kind.
    pub fn kind(&self) -> ExcitationKind {
        self.kind
    }

    /// The staircase its levels come from.
    pub fn staircase(&self) -> &Staircase {
        &self.stairs
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.stairs.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.stairs.is_empty()
    }

    /// The command applied from sample `k` to `k + 1`, kPa, within `[p_min, p_max]`.
    pub fn command(&self, k: usize) -> Pressures {
        let c = &self.config;
        match self.kind {
            ExcitationKind::Staircase => self.stairs.command(k),
            ExcitationKind::Ramps => {
                let h = self.stairs.hold_samples();
                let levels = self.stairs.levels();
                let i = (k / h).min(levels.len() - 1);
                let w = (k % h) as f64 / h as f64;
                match levels.get(i + 1) {
                    Some(next) => levels[i] + (*next - levels[i]) * w,
                    None => levels[i],
                }
            }
            ExcitationKind::Prbs => {
                let mid = 0.5 * (c.p_min + c.p_max);
                self.stairs
                    .command(k)
                    .map(|v| if v >= mid { c.p_max } else { c.p_min })
            }
            ExcitationKind::Chirp => {
                let t = k as f64 * self.dt;
                let (f0, f1) = (1.0 / c.seconds, 0.5 / c.hold);
                // phase of a linear sweep: 2π (f0 t + (f1 − f0) t² / (2T))
                let phase =
                    std::f64::consts::TAU * (f0 * t + (f1 - f0) * t * t / (2.0 * c.seconds));
                let (mid, amp) = (0.5 * (c.p_min + c.p_max), 0.5 * (c.p_max - c.p_min));
                let n = c.channels.get() as f64;
                // each chamber sweeps at its own rate (CHIRP_RATES), so the pressures fill
                // the cube; one sweep phase-shifted per chamber put them all on one
                // ellipse, a two-dimensional set no static map of degree 2 can be fitted on
                Pressures::from_fn(c.channels, |i| {
                    let rate = CHIRP_RATES[i];
                    let shift = std::f64::consts::TAU * i as f64 / n;
                    (mid + amp * (rate * phase + shift).sin()).clamp(c.p_min, c.p_max)
                })
            }
        }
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

    #[test]
    #[allow(clippy::float_cmp)] // the binary levels are the bounds themselves, exactly
    fn every_kind_stays_in_range_and_ramps_join_the_levels() {
        let cfg = StaircaseConfig {
            seconds: 60.0,
            hold: 2.0,
            p_min: 10.0,
            p_max: 200.0,
            channels: Channels::new(4).unwrap(),
            ..Default::default()
        };
        for kind in [
            ExcitationKind::Staircase,
            ExcitationKind::Ramps,
            ExcitationKind::Prbs,
            ExcitationKind::Chirp,
        ] {
            let e = Excitation::new(kind, &cfg, 0.02).unwrap();
            for k in 0..e.len() {
                let c = e.command(k);
                assert_eq!(c.len(), 4);
                assert!(c.iter().all(|v| (10.0..=200.0).contains(v)), "{kind:?} {k}");
            }
        }
        let ramps = Excitation::new(ExcitationKind::Ramps, &cfg, 0.02).unwrap();
        let levels = ramps.staircase().levels();
        // at each hold boundary the ramp is at the level; halfway it is the mean of two
        assert_eq!(ramps.command(100), levels[1]);
        let half = ramps.command(150);
        let mean = (levels[1] + levels[2]) * 0.5;
        assert!((half - mean).amax() < 1e-9);
        // no two consecutive samples are equal: no holds
        assert!((1..ramps.len() - 100).all(|k| ramps.command(k) != ramps.command(k - 1)));
        let prbs = Excitation::new(ExcitationKind::Prbs, &cfg, 0.02).unwrap();
        assert!((0..prbs.len()).all(|k| prbs.command(k).iter().all(|v| *v == 10.0 || *v == 200.0)));
    }

    #[test]
    fn the_chirp_rates_are_square_roots_of_primes() {
        for (r, p) in CHIRP_RATES
            .iter()
            .zip([2.0f64, 3.0, 5.0, 7.0, 11.0, 13.0, 17.0, 19.0])
        {
            assert!((r - (p / 2.0).sqrt()).abs() < 1e-14, "{r} vs √({p}/2)");
        }
    }

    #[test]
    fn a_chirp_spans_every_basis_function_of_a_degree_two_map() {
        // the static map is fitted on Θ(u); a chirp whose pressures lie on one ellipse
        // spans only 5 of the 10 degree-2 functions of three chambers (9 of 28 for six)
        for n in [2, 3, 4, 6, 8] {
            let cfg = StaircaseConfig {
                seconds: 500.0,
                hold: 2.0,
                channels: Channels::new(n).unwrap(),
                ..Default::default()
            };
            let e = Excitation::new(ExcitationKind::Chirp, &cfg, 0.02).unwrap();
            let basis = crate::identify::static_map::Basis::new(cfg.channels, 2);
            let rows: Vec<Vec<f64>> = (0..e.len())
                .step_by(7)
                .map(|k| {
                    let u: Vec<f64> = e.command(k).iter().map(|p| p / cfg.p_max).collect();
                    basis.eval(&u).iter().copied().collect::<Vec<f64>>()
                })
                .collect();
            let theta = nalgebra::DMatrix::from_fn(rows.len(), basis.len(), |i, j| rows[i][j]);
            let sv = theta.svd(false, false).singular_values;
            let (hi, lo) = (sv.max(), sv.min());
            assert!(
                lo > 1e-3 * hi,
                "{n} chambers: singular values {lo:.3e} .. {hi:.3e} of {} functions",
                basis.len()
            );
        }
    }
}
