//! # softctl-sim
//!
//! A physically grounded simulator of the three-bellows TPU soft pneumatic actuator of
//! Kumar & Barth, following `docs/simulator.md` (its numpy prototype `reference/sim_proto.py` is the
//! numerical reference). It implements [`softctl_core::Plant`], so every tool of softctl
//! runs on it without hardware.
//!
//! The bellows count is a parameter, n = 1 to 8 evenly spaced on the bellow circle
//! ([`SimParams::nominal`], [`SimParams::unit_with_channels`]; docs/simulator.md §1,
//! "n chambers"); three, the paper's, is the default and is bit for bit what it always was.
//!
//! | module | docs/simulator.md | what |
//! |---|---|---|
//! | [`params`] | §5, §7 | parameters, per-unit fabrication, drift, validation |
//! | [`kinematics`] | §1 | constant-curvature kinematics, tip pose |
//! | [`bellows`] | §2 | bellow tension: backbone, Prony creep, Bouc-Wen hysteresis |
//! | [`pneumatics`] | §3 | ISO 6358 valve flow |
//! | [`dynamics`] | §2, §3, §6 | the coupled right-hand side and RK4 |
//! | [`mocap`] | §4 | markers, frame, noise, dropouts |
//! | [`simulator`] | §0, §3, §6 | the 1 kHz inner loop and the 50 Hz plant |
//! | [`zoo`] | — | the plant zoo: actuators of other structures (docs/zoo.md) |
//!
//! Errors: [`InvalidParam`] (a simulator parameter) and [`zoo::ZooError`] (a zoo knob or
//! name), each returned by its own constructors and both wrapped whole by [`Error`].

pub mod bellows;
pub mod dynamics;
mod error;
pub mod kinematics;
pub mod mocap;
pub mod params;
pub mod pneumatics;
pub mod simulator;
pub mod zoo;

pub use error::Error;
pub use params::{InvalidParam, SimParams};
pub use simulator::{MarkerFrame, Simulator};
pub use zoo::{ZooParams, ZooPlant};
