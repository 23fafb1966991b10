//! [`LearnedPlant`]: the learned model run as a plant, `p_{k+1} = f(P_k) + C ẑ_{k+1}`, with
//! `ẑ_{k+1}` the EDMDc model's one-step prediction from the residual history and the
//! command, and the history updated by its definition `r_{k+1} = p_{k+1} − f(P_{k+1})`
//! (the causal reading of docs/stability.md, the one A_aug is built on). It includes the
//! nonlinear static map and the pressure bounds; it has no measurement noise (unless
//! [`LearnedPlant::with_noise`] adds it) and no hysteresis the model does not know.
//!
//! The gain tuning ([`crate::analysis::tuning`]) closes the real controller around it to
//! predict tracking errors, and the linearisation ([`crate::analysis::linearize`]) closes
//! any controller around it. [`StaticError`] is the static map's measured error, which
//! [`LearnedPlant::with_static_error`] puts into the plant's equilibria.

use nalgebra::{DVector, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::chambers::Pressures;
use crate::model::LearnedModel;
use crate::runtime::plant::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

/// The static map's error where the record measured it: a Gaussian-kernel smoother
/// (Nadaraya-Watson) of the equilibria's residuals `p_i − f(P_i)` over the scaled
/// pressures `u = P/P_max`, with the bandwidth of least leave-one-out error among
/// [`STATIC_ERROR_BANDWIDTHS`].
///
/// The controller inverts f; a plant whose equilibria are `f + s` makes it correct the
/// difference with its integral. [`LearnedPlant::with_static_error`] puts `s` into the
/// predicted loop, so the gains are chosen for the feedforward error they will meet (a
/// model that trusts its own map values integral action at low speed too little).
#[derive(Debug, Clone, PartialEq)]
pub struct StaticError {
    u: Vec<Vector3<f64>>,
    r: Vec<Vector3<f64>>,
    /// The scaled pressures of an actuator of other than three chambers (then `u` is empty
    /// and there is no grid: [`StaticError::at_pressures`] smooths directly).
    un: Vec<Pressures>,
    /// The smoother on a regular grid of [`STATIC_ERROR_GRID`]³ nodes over the scaled
    /// pressure cube; [`StaticError::at`] interpolates it trilinearly (the smoother is smooth
    /// at the bandwidth, so the grid, 0.1 apart, changes it by far less than its own error).
    grid: Vec<Vector3<f64>>,
    /// The bandwidth chosen, in scaled pressure.
    pub bandwidth: f64,
    /// Its leave-one-out RMS error of `s` (Euclidean), mm; the static map alone has the
    /// Table I error.
    pub loo_rmse: f64,
}

/// Nodes per axis of [`StaticError`]'s grid.
pub const STATIC_ERROR_GRID: usize = 11;

/// The bandwidths [`StaticError::fit`] chooses from, in scaled pressure (the equilibria of
/// a 500 s staircase are about 0.18 apart).
pub const STATIC_ERROR_BANDWIDTHS: [f64; 5] = [0.06, 0.09, 0.13, 0.18, 0.25];

impl StaticError {
    /// The smoother of `equilibria` (pressure kPa, tip mm) for `model`'s map; `None`
    /// without 10 equilibria. For three chambers it is tabulated on a grid over the cube;
    /// for any other n it is evaluated directly, with the bandwidths scaled by √(n/3)
    /// (points of the same record lie farther apart in more dimensions).
    pub fn fit(model: &LearnedModel, equilibria: &[(Pressures, Vector3<f64>)]) -> Option<Self> {
        let n = model.map.channels();
        if equilibria.len() < 10 || equilibria.iter().any(|e| e.0.channels() != n) {
            return None;
        }
        if n.get() != 3 {
            return Some(Self::fit_n(model, equilibria));
        }
        let u: Vec<Vector3<f64>> = equilibria
            .iter()
            .map(|e| e.0.fixed::<3>() / model.map.p_max)
            .collect();
        let r: Vec<Vector3<f64>> = equilibria
            .iter()
            .map(|(p, tip)| tip - model.map.predict(p))
            .collect();
        let loo = |h: f64| -> f64 {
            let mut se = 0.0;
            for i in 0..u.len() {
                let (mut num, mut den) = (Vector3::zeros(), 0.0);
                for j in 0..u.len() {
                    if j != i {
                        let w = (-(u[i] - u[j]).norm_squared() / (2.0 * h * h)).exp();
                        num += w * r[j];
                        den += w;
                    }
                }
                let fit = if den > 1e-300 {
                    num / den
                } else {
                    Vector3::zeros()
                };
                se += (r[i] - fit).norm_squared();
            }
            (se / u.len() as f64).sqrt()
        };
        let (bandwidth, loo_rmse) = STATIC_ERROR_BANDWIDTHS.iter().map(|&h| (h, loo(h))).fold(
            (f64::NAN, f64::INFINITY),
            |b, c| if c.1 < b.1 { c } else { b },
        );
        let mut s = Self {
            u,
            r,
            un: Vec::new(),
            grid: Vec::new(),
            bandwidth,
            loo_rmse,
        };
        let g = STATIC_ERROR_GRID;
        let step = 1.0 / (g - 1) as f64;
        s.grid = (0..g * g * g)
            .map(|k| {
                let (i, j, l) = (k % g, (k / g) % g, k / (g * g));
                s.smooth(&(Vector3::new(i as f64, j as f64, l as f64) * step))
            })
            .collect();
        Some(s)
    }

    /// [`fit`](Self::fit) for n ≠ 3: no grid.
    fn fit_n(model: &LearnedModel, equilibria: &[(Pressures, Vector3<f64>)]) -> Self {
        let n = model.map.channels().get();
        let un: Vec<Pressures> = equilibria.iter().map(|e| e.0 / model.map.p_max).collect();
        let r: Vec<Vector3<f64>> = equilibria
            .iter()
            .map(|(p, tip)| tip - model.map.predict(p))
            .collect();
        let scale = (n as f64 / 3.0).sqrt();
        let loo = |h: f64| -> f64 {
            let mut se = 0.0;
            for i in 0..un.len() {
                let (mut num, mut den) = (Vector3::zeros(), 0.0);
                for j in (0..un.len()).filter(|&j| j != i) {
                    let d = un[i] - un[j];
                    let w = (-d.dot(&d) / (2.0 * h * h)).exp();
                    num += w * r[j];
                    den += w;
                }
                let fit = if den > 1e-300 {
                    num / den
                } else {
                    Vector3::zeros()
                };
                se += (r[i] - fit).norm_squared();
            }
            (se / un.len() as f64).sqrt()
        };
        let (bandwidth, loo_rmse) = STATIC_ERROR_BANDWIDTHS
            .iter()
            .map(|&h| (h * scale, loo(h * scale)))
            .fold(
                (f64::NAN, f64::INFINITY),
                |b, c| if c.1 < b.1 { c } else { b },
            );
        Self {
            u: Vec::new(),
            r,
            un,
            grid: Vec::new(),
            bandwidth,
            loo_rmse,
        }
    }

    /// `s(P)`, mm, at pressure `p` (kPa) of any chamber count: [`at`](Self::at) for three
    /// chambers; for another n the smoother itself at the scaled pressure, clamped into the
    /// cube.
    pub fn at_pressures(&self, p: &Pressures, p_max: f64) -> Vector3<f64> {
        if self.un.is_empty() {
            return self.at(&p.fixed::<3>(), p_max);
        }
        let u = (*p / p_max).map(|v| v.clamp(0.0, 1.0));
        let h2 = 2.0 * self.bandwidth * self.bandwidth;
        let (mut num, mut den) = (Vector3::zeros(), 0.0);
        for (ui, ri) in self.un.iter().zip(&self.r) {
            let d = u - *ui;
            let w = (-d.dot(&d) / h2).exp();
            num += w * ri;
            den += w;
        }
        if den > 1e-300 {
            num / den
        } else {
            Vector3::zeros()
        }
    }

    /// `s(P)`, mm, at pressure `p` (kPa) of three chambers: the grid, interpolated
    /// trilinearly (outside the cube, its face).
    fn at(&self, p: &Vector3<f64>, p_max: f64) -> Vector3<f64> {
        let g = STATIC_ERROR_GRID;
        let n = (g - 1) as f64;
        let u = (p / p_max).map(|v| (v.clamp(0.0, 1.0)) * n);
        let i0 = u.map(|v| (v.floor() as usize).min(g - 2));
        let f = Vector3::from_fn(|a, _| u[a] - i0[a] as f64);
        let node = |i: usize, j: usize, l: usize| self.grid[i + g * (j + g * l)];
        let mut out = Vector3::zeros();
        for (di, wi) in [(0, 1.0 - f.x), (1, f.x)] {
            for (dj, wj) in [(0, 1.0 - f.y), (1, f.y)] {
                for (dl, wl) in [(0, 1.0 - f.z), (1, f.z)] {
                    out += wi * wj * wl * node(i0.x + di, i0.y + dj, i0.z + dl);
                }
            }
        }
        out
    }

    /// The kernel smoother itself at scaled pressure `u`.
    fn smooth(&self, u: &Vector3<f64>) -> Vector3<f64> {
        let u = *u;
        let h2 = 2.0 * self.bandwidth * self.bandwidth;
        let (mut num, mut den) = (Vector3::zeros(), 0.0);
        for (ui, ri) in self.u.iter().zip(&self.r) {
            let w = (-(u - ui).norm_squared() / h2).exp();
            num += w * ri;
            den += w;
        }
        if den > 1e-300 {
            num / den
        } else {
            Vector3::zeros()
        }
    }
}

/// The current residual `C z` as a tip-frame vector (z = 0 for a planar tip).
fn current(z: &DVector<f64>, m: usize) -> Vector3<f64> {
    Vector3::from_fn(|i, _| if i < m { z[i] } else { 0.0 })
}

/// The learned model run as a plant (see the module docs). Starts at rest: zero pressure,
/// the residual history settled for `preroll` s at zero pressure.
#[derive(Debug, Clone)]
pub struct LearnedPlant {
    model: LearnedModel,
    static_error: Option<StaticError>,
    /// Measurement noise: σ per axis (mm) and its stream.
    noise: Option<(f64, ChaCha8Rng)>,
    z: DVector<f64>,
    y: Vector3<f64>,
    t: f64,
    info: PlantInfo,
}

impl LearnedPlant {
    /// The plant of `model`, settled at zero pressure for `preroll` s.
    pub fn new(model: &LearnedModel, preroll: f64) -> Self {
        Self::build(model, None, preroll)
    }

    /// The plant whose equilibria are `f + s` ([`StaticError`]): the model with the static
    /// map's measured error, which the controller (inverting f) does not know.
    pub fn with_static_error(model: &LearnedModel, s: &StaticError, preroll: f64) -> Self {
        Self::build(model, Some(s.clone()), preroll)
    }

    fn build(model: &LearnedModel, static_error: Option<StaticError>, preroll: f64) -> Self {
        let r = &model.residual;
        let mut z = DVector::from_fn(r.n_z(), |i, _| r.mu_z[i]);
        let zero = Pressures::zeros(model.map.channels());
        let f0 = Self::equilibrium(model, static_error.as_ref(), &zero);
        let mut y = f0 + current(&z, r.outputs());
        let steps = (preroll / model.dt).round().max(0.0) as usize;
        for _ in 0..steps {
            y = Self::advance(model, static_error.as_ref(), &mut z, &y, &zero);
        }
        Self {
            info: PlantInfo {
                dt: model.dt,
                p_max: model.p_max,
                initial: Measurement {
                    t: 0.0,
                    tip: Some(y),
                    pressure: zero,
                },
                description: "the learned model".into(),
            },
            model: model.clone(),
            static_error,
            noise: None,
            z,
            y,
            t: 0.0,
        }
    }

    /// The same plant measured with white Gaussian noise of Euclidean RMS `rms` mm
    /// (σ = rms/√m per axis, m the tip's coordinates), seeded: the controller sees the noise, so gains that amplify
    /// it pay for it in the predicted RMSE (scored, as on a plant, against the measured
    /// tip). `ground_truth` stays the noise-free tip.
    pub fn with_noise(mut self, rms: f64, seed: u64) -> Self {
        if rms.is_finite() && rms > 0.0 {
            let m = self.model.residual.outputs() as f64;
            self.noise = Some((rms / m.sqrt(), ChaCha8Rng::seed_from_u64(seed)));
        }
        self
    }

    /// The plant's equilibrium at pressure `p`: f(P), plus s(P) when it has the static
    /// error.
    fn equilibrium(model: &LearnedModel, s: Option<&StaticError>, p: &Pressures) -> Vector3<f64> {
        let f = model.map.predict(p);
        s.map_or(f, |s| f + s.at_pressures(p, model.map.p_max))
    }

    /// One period: the newest residual against the command now applied, the model's
    /// prediction, the shifted history; returns the next tip.
    fn advance(
        model: &LearnedModel,
        s: Option<&StaticError>,
        z: &mut DVector<f64>,
        y: &Vector3<f64>,
        p: &Pressures,
    ) -> Vector3<f64> {
        let m = model.residual.outputs();
        let f = Self::equilibrium(model, s, p);
        z.rows_mut(0, m).copy_from(&(y - f).rows(0, m));
        let next = model.residual.step(z, p);
        let n = z.len();
        for i in (m..n).rev() {
            z[i] = z[i - m];
        }
        f + current(&next, m)
    }
}

impl Plant for LearnedPlant {
    fn info(&self) -> &PlantInfo {
        &self.info
    }

    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        let pressure = command.pressures();
        if pressure.channels() != self.model.map.channels() {
            return Err(PlantError::WrongChannels {
                expected: self.model.map.channels().get(),
                found: pressure.len(),
            });
        }
        self.y = Self::advance(
            &self.model,
            self.static_error.as_ref(),
            &mut self.z,
            &self.y,
            &pressure,
        );
        self.t += self.model.dt;
        if !self.y.iter().all(|v| v.is_finite()) {
            return Err(PlantError::Fault("the learned model diverged".into()));
        }
        let tip = match &mut self.noise {
            Some((sigma, rng)) => {
                let m = self.model.residual.outputs();
                let n = Vector3::from_fn(|i, _| {
                    if i >= m {
                        return 0.0;
                    }
                    let v: f64 = StandardNormal.sample(rng);
                    *sigma * v
                });
                self.y + n
            }
            None => self.y,
        };
        Ok(Measurement {
            t: self.t,
            tip: Some(tip),
            pressure,
        })
    }
}

impl crate::analysis::linearize::LoopState for LearnedPlant {
    /// The past residuals of ẑ (its blocks 1 … t_r, 3 t_r) and the tip y (3). The newest
    /// block is not state: every period rewrites it from y and the command
    /// ([`LearnedPlant::advance`]), and a state direction nothing reads would add zero
    /// eigenvalues the eigen solver does not need.
    fn state(&self) -> Vec<f64> {
        let m = self.model.residual.outputs();
        self.z
            .iter()
            .skip(m)
            .chain(self.y.iter().take(m))
            .copied()
            .collect()
    }

    fn set_state(&mut self, x: &[f64]) {
        let m = self.model.residual.outputs();
        let n = self.z.len() - m;
        self.z.rows_mut(m, n).copy_from_slice(&x[..n]);
        self.y = Vector3::from_fn(|i, _| if i < m { x[n + i] } else { 0.0 });
    }
}
