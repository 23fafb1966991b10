//! collect → identify → track through the exec protocol, on two plants that are not the
//! in-process simulator: `softctl serve-plant` with another fabricated unit, and a small
//! Python plant of a different structure (`plants/lag_plant.py`: lags and an algebraic
//! bend-and-extend map, no bellows or valves).

mod common;

use std::process::Command;

fn softctl(args: &[&str]) -> std::process::Output {
    let out = Command::new(common::bin()).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "softctl {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn pipeline(plant: &str, tag: &str, bound_mm: f64) {
    let dir = common::Scratch::new(tag);
    let data = dir.join("data.csv");
    let model = dir.join("model.json");
    let run = dir.join("run");
    let (d, m, r) = (
        data.to_str().unwrap(),
        model.to_str().unwrap(),
        run.to_str().unwrap(),
    );
    softctl(&[
        "collect",
        "--plant",
        plant,
        "--seconds",
        "300",
        "--out",
        d,
        "--quiet",
    ]);
    softctl(&["identify", "--data", d, "--out", m, "--holdout", "0"]);
    let out = softctl(&[
        "track",
        "--model",
        m,
        "--plant",
        plant,
        "--trajectory",
        "helix",
        "--speed",
        "25",
        "--out",
        r,
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rmse = v["rmse_mm"].as_f64().unwrap();
    eprintln!("{tag}: helix 25 mm/s RMSE {rmse:.2} mm");
    assert!(rmse < bound_mm, "{tag}: RMSE {rmse} mm");
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    // the paper's columns first, then those docs/conventions.md adds: the noise-free tip, empty on exec plants
    assert!(log.starts_with(
        "t,x_ref,y_ref,z_ref,x,y,z,P1_ff,P2_ff,P3_ff,P1_fb,P2_fb,P3_fb,P1_cmd,P2_cmd,P3_cmd,"
    ));
    let columns = log.lines().next().unwrap().split(',').count();
    for line in log.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), columns);
        assert!(
            f[16..].iter().all(|v| v.is_empty()),
            "an exec plant has no ground truth"
        );
        for c in &f[13..16] {
            let p: f64 = c.parse().unwrap();
            assert!((0.0..=241.0).contains(&p), "command {p} out of range");
        }
    }
}

#[test]
fn another_simulated_unit_through_serve_plant() {
    let plant = format!(
        "exec:{} serve-plant --unit 5 --seed 3",
        common::sh_quote(common::bin())
    );
    pipeline(&plant, "exec_unit5", 4.0);
}

#[test]
fn a_plant_of_different_structure() {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/plants/lag_plant.py");
    let plant = format!(
        "exec:python3 {}",
        common::sh_quote(&script.display().to_string())
    );
    pipeline(&plant, "exec_lag_plant", 1.5);
}

#[test]
fn four_chambers_through_serve_plant() {
    // the hello says `channels: 4`: the dataset, the model, the controller and the log
    // follow, every pressure array four long
    let plant = format!(
        "exec:{} serve-plant --chambers 4 --seed 2",
        common::sh_quote(common::bin())
    );
    let dir = common::Scratch::new("exec_four_chambers");
    let (data, model, run) = (dir.join("d.csv"), dir.join("m.json"), dir.join("run"));
    let (d, m, r) = (
        data.to_str().unwrap(),
        model.to_str().unwrap(),
        run.to_str().unwrap(),
    );
    softctl(&[
        "collect",
        "--plant",
        &plant,
        "--seconds",
        "120",
        "--out",
        d,
        "--quiet",
    ]);
    let text = std::fs::read_to_string(&data).unwrap();
    assert!(text.starts_with("t,P1_cmd,P2_cmd,P3_cmd,P4_cmd,P1,P2,P3,P4,x,y,z\n"));
    softctl(&["identify", "--data", d, "--out", m, "--holdout", "0"]);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(file["channels"], 4);
    let out = softctl(&[
        "track",
        "--model",
        m,
        "--plant",
        &plant,
        "--trajectory",
        "helix",
        "--speed",
        "10",
        "--out",
        r,
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rmse = v["rmse_mm"].as_f64().unwrap();
    eprintln!("four chambers over exec: helix 10 mm/s RMSE {rmse:.2} mm");
    assert!(rmse < 3.0, "RMSE {rmse} mm");
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    let header = log.lines().next().unwrap();
    assert!(
        header.contains("P4_ff,P1_fb") && header.contains("P4_cmd,x_true"),
        "{header}"
    );
    // a command for three chambers is refused by the four-chamber plant, naming the line
    let o = std::process::Command::new(common::bin())
        .args(["serve-plant", "--chambers", "4"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .and_then(|mut c| {
            use std::io::Write;
            c.stdin
                .take()
                .unwrap()
                .write_all(b"{\"type\":\"step\",\"pressure_cmd_kpa\":[1,2,3]}\n")?;
            c.wait_with_output()
        })
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("has 3 entries, but the plant has 4 channels"),
        "{err}"
    );
}
