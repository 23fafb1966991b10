//! The simulated actuator as a [`Plant`]: 1 kHz inner pressure loop (sensor → PI → spool →
//! tube delay → valve flow → chamber), RK4 at h = 1 ms, 50 Hz motion capture with latency
//! (docs/simulator.md §0, §3, §4, §6).
//!
//! Timing. Sample k of the plant is at `t_k = k · 20 ms`. [`Plant::step`] holds the command
//! as the inner loop's set-point for 20 steps of 1 ms and returns the measurement at
//! `t_{k+1}`: the sensor reading the inner loop uses at that instant and the latest
//! *delivered* camera frame. Cameras expose at every `t_k`; a frame is delivered
//! `latency` (8 ms) later, so with the default latency the frame seen at `t_{k+1}` is the
//! one exposed at `t_k` (zero-order hold of the latest delivered sample, docs/simulator.md §4).
//!
//! The cameras may run at another rate than the 50 Hz plant
//! ([`Simulator::with_camera_period`], e.g. a Motive stream at 120 Hz for
//! `softctl rig-sim --rate 120`): frame n is exposed at the first 1 ms step at or after
//! `n · period` and stamped with `n · period` (a camera's exposure clock is exact; the
//! state it sees is at most one inner step later).

use std::collections::VecDeque;

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use softctl_core::chambers::{Channels, MAX_CHANNELS, Pressures};
use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

use crate::dynamics::{Model, Q, State};
use crate::mocap::{Exposure, FRAME_PERIOD, MocapRig};
use crate::params::{InvalidParam, P_ATM, SimParams};

/// Integration step and inner-loop period, s.
pub const H: f64 = 1e-3;
/// Inner steps per 50 Hz sample.
pub const STEPS_PER_SAMPLE: u64 = 20;
/// Seconds simulated at zero command before `t = 0`, so the plant starts at its rest pose.
pub const DEFAULT_PREROLL: f64 = 5.0;

/// One camera frame's raw markers (docs/simulator.md §4) in the base frame (the frame the base
/// plate defines, before the placement errors), mm: what a motion-capture system streams.
///
/// The tip the frame gives, [`MarkerFrame::tip`], is the simulator's own measurement:
/// `R_bᵀ(mean(τ) − o)` from these markers, or `None` when any marker is missing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MarkerFrame {
    /// Frame number: camera frames since the simulator started (the pre-roll included),
    /// one every camera period (20 ms by default).
    pub number: u64,
    /// Exposure time, s since t = 0 (negative in the pre-roll): the frame number times the
    /// camera period, less the pre-roll.
    pub t: f64,
    /// Base markers β1, β2, β3 with noise, mm.
    pub base: [Vector3<f64>; 3],
    /// Tip markers τ1, τ2, τ3 with noise, mm.
    pub tip_markers: [Vector3<f64>; 3],
    /// Not seen this frame (i.i.d. dropout), in the order β1, β2, β3, τ1, τ2, τ3.
    pub dropped: [bool; 6],
    /// Tip markers τ1, τ2, τ3 hidden by an occlusion burst.
    pub occluded: [bool; 3],
    /// The tip this frame gives, mm; `None` when a marker is dropped or occluded.
    pub tip: Option<Vector3<f64>>,
}

impl MarkerFrame {
    fn new(number: u64, t: f64, e: &Exposure) -> Self {
        MarkerFrame {
            number,
            t,
            base: e.base.map(|b| b * 1e3),
            tip_markers: e.tip_markers.map(|b| b * 1e3),
            dropped: e.dropped,
            occluded: e.occluded,
            tip: e.tip.map(|y| y * 1e3),
        }
    }
}

/// One value per chamber (the first n used), for the 1 kHz loop: no allocation per step.
type PerChamberBuf = [f64; MAX_CHANNELS];

/// A fixed-length delay line of per-chamber values, allocated once.
#[derive(Debug, Clone)]
struct DelayLine {
    buf: Vec<PerChamberBuf>,
    head: usize,
}

impl DelayLine {
    fn new(delay: usize, fill: PerChamberBuf) -> Self {
        Self {
            buf: vec![fill; delay + 1],
            head: 0,
        }
    }
    fn push(&mut self, v: PerChamberBuf) {
        self.head = (self.head + 1) % self.buf.len();
        self.buf[self.head] = v;
    }
    /// The value pushed `buf.len() − 1` pushes ago.
    fn oldest(&self) -> PerChamberBuf {
        self.buf[(self.head + 1) % self.buf.len()]
    }
}

/// The simulated n-bellows actuator (n from its [`SimParams`], three by default).
///
/// ```
/// use softctl_core::{Plant, PressureCommand};
/// use softctl_sim::{SimParams, Simulator};
/// let mut sim = Simulator::new(SimParams::default(), 1).unwrap();
/// let rest = sim.info().initial.tip.unwrap();
/// assert!((rest.z - 202.0).abs() < 1.0); // 196 mm actuator + 6 mm markers, hanging
/// let cmd = PressureCommand::saturate([120.0, 0.0, 0.0], 241.0).unwrap();
/// for _ in 0..50 {
///     sim.step(cmd).unwrap();
/// }
/// assert!(sim.step(cmd).unwrap().pressure[0] > 100.0);
/// ```
///
/// Any chamber count from 1 to 8 ([`SimParams::nominal`], [`SimParams::unit_with_channels`]);
/// a command must have as many pressures as the plant has chambers:
///
/// ```
/// use softctl_core::chambers::Channels;
/// use softctl_core::{Plant, PlantError, PressureCommand};
/// use softctl_sim::{SimParams, Simulator};
/// let five = Channels::new(5).unwrap();
/// let mut sim = Simulator::new(SimParams::unit_with_channels(2, five), 1).unwrap();
/// assert_eq!(sim.info().channels(), five);
/// let m = sim.step(PressureCommand::saturate([0.0, 50.0, 100.0, 150.0, 200.0], 241.0)?)?;
/// assert_eq!(m.pressure.len(), 5);
/// let three = PressureCommand::saturate([100.0; 3], 241.0)?;
/// assert!(matches!(
///     sim.step(three),
///     Err(PlantError::WrongChannels { expected: 5, found: 3 })
/// ));
/// # Ok::<(), PlantError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Simulator {
    params: SimParams,
    model: Model,
    /// The chamber count n.
    channels: Channels,
    x: State,
    spool: PerChamberBuf,
    integral: PerChamberBuf,
    spool_line: DelayLine,
    pressure_line: DelayLine,
    /// Sensor reading (Pa gauge) the inner PI uses at its next step.
    reading: PerChamberBuf,
    alpha_v: f64,
    rng: ChaCha8Rng,
    /// Inner steps taken, including the pre-roll.
    k: u64,
    /// Inner step at which t = 0.
    k0: u64,
    rig: MocapRig,
    /// Camera frame period, s.
    camera_period: f64,
    /// Number of the next frame to expose.
    next_frame: u64,
    latency_steps: u64,
    /// Frames on their way: (delivery step, the frame, noise-free tip of the same exposure).
    in_flight: VecDeque<(u64, MarkerFrame, Vector3<f64>)>,
    delivered: Option<Vector3<f64>>,
    delivered_truth: Vector3<f64>,
    delivered_markers: MarkerFrame,
    wander: PerChamberBuf,
    info: PlantInfo,
}

impl Simulator {
    /// A simulator of the actuator `params`, with noise stream `seed`, started at its rest
    /// pose after [`DEFAULT_PREROLL`] s at zero command.
    pub fn new(params: SimParams, seed: u64) -> Result<Self, InvalidParam> {
        Self::with_preroll(params, seed, DEFAULT_PREROLL)
    }

    /// As [`Simulator::new`] with an explicit pre-roll, s (0: start straight and
    /// unpressurised at q = 0, as the prototype does).
    pub fn with_preroll(params: SimParams, seed: u64, preroll: f64) -> Result<Self, InvalidParam> {
        Self::build(params, seed, preroll, FRAME_PERIOD)
    }

    /// As [`Simulator::new`] with the cameras exposing every `period` s instead of
    /// [`FRAME_PERIOD`] (module docs), in [2 ms, 1 s]; the plant's own period stays
    /// 20 ms (a [`Plant::step`] returns the latest delivered frame). A rig emulator streams
    /// these frames ([`Simulator::markers`]).
    ///
    /// ```
    /// use softctl_sim::{SimParams, Simulator};
    /// let mut sim = Simulator::with_camera_period(SimParams::default(), 1, 1.0 / 120.0)?;
    /// let first = *sim.markers();
    /// for _ in 0..100 {
    ///     sim.step_inner_kpa([0.0; 3]); // 100 ms
    /// }
    /// let m = sim.markers();
    /// assert_eq!(m.number - first.number, 12);
    /// assert!((m.t - first.t - 0.1).abs() < 1e-9);
    /// # Ok::<(), softctl_sim::InvalidParam>(())
    /// ```
    pub fn with_camera_period(
        params: SimParams,
        seed: u64,
        period: f64,
    ) -> Result<Self, InvalidParam> {
        Self::build(params, seed, DEFAULT_PREROLL, period)
    }

    fn build(
        params: SimParams,
        seed: u64,
        preroll: f64,
        camera_period: f64,
    ) -> Result<Self, InvalidParam> {
        params.validate()?;
        if !(camera_period.is_finite() && (2.0 * H..=1.0).contains(&camera_period)) {
            return Err(InvalidParam {
                name: "camera_period".into(),
                value: camera_period,
                reason: "must be in [0.002, 1] s",
            });
        }
        if !(preroll.is_finite() && preroll >= 0.0) {
            return Err(InvalidParam {
                name: "preroll".into(),
                value: preroll,
                reason: "must be zero or positive",
            });
        }
        let model = Model::new(&params, H);
        let channels = model.channels();
        let x = model.rest_state();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let rig = MocapRig::with_frame_period(&params.mocap, camera_period);
        let mut sim = Self {
            alpha_v: 1.0 - (-H / params.pneumatics.tau_v).exp(),
            spool_line: DelayLine::new(model.n_delay, [0.0; MAX_CHANNELS]),
            pressure_line: DelayLine::new(model.n_delay, [P_ATM; MAX_CHANNELS]),
            reading: [0.0; MAX_CHANNELS],
            latency_steps: (params.mocap.latency / H).round() as u64,
            channels,
            x,
            spool: [0.0; MAX_CHANNELS],
            integral: [0.0; MAX_CHANNELS],
            k: 0,
            k0: 0,
            in_flight: VecDeque::new(),
            delivered: None,
            delivered_truth: Vector3::zeros(),
            delivered_markers: MarkerFrame::default(),
            wander: [0.0; MAX_CHANNELS],
            info: PlantInfo {
                dt: softctl_core::DT,
                p_max: softctl_core::P_MAX_KPA,
                initial: Measurement {
                    t: 0.0,
                    tip: None,
                    pressure: Pressures::zeros(channels),
                },
                description: String::new(),
            },
            rng: ChaCha8Rng::seed_from_u64(0),
            rig,
            camera_period,
            next_frame: 0,
            model,
            params,
        };
        sim.reading = sim.sense(&mut rng);
        sim.rng = rng;
        let preroll_steps = (preroll / H).round() as u64;
        let preroll_steps = preroll_steps.div_ceil(STEPS_PER_SAMPLE) * STEPS_PER_SAMPLE;
        // t = 0 falls at the end of the pre-roll (frames exposed before have t < 0)
        sim.k0 = preroll_steps;
        // a frame of the initial pose, as if the cameras had been running before t = 0
        let (frame, truth) = sim.expose();
        sim.next_frame = 1;
        sim.delivered = frame.tip;
        sim.delivered_truth = truth;
        sim.delivered_markers = frame;
        for _ in 0..preroll_steps {
            sim.step_inner(&[0.0; MAX_CHANNELS]);
        }
        sim.deliver();
        sim.info.initial = sim.measurement();
        sim.info.description = "softctl built-in simulator".into();
        Ok(sim)
    }

    /// Names the plant in its [`PlantInfo`] (e.g. "sim unit 3, seed 1").
    pub fn with_description(mut self, description: impl Into<String>) -> Self {
        self.info.description = description.into();
        self
    }

    /// The parameters of this unit.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The chamber count n.
    pub fn channels(&self) -> Channels {
        self.channels
    }

    /// Simulated time since t = 0, s.
    pub fn time(&self) -> f64 {
        (self.k as f64 - self.k0 as f64) * H
    }

    /// True chamber pressures, kPa gauge, one per chamber.
    pub fn chamber_pressures_kpa(&self) -> Pressures {
        let p = self.model.p;
        Pressures::from_fn(self.channels, |i| (self.x[p + i] - P_ATM) / 1e3)
    }

    /// The pressure sensors' current readings, kPa gauge, one per chamber.
    pub fn sensor_readings_kpa(&self) -> Pressures {
        Pressures::from_fn(self.channels, |i| self.reading[i] / 1e3)
    }

    /// [`Simulator::chamber_pressures_kpa`] of a three-chamber actuator, as a vector.
    ///
    /// # Panics
    ///
    /// If the actuator has another chamber count.
    pub fn chamber_pressure_kpa(&self) -> Vector3<f64> {
        self.assert_three("chamber_pressure_kpa");
        let p = self.model.p;
        Vector3::new(
            self.x[p] - P_ATM,
            self.x[p + 1] - P_ATM,
            self.x[p + 2] - P_ATM,
        ) / 1e3
    }

    /// [`Simulator::sensor_readings_kpa`] of a three-chamber actuator, as a vector.
    ///
    /// # Panics
    ///
    /// If the actuator has another chamber count.
    pub fn sensor_reading_kpa(&self) -> Vector3<f64> {
        self.assert_three("sensor_reading_kpa");
        Vector3::new(self.reading[0], self.reading[1], self.reading[2]) / 1e3
    }

    fn assert_three(&self, what: &str) {
        assert!(
            self.channels == Channels::THREE,
            "Simulator::{what} is for three chambers; this one has {} (use the Pressures accessor)",
            self.channels
        );
    }

    /// Configuration q = (s in m, θx, θy in rad).
    pub fn configuration(&self) -> [f64; 3] {
        [self.x[Q], self.x[Q + 1], self.x[Q + 2]]
    }

    /// The full continuous state (layout in [`crate::dynamics`]).
    pub fn state(&self) -> &State {
        &self.x
    }

    /// True pose of the tip plate: the centre of its top face, mm, and its rotation.
    pub fn tip_plate_pose(&self) -> (Vector3<f64>, Matrix3<f64>) {
        let (p, r) = self.model.geometry.tip_pose(&self.configuration());
        (p * 1e3, r)
    }

    /// What a perfect motion capture would report now: the tip-marker centroid in the
    /// frame of the base markers, mm, without noise, dropout or latency.
    pub fn ideal_tip_mm(&self) -> Vector3<f64> {
        let (p, r) = self.model.geometry.tip_pose(&self.configuration());
        self.rig.ideal(&p, &r) * 1e3
    }

    /// One 1 kHz step of the inner loop with pressure set-point `p_ref` (kPa gauge, one per
    /// chamber); returns the sensor reading the PI used, kPa gauge. Camera frames due by
    /// the end of the step are delivered ([`Simulator::markers`]).
    ///
    /// # Panics
    ///
    /// If `p_ref` does not hold one value per chamber ([`Plant::step`] returns an error
    /// instead).
    pub fn step_inner_kpa(&mut self, p_ref: impl AsRef<[f64]>) -> Pressures {
        let p_ref = p_ref.as_ref();
        assert_eq!(
            p_ref.len(),
            self.channels.get(),
            "a set-point of {} pressures for {} chambers",
            p_ref.len(),
            self.channels
        );
        let used = self.step_inner(&pa(p_ref));
        self.deliver();
        Pressures::from_fn(self.channels, |i| used[i] / 1e3)
    }

    /// The raw markers of the latest delivered camera frame (docs/simulator.md §4): the one
    /// behind the tip of the last measurement. A rig emulator streams these as motion
    /// capture; [`MarkerFrame::number`] tells a new frame from the last one.
    ///
    /// ```
    /// use softctl_core::Plant;
    /// use softctl_sim::{SimParams, Simulator};
    /// let sim = Simulator::new(SimParams::default(), 1).unwrap();
    /// let m = sim.markers();
    /// assert_eq!(m.tip, sim.info().initial.tip);
    /// assert!(m.base.iter().all(|b| b.z.abs() < 2.0)); // the base plate, mm
    /// ```
    pub fn markers(&self) -> &MarkerFrame {
        &self.delivered_markers
    }

    /// One inner step at the set-point `p_ref`, Pa gauge (the first n used); returns the
    /// reading the PI used, Pa gauge.
    fn step_inner(&mut self, p_ref: &PerChamberBuf) -> PerChamberBuf {
        let loop_ = &self.params.pressure_loop;
        let n = self.channels.get();
        let used = self.reading;
        for i in 0..n {
            // PI on the sensor reading, with conditional-integration anti-windup
            let err = p_ref[i] - used[i];
            let u = loop_.kp * err + self.integral[i] + self.params.pneumatics.null_off[i];
            let u_sat = u.clamp(-1.0, 1.0);
            // saturated (the clamp changed u) and the error pushes further into saturation
            let winding = u.abs() > 1.0 && sign(err) == sign(u);
            if !winding {
                self.integral[i] += loop_.ki * err * H;
            }
            // first-order spool, exact discretisation
            self.spool[i] += self.alpha_v * (u_sat - self.spool[i]);
        }
        // spool → chamber transport delay of the tube
        self.spool_line.push(self.spool);
        let spool_at_chamber = self.spool_line.oldest();
        self.x = self.model.rk4(&self.x, &spool_at_chamber[..n], H);
        let p = self.model.p;
        let mut chamber = [P_ATM; MAX_CHANNELS];
        chamber[..n].copy_from_slice(&self.x[p..p + n]);
        self.pressure_line.push(chamber);
        self.k += 1;
        if self.k.is_multiple_of(1000) {
            self.drift();
        }
        let mut rng = std::mem::replace(&mut self.rng, ChaCha8Rng::seed_from_u64(0));
        self.reading = self.sense(&mut rng);
        self.rng = rng;
        if self.k >= self.exposure_step(self.next_frame) {
            let (frame, truth) = self.expose();
            self.next_frame += 1;
            self.in_flight
                .push_back((self.k + self.latency_steps, frame, truth));
        }
        used
    }

    /// SDE5-like sensor at the valve end: `(1 + ε_g)(P(t − τ_d) − P_atm) + b_s + N(0, σ_p²)`.
    fn sense(&self, rng: &mut ChaCha8Rng) -> PerChamberBuf {
        let s = &self.params.pressure_loop;
        let delayed = self.pressure_line.oldest();
        let mut out = [0.0; MAX_CHANNELS];
        for (i, r) in out[..self.channels.get()].iter_mut().enumerate() {
            let noise = if s.sens_sigma > 0.0 {
                let n: f64 = StandardNormal.sample(rng);
                s.sens_sigma * n
            } else {
                0.0
            };
            *r = s.sens_gain[i] * (delayed[i] - P_ATM) + s.sens_off[i] + noise;
        }
        out
    }

    /// The camera period, s ([`FRAME_PERIOD`] unless [`Simulator::with_camera_period`]).
    pub fn camera_period(&self) -> f64 {
        self.camera_period
    }

    /// The inner step at which frame `n` is exposed: the first at or after `n · period`
    /// (the tolerance keeps 20 ms frames on every 20th step despite rounding).
    fn exposure_step(&self, n: u64) -> u64 {
        (n as f64 * self.camera_period / H - 1e-6).ceil() as u64
    }

    /// Camera frame `next_frame`: its markers and measured tip (or a dropout), and the
    /// noise-free tip of the same exposure, mm.
    fn expose(&mut self) -> (MarkerFrame, Vector3<f64>) {
        let (p, r) = self.model.geometry.tip_pose(&self.configuration());
        let truth = self.rig.ideal(&p, &r) * 1e3;
        let e = self.rig.expose_markers(&p, &r, &mut self.rng);
        let n = self.next_frame;
        let t = n as f64 * self.camera_period - self.k0 as f64 * H;
        (MarkerFrame::new(n, t, &e), truth)
    }

    fn deliver(&mut self) {
        while let Some(&(at, frame, truth)) = self.in_flight.front() {
            if at > self.k {
                break;
            }
            self.delivered = frame.tip;
            self.delivered_truth = truth;
            self.delivered_markers = frame;
            self.in_flight.pop_front();
        }
    }

    /// Aging of k0 and Ornstein-Uhlenbeck wander of the rest lengths, updated at 1 Hz.
    fn drift(&mut self) {
        let d = &self.params.drift;
        if d.a_age > 0.0 {
            let t = self.k as f64 * H;
            let f = 1.0 - d.a_age * (1.0 + t / d.t_age).ln();
            for i in 0..self.channels.get() {
                self.model.backbone[i].k0 = self.model.k0_nominal[i] * f;
            }
        }
        if d.wander_sigma > 0.0 {
            let a = (-1.0 / d.wander_tau).exp();
            for i in 0..self.channels.get() {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                self.wander[i] = a * self.wander[i] + (1.0 - a * a).sqrt() * d.wander_sigma * n;
                self.model.e_off[i] = self.wander[i];
            }
        }
    }

    fn measurement(&self) -> Measurement {
        Measurement {
            t: self.time(),
            tip: self.delivered,
            pressure: self.sensor_readings_kpa(),
        }
    }
}

/// kPa → Pa, into a per-chamber buffer.
fn pa(kpa: &[f64]) -> PerChamberBuf {
    let mut out = [0.0; MAX_CHANNELS];
    for (o, p) in out.iter_mut().zip(kpa) {
        *o = p * 1e3;
    }
    out
}

fn sign(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

impl Plant for Simulator {
    fn info(&self) -> &PlantInfo {
        &self.info
    }

    /// What a perfect motion capture would have reported for the frame behind the last
    /// measurement: same exposure, no marker noise, no dropout.
    fn ground_truth(&self) -> Option<Vector3<f64>> {
        Some(self.delivered_truth)
    }

    /// Holds `command` for one period; [`PlantError::WrongChannels`] (and no step) for a
    /// command of another chamber count.
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        if command.channels() != self.channels {
            return Err(PlantError::WrongChannels {
                expected: self.channels.get(),
                found: command.channels().get(),
            });
        }
        let p_ref = pa(command.kpa());
        for _ in 0..STEPS_PER_SAMPLE {
            self.step_inner(&p_ref);
        }
        self.deliver();
        let p_max_abs = 2.0 * self.params.pneumatics.p_supply;
        let (p, n_state) = (self.model.p, self.model.n_state);
        let sane = self.x.iter().all(|v| v.is_finite())
            && (0..self.channels.get()).all(|i| self.x[p + i] > 0.0 && self.x[p + i] < p_max_abs)
            && self.x[Q] > -self.params.mechanics.l0;
        if !sane {
            return Err(PlantError::Fault(format!(
                "simulator diverged at t = {:.3} s (state {:?}); check the parameters",
                self.time(),
                &self.x[..n_state]
            )));
        }
        Ok(self.measurement())
    }
}
