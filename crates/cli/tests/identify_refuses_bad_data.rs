//! `softctl identify` refuses defective datasets, and `softctl inspect` defective model
//! files, with one line `softctl: error: …` that names the file (and the line and column
//! where there is one), a non-zero exit, no panic, and no model file written.

mod common;

use std::path::{Path, PathBuf};

use common::{HEADER, Scratch, assert_no_panic, assert_one_error_line, run, show};

/// A few valid rows, 0.02 s apart, as CSV lines (no header).
fn rows(n: usize) -> String {
    (0..n)
        .map(|k| format!("{:.6},10,20,30,9,19,29,1.5,-2.5,190\n", 0.02 * k as f64))
        .collect()
}

/// Writes `bytes` to `dir/name` and returns the path.
fn write(dir: &Scratch, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

/// Runs `softctl identify --data data --out <dir>/model.json extra…`, expects a refusal
/// whose one stderr line names `data` and every needle, and checks that no model (nor any
/// other file) appeared in `dir`.
fn identify_refuses(dir: &Scratch, data: &Path, extra: &[&str], needles: &[&str]) -> String {
    let before = listing(dir.path());
    let out = dir.join("model.json");
    let mut args = vec![
        "identify",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_no_panic(&stdout, &stderr);
    assert!(!o.status.success(), "{args:?} was accepted: {}", show(&o));
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let mut all = vec![data.to_str().unwrap()];
    all.extend_from_slice(needles);
    let line = assert_one_error_line(&stderr, &all).to_owned();
    assert!(!out.exists(), "{args:?} wrote {}", out.display());
    assert_eq!(listing(dir.path()), before, "{args:?} wrote files");
    line
}

/// Runs `softctl inspect --model model` (and with `--json`), expects a refusal whose one
/// stderr line names `model` and every needle, and nothing on stdout.
fn inspect_refuses(model: &Path, needles: &[&str]) -> String {
    let m = model.to_str().unwrap();
    let mut first = None;
    for args in [
        vec!["inspect", "--model", m],
        vec!["inspect", "--model", m, "--json"],
    ] {
        let o = run(&args);
        let stdout = String::from_utf8_lossy(&o.stdout);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_no_panic(&stdout, &stderr);
        assert!(!o.status.success(), "{args:?} was accepted: {}", show(&o));
        assert_eq!(o.status.code(), Some(1), "{}", show(&o));
        assert!(
            stdout.is_empty(),
            "{args:?} printed on stdout: {}",
            show(&o)
        );
        let mut all = vec![m];
        all.extend_from_slice(needles);
        let line = assert_one_error_line(&stderr, &all).to_owned();
        first.get_or_insert(line);
    }
    first.unwrap()
}

/// The names in `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// `softctl collect --plant sim --seconds <seconds>` into `dir/name`; returns the path.
fn collect(dir: &Scratch, name: &str, seconds: u32) -> PathBuf {
    let path = dir.join(name);
    let secs = seconds.to_string();
    let o = run([
        "collect",
        "--plant",
        "sim",
        "--seconds",
        &secs,
        "--out",
        path.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "collect failed: {}", show(&o));
    path
}

/// A good model identified from a 60 s collect, as pretty JSON at `dir/good.json`.
fn good_model(dir: &Scratch) -> (PathBuf, serde_json::Value) {
    let data = collect(dir, "train.csv", 60);
    let model = dir.join("good.json");
    let o = run([
        "identify",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--holdout",
        "0",
        "--history",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "identify failed: {}", show(&o));
    let text = std::fs::read_to_string(&model).unwrap();
    let value = serde_json::from_str(&text).unwrap();
    (model, value)
}

/// Writes `value` as pretty JSON to `dir/name`.
fn write_json(dir: &Scratch, name: &str, value: &serde_json::Value) -> PathBuf {
    write(dir, name, serde_json::to_string_pretty(value).unwrap())
}

// ---------------------------------------------------------------- datasets

#[test]
fn empty_file() {
    let dir = Scratch::new("identify_refuses_empty");
    let data = write(&dir, "empty.csv", "");
    identify_refuses(&dir, &data, &[], &["empty file", HEADER]);
}

#[test]
fn header_missing_a_column() {
    let dir = Scratch::new("identify_refuses_missing_column");
    let data = write(
        &dir,
        "no_y.csv",
        "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,z\n0,1,2,3,0,0,0,1,2\n",
    );
    // x and y make a planar tip; x and z alone are no tip
    identify_refuses(&dir, &data, &[], &["line 1", "the tip has only `x,z`"]);
}

#[test]
fn non_numeric_field() {
    let dir = Scratch::new("identify_refuses_non_numeric");
    let text = format!(
        "{HEADER}\n{}0.040000,10,abc,30,9,19,29,1.5,-2.5,190\n",
        rows(2)
    );
    let data = write(&dir, "abc.csv", text);
    identify_refuses(
        &dir,
        &data,
        &[],
        &["line 4", "column P2_cmd", "`abc` is not a number"],
    );
}

#[test]
fn nan_value() {
    let dir = Scratch::new("identify_refuses_nan");
    let text = format!(
        "{HEADER}\n{}0.060000,10,20,30,9,NaN,29,1.5,-2.5,190\n",
        rows(3)
    );
    let data = write(&dir, "nan.csv", text);
    identify_refuses(
        &dir,
        &data,
        &[],
        &["line 5", "column P2", "NaN", "not a finite number"],
    );
}

#[test]
fn infinite_value() {
    let dir = Scratch::new("identify_refuses_inf");
    let text = format!(
        "{HEADER}\n{}0.020000,10,20,30,9,19,29,1.5,-2.5,inf\n",
        rows(1)
    );
    let data = write(&dir, "inf.csv", text);
    identify_refuses(
        &dir,
        &data,
        &[],
        &["line 3", "column z", "inf", "not a finite number"],
    );
}

#[test]
fn time_not_increasing() {
    let dir = Scratch::new("identify_refuses_time");
    // rows at 0, 0.02, 0.04, then 0.04 again (line 5)
    let text = format!(
        "{HEADER}\n{}0.040000,10,20,30,9,19,29,1.5,-2.5,190\n",
        rows(3)
    );
    let data = write(&dir, "time.csv", text);
    identify_refuses(&dir, &data, &[], &["line 5", "does not increase"]);
}

#[test]
fn wrong_sample_period() {
    let dir = Scratch::new("identify_refuses_period");
    // without a sidecar the median interval sets the period (0.01 s): the first interval
    // is two of them, one missing sample in five
    let text: String = [0.0, 0.02, 0.03, 0.04]
        .iter()
        .map(|t| format!("{t:.6},10,20,30,9,19,29,1.5,-2.5,190\n"))
        .collect();
    let data = write(&dir, "changing.csv", format!("{HEADER}\n{text}"));
    identify_refuses(
        &dir,
        &data,
        &[],
        &["1 of 5 samples missing", "0.01 s periods"],
    );
}

#[test]
fn too_few_equilibria_for_the_degree() {
    let dir = Scratch::new("identify_refuses_few_equilibria");
    // a valid 30 s staircase: 10 holds of 3 s; degree 4 has 35 basis functions
    let data = collect(&dir, "short.csv", 30);
    identify_refuses(
        &dir,
        &data,
        &["--degree", "4"],
        &["10 equilibria", "degree-4", "36 needed"],
    );
}

/// A 60 s record with the tip's x on one row (line 1001) replaced by `x`.
fn with_x_at_line_1001(dir: &Scratch, name: &str, x: &str) -> PathBuf {
    let good = collect(dir, "good.csv", 60);
    let text = std::fs::read_to_string(&good).unwrap();
    let xi = HEADER.split(',').position(|c| c == "x").unwrap();
    let mut out = String::new();
    for (i, l) in text.lines().enumerate() {
        let mut f: Vec<&str> = l.split(',').collect();
        if i + 1 == 1001 {
            assert!(!f[xi].is_empty(), "line 1001 has a tip");
            f[xi] = x;
        }
        out.push_str(&f.join(","));
        out.push('\n');
    }
    write(dir, name, out)
}

#[test]
fn an_absurd_tip_value_is_refused_not_written_as_null() {
    // once identified into a model full of `null` with status 0
    let dir = Scratch::new("identify_refuses_absurd_x");
    let data = with_x_at_line_1001(&dir, "x_1e308.csv", "1e308");
    identify_refuses(
        &dir,
        &data,
        &[],
        &["line 1001, column x: 1e308 mm is absurd (|x| must be at most 1e6 mm)"],
    );
    let data = with_x_at_line_1001(&dir, "x_2e6.csv", "-2000000");
    identify_refuses(
        &dir,
        &data,
        &[],
        &["line 1001, column x: -2e6 mm is absurd"],
    );
}

#[test]
fn an_absurd_pressure_is_refused() {
    let dir = Scratch::new("identify_refuses_absurd_pressure");
    let body = rows(3).replacen(",19,", ",1e300,", 1);
    let data = write(&dir, "p.csv", format!("{HEADER}\n{body}"));
    identify_refuses(
        &dir,
        &data,
        &[],
        &["line 2, column P2: 1e300 kPa is absurd (|P2| must be at most 1e6 kPa)"],
    );
}

#[test]
fn a_csv_with_a_byte_order_mark_is_identified() {
    // spreadsheets save CSV with a UTF-8 BOM; it used to be "missing column `t`"
    let dir = Scratch::new("identify_accepts_a_bom");
    let good = collect(&dir, "good.csv", 60);
    let mut bytes = "\u{feff}".as_bytes().to_vec();
    bytes.extend(std::fs::read(&good).unwrap());
    let data = write(&dir, "bom.csv", bytes);
    let model = dir.join("model.json");
    let o = run([
        "identify",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "identify refused a BOM: {}", show(&o));
    let o = run(["inspect", "--model", model.to_str().unwrap()]);
    assert!(
        o.status.success(),
        "the model does not read back: {}",
        show(&o)
    );
}

#[test]
fn constant_command_in_one_chamber() {
    let dir = Scratch::new("identify_refuses_constant_input");
    let good = collect(&dir, "good.csv", 60);
    let text = std::fs::read_to_string(&good).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert_eq!(header, HEADER);
    let p3 = HEADER.split(',').position(|c| c == "P3_cmd").unwrap();
    let mut out = format!("{header}\n");
    for l in lines {
        let mut f: Vec<&str> = l.split(',').collect();
        f[p3] = "50.000";
        out.push_str(&f.join(","));
        out.push('\n');
    }
    // the sidecar belongs to the original record; the rewritten one has none
    let data = write(&dir, "p3_constant.csv", out);
    identify_refuses(&dir, &data, &[], &["rank", "does not vary every chamber"]);
}

#[test]
fn not_utf8() {
    let dir = Scratch::new("identify_refuses_not_utf8");
    // a Latin-1 degree sign in a field of line 3
    let mut bytes = format!("{HEADER}\n{}", rows(1)).into_bytes();
    bytes.extend_from_slice(b"0.020000,10,20,30,9,19,29,1.5,-2.5,190\xb0\n");
    let data = write(&dir, "latin1.csv", bytes);
    identify_refuses(&dir, &data, &[], &["line 3", "not UTF-8"]);
}

#[test]
fn directory_as_data() {
    let dir = Scratch::new("identify_refuses_directory");
    let sub = dir.join("a_directory.csv");
    std::fs::create_dir(&sub).unwrap();
    identify_refuses(&dir, &sub, &[], &["cannot read"]);
    assert!(sub.is_dir(), "the directory is gone");
}

#[test]
fn missing_file() {
    let dir = Scratch::new("identify_refuses_missing_file");
    let data = dir.join("does_not_exist.csv");
    identify_refuses(&dir, &data, &[], &["cannot read"]);
}

#[test]
fn header_only() {
    let dir = Scratch::new("identify_refuses_header_only");
    let data = write(&dir, "header.csv", format!("{HEADER}\n"));
    identify_refuses(&dir, &data, &[], &["no data rows"]);
}

#[test]
fn holdout_too_large_for_the_record() {
    let dir = Scratch::new("identify_refuses_holdout");
    // the 60 s record (20 holds) supports degree 2, its first half (10 holds) does not:
    // the error must say it is the hold-out refit that failed
    let data = collect(&dir, "d.csv", 60);
    identify_refuses(
        &dir,
        &data,
        &["--holdout", "0.5"],
        &["hold-out", "first 1500 of 3000 rows", "10 equilibria"],
    );
}

#[test]
fn negative_settings_get_one_line() {
    let dir = Scratch::new("identify_refuses_negative");
    let data = write(&dir, "d.csv", format!("{HEADER}\n{}", rows(3)));
    // settings are checked before the data are used
    identify_refuses(&dir, &data, &["--holdout", "-0.1"], &["holdout", "-0.1"]);
    let data = collect(&dir, "s.csv", 60);
    identify_refuses(&dir, &data, &["--lambda", "-1"], &["ridge", "-1"]);
    identify_refuses(&dir, &data, &["--edmd-lambda", "-1"], &["ridge", "-1"]);
}

// ---------------------------------------------------------------- model files

#[test]
fn good_model_passes_inspect() {
    let dir = Scratch::new("inspect_good_model");
    let (model, value) = good_model(&dir);
    assert_eq!(value["format"], "softctl-model");
    assert_eq!(value["version"], 4);
    let m = model.to_str().unwrap();
    let o = run(["inspect", "--model", m]);
    assert!(o.status.success(), "{}", show(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_no_panic(&stdout, &String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("equilibria"), "{}", show(&o));

    let o = run(["inspect", "--model", m, "--json"]);
    assert!(o.status.success(), "{}", show(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        stdout.lines().count(),
        1,
        "want one JSON line: {}",
        show(&o)
    );
    let j: serde_json::Value = serde_json::from_str(&stdout).expect("inspect --json is JSON");
    for key in ["n_equilibria", "static", "rho_A", "M"] {
        assert!(
            j.get(key).is_some(),
            "inspect --json lacks `{key}`: {stdout}"
        );
    }
    assert_eq!(j["n_equilibria"], 20);
    assert!(j["static"]["2"]["total"].as_f64().unwrap() > 0.0);
    assert!(j["rho_A"].as_f64().unwrap() < 1.0);
    let mm = j["M"].as_array().unwrap();
    assert_eq!(mm.len(), 3);
    assert!(mm.iter().all(|r| r.as_array().unwrap().len() == 3));
}

#[test]
fn model_of_another_version() {
    let dir = Scratch::new("inspect_version");
    let (model, _) = good_model(&dir);
    let text = std::fs::read_to_string(&model).unwrap();
    assert!(text.contains("\"version\": 4,"), "{text}");
    let v5 = write(
        &dir,
        "v5.json",
        text.replacen("\"version\": 4,", "\"version\": 5,", 1),
    );
    inspect_refuses(
        &v5,
        &["version 5 is not supported", "reads versions 1 to 4"],
    );
}

#[test]
fn model_version_not_a_number() {
    let dir = Scratch::new("inspect_version_text");
    let (_, mut value) = good_model(&dir);
    value["version"] = serde_json::json!(1.5);
    let f = write_json(&dir, "v15.json", &value);
    inspect_refuses(&f, &["version", "1.5", "reads versions 1 to 4"]);
    value.as_object_mut().unwrap().remove("version");
    let f = write_json(&dir, "nov.json", &value);
    inspect_refuses(&f, &["no `version` field"]);
}

#[test]
fn model_of_another_format() {
    let dir = Scratch::new("inspect_format");
    let (_, mut value) = good_model(&dir);
    value["format"] = "softctl-run".into();
    let f = write_json(&dir, "fmt.json", &value);
    inspect_refuses(&f, &["not a softctl model file", "softctl-run"]);
}

#[test]
fn truncated_model() {
    let dir = Scratch::new("inspect_truncated");
    let (model, _) = good_model(&dir);
    let text = std::fs::read_to_string(&model).unwrap();
    let f = write(&dir, "truncated.json", &text[..text.len() / 2]);
    inspect_refuses(&f, &["not JSON", "line"]);
}

#[test]
fn garbage_model() {
    let dir = Scratch::new("inspect_garbage");
    let f = write(&dir, "garbage.json", "<html>not a model</html>\n");
    inspect_refuses(&f, &["not JSON", "line 1 column 1"]);
}

#[test]
fn model_with_a_missing_row() {
    let dir = Scratch::new("inspect_shape");
    let (_, mut value) = good_model(&dir);
    let a = value["residual"]["a"].as_array_mut().unwrap();
    assert_eq!(a.len(), 9, "history 2: n_z = 9");
    a.pop();
    let f = write_json(&dir, "shape.json", &value);
    inspect_refuses(&f, &["residual.a", "8 rows", "9 rows"]);
}

#[test]
fn model_with_an_invalid_value() {
    let dir = Scratch::new("inspect_value");
    let (_, mut value) = good_model(&dir);
    value["residual"]["s_z"][4] = serde_json::json!(-1.0);
    let f = write_json(&dir, "s_z.json", &value);
    inspect_refuses(&f, &["residual.s_z", "-1", "must be positive"]);
}

#[test]
fn model_file_missing_or_a_directory() {
    let dir = Scratch::new("inspect_missing");
    inspect_refuses(&dir.join("none.json"), &["cannot read"]);
    let sub = dir.join("sub.json");
    std::fs::create_dir(&sub).unwrap();
    inspect_refuses(&sub, &["cannot read"]);
}

// ---------------------------------------------------------------- datasets as labs have them

/// Rows of a random-command record (no holds) for `episodes` episodes of `rows` rows,
/// time restarting in each, with intervals from `interval(k)`.
fn random_record(episodes: &[usize], interval: impl Fn(usize) -> f64) -> String {
    let mut s = String::from("t,episode,P1_cmd,P2_cmd,P3_cmd,x,y\n");
    let mut k = 0usize;
    for (e, &rows) in episodes.iter().enumerate() {
        let mut t = 0.0;
        for _ in 0..rows {
            let u = |i: usize| ((k * (7 + 2 * i) + 3 * i) % 241) as f64;
            let x = 0.1 * u(0) - 0.05 * u(1) + 3.0 * ((k as f64) * 0.3).sin();
            let y = 0.08 * u(2) - 0.02 * u(0) + 2.0 * ((k as f64) * 0.17).cos();
            s.push_str(&format!(
                "{t:.6},{e},{},{},{},{x:.4},{y:.4}\n",
                u(0),
                u(1),
                u(2)
            ));
            t += interval(k);
            k += 1;
        }
    }
    s
}

#[test]
fn layouts_that_are_no_dataset_are_refused_in_one_line() {
    let dir = Scratch::new("identify_refuses_layouts");
    let skip = write(&dir, "skip.csv", "t,P1_cmd,P3_cmd,x,y\n0,1,2,3,4\n");
    identify_refuses(
        &dir,
        &skip,
        &[],
        &["line 1", "`P2_cmd` is missing", "`P3_cmd`"],
    );
    let one = write(&dir, "one.csv", "t,P1_cmd,P2_cmd,x\n0,1,2,3\n");
    identify_refuses(&dir, &one, &[], &["line 1", "the tip has only `x`"]);
}

#[test]
fn a_rate_that_changes_within_an_episode_is_refused() {
    let dir = Scratch::new("identify_refuses_two_rates");
    let text = random_record(&[400], |k| if k < 200 { 0.02 } else { 0.01 });
    let data = write(&dir, "two.csv", text);
    identify_refuses(
        &dir,
        &data,
        &[],
        &["0.01 s apart", "the rate changes within episode"],
    );
}

#[test]
fn an_episode_shorter_than_the_history_is_refused() {
    let dir = Scratch::new("identify_refuses_short_episode");
    let data = write(&dir, "short.csv", random_record(&[600, 5], |_| 0.02));
    identify_refuses(
        &dir,
        &data,
        &["--history", "10"],
        &[
            "episode `1` has 5 samples",
            "fewer than the 12",
            "history of 10",
        ],
    );
}

#[test]
fn a_jittered_log_of_episodes_is_identified_and_its_jitter_reported() {
    let dir = Scratch::new("identify_accepts_jitter");
    // Bruder-like intervals around 0.083 s: every ninth off by up to ±35 %, one in 200 long
    let jitter = |k: usize| {
        if k % 200 == 199 {
            0.182
        } else if k % 9 == 4 {
            0.083 * (1.0 + 0.35 * (k as f64).cos())
        } else {
            0.083
        }
    };
    let data = write(&dir, "log.csv", random_record(&[700, 700, 700], jitter));
    let model = dir.join("model.json");
    let o = run([
        "identify",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--p-max",
        "241",
        "--history",
        "1",
    ]);
    assert!(o.status.success(), "{}", show(&o));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("period 0.083 s") && stderr.contains("3 episode(s) resampled"),
        "{stderr}"
    );
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(file["outputs"], 2);
    assert_eq!(file["report"]["static_source"], "all_samples");
    // and predicted per episode
    let o = run([
        "predict",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", show(&o));
    let p: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(p["episodes"].as_array().unwrap().len(), 4, "{p}");
    assert!(p["open_loop"]["total"].as_f64().unwrap().is_finite());
}
