//! Every way out of a run vents the plant and says why (docs/supervisor.md, "Every way out
//! of a run"): SIGINT, SIGTERM, SIGHUP, a closed or full stdout, a plant error, a guard trip
//! and a panic, through `collect`, `track` and `serve` on the recording exec plant
//! (`tests/plants/recording_plant.py`, which logs every line it receives). In each case the
//! last two lines the plant received are a vent (a step of all zeros) and `stop`, the log
//! (or the dataset's sidecar) ends with the cause, and the exit is non-zero with one error
//! line.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use common::{Scratch, assert_no_panic, assert_one_error_line, output_bounded, sh_quote, softctl};
use serde_json::Value;

const RECORDING: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/plants/recording_plant.py"
);

/// The recording plant as a `--plant` value, logging to `log`.
fn plant(log: &Path) -> String {
    format!(
        "exec:python3 {} {}",
        sh_quote(RECORDING),
        sh_quote(log.to_str().unwrap())
    )
}

/// A model identified on the recording plant itself (once per test binary).
fn model() -> &'static Path {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("every_exit_vents");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("data.csv");
        let model = dir.join("model.json");
        let p = plant(&dir.join("collect.log"));
        let out = common::run([
            "collect",
            "--plant",
            &p,
            "--seconds",
            "300",
            "--out",
            data.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(out.status.success(), "{}", common::show(&out));
        let out = common::run([
            "identify",
            "--data",
            data.to_str().unwrap(),
            "--out",
            model.to_str().unwrap(),
            "--holdout",
            "0",
        ]);
        assert!(out.status.success(), "{}", common::show(&out));
        model
    })
}

/// The lines the plant received.
fn received(log: &Path) -> Vec<Value> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect()
}

/// The plant's last two lines are a vent and `stop`.
fn assert_vented_then_stopped(log: &Path) {
    let lines = received(log);
    assert!(lines.len() >= 2, "the plant received {} lines", lines.len());
    let (vent, stop) = (&lines[lines.len() - 2], &lines[lines.len() - 1]);
    assert_eq!(stop["type"], "stop", "last line {stop}");
    assert_eq!(vent["type"], "step", "second-last line {vent}");
    let p: Vec<f64> = vent["pressure_cmd_kpa"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(
        p, [0.0; 3],
        "the command before stop is not the vent: {vent}"
    );
    // and the run had commanded pressure before (the vent is news)
    assert!(
        lines.iter().any(|l| l["pressure_cmd_kpa"]
            .as_array()
            .is_some_and(|a| a.iter().any(|v| v.as_f64().unwrap_or(0.0) > 1.0))),
        "the plant never received a pressure"
    );
}

/// The last row of a run log and the header's `event` column.
fn last_event(log: &Path) -> (Vec<String>, String) {
    let text = std::fs::read_to_string(log).unwrap();
    assert!(text.ends_with('\n'), "the log ends with a partial line");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let event = header.iter().position(|c| *c == "event").unwrap();
    let last: Vec<String> = lines
        .last()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    assert_eq!(last.len(), header.len(), "{last:?}");
    let e = last[event].clone();
    (last, e)
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Waits until the plant has received `n` lines (the run is under way).
fn wait_received(log: &Path, n: usize, child: &mut Child) {
    let end = Instant::now() + Duration::from_secs(60);
    while received_count(log) < n {
        assert!(
            child.try_wait().unwrap().is_none(),
            "softctl ended before the plant received {n} lines"
        );
        assert!(
            Instant::now() < end,
            "the plant received fewer than {n} lines in 60 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn received_count(log: &Path) -> usize {
    std::fs::read_to_string(log).map_or(0, |t| t.lines().count())
}

fn kill(child: &Child, signal: &str) {
    let ok = Command::new("kill")
        .args(["-s", signal, &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill -s {signal} failed");
}

/// What `signal` is logged as.
fn code(signal: &str) -> &'static str {
    match signal {
        "INT" => "interrupted",
        "TERM" => "terminated",
        _ => "hangup",
    }
}

fn track_args<'a>(run: &'a Path, p: &'a str) -> Vec<String> {
    [
        "track",
        "--model",
        model().to_str().unwrap(),
        "--plant",
        p,
        "--trajectory",
        "circle",
        "--out",
        run.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

#[test]
fn a_signal_during_track_vents_and_ends_the_log_with_its_name() {
    for signal in ["INT", "TERM", "HUP"] {
        let dir = Scratch::new(&format!("exit-track-{signal}"));
        let log = dir.join("received.log");
        let run = dir.join("run");
        let p = plant(&log);
        let mut child = common::softctl_with_default_signals(track_args(&run, &p))
            .env("SOFTCTL_TEST_SLOW", "1")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_received(&log, 60, &mut child);
        kill(&child, signal);
        let o = output_bounded(child, Duration::from_secs(20));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_no_panic("", &err);
        assert_eq!(
            o.status.code(),
            Some(1),
            "SIG{signal}: {}",
            common::show(&o)
        );
        assert_one_error_line(&err, &[&format!("SIG{signal}"), "vented", "log.csv"]);
        let (last, event) = last_event(&run.join("log.csv"));
        assert_eq!(event, format!("trip:{}", code(signal)), "{last:?}");
        assert_eq!(&last[13..16], &["0.000", "0.000", "0.000"], "{last:?}");
        let s = summary(&run);
        assert_eq!(s["trip"]["code"], code(signal), "{s}");
        assert_eq!(s["complete"], false, "{s}");
        assert_vented_then_stopped(&log);
    }
}

#[test]
fn a_signal_during_collect_vents_and_the_sidecar_says_which() {
    for signal in ["INT", "TERM", "HUP"] {
        let dir = Scratch::new(&format!("exit-collect-{signal}"));
        let log = dir.join("received.log");
        let out = dir.join("data.csv");
        let mut child = common::softctl_with_default_signals([
            "collect",
            "--plant",
            &plant(&log),
            "--seconds",
            "120",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .env("SOFTCTL_TEST_SLOW", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
        wait_received(&log, 40, &mut child);
        kill(&child, signal);
        let o = output_bounded(child, Duration::from_secs(20));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(
            o.status.code(),
            Some(1),
            "SIG{signal}: {}",
            common::show(&o)
        );
        assert_one_error_line(&err, &[&format!("SIG{signal}"), "vented"]);
        let data = common::read_dataset(&out);
        common::assert_valid_rows(&data);
        let meta = common::read_meta(&out);
        assert_eq!(meta["complete"], false, "{meta:#}");
        assert_eq!(meta["trip"], code(signal), "{meta:#}");
        assert_eq!(meta["rows"].as_u64(), Some(data.rows.len() as u64));
        assert!(
            meta["stopped"]
                .as_str()
                .unwrap()
                .contains(&format!("SIG{signal}")),
            "{meta:#}"
        );
        assert_vented_then_stopped(&log);
    }
}

/// `softctl serve` on the recording plant, its stdout given; returns the child once the
/// plant is up and the page has started control.
fn serve(dir: &Scratch, log: &Path, stdout: Stdio) -> Child {
    common::softctl_with_default_signals([
        "serve",
        "--model",
        model().to_str().unwrap(),
        "--plant",
        &plant(log),
        "--port",
        "0",
        "--out",
        dir.join("serve-run").to_str().unwrap(),
    ])
    .stdout(stdout)
    .stderr(Stdio::piped())
    .spawn()
    .unwrap()
}

#[test]
fn a_signal_during_serve_vents_and_ends_the_log_with_its_name() {
    for signal in ["INT", "TERM", "HUP"] {
        let dir = Scratch::new(&format!("exit-serve-{signal}"));
        let log = dir.join("received.log");
        let mut child = serve(&dir, &log, Stdio::piped());
        let stdout = child.stdout.take().unwrap();
        let line = std::io::BufRead::lines(std::io::BufReader::new(stdout))
            .next()
            .unwrap()
            .unwrap();
        let addr = line
            .split("http://")
            .nth(1)
            .and_then(|s| s.split('/').next())
            .unwrap()
            .to_string();
        // start control from a page, so the vent at the end is news to the plant
        let (mut ws, _) = tungstenite::connect(format!("ws://{addr}/ws")).unwrap();
        ws.send(tungstenite::Message::Text(r#"{"type":"start"}"#.into()))
            .unwrap();
        let n = received_count(&log);
        wait_received(&log, n + 50, &mut child);
        kill(&child, signal);
        let o = output_bounded(child, Duration::from_secs(20));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(
            o.status.code(),
            Some(1),
            "SIG{signal}: {}",
            common::show(&o)
        );
        assert_one_error_line(&err, &[&format!("SIG{signal}"), "vented", "log.csv"]);
        let (last, event) = last_event(&dir.join("serve-run").join("log.csv"));
        assert_eq!(event, format!("trip:{}", code(signal)), "{last:?}");
        assert_vented_then_stopped(&log);
    }
}

#[test]
fn a_full_stdout_ends_serve_with_one_line_and_a_vent() {
    let dir = Scratch::new("exit-serve-full");
    let log = dir.join("received.log");
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let child = serve(&dir, &log, Stdio::from(full));
    let o = output_bounded(child, Duration::from_secs(30));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_no_panic("", &err);
    assert_eq!(o.status.code(), Some(1), "{}", common::show(&o));
    assert_one_error_line(&err, &["cannot write to standard output"]);
    let (_, event) = last_event(&dir.join("serve-run").join("log.csv"));
    assert_eq!(event, "trip:output_failure");
    // serve starts vented: its plant got nothing but vents, and the last before `stop`
    let lines = received(&log);
    assert_eq!(lines.last().unwrap()["type"], "stop");
    assert!(
        lines[..lines.len() - 1]
            .iter()
            .all(|l| l["pressure_cmd_kpa"] == serde_json::json!([0.0, 0.0, 0.0])),
        "{lines:?}"
    );
}

#[test]
fn a_plant_error_ends_serve_with_one_line_and_the_log_says_so() {
    let dir = Scratch::new("exit-serve-plant-error");
    let log = dir.join("received.log");
    let child = softctl([
        "serve",
        "--model",
        model().to_str().unwrap(),
        "--plant",
        &plant(&log),
        "--port",
        "0",
        "--out",
        dir.join("serve-run").to_str().unwrap(),
    ])
    .env("RECORDING_PLANT_FAULT", "bad_line@30")
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let o = output_bounded(child, Duration::from_secs(30));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_no_panic("", &err);
    assert_eq!(o.status.code(), Some(1), "{}", common::show(&o));
    assert_one_error_line(&err, &["plant failed", "vent", "log.csv"]);
    let (_, event) = last_event(&dir.join("serve-run").join("log.csv"));
    assert_eq!(event, "trip:plant_failure");
    let lines = received(&log);
    assert_eq!(lines.last().unwrap()["type"], "stop");
    assert_eq!(
        lines[lines.len() - 2]["pressure_cmd_kpa"],
        serde_json::json!([0.0, 0.0, 0.0])
    );
}

/// Runs `softctl args` with its stdout a pipe nobody reads: the read end is closed before
/// the process starts, so its first write fails whatever the scheduling (closing it after
/// the spawn raced with a child that wrote its few lines into the pipe's buffer first and
/// exited 0, on a loaded machine).
fn with_closed_stdout(args: &[&str]) -> std::process::Output {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let child = softctl(args)
        .stdout(writer)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    output_bounded(child, Duration::from_secs(60))
}

#[test]
fn a_closed_stdout_is_one_error_line_not_a_panic() {
    let m = model().to_str().unwrap();
    for args in [
        vec!["inspect", "--model", m],
        vec!["inspect", "--model", m, "--json"],
        vec!["stability", "--model", m],
        vec!["stability", "--model", m, "--screen", "3"],
    ] {
        let o = with_closed_stdout(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_no_panic("", &err);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", common::show(&o));
        assert_one_error_line(&err, &["cannot write to standard output"]);
    }
    // a run whose summary cannot be printed: the plant was vented and stopped all the same
    let dir = Scratch::new("exit-track-closed-stdout");
    let log = dir.join("received.log");
    let run = dir.join("run");
    let p = plant(&log);
    let mut args = track_args(&run, &p);
    args.extend(["--duration", "12", "--json"].map(String::from));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = with_closed_stdout(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{}", common::show(&o));
    assert_one_error_line(&err, &["cannot write to standard output"]);
    assert_vented_then_stopped(&log);
}

/// `track` on the recording plant with `RECORDING_PLANT_FAULT=fault`.
fn track_with_fault(
    name: &str,
    fault: &str,
    env: &[(&str, &str)],
) -> (Scratch, std::process::Output) {
    let dir = Scratch::new(name);
    let log = dir.join("received.log");
    let run = dir.join("run");
    let p = plant(&log);
    let mut cmd = softctl(track_args(&run, &p));
    cmd.env("RECORDING_PLANT_FAULT", fault)
        .args(["--step-timeout", "0.5"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let o = output_bounded(cmd.spawn().unwrap(), Duration::from_secs(60));
    (dir, o)
}

#[test]
fn a_plant_error_vents_and_ends_the_log_with_trip_plant_failure() {
    for fault in ["bad_line@200", "silent@200"] {
        let (dir, o) = track_with_fault("exit-plant-error", fault, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_no_panic("", &err);
        assert_eq!(o.status.code(), Some(1), "{fault}: {}", common::show(&o));
        assert_one_error_line(&err, &["plant failed", "vent", "log.csv"]);
        let run = dir.join("run");
        let (last, event) = last_event(&run.join("log.csv"));
        assert_eq!(event, "trip:plant_failure", "{last:?}");
        let s = summary(&run);
        assert_eq!(s["trip"]["code"], "plant_failure", "{s}");
        assert_eq!(s["complete"], false, "{s}");
        assert_vented_then_stopped(&dir.join("received.log"));
    }
    // and collect: the sidecar names it
    let dir = Scratch::new("exit-collect-plant-error");
    let log = dir.join("received.log");
    let out = dir.join("data.csv");
    let o = softctl([
        "collect",
        "--plant",
        &plant(&log),
        "--seconds",
        "60",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("RECORDING_PLANT_FAULT", "bad_line@200")
    .output()
    .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", common::show(&o));
    let meta = common::read_meta(&out);
    assert_eq!(meta["complete"], false, "{meta:#}");
    assert_eq!(meta["trip"], "plant_failure", "{meta:#}");
    assert_eq!(meta["rows"], 200, "{meta:#}");
    assert_vented_then_stopped(&log);
}

#[test]
fn a_guard_trip_vents_and_ends_the_log_with_its_reason() {
    // lost markers, and a bridge that sends a finite but absurd tip (10^7 mm): both are
    // dropouts for the supervisor, which vents after 1 s of them
    for fault in ["null_tip@200", "absurd_tip@200"] {
        let (dir, o) = track_with_fault("exit-guard", fault, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{fault}: {}", common::show(&o));
        assert_one_error_line(&err, &["safety trip", "dropout"]);
        let run = dir.join("run");
        let (last, event) = last_event(&run.join("log.csv"));
        assert_eq!(event, "trip:dropout", "{fault}: {last:?}");
        assert_eq!(summary(&run)["trip"]["code"], "dropout");
        // the absurd tip never reached the log as a measurement
        let text = std::fs::read_to_string(run.join("log.csv")).unwrap();
        assert!(
            !text.contains("10000000"),
            "{fault}: an absurd tip was logged"
        );
        assert_vented_then_stopped(&dir.join("received.log"));
    }
}

#[test]
fn a_panic_in_a_run_vents_and_ends_the_log_with_trip_panic() {
    let (dir, o) = track_with_fault(
        "exit-panic",
        "",
        &[("SOFTCTL_TEST_PANIC_AFTER_ROWS", "200")],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(0), "{}", common::show(&o));
    let last_line = err.lines().last().unwrap_or_default();
    assert!(
        last_line.starts_with("softctl: error:") && last_line.contains("a panic"),
        "{err}"
    );
    let run = dir.join("run");
    let (last, event) = last_event(&run.join("log.csv"));
    assert_eq!(event, "trip:panic", "{last:?}");
    assert_eq!(summary(&run)["trip"]["code"], "panic");
    assert_vented_then_stopped(&dir.join("received.log"));
}

#[test]
fn a_signal_ignored_at_start_stays_ignored() {
    // as under `nohup`: SIGHUP ignored when softctl starts; a SIGHUP then changes nothing,
    // and a SIGTERM still stops the run cleanly
    let dir = Scratch::new("exit-nohup");
    let log = dir.join("received.log");
    let out = dir.join("data.csv");
    let mut child = Command::new("python3")
        .args([
            "-c",
            "import os, signal, sys\n\
             signal.signal(signal.SIGHUP, signal.SIG_IGN)\n\
             signal.signal(signal.SIGTERM, signal.SIG_DFL)\n\
             os.execv(sys.argv[1], sys.argv[1:])",
            common::bin(),
            "collect",
            "--plant",
            &plant(&log),
            "--seconds",
            "120",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .env("SOFTCTL_TEST_SLOW", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_received(&log, 30, &mut child);
    kill(&child, "HUP");
    let n = received_count(&log);
    wait_received(&log, n + 30, &mut child);
    kill(&child, "TERM");
    let o = output_bounded(child, Duration::from_secs(20));
    assert_eq!(o.status.code(), Some(1), "{}", common::show(&o));
    let meta = common::read_meta(&out);
    assert_eq!(meta["trip"], "terminated", "{meta:#}");
    assert_vented_then_stopped(&log);
}
