//! `--plant zoo:NAME` on the command line: a collection records the member and its knobs
//! in the metadata, `--zoo-params` lays a partial knob file over the member, and unknown
//! names, unknown knobs and bad values give one error line naming them.

mod common;

use common::{Scratch, assert_one_error_line, read_dataset, read_meta, run, show};

fn collect(dir: &Scratch, file: &str, extra: &[&str]) -> std::process::Output {
    let out = dir.join(file);
    let mut args = vec![
        "collect",
        "--seconds",
        "9",
        "--seed",
        "4",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run(args)
}

#[test]
fn a_zoo_member_collects_and_records_its_knobs() {
    let dir = Scratch::new("zoo_cli_collect");
    let o = collect(&dir, "modal.csv", &["--plant", "zoo:modal"]);
    assert!(o.status.success(), "{}", show(&o));
    let data = read_dataset(&dir.join("modal.csv"));
    assert_eq!(data.rows.len(), 450);
    // the modal member's frame has its origin at the rest pose
    let first: Vec<f64> = data.rows[0][7..10]
        .iter()
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(first.iter().all(|v| v.abs() < 2.0), "{first:?}");
    let meta = read_meta(&dir.join("modal.csv"));
    assert_eq!(meta["plant"]["kind"], "zoo", "{meta:#}");
    assert_eq!(meta["plant"]["name"], "modal", "{meta:#}");
    assert_eq!(
        meta["plant"]["params"]["modes"]["bend_zeta"], 0.12,
        "{meta:#}"
    );
    assert_eq!(meta["complete"], true, "{meta:#}");
}

#[test]
fn zoo_params_overlay_the_member() {
    let dir = Scratch::new("zoo_cli_params");
    let knobs = dir.join("knobs.json");
    std::fs::write(
        &knobs,
        r#"{"valve": {"dead_time": 0.03}, "frame": {"origin": {"point": [0, 0, 100]}}}"#,
    )
    .unwrap();
    let o = collect(
        &dir,
        "custom.csv",
        &[
            "--plant",
            "zoo:slowvalve",
            "--zoo-params",
            knobs.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", show(&o));
    let meta = read_meta(&dir.join("custom.csv"));
    let p = &meta["plant"]["params"];
    assert_eq!(p["valve"]["dead_time"], 0.03, "{meta:#}");
    // the rest of the member is kept
    assert_eq!(p["valve"]["tau_fill"], 0.15, "{meta:#}");
    assert_eq!(p["frame"]["origin"]["point"][2], 100.0, "{meta:#}");
}

#[test]
fn bad_zoo_arguments_give_one_line() {
    let dir = Scratch::new("zoo_cli_bad");
    let o = collect(&dir, "x.csv", &["--plant", "zoo:bellows"]);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_one_error_line(
        &stderr,
        &["bellows", "zoo:modal", "zoo:hysteretic", "zoo:topframe"],
    );

    let knobs = dir.join("typo.json");
    std::fs::write(&knobs, r#"{"modes": {"bend_hz": 3.0}}"#).unwrap();
    let o = collect(
        &dir,
        "x.csv",
        &[
            "--plant",
            "zoo:modal",
            "--zoo-params",
            knobs.to_str().unwrap(),
        ],
    );
    assert!(!o.status.success());
    assert_one_error_line(&String::from_utf8_lossy(&o.stderr), &["bend_hz"]);

    let knobs = dir.join("negative.json");
    std::fs::write(&knobs, r#"{"valve": {"tau_fill": -1}}"#).unwrap();
    let o = collect(
        &dir,
        "x.csv",
        &[
            "--plant",
            "zoo:modal",
            "--zoo-params",
            knobs.to_str().unwrap(),
        ],
    );
    assert!(!o.status.success());
    assert_one_error_line(&String::from_utf8_lossy(&o.stderr), &["valve.tau_fill"]);

    let o = collect(
        &dir,
        "x.csv",
        &["--plant", "sim", "--zoo-params", knobs.to_str().unwrap()],
    );
    assert!(!o.status.success());
    assert_one_error_line(&String::from_utf8_lossy(&o.stderr), &["zoo:NAME"]);
    assert!(!dir.join("x.csv").exists());
}
