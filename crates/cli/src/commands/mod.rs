//! The experiment commands: each hands its parsed spec to `softctl_lab` and renders the
//! result (stdout through `outln!`, remarks on stderr through `note!`); none holds
//! experiment logic.

pub mod characterize;
pub mod collect;
pub mod identify;
pub mod predict;
pub mod reproduce;
pub mod robustness;
pub mod stability;
pub mod study;
pub mod track;
pub mod tune;
