//! `softctl`: learn, control and analyse a soft pneumatic actuator, after Kumar & Barth,
//! "Control-Oriented Learning for Dynamic Tracking and Stability Analysis of Soft Pneumatic
//! Actuators". See the README for the workflow and docs/conventions.md for the conventions.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use softctl_lab::{
    characterize, collect, identify, reproduce, robustness, stability, study, track, tune,
};

#[macro_use]
mod out;

mod bench;
mod commands;
mod progress;
mod rig_sim;
mod serve;
mod serve_plant;
mod signals;
#[cfg(test)]
mod spec_defaults;
mod valvebox_sim;

/// softctl: from a new soft pneumatic actuator to task-space control in an afternoon.
#[derive(Debug, Parser)]
#[command(name = "softctl", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Record a staircase excitation dataset (paper Section III-A, Fig. 4).
    Collect(collect::CollectSpec),
    /// Identify the static map, the EDMDc residual model and the workspace (Section III).
    Identify(identify::IdentifySpec),
    /// Track a reference trajectory with the paper's controller (Section IV-A, Table II).
    Track(track::TrackSpec),
    /// softctl out of the box on many plants: the zoo of other structures and fabricated
    /// units (collect → identify → track with no gains given), optionally against a
    /// brute-force gain grid and with the stability prediction validated (docs/zoo.md).
    Study(study::StudySpec),
    /// Check a model file and print what it holds.
    Inspect(identify::InspectSpec),
    /// How well a model predicts a record: the static map alone, one step ahead and open
    /// loop, RMSE per axis (Section III-B, eq. 12).
    Predict(softctl_lab::predict::PredictSpec),
    /// Expose the built-in simulator over the exec-plant JSON-lines protocol on stdin/stdout.
    ServePlant(serve_plant::Args),
    /// Step responses and the hysteresis loop of a simulated unit, with figures.
    Characterize(characterize::CharacterizeSpec),
    /// ρ(A_aug) of the learned closed loop: check gains, screen random ones, validate on
    /// the plant (Section IV-C, Fig. 11, appendix).
    Stability(stability::StabilitySpec),
    /// Tune K_P, K_I on the learned model under ρ(A_aug) ≤ margin, verify on the plant
    /// (beyond the paper).
    Tune(tune::TuneSpec),
    /// Identify and track on many fabricated units, and under slow drift (beyond the paper).
    Robustness(robustness::RobustnessSpec),
    /// Run every experiment of the paper (on the simulator or any plant) and write the report,
    /// report/index.html (docs/reproduce.md).
    Reproduce(reproduce::ReproduceSpec),
    /// The live view: a browser page with the virtual marker, the obstacle and the
    /// real-time loop (Section IV-B).
    Serve(serve::Args),
    /// Measure the speed of the simulator, the controller step, the MPC period, the stability
    /// screening and identification.
    Bench(bench::Args),
    /// Emulate a valve box on UDP (docs/valvebox.md) with the simulator's pneumatics.
    ValveboxSim(valvebox_sim::Args),
    /// Emulate a whole rig: the simulator behind a valve box and a NatNet stream (docs/rig.md).
    RigSim(rig_sim::Args),
}

/// A failure that has already been reported and only needs an exit code.
#[derive(Debug)]
pub struct Exit(pub u8);

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "exit {}", self.0)
    }
}

impl std::error::Error for Exit {}

fn main() -> ExitCode {
    // first, before any thread exists: SIGINT, SIGTERM and SIGHUP stop runs cleanly
    signals::install();
    let cli = Cli::parse();
    // the emulators are the plant's side: a signal is their ordinary, clean stop
    let emulator = matches!(
        cli.command,
        Command::ValveboxSim(_) | Command::RigSim(_) | Command::ServePlant(_)
    );
    let result = match cli.command {
        Command::Collect(a) => commands::collect::run(a),
        Command::Identify(a) => commands::identify::run(a),
        Command::Track(a) => commands::track::run(a),
        Command::Inspect(a) => commands::identify::inspect(a),
        Command::Predict(a) => commands::predict::run(a),
        Command::ServePlant(a) => serve_plant::run(a),
        Command::Characterize(a) => commands::characterize::run(a),
        Command::Stability(a) => commands::stability::run(a),
        Command::Tune(a) => commands::tune::run(a),
        Command::Robustness(a) => commands::robustness::run(a),
        Command::Reproduce(a) => commands::reproduce::run(a),
        Command::Bench(a) => bench::run(a),
        Command::ValveboxSim(a) => valvebox_sim::run(a),
        Command::RigSim(a) => rig_sim::run(a),
        Command::Serve(a) => serve::run(a),
        Command::Study(a) => commands::study::run(a),
    };
    // a signal always ends in a non-zero exit, even where the command ran to its end (a
    // batch whose runs were each stopped and reported)
    let result = result.and_then(
        |()| match softctl_lab::stop::pending().filter(|_| !emulator) {
            Some(reason) => Err(anyhow::anyhow!(
                "stopped by {}: {reason}",
                softctl_lab::stop::name(reason)
            )),
            None => Ok(()),
        },
    );
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(Exit(code)) = e.downcast_ref::<Exit>() {
                return ExitCode::from(*code);
            }
            // one line: the context chain joined, as a lab user reads it
            note!("softctl: error: {}", softctl_lab::observe::one_line(&e));
            ExitCode::from(1)
        }
    }
}
