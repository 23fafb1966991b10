//! A four-chamber actuator end to end through the emulated valve box, in real time:
//! `softctl rig-sim --chambers 4` (a four-channel box, version 2 of docs/valvebox.md, and
//! the NatNet stream of the simulator's markers) and `softctl collect → identify → track
//! --plant rig:FILE.toml` as separate processes. The rig file says `channels = 4`, the box's
//! hello says so too, and the dataset, the model, the controller, the run log and the box's
//! set-point log all follow: four pressures each. A three-chamber model is refused on that
//! rig with one line before any set-point reaches the box.

mod common;
#[path = "common/rig.rs"]
mod rig;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::Scratch;
use rig::RigSim;

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

use common::run_ok as ok;

/// `softctl track` of a 10 mm/s helix for 12 s on `--plant` and `plant`'s other words.
fn track(model: &Path, plant: &[&str], out: &Path) -> Output {
    let child = Command::new(common::bin())
        .args(["track", "--model", path(model), "--plant"])
        .args(plant)
        .args(["--trajectory", "helix", "--speed", "10", "--duration", "12"])
        .args(["--json", "--out", path(out)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    common::output_bounded(child, Duration::from_secs(60))
}

fn rmse(out: &Output) -> f64 {
    assert!(out.status.success(), "{}", common::show(out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["rmse_mm"].as_f64().unwrap()
}

/// The ARM set-points the box received, in order: each four values in [0, 241] kPa.
fn arms(sim: &RigSim) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(&sim.setpoints).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("box_time,seq,mode,P1,P2,P3,P4,answered,applied,error")
    );
    let mut arms = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 10, "{line}");
        assert!(f[9].is_empty(), "the box refused a datagram: {line}");
        if f[2] == "ARM" {
            let p: Vec<f64> = f[3..7].iter().map(|v| v.parse().unwrap()).collect();
            assert!(
                p.iter().all(|p| p.is_finite() && (0.0..=241.0).contains(p)),
                "{line}"
            );
            arms.push(p);
        }
    }
    arms
}

#[test]
#[allow(clippy::float_cmp)] // a vent is exactly 0 kPa on the wire
fn four_chambers_collect_identify_and_track_through_the_valve_box() {
    let dir = Scratch::new("rig-four-chambers");
    let sim = RigSim::start(&dir, "180", &["--chambers", "4"]);
    let rig_file = std::fs::read_to_string(&sim.config).unwrap();
    assert!(rig_file.contains("\nchannels = 4\n"), "{rig_file}");
    let plant = sim.plant();

    // collect on the rig: a short staircase of one-second holds (20 levels are plenty for
    // the degree-2 map of four chambers)
    let data = dir.join("data.csv");
    let out = ok(&[
        "collect",
        "--plant",
        &plant,
        "--seconds",
        "50",
        "--hold",
        "1",
        "--seed",
        "1",
        "--out",
        path(&data),
        "--quiet",
    ]);
    common::assert_no_panic(
        &String::from_utf8_lossy(&out.stdout),
        &String::from_utf8_lossy(&out.stderr),
    );
    let text = std::fs::read_to_string(&data).unwrap();
    assert!(
        text.starts_with("t,P1_cmd,P2_cmd,P3_cmd,P4_cmd,P1,P2,P3,P4,x,y,z\n"),
        "{}",
        text.lines().next().unwrap_or("")
    );
    let rows = text.lines().count() - 1;
    assert!(
        (2400..=2520).contains(&rows),
        "{rows} rows for 50 s at 50 Hz"
    );

    // identify
    let model = dir.join("model.json");
    ok(&[
        "identify",
        "--data",
        path(&data),
        "--out",
        path(&model),
        "--holdout",
        "0",
    ]);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(file["channels"], 4);

    // track on the rig, and on the in-process four-chamber simulator for comparison
    let armed_before = arms(&sim).len();
    let on_rig = track(&model, &[&plant], &dir.join("run-rig"));
    let in_process = track(&model, &["sim", "--chambers", "4"], &dir.join("run-sim"));
    let (r, s) = (rmse(&on_rig), rmse(&in_process));
    eprintln!("four chambers, helix 10 mm/s, 12 s: rig {r:.2} mm, in-process {s:.2} mm");
    assert!(r < 4.0, "rig RMSE {r} mm");
    assert!(r < s + 1.5, "rig {r} mm vs in-process {s} mm");
    let log = std::fs::read_to_string(dir.join("run-rig").join("log.csv")).unwrap();
    let header = log.lines().next().unwrap();
    assert!(
        header.starts_with("t,x_ref,y_ref,z_ref,x,y,z,P1_ff,P2_ff,P3_ff,P4_ff,")
            && header.contains("P4_cmd,"),
        "{header}"
    );
    let columns = header.split(',').count();
    for line in log.lines().skip(1) {
        assert_eq!(line.split(',').count(), columns, "{line}");
        assert!(!line.contains("trip:"), "{line}");
    }
    let armed = arms(&sim).len() - armed_before;
    assert!(armed >= 590, "{armed} ARMs for 12 s at 50 Hz");

    // a three-chamber model on the four-chamber rig: one line, no set-point sent
    let data3 = dir.join("data3.csv");
    let model3 = dir.join("model3.json");
    ok(&[
        "collect",
        "--plant",
        "sim",
        "--seconds",
        "50",
        "--hold",
        "1",
        "--out",
        path(&data3),
        "--quiet",
    ]);
    ok(&[
        "identify",
        "--data",
        path(&data3),
        "--out",
        path(&model3),
        "--holdout",
        "0",
    ]);
    let before = arms(&sim).len();
    let out = track(&model3, &[&plant], &dir.join("run-3"));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    common::assert_one_error_line(&stderr, &["3 chambers", "4 pressure channels"]);
    // the plant is left as every way out leaves it, vented (an ARM at 0 kPa, the
    // supervisor's), and nothing else reached the box
    let after = arms(&sim);
    assert!(
        after[before..].iter().all(|p| p.iter().all(|&v| v == 0.0)),
        "{:?}",
        &after[before..]
    );
}
