//! `softctl identify --data A --data B …` identifies several recordings as one dataset
//! whose episodes are the files: the model is the one that a single file with an
//! `episode` column holding the same recordings gives (only the provenance differs), and
//! files that cannot be one dataset are refused in one line naming the file.

mod common;

use common::{Scratch, assert_no_panic, assert_one_error_line, run, show};

/// The three-episode fixture (n = 3, planar tip, 25 Hz) as one text per episode, each
/// without the `episode` column and with its time restarting at 0.
fn episodes() -> (String, Vec<String>) {
    let text = include_str!("../../core/tests/fixtures/paper_n3_m2_sim_3ep.csv");
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t,episode,"), "{header}");
    let plain_header = header.replacen("t,episode,", "t,", 1);
    let mut parts: Vec<(String, Vec<String>)> = Vec::new();
    for line in lines {
        let mut cells = line.splitn(3, ',');
        let (t, ep, rest) = (
            cells.next().unwrap(),
            cells.next().unwrap(),
            cells.next().unwrap(),
        );
        if parts.last().map(|p| p.0.as_str()) != Some(ep) {
            parts.push((ep.to_owned(), Vec::new()));
        }
        let part = parts.last_mut().unwrap();
        part.1.push(format!("{t},{rest}"));
    }
    assert_eq!(parts.len(), 3);
    let files = parts
        .into_iter()
        .map(|(_, rows)| {
            let t0: f64 = rows[0].split(',').next().unwrap().parse().unwrap();
            let mut s = format!("{plain_header}\n");
            for r in rows {
                let (t, rest) = r.split_once(',').unwrap();
                let t: f64 = t.parse().unwrap();
                s.push_str(&format!("{:.6},{rest}\n", t - t0));
            }
            s
        })
        .collect();
    (text.to_owned(), files)
}

/// The model file without what names its inputs.
fn model_without_provenance(path: &std::path::Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("provenance");
    v
}

#[test]
fn several_files_are_the_episodes_of_one_dataset() {
    let dir = Scratch::new("identify-several-files");
    let (whole, parts) = episodes();
    let whole_path = dir.join("whole.csv");
    std::fs::write(&whole_path, whole).unwrap();
    let mut args: Vec<String> = vec!["identify".into()];
    for (i, p) in parts.iter().enumerate() {
        let path = dir.join(&format!("episode{i}.csv"));
        std::fs::write(&path, p).unwrap();
        args.extend(["--data".into(), path.display().to_string()]);
    }
    let joined = dir.join("joined.json");
    args.extend(["--out".into(), joined.display().to_string()]);
    let common = ["--p-max", "241", "--history", "2"];
    args.extend(common.iter().map(|s| s.to_string()));
    let o = run(&args);
    assert!(o.status.success(), "{}", show(&o));
    let single = dir.join("single.json");
    let o = run([
        "identify",
        "--data",
        whole_path.to_str().unwrap(),
        "--out",
        single.to_str().unwrap(),
        "--p-max",
        "241",
        "--history",
        "2",
    ]);
    assert!(o.status.success(), "{}", show(&o));
    assert_eq!(
        model_without_provenance(&joined),
        model_without_provenance(&single),
        "three files and one file of three episodes identify different models"
    );
    let prov: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&joined).unwrap()).unwrap();
    let named = prov["provenance"]["dataset"].as_str().unwrap();
    assert!(
        named.contains("episode0.csv") && named.contains("episode2.csv"),
        "{named}"
    );
}

#[test]
fn files_that_cannot_be_one_dataset_are_refused_naming_the_file() {
    let dir = Scratch::new("identify-several-refused");
    let (_, parts) = episodes();
    let a = dir.join("a.csv");
    std::fs::write(&a, &parts[0]).unwrap();
    // the same record at half the rate: another period
    let mut slow = String::new();
    for (i, line) in parts[1].lines().enumerate() {
        // the header (line 0) and every other row
        if i % 2 == 1 || i == 0 {
            slow.push_str(line);
            slow.push('\n');
        }
    }
    let b = dir.join("b.csv");
    std::fs::write(&b, slow).unwrap();
    // a spatial tip: another tip dimension
    let c = dir.join("c.csv");
    let mut spatial = String::new();
    for (i, line) in parts[2].lines().enumerate() {
        spatial.push_str(line);
        // a dropout row (empty x, y) gets an empty z too
        let dropout = line.ends_with(",,");
        spatial.push_str(match (i, dropout) {
            (0, _) => ",z\n",
            (_, true) => ",\n",
            _ => ",200\n",
        });
    }
    std::fs::write(&c, spatial).unwrap();
    let out = dir.join("m.json");
    for (other, needle) in [(&b, "period"), (&c, "tip coordinates")] {
        let o = run([
            "identify",
            "--data",
            a.to_str().unwrap(),
            "--data",
            other.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let stdout = String::from_utf8_lossy(&o.stdout);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_no_panic(&stdout, &stderr);
        assert_eq!(o.status.code(), Some(1), "{}", show(&o));
        assert_one_error_line(&stderr, &[other.to_str().unwrap(), needle]);
        assert!(!out.exists());
    }
}
