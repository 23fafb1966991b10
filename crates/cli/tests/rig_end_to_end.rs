//! The rig end to end on loopback, in real time: `softctl rig-sim` (the simulator behind a
//! valve box and a NatNet stream of its own markers) and `softctl collect|track --plant
//! rig:FILE.toml` as separate processes, as on a lab's bench.
//!
//! The model: identified from an in-process staircase of the same simulated unit (150 s
//! simulated in under a second) instead of a staircase collected on the rig (150 s of real
//! time); the rig-sim runs the same unit, so the model fits it as well. A short staircase on
//! the rig checks `collect` there.
//!
//! Fault tests, each checking that no NaN or out-of-range set-point reached the box (the
//! emulator's set-point log), that `run/log.csv` is intact up to the fault, and the exit: a
//! frozen mocap stream, a valve box that stops answering and the emulator killed mid-run
//! end with a non-zero exit and one error line naming the fault; corrupted, duplicated and
//! reordered datagrams on both ends are survived.

mod common;
#[path = "common/rig.rs"]
mod rig;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::Scratch;
use rig::RigSim;

/// `run/log.csv`'s header (the columns of docs/conventions.md: the paper's, the noise-free tip, the supervisor's event).
const LOG_HEADER: &str = "t,x_ref,y_ref,z_ref,x,y,z,P1_ff,P2_ff,P3_ff,P1_fb,P2_fb,P3_fb,P1_cmd,P2_cmd,P3_cmd,x_true,y_true,z_true,event";

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A model of unit 0 from an in-process staircase.
fn model(dir: &Scratch) -> PathBuf {
    let data = dir.join("data.csv");
    let model = dir.join("model.json");
    for args in [
        vec![
            "collect",
            "--plant",
            "sim",
            "--seconds",
            "150",
            "--seed",
            "1",
            "--out",
            path(&data),
            "--quiet",
        ],
        vec![
            "identify",
            "--data",
            path(&data),
            "--out",
            path(&model),
            "--holdout",
            "0",
        ],
    ] {
        let out = common::run(&args);
        assert!(out.status.success(), "{args:?}: {}", common::show(&out));
    }
    model
}

/// `softctl track` of a 25 mm/s helix for `seconds` on `plant`.
fn track(model: &Path, plant: &str, out: &Path, seconds: &str) -> Output {
    let child = Command::new(common::bin())
        .args(["track", "--model", path(model), "--plant", plant])
        .args([
            "--trajectory",
            "helix",
            "--speed",
            "25",
            "--duration",
            seconds,
        ])
        .args(["--json", "--out", path(out)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    common::output_bounded(child, Duration::from_secs(40))
}

fn rmse(out: &Output) -> f64 {
    assert!(out.status.success(), "{}", common::show(out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["rmse_mm"].as_f64().unwrap()
}

/// Every line of `run/log.csv` parses, under the right header, with commands in range;
/// returns the rows and the events (`trip:…`) found.
fn assert_log_intact(run: &Path) -> (usize, Vec<String>) {
    let text = std::fs::read_to_string(run.join("log.csv")).unwrap();
    assert!(text.ends_with('\n'), "log.csv ends with a partial line");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(LOG_HEADER));
    let mut rows = 0;
    let mut events = Vec::new();
    for (k, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 20, "row {k}: {line}");
        if !f[19].is_empty() {
            assert!(f[19].starts_with("trip:"), "row {k}: {line}");
            events.push(f[19].to_string());
        }
        let num = |i: usize| -> f64 {
            f[i].parse()
                .unwrap_or_else(|e| panic!("row {k} field {i} `{}`: {e}", f[i]))
        };
        assert!(num(0).is_finite());
        for i in (1..4).chain(7..16) {
            assert!(num(i).is_finite(), "row {k}: {line}");
        }
        let tip: Vec<&&str> = f[4..7].iter().filter(|v| v.is_empty()).collect();
        assert!(tip.is_empty() || tip.len() == 3, "row {k}: {line}");
        for (i, c) in f.iter().enumerate().take(16).skip(13) {
            assert!((0.0..=241.0).contains(&num(i)), "row {k}: command {c}");
        }
        rows += 1;
    }
    (rows, events)
}

/// Every datagram the emulated box received decoded (no NaN, nothing out of range: the
/// box refuses those as invalid and the log says why), every ARM within [0, 241] kPa.
fn assert_setpoints_sane(sim: &RigSim) -> usize {
    let text = std::fs::read_to_string(&sim.setpoints).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("box_time,seq,mode,P1,P2,P3,answered,applied,error")
    );
    let mut arms = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 9, "{line}");
        assert!(f[8].is_empty(), "the box refused a datagram: {line}");
        if f[2] == "ARM" {
            arms += 1;
            for v in &f[3..6] {
                let p: f64 = v.parse().unwrap();
                assert!(p.is_finite() && (0.0..=241.0).contains(&p), "{line}");
            }
        }
    }
    arms
}

/// One stderr line, `softctl: error: …`, mentioning one of `any`.
fn assert_error_names(out: &Output, any: &[&str]) -> String {
    assert!(!out.status.success(), "{}", common::show(out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    common::assert_no_panic(&String::from_utf8_lossy(&out.stdout), &stderr);
    let line = common::assert_one_error_line(&stderr, &[]).to_string();
    let lower = line.to_lowercase();
    assert!(
        any.iter().any(|n| lower.contains(&n.to_lowercase())),
        "the error names none of {any:?}: {line}"
    );
    line
}

/// The rig runs on the wall clock: its tests take turns, so they do not starve each other
/// of the machine's cores (a starved loop trips the box's 200 ms watchdog).
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn a_helix_on_the_rig_tracks_like_the_in_process_simulator() {
    let _serial = serial();
    let dir = Scratch::new("rig-helix");
    let model = model(&dir);
    let sim = RigSim::start(&dir, "60", &[]);
    let rig = track(&model, &sim.plant(), &dir.join("run-rig"), "12");
    let in_process = track(&model, "sim", &dir.join("run-sim"), "12");
    let (r, s) = (rmse(&rig), rmse(&in_process));
    eprintln!("helix 25 mm/s, 12 s: rig {r:.2} mm, in-process {s:.2} mm");
    // measured 1.17 mm on the rig and 1.64 mm in-process (the rig's calibrated base frame
    // removes the live frame's tilt noise, docs/natnet.md); 3 mm leaves room for a loaded
    // machine's jitter in a real-time loop
    assert!(r < 3.0, "rig RMSE {r} mm");
    assert!(r < s + 1.0, "rig {r} mm vs in-process {s} mm");
    assert_eq!(assert_log_intact(&dir.join("run-rig")), (600, vec![]));
    assert!(assert_setpoints_sane(&sim) >= 600);
}

#[test]
fn collect_runs_on_the_rig() {
    let _serial = serial();
    let dir = Scratch::new("rig-collect");
    let sim = RigSim::start(&dir, "60", &[]);
    let data = dir.join("rig.csv");
    let out = common::run([
        "collect",
        "--plant",
        &sim.plant(),
        "--seconds",
        "2",
        "--hold",
        "1",
        "--out",
        path(&data),
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", common::show(&out));
    let d = common::read_dataset(&data);
    assert_eq!(d.header, common::HEADER);
    assert_eq!(d.rows.len(), 100);
    let mut last = -1.0;
    for row in &d.rows {
        assert_eq!(row.len(), 10);
        // the rig's clock: frame timestamps, 20 ms apart unless a frame was passed over
        let t = common::num(row, 0);
        assert!(
            t > last && t - last < 0.1 || last < 0.0,
            "t {t} after {last}"
        );
        last = t;
        for i in 1..=3 {
            assert!((0.0..=241.0).contains(&common::num(row, i)));
        }
    }
    let meta = common::read_meta(&data);
    assert_eq!(meta["plant"]["kind"], "rig");
    assert_eq!(meta["complete"], true);
    assert_setpoints_sane(&sim);
}

#[test]
fn rig_fault_frozen_mocap_stream() {
    let _serial = serial();
    let dir = Scratch::new("rig-frozen");
    let model = model(&dir);
    let sim = RigSim::start(&dir, "60", &["--freeze-mocap-after", "3"]);
    let run = dir.join("run");
    let out = track(&model, &sim.plant(), &run, "10");
    let line = assert_error_names(&out, &["mocap stream frozen", "stale"]);
    eprintln!("frozen stream: {line}");
    // the rig's own `lost_after` (1 s of wall time) ends the run before the supervisor's
    // stale vent, which counts dt = 20 ms per stale step while each stale step waits
    // `frame_timeout` = 0.1 s for a frame
    let (rows, events) = assert_log_intact(&run);
    assert!((50..500).contains(&rows), "{rows} rows before the fault");
    // the log ends with the row of whichever came first, the rig's failure or the
    // supervisor's stale vent
    assert!(
        matches!(
            events.as_slice(),
            [e] if e == "trip:plant_failure" || e == "trip:stale"
        ),
        "{events:?}"
    );
    assert_setpoints_sane(&sim);
}

#[test]
fn rig_fault_valve_box_stops_answering() {
    let _serial = serial();
    let dir = Scratch::new("rig-deaf");
    let model = model(&dir);
    // RESET, then an ARM and a QUERY per step: about 150 steps, 3 s, before it goes deaf
    let sim = RigSim::start(&dir, "60", &["--stop-answering-after", "300"]);
    let run = dir.join("run");
    let out = track(&model, &sim.plant(), &run, "10");
    let line = assert_error_names(&out, &["valve box"]);
    assert!(line.contains("stopped answering"), "{line}");
    eprintln!("deaf box: {line}");
    let (rows, _) = assert_log_intact(&run);
    assert!((140..=160).contains(&rows), "{rows} rows before the fault");
    assert_setpoints_sane(&sim);
}

#[test]
fn rig_fault_corrupted_and_reordered_datagrams_are_survived() {
    let _serial = serial();
    let dir = Scratch::new("rig-garbled");
    let model = model(&dir);
    let sim = RigSim::start(
        &dir,
        "60",
        &[
            "--corrupt",
            "0.05",
            "--reorder",
            "0.05",
            "--duplicate",
            "0.05",
            "--mocap-reorder",
            "0.05",
            "--mocap-duplicate",
            "0.05",
            "--mocap-drop",
            "0.02",
        ],
    );
    let run = dir.join("run");
    let out = track(&model, &sim.plant(), &run, "10");
    let r = rmse(&out);
    eprintln!("corrupted, duplicated, reordered: helix RMSE {r:.2} mm");
    assert!(r < 3.5, "RMSE {r} mm");
    assert_eq!(assert_log_intact(&run), (500, vec![]));
    assert_setpoints_sane(&sim);
}

#[test]
fn rig_fault_emulator_killed_mid_run() {
    let _serial = serial();
    let dir = Scratch::new("rig-killed");
    let model = model(&dir);
    // the emulator dies 8 s after it starts: after track's start-up (loading the model,
    // refining its gains on both fits, a few seconds on a loaded machine) and before the
    // 10 s run ends
    let sim = RigSim::start(&dir, "60", &["--die-after", "8"]);
    let run = dir.join("run");
    let out = track(&model, &sim.plant(), &run, "10");
    let line = assert_error_names(&out, &["valve box", "natnet"]);
    eprintln!("emulator killed: {line}");
    let (rows, _) = assert_log_intact(&run);
    assert!((50..500).contains(&rows), "{rows} rows before the fault");
    assert_setpoints_sane(&sim);
}

#[test]
fn bad_rig_files_and_flags_are_one_line_errors() {
    let _serial = serial();
    let dir = Scratch::new("rig-bad");
    let data = dir.join("x.csv");
    let collect = |plant: &str| {
        common::run([
            "collect",
            "--plant",
            plant,
            "--seconds",
            "1",
            "--hold",
            "1",
            "--out",
            path(&data),
            "--quiet",
        ])
    };
    let out = collect("rig:");
    common::assert_one_error_line(&String::from_utf8_lossy(&out.stderr), &["rig file"]);
    let missing = dir.join("nope.toml");
    let out = collect(&format!("rig:{}", missing.display()));
    common::assert_one_error_line(
        &String::from_utf8_lossy(&out.stderr),
        &["cannot read the rig file"],
    );
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "[natnet]\nserver = \"127.0.0.1\"\nbase_markers = [\"1:1\", \"1:2\", \"1:3\"]\n\
         tip_markers = [\"2:1\", \"2:2\"]\n[valvebox]\naddress = \"127.0.0.1:5005\"\n\
         [limits]\np_max = 120\n",
    )
    .unwrap();
    let out = collect(&format!("rig:{}", bad.display()));
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let line = common::assert_one_error_line(&stderr, &[]);
    assert!(
        line.ends_with("bad.toml: natnet.tip_markers: expected 3 ids, got 2"),
        "{line}"
    );
    assert!(
        !data.exists(),
        "a plant that failed to start leaves no file"
    );
    let out = common::run(["rig-sim", "--mocap-reorder", "2"]);
    common::assert_one_error_line(&String::from_utf8_lossy(&out.stderr), &["--mocap-reorder"]);
}
