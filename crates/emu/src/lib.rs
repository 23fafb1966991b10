//! # softctl-emu
//!
//! Emulators of the plants `softctl-hw` drives, for softctl (Kumar & Barth,
//! "Control-Oriented Learning for Dynamic Tracking and Stability Analysis of Soft Pneumatic
//! Actuators"): the far end of every link, built on the simulator's physics, so that the
//! drivers, the command line and a lab's own tools can be tested without a rig. A
//! deployment on a real rig needs `softctl-hw` only; this crate (and with it `softctl-sim`)
//! is for tests, demos and the emulator commands.
//!
//! | module | what | the driver it answers |
//! |---|---|---|
//! | [`plant_server`] | [`plant_server::serve`]: any [`softctl_core::Plant`] offered over the exec protocol, as `softctl serve-plant` runs it | [`softctl_hw::ExecPlant`] |
//! | [`valvebox`] | the reference valve box on the simulator's pneumatics, served over UDP, as `softctl valvebox-sim` runs it | [`softctl_hw::ValveLink`] |
//! | [`natnet_server`] | [`TestServer`]: a NatNet server on loopback, real packet layout | [`softctl_hw::natnet::NatNetClient`] |
//! | [`rig`] | the rig emulator: the simulator behind a valve box and a NatNet stream, as `softctl rig-sim` runs it | [`softctl_hw::RigPlant`] |
//!
//! Units: pressure in kPa gauge, position in mm, time in s (NatNet positions in m, as
//! Motive streams them).
//!
//! **Errors.** Every fallible function of the crate returns [`Error`], one flat enum: a
//! setting out of range names the field and its value, the plant server names the input
//! line or the step, a socket error the operation; the cause (an I/O error, the plant's
//! [`softctl_core::PlantError`], a driver's error from softctl-hw such as a
//! [`softctl_hw::valvebox::WireError`]) is kept as its source.

mod error;
mod inbox;
pub mod natnet_server;
pub mod plant_server;
pub mod rig;
pub mod valvebox;

pub use error::Error;
pub use natnet_server::{TestServer, TestServerConfig};
pub use plant_server::ServeSummary;
pub use rig::{RigSim, RigSimConfig};
pub use valvebox::{BoxConfig, Faults, ValveBoxServer, ValveBoxSim};
