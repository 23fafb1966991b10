//! `softctl collect` refuses bad arguments and plants that cannot start with one line
//! `softctl: error: …` naming the problem, a non-zero exit, no panic, and no output file.

mod common;

use std::path::Path;

use common::{Scratch, assert_no_panic, assert_one_error_line, meta_path, run, show};

/// Runs `collect` with `args` (which include `--out`), expects a refusal naming all of
/// `needles`, and checks that neither `out` nor its sidecar was created.
fn refuses(args: &[&str], out: &Path, needles: &[&str]) {
    let mut all = vec!["collect", "--quiet"];
    all.extend_from_slice(args);
    let o = run(&all);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&stdout, &stderr);
    assert!(!o.status.success(), "{args:?} was accepted: {}", show(&o));
    assert_one_error_line(&stderr, needles);
    assert!(!out.exists(), "{args:?} created {}", out.display());
    assert!(
        !meta_path(out).exists(),
        "{args:?} created {}",
        meta_path(out).display()
    );
}

#[test]
fn bad_durations_and_holds() {
    let dir = Scratch::new("collect_refuses_durations");
    let out = dir.join("data.csv");
    let o = out.to_str().unwrap();
    refuses(&["--seconds", "-5", "--out", o], &out, &["seconds", "-5"]);
    refuses(&["--seconds", "0", "--out", o], &out, &["seconds", "got 0"]);
    refuses(
        &["--hold", "10", "--seconds", "5", "--out", o],
        &out,
        &["hold", "longer than the run"],
    );
    refuses(
        &["--hold", "0", "--seconds", "6", "--out", o],
        &out,
        &["hold", "got 0"],
    );
}

#[test]
fn unwritable_outputs() {
    let dir = Scratch::new("collect_refuses_outputs");
    let missing = Path::new("/nonexistent_dir_xyz/data.csv");
    refuses(
        &["--seconds", "6", "--out", missing.to_str().unwrap()],
        missing,
        &["cannot write", "/nonexistent_dir_xyz/data.csv"],
    );
    let existing = dir.join("a_directory");
    std::fs::create_dir(&existing).unwrap();
    let e = existing.to_str().unwrap();
    let o = run(["collect", "--quiet", "--seconds", "6", "--out", e]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&stdout, &stderr);
    assert!(!o.status.success(), "a directory as --out: {}", show(&o));
    assert_one_error_line(&stderr, &["cannot write", "a_directory"]);
    assert!(existing.is_dir(), "the directory is gone");
    assert!(!meta_path(&existing).exists(), "a sidecar was written");
}

#[test]
fn bad_plants() {
    let dir = Scratch::new("collect_refuses_plants");
    let out = dir.join("data.csv");
    let o = out.to_str().unwrap();
    let base = ["--seconds", "6", "--out", o];
    let with = |plant: &'static str| {
        let mut v = base.to_vec();
        v.extend(["--plant", plant]);
        v
    };
    refuses(&with("bogus"), &out, &["unknown plant", "bogus"]);
    refuses(&with("exec:"), &out, &["exec:", "needs a command"]);
    refuses(&with("exec:   "), &out, &["exec:", "needs a command"]);
    refuses(&with("exec:false"), &out, &["plant exited", "hello"]);
    refuses(
        &with("exec:echo garbage"),
        &out,
        &["line 1", "hello", "garbage"],
    );
}

#[test]
fn a_plant_that_cannot_start_leaves_an_earlier_dataset_alone() {
    let dir = Scratch::new("collect_refuses_keeps_old");
    let out = dir.join("data.csv");
    let o = out.to_str().unwrap();
    let first = run(["collect", "--quiet", "--seconds", "6", "--out", o]);
    assert!(first.status.success(), "{}", show(&first));
    let before = std::fs::read(&out).unwrap();
    let meta_before = std::fs::read(meta_path(&out)).unwrap();
    for plant in ["bogus", "exec:false", "exec:echo garbage"] {
        let again = run([
            "collect",
            "--quiet",
            "--seconds",
            "6",
            "--out",
            o,
            "--plant",
            plant,
        ]);
        assert!(!again.status.success(), "{}", show(&again));
        assert!(
            std::fs::read(&out).unwrap() == before,
            "--plant {plant} clobbered the earlier dataset"
        );
        assert!(
            std::fs::read(meta_path(&out)).unwrap() == meta_before,
            "--plant {plant} clobbered the earlier sidecar"
        );
    }
}
