//! `ExecPlant` against small `sh -c` plants, good and deliberately broken. Every test
//! configures short timeouts, so none can hang.

#![allow(
    clippy::float_cmp,
    reason = "the plants echo exact values; they must come back bit for bit"
)]

use std::time::{Duration, Instant};

use softctl_core::{Plant, PlantError, PressureCommand};
use softctl_hw::{ExecConfig, ExecPlant};

const HELLO: &str = r#"{"type":"hello","dt":0.02,"p_max_kpa":241.0,"channels":3,"t":0.0,"tip_mm":[0.0,0.0,150.0],"pressure_kpa":[0.0,0.0,0.0]}"#;

/// A well-behaved plant in plain sh: echoes the commanded pressures, t = k·0.02 exactly,
/// no tip every 10th sample, exits on stop. `HELLO` is replaced by the hello line.
const GOOD: &str = r#"
printf '%s\n' 'HELLO'
i=0
while read -r line; do
  case "$line" in *'"stop"'*) exit 0;; esac
  i=$((i+1))
  p=${line#*\[}; p=${p%%\]*}
  tip='[0.0,0.0,150.0]'; [ $((i % 10)) -eq 0 ] && tip=null
  printf '{"type":"measurement","t":%d.%02d,"tip_mm":%s,"pressure_kpa":[%s]}\n' $((i*2/100)) $((i*2%100)) "$tip" "$p"
done
"#;

fn config() -> ExecConfig {
    ExecConfig {
        hello_timeout: Duration::from_secs(5),
        step_timeout: Duration::from_secs(2),
        stop_timeout: Duration::from_millis(500),
        ..ExecConfig::default()
    }
}

fn quick() -> ExecConfig {
    ExecConfig {
        hello_timeout: Duration::from_millis(300),
        step_timeout: Duration::from_millis(300),
        stop_timeout: Duration::from_millis(200),
        ..ExecConfig::default()
    }
}

fn good(hello: &str) -> String {
    GOOD.replace("HELLO", hello)
}

/// A plant that sends `hello`, then answers the first step with `answer`, then waits for
/// the end of its input.
fn answers(hello: &str, answer: &str) -> String {
    format!("printf '%s\\n' '{hello}'; read -r line; printf '%s\\n' '{answer}'; cat >/dev/null")
}

fn spawn_err(command: &str, config: ExecConfig) -> String {
    let e = ExecPlant::spawn(command, config).unwrap_err();
    e.to_string()
}

fn cmd(p: [f64; 3]) -> PressureCommand {
    PressureCommand::checked(p, 241.0).unwrap()
}

/// The error of the first step.
fn first_step_err(command: &str, config: ExecConfig) -> PlantError {
    let mut plant = ExecPlant::spawn(command, config).unwrap();
    plant.step(cmd([10.0, 20.0, 30.0])).unwrap_err()
}

fn assert_contains(text: &str, parts: &[&str]) {
    for part in parts {
        assert!(text.contains(part), "expected {part:?} in: {text}");
    }
}

#[test]
fn good_plant_runs_100_steps() {
    let command = good(HELLO);
    let mut plant = ExecPlant::spawn(&command, config()).unwrap();
    assert_eq!(plant.info().description, format!("exec: {command}"));
    assert!((plant.dt() - 0.02).abs() < 1e-12);
    assert!((plant.p_max() - 241.0).abs() < 1e-12);
    assert_eq!(plant.info().initial.tip.map(|p| p.z), Some(150.0));
    for k in 1..=100 {
        let p = [k as f64, 2.5 * k as f64 % 241.0, 241.0 - k as f64];
        let m = plant.step(cmd(p)).unwrap();
        assert!(
            (m.t - 0.02 * k as f64).abs() < 1e-9,
            "step {k}: t = {}",
            m.t
        );
        assert_eq!(m.tip.is_none(), k % 10 == 0, "step {k}");
        assert_eq!([m.pressure[0], m.pressure[1], m.pressure[2]], p, "step {k}");
    }
    assert_eq!(plant.steps(), 100);
    plant.stop().unwrap();
    plant.stop().unwrap(); // twice is fine
    let e = plant.step(cmd([0.0; 3])).unwrap_err();
    assert!(matches!(e, PlantError::Disconnected { .. }), "{e}");
    assert_contains(&e.to_string(), &["stopped"]);
}

#[test]
fn blank_lines_are_skipped_but_counted() {
    let mut plant =
        ExecPlant::spawn(&format!("echo; echo '   '; {}", good(HELLO)), config()).unwrap();
    assert!(plant.step(cmd([1.0, 2.0, 3.0])).is_ok());
    let bad = format!("echo; {}", answers(HELLO, "oops"));
    let e = first_step_err(&bad, config()).to_string();
    assert_contains(
        &e,
        &[
            "plant output line 3 (answer to step 1): not JSON",
            "the line was: oops",
        ],
    );
}

#[test]
fn python_example_of_the_docs_works() {
    if std::process::Command::new("python3")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("python3 not available; skipped");
        return;
    }
    let doc = include_str!("../../../docs/protocol.md");
    let start = doc
        .find("```python\n")
        .expect("docs/protocol.md has a python example")
        + 10;
    let script = &doc[start..start + doc[start..].find("```").unwrap()];
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("softctl_hw_doc_plant.py");
    std::fs::write(&path, script).unwrap();
    let mut plant = ExecPlant::spawn(&format!("python3 '{}'", path.display()), config()).unwrap();
    assert_eq!(plant.hello().name.as_deref(), Some("toy"));
    let mut z = 150.0;
    for _ in 0..100 {
        let m = plant.step(cmd([120.0, 120.0, 120.0])).unwrap();
        let tip = m.tip.unwrap();
        assert!(tip.z > z - 1e-12);
        z = tip.z;
    }
    assert!((z - 174.0).abs() < 0.1, "z = {z}");
    plant.stop().unwrap();
}

#[test]
fn garbage_instead_of_hello() {
    let e = spawn_err("echo 'Starting rig v2...'; cat >/dev/null", config());
    assert_contains(
        &e,
        &[
            "plant output line 1 (hello): not JSON",
            "column 1",
            "the line was: Starting rig v2...",
        ],
    );
}

#[test]
fn hello_with_a_wrong_field_name() {
    let hello = HELLO.replace("tip_mm", "tip");
    let e = spawn_err(&answers(&hello, ""), config());
    assert_contains(
        &e,
        &[
            "plant output line 1 (hello): unknown field `tip`",
            "`tip_mm`",
            r#""tip":[0.0,0.0,150.0]"#,
        ],
    );
    let hello = HELLO.replace(r#""tip_mm":[0.0,0.0,150.0],"#, "");
    let e = spawn_err(&answers(&hello, ""), config());
    assert_contains(&e, &["line 1 (hello): missing field `tip_mm` in the hello"]);
}

#[test]
fn hello_with_wrong_channels_dt_or_p_max() {
    let e = spawn_err(
        &answers(&HELLO.replace(r#""channels":3"#, r#""channels":4"#), ""),
        config(),
    );
    assert_contains(
        &e,
        &["line 1 (hello): `pressure_kpa` has 3 entries, but the plant has 4 channels"],
    );
    let e = spawn_err(
        &answers(&HELLO.replace(r#""channels":3"#, r#""channels":12"#), ""),
        config(),
    );
    assert_contains(&e, &["line 1 (hello): `channels` is 12, expected 1 to 8"]);
    let e = spawn_err(
        &answers(&HELLO.replace(r#""dt":0.02"#, r#""dt":-0.02"#), ""),
        config(),
    );
    assert_contains(&e, &["`dt` is -0.02, must be positive"]);
    let e = spawn_err(&answers(&HELLO.replace("241.0", "0"), ""), config());
    assert_contains(&e, &["`p_max_kpa` is 0, must be positive"]);
    let fast = HELLO.replace(r#""dt":0.02"#, r#""dt":0.01"#);
    let e = spawn_err(&answers(&fast, ""), config());
    assert_contains(
        &e,
        &["`dt` is 0.01 s, but the controller runs at dt = 0.02 s"],
    );
    // Unless the configuration accepts any dt.
    let any = ExecConfig {
        expected_dt: None,
        ..config()
    };
    let plant = ExecPlant::spawn(&good(&fast), any).unwrap();
    assert!((plant.dt() - 0.01).abs() < 1e-15);
}

#[test]
fn a_measurement_instead_of_hello() {
    let m = r#"{"type":"measurement","t":0.0,"tip_mm":null,"pressure_kpa":[0,0,0]}"#;
    let e = spawn_err(&answers(m, ""), config());
    assert_contains(
        &e,
        &["unexpected message type `measurement`, expected `hello`"],
    );
}

#[test]
fn measurement_with_nan() {
    let bad = r#"{"type":"measurement","t":0.02,"tip_mm":[NaN,0,0],"pressure_kpa":[0,0,0]}"#;
    let e = first_step_err(&answers(HELLO, bad), config());
    assert!(matches!(e, PlantError::Protocol(_)), "{e:?}");
    // the protocol's own error is the source, not text
    let source = std::error::Error::source(&e).expect("a source");
    assert!(
        source
            .downcast_ref::<softctl_hw::protocol::ProtocolError>()
            .is_some(),
        "{source:?}"
    );
    assert_contains(
        &e.to_string(),
        &[
            "plant output line 2 (answer to step 1): not JSON",
            "[NaN,0,0]",
        ],
    );
}

#[test]
fn measurement_with_a_wrong_array_length() {
    let bad = r#"{"type":"measurement","t":0.02,"tip_mm":null,"pressure_kpa":[0,0]}"#;
    let e = first_step_err(&answers(HELLO, bad), config()).to_string();
    assert_contains(
        &e,
        &[
            "line 2 (answer to step 1): `pressure_kpa` has 2 entries, but the plant has 3 channels",
            bad,
        ],
    );
}

#[test]
fn measurement_with_missing_or_wrong_fields() {
    let bad = r#"{"type":"measurement","t":0.02,"pressure_kpa":[0,0,0]}"#;
    let e = first_step_err(&answers(HELLO, bad), config()).to_string();
    assert_contains(
        &e,
        &["line 2 (answer to step 1): missing field `tip_mm` in the measurement"],
    );
    let bad = r#"{"type":"measurement","t":"soon","tip_mm":null,"pressure_kpa":[0,0,0]}"#;
    let e = first_step_err(&answers(HELLO, bad), config()).to_string();
    assert_contains(
        &e,
        &["invalid type: string \"soon\", expected f64 in the measurement"],
    );
    let e = first_step_err(&answers(HELLO, HELLO), config()).to_string();
    assert_contains(
        &e,
        &["line 2 (answer to step 1): unexpected message type `hello`, expected `measurement`"],
    );
    let e = first_step_err(&answers(HELLO, r#"{"type":"reading"}"#), config()).to_string();
    assert_contains(&e, &["unknown message type `reading`"]);
}

#[test]
fn measurement_time_must_advance_by_dt() {
    let at = |t: &str| {
        format!(r#"{{"type":"measurement","t":{t},"tip_mm":null,"pressure_kpa":[0,0,0]}}"#)
    };
    let e = first_step_err(&answers(HELLO, &at("0.1")), config()).to_string();
    assert_contains(
        &e,
        &["`t` = 0.1 s, expected previous t + dt = 0.02 s (within dt/2 = 0.01 s)"],
    );
    let e = first_step_err(&answers(HELLO, &at("0.0")), config()).to_string();
    assert_contains(&e, &["`t` = 0 s is not after the previous t = 0 s"]);
    // Jitter within dt/2 is fine.
    let mut plant = ExecPlant::spawn(&answers(HELLO, &at("0.027")), config()).unwrap();
    assert!((plant.step(cmd([0.0; 3])).unwrap().t - 0.027).abs() < 1e-12);
}

#[test]
fn non_utf8_output() {
    let e = first_step_err(
        &format!("printf '%s\\n' '{HELLO}'; read -r l; printf '\\377\\n'; cat >/dev/null"),
        config(),
    );
    assert_contains(&e.to_string(), &["plant output line 2: not valid UTF-8"]);
}

#[test]
fn plant_that_exits_after_the_hello() {
    let script =
        format!("printf '%s\\n' '{HELLO}'; echo 'Traceback: valve driver not found' >&2; exit 1");
    let mut plant = ExecPlant::spawn(&script, config()).unwrap();
    let e = plant.step(cmd([1.0, 2.0, 3.0])).unwrap_err();
    assert!(matches!(e, PlantError::Disconnected { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "plant exited with status 1 before answering step 1; its stderr ended with: Traceback: valve driver not found"
    );
    // The session is over; later steps say so at once, and stop has nothing to add.
    let again = plant.step(cmd([0.0; 3])).unwrap_err().to_string();
    assert_contains(
        &again,
        &["unusable after an earlier error: plant exited with status 1"],
    );
    plant.stop().unwrap();
}

#[test]
fn plant_that_dies_later_names_the_step() {
    // Answers two steps, then exits while step 3 is pending.
    let script = format!(
        "{}\necho 'segmentation fault (pretend)' >&2; exit 139",
        good(HELLO).replace(
            "while read -r line; do",
            "while [ $i -lt 2 ] && read -r line; do"
        )
    );
    let mut plant = ExecPlant::spawn(&script, config()).unwrap();
    plant.step(cmd([0.0; 3])).unwrap();
    plant.step(cmd([0.0; 3])).unwrap();
    let e = plant.step(cmd([0.0; 3])).unwrap_err().to_string();
    assert_eq!(
        e,
        "plant exited with status 139 before answering step 3; its stderr ended with: segmentation fault (pretend)"
    );
}

#[test]
fn command_not_found() {
    let e = spawn_err("definitely-not-a-plant-xyz --fast", config());
    assert_contains(
        &e,
        &[
            "plant exited with status 127 before sending its hello",
            "definitely-not-a-plant-xyz",
            "not found",
        ],
    );
}

#[test]
fn stderr_tail_keeps_the_last_20_lines() {
    let script = "i=1; while [ $i -le 50 ]; do echo \"e$i\" >&2; i=$((i+1)); done; exit 2";
    let e = spawn_err(script, config());
    assert_contains(
        &e,
        &[
            "status 2 before sending its hello; its stderr ended with: e31 | e32 |",
            "e49 | e50",
        ],
    );
    assert!(!e.contains("e30"), "{e}");
}

#[test]
fn plant_that_hangs_times_out() {
    let script = format!(
        "printf '%s\\n' '{HELLO}'; read -r line; echo 'waiting for the valve box' >&2; sleep 30"
    );
    let started = Instant::now();
    let mut plant = ExecPlant::spawn(&script, quick()).unwrap();
    let pgid = plant.id();
    let e = plant.step(cmd([1.0, 1.0, 1.0])).unwrap_err();
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "{:?}",
        started.elapsed()
    );
    assert!(matches!(e, PlantError::Timeout { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        "plant did not answer within 0.3 s (waiting for the answer to step 1; its stderr ended with: waiting for the valve box)"
    );
    let again = plant.step(cmd([0.0; 3])).unwrap_err().to_string();
    assert_contains(
        &again,
        &["unusable after an earlier error: plant did not answer"],
    );
    drop(plant); // stop, 0.2 s grace, then kill the process group (sh and its sleep)
    assert!(
        started.elapsed() < Duration::from_secs(3),
        "{:?}",
        started.elapsed()
    );
    assert_group_gone(pgid);
}

#[test]
fn plant_that_never_says_hello_times_out() {
    let started = Instant::now();
    let e = spawn_err("sleep 30", quick());
    assert_eq!(
        e,
        "plant did not answer within 0.3 s (waiting for its hello)"
    );
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "{:?}",
        started.elapsed()
    );
}

#[test]
fn commands_above_the_plants_limit_are_refused_before_sending() {
    let mut plant = ExecPlant::spawn(&good(&HELLO.replace("241.0", "100.0")), config()).unwrap();
    assert!((plant.p_max() - 100.0).abs() < 1e-12);
    let e = plant.step(cmd([50.0, 150.0, 0.0])).unwrap_err();
    assert!(
        matches!(e, PlantError::CommandOutOfRange { channel: 2, .. }),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        "pressure command for chamber 2 is 150 kPa, outside [0, 100]"
    );
    // Nothing was sent: the next step is the plant's first.
    let m = plant.step(cmd([50.0, 100.0, 0.0])).unwrap();
    assert!((m.t - 0.02).abs() < 1e-12);
    assert_eq!(plant.steps(), 1);
}

#[test]
fn the_plants_p_max_is_clamped_to_241() {
    let plant = ExecPlant::spawn(&good(&HELLO.replace("241.0", "500.0")), config()).unwrap();
    assert!((plant.p_max() - 241.0).abs() < 1e-12);
    assert!((plant.hello().p_max_kpa - 500.0).abs() < 1e-12);
}

#[test]
fn stop_kills_a_plant_that_does_not_exit() {
    let started = Instant::now();
    let mut plant =
        ExecPlant::spawn(&format!("printf '%s\\n' '{HELLO}'; sleep 30"), quick()).unwrap();
    let pgid = plant.id();
    let e = plant.stop().unwrap_err().to_string();
    assert_eq!(
        e,
        "plant did not answer within 0.2 s (waiting for the plant to exit after stop; it was killed)"
    );
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "{:?}",
        started.elapsed()
    );
    plant.stop().unwrap();
    assert_group_gone(pgid);
}

#[test]
fn stop_reports_a_failing_exit_status() {
    let script =
        format!("printf '%s\\n' '{HELLO}'; cat >/dev/null; echo 'valves not vented' >&2; exit 3");
    let mut plant = ExecPlant::spawn(&script, config()).unwrap();
    let e = plant.stop().unwrap_err().to_string();
    assert_eq!(
        e,
        "plant exited with status 3 after stop; its stderr ended with: valves not vented"
    );
}

/// No live (non-zombie) process is left in process group `pgid`.
fn assert_group_gone(pgid: u32) {
    #[cfg(target_os = "linux")]
    {
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            let alive = live_members(pgid);
            if alive.is_empty() {
                return;
            }
            assert!(
                Instant::now() < deadline,
                "processes {alive:?} still in group {pgid}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = pgid;
}

#[cfg(target_os = "linux")]
fn live_members(pgid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        // pid (comm) state ppid pgrp ...
        let Some(rest) = stat.rfind(')').map(|i| &stat[i + 1..]) else {
            continue;
        };
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if fields.len() > 2 && fields[2] == pgid.to_string() && fields[0] != "Z" && fields[0] != "X"
        {
            out.push(pid);
        }
    }
    out
}

#[test]
fn overlong_line_is_refused() {
    let script = "head -c 1100000 /dev/zero | tr '\\0' a; echo; cat >/dev/null";
    let e = spawn_err(script, config());
    assert_contains(
        &e,
        &[
            "plant output line 1: line longer than 1048576 bytes",
            "the line was: aaaa",
        ],
    );
    assert!(
        e.len() < 400,
        "the error quotes a short excerpt: {} bytes",
        e.len()
    );
}

#[test]
fn exec_plant_can_move_to_another_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<ExecPlant>();
}

// ------------------------------------------------ the vent after an error reaches the plant

/// A Python plant that appends every line it receives to the file `argv[1]`. Step 3 is
/// answered late (`argv[2] == "hang"`: 0.6 s, past the 0.3 s step timeout) or with a bad
/// line (`"bad"`); every other step is answered at once. It keeps reading until `stop` or
/// end of input, so whatever softctl writes after the error is recorded.
const RECORDER: &str = r#"
import json, sys, time
log = open(sys.argv[1], "w")
mode = sys.argv[2]
def send(msg):
    print(json.dumps(msg), flush=True)
send({"type": "hello", "dt": 0.02, "p_max_kpa": 241.0, "channels": 3, "t": 0.0,
      "tip_mm": [0.0, 0.0, 150.0], "pressure_kpa": [0.0, 0.0, 0.0]})
t, k = 0.0, 0
for line in sys.stdin:
    log.write(line)
    log.flush()
    msg = json.loads(line)
    if msg["type"] == "stop":
        break
    k += 1
    if k == 3 and mode == "hang":
        time.sleep(0.6)
    if k == 3 and mode == "bad":
        print("valve 2 says hello", flush=True)
        continue
    t += 0.02
    send({"type": "measurement", "t": round(t, 6), "tip_mm": [0.0, 0.0, 150.0],
          "pressure_kpa": msg["pressure_cmd_kpa"]})
"#;

fn python3() -> bool {
    let ok = std::process::Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!("python3 not available; skipped");
    }
    ok
}

/// Runs the recording plant in `mode` behind the supervisor: two steps at 100 kPa, a third
/// that fails, then what the supervisor does on an error (one vent) and `stop`. Returns the
/// lines the plant received and the error of step 3.
fn record_after_error(mode: &str) -> (Vec<String>, PlantError) {
    use softctl_core::runtime::supervisor::{Supervised, SupervisorConfig};
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
    let script = dir.join("softctl_hw_recording_plant.py");
    std::fs::write(&script, RECORDER).unwrap();
    let log = dir.join(format!("softctl_hw_recording_plant_{mode}.log"));
    let _ = std::fs::remove_file(&log);
    let config = ExecConfig {
        step_timeout: Duration::from_millis(300),
        // the hanging plant wakes after 0.6 s and must still read the vent and the stop
        stop_timeout: Duration::from_secs(3),
        ..config()
    };
    let command = format!(
        "exec python3 '{}' '{}' {mode}",
        script.display(),
        log.display()
    );
    let plant = ExecPlant::spawn(&command, config).unwrap();
    let mut plant = Supervised::new(plant, SupervisorConfig::default()).unwrap();
    plant.step(cmd([100.0; 3])).unwrap();
    plant.step(cmd([100.0; 3])).unwrap();
    let started = Instant::now();
    let e = plant.step(cmd([100.0, 120.0, 140.0])).unwrap_err();
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "the failing step (and its vent) took {:?}",
        started.elapsed()
    );
    let _ = plant.stop();
    let text = std::fs::read_to_string(&log).unwrap();
    (text.lines().map(str::to_owned).collect(), e)
}

fn assert_vented_then_stopped(lines: &[String]) {
    let steps: Vec<&String> = lines.iter().filter(|l| l.contains("\"step\"")).collect();
    assert!(steps.len() >= 4, "{lines:#?}");
    let last_step: serde_json::Value = serde_json::from_str(steps.last().unwrap()).unwrap();
    assert_eq!(
        last_step["pressure_cmd_kpa"],
        serde_json::json!([0.0, 0.0, 0.0]),
        "the last step the plant received is not a vent: {lines:#?}"
    );
    assert_eq!(
        lines.last().map(String::as_str),
        Some(r#"{"type":"stop"}"#),
        "{lines:#?}"
    );
}

#[test]
fn a_plant_that_timed_out_still_receives_the_vent_then_stop() {
    if !python3() {
        return;
    }
    let (lines, e) = record_after_error("hang");
    assert!(matches!(e, PlantError::Timeout { .. }), "{e:?}");
    assert_vented_then_stopped(&lines);
}

#[test]
fn a_plant_that_sent_a_bad_line_still_receives_the_vent_then_stop() {
    if !python3() {
        return;
    }
    let (lines, e) = record_after_error("bad");
    assert!(matches!(e, PlantError::Protocol(_)), "{e:?}");
    assert_contains(
        &e.to_string(),
        &["plant output line 4 (answer to step 3): not JSON"],
    );
    assert_vented_then_stopped(&lines);
}

#[test]
fn after_an_error_only_a_vent_is_written() {
    if !python3() {
        return;
    }
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
    let script = dir.join("softctl_hw_recording_plant_only_vent.py");
    std::fs::write(&script, RECORDER).unwrap();
    let log = dir.join("softctl_hw_recording_plant_only_vent.log");
    let command = format!(
        "exec python3 '{}' '{}' bad",
        script.display(),
        log.display()
    );
    let mut plant = ExecPlant::spawn(&command, config()).unwrap();
    plant.step(cmd([10.0; 3])).unwrap();
    plant.step(cmd([10.0; 3])).unwrap();
    plant.step(cmd([10.0; 3])).unwrap_err();
    // a command that is not a vent is refused and never written
    let e = plant.step(cmd([50.0, 60.0, 70.0])).unwrap_err().to_string();
    assert_contains(
        &e,
        &["unusable after an earlier error: plant output line 4"],
    );
    let e = plant
        .step(PressureCommand::zero(
            softctl_core::chambers::Channels::THREE,
        ))
        .unwrap_err()
        .to_string();
    assert_contains(&e, &["unusable after an earlier error", "vent"]);
    plant.stop().unwrap();
    let lines: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect();
    assert!(!lines.iter().any(|l| l.contains("50")), "{lines:#?}");
    assert_vented_then_stopped(&lines);
    assert_eq!(lines.len(), 5, "three steps, one vent, stop: {lines:#?}");
}

// ------------------------------------------------------------ a flood on stderr is bounded

#[test]
fn fifty_megabytes_of_stderr_without_a_newline_keep_a_one_line_tail() {
    if !python3() {
        return;
    }
    let script = format!(
        "printf '%s\\n' '{HELLO}'; exec python3 -c 'import sys; sys.stderr.write(\"x\" * 50_000_000 + \" valve driver: out of memory\"); sys.exit(4)'"
    );
    let mut plant = ExecPlant::spawn(&script, config()).unwrap();
    let started = Instant::now();
    let e = plant.step(cmd([1.0; 3])).unwrap_err().to_string();
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "{:?}",
        started.elapsed()
    );
    assert_contains(
        &e,
        &[
            "plant exited with status 4 before answering step 1; its stderr ended with: …xxx",
            "xxx valve driver: out of memory",
        ],
    );
    assert!(!e.contains('\n'), "one line: {e}");
    assert!(e.len() < 1000, "{} bytes", e.len());
}
