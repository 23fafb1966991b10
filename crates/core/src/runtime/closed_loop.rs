//! The closed loop of Fig. 3 of Kumar & Barth, one period at a time: reference layers
//! (source → obstacle blending → workspace projection, [`ReferenceChain`]) → controller
//! (the paper's PI or the MPC, any [`TrackingController`]) → guards (divergence,
//! oscillation, the operator's stop) → log row → plant (behind the safety supervisor).
//!
//! [`ClosedLoop::step`] is that one period, and it is the only one: batch tracking
//! ([`ClosedLoop::run`], [`run`]), the real-time pacer of the binary, the live view, the
//! stability validation and the gain verification all call it, so every path gets the same
//! guards, the same trips and the same log. Time comes from the period index, I/O from the
//! caller's log sink, so the same loop runs on the simulator, an `exec:` plant or a rig.
//!
//! A trip — a [`Guard`] on the logged row, or the supervisor inside the plant
//! ([`PlantError::Tripped`]) — logs its reason in the `event` column, sends the vent
//! (all chambers 0 kPa) in place of the controller's command, and leaves the loop
//! venting; [`ClosedLoop::resume`] starts it again (the live view's start button). A plant
//! that fails (any other [`PlantError`]) ends the run the same way: its row holds
//! `trip:plant_failure`, then the error is returned. A stop decided outside the loop (a
//! signal, the caller's output failing) is [`ClosedLoop::abort`]: the vent, then the row
//! holding its reason. So a log always ends with the row that says why it ended.

use nalgebra::Vector3;

use crate::chambers::{Channels, Pressures};
use crate::control::controller::{Controller, FeedforwardSolver, TrackingController};
use crate::reference::chain::{FnSource, ReferenceChain, ReferenceSample};
use crate::reference::workspace::HalfEllipsoid;
use crate::runtime::plant::{Measurement, Plant, PlantError, PressureCommand};
pub use crate::runtime::supervisor::TripReason;

/// One row of `run/log.csv` (docs/conventions.md columns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// Time of the measurement, s.
    pub t: f64,
    /// Reference handed to the controller (after projection), mm.
    pub reference: Vector3<f64>,
    /// Measured tip, mm, or `None` on a dropout.
    pub tip: Option<Vector3<f64>>,
    /// Feedforward pressure, kPa.
    pub p_ff: Pressures,
    /// Feedback pressure, kPa.
    pub p_fb: Pressures,
    /// Command sent, kPa.
    pub command: Pressures,
    /// Whether the command was saturated.
    pub saturated: bool,
    /// The noise-free tip behind `tip`, mm, when the plant knows it (diagnostics).
    pub truth: Option<Vector3<f64>>,
    /// A safety trip that ended the run at this row (the `event` column).
    pub event: Option<TripReason>,
}

/// The log header of the paper's actuator, n = 3 chambers (docs/conventions.md;
/// [`log_header`] for any n).
///
/// The columns `x_true,y_true,z_true` that follow the paper's are the noise-free tip when
/// the plant knows it (the simulator), empty otherwise; `event` is empty except on the row
/// where a safety trip stopped the run, which holds its reason (`trip:stale`,
/// `trip:divergence`, …; [`TripReason::code`]).
pub const LOG_HEADER: &str = "t,x_ref,y_ref,z_ref,x,y,z,P1_ff,P2_ff,P3_ff,P1_fb,P2_fb,P3_fb,P1_cmd,P2_cmd,P3_cmd,x_true,y_true,z_true,event";

/// The log header for `n` chambers: [`LOG_HEADER`] with `P1_ff..Pn_ff`,
/// `P1_fb..Pn_fb` and `P1_cmd..Pn_cmd`.
pub fn log_header(n: Channels) -> String {
    let p = |suffix: &str| {
        (1..=n.get())
            .map(|i| format!("P{i}_{suffix}"))
            .collect::<Vec<_>>()
            .join(",")
    };
    format!(
        "t,x_ref,y_ref,z_ref,x,y,z,{},{},{},x_true,y_true,z_true,event",
        p("ff"),
        p("fb"),
        p("cmd")
    )
}

impl LogRow {
    /// The row as one CSV line with its newline (the columns of [`log_header`] for the
    /// row's chamber count); a missing tip is three empty fields.
    pub fn to_csv_line(&self) -> String {
        use std::fmt::Write as _;
        let v = |x: &Vector3<f64>| format!("{:.4},{:.4},{:.4}", x[0], x[1], x[2]);
        let tip = self.tip.map_or(",,".to_string(), |p| v(&p));
        let truth = self.truth.map_or(",,".to_string(), |p| v(&p));
        let mut s = format!("{:.6},{},{},", self.t, v(&self.reference), tip);
        for p in [&self.p_ff, &self.p_fb, &self.command] {
            for x in p.iter() {
                let _ = write!(s, "{x:.3},");
            }
        }
        let event = self
            .event
            .map_or(String::new(), |e| format!("trip:{}", e.code()));
        let _ = writeln!(s, "{truth},{event}");
        s
    }
}

/// Tracking quality of a run (docs/conventions.md: RMS of ‖p_ref − p‖, plus per axis).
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

pub use crate::runtime::guard::{DivergenceGuard, GuardSettings};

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

/// [`obstacle_log_header`] for `n` chambers ([`log_header`] and the obstacle columns).
pub fn obstacle_log_header_for(n: Channels) -> String {
    format!("{},{OBSTACLE_COLUMNS}", log_header(n))
}

/// One period of the loop: the log row and every stage of the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopRow {
    /// The row of `run/log.csv` (its `reference` is the projected reference).
    pub row: LogRow,
    /// The reference chain's stages.
    pub reference: ReferenceSample,
}

impl LoopRow {
    /// `L(t) = ‖p − p_o‖` of this row's measured tip, mm (the paper's L; `None` without an
    /// obstacle or on a dropout). With [`DistanceFrom::MeasuredTip`] it is the distance the
    /// blend used; with [`DistanceFrom::Reference`] the blend used the nominal reference's.
    ///
    /// [`DistanceFrom::MeasuredTip`]: crate::reference::obstacle::DistanceFrom::MeasuredTip
    /// [`DistanceFrom::Reference`]: crate::reference::obstacle::DistanceFrom::Reference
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

/// Running sums of the tracking error (docs/conventions.md: RMS of ‖p_ref − p‖, plus per axis).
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

impl Scoring {
    fn add(&mut self, row: &LogRow, dt: f64, scored: bool) {
        self.steps += 1;
        if row.saturated {
            self.saturation_time += dt;
        }
        if !scored {
            return;
        }
        match row.tip {
            Some(p) => {
                let e = row.reference - p;
                self.se += e.component_mul(&e);
                self.max_error = self.max_error.max(e.norm());
                self.scored += 1;
            }
            None => self.missing += 1,
        }
        if let Some(p) = row.truth {
            self.se_true += (row.reference - p).norm_squared();
            self.n_true += 1;
            if let Some(tip) = row.tip {
                self.se_noise += (tip - p).norm_squared();
                self.n_noise += 1;
            }
        }
    }

    fn summary(&self, trip: Option<Trip>) -> RunSummary {
        let n = self.scored.max(1) as f64;
        RunSummary {
            rmse: (self.se.sum() / n).sqrt(),
            rmse_axis: (self.se / n).map(f64::sqrt),
            max_error: self.max_error,
            saturation_time: self.saturation_time,
            samples: self.scored,
            missing: self.missing,
            steps: self.steps,
            rmse_true: (self.n_true > 0).then(|| (self.se_true / self.n_true as f64).sqrt()),
            noise_rms: (self.n_noise > 0).then(|| (self.se_noise / self.n_noise as f64).sqrt()),
            trip,
        }
    }
}

/// How a period ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Status {
    /// The loop goes on.
    Running,
    /// A guard or the supervisor stopped it; the plant was sent the vent.
    Tripped(Trip),
}

/// The closed loop, one period per [`step`](Self::step) (module docs).
pub struct ClosedLoop<'a, C> {
    /// The controller (the paper's PI, the MPC, a timing wrapper).
    pub controller: C,
    /// The reference layers.
    pub chain: ReferenceChain<'a>,
    /// While true, every period sends [`PressureCommand::zero`] (all chambers vented)
    /// instead of the controller's command, the controller is held reset and nothing is
    /// scored. Set after a trip.
    pub venting: bool,
    guard: Option<Box<dyn Guard + 'a>>,
    score_from: f64,
    measurement: Measurement,
    truth: Option<Vector3<f64>>,
    t0: f64,
    k: usize,
    dt: f64,
    scoring: Scoring,
    trip: Option<Trip>,
    preview: Vec<Vector3<f64>>,
}

impl<C> std::fmt::Debug for ClosedLoop<'_, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClosedLoop")
            .field("chain", &self.chain)
            .field("venting", &self.venting)
            .field("guarded", &self.guard.is_some())
            .field("k", &self.k)
            .field("dt", &self.dt)
            .field("trip", &self.trip)
            .finish_non_exhaustive()
    }
}

impl<'a, C: TrackingController> ClosedLoop<'a, C> {
    /// A loop on `plant` (its first measurement and period are read from it); errors are
    /// scored from `score_from` s on.
    ///
    /// ```
    /// use nalgebra::{DMatrix, Vector3};
    /// use softctl_core::runtime::closed_loop::ClosedLoop;
    /// use softctl_core::control::controller::{Controller, ControllerConfig};
    /// use softctl_core::control::feedback::Gains;
    /// use softctl_core::control::inversion::RealTimeInverter;
    /// use softctl_core::reference::chain::{ReferenceChain, SharedPoint};
    /// use softctl_core::identify::static_map::{Basis, StaticMap};
    /// use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};
    ///
    /// // a first-order lag towards the linear map f(P) = (0, 0, 200) + 0.1·P (mm, kPa)
    /// struct Lag(PlantInfo, Vector3<f64>);
    /// impl Plant for Lag {
    ///     fn info(&self) -> &PlantInfo { &self.0 }
    ///     fn step(&mut self, c: PressureCommand) -> Result<Measurement, PlantError> {
    ///         let p = c.pressures().fixed::<3>();
    ///         self.1 += 0.3 * (Vector3::new(0.0, 0.0, 200.0) + 0.1 * p - self.1);
    ///         Ok(Measurement { t: 0.0, tip: Some(self.1), pressure: p.into() })
    ///     }
    /// }
    /// let rest = Measurement { t: 0.0, tip: Some(Vector3::new(0.0, 0.0, 200.0)), pressure: softctl_core::Pressures::zeros(softctl_core::Channels::THREE) };
    /// let info = PlantInfo { dt: 0.02, p_max: 241.0, initial: rest, description: "lag".into() };
    /// let mut plant = Lag(info, Vector3::new(0.0, 0.0, 200.0));
    /// let w = DMatrix::from_row_slice(4, 3, &[0.0, 0.0, 200.0, 24.1, 0.0, 0.0, 0.0, 24.1, 0.0, 0.0, 0.0, 24.1]);
    /// let map = StaticMap { basis: Basis::new(softctl_core::chambers::Channels::THREE, 1), w, p_max: 241.0 };
    /// let config = ControllerConfig::default().with_gains(Gains::diagonal(2.0, 10.0));
    /// let controller = Controller::new(config, map, DMatrix::zeros(3, 3), RealTimeInverter::default()).unwrap();
    /// let marker = SharedPoint::new(Some(Vector3::new(3.0, 2.0, 210.0)));
    /// let mut lp = ClosedLoop::new(&plant, controller, ReferenceChain::new(Box::new(marker)), 0.0);
    /// let mut log = Vec::new();
    /// for _ in 0..500 {
    ///     lp.step(&mut plant, &mut |row| -> Result<(), std::convert::Infallible> {
    ///         log.push(*row);
    ///         Ok(())
    ///     }).unwrap();
    /// }
    /// let tip = lp.measurement().tip.unwrap();
    /// assert!((tip - Vector3::new(3.0, 2.0, 210.0)).norm() < 0.1, "{tip}");
    /// assert_eq!(log.len(), 500);
    /// ```
    pub fn new<P: Plant + ?Sized>(
        plant: &P,
        controller: C,
        chain: ReferenceChain<'a>,
        score_from: f64,
    ) -> Self {
        let n = controller.preview_len().max(1);
        let initial = plant.info().initial;
        Self {
            controller,
            chain,
            venting: false,
            guard: None,
            score_from,
            measurement: initial,
            truth: plant.ground_truth(),
            t0: initial.t,
            k: 0,
            dt: plant.dt(),
            scoring: Scoring::default(),
            trip: None,
            preview: vec![Vector3::zeros(); n],
        }
    }

    /// The loop with `guard` watching every row (several: [`Guards`]).
    pub fn with_guard(mut self, guard: Box<dyn Guard + 'a>) -> Self {
        self.guard = Some(guard);
        self
    }

    /// Time of the reference the next step asks for, s (`k · dt`).
    pub fn time(&self) -> f64 {
        self.k as f64 * self.dt
    }

    /// The period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The latest measurement, the one the next step acts on.
    pub fn measurement(&self) -> &Measurement {
        &self.measurement
    }

    /// The trip that stopped the loop, if any (cleared by [`restart`](Self::restart)).
    pub fn trip(&self) -> Option<Trip> {
        self.trip
    }

    /// Controls again after a stop or a trip (the live view's start button): the
    /// controller and the chain forget their state and the trip is cleared; the reference
    /// clock and the scores go on.
    pub fn resume(&mut self) {
        self.controller.reset();
        self.chain.reset();
        self.trip = None;
        self.venting = false;
    }

    /// One control period: the reference at `k · dt`, the controller on the latest
    /// measurement, the guards on the row, the row to `sink`, then the plant holds the
    /// command (or, after a trip, the vent) for one period. A supervisor trip inside the
    /// plant adds one more row holding its reason. If the plant fails, the row computed
    /// before it is still handed to `sink` (what was measured before the stop belongs in
    /// the log), then the error is returned.
    pub fn step<P, E>(
        &mut self,
        plant: &mut P,
        sink: &mut dyn FnMut(&LoopRow) -> Result<(), E>,
    ) -> Result<Status, RunError<E>>
    where
        P: Plant + ?Sized,
        E: std::error::Error + 'static,
    {
        let t = self.time();
        let m = self.measurement;
        let reference = self.chain.reference(t, m.tip.as_ref());
        let r = reference.projected;
        let (p_ff, p_fb, command, saturated) = if self.venting {
            self.controller.reset();
            let n = m.pressure.channels();
            (
                Pressures::zeros(n),
                Pressures::zeros(n),
                PressureCommand::zero(n),
                false,
            )
        } else {
            self.preview[0] = r;
            for j in 1..self.preview.len() {
                self.preview[j] = self.chain.preview(t + j as f64 * self.dt);
            }
            let preview = &self.preview;
            let last = preview.len() - 1;
            let out = self.controller.step(
                &r,
                &|j: usize| preview[j.min(last)],
                m.tip.as_ref(),
                self.dt,
            );
            (out.p_ff, out.p_fb, out.command, out.saturated)
        };
        let mut row = LogRow {
            t: m.t,
            reference: r,
            tip: m.tip,
            p_ff,
            p_fb,
            command: command.pressures(),
            saturated,
            truth: self.truth,
            event: None,
        };
        let tripped = if self.venting {
            None
        } else {
            self.guard.as_mut().and_then(|g| g.check(&row))
        };
        if let Some(reason) = tripped {
            // the command of this row is not sent: the vent is
            row.event = Some(reason);
            row.command = Pressures::zeros(command.channels());
        }
        if !self.venting {
            self.scoring.add(&row, self.dt, t >= self.score_from - 1e-9);
        }
        let done = LoopRow { row, reference };
        sink(&done).map_err(RunError::Log)?;
        self.k += 1;
        let sent = if tripped.is_some() {
            PressureCommand::zero(command.channels())
        } else {
            command
        };
        match plant.step(sent) {
            Ok(next) => {
                self.measurement = next;
                self.truth = plant.ground_truth();
            }
            Err(PlantError::Tripped(reason)) => {
                // the supervisor vented: the log gets the row of the trip, at the loop's
                // clock (a frozen measurement's own time does not advance)
                let at = (m.t + self.dt).max(self.t0 + self.k as f64 * self.dt);
                let trip = Trip { t: at, reason };
                if tripped.is_none() {
                    let trip_row = LoopRow {
                        row: LogRow {
                            event: Some(reason),
                            ..self.vent_row(at, r)
                        },
                        reference,
                    };
                    sink(&trip_row).map_err(RunError::Log)?;
                }
                let trip = match tripped {
                    Some(own) => Trip {
                        t: m.t,
                        reason: own,
                    },
                    None => trip,
                };
                return Ok(self.stop_with(trip));
            }
            Err(source) => {
                // the supervisor has tried its vent; the log gets the row of the failure
                // (the run's end and its cause), then the error is returned
                let at = (m.t + self.dt).max(self.t0 + self.k as f64 * self.dt);
                let reason = tripped.unwrap_or(TripReason::PlantFailure);
                if tripped.is_none() {
                    let _ = sink(&LoopRow {
                        row: LogRow {
                            event: Some(TripReason::PlantFailure),
                            ..self.vent_row(at, r)
                        },
                        reference,
                    });
                }
                self.stop_with(Trip { t: at, reason });
                return Err(RunError::Plant { t, source });
            }
        }
        Ok(match tripped {
            Some(reason) => self.stop_with(Trip { t: m.t, reason }),
            None => Status::Running,
        })
    }

    /// A row of the vent at `t` with reference `r`: no tip, zero pressures, no event.
    fn vent_row(&self, t: f64, r: Vector3<f64>) -> LogRow {
        let zero = Pressures::zeros(self.measurement.pressure.channels());
        LogRow {
            t,
            reference: r,
            tip: None,
            p_ff: zero,
            p_fb: zero,
            command: zero,
            saturated: false,
            truth: None,
            event: None,
        }
    }

    /// Ends the run now for `reason`, seen outside the loop (a signal, the live view's
    /// output failing): the plant is sent the vent ([`PressureCommand::zero`]) first, then
    /// `sink` gets one last row at the loop's clock holding the reason and the vent. The
    /// loop is left venting with the trip set, as after any trip. A plant that fails on the
    /// vent does not change the outcome (the vent was tried; `reason` is why the run
    /// ended); a failing sink is returned after the vent.
    pub fn abort<P, E>(
        &mut self,
        plant: &mut P,
        sink: &mut dyn FnMut(&LoopRow) -> Result<(), E>,
        reason: TripReason,
    ) -> Result<Trip, RunError<E>>
    where
        P: Plant + ?Sized,
        E: std::error::Error + 'static,
    {
        let t = self.measurement.t.max(self.t0 + self.k as f64 * self.dt);
        let reference = self
            .chain
            .reference(self.time(), self.measurement.tip.as_ref());
        let n = self.measurement.pressure.channels();
        if let Ok(next) = plant.step(PressureCommand::zero(n)) {
            self.measurement = next;
        }
        let trip = Trip { t, reason };
        self.stop_with(trip);
        self.k += 1;
        sink(&LoopRow {
            row: LogRow {
                event: Some(reason),
                ..self.vent_row(t, reference.projected)
            },
            reference,
        })
        .map_err(RunError::Log)?;
        Ok(trip)
    }

    fn stop_with(&mut self, trip: Trip) -> Status {
        self.trip = Some(trip);
        self.venting = true;
        self.controller.reset();
        Status::Tripped(trip)
    }

    /// Runs `steps` periods (fewer when a trip stops the loop) as fast as the plant answers.
    pub fn run<P, E>(
        &mut self,
        plant: &mut P,
        steps: usize,
        sink: &mut dyn FnMut(&LoopRow) -> Result<(), E>,
    ) -> Result<RunSummary, RunError<E>>
    where
        P: Plant + ?Sized,
        E: std::error::Error + 'static,
    {
        for _ in 0..steps {
            if let Status::Tripped(_) = self.step(plant, sink)? {
                break;
            }
        }
        Ok(self.summary())
    }

    /// Vents the actuator: one period of [`PressureCommand::zero`], outside the log and the
    /// scores (a clean stop).
    pub fn vent<P: Plant + ?Sized>(&mut self, plant: &mut P) -> Result<Measurement, PlantError> {
        self.controller.reset();
        let n = self.measurement.pressure.channels();
        self.measurement = plant.step(PressureCommand::zero(n))?;
        self.truth = plant.ground_truth();
        Ok(self.measurement)
    }

    /// The scores so far.
    pub fn summary(&self) -> RunSummary {
        self.scoring.summary(self.trip)
    }
}

/// Runs `steps` periods of `controller` on `plant`. `reference(t)` gives the reference at t
/// (mm); it is projected onto `workspace` when given; errors are scored from `score_from`
/// s on. The one loop ([`ClosedLoop`]) with a closure as its source.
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
    run_tracking(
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
/// [`Mpc`](crate::control::mpc::Mpc), a timing wrapper): the controller gets, besides the reference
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
    guard: Option<&mut dyn Guard>,
) -> Result<RunSummary, RunError<E>>
where
    P: Plant + ?Sized,
    C: TrackingController + ?Sized,
    E: std::error::Error + 'static,
{
    let mut chain = ReferenceChain::new(Box::new(FnSource(reference)));
    if let Some(ws) = workspace {
        chain = chain.with_workspace(*ws);
    }
    let mut lp = ClosedLoop::new(plant, Borrowed(controller), chain, score_from);
    if let Some(g) = guard {
        lp = lp.with_guard(Box::new(BorrowedGuard(g)));
    }
    lp.run(plant, steps, &mut |r: &LoopRow| sink(&r.row))
}

/// A borrowed controller as the loop's own.
struct Borrowed<'c, C: ?Sized>(&'c mut C);

impl<C: TrackingController + ?Sized> TrackingController for Borrowed<'_, C> {
    fn step(
        &mut self,
        reference: &Vector3<f64>,
        preview: &dyn Fn(usize) -> Vector3<f64>,
        measurement: Option<&Vector3<f64>>,
        dt: f64,
    ) -> crate::control::controller::ControlOutput {
        self.0.step(reference, preview, measurement, dt)
    }
    fn reset(&mut self) {
        self.0.reset();
    }
    fn preview_len(&self) -> usize {
        self.0.preview_len()
    }
}

/// A borrowed guard as the loop's own.
struct BorrowedGuard<'g, 'd>(&'g mut (dyn Guard + 'd));

impl Guard for BorrowedGuard<'_, '_> {
    fn check(&mut self, row: &LogRow) -> Option<TripReason> {
        self.0.check(row)
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // the vent is exactly 0 kPa
mod tests {
    use super::*;
    use crate::control::controller::ControllerConfig;
    use crate::control::feedback::Gains;
    use crate::control::inversion::RealTimeInverter;
    use crate::identify::static_map::{Basis, StaticMap};
    use crate::reference::chain::SharedPoint;
    use crate::runtime::plant::PlantInfo;
    use nalgebra::DMatrix;

    /// A first-order lag that records its commands and fails from step `fail_at` on.
    struct Lag {
        info: PlantInfo,
        tip: Vector3<f64>,
        sent: Vec<[f64; 3]>,
        fail_at: usize,
    }

    impl Plant for Lag {
        fn info(&self) -> &PlantInfo {
            &self.info
        }
        fn step(&mut self, c: PressureCommand) -> Result<Measurement, PlantError> {
            self.sent.push(c.kpa_array::<3>()?);
            if self.sent.len() >= self.fail_at {
                return Err(PlantError::disconnected("the test plant fell over"));
            }
            let p = c.pressures().fixed::<3>();
            self.tip += 0.3 * (Vector3::new(0.0, 0.0, 200.0) + 0.1 * p - self.tip);
            Ok(Measurement {
                t: self.sent.len() as f64 * 0.02,
                tip: Some(self.tip),
                pressure: p.into(),
            })
        }
    }

    fn setup(fail_at: usize) -> (Lag, Controller<RealTimeInverter>, SharedPoint) {
        let rest = Measurement {
            t: 0.0,
            tip: Some(Vector3::new(0.0, 0.0, 200.0)),
            pressure: Pressures::zeros(Channels::THREE),
        };
        let info = PlantInfo {
            dt: 0.02,
            p_max: 241.0,
            initial: rest,
            description: "lag".into(),
        };
        let plant = Lag {
            info,
            tip: Vector3::new(0.0, 0.0, 200.0),
            sent: Vec::new(),
            fail_at,
        };
        let w = DMatrix::from_row_slice(
            4,
            3,
            &[
                0.0, 0.0, 200.0, 24.1, 0.0, 0.0, 0.0, 24.1, 0.0, 0.0, 0.0, 24.1,
            ],
        );
        let map = StaticMap {
            basis: Basis::new(crate::chambers::Channels::THREE, 1),
            w,
            p_max: 241.0,
        };
        let controller = Controller::new(
            ControllerConfig::default().with_gains(Gains::default_jacobian()),
            map,
            nalgebra::DMatrix::zeros(3, 3),
            RealTimeInverter::default(),
        )
        .unwrap();
        (
            plant,
            controller,
            SharedPoint::new(Some(Vector3::new(3.0, 2.0, 210.0))),
        )
    }

    #[test]
    fn a_plant_failure_ends_the_log_with_its_row() {
        let (mut plant, controller, marker) = setup(30);
        let mut lp = ClosedLoop::new(
            &plant,
            controller,
            ReferenceChain::new(Box::new(marker)),
            0.0,
        );
        let mut rows = Vec::new();
        let err = lp
            .run(
                &mut plant,
                100,
                &mut |r: &LoopRow| -> Result<(), std::io::Error> {
                    rows.push(r.row);
                    Ok(())
                },
            )
            .unwrap_err();
        assert!(matches!(err, RunError::Plant { .. }), "{err}");
        assert_eq!(rows.len(), 31, "30 rows before the failure and its own");
        let last = rows.last().unwrap();
        assert_eq!(last.event, Some(TripReason::PlantFailure));
        assert_eq!(last.command, Pressures::zeros(Channels::THREE));
        assert!(
            last.to_csv_line()
                .trim_end()
                .ends_with(",trip:plant_failure")
        );
        assert_eq!(
            lp.summary().trip.map(|t| t.reason),
            Some(TripReason::PlantFailure)
        );
        assert!(lp.venting);
    }

    #[test]
    fn abort_vents_first_then_logs_the_reason() {
        let (mut plant, controller, marker) = setup(usize::MAX);
        let mut lp = ClosedLoop::new(
            &plant,
            controller,
            ReferenceChain::new(Box::new(marker)),
            0.0,
        );
        let mut rows = Vec::new();
        let mut sink = |r: &LoopRow| -> Result<(), std::io::Error> {
            rows.push(r.row);
            Ok(())
        };
        lp.run(&mut plant, 50, &mut sink).unwrap();
        assert!(plant.sent.last().unwrap().iter().any(|p| *p > 1.0));
        let trip = lp
            .abort(&mut plant, &mut sink, TripReason::Terminated)
            .unwrap();
        assert_eq!(trip.reason, TripReason::Terminated);
        assert_eq!(*plant.sent.last().unwrap(), [0.0; 3]);
        assert_eq!(rows.len(), 51);
        let last = rows.last().unwrap();
        assert_eq!(last.event, Some(TripReason::Terminated));
        assert!(last.t > rows[49].t, "{} after {}", last.t, rows[49].t);
        assert_eq!(lp.summary().trip, Some(trip));
    }
}
