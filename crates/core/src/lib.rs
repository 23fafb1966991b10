//! # softctl-core
//!
//! The pure mathematics of softctl, the Rust implementation of Kumar & Barth,
//! "Control-Oriented Learning for Dynamic Tracking and Stability Analysis of Soft
//! Pneumatic Actuators". Nothing in this crate reads the clock or the filesystem: time and
//! data are passed in, so the simulator, an external plant and a real rig run the same code.
//!
//! Units (docs/conventions.md): pressure in kPa gauge, position in mm, time in s. The actuator frame
//! {X_A, Y_A, Z_A} is defined by the three base markers.
//!
//! The folders follow the block diagram of the paper's Fig. 3, in the order data flow
//! through it:
//!
//! | folder | block | in → out |
//! |---|---|---|
//! | [`identify`] | Section III: identification | staircase record → static map W, residual model A, B, M, workspace |
//! | [`model`] | the learned model | identification or model file ⇄ runtime model |
//! | [`reference`] | reference generation | time or a user's target → reachable `p_ref` |
//! | [`control`] | the learned control core | `p_ref`, measured tip, model → pressure command in `[0, P_max]` |
//! | [`analysis`] | Section IV-C and beyond | model, gains → ρ(A_aug), default gains, predicted error |
//! | [`runtime`] | the closed loop | reference, controller, plant → log, RMSE, how the run ended |
//! | [`chambers`] | — | the chamber count n and the n pressures |
//! | [`linalg`] | — | bounded eigenvalues of small nonsymmetric matrices |
//!
//! **Errors.** Each block has its own error types, precise to what it does, and its
//! functions return them, so a caller can match on the block's error:
//!
//! | block | errors |
//! |---|---|
//! | [`identify`] | [`IdentifyError`](identify::IdentifyError) (the pipeline, wrapping the three below), [`CsvError`](identify::csv::CsvError), [`DatasetError`](identify::dataset::DatasetError), [`StaticMapError`](identify::static_map::StaticMapError), [`ResidualError`](identify::residual::ResidualError), [`ExcitationError`](identify::excitation::ExcitationError), [`KoopmanError`](identify::koopman::KoopmanError) |
//! | [`model`] | [`ModelError`](model::ModelError): a model file that does not read |
//! | [`reference`](mod@reference) | [`TrajectoryError`](reference::trajectory::TrajectoryError), [`WorkspaceError`](reference::workspace::WorkspaceError), [`ObstacleError`](reference::obstacle::ObstacleError), [`UserMotionError`](reference::user_motion::UserMotionError), [`NonFinitePoint`](reference::chain::NonFinitePoint) |
//! | [`control`] | [`ControllerError`](control::controller::ControllerError), [`InversionError`](control::inversion::InversionError), [`MpcError`](control::mpc::MpcError) |
//! | [`analysis`] | [`SelectError`](analysis::tuning::SelectError) (gains and MPC chosen on the model), [`LinearizeError`](analysis::linearize::LinearizeError) |
//! | [`runtime`] | [`PlantError`] (a plant's step or stop), [`SupervisorError`](runtime::supervisor::SupervisorError), [`RunError`](runtime::closed_loop::RunError) (a closed-loop run: the plant or the log) |
//! | [`linalg`] | [`EigenError`](linalg::EigenError) |
//!
//! [`Error`] is the crate's one error type over them: each wrapped whole with `#[from]`,
//! so `?` turns any of them into it, and its message and cause chain stay the wrapped
//! error's. A cause from outside the crate (an I/O error under a plant, the protocol's
//! error, Clarabel's) is kept as a typed source ([`std::error::Error::source`]), not
//! flattened into text; messages are one line.

pub mod analysis;
pub mod chambers;
pub mod control;
mod error;
pub mod identify;
pub mod linalg;
pub mod model;
pub mod reference;
pub mod runtime;

pub use chambers::{Channels, Pressures};
pub use error::Error;
pub use runtime::plant::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

/// What most programs need, in one `use softctl_core::prelude::*;`: a record to identify, a
/// model to load or save, the paper's controller or the MPC, a reference and the closed
/// loop.
pub mod prelude {
    pub use crate::analysis::defaults::{Unchosen, choose_defaults};
    pub use crate::analysis::tuning::{select_default, select_mpc};
    pub use crate::control::controller::{
        Controller, ControllerConfig, ControllerError, Mode, TrackingController,
    };
    pub use crate::control::feedback::{FeedbackMap, Gains};
    pub use crate::control::inversion::{OfflineInverter, RealTimeInverter};
    pub use crate::control::mpc::{Mpc, MpcConfig};
    pub use crate::identify::dataset::Dataset;
    pub use crate::identify::{Identification, IdentifySettings, identify};
    pub use crate::model::{LearnedModel, ModelError, Provenance, RecordInfo};
    pub use crate::reference::chain::ReferenceChain;
    pub use crate::reference::trajectory::Trajectory;
    pub use crate::runtime::closed_loop::{ClosedLoop, LogRow, RunSummary};
    pub use crate::runtime::plant::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};
}

/// Upper pressure limit of every chamber, kPa gauge (35 psi, paper Section III-A).
pub const P_MAX_KPA: f64 = 241.0;

/// Control and measurement period, s (50 Hz, paper Section II-B).
pub const DT: f64 = 0.02;
