//! # softctl-core
//!
//! The pure mathematics of softctl, the Rust implementation of Kumar & Barth,
//! "Control-Oriented Learning for Dynamic Tracking and Stability Analysis of Soft
//! Pneumatic Actuators". Nothing in this crate reads the clock or the filesystem: time and
//! data are passed in, so the simulator, an external plant and a real rig run the same code.
//!
//! Units (DESIGN.md): pressure in kPa gauge, position in mm, time in s. The actuator frame
//! {X_A, Y_A, Z_A} is defined by the three base markers.
//!
//! | module | block of the paper's Fig. 3 |
//! |---|---|
//! | [`plant`] | the plant interface: a pressure command in, a measurement out |
//! | [`closed_loop`] | the one closed loop: reference layers → controller → guards → plant, its log and RMSE |
//! | [`guard`] | the divergence guard: growth or self-sustained oscillation, told from hard tracking |
//! | [`controller`] | the learned control core: P = sat(P_FF + P_FB) |
//! | [`csv`] | the strict CSV reading shared by datasets and path files |
//! | [`dataset`] | the staircase training record (CSV layout of DESIGN.md) |
//! | [`excitation`] | the staircase pressure excitation of Section III-A |
//! | [`stability`] | appendix: A_aug and ρ(A_aug) (the `paper` formulation) |
//! | [`static_map`] | eq. (1)-(5): polynomial basis Θ(P) and ridge fit of W |
//! | [`inversion`] | eq. (6): bounded inversion of the static map, real-time Gauss-Newton and offline multi-start LM |
//! | [`workspace`] | Fig. 2, Section IV-B: half-ellipsoid workspace fit and projection of references |
//! | [`trajectory`] | Section IV-A, IV-B: reference trajectories (staircase, helix, lemniscate, circle, user path) in the reachable band |
//! | [`feedback`] | eq. (12)-(15): M⁺ and the task-space PI |
//! | [`identify`] | Section III-A, III-B end to end: record → W, A, B, M, workspace |
//! | [`linearize`] | any controller closed around the learned model, linearised by central differences: ρ of the loop it runs (the MPC's) |
//! | [`linalg`] | bounded eigenvalue computation for nonsymmetric matrices |
//! | [`model`] | the versioned model file |
//! | [`mpc`] | beyond the paper: model-predictive control on the learned model (QP per period) |
//! | [`residual`] | eq. (7)-(11): residual, delay embedding, EDMDc, the literal M |
//! | [`user_motion`] | Section IV-B, Fig. 9: smooth and step-like user motion with a target peak acceleration |
//! | [`obstacle`] | Section IV-B, eq. (20): obstacle blending, r_in / r_out, p_safe, w |
//! | [`reference`] | Section IV-B: source → obstacle blending → workspace projection |

pub mod closed_loop;
pub mod controller;
pub mod csv;
pub mod dataset;
pub mod excitation;
pub mod feedback;
pub mod guard;
pub mod identify;
pub mod inversion;
pub mod linalg;
pub mod linearize;
pub mod model;
pub mod mpc;
pub mod obstacle;
pub mod plant;
pub mod reference;
pub mod residual;
pub mod stability;
pub mod static_map;
pub mod supervisor;
pub mod trajectory;
pub mod tuning;
pub mod user_motion;
pub mod validation;
pub mod workspace;

pub use plant::{Measurement, Plant, PlantError, PlantInfo, PressureCommand};

/// Upper pressure limit of every chamber, kPa gauge (35 psi, paper Section III-A).
pub const P_MAX_KPA: f64 = 241.0;

/// Control and measurement period, s (50 Hz, paper Section II-B).
pub const DT: f64 = 0.02;
