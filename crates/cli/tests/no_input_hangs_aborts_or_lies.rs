//! No input hangs, aborts or lies (docs/supervisor.md, "Bounded inputs"): sizes and
//! durations beyond their bound are refused with the bound in the message, quickly, before
//! the plant is opened (the recording plant would log anything it received) or anything
//! is allocated for them; a result from nothing is an error, not a zero.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use common::{Scratch, assert_no_panic, assert_one_error_line, sh_quote};

const RECORDING: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/plants/recording_plant.py"
);

fn plant(log: &Path) -> String {
    format!(
        "exec:python3 {} {}",
        sh_quote(RECORDING),
        sh_quote(log.to_str().unwrap())
    )
}

/// A model of the simulated unit (once per test binary).
fn model() -> &'static str {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("no_input_hangs");
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            let (data, model) = (dir.join("data.csv"), dir.join("model.json"));
            let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
            let o = common::run(["collect", "--seconds", "300", "--out", d, "--quiet"]);
            assert!(o.status.success(), "{}", common::show(&o));
            let o = common::run(["identify", "--data", d, "--out", m, "--holdout", "0"]);
            assert!(o.status.success(), "{}", common::show(&o));
            model
        })
        .to_str()
        .unwrap()
}

/// Runs `softctl args` and checks it is refused within `within` with one error line
/// holding every needle; returns the output.
fn refused(args: &[&str], within: Duration, needles: &[&str]) -> Output {
    let t = Instant::now();
    let child = common::softctl(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let o = common::output_bounded(child, within + Duration::from_secs(30));
    let took = t.elapsed();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&String::from_utf8_lossy(&o.stdout), &err);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {}", common::show(&o));
    assert_one_error_line(&err, needles);
    assert!(took < within, "{args:?} took {took:?}");
    o
}

/// The recording plant never started (its log is absent or empty).
fn assert_not_started(log: &Path) {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    assert!(text.is_empty(), "the plant received:\n{text}");
}

const QUICK: Duration = Duration::from_secs(15);

#[test]
fn collect_refuses_a_record_beyond_a_day_before_the_plant_opens() {
    let dir = Scratch::new("bounded-collect");
    let log = dir.join("received.log");
    let out = dir.join("data.csv");
    refused(
        &[
            "collect",
            "--plant",
            &plant(&log),
            "--seconds",
            "1e7",
            "--out",
            out.to_str().unwrap(),
        ],
        QUICK,
        &["--seconds 10000000", "86400 s"],
    );
    assert_not_started(&log);
    assert!(!out.exists(), "a dataset was left behind");
}

#[test]
fn track_refuses_runs_beyond_six_hours_before_the_plant_opens() {
    let dir = Scratch::new("bounded-track");
    let log = dir.join("received.log");
    let p = plant(&log);
    let run = dir.join("run");
    let run = run.to_str().unwrap();
    let long = dir.join("long.csv");
    std::fs::write(&long, "t,x,y,z\n0,0,0,200\n1e9,0,0,201\n").unwrap();
    let absurd = dir.join("absurd.csv");
    std::fs::write(&absurd, "t,x,y,z\n0,0,0,200\n1e308,0,0,201\n").unwrap();
    let long = format!("path:{}", long.display());
    let absurd = format!("path:{}", absurd.display());
    let m = model();
    fn track<'a>(m: &'a str, p: &'a str, run: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
        let mut a = vec!["track", "--model", m, "--plant", p, "--out", run];
        a.extend_from_slice(extra);
        a
    }
    refused(
        &track(m, &p, run, &["--trajectory", &long]),
        QUICK,
        &["lasts 1000000000 s", "21600 s"],
    );
    refused(
        &track(m, &p, run, &["--trajectory", &absurd]),
        QUICK,
        &["1e308", "absurd"],
    );
    refused(
        &track(m, &p, run, &["--trajectory", "helix", "--speed", "1e-9"]),
        QUICK,
        &["0.000000001 mm/s", "21600 s"],
    );
    refused(
        &track(
            m,
            &p,
            run,
            &[
                "--obstacle",
                long.trim_start_matches("path:"),
                "--trajectory",
                "circle",
            ],
        ),
        QUICK,
        &["obstacle path", "21600 s"],
    );
    // a run that would end before its error is scored reports nothing, not 0 mm
    refused(
        &track(m, &p, run, &["--trajectory", "helix", "--duration", "3"]),
        QUICK,
        &["--duration 3 s", "score nothing"],
    );
    assert_not_started(&log);
}

#[test]
fn track_realtime_stops_at_its_duration() {
    let dir = Scratch::new("bounded-realtime");
    let path = dir.join("path.csv");
    std::fs::write(&path, "t,x,y,z\n0,0,0,205\n60,10,0,205\n").unwrap();
    let run = dir.join("run");
    let t = Instant::now();
    let o = common::run([
        "track",
        "--model",
        model(),
        "--trajectory",
        &format!("path:{}", path.display()),
        "--realtime",
        "--duration",
        "2",
        "--json",
        "--out",
        run.to_str().unwrap(),
    ]);
    let took = t.elapsed();
    assert!(o.status.success(), "{}", common::show(&o));
    assert!(took < Duration::from_secs(10), "a 2 s run took {took:?}");
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        (s["duration_s"].as_f64().unwrap() - 2.0).abs() < 0.03,
        "{s}"
    );
    assert_eq!(s["complete"], true, "{s}");
    let rows = std::fs::read_to_string(run.join("log.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows, 100, "2 s at 50 Hz");
    // the wall clock: 100 periods of 20 ms
    assert!(took >= Duration::from_millis(1900), "{took:?}");
}

#[test]
fn stability_validation_refuses_runs_too_long_or_too_short_to_classify() {
    let dir = Scratch::new("bounded-stability");
    let log = dir.join("received.log");
    let p = plant(&log);
    let m = model();
    let validate = |d: &'static str| {
        vec![
            "stability",
            "--model",
            m,
            "--screen",
            "3",
            "--validate",
            "--plant",
            &p,
            "--duration",
            d,
        ]
    };
    refused(&validate("1e9"), QUICK, &["1000000000 s", "21600 s"]);
    for d in ["0", "3"] {
        refused(
            &validate(d),
            QUICK,
            &["nothing would be classified", "at least"],
        );
    }
    assert_not_started(&log);
    refused(
        &["stability", "--model", m, "--screen", "1000000000"],
        QUICK,
        &["100000"],
    );
}

#[test]
fn robustness_and_reproduce_refuse_absurd_sizes_at_once() {
    refused(
        &["robustness", "--drift-hours", "1e9"],
        QUICK,
        &["--drift-hours 1000000000", "24 h"],
    );
    refused(
        &["robustness", "--units", "1000000000"],
        QUICK,
        &["--units", "1000"],
    );
    let dir = Scratch::new("bounded-reproduce");
    refused(
        &[
            "reproduce",
            "--quick",
            "--seconds",
            "1e12",
            "--quiet",
            "--out",
            dir.join("report").to_str().unwrap(),
        ],
        QUICK,
        &["86400 s"],
    );
}

#[test]
fn identify_bounds_its_folds_by_the_equilibria() {
    let dir = Scratch::new("bounded-folds");
    let data = dir.join("data.csv");
    let d = data.to_str().unwrap();
    let o = common::run(["collect", "--seconds", "150", "--out", d, "--quiet"]);
    assert!(o.status.success(), "{}", common::show(&o));
    let out = dir.join("model.json");
    let m = out.to_str().unwrap();
    refused(
        &["identify", "--data", d, "--out", m, "--folds", "1000000000"],
        QUICK,
        &["--folds", "2 to 100"],
    );
    let o = common::run([
        "identify",
        "--data",
        d,
        "--out",
        m,
        "--json",
        "--holdout",
        "0",
    ]);
    assert!(o.status.success(), "{}", common::show(&o));
    let n = serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()["n_equilibria"]
        .as_u64()
        .unwrap();
    std::fs::remove_file(&out).unwrap();
    let over = (n + 1).to_string();
    refused(
        &[
            "identify",
            "--data",
            d,
            "--out",
            m,
            "--folds",
            &over,
            "--holdout",
            "0",
        ],
        Duration::from_secs(60),
        &[&format!("--folds {over}"), &format!("{n} equilibria")],
    );
    assert!(!out.exists(), "a model was written");
    let o = common::run([
        "identify",
        "--data",
        d,
        "--out",
        m,
        "--folds",
        &n.to_string(),
        "--holdout",
        "0",
    ]);
    assert!(o.status.success(), "--folds {n}: {}", common::show(&o));
}

#[test]
fn identify_reads_the_header_first_and_bounds_the_file() {
    let dir = Scratch::new("bounded-dataset");
    // 2 GB of nothing (sparse): refused by its first line, not read
    let zeros = dir.join("zeros.csv");
    std::fs::File::create(&zeros)
        .unwrap()
        .set_len(2 << 30)
        .unwrap();
    let out = dir.join("model.json");
    let m = out.to_str().unwrap();
    refused(
        &["identify", "--data", zeros.to_str().unwrap(), "--out", m],
        Duration::from_secs(5),
        &["line 1", "not a dataset"],
    );
    // a right header, then 2 GB: refused by its size
    let big = dir.join("big.csv");
    std::fs::write(&big, format!("{}\n", common::HEADER)).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&big)
        .unwrap()
        .set_len(2 << 30)
        .unwrap();
    refused(
        &["identify", "--data", big.to_str().unwrap(), "--out", m],
        Duration::from_secs(5),
        &["2147483648 bytes", "1 GiB"],
    );
    // a wrong header is named before the size
    let wrong = dir.join("wrong.csv");
    std::fs::write(&wrong, "a,b,c\n").unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&wrong)
        .unwrap()
        .set_len(2 << 30)
        .unwrap();
    refused(
        &["identify", "--data", wrong.to_str().unwrap(), "--out", m],
        Duration::from_secs(5),
        &["line 1", "missing column"],
    );
    assert!(!out.exists());
}
