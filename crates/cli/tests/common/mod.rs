//! Helpers shared by the `softctl` integration tests: the binary, scratch directories,
//! dataset parsing and bounded waits on child processes.

// Each test file uses its own subset of these helpers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output};
use std::time::{Duration, Instant};

/// The dataset header docs/conventions.md fixes.
pub const HEADER: &str = "t,P1_cmd,P2_cmd,P3_cmd,P1,P2,P3,x,y,z";

/// Path of the `softctl` binary under test.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_softctl")
}

/// A `softctl` command with `args`.
pub fn softctl<I, S>(args: I) -> Command
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let mut cmd = Command::new(bin());
    cmd.args(args);
    cmd
}

/// A `softctl` command with `args` whose SIGINT, SIGTERM and SIGHUP have their default
/// disposition, whatever the test runner inherited: softctl leaves a signal it was started
/// with ignored alone (`nohup`, a background job), so a test that sends one must not depend
/// on how CI started it. (A small Python shim resets them and `exec`s softctl: the child's
/// pid is softctl's.)
pub fn softctl_with_default_signals<I, S>(args: I) -> Command
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let mut cmd = Command::new("python3");
    cmd.args([
        "-c",
        "import os, signal, sys\n\
         for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):\n    signal.signal(s, signal.SIG_DFL)\n\
         os.execv(sys.argv[1], sys.argv[1:])",
        bin(),
    ]);
    cmd.args(args);
    cmd
}

/// Runs `softctl args…` to completion.
pub fn run<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    softctl(args).output().expect("cannot run softctl")
}

/// Runs `softctl args…` to completion and asserts that it succeeded (showing its output
/// if not).
pub fn run_ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(out.status.success(), "{args:?}: {}", show(&out));
    out
}

/// `s` quoted for `sh`.
pub fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The binary, quoted for use inside an `exec:` plant command line.
pub fn bin_sh() -> String {
    sh_quote(bin())
}

/// A scratch directory under the system temp dir, unique per process and test, removed
/// when dropped (also when the test panics).
#[derive(Debug)]
pub struct Scratch {
    path: PathBuf,
}

impl Scratch {
    /// Creates (afresh) `softctl-test-<pid>-<name>`.
    pub fn new(name: &str) -> Self {
        let path = std::env::temp_dir().join(format!("softctl-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("cannot create scratch dir");
        Scratch { path }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `file` inside the directory.
    pub fn join(&self, file: &str) -> PathBuf {
        self.path.join(file)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// Path of the metadata sidecar of `csv`.
pub fn meta_path(csv: &Path) -> PathBuf {
    let mut s = csv.as_os_str().to_owned();
    s.push(".meta.json");
    PathBuf::from(s)
}

/// Reads and parses the sidecar of `csv`.
pub fn read_meta(csv: &Path) -> serde_json::Value {
    let path = meta_path(csv);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{} is not JSON: {e}\n{text}", path.display()))
}

/// Stdout and stderr of `out`, for assertion messages.
pub fn show(out: &Output) -> String {
    format!(
        "status {:?}\n--- stdout ---\n{}\n--- stderr ---\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Asserts that nothing panicked.
pub fn assert_no_panic(stdout: &str, stderr: &str) {
    assert!(
        !stdout.contains("panicked") && !stderr.contains("panicked"),
        "panic text in the output:\n{stdout}\n{stderr}"
    );
}

/// Asserts that `stderr` is exactly one line, `softctl: error: …`, containing every needle
/// (case-insensitively), and returns that line.
pub fn assert_one_error_line<'a>(stderr: &'a str, needles: &[&str]) -> &'a str {
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(
        lines.len(),
        1,
        "want exactly one stderr line, got:\n{stderr}"
    );
    let line = lines[0];
    assert!(
        line.starts_with("softctl: error:"),
        "stderr line does not start with `softctl: error:`: {line}"
    );
    let lower = line.to_lowercase();
    for needle in needles {
        assert!(
            lower.contains(&needle.to_lowercase()),
            "stderr line does not mention `{needle}`: {line}"
        );
    }
    line
}

/// A dataset: the header and the rows split into their fields.
#[derive(Debug)]
pub struct Dataset {
    /// The first line.
    pub header: String,
    /// The data rows, each split at commas.
    pub rows: Vec<Vec<String>>,
}

/// Parses a dataset CSV, checking that it ends with a complete line.
pub fn parse_dataset(text: &str) -> Dataset {
    assert!(
        text.ends_with('\n'),
        "the CSV ends with a partial line: {:?}",
        &text[text.len().saturating_sub(80)..]
    );
    let mut lines = text.lines();
    let header = lines.next().expect("empty CSV").to_string();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    Dataset { header, rows }
}

/// Reads and parses the dataset at `path`.
pub fn read_dataset(path: &Path) -> Dataset {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    parse_dataset(&text)
}

/// Field `i` of `row` as a number.
pub fn num(row: &[String], i: usize) -> f64 {
    row[i]
        .parse()
        .unwrap_or_else(|e| panic!("field {i} of {row:?} is not a number: {e}"))
}

/// Checks every row of `data` against the dataset layout: the header, 10 fields, times
/// `k·dt`, numeric commands in `[0, 241]` and pressures, and a tip that is either three
/// numbers or three empty fields.
pub fn assert_valid_rows(data: &Dataset) {
    assert_eq!(data.header, HEADER);
    for (k, row) in data.rows.iter().enumerate() {
        assert_eq!(row.len(), 10, "row {k} has {} fields: {row:?}", row.len());
        let t = num(row, 0);
        assert!(
            (t - k as f64 * 0.02).abs() < 1e-6,
            "row {k}: t = {t}, want {}",
            k as f64 * 0.02
        );
        for i in 1..=3 {
            let c = num(row, i);
            assert!(
                (0.0..=241.0).contains(&c),
                "row {k}: command {c} out of range"
            );
        }
        for i in 4..=6 {
            let p = num(row, i);
            assert!(p.is_finite(), "row {k}: pressure {p}");
        }
        let empty = row[7..10].iter().filter(|f| f.is_empty()).count();
        match empty {
            0 => {
                for i in 7..10 {
                    assert!(num(row, i).is_finite(), "row {k}: tip {row:?}");
                }
            }
            3 => {}
            _ => panic!("row {k}: a tip must be three numbers or three empty fields: {row:?}"),
        }
    }
}

/// Waits up to `timeout` for `child`, killing it (and failing the test) if it takes longer.
pub fn wait_bounded(child: &mut Child, timeout: Duration) -> ExitStatus {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "child {} did not exit within {timeout:?}; killed",
                child.id()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits up to `timeout` for `child` and collects its output (which must be piped and
/// small enough not to fill a pipe while the child runs).
pub fn output_bounded(mut child: Child, timeout: Duration) -> Output {
    let mut stdout = child.stdout.take();
    let mut stderr = child.stderr.take();
    // drain the pipes concurrently so a chatty child cannot block on a full pipe
    let out_t = std::thread::spawn(move || {
        let mut buf = Vec::new();
        if let Some(s) = stdout.as_mut() {
            let _ = std::io::Read::read_to_end(s, &mut buf);
        }
        buf
    });
    let err_t = std::thread::spawn(move || {
        let mut buf = Vec::new();
        if let Some(s) = stderr.as_mut() {
            let _ = std::io::Read::read_to_end(s, &mut buf);
        }
        buf
    });
    let status = wait_bounded(&mut child, timeout);
    Output {
        status,
        stdout: out_t.join().unwrap(),
        stderr: err_t.join().unwrap(),
    }
}

/// Waits until `file` holds at least `lines` lines (a run's log or a collection's CSV), so
/// that a signal sent next meets a running loop and not the start-up before the plant is
/// open (where it has its default action by design); panics after 60 s.
#[allow(dead_code)]
pub fn wait_for_lines(file: &Path, lines: usize) {
    let start = std::time::Instant::now();
    while std::fs::read_to_string(file).map_or(0, |t| t.lines().count()) < lines {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "{} never reached {lines} lines",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
