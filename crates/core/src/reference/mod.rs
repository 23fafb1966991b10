//! Reference generation (the first block of Fig. 3): where the tip should be, one period at
//! a time.
//!
//! In: time, or a user's live target, and the learned workspace. Out: a reachable tip
//! reference `p_ref` (mm, actuator frame) for the controller.
//!
//! | module | what it holds |
//! |---|---|
//! | [`trajectory`] | Section IV-A and IV-B: staircase, helix, lemniscate, circle and user paths, each a pure function of time |
//! | [`user_motion`] | Section IV-B, Fig. 9: smooth and step-like user motion with a target peak acceleration |
//! | [`obstacle`] | Section IV-B, eq. (20): obstacle blending, r_in / r_out, p_safe, w |
//! | [`workspace`] | Fig. 2, Section IV-B: the half-ellipsoid workspace, its fit and the projection onto it |
//! | [`chain`] | the layers composed in the paper's order: source → obstacle blending → workspace projection |

pub mod chain;
pub mod obstacle;
pub mod trajectory;
pub mod user_motion;
pub mod workspace;
