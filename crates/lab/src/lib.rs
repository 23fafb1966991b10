//! softctl's experiments as a library: what the `softctl` commands do, callable from any
//! program, notebook or test without the binary.
//!
//! Each experiment is a spec (a plain struct with `Default`, the command's options; with the
//! `clap` feature the same struct is the command's arguments) run by a function that
//! returns a typed result and writes its files; progress goes to an [`observe::Observer`],
//! stop requests come from [`stop`]. Every run drives its plant through the one closed loop
//! of `softctl_core::runtime`.
//!
//! The library prints nothing: what a command shows is returned (a result struct, or the
//! Markdown or JSON that is itself the product), and remarks such as warnings go to
//! [`observe::Observer::note`]; the `softctl` binary renders both.
//!
//! | module | what it runs | paper |
//! |---|---|---|
//! | [`plant_spec`] | which plant: `sim`, `zoo:NAME`, `exec:COMMAND`, `rig:FILE.toml`, under the supervisor | |
//! | [`collect`] | the staircase excitation, written as a dataset | III-A, Fig. 4 |
//! | [`identify`] | static map, residual model and workspace from a dataset, into a model file | III, Table I |
//! | [`predict`] | a model's one-step and open-loop prediction of any record | III-B, eq. 12 |
//! | [`track`] | a trajectory with PI (FF, FB, FF+FB) or MPC, its log and figures | IV-A, Table II |
//! | [`guided`] | the obstacle layer's numbers and Fig. 10 of a tracking run | IV-B |
//! | [`interactive`] | the user-guided experiments | IV-B, Fig. 9-10 |
//! | [`live`] | the live session: marker, obstacle and trajectories picked by an operator, on the wall clock (`softctl serve`) | IV-B |
//! | [`stability`] | ρ(A_aug) for gains, random screening, validation on the plant | IV-C, Fig. 11 |
//! | [`tune`] | gains tuned on the model under a ρ margin, verified on the plant | beyond |
//! | [`robustness`] | fabricated units and slow drift | beyond |
//! | [`study`] | the plant zoo out of the box, against a gain grid | beyond |
//! | [`characterize`] | step responses and hysteresis of a simulated unit | |
//! | [`beyond`] | the report's comparison of softctl's defaults with the paper's PI | beyond |
//! | [`reproduce`] | every experiment of the paper, the report | all |
//! | [`gains`] | which gains a run uses and the refusal of predicted-unstable ones | eq. 19-21 |
//! | [`model_io`], [`runlog`], [`limits`] | datasets, model files, run logs; the bounds checked before allocating | |
//! | [`realtime`] | pacing the loop on the wall clock | |
//! | [`observe`], [`stop`] | progress for the front end; stop requests from it | |
//! | [`plot`], [`report`], [`paper`] | figures, the report's sections, the paper's published numbers | |
//!
//! Errors are `anyhow::Error` with a context chain that names the file, line or option:
//! an experiment fails for reasons of many crates (a CSV, a plant process, a socket, a
//! model) and its caller shows the chain as one line.

pub mod beyond;
pub mod characterize;
pub mod collect;
pub mod gains;
pub mod guided;
pub mod identify;
pub mod interactive;
pub mod limits;
pub mod live;
pub mod model_io;
pub mod observe;
pub mod paper;
pub mod plant_spec;
pub mod plot;
pub mod predict;
pub mod realtime;
pub mod report;
pub mod reproduce;
pub mod robustness;
pub mod runlog;
pub mod stability;
pub mod stop;
pub mod study;
pub mod track;
pub mod tune;
