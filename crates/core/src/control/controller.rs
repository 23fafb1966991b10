//! The learned control core as a pure struct (Fig. 3 of Kumar & Barth):
//! `P = sat(P_FF + P_FB)` with `P_FF` from the inversion of the static map (eq. 6) and
//! `P_FB` from the task-space PI through the regularised pseudo-inverse of M (eq. 12-15).
//!
//! `Controller::step(reference, measurement, dt) -> ControlOutput`: no clock, no I/O, no
//! allocation. A missing measurement (marker dropout) is handled explicitly: the
//! feedforward is kept, the integral is held, the proportional term is dropped (there is
//! no error to act on), so the feedback pressure is `M⁺ K_I E` of the held integral.

use nalgebra::{DMatrix, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::chambers::Pressures;
use crate::control::feedback::{ALPHA, FeedbackMap, Gains, TaskSpacePi, regularized_pinv};
use crate::identify::static_map::StaticMap;
use crate::runtime::plant::PressureCommand;

/// Which parts of the controller act (Table III ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// Feedforward only: `P = P_FF`.
    #[serde(rename = "ff")]
    Ff,
    /// Feedback only: `P = sat(P_FB)`, with M the Jacobian at the centre of the pressure
    /// cube (there is no feedforward pressure to linearise at).
    #[serde(rename = "fb")]
    Fb,
    /// Both (the paper's controller).
    #[serde(rename = "ff+fb")]
    FfFb,
}

impl Mode {
    /// Whether the feedforward acts.
    pub fn has_ff(self) -> bool {
        matches!(self, Mode::Ff | Mode::FfFb)
    }
    /// Whether the feedback acts.
    pub fn has_fb(self) -> bool {
        matches!(self, Mode::Fb | Mode::FfFb)
    }
}

/// Anything that turns a tip reference into an equilibrium pressure (eq. 6).
pub trait FeedforwardSolver {
    /// The feedforward pressure for `reference` (mm), kPa in `[0, map.p_max]`, finite, one
    /// per chamber of `map`.
    fn solve(&mut self, map: &StaticMap, reference: &Vector3<f64>) -> Pressures;
    /// Forgets any warm start.
    fn reset(&mut self) {}
    /// Sets the warm start (the previous solution, kPa) for the next [`solve`](Self::solve):
    /// a caller that solves references out of their time order (the MPC's horizon when its
    /// preview changes) says which solution the next reference follows. Default: nothing.
    fn warm_start(&mut self, _previous: &Pressures) {}
}

/// What the closed loop drives: one control period from the reference, a preview of the
/// references ahead, and the measurement. The PI [`Controller`] ignores the preview; the
/// [`Mpc`](crate::control::mpc::Mpc) tracks it over its horizon.
pub trait TrackingController {
    /// One period. `reference` is the reference now (mm, as logged), `preview(m)` the
    /// reference m periods ahead (mm; `preview(0) == *reference`), `measurement` the
    /// measured tip (mm) or `None` on a dropout, `dt` the period (s).
    fn step(
        &mut self,
        reference: &Vector3<f64>,
        preview: &dyn Fn(usize) -> Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> ControlOutput;
    /// Clears the state (integral, warm starts, last command).
    fn reset(&mut self);
    /// How many references the controller looks at: `preview(m)` is asked for
    /// `m < preview_len()` only. 1 (the reference now) by default; an MPC of horizon N
    /// asks for N + 1.
    fn preview_len(&self) -> usize {
        1
    }
}

/// Settings of a [`Controller`]. Every setting that depends on the actuator is an `Option`
/// whose `None` means "the model's": a default never comes from a constant that suits one
/// actuator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControllerConfig {
    /// Which parts act.
    pub mode: Mode,
    /// Which M the feedback inverts.
    pub feedback_map: FeedbackMap,
    /// PI gains; `None`: the default gains stored with the model
    /// ([`Controller::from_model`]; [`Controller::new`] requires them unless the feedback
    /// does not act).
    pub gains: Option<Gains>,
    /// Tikhonov α of M⁺.
    pub alpha: f64,
    /// Conditional integration on saturation (false: the paper's plain PI).
    pub anti_windup: bool,
    /// Pressure limit of the commands, kPa; `None`: the model's (the static map's for
    /// [`Controller::new`]). A plant with a lower limit than the model sets it here.
    pub p_max: Option<f64>,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            mode: Mode::FfFb,
            feedback_map: FeedbackMap::Jacobian,
            gains: None,
            alpha: ALPHA,
            anti_windup: true,
            p_max: None,
        }
    }
}

impl ControllerConfig {
    /// These settings with the gains `gains`.
    pub fn with_gains(self, gains: Gains) -> Self {
        Self {
            gains: Some(gains),
            ..self
        }
    }
}

/// Why a controller cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    /// No gains were given and the model stores none.
    #[error(
        "no PI gains: none were given and the model stores no default (a version-1 file, or none was predicted stable); give gains or re-identify"
    )]
    NoGains,
    /// A gain that is not a finite number.
    #[error("gain {which}[{row}][{col}] is {value}: every gain must be finite")]
    BadGain {
        /// `K_P` or `K_I`.
        which: &'static str,
        /// Row.
        row: usize,
        /// Column.
        col: usize,
        /// The value.
        value: f64,
    },
    /// A literal M whose shape is not the static map's (m × n).
    #[error(
        "the literal M is {outputs} × {channels}, but the static map has {map_outputs} tip coordinates and {map_channels} chambers"
    )]
    Dimensions {
        /// Columns of M.
        channels: usize,
        /// Rows of M.
        outputs: usize,
        /// The map's n.
        map_channels: usize,
        /// The map's m.
        map_outputs: usize,
    },
    /// A setting out of range.
    #[error("controller setting `{name}` = {value} is invalid: {reason}")]
    BadSetting {
        /// Name of the setting.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
}

/// Checks that every gain is finite.
pub fn check_gains(gains: &Gains) -> Result<(), ControllerError> {
    for (which, m) in [("K_P", &gains.k_p), ("K_I", &gains.k_i)] {
        for row in 0..3 {
            for col in 0..3 {
                let value = m[(row, col)];
                if !value.is_finite() {
                    return Err(ControllerError::BadGain {
                        which,
                        row,
                        col,
                        value,
                    });
                }
            }
        }
    }
    Ok(())
}

/// What one control step produced (the columns of the run log).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Feedforward pressure, kPa.
    pub p_ff: Pressures,
    /// Feedback pressure, kPa.
    pub p_fb: Pressures,
    /// The saturated command sent to the plant.
    pub command: PressureCommand,
    /// Whether any chamber was saturated.
    pub saturated: bool,
}

/// The paper's controller.
///
/// ```
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// use softctl_core::control::controller::{Controller, ControllerConfig};
/// use softctl_core::control::feedback::Gains;
/// use softctl_core::control::inversion::RealTimeInverter;
/// use softctl_core::model::LearnedModel;
///
/// let model = LearnedModel::from_json(include_str!("../../tests/fixtures/model_v1.json"))?;
/// // a version-1 file stores no gains: give them
/// let config = ControllerConfig::default().with_gains(Gains::diagonal(1.0, 5.0));
/// let mut pi = Controller::<RealTimeInverter>::from_model(&model, config)?;
/// let out = pi.control(&model.rest, Some(&model.rest), model.dt);
/// assert!(out.command.pressures().fixed::<3>().iter().all(|p| (0.0..=model.p_max).contains(p)));
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct Controller<S> {
    config: ControllerConfig,
    p_max: f64,
    map: StaticMap,
    /// The literal M, padded to 3 × n (its z row zero for a planar tip).
    paper_m: DMatrix<f64>,
    /// M⁺ of the literal M (n × 3; its z column zero for a planar tip).
    paper_pinv: DMatrix<f64>,
    solver: S,
    pi: TaskSpacePi,
    /// The last command sent, kPa (the safe fallback if a computation ever went
    /// non-finite).
    last_command: Pressures,
}

impl<S: FeedforwardSolver + Default> Controller<S> {
    /// The controller of a learned model: its static map, its literal M, its pressure limit
    /// (or the lower `config.p_max`) and its default gains unless `config` gives some.
    pub fn from_model(
        model: &crate::model::LearnedModel,
        config: ControllerConfig,
    ) -> Result<Self, ControllerError> {
        let gains = config.gains.or(model.default_gains());
        let p_max = config.p_max.map_or(model.p_max, |p| p.min(model.p_max));
        Self::new(
            ControllerConfig {
                gains,
                p_max: Some(p_max),
                ..config
            },
            model.map.clone(),
            model.residual.feedback_map_paper(),
            S::default(),
        )
    }
}

impl<S: FeedforwardSolver> Controller<S> {
    /// A controller on the static map `map`, with the literal M of the residual model
    /// `m_paper` (m × n, used when `config.feedback_map` is `Paper`). The gains must be given and
    /// finite; `config.p_max` defaults to the map's.
    pub fn new(
        config: ControllerConfig,
        map: StaticMap,
        m_paper: DMatrix<f64>,
        solver: S,
    ) -> Result<Self, ControllerError> {
        let gains = match config.gains {
            Some(g) => g,
            // feedforward only: the PI does not act, no gains are needed
            None if !config.mode.has_fb() => Gains::diagonal(0.0, 0.0),
            None => return Err(ControllerError::NoGains),
        };
        check_gains(&gains)?;
        if !(config.alpha.is_finite() && config.alpha >= 0.0) {
            return Err(ControllerError::BadSetting {
                name: "alpha",
                value: config.alpha,
                reason: "must be finite and ≥ 0",
            });
        }
        let p_max = config.p_max.unwrap_or(map.p_max);
        if !(p_max.is_finite() && p_max > 0.0) {
            return Err(ControllerError::BadSetting {
                name: "p_max",
                value: p_max,
                reason: "must be finite and positive",
            });
        }
        if m_paper.iter().any(|v| !v.is_finite()) {
            return Err(ControllerError::BadSetting {
                name: "m_paper",
                value: m_paper
                    .iter()
                    .copied()
                    .find(|v| !v.is_finite())
                    .unwrap_or(f64::NAN),
                reason: "must be finite",
            });
        }
        let n = map.channels();
        if m_paper.ncols() != n.get() || m_paper.nrows() != map.outputs() {
            return Err(ControllerError::Dimensions {
                channels: m_paper.ncols(),
                outputs: m_paper.nrows(),
                map_channels: n.get(),
                map_outputs: map.outputs(),
            });
        }
        let paper_m = DMatrix::from_fn(3, n.get(), |i, j| {
            if i < m_paper.nrows() {
                m_paper[(i, j)]
            } else {
                0.0
            }
        });
        let paper_pinv = crate::with_channels!(n, N => {
            let m = SMatrix::<f64, 3, N>::from_fn(|i, j| paper_m[(i, j)]);
            let p = regularized_pinv(&m, config.alpha);
            DMatrix::from_fn(N, 3, |i, j| p[(i, j)])
        });
        Ok(Self {
            paper_m,
            paper_pinv,
            pi: TaskSpacePi::new(gains, config.anti_windup),
            config: ControllerConfig {
                gains: None,
                p_max: Some(p_max),
                ..config
            },
            p_max,
            map,
            solver,
            last_command: Pressures::zeros(n),
        })
    }

    /// The settings (the gains are [`gains`](Self::gains), kept once, in the PI).
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The PI gains in use.
    pub fn gains(&self) -> &Gains {
        &self.pi.gains
    }

    /// Replaces the PI gains (the integral is kept).
    pub fn set_gains(&mut self, gains: Gains) -> Result<(), ControllerError> {
        check_gains(&gains)?;
        self.pi.gains = gains;
        Ok(())
    }

    /// The pressure limit of the commands, kPa.
    pub fn p_max(&self) -> f64 {
        self.p_max
    }

    /// The integral state E, mm·s.
    pub fn integral(&self) -> Vector3<f64> {
        self.pi.integral
    }

    /// The last command sent, kPa.
    pub fn last_command(&self) -> Pressures {
        self.last_command
    }

    /// Clears the integral, the warm start and the last command.
    pub fn reset(&mut self) {
        self.pi.reset();
        self.solver.reset();
        self.last_command = Pressures::zeros(self.map.channels());
    }

    /// The static map in use.
    pub fn map(&self) -> &StaticMap {
        &self.map
    }

    /// M (3 × n) and M⁺ (n × 3) at linearisation point `p` (kPa).
    fn m_and_pinv<const N: usize>(
        &self,
        p: &SVector<f64, N>,
    ) -> (SMatrix<f64, 3, N>, SMatrix<f64, N, 3>) {
        match self.config.feedback_map {
            FeedbackMap::Paper => (
                SMatrix::from_fn(|i, j| self.paper_m[(i, j)]),
                SMatrix::from_fn(|i, j| self.paper_pinv[(i, j)]),
            ),
            FeedbackMap::Jacobian => {
                let m = self.map.jacobian(p);
                (m, regularized_pinv(&m, self.config.alpha))
            }
        }
    }

    /// One control period: reference (mm), the measured tip (mm) or `None` on a dropout.
    /// The same as [`TrackingController::step`], which the closed loop calls: the PI looks
    /// at the reference now only.
    pub fn control(
        &mut self,
        reference: &Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> ControlOutput {
        crate::with_channels!(self.map.channels(), N => {
            self.control_n::<N>(reference, measurement, dt)
        })
    }

    /// [`control`](Self::control) for `N` chambers: fixed-size, no allocation.
    fn control_n<const N: usize>(
        &mut self,
        reference: &Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> ControlOutput {
        let p_max = self.p_max;
        let p_ff: SVector<f64, N> = if self.config.mode.has_ff() {
            self.solver.solve(&self.map, reference).fixed()
        } else {
            SVector::zeros()
        };
        // FB only has no feedforward pressure to linearise at; a moving linearisation point
        // would make the same integral mean another pressure at every step, so it uses the
        // Jacobian at the centre of the pressure cube: a constant M, as in the paper
        let lin = if self.config.mode.has_ff() {
            p_ff
        } else {
            SVector::repeat(0.5 * p_max)
        };
        let (m, m_pinv) = self.m_and_pinv(&lin);
        let error = measurement.map(|p| reference - p);
        let p_fb: SVector<f64, N> = if self.config.mode.has_fb() {
            let correction = match &error {
                Some(e) => self.pi.correction(e),
                None => self.pi.gains.k_i * self.pi.integral,
            };
            m_pinv * correction
        } else {
            SVector::zeros()
        };
        let unsaturated = p_ff + p_fb;
        let n = self.map.channels();
        let command = PressureCommand::saturate(unsaturated.as_slice(), p_max)
            .or_else(|_| PressureCommand::saturate(self.last_command, p_max))
            .unwrap_or(PressureCommand::zero(n));
        let saturated = command.pressures().fixed::<N>() != unsaturated;
        if let (true, Some(e)) = (self.config.mode.has_fb(), &error)
            && e.iter().all(|v| v.is_finite())
        {
            if N < self.map.outputs() {
                // fewer chambers than tip coordinates: the integral keeps only the error's
                // reachable part `Π e = M M⁺ e` (docs/feedback.md, "Fewer chambers than
                // coordinates"); the rest no pressure can remove, and would wind up forever
                let reachable = m * (m_pinv * e);
                self.pi
                    .integrate(&reachable, dt, &unsaturated, &m_pinv, p_max);
            } else {
                self.pi.integrate(e, dt, &unsaturated, &m_pinv, p_max);
            }
        }
        self.last_command = command.pressures();
        ControlOutput {
            p_ff: Pressures::from_fixed(&p_ff),
            p_fb: Pressures::from_fixed(&p_fb),
            command,
            saturated,
        }
    }
}

impl<S: FeedforwardSolver> TrackingController for Controller<S> {
    /// [`Controller::control`]; the preview is not used.
    fn step(
        &mut self,
        reference: &Vector3<f64>,
        _preview: &dyn Fn(usize) -> Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> ControlOutput {
        Controller::control(self, reference, measurement, dt)
    }

    fn reset(&mut self) {
        Controller::reset(self);
    }
}

impl<S: FeedforwardSolver> crate::analysis::linearize::LoopState for Controller<S> {
    /// The integral E (3), mm·s: the PI's only state (the last command is read only as a
    /// fallback for a non-finite computation).
    fn state(&self) -> Vec<f64> {
        self.pi.integral.as_slice().to_vec()
    }

    fn set_state(&mut self, x: &[f64]) {
        self.pi.integral = Vector3::new(x[0], x[1], x[2]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::inversion::RealTimeInverter;
    use crate::identify::static_map::Basis;
    use approx::assert_relative_eq;
    use nalgebra::DMatrix;
    use nalgebra::Matrix3;

    /// A linear static map p = p0 + G P (degree 1), and its exact inverse as the solver.
    fn linear() -> (StaticMap, Matrix3<f64>, Vector3<f64>) {
        let g = Matrix3::new(0.5, -0.2, 0.1, 0.1, 0.4, -0.3, 0.05, 0.06, 0.07);
        let p0 = Vector3::new(1.0, -2.0, 200.0);
        // W rows: constant, u1, u2, u3 with u = P/241 → coefficient of u_j is 241·G[:, j]
        let w = DMatrix::from_fn(
            4,
            3,
            |r, c| if r == 0 { p0[c] } else { 241.0 * g[(c, r - 1)] },
        );
        (
            StaticMap {
                basis: Basis::new(crate::chambers::Channels::THREE, 1),
                w,
                p_max: 241.0,
            },
            g,
            p0,
        )
    }

    struct Exact(Matrix3<f64>, Vector3<f64>);
    impl FeedforwardSolver for Exact {
        fn solve(&mut self, _: &StaticMap, r: &Vector3<f64>) -> Pressures {
            (self.0.try_inverse().unwrap() * (r - self.1))
                .map(|v| v.clamp(0.0, 241.0))
                .into()
        }
    }

    #[test]
    fn jacobian_map_pinv_inverts_a_linear_plant_exactly() {
        let (map, g, p0) = linear();
        let cfg = ControllerConfig {
            mode: Mode::Fb,
            gains: Some(Gains::diagonal(0.5, 2.0)),
            ..Default::default()
        };
        let mut c = Controller::new(cfg, map, DMatrix::zeros(3, 3), Exact(g, p0)).unwrap();
        // a first-order plant p_{k+1} = p_k + 0.3 (p0 + G P_k − p_k): FB alone, from zero
        // pressure, converges to the reference through the integral
        let reference = p0 + g * Vector3::new(100.0, 80.0, 120.0);
        let mut p = p0;
        for _ in 0..3000 {
            let out = c.control(&reference, Some(&p), 0.02);
            p += 0.3 * (p0 + g * out.command.pressures().fixed::<3>() - p);
        }
        assert_relative_eq!(p, reference, epsilon = 1e-6);
        // one step of pure P action moves the tip by exactly K_P e (M = G, M⁺ = G⁻¹ for α = 0)
        let mut c2 = Controller::new(
            ControllerConfig {
                mode: Mode::Fb,
                gains: Some(Gains::diagonal(0.5, 0.0)),
                alpha: 0.0,
                ..Default::default()
            },
            linear().0,
            DMatrix::zeros(3, 3),
            Exact(g, p0),
        )
        .unwrap();
        c2.last_command = Vector3::repeat(100.0).into();
        let p_now = p0 + g * Vector3::repeat(100.0);
        let target = p_now + Vector3::new(2.0, -1.0, 1.5);
        let out = c2.control(&target, Some(&p_now), 0.02);
        assert_relative_eq!(
            g * out.p_fb.fixed::<3>(),
            0.5 * (target - p_now),
            epsilon = 1e-6
        );
    }

    #[test]
    fn missing_measurement_keeps_feedforward_and_holds_the_integral() {
        let (map, g, p0) = linear();
        let mut c = Controller::new(
            ControllerConfig::default().with_gains(Gains::default_jacobian()),
            map,
            DMatrix::zeros(3, 3),
            Exact(g, p0),
        )
        .unwrap();
        let reference = p0 + g * Vector3::new(100.0, 80.0, 120.0);
        let off = reference - Vector3::new(1.0, 1.0, 1.0);
        c.control(&reference, Some(&off), 0.02);
        let e_before = c.integral();
        let out = c.control(&reference, None, 0.02);
        assert_eq!(c.integral(), e_before);
        assert_relative_eq!(
            out.p_ff.fixed::<3>(),
            Vector3::new(100.0, 80.0, 120.0),
            epsilon = 1e-9
        );
        let m_pinv = regularized_pinv(&g, ALPHA);
        assert_relative_eq!(
            out.p_fb.fixed::<3>(),
            m_pinv * (c.gains().k_i * e_before),
            epsilon = 1e-9
        );
    }

    #[test]
    fn commands_stay_in_bounds_and_finite_for_wild_inputs() {
        let (map, g, p0) = linear();
        let mut c = Controller::new(
            ControllerConfig::default().with_gains(Gains::default_jacobian()),
            map,
            DMatrix::zeros(3, 3),
            Exact(g, p0),
        )
        .unwrap();
        for r in [
            Vector3::repeat(1e9),
            Vector3::repeat(-1e9),
            Vector3::new(f64::NAN, 0.0, 0.0),
        ] {
            let out = c.control(&r, Some(&Vector3::zeros()), 0.02);
            let k = out.command.kpa();
            assert!(
                k.iter().all(|v| v.is_finite() && (0.0..=241.0).contains(v)),
                "{k:?}"
            );
        }
        // a NaN measurement neither poisons the integral nor the command
        let out = c.control(&p0, Some(&Vector3::new(f64::NAN, 1.0, 1.0)), 0.02);
        assert!(c.integral().iter().all(|v| v.is_finite()));
        assert!(out.command.kpa().iter().all(|v| v.is_finite()));
    }

    #[test]
    #[allow(clippy::float_cmp)] // the limit is copied, not computed
    fn a_controller_refuses_gains_that_are_not_numbers_or_absent() {
        let (map, g, p0) = linear();
        let build = |gains: Option<Gains>, mode: Mode| {
            Controller::new(
                ControllerConfig {
                    mode,
                    gains,
                    ..Default::default()
                },
                map.clone(),
                DMatrix::zeros(3, 3),
                Exact(g, p0),
            )
        };
        let mut nan = Gains::diagonal(1.0, 2.0);
        nan.k_i[(1, 2)] = f64::NAN;
        assert!(matches!(
            build(Some(nan), Mode::FfFb),
            Err(ControllerError::BadGain {
                which: "K_I",
                row: 1,
                col: 2,
                ..
            })
        ));
        assert!(matches!(
            build(None, Mode::FfFb),
            Err(ControllerError::NoGains)
        ));
        assert!(matches!(
            build(None, Mode::Fb),
            Err(ControllerError::NoGains)
        ));
        // feedforward only needs none
        assert!(build(None, Mode::Ff).is_ok());
        let mut c = build(Some(Gains::diagonal(1.0, 2.0)), Mode::FfFb).unwrap();
        assert!(c.set_gains(nan).is_err());
        assert_eq!(*c.gains(), Gains::diagonal(1.0, 2.0));
        // the limit defaults to the map's
        assert_eq!(c.p_max(), map.p_max);
    }

    #[test]
    #[allow(clippy::float_cmp)] // the limits are copied, not computed
    fn from_model_takes_the_gains_and_limit_of_the_model_unless_given() {
        let mut model = crate::model::LearnedModel::from_json(include_str!(
            "../../tests/fixtures/model_v1.json"
        ))
        .unwrap();
        let config = ControllerConfig::default();
        assert_eq!(
            Controller::<RealTimeInverter>::from_model(&model, config).unwrap_err(),
            ControllerError::NoGains
        );
        let stored = Gains::diagonal(1.5, 7.0);
        model.controller = Some(crate::model::DefaultController {
            gains: stored,
            rho: 0.9,
            gain_margin: None,
            predicted_rmse: Vec::new(),
            rule: String::new(),
        });
        let c = Controller::<RealTimeInverter>::from_model(&model, config).unwrap();
        assert_eq!(*c.gains(), stored);
        assert_eq!(c.p_max(), model.p_max);
        let given = Gains::diagonal(0.5, 1.0);
        let lower = ControllerConfig {
            p_max: Some(100.0),
            ..config.with_gains(given)
        };
        let c = Controller::<RealTimeInverter>::from_model(&model, lower).unwrap();
        assert_eq!((*c.gains(), c.p_max()), (given, 100.0));
        // a limit above the model's is the model's
        let higher = ControllerConfig {
            p_max: Some(1e4),
            ..config
        };
        let c = Controller::<RealTimeInverter>::from_model(&model, higher).unwrap();
        assert_eq!(c.p_max(), model.p_max);
    }

    #[test]
    fn feedforward_only_ignores_the_measurement() {
        let (map, g, p0) = linear();
        let mut c = Controller::new(
            ControllerConfig {
                mode: Mode::Ff,
                ..Default::default()
            },
            map,
            DMatrix::zeros(3, 3),
            Exact(g, p0),
        )
        .unwrap();
        let r = p0 + g * Vector3::new(10.0, 20.0, 30.0);
        let a = c.control(&r, Some(&Vector3::zeros()), 0.02);
        let b = c.control(&r, None, 0.02);
        assert_eq!(a.command, b.command);
        assert_eq!(a.p_fb.fixed::<3>(), Vector3::zeros());
    }
}

#[cfg(test)]
mod properties {
    use super::*;
    use crate::control::inversion::RealTimeInverter;
    use crate::identify::dataset::Dataset;
    use crate::identify::static_map::{equilibria, fit_static_map};
    use proptest::prelude::*;

    fn fixture_map() -> StaticMap {
        let text = include_str!("../../tests/fixtures/staircase_unit1_150s.csv");
        let d = Dataset::parse_csv("fixture", text, 0.02).unwrap();
        fit_static_map(
            &equilibria(&d.samples, d.dt),
            2,
            1e-4,
            241.0,
            crate::chambers::Outputs::SPATIAL,
        )
        .unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Every command is finite and in [0, 241] kPa, whatever finite references and
        /// measurements (or dropouts) arrive, in every mode and with both feedback maps.
        #[test]
        fn commands_are_always_finite_and_bounded(
            seq in proptest::collection::vec((
                proptest::array::uniform3(-1e4f64..1e4),
                proptest::option::of(proptest::array::uniform3(-1e4f64..1e4)),
            ), 1..40),
            mode in prop_oneof![Just(Mode::Ff), Just(Mode::Fb), Just(Mode::FfFb)],
            paper in any::<bool>(),
            kp in 0.0f64..50.0,
            ki in 0.0f64..50.0,
        ) {
            let map = fixture_map();
            let config = ControllerConfig {
                mode,
                feedback_map: if paper { FeedbackMap::Paper } else { FeedbackMap::Jacobian },
                gains: Some(Gains::diagonal(kp, ki)),
                ..ControllerConfig::default()
            };
            let m_paper = nalgebra::Matrix3::new(0.0004, 0.0044, -0.0039, -0.0036, 0.0024, 0.0026, 0.0008, 0.0007, 0.0007);
            let m_paper = DMatrix::from_fn(3, 3, |i, j| m_paper[(i, j)]);
            let mut c = Controller::new(config, map, m_paper, RealTimeInverter::default()).unwrap();
            for (r, m) in seq {
                let out = c.control(&Vector3::from(r), m.map(Vector3::from).as_ref(), 0.02);
                for v in out.command.kpa() {
                    prop_assert!(v.is_finite() && (0.0..=241.0).contains(v), "command {v}");
                }
                prop_assert!(c.integral().iter().all(|v| v.is_finite()));
            }
        }
    }
}
