//! The lab's specs carry their defaults twice: in `Default` (for programs) and in the clap
//! attributes (for the command line). Parsed from a command line that gives only the
//! required options, every command's spec must equal the lab's `Default` with those set.

use clap::Parser;
use softctl_lab::{
    characterize, collect, identify, reproduce, robustness, stability, study, track, tune,
};

use crate::{Cli, Command};

fn parsed(args: &[&str]) -> Command {
    let mut line = vec!["softctl"];
    line.extend_from_slice(args);
    Cli::try_parse_from(line).unwrap().command
}

/// Debug text of both sides, so a mismatch names the field.
fn same(parsed: impl std::fmt::Debug, default: impl std::fmt::Debug) {
    assert_eq!(format!("{parsed:#?}"), format!("{default:#?}"));
}

#[test]
fn every_command_line_default_is_the_lab_default() {
    let Command::Collect(a) = parsed(&["collect", "--out", "d.csv"]) else {
        panic!()
    };
    same(
        a,
        collect::CollectSpec {
            out: "d.csv".into(),
            ..Default::default()
        },
    );
    let Command::Identify(a) = parsed(&["identify", "--data", "d.csv", "--out", "m.json"]) else {
        panic!()
    };
    let (data, out) = (vec!["d.csv".into()], "m.json".into());
    same(
        a,
        identify::IdentifySpec {
            data,
            out,
            ..Default::default()
        },
    );
    let Command::Inspect(a) = parsed(&["inspect", "--model", "m.json"]) else {
        panic!()
    };
    same(
        a,
        identify::InspectSpec {
            model: "m.json".into(),
            ..Default::default()
        },
    );
    let Command::Track(a) = parsed(&[
        "track",
        "--model",
        "m.json",
        "--trajectory",
        "helix",
        "--out",
        "r",
    ]) else {
        panic!()
    };
    let (model, trajectory, out) = ("m.json".into(), "helix".into(), "r".into());
    same(
        a,
        track::TrackSpec {
            model,
            trajectory,
            out,
            ..Default::default()
        },
    );
    let Command::Stability(a) = parsed(&["stability", "--model", "m.json"]) else {
        panic!()
    };
    same(
        a,
        stability::StabilitySpec {
            model: "m.json".into(),
            ..Default::default()
        },
    );
    let Command::Tune(a) = parsed(&["tune", "--model", "m.json"]) else {
        panic!()
    };
    same(
        a,
        tune::TuneSpec {
            model: "m.json".into(),
            ..Default::default()
        },
    );
    let Command::Study(a) = parsed(&["study", "--out", "s"]) else {
        panic!()
    };
    same(
        a,
        study::StudySpec {
            out: "s".into(),
            ..Default::default()
        },
    );
    let Command::Robustness(a) = parsed(&["robustness"]) else {
        panic!()
    };
    same(a, robustness::RobustnessSpec::default());
    let Command::Characterize(a) = parsed(&["characterize"]) else {
        panic!()
    };
    same(a, characterize::CharacterizeSpec::default());
    let Command::Reproduce(a) = parsed(&["reproduce"]) else {
        panic!()
    };
    same(a, reproduce::ReproduceSpec::default());
    let Command::Serve(a) = parsed(&["serve"]) else {
        panic!()
    };
    same(a.live, softctl_lab::live::LiveSpec::default());
}
