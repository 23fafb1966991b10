//! The closed loop: reference → controller → plant → measurement, one 50 Hz period at a
//! time (Fig. 3 of Kumar & Barth). Time comes from the sample index, I/O from the caller's
//! log sink, so the same loop runs on the simulator, an `exec:` plant or a rig.

use nalgebra::Vector3;

use crate::controller::{Controller, FeedforwardSolver};
use crate::plant::{Plant, PlantError, PressureCommand};
use crate::workspace::HalfEllipsoid;

/// One row of `run/log.csv` (DESIGN.md columns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// Time of the measurement, s.
    pub t: f64,
    /// Reference handed to the controller (after projection), mm.
    pub reference: Vector3<f64>,
    /// Measured tip, mm, or `None` on a dropout.
    pub tip: Option<Vector3<f64>>,
    /// Feedforward pressure, kPa.
    pub p_ff: Vector3<f64>,
    /// Feedback pressure, kPa.
    pub p_fb: Vector3<f64>,
    /// Command sent, kPa.
    pub command: Vector3<f64>,
    /// Whether the command was saturated.
    pub saturated: bool,
    /// The noise-free tip behind `tip`, mm, when the plant knows it (diagnostics).
    pub truth: Option<Vector3<f64>>,
}

/// The log header (DESIGN.md).
///
/// The columns `x_true,y_true,z_true` that follow DESIGN.md's are the noise-free tip when
/// the plant knows it (the simulator), empty otherwise.
pub const LOG_HEADER: &str = "t,x_ref,y_ref,z_ref,x,y,z,P1_ff,P2_ff,P3_ff,P1_fb,P2_fb,P3_fb,P1_cmd,P2_cmd,P3_cmd,x_true,y_true,z_true";

impl LogRow {
    /// The row as one CSV line with its newline; a missing tip is three empty fields.
    pub fn to_csv_line(&self) -> String {
        let v = |x: &Vector3<f64>| format!("{:.4},{:.4},{:.4}", x[0], x[1], x[2]);
        let tip = self.tip.map_or(",,".to_string(), |p| v(&p));
        let truth = self.truth.map_or(",,".to_string(), |p| v(&p));
        format!(
            "{:.6},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{}\n",
            self.t,
            v(&self.reference),
            tip,
            self.p_ff[0],
            self.p_ff[1],
            self.p_ff[2],
            self.p_fb[0],
            self.p_fb[1],
            self.p_fb[2],
            self.command[0],
            self.command[1],
            self.command[2],
            truth
        )
    }
}

/// Tracking quality of a run (DESIGN.md: RMS of ‖p_ref − p‖, plus per axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// Euclidean RMSE, mm.
    pub rmse: f64,
    /// Per-axis RMSE, mm.
    pub rmse_axis: Vector3<f64>,
    /// Largest Euclidean error, mm.
    pub max_error: f64,
    /// Time with a saturated command, s.
    pub saturation_time: f64,
    /// Samples scored.
    pub samples: usize,
    /// Samples without a tip measurement in the scored part.
    pub missing: usize,
    /// Periods run (fewer than asked when a guard tripped).
    pub steps: usize,
    /// Euclidean RMSE against the noise-free tip, mm, when the plant knows it: the error
    /// without the measurement noise.
    pub rmse_true: Option<f64>,
    /// RMS of the measurement noise, ‖measured − noise-free tip‖, mm, when the plant
    /// knows the noise-free tip: the floor under any measured RMSE.
    pub noise_rms: Option<f64>,
    /// Set when a [`Guard`] stopped the run early: the plant was vented and the log kept.
    pub trip: Option<Trip>,
}

/// An early stop of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trip {
    /// Time of the measurement that tripped, s.
    pub t: f64,
    /// Why.
    pub reason: TripReason,
}

/// Why a run was stopped early.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TripReason {
    /// The tracking error stayed above the bound: the loop is diverging.
    Divergence {
        /// The error when it tripped, mm.
        error: f64,
        /// The bound, mm.
        bound: f64,
    },
    /// The error oscillated: the RMS of its fast part exceeded the limit.
    Oscillation {
        /// That RMS, mm.
        rms: f64,
        /// The limit, mm.
        limit: f64,
    },
}

impl std::fmt::Display for TripReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TripReason::Divergence { error, bound } => write!(
                f,
                "divergence: tracking error {error:.1} mm stayed above {bound:.1} mm"
            ),
            TripReason::Oscillation { rms, limit } => write!(
                f,
                "oscillation: fast part of the tracking error {rms:.1} mm RMS, above {limit:.1} mm"
            ),
        }
    }
}

/// Watches every logged row and may stop the run (then the plant is vented).
pub trait Guard {
    /// `Some(reason)` to stop after this row.
    fn check(&mut self, row: &LogRow) -> Option<TripReason>;
}

/// Stops a diverging run, as the paper had to by hand (Section IV-C), before the actuator
/// hits its end stops: the plant is vented and the log kept. It trips when
/// - the tracking error stays above `bound` mm for `hold` consecutive measured samples, or
/// - the loop oscillates: over the last `window` samples the RMS of the error's fast part
///   (the error vector `e_k` minus its mean over the preceding `window / 2` samples)
///   exceeds `oscillation` mm. On a plant whose pressures saturate, an unstable loop grows only
///   into a bounded limit cycle; this is how it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct DivergenceGuard {
    /// Error bound, mm.
    pub bound: f64,
    /// Consecutive samples above it that trip.
    pub hold: usize,
    /// RMS of the fast part of the error that trips, mm.
    pub oscillation: f64,
    /// Samples of the oscillation window.
    pub window: usize,
    above: usize,
    recent: std::collections::VecDeque<Vector3<f64>>,
    fast: std::collections::VecDeque<f64>,
}

impl DivergenceGuard {
    /// The guard softctl uses at 50 Hz: 60 mm for 0.2 s, or a fast-part RMS of 8 mm over
    /// 2 s (a converging loop on the simulated unit shows about 1.5 mm, nearly all of it
    /// measurement noise).
    pub fn standard() -> Self {
        Self::new(60.0, 10, 8.0, 100)
    }

    /// A guard with this bound (mm), hold (samples), oscillation limit (mm) and window
    /// (samples).
    pub fn new(bound: f64, hold: usize, oscillation: f64, window: usize) -> Self {
        let window = window.max(2);
        Self {
            bound,
            hold: hold.max(1),
            oscillation,
            window,
            above: 0,
            recent: std::collections::VecDeque::with_capacity(window / 2 + 1),
            fast: std::collections::VecDeque::with_capacity(window + 1),
        }
    }
}

impl Guard for DivergenceGuard {
    fn check(&mut self, row: &LogRow) -> Option<TripReason> {
        let p = row.tip?;
        let error = (row.reference - p).norm();
        // a NaN error counts as above the bound
        if error.is_nan() || error > self.bound {
            self.above += 1;
        } else {
            self.above = 0;
        }
        if self.above >= self.hold {
            return Some(TripReason::Divergence {
                error,
                bound: self.bound,
            });
        }
        let e = row.reference - p;
        if self.recent.len() == self.window / 2 {
            let mean = self.recent.iter().sum::<Vector3<f64>>() / self.recent.len() as f64;
            if self.fast.len() == self.window {
                self.fast.pop_front();
            }
            self.fast.push_back((e - mean).norm_squared());
            self.recent.pop_front();
        }
        self.recent.push_back(e);
        if self.fast.len() == self.window {
            let rms = (self.fast.iter().sum::<f64>() / self.window as f64).sqrt();
            if rms > self.oscillation {
                return Some(TripReason::Oscillation {
                    rms,
                    limit: self.oscillation,
                });
            }
        }
        None
    }
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError<E: std::error::Error + 'static> {
    /// The plant failed.
    #[error("plant failed at t = {t:.2} s: {source}")]
    Plant {
        /// Time, s.
        t: f64,
        /// The plant's error.
        #[source]
        source: PlantError,
    },
    /// The log sink failed.
    #[error("log: {0}")]
    Log(#[source] E),
}

/// Runs `steps` periods. `reference(t)` gives the reference at t (mm); it is projected onto
/// `workspace` when given; errors are scored from `score_from` s on.
pub fn run<P, S, E>(
    plant: &mut P,
    controller: &mut Controller<S>,
    reference: &dyn Fn(f64) -> Vector3<f64>,
    steps: usize,
    score_from: f64,
    workspace: Option<&HalfEllipsoid>,
    sink: &mut dyn FnMut(&LogRow) -> Result<(), E>,
) -> Result<RunSummary, RunError<E>>
where
    P: Plant + ?Sized,
    S: FeedforwardSolver,
    E: std::error::Error + 'static,
{
    run_guarded(
        plant, controller, reference, steps, score_from, workspace, sink, None,
    )
}

/// [`run`] with a [`Guard`] that may stop it early: the row that tripped is logged, the
/// plant is sent one vent command (all chambers 0 kPa) and the summary carries the
/// [`Trip`]; the score covers the samples up to the trip.
#[allow(clippy::too_many_arguments)]
pub fn run_guarded<P, S, E>(
    plant: &mut P,
    controller: &mut Controller<S>,
    reference: &dyn Fn(f64) -> Vector3<f64>,
    steps: usize,
    score_from: f64,
    workspace: Option<&HalfEllipsoid>,
    sink: &mut dyn FnMut(&LogRow) -> Result<(), E>,
    mut guard: Option<&mut dyn Guard>,
) -> Result<RunSummary, RunError<E>>
where
    P: Plant + ?Sized,
    S: FeedforwardSolver,
    E: std::error::Error + 'static,
{
    let mut trip = None;
    let dt = plant.dt();
    let mut m = plant.info().initial;
    let (mut se, mut max_error, mut sat_time, mut scored, mut missing) =
        (Vector3::zeros(), 0.0f64, 0.0, 0, 0);
    let (mut se_true, mut n_true) = (0.0, 0usize);
    let (mut se_noise, mut n_noise) = (0.0, 0usize);
    let mut truth = plant.ground_truth();
    let mut ran = 0;
    for k in 0..steps {
        ran = k + 1;
        let t = k as f64 * dt;
        let mut r = reference(t);
        if let Some(ws) = workspace {
            r = ws.project(&r);
        }
        let out = controller.step(&r, m.tip.as_ref(), dt);
        let row = LogRow {
            t: m.t,
            reference: r,
            tip: m.tip,
            p_ff: out.p_ff,
            p_fb: out.p_fb,
            command: out.command.as_vector(),
            saturated: out.saturated,
            truth,
        };
        sink(&row).map_err(RunError::Log)?;
        if t >= score_from - 1e-9 {
            match m.tip {
                Some(p) => {
                    let e = r - p;
                    se += e.component_mul(&e);
                    max_error = max_error.max(e.norm());
                    scored += 1;
                }
                None => missing += 1,
            }
        }
        if let (true, Some(p)) = (t >= score_from - 1e-9, truth) {
            se_true += (r - p).norm_squared();
            n_true += 1;
            if let Some(tip) = m.tip {
                se_noise += (tip - p).norm_squared();
                n_noise += 1;
            }
        }
        if out.saturated {
            sat_time += dt;
        }
        if let Some(reason) = guard.as_mut().and_then(|g| g.check(&row)) {
            trip = Some(Trip { t: row.t, reason });
            plant
                .step(PressureCommand::ZERO)
                .map_err(|source| RunError::Plant { t, source })?;
            break;
        }
        m = plant
            .step(out.command)
            .map_err(|source| RunError::Plant { t, source })?;
        truth = plant.ground_truth();
    }
    let n = scored.max(1) as f64;
    let rmse_axis = (se / n).map(f64::sqrt);
    Ok(RunSummary {
        rmse: (se.sum() / n).sqrt(),
        rmse_axis,
        max_error,
        saturation_time: sat_time,
        samples: scored,
        missing,
        steps: ran,
        rmse_true: (n_true > 0).then(|| (se_true / n_true as f64).sqrt()),
        noise_rms: (n_noise > 0).then(|| (se_noise / n_noise as f64).sqrt()),
        trip,
    })
}
