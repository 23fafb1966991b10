//! The learned model: what identification produced, in the form the controller and the
//! analysis read, and the versioned file it is kept in.
//!
//! In: an [`crate::identify::Identification`], or a model file's JSON. Out: a
//! [`LearnedModel`] (the runtime form) and back to JSON.
//!
//! | module | what it holds |
//! |---|---|
//! | [`file`] | the model file's serde types, their validation and the conversion to the runtime form (docs/model-file.md) |

pub mod file;

pub use file::*;
