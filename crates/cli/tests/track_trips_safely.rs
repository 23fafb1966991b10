//! `softctl track` behind the supervisor and guards: diverging gains and Ctrl-C vent the
//! plant, the trip is the last row of the log with its reason, the exit is non-zero with
//! one error line.

mod common;

use std::process::Stdio;
use std::time::Duration;

fn model(dir: &common::Scratch) -> String {
    let data = dir.join("data.csv");
    let model = dir.join("model.json");
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
    assert!(
        common::run(["collect", "--seconds", "300", "--out", d, "--quiet"])
            .status
            .success()
    );
    assert!(
        common::run(["identify", "--data", d, "--out", m, "--holdout", "0"])
            .status
            .success()
    );
    m.to_string()
}

fn last_row(log: &std::path::Path) -> Vec<String> {
    let text = std::fs::read_to_string(log).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.last(), Some(&"event"));
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert!(rows.iter().all(|r| r.len() == header.len()));
    rows.last().unwrap().clone()
}

#[test]
fn diverging_gains_are_vented_and_reported() {
    let dir = common::Scratch::new("trip-gains");
    let m = model(&dir);
    let run = dir.join("run");
    let out = common::run([
        "track",
        "--model",
        &m,
        "--trajectory",
        "circle",
        "--kp",
        "10",
        "--ki",
        "1",
        "--allow-unstable",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let line = common::assert_one_error_line(&err, &["safety trip", "log.csv"]);
    assert!(
        line.contains("oscillation") || line.contains("divergence"),
        "{line}"
    );
    let last = last_row(&run.join("log.csv"));
    assert!(last[19].starts_with("trip:"), "{last:?}");
    // the row of the trip carries the vent
    assert_eq!(&last[13..16], &["0.000", "0.000", "0.000"]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert!(summary["trip"]["t"].as_f64().unwrap() < 10.0, "{summary}");
}

#[test]
fn ctrl_c_vents_and_keeps_the_log() {
    let dir = common::Scratch::new("trip-ctrlc");
    let m = model(&dir);
    let run = dir.join("run");
    // the simulator paced in real time through the exec protocol, so there is time to
    // interrupt
    let plant = format!("exec:{} serve-plant --realtime", common::bin_sh());
    let mut child = common::softctl_with_default_signals([
        "track",
        "--model",
        &m,
        "--plant",
        &plant,
        "--trajectory",
        "circle",
        "--out",
        run.to_str().unwrap(),
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    common::wait_for_lines(&run.join("log.csv"), 50);
    let pid = child.id().to_string();
    assert!(
        std::process::Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap()
            .success()
    );
    let status = common::wait_bounded(&mut child, Duration::from_secs(20));
    assert!(!status.success());
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    common::assert_one_error_line(&err, &["interrupted", "log.csv"]);
    let last = last_row(&run.join("log.csv"));
    assert_eq!(last[19], "trip:interrupted");
    assert_eq!(&last[13..16], &["0.000", "0.000", "0.000"]);
}

#[test]
fn gains_predicted_unstable_are_refused_before_any_command() {
    let dir = common::Scratch::new("refuse-gains");
    let m = model(&dir);
    let log = dir.join("received.log");
    let plant = format!(
        "exec:python3 {} {}",
        common::sh_quote(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/plants/recording_plant.py"
        )),
        common::sh_quote(log.to_str().unwrap())
    );
    let run = dir.join("run");
    let out = common::run([
        "track",
        "--model",
        &m,
        "--plant",
        &plant,
        "--trajectory",
        "circle",
        "--kp",
        "10",
        "--ki",
        "1",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let line = common::assert_one_error_line(
        &err,
        &["refused", "unstable", "ρ(A_aug) =", "--allow-unstable"],
    );
    // the ρ in the message is the model's, read back from `softctl stability`
    let s = common::run([
        "stability",
        "--model",
        &m,
        "--kp",
        "10",
        "--ki",
        "1",
        "--json",
    ]);
    let rho = serde_json::from_slice::<serde_json::Value>(&s.stdout).unwrap()["rho_A_aug"]
        .as_f64()
        .unwrap();
    assert!(rho > 1.02, "{rho}");
    let said: f64 = line
        .split("ρ(A_aug) = ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .expect("ρ in the message");
    // the same model, the points of another path (the run's own circle from the rest pose)
    assert!(
        said > 1.02 && (said - rho).abs() < 0.1 * rho,
        "{line} vs {rho}"
    );
    // the plant was never started: nothing was sent to it, not even a hello's answer
    assert!(
        std::fs::read_to_string(&log).map_or(true, |t| t.is_empty()),
        "the plant received commands"
    );
    assert!(!run.join("log.csv").exists());
}
