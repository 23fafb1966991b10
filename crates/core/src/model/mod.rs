//! The learned model: what identification produced, in the form the controller and the
//! analysis read, and the versioned file it is kept in.
//!
//! In: an [`Identification`](crate::identify::Identification)
//! ([`into_model`](crate::identify::Identification::into_model)), or a model file's JSON
//! ([`LearnedModel::from_json`]). Out: a [`LearnedModel`], and its JSON
//! ([`LearnedModel::to_json`]). No filesystem: the caller reads and writes the text.
//!
//! | module | what it holds |
//! |---|---|
//! | [`learned`] | the runtime model, its default controller and MPC settings |
//! | [`file`] | the file's own serde types, their validation and the conversion to and from the runtime model (docs/model-file.md) |

pub mod file;
pub mod learned;

pub use file::*;
pub use learned::*;
