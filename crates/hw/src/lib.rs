//! # softctl-hw
//!
//! Drivers for plants outside the process, for softctl (Kumar & Barth, "Control-Oriented
//! Learning for Dynamic Tracking and Stability Analysis of Soft Pneumatic Actuators"): the
//! controller's end of every link to a real rig. The emulators of what sits at the other
//! end (the valve box, the rig, a NatNet server, the exec-protocol plant server) are in
//! `softctl-emu`, so a deployment on a rig does not compile the simulator.
//!
//! The external plant protocol (`docs/protocol.md`, summarised in docs/conventions.md) lets any
//! process that speaks JSON lines on stdin/stdout be a plant: another simulator, a lab's own
//! real-time bridge to a valve box and motion capture.
//!
//! | module | what |
//! |---|---|
//! | [`protocol`] | the exec-protocol messages (`hello`, `step`, `measurement`, `stop`) and their validation, for both ends |
//! | [`exec`] | [`ExecPlant`]: the controller's side, `--plant exec:COMMAND` |
//! | [`valvebox`] | the valve-box UDP protocol (`docs/valvebox.md`) and [`ValveLink`], the controller's end |
//! | [`natnet`] | OptiTrack motion capture: NatNet decoding and encoding, the client, the tip measurement |
//! | [`rig`] | [`RigPlant`]: a real rig, NatNet in and valve box out on the mocap clock (`--plant rig:FILE.toml`) |
//!
//! Units: pressure in kPa gauge, position in mm, time in s. The measurement answering a
//! step is the one taken at the end of the held period `dt`, as for every
//! [`softctl_core::Plant`].
//!
//! Every line either side reads is validated; a misbehaving peer gets a one-line error
//! naming the line, quoting it and saying what is wrong, never a panic or a hang.
//!
//! **Errors.** Each module has its own error type, precise to what it reads or drives
//! ([`protocol::ProtocolError`], [`valvebox::WireError`], [`LinkError`],
//! [`natnet::NatNetError`], [`RigError`]), and its functions return it. [`Error`] is the
//! crate's one error type over them: each wrapped whole with `#[from]`, so `?` turns any
//! of them into it, and its message and cause chain stay the wrapped error's. Every message
//! is one line and names the line, field, peer or address at fault; a cause (an I/O error,
//! the decoder's own error) stays reachable through [`std::error::Error::source`] rather
//! than being flattened into text. The plants step through [`softctl_core::Plant`], whose
//! error is the core's [`softctl_core::PlantError`].

mod error;
pub mod exec;
pub mod natnet;
pub mod protocol;
pub mod rig;
pub mod valvebox;

pub use error::Error;
pub use exec::{ExecConfig, ExecPlant};
pub use rig::{RigConfig, RigError, RigPlant};
pub use valvebox::{LinkConfig, LinkError, ValveLink};
