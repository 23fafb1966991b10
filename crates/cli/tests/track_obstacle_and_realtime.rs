//! `softctl track --obstacle` keeps the 19 log columns and appends the obstacle's; a
//! `--realtime` run paces at 50 Hz, reports its jitter, and stops cleanly on SIGINT with a
//! valid log and summary.

mod common;

use std::process::Stdio;
use std::time::{Duration, Instant};

use common::{Scratch, assert_no_panic, output_bounded, run, show, softctl};

const LOG_HEADER: &str = "t,x_ref,y_ref,z_ref,x,y,z,P1_ff,P2_ff,P3_ff,P1_fb,P2_fb,P3_fb,P1_cmd,P2_cmd,P3_cmd,x_true,y_true,z_true,event";

fn model(dir: &Scratch) -> String {
    let data = dir.join("data.csv");
    let model = dir.join("model.json");
    let o = run([
        "collect",
        "--plant",
        "sim",
        "--seconds",
        "150",
        "--out",
        data.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", show(&o));
    let o = run([
        "identify",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", show(&o));
    model.to_str().unwrap().to_string()
}

#[test]
fn obstacle_columns_follow_the_twenty_and_the_summary_reports_the_layer() {
    let dir = Scratch::new("track_obstacle_columns");
    let model = model(&dir);
    // an obstacle parked 30 mm beside the circle's start, then moved away
    let obstacle = dir.join("obstacle.csv");
    std::fs::write(
        &obstacle,
        "t,x,y,z\n0,70,0,216\n12,70,0,216\n16,300,0,216\n",
    )
    .unwrap();
    let out = dir.join("run");
    let o = run([
        "track",
        "--model",
        &model,
        "--trajectory",
        "circle",
        "--obstacle",
        obstacle.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", show(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ob = &s["obstacle"];
    assert_eq!(ob["r_in_mm"], 25.0);
    assert!(ob["active_s"].as_f64().unwrap() > 0.0, "{s}");
    assert!(ob["max_deviation_beyond_r_out_mm"].as_f64().unwrap() < 1e-9);
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    let mut lines = log.lines();
    let header = lines.next().unwrap();
    assert_eq!(
        header,
        format!("{LOG_HEADER},x_obs,y_obs,z_obs,L,w,x_nom,y_nom,z_nom")
    );
    let n = header.split(',').count();
    for l in lines {
        assert_eq!(l.split(',').count(), n, "{l}");
    }
    assert!(out.join("fig10_distance.svg").exists());
    // a bad obstacle file is refused with its line
    std::fs::write(&obstacle, "t,x,y,z\n0,1,2,3\n0,1,2,3\n").unwrap();
    let o = run([
        "track",
        "--model",
        &model,
        "--trajectory",
        "circle",
        "--obstacle",
        obstacle.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("line 3"),
        "{}",
        show(&o)
    );
}

#[test]
fn realtime_track_stops_cleanly_on_sigint() {
    let dir = Scratch::new("track_realtime_sigint");
    let model = model(&dir);
    let out = dir.join("run");
    let child = softctl([
        "track",
        "--model",
        &model,
        "--trajectory",
        "circle",
        "--realtime",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ])
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    // the signal must meet a running loop (before the plant is open it has its default
    // action, by design): wait for the log's first rows, however long start-up takes
    let waiting = Instant::now();
    let log = out.join("log.csv");
    while std::fs::read_to_string(&log).map_or(0, |t| t.lines().count()) < 25 {
        assert!(
            waiting.elapsed() < Duration::from_secs(60),
            "the run never started"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let started = Instant::now();
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = output_bounded(child, Duration::from_secs(10));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&stdout, &stderr);
    // the operator's stop is a trip: vented, logged, exit 1 (docs/supervisor.md)
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    assert!(stderr.contains("vented"), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(started.elapsed() < Duration::from_secs(10));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["interrupted"], true);
    assert_eq!(s["trip"]["code"], "interrupted");
    let j = &s["jitter"];
    let periods = j["periods"].as_u64().unwrap();
    // 50 Hz for what is left of 2.5 s after model loading, the refinement of the model's
    // gains for the circle (about 1 s on a loaded machine) and start-up
    assert!((20..200).contains(&periods), "{periods} periods");
    assert!(j["p50_us"].as_f64().unwrap() < 1000.0, "{j}");
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    let rows = log.lines().count() - 1;
    // a row per wake-up: `periods` intervals between them, the last row the trip's
    assert_eq!(rows as u64, periods + 1, "every period is in the log");
    assert!(
        log.lines().last().unwrap().ends_with(",trip:interrupted"),
        "{}",
        log.lines().last().unwrap()
    );
    assert!(log.ends_with('\n'));
}
