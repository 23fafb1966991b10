//! `softctl reproduce --quick --plant exec:…` runs every stage on the external plant (here
//! `softctl serve-plant`, the simulator behind the JSON-lines protocol, which sends no
//! noise-free tip): the report is complete, says which plant it ran, runs one closed loop
//! at a time, and the columns that need ground truth say n/a.

mod common;

use std::process::Stdio;
use std::time::Duration;

use serde_json::{Value, json};

#[test]
fn reproduce_runs_every_stage_on_an_exec_plant() {
    let scratch = common::Scratch::new("reproduce-exec");
    let out = scratch.join("report");
    let plant = format!("exec:{} serve-plant --unit 2", common::bin_sh());
    let child = common::softctl([
        "reproduce",
        "--quick",
        "--quiet",
        "--plant",
        &plant,
        "--out",
    ])
    .arg(&out)
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("cannot start softctl reproduce");
    let run = common::output_bounded(child, Duration::from_secs(900));
    assert!(run.status.success(), "{}", common::show(&run));
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["plant"]["plant"], json!(plant));
    assert_eq!(summary["plant"]["ground_truth"], json!(false));
    assert_eq!(summary["plant"]["jobs"], json!(1));
    // the staircase came from the exec plant
    let meta = common::read_meta(&out.join("data/staircase.csv"));
    assert_eq!(meta["plant"]["kind"], json!("exec"));
    for row in summary["table2"].as_array().unwrap() {
        assert!(row["rmse_mm"].is_number(), "{row}");
        assert!(row["rmse_true_mm"].is_null(), "{row}");
        assert!(row["noise_rms_mm"].is_null(), "{row}");
    }
    let user = &summary["interactive"]["user_motion"];
    assert!(user[0]["rmse_true_mm"].is_null());
    let md = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(md.contains("the external plant"), "{md}");
    assert!(md.contains("n/a"));
    assert!(md.contains("no: columns that need it say n/a"));
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("<td style=\"text-align: right\">n/a</td>"));
}
