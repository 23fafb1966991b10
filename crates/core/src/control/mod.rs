//! The learned control core (the controller block of Fig. 3): `P = sat(P_FF + P_FB)`.
//!
//! In: the reference `p_ref` and the measured tip `p` (mm), and a learned model. Out: a
//! pressure command for every chamber, inside `[0, P_max]` (kPa).
//!
//! | module | what it holds |
//! |---|---|
//! | [`inversion`] | eq. (6): the bounded inversion of the static map, the feedforward `P_FF` |
//! | [`feedback`] | eq. (12)-(15): `M⁺` and the task-space PI, the feedback `P_FB` |
//! | [`controller`] | the two composed and saturated: the paper's controller, one period at a time |
//! | [`mpc`] | beyond the paper: model-predictive control on the learned model, one QP per period |

pub mod controller;
pub mod feedback;
pub mod inversion;
pub mod mpc;
