//! `softctl collect --plant sim` is a pure function of its arguments: the same seed and
//! unit give byte-identical datasets, another seed or unit a different one, and the file
//! and its sidecar follow the dataset layout of docs/conventions.md.

mod common;

use std::path::Path;

use common::{Scratch, assert_valid_rows, read_dataset, read_meta, run, show};

fn collect(out: &Path, seed: u64, unit: u64) {
    let out_s = out.to_str().unwrap();
    let seed = seed.to_string();
    let unit = unit.to_string();
    let o = run([
        "collect",
        "--plant",
        "sim",
        "--seed",
        &seed,
        "--unit",
        &unit,
        "--seconds",
        "30",
        "--hold",
        "3",
        "--out",
        out_s,
        "--quiet",
    ]);
    assert!(o.status.success(), "collect failed: {}", show(&o));
    assert!(o.stdout.is_empty(), "collect wrote to stdout: {}", show(&o));
}

#[test]
fn same_seed_same_bytes_other_seed_or_unit_differs() {
    let dir = Scratch::new("collect_is_deterministic");
    let a = dir.join("A.csv");
    let b = dir.join("B.csv");
    let c = dir.join("C.csv");
    let d = dir.join("D.csv");
    collect(&a, 3, 0);
    collect(&b, 3, 0);
    collect(&c, 4, 0);
    collect(&d, 3, 2);
    let bytes = |p: &Path| std::fs::read(p).unwrap();
    assert!(bytes(&a) == bytes(&b), "two runs with --seed 3 differ");
    assert!(
        bytes(&a) != bytes(&c),
        "--seed 4 gives the same dataset as --seed 3"
    );
    assert!(
        bytes(&a) != bytes(&d),
        "--unit 2 gives the same dataset as unit 0"
    );

    // the staircase depends on the seed only; a different unit changes the measurements
    let (da, dd) = (read_dataset(&a), read_dataset(&d));
    for (ra, rd) in da.rows.iter().zip(&dd.rows) {
        assert_eq!(ra[..4], rd[..4], "unit changed the commands");
    }

    // the layout
    assert_eq!(da.header, "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z");
    assert_eq!(da.rows.len(), 1500);
    assert_valid_rows(&da);
    for (j, hold) in da.rows.chunks(150).enumerate() {
        for (i, row) in hold.iter().enumerate() {
            assert_eq!(
                row[1..4],
                hold[0][1..4],
                "command changed inside hold {j} at row {}",
                j * 150 + i
            );
        }
    }
    // and the levels do change from hold to hold
    let levels: Vec<&[String]> = da.rows.chunks(150).map(|h| &h[0][1..4]).collect();
    assert!(levels.windows(2).all(|w| w[0] != w[1]), "a level repeated");
}

#[test]
fn sidecar_describes_the_record() {
    let dir = Scratch::new("collect_sidecar");
    let a = dir.join("A.csv");
    collect(&a, 3, 0);
    let meta = read_meta(&a);
    assert_eq!(meta["complete"], true, "{meta:#}");
    assert_eq!(meta["rows"], 1500, "{meta:#}");
    assert_eq!(meta["seed"], 3, "{meta:#}");
    assert_eq!(meta["plant"]["kind"], "sim", "{meta:#}");
    let ex = &meta["excitation"];
    assert_eq!(ex["kind"], "staircase", "{meta:#}");
    assert_eq!(ex["seconds"].as_f64(), Some(30.0), "{meta:#}");
    assert_eq!(ex["hold"].as_f64(), Some(3.0), "{meta:#}");
    assert!(
        meta["stopped"].is_null(),
        "a complete record has no stop reason: {meta:#}"
    );
}
