//! [`Error`]: every way softctl-sim fails, as one type.

use crate::params::InvalidParam;
use crate::zoo::ZooError;

/// A failure of softctl-sim: a simulator parameter out of its range, or a zoo member's
/// knob (or name); the wrapped error's message and cause chain, unchanged. A running
/// plant fails with [`softctl_core::PlantError`], as every plant does.
///
/// ```
/// fn unit(n: u64) -> Result<softctl_sim::Simulator, softctl_sim::Error> {
///     Ok(softctl_sim::Simulator::new(softctl_sim::SimParams::unit(n), 0)?)
/// }
/// assert!(unit(3).is_ok());
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A simulator parameter outside its physical range.
    #[error(transparent)]
    Param(#[from] InvalidParam),
    /// A zoo member's knob outside its range, or an unknown member.
    #[error(transparent)]
    Zoo(#[from] ZooError),
}
