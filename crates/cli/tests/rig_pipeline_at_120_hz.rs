//! A 120 Hz rig (Motive's default frame rate, `dt = 1/120` in the rig file) end to end on
//! loopback, in real time: `softctl rig-sim --rate 120` and `softctl collect`, `identify`,
//! `track` as separate processes, as a lab would run them.
//!
//! The emulator runs on the wall clock, so the staircase is short: 60 s (60 s of wall
//! time), with 2 s holds for 30 equilibria (the default 3 s gives 20, and a d = 2 map of
//! ten coefficients then cross-validates at 41 mm instead of 18). The whole test takes
//! 95-115 s: collect 60 s, identify 10-25 s, track 20 s (a helix at 10 mm/s approaches for
//! 10.7 s, then 9.3 s are scored), and the start-ups.
//!
//! `the_same_pipeline_at_50_hz` (ignored: another 90 s) runs it at 50 Hz for comparison.

mod common;
#[path = "common/rig.rs"]
mod rig;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::Scratch;
use rig::RigSim;

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The spacings of a CSV's `t` column (the first), in periods of `dt`; every one must be a
/// whole number of periods (a rig may pass over a frame, never a part of one). Returns
/// how many are exactly one.
fn whole_periods(text: &str, dt: f64) -> (usize, usize) {
    let t: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    let mut single = 0;
    for (k, w) in t.windows(2).enumerate() {
        let n = (w[1] - w[0]) / dt;
        // the CSVs keep t to 1 µs
        assert!(
            n.round() >= 1.0 && (n - n.round()).abs() * dt < 2e-6,
            "rows {k} and {}: {} s apart, not a whole number of {dt} s periods",
            k + 1,
            w[1] - w[0]
        );
        single += usize::from((n - 1.0).abs() < 0.5);
    }
    (t.len(), single)
}

/// What one run of the pipeline measured.
struct Numbers {
    rows: usize,
    equilibria: u64,
    static_d2_mm: f64,
    rho_a: f64,
    history: u64,
    gains: (f64, f64),
    helix_mm: f64,
    wall_s: f64,
}

impl std::fmt::Display for Numbers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} rows, {} equilibria, Table I d = 2 total {:.2} mm, ρ(A) = {:.4}, history {}, \
             gains K_P {:.2} K_I {:.2}, helix 10 mm/s RMSE {:.2} mm; {:.0} s of wall time",
            self.rows,
            self.equilibria,
            self.static_d2_mm,
            self.rho_a,
            self.history,
            self.gains.0,
            self.gains.1,
            self.helix_mm,
            self.wall_s
        )
    }
}

/// collect → identify → track on a rig emulated at `rate` Hz.
fn pipeline(name: &str, rate: &str) -> Numbers {
    let started = Instant::now();
    let dt = 1.0 / rate.parse::<f64>().unwrap();
    let dir = Scratch::new(name);
    let sim = RigSim::start(&dir, "300", &["--rate", rate]);
    let text = std::fs::read_to_string(&sim.config).unwrap();
    assert!(
        text.contains(&format!("dt = {dt:?}\n")),
        "the rig file's period is the stream's: {text}"
    );

    // collect: a 60 s staircase on the plant's period
    let data = dir.join("data.csv");
    let out = common::run([
        "collect",
        "--plant",
        &sim.plant(),
        "--seconds",
        "60",
        "--hold",
        "2",
        "--seed",
        "1",
        "--out",
        path(&data),
        "--quiet",
    ]);
    assert!(out.status.success(), "collect: {}", common::show(&out));
    let meta = common::read_meta(&data);
    assert_eq!(meta["plant"]["kind"], "rig");
    assert_eq!(meta["complete"], true);
    assert_eq!(meta["dt"].as_f64().unwrap().to_bits(), dt.to_bits());
    let csv = std::fs::read_to_string(&data).unwrap();
    let (rows, single) = whole_periods(&csv, dt);
    let expected_rows = (60.0 / dt).round() as usize;
    assert_eq!(rows, expected_rows);
    // the loop runs on the frames: each row one frame after the last, unless the machine
    // stalled the controller past a frame (measured: none, or one 5-frame gap, in 7200)
    assert!(
        single + 20 >= rows - 1,
        "{single} of {rows} rows one period apart"
    );

    // identify, at the record's period
    let model = dir.join("model.json");
    let out = common::run([
        "identify",
        "--data",
        path(&data),
        "--out",
        path(&model),
        "--json",
    ]);
    assert!(out.status.success(), "identify: {}", common::show(&out));
    let id: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(
        m["dt"].as_f64().unwrap().to_bits(),
        dt.to_bits(),
        "the model is at the rig's period"
    );
    let equilibria = id["n_equilibria"].as_u64().unwrap();
    assert!(equilibria >= 28, "{equilibria} equilibria from 30 holds");
    let static_d2_mm = id["static"]["2"]["total"].as_f64().unwrap();
    let rho_a = id["rho_A"].as_f64().unwrap();
    let history = id["history"].as_u64().unwrap();
    // the paper's Table I d = 2 is 12.89 mm; the simulated unit fits at about 11
    assert!(
        static_d2_mm.is_finite() && static_d2_mm < 20.0,
        "{static_d2_mm}"
    );
    assert!(rho_a > 0.5 && rho_a < 1.0, "ρ(A) = {rho_a}");

    // a model of this period is refused by a plant of another (the in-process sim, 50 Hz)
    if rate != "50" {
        let out = common::run([
            "track",
            "--model",
            path(&model),
            "--plant",
            "sim",
            "--trajectory",
            "helix",
            "--duration",
            "20",
            "--out",
            path(&dir.join("refused")),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        common::assert_one_error_line(&stderr, &["identified at dt", "dt = 0.02 s"]);
    }

    // track a slow helix on the rig for 20 s
    let run = dir.join("run");
    let child = Command::new(common::bin())
        .args(["track", "--model", path(&model), "--plant", &sim.plant()])
        .args(["--trajectory", "helix", "--speed", "10", "--duration", "20"])
        .args(["--json", "--out", path(&run)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = common::output_bounded(child, Duration::from_secs(60));
    assert!(out.status.success(), "track: {}", common::show(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["trip"].is_null(), "tripped: {}", v["trip"]);
    let helix_mm = v["rmse_mm"].as_f64().unwrap();
    // measured 0.68-1.48 mm at 120 Hz, 0.74-0.79 mm at 50 Hz (docs/rig.md); 3 mm as in
    // rig_end_to_end.rs leaves room for a loaded machine and a 60 s record's model
    assert!(
        helix_mm.is_finite() && helix_mm < 3.0,
        "helix RMSE {helix_mm} mm"
    );
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    assert!(
        log.lines().all(|l| !l.contains("trip:")),
        "a trip in the log"
    );
    let (log_rows, single) = whole_periods(&log, dt);
    assert_eq!(log_rows, (20.0 / dt).round() as usize);
    assert!(
        single + 10 >= log_rows - 1,
        "{single} of {log_rows} log rows one period apart"
    );
    Numbers {
        rows,
        equilibria,
        static_d2_mm,
        rho_a,
        history,
        gains: (v["kp"].as_f64().unwrap(), v["ki"].as_f64().unwrap()),
        helix_mm,
        wall_s: started.elapsed().as_secs_f64(),
    }
}

#[test]
fn a_120_hz_rig_collects_identifies_and_tracks() {
    let n = pipeline("rig120", "120");
    eprintln!("120 Hz: {n}");
}

#[test]
#[ignore = "another 90 s of real time: the comparison documented in docs/rig.md"]
fn the_same_pipeline_at_50_hz() {
    let n = pipeline("rig50", "50");
    eprintln!("50 Hz: {n}");
}
