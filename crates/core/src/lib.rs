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
//! | [`linalg`] | — | bounded eigenvalues of small nonsymmetric matrices |

pub mod analysis;
pub mod control;
pub mod identify;
pub mod linalg;
pub mod model;
pub mod reference;
pub mod runtime;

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
