//! The plant zoo: simulated three-chamber actuators whose *structure* differs from the
//! built-in simulator's (no constant curvature, no bellows, no valve physics), so every
//! feature of softctl can be tried on plants it was not written against (docs/zoo.md).
//!
//! Zoo plants have exactly three chambers (the built-in simulator has 1 to 8); a command of
//! another count is refused with [`PlantError::WrongChannels`], never a panic.
//!
//! A zoo plant is a chain of simple, separately documented blocks, each at 1 kHz:
//!
//! ```text
//! command u ─ sat[0, p_max] ─ dead time τ_d ─ first-order lag (τ_fill / τ_exhaust) ─ p (measured)
//!   ─ hysteresis (play operators) ─ p̃ ─ static equilibrium q_eq(p̃) (universal joint +
//!   telescoping link, tanh stiffening) ─ modal mechanics q̈ + 2ζω q̇ + ω²q = ω²q_eq
//!   ─ tip p_b(q) ─ output frame R_z(α)(p_b − o) ─ latency, noise, dropout (measured tip)
//! ```
//!
//! | module | block |
//! |---|---|
//! | [`params`] | the knobs [`ZooParams`], validation, [`ZooError`] |
//! | [`members`] | the named members ([`NAMES`], [`ZooParams::named`]) |
//! | [`valve`] | dead time and pressure lag |
//! | [`hysteresis`] | play-operator hysteresis closing at 0 and p_max |
//! | [`mechanics`] | equilibrium, exact modal step, kinematics, output frame |
//!
//! Timing (ARCHITECTURE.md, "Timing conventions"): [`Plant::step`] holds the command for
//! `dt / 1 ms` inner steps and returns the measurement at the end of the period, `t_{k+1}`.
//! Its pressure is the chamber pressure at `t_{k+1}`; its tip is the pose at
//! `t_{k+1−latency}` (with the default latency of 1, the pose at `t_k`: one sample of
//! transport delay, as the built-in simulator has). The plant starts at rest (every state at
//! its zero-pressure equilibrium, no pre-roll needed), and the measurement in its info is
//! never a dropout.
//!
//! Randomness: one ChaCha8 stream seeded with the seed; every sample draws, in order, three
//! normals for the tip noise, one uniform for the dropout and three normals for the
//! pressure noise, whatever the knobs, so a noise level changes no other draw.

pub mod hysteresis;
pub mod mechanics;
pub mod members;
pub mod params;
pub mod valve;

use std::collections::VecDeque;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use softctl_core::chambers::{Channels, Pressures};
use softctl_core::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

pub use members::NAMES;
pub use params::{
    Frame, H, Hysteresis, Modes, Origin, Sensing, Statics, Valve, ZooError, ZooParams,
};

use hysteresis::Play;
use mechanics::{Mode, OutputFrame, equilibrium, tip_base};
use valve::Valves;

/// A zoo plant: [`ZooParams`] made to run.
///
/// ```
/// use softctl_core::{Plant, PressureCommand};
/// use softctl_sim::zoo::{ZooParams, ZooPlant};
/// let mut plant = ZooPlant::new(ZooParams::named("modal").unwrap().noiseless(), 1).unwrap();
/// assert_eq!(plant.info().initial.tip.unwrap().norm(), 0.0); // origin at the rest pose
/// let cmd = PressureCommand::saturate([150.0, 0.0, 0.0], 241.0).unwrap();
/// for _ in 0..150 {
///     plant.step(cmd).unwrap();
/// }
/// let tip = plant.step(cmd).unwrap().tip.unwrap();
/// assert!(tip.y < -60.0); // chamber 1 sits on +Y: the tip bends to −Y
/// ```
#[derive(Debug, Clone)]
pub struct ZooPlant {
    params: ZooParams,
    valves: Valves,
    plays: [Play; 3],
    bend: Mode,
    axial: Mode,
    /// (q, q̇) of β_x, β_y (rad, rad/s) and e (mm, mm/s).
    q: [[f64; 2]; 3],
    p_eff: [f64; 3],
    frame: OutputFrame,
    rng: ChaCha8Rng,
    /// Periods taken.
    k: u64,
    /// Noise-free output-frame tips at the last `latency + 1` sample times, oldest first.
    poses: VecDeque<Vector3<f64>>,
    truth: Vector3<f64>,
    info: PlantInfo,
}

impl ZooPlant {
    /// The plant `params` (validated) with noise stream `seed`, at rest.
    pub fn new(params: ZooParams, seed: u64) -> Result<Self, ZooError> {
        params.validate()?;
        let s = &params.statics;
        let q_rest = equilibrium(s, &[0.0; 3]);
        let frame = OutputFrame::new(&params.frame, s, params.p_max);
        let rest = frame.to_output(&tip_base(s, &q_rest));
        let n_plays = params.hysteresis.plays as usize;
        let play = Play::new(params.hysteresis.width, n_plays, params.p_max);
        let mut plant = Self {
            valves: Valves::new(
                params.dead_time_steps(),
                H,
                params.valve.tau_fill,
                params.valve.tau_exhaust,
            ),
            plays: [play.clone(), play.clone(), play],
            bend: Mode::new(params.modes.bend_freq, params.modes.bend_zeta, H),
            axial: Mode::new(params.modes.axial_freq, params.modes.axial_zeta, H),
            q: q_rest.map(|x| [x, 0.0]),
            p_eff: [0.0; 3],
            frame,
            rng: ChaCha8Rng::seed_from_u64(seed),
            k: 0,
            poses: std::iter::repeat_n(rest, params.sensing.latency as usize + 1).collect(),
            truth: rest,
            info: PlantInfo {
                dt: params.dt,
                p_max: params.p_max,
                initial: Measurement {
                    t: 0.0,
                    tip: None,
                    pressure: Pressures::zeros(Channels::THREE),
                },
                description: "softctl zoo plant".into(),
            },
            params,
        };
        let (tip, _dropped, pressure) = plant.draw();
        plant.info.initial = Measurement {
            t: 0.0,
            tip: Some(tip),
            pressure: Pressures::from_fixed(&pressure),
        };
        Ok(plant)
    }

    /// Names the plant in its [`PlantInfo`] (e.g. "zoo:modal, noise seed 3").
    pub fn with_description(mut self, description: impl Into<String>) -> Self {
        self.info.description = description.into();
        self
    }

    /// The knobs of this plant.
    pub fn params(&self) -> &ZooParams {
        &self.params
    }

    /// Time of the last measurement, s.
    pub fn time(&self) -> f64 {
        self.k as f64 * self.params.dt
    }

    /// True chamber pressures, kPa gauge.
    pub fn chamber_pressure(&self) -> [f64; 3] {
        self.valves.pressure()
    }

    /// Effective pressures after the hysteresis, kPa.
    pub fn effective_pressure(&self) -> [f64; 3] {
        self.p_eff
    }

    /// Generalized coordinates q = (β_x, β_y in rad, e in mm).
    pub fn coordinates(&self) -> [f64; 3] {
        self.q.map(|x| x[0])
    }

    /// The noise-free tip now, in the output frame, mm (no latency).
    pub fn tip_now(&self) -> Vector3<f64> {
        self.frame
            .to_output(&tip_base(&self.params.statics, &self.coordinates()))
    }

    /// The static equilibrium tip for effective pressures `p_eff` (kPa), in the output
    /// frame, mm.
    pub fn equilibrium_tip(&self, p_eff: [f64; 3]) -> Vector3<f64> {
        let s = &self.params.statics;
        self.frame.to_output(&tip_base(s, &equilibrium(s, &p_eff)))
    }

    /// The output frame's origin in the base frame, mm.
    pub fn frame_origin(&self) -> Vector3<f64> {
        self.frame.origin()
    }

    /// One inner step of 1 ms with the saturated command `u` (kPa).
    fn step_inner(&mut self, u: [f64; 3]) {
        let p = self.valves.step(u);
        for (i, play) in self.plays.iter_mut().enumerate() {
            self.p_eff[i] = play.update(p[i]);
        }
        let q_eq = equilibrium(&self.params.statics, &self.p_eff);
        self.q[0] = self.bend.step(self.q[0], q_eq[0]);
        self.q[1] = self.bend.step(self.q[1], q_eq[1]);
        self.q[2] = self.axial.step(self.q[2], q_eq[2]);
    }

    /// This sample's draws: the noisy tip of the sample behind the measurement (also set as
    /// the ground truth), whether it is dropped, and the noisy pressures.
    fn draw(&mut self) -> (Vector3<f64>, bool, Vector3<f64>) {
        let n = &self.params.sensing;
        self.truth = self.poses[0];
        let mut tip = self.truth;
        for x in tip.iter_mut() {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            *x += n.noise * z;
        }
        let dropped = self.rng.random::<f64>() < n.dropout;
        let mut pressure = Vector3::from(self.valves.pressure());
        for x in pressure.iter_mut() {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            *x += n.pressure_noise * z;
        }
        (tip, dropped, pressure)
    }
}

impl Plant for ZooPlant {
    fn info(&self) -> &PlantInfo {
        &self.info
    }

    /// The noise-free tip of the same sample as the last measurement (same latency).
    fn ground_truth(&self) -> Option<Vector3<f64>> {
        Some(self.truth)
    }

    /// Holds `command` for one period; [`PlantError::WrongChannels`] for a command of other
    /// than three chambers.
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        let p_max = self.params.p_max;
        let u = command.kpa_array::<3>()?.map(|p| p.clamp(0.0, p_max));
        for _ in 0..self.params.steps_per_period() {
            self.step_inner(u);
        }
        self.k += 1;
        let now = self.tip_now();
        if !(now.iter().all(|v| v.is_finite()) && self.q.iter().flatten().all(|v| v.is_finite())) {
            return Err(PlantError::Fault(format!(
                "zoo plant state is not finite at t = {:.3} s (q = {:?}); check the parameters",
                self.time(),
                self.q
            )));
        }
        self.poses.push_back(now);
        self.poses.pop_front();
        let (tip, dropped, pressure) = self.draw();
        Ok(Measurement {
            t: self.time(),
            tip: (!dropped).then_some(tip),
            pressure: Pressures::from_fixed(&pressure),
        })
    }
}
