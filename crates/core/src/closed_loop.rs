//! The closed loop: reference → controller → plant → measurement, one 50 Hz period at a
//! time (Fig. 3 of Kumar & Barth). Time comes from the sample index, I/O from the caller's
//! log sink, so the same loop runs on the simulator, an `exec:` plant or a rig.

use nalgebra::Vector3;

use crate::controller::{Controller, FeedforwardSolver, TrackingController};
use crate::plant::{Plant, PlantError, PressureCommand};
pub use crate::supervisor::TripReason;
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
    /// A safety trip that ended the run at this row (the `event` column).
    pub event: Option<TripReason>,
}

/// The log header (DESIGN.md).
///
/// The columns `x_true,y_true,z_true` that follow DESIGN.md's are the noise-free tip when
/// the plant knows it (the simulator), empty otherwise; `event` is empty except on the row
/// where a safety trip stopped the run, which holds its reason (`trip:stale`,
/// `trip:divergence`, …; [`TripReason::code`]).
pub const LOG_HEADER: &str = "t,x_ref,y_ref,z_ref,x,y,z,P1_ff,P2_ff,P3_ff,P1_fb,P2_fb,P3_fb,P1_cmd,P2_cmd,P3_cmd,x_true,y_true,z_true,event";

impl LogRow {
    /// The row as one CSV line with its newline; a missing tip is three empty fields.
    pub fn to_csv_line(&self) -> String {
        let v = |x: &Vector3<f64>| format!("{:.4},{:.4},{:.4}", x[0], x[1], x[2]);
        let tip = self.tip.map_or(",,".to_string(), |p| v(&p));
        let truth = self.truth.map_or(",,".to_string(), |p| v(&p));
        format!(
            "{:.6},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{},{}\n",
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
            truth,
            self.event
                .map_or(String::new(), |e| format!("trip:{}", e.code()))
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

/// Watches every logged row and may stop the run (then the plant is vented).
pub trait Guard {
    /// `Some(reason)` to stop after this row.
    fn check(&mut self, row: &LogRow) -> Option<TripReason>;
}

/// Trips when a flag is set (Ctrl-C): the operator's stop, with a vent.
#[derive(Debug, Clone, Copy)]
pub struct StopFlag<'a>(pub &'a std::sync::atomic::AtomicBool);

impl Guard for StopFlag<'_> {
    fn check(&mut self, _: &LogRow) -> Option<TripReason> {
        self.0
            .load(std::sync::atomic::Ordering::SeqCst)
            .then_some(TripReason::Interrupted)
    }
}

/// Several guards; the first that trips decides.
pub struct Guards<'a>(pub Vec<&'a mut dyn Guard>);

impl std::fmt::Debug for Guards<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Guards({})", self.0.len())
    }
}

impl Guard for Guards<'_> {
    fn check(&mut self, row: &LogRow) -> Option<TripReason> {
        self.0.iter_mut().find_map(|g| g.check(row))
    }
}

/// Stops a diverging run, as the paper had to by hand (Section IV-C), before the actuator
/// hits its end stops: the plant is vented and the log kept. It trips when
/// - the tracking error stays above `bound` mm for `hold` consecutive measured samples, or
/// - the loop oscillates: over the last `window` samples the RMS of the error's fast part
///   (the error vector `e_k` minus its mean over the preceding `mean_window` samples)
///   exceeds `oscillation` mm. The mean window is short (0.2 s) so that the tracking lag
///   of a fast reference (a 100 mm/s helix turns at 0.4 Hz) stays out of the fast part,
///   while the 2-5 Hz oscillation of an unstable loop is all in it; and it must persist for
///   `persist` samples, so the quick transient of a loop pulling in from rest does not
///   count. On a plant whose pressures saturate, an unstable loop grows only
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
    /// Samples of the mean the fast part is taken against.
    pub mean_window: usize,
    /// Consecutive samples the oscillation must last.
    pub persist: usize,
    oscillating: usize,
    above: usize,
    recent: std::collections::VecDeque<Vector3<f64>>,
    fast: std::collections::VecDeque<f64>,
}

impl DivergenceGuard {
    /// The guard softctl uses at 50 Hz: 60 mm for 0.2 s, or a fast-part RMS of 8 mm over
    /// 1 s against a 0.2 s mean, lasting 1 s (a converging loop on the simulated unit shows
    /// about 1.2 mm, nearly all of it measurement noise, and about 3 mm on a 100 mm/s
    /// helix).
    pub fn standard() -> Self {
        Self::new(60.0, 10, 8.0, 50, 10).persisting(50)
    }

    /// The same guard with the oscillation required to last `samples`.
    pub fn persisting(mut self, samples: usize) -> Self {
        self.persist = samples.max(1);
        self
    }

    /// A guard with this bound (mm), hold (samples), oscillation limit (mm), window and
    /// mean window (samples).
    pub fn new(
        bound: f64,
        hold: usize,
        oscillation: f64,
        window: usize,
        mean_window: usize,
    ) -> Self {
        let window = window.max(2);
        let mean_window = mean_window.max(1);
        Self {
            bound,
            hold: hold.max(1),
            oscillation,
            window,
            mean_window,
            persist: 1,
            oscillating: 0,
            above: 0,
            recent: std::collections::VecDeque::with_capacity(mean_window + 1),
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
        if self.recent.len() == self.mean_window {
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
                self.oscillating += 1;
            } else {
                self.oscillating = 0;
            }
            if self.oscillating >= self.persist {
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

/// [`run`] with a [`Guard`] that may stop it early: the row that tripped is logged with
/// its reason in `event` and a zero command, the plant is sent one vent command (all
/// chambers 0 kPa) in place of the controller's, and the summary carries the [`Trip`]; the
/// score covers the samples up to the trip. A [`PlantError::Tripped`] from a supervised
/// plant ends the run the same way (the supervisor has vented), with one more row holding
/// the reason.
#[allow(clippy::too_many_arguments)]
pub fn run_guarded<P, S, E>(
    plant: &mut P,
    controller: &mut Controller<S>,
    reference: &dyn Fn(f64) -> Vector3<f64>,
    steps: usize,
    score_from: f64,
    workspace: Option<&HalfEllipsoid>,
    sink: &mut dyn FnMut(&LogRow) -> Result<(), E>,
    guard: Option<&mut dyn Guard>,
) -> Result<RunSummary, RunError<E>>
where
    P: Plant + ?Sized,
    S: FeedforwardSolver,
    E: std::error::Error + 'static,
{
    run_tracking(
        plant, controller, reference, steps, score_from, workspace, sink, guard,
    )
}

/// [`run_guarded`] for any [`TrackingController`] (the PI [`Controller`], the
/// [`Mpc`](crate::mpc::Mpc), a timing wrapper): the controller gets, besides the reference
/// at period k, the preview `m ↦` reference at period k + m, evaluated at `(k + m)·dt` and
/// projected onto `workspace` exactly as the logged reference is (so the preview of one
/// period and the reference of a later one are bit-identical).
#[allow(clippy::too_many_arguments)]
pub fn run_tracking<P, C, E>(
    plant: &mut P,
    controller: &mut C,
    reference: &dyn Fn(f64) -> Vector3<f64>,
    steps: usize,
    score_from: f64,
    workspace: Option<&HalfEllipsoid>,
    sink: &mut dyn FnMut(&LogRow) -> Result<(), E>,
    mut guard: Option<&mut dyn Guard>,
) -> Result<RunSummary, RunError<E>>
where
    P: Plant + ?Sized,
    C: TrackingController + ?Sized,
    E: std::error::Error + 'static,
{
    let mut trip = None;
    let t0 = plant.info().initial.t;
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
        let at = |j: usize| {
            let r = reference((k + j) as f64 * dt);
            workspace.map_or(r, |ws| ws.project(&r))
        };
        let r = at(0);
        let out = controller.step(&r, &at, m.tip.as_ref(), dt);
        let mut row = LogRow {
            t: m.t,
            reference: r,
            tip: m.tip,
            p_ff: out.p_ff,
            p_fb: out.p_fb,
            command: out.command.as_vector(),
            saturated: out.saturated,
            truth,
            event: None,
        };
        let tripped = guard.as_mut().and_then(|g| g.check(&row));
        if let Some(reason) = tripped {
            // the command of this row is not sent: the vent is
            row.event = Some(reason);
            row.command = Vector3::zeros();
        }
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
        if let Some(reason) = tripped {
            trip = Some(Trip { t: row.t, reason });
            match plant.step(PressureCommand::ZERO) {
                Ok(_) | Err(PlantError::Tripped(_)) => {}
                Err(source) => return Err(RunError::Plant { t, source }),
            }
            break;
        }
        m = match plant.step(out.command) {
            Ok(m) => m,
            Err(PlantError::Tripped(reason)) => {
                // the supervisor vented: the log gets the row of the trip, at the loop's
                // clock (a frozen measurement's own time does not advance)
                let at = (m.t + dt).max(t0 + (k + 1) as f64 * dt);
                sink(&LogRow {
                    t: at,
                    reference: r,
                    tip: None,
                    p_ff: Vector3::zeros(),
                    p_fb: Vector3::zeros(),
                    command: Vector3::zeros(),
                    saturated: false,
                    truth: None,
                    event: Some(reason),
                })
                .map_err(RunError::Log)?;
                trip = Some(Trip { t: at, reason });
                break;
            }
            Err(source) => return Err(RunError::Plant { t, source }),
        };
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
