//! A collection that ends early — Ctrl-C, or a plant whose output stops — keeps every row
//! measured so far as a valid dataset, says why in the sidecar, and fails with one line.

mod common;

use std::process::Stdio;
use std::time::Duration;

use common::{
    Scratch, assert_no_panic, assert_one_error_line, assert_valid_rows, bin_sh, output_bounded,
    read_dataset, read_meta, show, softctl, softctl_with_default_signals,
};

#[test]
fn sigint_stops_cleanly() {
    let dir = Scratch::new("interrupted_collect_sigint");
    let out = dir.join("X.csv");
    let plant = format!("exec:{} serve-plant --realtime", bin_sh());
    let child = softctl_with_default_signals([
        "collect",
        "--plant",
        &plant,
        "--seconds",
        "60",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    // a running collection: its CSV has rows (the signal before the plant is open would
    // have its default action, by design)
    common::wait_for_lines(&out, 50);
    // the collect process only: the plant runs in its own process group
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success(), "kill -INT failed");
    let o = output_bounded(child, Duration::from_secs(10));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&stdout, &stderr);
    assert!(
        !o.status.success(),
        "an interrupted collect succeeded: {}",
        show(&o)
    );
    assert_one_error_line(&stderr, &["interrupted"]);

    let data = read_dataset(&out);
    assert_valid_rows(&data);
    let n = data.rows.len();
    // 1.5 s at one step per 20 ms is ~75 rows; allow for a slow start
    assert!(
        (20..3000).contains(&n),
        "{n} rows after 1.5 s of a real-time plant"
    );
    let meta = read_meta(&out);
    assert_eq!(meta["complete"], false, "{meta:#}");
    assert_eq!(meta["rows"].as_u64(), Some(n as u64), "{meta:#}");
    let stopped = meta["stopped"].as_str().unwrap_or_default();
    assert!(stopped.contains("interrupted"), "{meta:#}");
    assert_eq!(meta["plant"]["kind"], "exec", "{meta:#}");
}

#[test]
fn plant_that_dies_mid_run() {
    let dir = Scratch::new("interrupted_collect_plant_dies");
    let out = dir.join("X.csv");
    // The simulator sees only 39 steps (a shell loop forwards them unbuffered, then closes
    // its input), so its output is the hello and 39 measurements; then the "rig" reports
    // and exits with status 3. Limiting the input instead of the output (`serve-plant |
    // head -n 40`) keeps this deterministic: `head` buffers its output, and a filter that
    // quits after 40 lines can race the 40th measurement into a pipe nobody reads, leaving
    // a live plant that is merely silent (a step timeout rather than an ended output).
    let plant = format!(
        r#"exec:{{ n=0; while [ "$n" -lt 39 ] && IFS= read -r l; do printf '%s\n' "$l"; n=$((n+1)); done; }} | {} serve-plant; echo 'rig lost power' >&2; exit 3"#,
        bin_sh()
    );
    let child = softctl([
        "collect",
        "--plant",
        &plant,
        "--seconds",
        "6",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let o = output_bounded(child, Duration::from_secs(10));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&stdout, &stderr);
    assert!(
        !o.status.success(),
        "collect succeeded on a dying plant: {}",
        show(&o)
    );
    assert_one_error_line(
        &stderr,
        &["status 3", "step 40", "rig lost power", "40 rows"],
    );

    let data = read_dataset(&out);
    assert_valid_rows(&data);
    // row 0 is the hello, rows 1..=39 the measurements
    assert_eq!(data.rows.len(), 40, "{}", show(&o));
    let meta = read_meta(&out);
    assert_eq!(meta["complete"], false, "{meta:#}");
    assert_eq!(meta["rows"], 40, "{meta:#}");
    let stopped = meta["stopped"].as_str().unwrap_or_default();
    assert!(stopped.contains("plant"), "{meta:#}");
}
