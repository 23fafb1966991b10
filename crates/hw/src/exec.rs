//! [`ExecPlant`]: a plant that is another process speaking the JSON-lines protocol
//! (`--plant exec:COMMAND`).
//!
//! The command runs under `sh -c` with its stdin, stdout and stderr piped. Three threads
//! keep the controller from ever blocking on the plant: one forwards stdout lines through a
//! channel (so every read has a deadline), one writes the commands to stdin (so a plant that
//! stops reading cannot stall a step), and one keeps the last [`STDERR_TAIL_BYTES`] bytes of
//! stderr (read in chunks, so a plant that floods stderr without a newline costs no more
//! memory than that) so that errors can show its last [`STDERR_TAIL_LINES`] lines.
//!
//! Every line the plant writes is validated ([`crate::protocol`]); the first violation ends
//! the session with a one-line error naming the line. After any error the plant is unusable:
//! later steps fail at once, quoting the first error, with one exception: the first vent
//! ([`PressureCommand::zero`], what the supervisor sends on an error) is still written to the
//! plant if its input is open, so a plant that only timed out or sent one bad line hears it
//! before the `stop`. Writing it never blocks the caller (the writer thread does the write).

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStderr, ChildStdin, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender};
use std::sync::{Arc, Condvar, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use softctl_core::{
    Channels, Measurement, Plant, PlantError, PlantInfo, PressureCommand, Pressures,
};

use crate::protocol::{
    self, Hello, Message, Origin, Problem, ProtocolError, Step, expect_hello, expect_measurement,
};

/// Lines of the plant's stderr shown in error messages (the last ones).
pub const STDERR_TAIL_LINES: usize = 20;

/// Bytes of the plant's stderr kept (the last ones), whatever it writes.
pub const STDERR_TAIL_BYTES: usize = 64 * 1024;

/// Size of one read from the plant's stderr, bytes.
const STDERR_CHUNK: usize = 8 * 1024;

/// Longest line accepted from the plant's stdout, bytes.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Longest stderr line shown, characters (its end).
const STDERR_LINE_CHARS: usize = 200;

/// How an [`ExecPlant`] talks to its process.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecConfig {
    /// How long to wait for the hello after starting the process. Default 10 s.
    pub hello_timeout: Duration,
    /// How long to wait for the measurement answering a step. Default 2 s.
    pub step_timeout: Duration,
    /// How long [`Plant::stop`] (and drop) waits for the process to exit before killing it.
    /// Default 1 s.
    pub stop_timeout: Duration,
    /// The sample period the plant's hello must announce, s; `None` accepts any positive
    /// `dt`. Default `Some(0.02)` ([`softctl_core::DT`]).
    pub expected_dt: Option<f64>,
    /// Tolerance on `dt` against `expected_dt`, s. Default 1e-9.
    pub dt_tolerance: f64,
    /// Upper bound on the pressure limit: the plant's `p_max_kpa` is clamped to it, kPa.
    /// Default 241 ([`softctl_core::P_MAX_KPA`]).
    pub p_max_limit: f64,
}

impl Default for ExecConfig {
    fn default() -> Self {
        ExecConfig {
            hello_timeout: Duration::from_secs(10),
            step_timeout: Duration::from_secs(2),
            stop_timeout: Duration::from_secs(1),
            expected_dt: Some(softctl_core::DT),
            dt_tolerance: 1e-9,
            p_max_limit: softctl_core::P_MAX_KPA,
        }
    }
}

/// What the stdout reader thread sends.
#[derive(Debug)]
enum Event {
    /// A line, without its line terminator.
    Line(String),
    /// A line that is not UTF-8 (lossily decoded).
    NotUtf8(String),
    /// A line longer than [`MAX_LINE_BYTES`] (its start); the reader stops.
    TooLong(String),
    /// A read error; the reader stops.
    Error(std::io::Error),
}

/// The last [`STDERR_TAIL_BYTES`] bytes of the plant's stderr, and whether it has been
/// closed.
#[derive(Debug, Default)]
struct StderrTail {
    state: Mutex<TailState>,
    closed: Condvar,
}

#[derive(Debug, Default)]
struct TailState {
    /// The last bytes received, at most [`STDERR_TAIL_BYTES`].
    bytes: VecDeque<u8>,
    /// Bytes received in all.
    total: u64,
    /// Stderr reached its end (or failed).
    closed: bool,
}

impl StderrTail {
    fn lock(&self) -> std::sync::MutexGuard<'_, TailState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn push(&self, chunk: &[u8]) {
        let mut s = self.lock();
        s.total += chunk.len() as u64;
        // only the last STDERR_TAIL_BYTES of a larger chunk can survive
        let chunk = &chunk[chunk.len().saturating_sub(STDERR_TAIL_BYTES)..];
        let excess = (s.bytes.len() + chunk.len()).saturating_sub(STDERR_TAIL_BYTES);
        s.bytes.drain(..excess);
        s.bytes.extend(chunk);
    }

    fn close(&self) {
        self.lock().closed = true;
        self.closed.notify_all();
    }

    /// Bytes held now (never more than [`STDERR_TAIL_BYTES`]) and received in all.
    #[cfg(test)]
    fn sizes(&self) -> (usize, u64) {
        let s = self.lock();
        (s.bytes.len(), s.total)
    }

    /// `"; its stderr ended with: a | b"`, or `""` if stderr was empty, after waiting up to
    /// `wait` for stderr to close (so that a dying plant's last words are in). One line:
    /// the last [`STDERR_TAIL_LINES`] non-blank lines, each cut to its last
    /// [`STDERR_LINE_CHARS`] characters behind an ellipsis, control characters as spaces.
    fn summary(&self, wait: Duration) -> String {
        let guard = self.lock();
        let (guard, _) = self
            .closed
            .wait_timeout_while(guard, wait, |s| !s.closed)
            .unwrap_or_else(|e| e.into_inner());
        let (a, b) = guard.bytes.as_slices();
        let mut bytes = Vec::with_capacity(a.len() + b.len());
        bytes.extend_from_slice(a);
        bytes.extend_from_slice(b);
        // the tail began inside a line: its start is gone
        let cut = guard.total > bytes.len() as u64;
        drop(guard);
        let text = String::from_utf8_lossy(&bytes);
        let mut lines: Vec<String> = Vec::new();
        for (i, line) in text.split('\n').enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let chars: Vec<char> = line.chars().collect();
            let keep = chars.len().min(STDERR_LINE_CHARS);
            let mut kept = String::new();
            if keep < chars.len() || (i == 0 && cut) {
                kept.push('…');
            }
            kept.extend(
                chars[chars.len() - keep..]
                    .iter()
                    .map(|&c| if c.is_control() { ' ' } else { c }),
            );
            lines.push(kept.trim_end().to_owned());
        }
        if lines.is_empty() {
            return String::new();
        }
        let first = lines.len().saturating_sub(STDERR_TAIL_LINES);
        format!("; its stderr ended with: {}", lines[first..].join(" | "))
    }
}

fn strip_newline(buf: &mut Vec<u8>) {
    if buf.last() == Some(&b'\n') {
        buf.pop();
        if buf.last() == Some(&b'\r') {
            buf.pop();
        }
    }
}

fn read_stdout(stdout: ChildStdout, tx: SyncSender<Event>) {
    let mut reader = BufReader::new(stdout);
    loop {
        let mut buf = Vec::new();
        let read = (&mut reader)
            .take(MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut buf);
        let event = match read {
            Ok(0) => return, // EOF: dropping `tx` tells the receiver.
            Ok(_) if buf.len() > MAX_LINE_BYTES && buf.last() != Some(&b'\n') => {
                buf.truncate(protocol::EXCERPT_CHARS);
                Event::TooLong(String::from_utf8_lossy(&buf).into_owned())
            }
            Ok(_) => {
                strip_newline(&mut buf);
                match String::from_utf8(buf) {
                    Ok(s) => Event::Line(s),
                    Err(e) => Event::NotUtf8(String::from_utf8_lossy(e.as_bytes()).into_owned()),
                }
            }
            Err(e) => Event::Error(e),
        };
        let last = matches!(event, Event::TooLong(_) | Event::Error(_));
        if tx.send(event).is_err() || last {
            return;
        }
    }
}

fn read_stderr(mut stderr: ChildStderr, tail: Arc<StderrTail>) {
    let mut buf = vec![0u8; STDERR_CHUNK];
    loop {
        match stderr.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => tail.push(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    tail.close();
}

fn write_stdin(mut stdin: ChildStdin, rx: Receiver<String>, error: Arc<Mutex<Option<String>>>) {
    for line in rx {
        let r = stdin
            .write_all(line.as_bytes())
            .and_then(|()| stdin.write_all(b"\n"))
            .and_then(|()| stdin.flush());
        if let Err(e) = r {
            *error.lock().unwrap_or_else(|e| e.into_inner()) = Some(e.to_string());
            return;
        }
    }
    // The channel closed: dropping `stdin` gives the plant end of input.
}

fn describe(status: ExitStatus) -> String {
    match status.code() {
        Some(c) => format!("status {c}"),
        None => status.to_string(),
    }
}

fn wait_timeout(child: &mut Child, timeout: Duration) -> Option<ExitStatus> {
    let deadline = Instant::now() + timeout;
    loop {
        match child.try_wait() {
            Ok(Some(status)) => return Some(status),
            Ok(None) if Instant::now() < deadline => thread::sleep(Duration::from_millis(5)),
            _ => return None,
        }
    }
}

/// The process and its pipes; kills the process when dropped.
#[derive(Debug)]
struct Session {
    command: String,
    config: ExecConfig,
    child: Child,
    lines: Receiver<Event>,
    to_plant: Option<Sender<String>>,
    write_error: Arc<Mutex<Option<String>>>,
    stderr: Arc<StderrTail>,
    /// Lines read from the plant's stdout so far.
    line_no: usize,
    /// The first error; after it every step fails.
    failed: Option<String>,
    /// After the first error: the vent has been handed to the writer.
    vented: bool,
    /// The plant's chamber count (3 until its hello says otherwise): the vent's length.
    channels: Channels,
    /// `stop` has run.
    finished: bool,
}

impl Session {
    fn start(command: &str, config: ExecConfig) -> Result<Self, PlantError> {
        let mut cmd = Command::new("sh");
        cmd.arg("-c")
            .arg(command)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        // Its own process group, so that a kill reaches the command's children too (dash
        // does not `exec` the last command of `sh -c`).
        #[cfg(unix)]
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        let mut child = cmd.spawn().map_err(|e| {
            PlantError::disconnected_by(format!("could not start `sh -c {command}`"), e)
        })?;
        let (Some(stdin), Some(stdout), Some(stderr)) =
            (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(PlantError::disconnected("could not open the plant's pipes"));
        };
        let (line_tx, lines) = mpsc::sync_channel(256);
        let (to_plant, cmd_rx) = mpsc::channel();
        let write_error = Arc::new(Mutex::new(None));
        let tail = Arc::new(StderrTail::default());
        let spawned = (|| {
            thread::Builder::new()
                .name("exec-plant-stdout".into())
                .spawn(move || read_stdout(stdout, line_tx))?;
            let t = Arc::clone(&tail);
            thread::Builder::new()
                .name("exec-plant-stderr".into())
                .spawn(move || read_stderr(stderr, t))?;
            let err = Arc::clone(&write_error);
            thread::Builder::new()
                .name("exec-plant-stdin".into())
                .spawn(move || write_stdin(stdin, cmd_rx, err))?;
            Ok::<_, std::io::Error>(())
        })();
        if let Err(e) = spawned {
            let _ = child.kill();
            let _ = child.wait();
            return Err(PlantError::disconnected_by(
                "could not start a reader thread",
                e,
            ));
        }
        Ok(Session {
            command: command.to_string(),
            config,
            child,
            lines,
            to_plant: Some(to_plant),
            write_error,
            stderr: tail,
            line_no: 0,
            failed: None,
            vented: false,
            channels: Channels::THREE,
            finished: false,
        })
    }

    /// Records `e` as the session's first error and returns it.
    fn fail(&mut self, e: PlantError) -> PlantError {
        if self.failed.is_none() {
            self.failed = Some(e.to_string());
        }
        e
    }

    /// After an error: hands one vent step to the writer thread if the plant's input is
    /// still open (a plant that timed out or sent a bad line may still act on it; `stop`
    /// follows it). Returns at once; the writer does the (possibly blocking) write, and
    /// [`Session::shutdown`] bounds how long the process may take. Later calls do nothing.
    /// Returns whether a vent has been handed over.
    fn vent_after_failure(&mut self) -> bool {
        if self.vented {
            return true;
        }
        let input_open = self
            .write_error
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .is_none();
        let vent = Message::Step(Step {
            pressure_cmd_kpa: Pressures::zeros(self.channels),
        });
        if let (true, Some(tx), Ok(line)) = (input_open, self.to_plant.as_ref(), vent.to_line()) {
            self.vented = tx.send(line).is_ok();
        }
        self.vented
    }

    /// Why the plant's output ended: exit status (waiting briefly for it) and stderr.
    fn gone(&mut self, what: &str) -> PlantError {
        let exit = match wait_timeout(&mut self.child, Duration::from_millis(500)) {
            Some(status) => format!("plant exited with {}", describe(status)),
            None => "plant closed its output (still running)".to_string(),
        };
        let stderr = self.stderr.summary(Duration::from_millis(200));
        PlantError::disconnected(format!("{exit} {what}{stderr}"))
    }

    fn send(&mut self, msg: &Message, what: &str) -> Result<(), PlantError> {
        let line = msg.to_line().map_err(PlantError::protocol)?;
        let sent = self
            .to_plant
            .as_ref()
            .is_some_and(|tx| tx.send(line).is_ok());
        if sent {
            return Ok(());
        }
        let cause = self
            .write_error
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
            .unwrap_or_else(|| "its input is closed".into());
        Err(PlantError::disconnected_by(
            format!("could not write to the plant ({cause})"),
            self.gone(what),
        ))
    }

    /// The next non-blank line of the plant's output and its number, within `timeout`.
    /// `what` completes "plant exited with status 1 …" ("before answering step 3").
    fn next_line(&mut self, timeout: Duration, what: &str) -> Result<(usize, String), PlantError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let event = match self.lines.recv_timeout(left) {
                Ok(event) => event,
                Err(RecvTimeoutError::Timeout) => {
                    // The caller puts what it waited for in front of the stderr tail.
                    return Err(PlantError::Timeout {
                        seconds: timeout.as_secs_f64(),
                        context: self.stderr.summary(Duration::ZERO),
                    });
                }
                Err(RecvTimeoutError::Disconnected) => return Err(self.gone(what)),
            };
            self.line_no += 1;
            let problem = match event {
                Event::Line(line) if line.trim().is_empty() => continue,
                Event::Line(line) => return Ok((self.line_no, line)),
                Event::NotUtf8(line) => (Problem::NotUtf8, line),
                Event::TooLong(start) => (Problem::TooLong(MAX_LINE_BYTES), start),
                Event::Error(e) => {
                    return Err(PlantError::disconnected_by(
                        format!("could not read the plant's output {what}"),
                        e,
                    ));
                }
            };
            let e = ProtocolError::new(Origin::PlantOutput, self.line_no, &problem.1, problem.0);
            return Err(PlantError::protocol(e));
        }
    }

    /// Kills the plant's process group (the `sh` and everything it started), then reaps
    /// the `sh`.
    fn kill(&mut self) {
        #[cfg(unix)]
        {
            // No libc here (and no unsafe): the shell's `kill` reaches a process group.
            let group = format!("kill -s KILL -- -{}", self.child.id());
            let _ = Command::new("sh")
                .args(["-c", &group])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status();
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    fn shutdown(&mut self) -> Result<(), PlantError> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        // Dropping `tx` (at the end of this `if`) makes the writer close the plant's stdin
        // after the stop line.
        if let Some(tx) = self.to_plant.take()
            && let Ok(line) = Message::Stop.to_line()
        {
            let _ = tx.send(line);
        }
        let timeout = self.config.stop_timeout;
        let result = match wait_timeout(&mut self.child, timeout) {
            Some(status) if status.success() => Ok(()),
            Some(status) => Err(PlantError::disconnected(format!(
                "plant exited with {} after stop{}",
                describe(status),
                self.stderr.summary(Duration::from_millis(200))
            ))),
            None => {
                self.kill();
                Err(PlantError::Timeout {
                    seconds: timeout.as_secs_f64(),
                    context: "waiting for the plant to exit after stop; it was killed".into(),
                })
            }
        };
        // A plant that already failed was reported then; its exit is no news.
        if self.failed.is_some() {
            Ok(())
        } else {
            result
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// A plant that is another process speaking the JSON-lines protocol on stdin/stdout.
///
/// ```no_run
/// use softctl_core::{Plant, PressureCommand};
/// use softctl_hw::{ExecConfig, ExecPlant};
/// let mut plant = ExecPlant::spawn("python3 my_plant.py", ExecConfig::default())?;
/// let m = plant.step(PressureCommand::checked([50.0, 0.0, 0.0], plant.p_max())?)?;
/// println!("t = {} s, tip = {:?} mm", m.t, m.tip);
/// plant.stop()?;
/// # Ok::<(), softctl_core::PlantError>(())
/// ```
#[derive(Debug)]
pub struct ExecPlant {
    session: Session,
    hello: Hello,
    info: PlantInfo,
    /// Steps answered so far.
    steps: usize,
    /// Time of the last measurement (or of the hello), s.
    last_t: f64,
}

impl ExecPlant {
    /// Starts `sh -c command` and reads and checks its hello.
    ///
    /// The hello must arrive within `config.hello_timeout`, announce `channels` (1 to 8,
    /// as many as its `pressure_kpa`) and a
    /// `dt` equal to `config.expected_dt` (within `config.dt_tolerance`). The plant's
    /// `p_max_kpa` is clamped to `config.p_max_limit`. On any error the process is stopped
    /// (then killed).
    pub fn spawn(command: &str, config: ExecConfig) -> Result<Self, PlantError> {
        let mut session = Session::start(command, config)?;
        let hello = Self::read_hello(&mut session).map_err(|e| session.fail(e))?;
        session.channels = hello.pressure_kpa.channels();
        let config = &session.config;
        let info = PlantInfo {
            dt: hello.dt,
            p_max: hello.p_max_kpa.min(config.p_max_limit),
            initial: hello.initial(),
            description: format!("exec: {command}"),
        };
        Ok(ExecPlant {
            last_t: hello.t,
            session,
            hello,
            info,
            steps: 0,
        })
    }

    fn read_hello(session: &mut Session) -> Result<Hello, PlantError> {
        let timeout = session.config.hello_timeout;
        let (line_no, line) = session
            .next_line(timeout, "before sending its hello")
            .map_err(|e| match e {
                PlantError::Timeout { seconds, context } => PlantError::Timeout {
                    seconds,
                    context: format!("waiting for its hello{context}"),
                },
                e => e,
            })?;
        let protocol = |e: ProtocolError| PlantError::protocol(e.with_context(" (hello)"));
        let hello = expect_hello(line_no, &line).map_err(protocol)?;
        if let Some(expected) = session.config.expected_dt {
            let tolerance = session.config.dt_tolerance;
            if (hello.dt - expected).abs() > tolerance {
                let problem = Problem::DtMismatch {
                    got: hello.dt,
                    expected,
                    tolerance,
                };
                return Err(protocol(ProtocolError::new(
                    Origin::PlantOutput,
                    line_no,
                    &line,
                    problem,
                )));
            }
        }
        Ok(hello)
    }

    /// The hello the plant sent (its `name`, the limit it announced before clamping, …).
    pub fn hello(&self) -> &Hello {
        &self.hello
    }

    /// The command line the plant runs.
    pub fn command(&self) -> &str {
        &self.session.command
    }

    /// The operating-system process id of the plant (`sh`, or the command it `exec`s).
    pub fn id(&self) -> u32 {
        self.session.child.id()
    }

    /// Steps answered so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    fn exchange(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        let step = self.steps + 1;
        let what = format!("before answering step {step}");
        if command.channels() != self.info.channels() {
            return Err(PlantError::WrongChannels {
                expected: self.info.channels().get(),
                found: command.channels().get(),
            });
        }
        let msg = Message::Step(Step {
            pressure_cmd_kpa: command.pressures(),
        });
        self.session.send(&msg, &what)?;
        let timeout = self.session.config.step_timeout;
        let (line_no, line) = self
            .session
            .next_line(timeout, &what)
            .map_err(|e| match e {
                PlantError::Timeout { seconds, context } => PlantError::Timeout {
                    seconds,
                    context: format!("waiting for the answer to step {step}{context}"),
                },
                e => e,
            })?;
        let in_step = |e: ProtocolError| {
            PlantError::protocol(e.with_context(format!(" (answer to step {step})")))
        };
        let m = expect_measurement(line_no, &line, self.last_t, self.info.dt).map_err(in_step)?;
        m.check_channels(self.info.channels().get())
            .map_err(|p| in_step(ProtocolError::new(Origin::PlantOutput, line_no, &line, p)))?;
        self.steps = step;
        self.last_t = m.t;
        Ok(m.to_measurement())
    }
}

impl Plant for ExecPlant {
    fn info(&self) -> &PlantInfo {
        &self.info
    }

    /// Sends `command` and returns the plant's validated answer.
    ///
    /// A command above the plant's `p_max` is refused with
    /// [`PlantError::CommandOutOfRange`] before anything is sent (the session stays usable).
    /// Every other error (timeout, protocol violation, the process ending) makes the plant
    /// unusable; later steps fail at once with a [`PlantError::Disconnected`] quoting it.
    /// The first [`PressureCommand::zero`] after such an error is still written to the
    /// plant if its input is open (best effort, without waiting for an answer: a vent the
    /// plant may act on before the `stop`), and fails all the same; any other command is
    /// never written.
    fn step(&mut self, command: PressureCommand) -> Result<Measurement, PlantError> {
        if self.session.failed.is_some() {
            // the vent still goes out (best effort); nothing else does
            let vented = command.kpa().iter().all(|p| *p == 0.0)
                && !self.session.finished
                && self.session.vent_after_failure();
            let first = self.session.failed.as_deref().unwrap_or_default();
            let note = if vented { " (a vent was sent)" } else { "" };
            return Err(PlantError::disconnected(format!(
                "exec plant unusable after an earlier error: {first}{note}"
            )));
        }
        if self.session.finished {
            return Err(PlantError::disconnected("exec plant was stopped"));
        }
        let p_max = self.info.p_max;
        if let Some((i, &value)) = command.kpa().iter().enumerate().find(|&(_, &v)| v > p_max) {
            return Err(PlantError::CommandOutOfRange {
                channel: i + 1,
                value,
                p_max,
            });
        }
        self.exchange(command).map_err(|e| self.session.fail(e))
    }

    /// Sends `{"type":"stop"}`, closes the plant's input and waits up to
    /// `config.stop_timeout` for it to exit, then kills it. Safe to call twice.
    ///
    /// The process is gone afterwards in every case. The result is an error if the plant
    /// had to be killed or exited with a non-zero status (unless an earlier error already
    /// ended the session).
    fn stop(&mut self) -> Result<(), PlantError> {
        self.session.shutdown()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stderr_flood_without_newline_keeps_only_the_last_64_kib() {
        // 50 MB and no newline, then the plant's last words
        let mut child = Command::new("sh")
            .args([
                "-c",
                "head -c 50000000 /dev/zero | tr '\\0' x >&2; printf ' last words' >&2",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let tail = Arc::new(StderrTail::default());
        read_stderr(child.stderr.take().unwrap(), Arc::clone(&tail));
        assert!(child.wait().unwrap().success());
        let (held, total) = tail.sizes();
        assert_eq!(total, 50_000_000 + 11, "every byte was read");
        assert_eq!(held, STDERR_TAIL_BYTES, "the buffer stays bounded");
        let summary = tail.summary(Duration::ZERO);
        assert!(
            summary.starts_with("; its stderr ended with: …xxx"),
            "{summary}"
        );
        assert!(summary.ends_with("xxx last words"), "{summary}");
        assert_eq!(summary.chars().count(), 25 + 1 + STDERR_LINE_CHARS);
    }

    #[test]
    fn the_tail_summary_is_one_line_of_the_last_lines() {
        let tail = StderrTail::default();
        for i in 1..=30 {
            tail.push(format!("line {i}\r\n").as_bytes());
        }
        tail.push(b"\n\n  \nprogress 10%\rprogress 20%\x1b[0m\n");
        tail.close();
        let s = tail.summary(Duration::ZERO);
        assert!(!s.contains(['\n', '\r', '\x1b']), "{s}");
        assert!(
            s.starts_with("; its stderr ended with: line 12 | line 13"),
            "{s}"
        );
        assert!(
            s.ends_with("line 30 | progress 10% progress 20% [0m"),
            "{s}"
        );
        assert_eq!(StderrTail::default().summary(Duration::ZERO), "");
    }
}
