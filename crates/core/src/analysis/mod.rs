//! Analysis on the learned model (Section IV-C and beyond): what a controller will do
//! before it runs, and what it did after.
//!
//! In: a learned model and a controller's settings, or a closed-loop log. Out: spectral
//! radii, gains, predicted errors, outcome classes.
//!
//! | module | what it holds |
//! |---|---|
//! | [`stability`] | the appendix: A_aug of the residual dynamics closed by the PI, and ρ(A_aug) |
//! | [`learned_plant`] | the learned model run as a plant (static map + EDMDc residual), which the tuning and the linearisation close their loops around |
//! | [`linearize`] | any controller closed around the learned model, linearised by central differences |
//! | [`tuning`] | gains and MPC settings chosen on the model: predicted error, stability margin |
//! | [`outcome`] | what a closed loop did (converging, oscillating, diverging), classified from its tracking-error history: how the stability predictions are checked on a plant (Fig. 11) |
//! | [`defaults`] | the model's default PI gains and MPC, chosen with [`tuning`] and stored in the model |

pub mod defaults;
pub mod learned_plant;
pub mod linearize;
pub mod outcome;
pub mod stability;
pub mod tuning;
