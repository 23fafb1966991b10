//! [`Error`]: every way softctl-core fails, as one type.
//!
//! Each block keeps its own error and its functions return it; [`Error`] wraps each of
//! them whole with `#[from]`, so a caller that drives several blocks has one type to `?`
//! into. The list of errors is in the crate docs ([`crate`], "Errors").

use crate::analysis::linearize::LinearizeError;
use crate::analysis::tuning::SelectError;
use crate::control::controller::ControllerError;
use crate::control::inversion::InversionError;
use crate::control::mpc::MpcError;
use crate::identify::IdentifyError;
use crate::identify::csv::CsvError;
use crate::identify::dataset::DatasetError;
use crate::identify::excitation::ExcitationError;
use crate::identify::residual::ResidualError;
use crate::identify::static_map::StaticMapError;
use crate::linalg::EigenError;
use crate::model::ModelError;
use crate::reference::chain::NonFinitePoint;
use crate::reference::obstacle::ObstacleError;
use crate::reference::trajectory::TrajectoryError;
use crate::reference::user_motion::UserMotionError;
use crate::reference::workspace::WorkspaceError;
use crate::runtime::closed_loop::RunError;
use crate::runtime::plant::PlantError;
use crate::runtime::supervisor::SupervisorError;

/// A failure of softctl-core: one of its blocks' errors, wrapped whole; its message and
/// its cause chain ([`std::error::Error::source`]) are the wrapped error's, unchanged.
///
/// ```
/// use softctl_core::reference::obstacle::ObstacleConfig;
/// fn check(config: &ObstacleConfig) -> Result<(), softctl_core::Error> {
///     config.validate()?;
///     Ok(())
/// }
/// let bad = ObstacleConfig { r_in: 5.0, r_out: 1.0, ..ObstacleConfig::paper() };
/// let e = check(&bad).unwrap_err();
/// assert!(matches!(e, softctl_core::Error::Obstacle(_)));
/// assert_eq!(
///     e.to_string(),
///     "obstacle radii must be finite with 0 ≤ r_in < r_out, got r_in = 5 mm, r_out = 1 mm"
/// );
/// ```
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Identification end to end ([`crate::identify::identify`]).
    #[error(transparent)]
    Identify(#[from] IdentifyError),
    /// A CSV file's shape or a number in it ([`crate::identify::csv`]).
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// A staircase record that cannot be identified ([`crate::identify::dataset`]).
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The static map W ([`crate::identify::static_map`]).
    #[error(transparent)]
    StaticMap(#[from] StaticMapError),
    /// The residual model A, B ([`crate::identify::residual`]).
    #[error(transparent)]
    Residual(#[from] ResidualError),
    /// The excitation's settings ([`crate::identify::excitation`]).
    #[error(transparent)]
    Excitation(#[from] ExcitationError),
    /// The Koopman structure ([`crate::identify::koopman`]).
    #[error(transparent)]
    Koopman(#[from] crate::identify::koopman::KoopmanError),
    /// A model file that cannot be read or written ([`crate::model`]).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A trajectory that cannot be built or read ([`crate::reference::trajectory`]).
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// The workspace fit or shape ([`crate::reference::workspace`]).
    #[error(transparent)]
    Workspace(#[from] WorkspaceError),
    /// The obstacle layer's settings ([`crate::reference::obstacle`]).
    #[error(transparent)]
    Obstacle(#[from] ObstacleError),
    /// The user-motion settings ([`crate::reference::user_motion`]).
    #[error(transparent)]
    UserMotion(#[from] UserMotionError),
    /// A user's target that is not finite ([`crate::reference::chain`]).
    #[error(transparent)]
    NonFinitePoint(#[from] NonFinitePoint),
    /// The controller and its gains ([`crate::control::controller`]).
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// The static-map inversion ([`crate::control::inversion`]).
    #[error(transparent)]
    Inversion(#[from] InversionError),
    /// The MPC ([`crate::control::mpc`]).
    #[error(transparent)]
    Mpc(#[from] MpcError),
    /// Default gains or MPC settings chosen on the model ([`crate::analysis::tuning`]).
    #[error(transparent)]
    Select(#[from] SelectError),
    /// A closed loop linearised around the model ([`crate::analysis::linearize`]).
    #[error(transparent)]
    Linearize(#[from] LinearizeError),
    /// A plant that could not step or stop ([`crate::Plant`]).
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The supervisor's settings ([`crate::runtime::supervisor`]).
    #[error(transparent)]
    Supervisor(#[from] SupervisorError),
    /// A closed-loop run whose log is written with `std::io`
    /// ([`crate::runtime::closed_loop`]; a run with another sink returns its own
    /// [`RunError`]).
    #[error(transparent)]
    Run(#[from] RunError<std::io::Error>),
    /// Eigenvalues that did not converge ([`crate::linalg`]).
    #[error(transparent)]
    Eigen(#[from] EigenError),
}
