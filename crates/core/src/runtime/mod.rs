//! The running loop (Fig. 3 closed around a plant): one period at a time, under guards.
//!
//! In: a reference chain, a controller and a plant. Out: the pressure commands the plant
//! received, the log of every period and how the run ended.
//!
//! | module | what it holds |
//! |---|---|
//! | [`plant`] | the plant interface: a pressure command in, a measurement out |
//! | [`supervisor`] | the safety supervisor between every controller and every plant |
//! | [`guard`] | the divergence guard: growth or self-sustained oscillation, told from hard tracking |
//! | [`closed_loop`] | the one closed loop every experiment runs: reference → controller → guards → plant, its log and RMSE |

pub mod closed_loop;
pub mod guard;
pub mod plant;
pub mod supervisor;
