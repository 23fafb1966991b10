//! Identification (Section III of the paper): from a record to the learned model.
//!
//! In: a record of pressure commands and measured tip positions (CSV, docs/conventions.md;
//! n chambers, a planar or spatial tip, episodes).
//! Out: the static map W, the residual model (A, B), the literal M, the workspace and how
//! well each fits ([`Identification`]), ready for [`crate::model`].
//!
//! | module | what it holds |
//! |---|---|
//! | [`excitation`] | Section III-A, Fig. 4: the staircase pressure excitation that collects the record, and ramps, PRBS, chirps |
//! | [`csv`] | the strict CSV reading shared by records and path files |
//! | [`dataset`] | the record: its layout (n, m), episodes, dropouts, the period and the resampling of jittered rows |
//! | [`static_map`] | eq. (1)-(5): the polynomial basis Θ(P) and the ridge fit of W |
//! | [`residual`] | eq. (7)-(11): residuals, delay embedding, EDMDc, the literal M |
//! | [`koopman`] | the second structure: direct EDMDc on delay-embedded outputs and inputs with a polynomial lift (Bruder et al.) |
//! | [`transient`] | beyond the paper: the settling time of the record's steps and the residual dynamics fitted on the transients only, a second opinion for the stability analysis |
//! | [`pipeline`] | the steps end to end, with the history and the structure chosen by cross-validation and held-out errors |

pub mod csv;
pub mod dataset;
pub mod excitation;
pub mod koopman;
pub mod pipeline;
pub mod residual;
pub mod static_map;
pub mod transient;

pub use pipeline::*;
