//! `softctl serve-plant` is the in-process simulator over the exec-plant protocol: a
//! collection through it is byte-identical to one on `--plant sim`, so the protocol carries
//! every number exactly; and it speaks the protocol of docs/protocol.md when driven by hand.

mod common;

use std::io::Write;
use std::process::Stdio;
use std::time::Duration;

use common::{
    Scratch, assert_no_panic, assert_one_error_line, bin_sh, output_bounded, read_meta, run, show,
    softctl,
};
use serde_json::Value;

/// `noise_seed` of crates/lab/src/collect.rs: the simulator's noise stream of a collection.
fn noise_seed(seed: u64) -> u64 {
    seed ^ 0x6e6f_6973_6521
}

#[test]
fn exec_serve_plant_gives_the_same_bytes_as_sim() {
    let dir = Scratch::new("serve_plant_same_bytes");
    let sim = dir.join("sim.csv");
    let exec = dir.join("exec.csv");
    let o = run([
        "collect",
        "--plant",
        "sim",
        "--seed",
        "5",
        "--unit",
        "3",
        "--seconds",
        "12",
        "--out",
        sim.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", show(&o));
    let plant = format!(
        "exec:{} serve-plant --unit 3 --seed {}",
        bin_sh(),
        noise_seed(5)
    );
    let o = run([
        "collect",
        "--plant",
        &plant,
        "--seed",
        "5",
        "--seconds",
        "12",
        "--out",
        exec.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", show(&o));
    let a = std::fs::read(&sim).unwrap();
    let b = std::fs::read(&exec).unwrap();
    assert_eq!(a.iter().filter(|&&c| c == b'\n').count(), 601);
    if a != b {
        let (ta, tb) = (String::from_utf8_lossy(&a), String::from_utf8_lossy(&b));
        let first = ta
            .lines()
            .zip(tb.lines())
            .enumerate()
            .find(|(_, (x, y))| x != y);
        panic!("exec:serve-plant differs from sim; first differing line: {first:?}");
    }
    let meta = read_meta(&exec);
    assert_eq!(meta["plant"]["kind"], "exec", "{meta:#}");
    assert_eq!(meta["complete"], true, "{meta:#}");
}

fn spawn_serve_plant(input: &str) -> std::process::Output {
    let mut child = softctl(["serve-plant"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let input = input.to_owned();
    // write from a thread: a plant that stops reading must not stall the test
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(input.as_bytes());
    });
    let o = output_bounded(child, Duration::from_secs(10));
    writer.join().unwrap();
    o
}

fn approx(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn driven_by_hand() {
    let mut input = String::new();
    for _ in 0..50 {
        input.push_str("{\"type\":\"step\",\"pressure_cmd_kpa\":[120,0,0]}\n");
    }
    input.push_str("{\"type\":\"stop\"}\n");
    let o = spawn_serve_plant(&input);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&stdout, &stderr);
    assert!(o.status.success(), "{}", show(&o));
    assert_eq!(o.status.code(), Some(0));

    let lines: Vec<Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l}: {e}")))
        .collect();
    assert_eq!(lines.len(), 51, "{stdout}");
    let hello = &lines[0];
    assert_eq!(hello["type"], "hello", "{hello}");
    assert!(
        approx(hello["dt"].as_f64().unwrap(), 0.02, 1e-12),
        "{hello}"
    );
    assert_eq!(hello["channels"], 3, "{hello}");
    assert!(
        approx(hello["p_max_kpa"].as_f64().unwrap(), 241.0, 1e-9),
        "{hello}"
    );
    assert!(approx(hello["t"].as_f64().unwrap(), 0.0, 1e-12), "{hello}");
    assert_eq!(hello["tip_mm"].as_array().map(Vec::len), Some(3), "{hello}");
    assert_eq!(
        hello["pressure_kpa"].as_array().map(Vec::len),
        Some(3),
        "{hello}"
    );

    for (k, m) in lines.iter().enumerate().skip(1) {
        assert_eq!(m["type"], "measurement", "line {}: {m}", k + 1);
        let t = m["t"].as_f64().unwrap();
        assert!(approx(t, 0.02 * k as f64, 1e-9), "line {}: t = {t}", k + 1);
        assert_eq!(m["pressure_kpa"].as_array().map(Vec::len), Some(3), "{m}");
        let tip = &m["tip_mm"];
        assert!(
            tip.is_null() || tip.as_array().map(Vec::len) == Some(3),
            "line {}: tip {tip}",
            k + 1
        );
    }
    let last = &lines[50];
    let p1 = last["pressure_kpa"][0].as_f64().unwrap();
    assert!(p1 > 100.0, "P1 = {p1} kPa after 1 s at 120 kPa");
    if let Some(y) = last["tip_mm"][1].as_f64() {
        // bellow 1 sits on +Y: inflating it bends the tip towards −Y
        assert!(y < -30.0, "tip y = {y} mm after 1 s at [120, 0, 0] kPa");
    }
}

#[test]
fn malformed_input_names_the_line() {
    let o = spawn_serve_plant("{\"type\":\"step\"}\n");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&stdout, &stderr);
    assert!(!o.status.success(), "{}", show(&o));
    assert_one_error_line(&stderr, &["input line 1", "pressure_cmd_kpa"]);
    // the hello went out before the bad line was read
    assert!(stdout.starts_with("{\"type\":\"hello\""), "{stdout}");
}
