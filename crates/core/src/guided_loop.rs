//! The closed loop with the reference layers of Section IV-B of Kumar & Barth: the same
//! controller as [`crate::closed_loop`], fed by a [`ReferenceChain`] that sees the measured
//! tip (the obstacle layer needs `L = ‖p − p_o‖`), advanced one 50 Hz period per call.
//!
//! [`GuidedLoop::step`] is the one period: reference chain (source → obstacle blending →
//! projection) → controller → log row → plant step. [`run_guided`] runs it as fast as the
//! plant answers; the binary's real-time loop calls the same `step` on wall-clock deadlines.
//! With a chain of a trajectory and the workspace only, the rows are exactly those of
//! [`crate::closed_loop::run`] (tested in `tests/guided_loop_matches_closed_loop.rs`).
//!
//! The log row is [`LogRow`] (the 20 columns of [`LOG_HEADER`]) followed, when the chain
//! has an obstacle layer, by [`OBSTACLE_COLUMNS`].

use nalgebra::Vector3;

use crate::closed_loop::{LOG_HEADER, LogRow, RunError, RunSummary};
use crate::controller::{Controller, FeedforwardSolver};
use crate::plant::{Measurement, Plant, PlantError, PressureCommand};
use crate::reference::{ReferenceChain, ReferenceSample};

/// The log columns that follow [`LOG_HEADER`] when there is an obstacle layer: the obstacle
/// `p_o` (mm), the distance `L = ‖p − p_o‖` of the measured tip (mm; empty on a dropout),
/// the blend weight `w` used, and the nominal reference before blending and projection
/// (mm). Empty fields while there is no obstacle.
pub const OBSTACLE_COLUMNS: &str = "x_obs,y_obs,z_obs,L,w,x_nom,y_nom,z_nom";

/// The log header of a run with an obstacle layer: [`LOG_HEADER`], then
/// [`OBSTACLE_COLUMNS`].
pub fn obstacle_log_header() -> String {
    format!("{LOG_HEADER},{OBSTACLE_COLUMNS}")
}

/// One period of a guided run: the log row and every stage of the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidedRow {
    /// The row of `run/log.csv` (its `reference` is the projected reference).
    pub row: LogRow,
    /// The reference chain's stages.
    pub reference: ReferenceSample,
}

impl GuidedRow {
    /// `L(t) = ‖p − p_o‖` of this row's measured tip, mm (the paper's L; `None` without an
    /// obstacle or on a dropout). With [`DistanceFrom::MeasuredTip`] it is the distance the
    /// blend used; with [`DistanceFrom::Reference`] the blend used the nominal reference's.
    ///
    /// [`DistanceFrom::MeasuredTip`]: crate::obstacle::DistanceFrom::MeasuredTip
    /// [`DistanceFrom::Reference`]: crate::obstacle::DistanceFrom::Reference
    pub fn tip_obstacle_distance(&self) -> Option<f64> {
        Some((self.row.tip? - self.reference.obstacle?).norm())
    }

    /// The CSV line with its newline: the 20 columns of [`LOG_HEADER`], then, with
    /// `obstacle_columns`, the 8 of [`OBSTACLE_COLUMNS`].
    pub fn to_csv_line(&self, obstacle_columns: bool) -> String {
        let mut line = self.row.to_csv_line();
        if !obstacle_columns {
            return line;
        }
        line.pop();
        let r = &self.reference;
        match (r.obstacle, r.blend) {
            (Some(o), Some(b)) => {
                line.push_str(&format!(",{:.4},{:.4},{:.4},", o.x, o.y, o.z));
                if let Some(l) = self.tip_obstacle_distance() {
                    line.push_str(&format!("{l:.4}"));
                }
                line.push_str(&format!(",{:.6}", b.weight));
            }
            _ => line.push_str(",,,,,"),
        }
        let n = r.nominal;
        line.push_str(&format!(",{:.4},{:.4},{:.4}\n", n.x, n.y, n.z));
        line
    }
}

/// A period whose plant step failed: the row computed before it, and the plant's error.
#[derive(Debug, thiserror::Error)]
#[error("{source}")]
pub struct StepFailed {
    /// The row of the period (reference, measurement and command sent).
    pub row: Box<GuidedRow>,
    /// Why the plant failed.
    #[source]
    pub source: PlantError,
}

/// Running sums of the tracking error, as [`crate::closed_loop::run`] scores it.
#[derive(Debug, Clone, Copy, Default)]
struct Scoring {
    se: Vector3<f64>,
    max_error: f64,
    saturation_time: f64,
    scored: usize,
    missing: usize,
    se_true: f64,
    n_true: usize,
    se_noise: f64,
    n_noise: usize,
    steps: usize,
}

/// The guided closed loop, one period per [`step`](Self::step).
#[derive(Debug)]
pub struct GuidedLoop<S> {
    /// The paper's controller.
    pub controller: Controller<S>,
    /// The reference layers.
    pub chain: ReferenceChain,
    /// While true, every period sends [`PressureCommand::ZERO`] (all chambers vented)
    /// instead of the controller's command, and the controller is held reset.
    pub venting: bool,
    /// Errors are scored from this time on, s.
    pub score_from: f64,
    measurement: Measurement,
    truth: Option<Vector3<f64>>,
    k: usize,
    dt: f64,
    scoring: Scoring,
}

impl<S: FeedforwardSolver> GuidedLoop<S> {
    /// A loop on `plant` (its first measurement and period are read from it).
    ///
    /// ```
    /// use nalgebra::{DMatrix, Matrix3, Vector3};
    /// use softctl_core::controller::{Controller, ControllerConfig};
    /// use softctl_core::guided_loop::GuidedLoop;
    /// use softctl_core::inversion::RealTimeInverter;
    /// use softctl_core::reference::{ReferenceChain, SharedPoint};
    /// use softctl_core::static_map::{Basis, StaticMap};
    /// use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};
    ///
    /// // a first-order lag towards the linear map f(P) = (0, 0, 200) + 0.1·P (mm, kPa)
    /// struct Lag(PlantInfo, Vector3<f64>);
    /// impl Plant for Lag {
    ///     fn info(&self) -> &PlantInfo { &self.0 }
    ///     fn step(&mut self, c: PressureCommand) -> Result<Measurement, PlantError> {
    ///         let p = c.as_vector();
    ///         self.1 += 0.3 * (Vector3::new(0.0, 0.0, 200.0) + 0.1 * p - self.1);
    ///         Ok(Measurement { t: 0.0, tip: Some(self.1), pressure: p })
    ///     }
    /// }
    /// let rest = Measurement { t: 0.0, tip: Some(Vector3::new(0.0, 0.0, 200.0)), pressure: Vector3::zeros() };
    /// let info = PlantInfo { dt: 0.02, p_max: 241.0, initial: rest, description: "lag".into() };
    /// let mut plant = Lag(info, Vector3::new(0.0, 0.0, 200.0));
    /// let w = DMatrix::from_row_slice(4, 3, &[0.0, 0.0, 200.0, 24.1, 0.0, 0.0, 0.0, 24.1, 0.0, 0.0, 0.0, 24.1]);
    /// let map = StaticMap { basis: Basis::new(1), w, p_max: 241.0 };
    /// let controller = Controller::new(ControllerConfig::default(), map, Matrix3::zeros(), RealTimeInverter::default());
    /// let marker = SharedPoint::new(Some(Vector3::new(3.0, 2.0, 210.0)));
    /// let mut lp = GuidedLoop::new(&plant, controller, ReferenceChain::new(Box::new(marker)), 0.0);
    /// for _ in 0..500 {
    ///     lp.step(&mut plant).unwrap();
    /// }
    /// let tip = lp.measurement().tip.unwrap();
    /// assert!((tip - Vector3::new(3.0, 2.0, 210.0)).norm() < 0.1, "{tip}");
    /// ```
    pub fn new<P: Plant + ?Sized>(
        plant: &P,
        controller: Controller<S>,
        chain: ReferenceChain,
        score_from: f64,
    ) -> Self {
        Self {
            controller,
            chain,
            venting: false,
            score_from,
            measurement: plant.info().initial,
            truth: plant.ground_truth(),
            k: 0,
            dt: plant.dt(),
            scoring: Scoring::default(),
        }
    }

    /// Time of the reference the next step asks for, s (`k · dt`).
    pub fn time(&self) -> f64 {
        self.k as f64 * self.dt
    }

    /// Restarts the reference clock at 0 (a new run on the same plant) and the scores; the
    /// controller and the chain forget their state.
    pub fn restart(&mut self) {
        self.k = 0;
        self.scoring = Scoring::default();
        self.controller.reset();
        self.chain.reset();
    }

    /// The latest measurement, the one the next step acts on.
    pub fn measurement(&self) -> &Measurement {
        &self.measurement
    }

    /// One control period: reference at `k · dt`, control on the latest measurement, the
    /// log row, then the plant holds the command for one period. If the plant fails, the
    /// error still carries the row (what was measured before the stop belongs in the log).
    pub fn step<P: Plant + ?Sized>(&mut self, plant: &mut P) -> Result<GuidedRow, StepFailed> {
        let t = self.time();
        let m = self.measurement;
        let reference = self.chain.reference(t, m.tip.as_ref());
        let r = reference.projected;
        let (p_ff, p_fb, command, saturated) = if self.venting {
            self.controller.reset();
            (
                Vector3::zeros(),
                Vector3::zeros(),
                PressureCommand::ZERO,
                false,
            )
        } else {
            let out = self.controller.step(&r, m.tip.as_ref(), self.dt);
            (out.p_ff, out.p_fb, out.command, out.saturated)
        };
        let row = LogRow {
            t: m.t,
            reference: r,
            tip: m.tip,
            p_ff,
            p_fb,
            command: command.as_vector(),
            saturated,
            truth: self.truth,
            event: None,
        };
        let s = &mut self.scoring;
        if t >= self.score_from - 1e-9 {
            match m.tip {
                Some(p) => {
                    let e = r - p;
                    s.se += e.component_mul(&e);
                    s.max_error = s.max_error.max(e.norm());
                    s.scored += 1;
                }
                None => s.missing += 1,
            }
            if let Some(p) = self.truth {
                s.se_true += (r - p).norm_squared();
                s.n_true += 1;
                if let Some(tip) = m.tip {
                    s.se_noise += (tip - p).norm_squared();
                    s.n_noise += 1;
                }
            }
        }
        if saturated {
            s.saturation_time += self.dt;
        }
        s.steps += 1;
        let done = GuidedRow { row, reference };
        self.measurement = plant.step(command).map_err(|source| StepFailed {
            row: Box::new(done),
            source,
        })?;
        self.truth = plant.ground_truth();
        self.k += 1;
        Ok(done)
    }

    /// Vents the actuator: one period of [`PressureCommand::ZERO`], outside the log and the
    /// scores (a clean stop).
    pub fn vent<P: Plant + ?Sized>(&mut self, plant: &mut P) -> Result<Measurement, PlantError> {
        self.controller.reset();
        self.measurement = plant.step(PressureCommand::ZERO)?;
        self.truth = plant.ground_truth();
        Ok(self.measurement)
    }

    /// The scores so far, as [`crate::closed_loop::run`] reports them.
    pub fn summary(&self) -> RunSummary {
        let s = &self.scoring;
        let n = s.scored.max(1) as f64;
        RunSummary {
            rmse: (s.se.sum() / n).sqrt(),
            rmse_axis: (s.se / n).map(f64::sqrt),
            max_error: s.max_error,
            saturation_time: s.saturation_time,
            samples: s.scored,
            missing: s.missing,
            steps: s.steps,
            rmse_true: (s.n_true > 0).then(|| (s.se_true / s.n_true as f64).sqrt()),
            noise_rms: (s.n_noise > 0).then(|| (s.se_noise / s.n_noise as f64).sqrt()),
            trip: None,
        }
    }
}

/// Runs `steps` periods of a guided loop as fast as the plant answers, handing each row to
/// `sink`; errors are scored from `score_from` s on.
pub fn run_guided<P, S, E>(
    plant: &mut P,
    controller: Controller<S>,
    chain: ReferenceChain,
    steps: usize,
    score_from: f64,
    sink: &mut dyn FnMut(&GuidedRow) -> Result<(), E>,
) -> Result<RunSummary, RunError<E>>
where
    P: Plant + ?Sized,
    S: FeedforwardSolver,
    E: std::error::Error + 'static,
{
    let mut lp = GuidedLoop::new(plant, controller, chain, score_from);
    for _ in 0..steps {
        let t = lp.time();
        match lp.step(plant) {
            Ok(row) => sink(&row).map_err(RunError::Log)?,
            Err(failed) => {
                sink(&failed.row).map_err(RunError::Log)?;
                return Err(RunError::Plant {
                    t,
                    source: failed.source,
                });
            }
        }
    }
    Ok(lp.summary())
}
