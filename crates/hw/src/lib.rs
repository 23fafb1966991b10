//! # softctl-hw
//!
//! Plants outside the process, for softctl (Kumar & Barth, "Control-Oriented Learning for
//! Dynamic Tracking and Stability Analysis of Soft Pneumatic Actuators").
//!
//! The external plant protocol (`docs/protocol.md`, summarised in docs/conventions.md) lets any
//! process that speaks JSON lines on stdin/stdout be a plant: another simulator, a lab's own
//! real-time bridge to a valve box and motion capture. This crate holds both ends:
//!
//! | module | what |
//! |---|---|
//! | [`protocol`] | the messages (`hello`, `step`, `measurement`, `stop`) and their validation |
//! | [`exec`] | [`ExecPlant`]: the controller's side, `--plant exec:COMMAND` |
//! | [`serve`](mod@serve) | [`serve()`]: the plant's side, as `softctl serve-plant` runs it |
//! | [`valvebox`] | the valve-box UDP protocol (`docs/valvebox.md`) and [`ValveLink`], the controller's end |
//! | [`valvebox_sim`] | the reference valve box on the simulator's pneumatics, as `softctl valvebox-sim` runs it |
//! | [`natnet`] | OptiTrack motion capture: NatNet decoding, client, test server, the tip measurement |
//! | [`rig`] | [`RigPlant`]: a real rig, NatNet in and valve box out on the mocap clock (`--plant rig:FILE.toml`) |
//! | [`rig_sim`] | the rig emulator: the simulator behind a valve box and a NatNet stream, as `softctl rig-sim` runs it |
//!
//! Units: pressure in kPa gauge, position in mm, time in s. The measurement answering a
//! step is the one taken at the end of the held period `dt`, as for every
//! [`softctl_core::Plant`].
//!
//! Every line either side reads is validated; a misbehaving peer gets a one-line error
//! naming the line, quoting it and saying what is wrong, never a panic or a hang.

pub mod exec;
mod inbox;
pub mod natnet;
pub mod protocol;
pub mod rig;
pub mod rig_sim;
pub mod serve;
pub mod valvebox;
pub mod valvebox_sim;

pub use exec::{ExecConfig, ExecPlant};
pub use rig::{RigConfig, RigError, RigPlant};
pub use serve::{ServeError, ServeSummary, serve};
pub use valvebox::{LinkConfig, LinkError, ValveLink};
