//! Analysis on the learned model (Section IV-C and beyond): what a controller will do
//! before it runs, and what it did after.
//!
//! In: a learned model and a controller's settings, or a closed-loop log. Out: spectral
//! radii, gains, predicted errors, outcome classes.
//!
//! | module | what it holds |
//! |---|---|
//! | [`stability`] | the appendix: A_aug of the residual dynamics closed by the PI, and ρ(A_aug) |
//! | [`linearize`] | any controller closed around the learned model, linearised by central differences |
//! | [`tuning`] | gains and MPC settings chosen on the model: predicted error, stability margin |
//! | [`defaults`] | the model's default PI gains and MPC, chosen with [`tuning`] and stored in the model |
//! | [`validation`] | what a closed loop did, classified from its tracking-error history (Fig. 11) |

pub mod defaults;
pub mod linearize;
pub mod stability;
pub mod tuning;
pub mod validation;
