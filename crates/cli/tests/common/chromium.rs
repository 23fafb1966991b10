//! Headless Chromium (Debian's `chromium` package) driven over the Chrome DevTools
//! Protocol on a raw WebSocket, for the browser tests (`live_page_in_chromium.rs`,
//! `report_in_chromium.rs`). Include it with `#[path = "common/chromium.rs"] mod chromium;`.
//!
//! Chromium is installed with `apt-get install -y chromium` when `/usr/bin/chromium` is
//! missing and the test runs as root; otherwise the test fails, naming what to install.
//! Why CDP over a raw WebSocket and not chromedriver or playwright: the WebSocket client
//! (tungstenite) is already in the dependency tree through axum, so the tests need no
//! driver binary whose version must match the browser's, no node_modules, and no network
//! beyond the one Debian package.

// Each browser test uses its own subset.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use base64::Engine as _;
use serde_json::{Value, json};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// Where Debian installs the browser.
pub const CHROMIUM: &str = "/usr/bin/chromium";

/// Kills a child process it owns when dropped.
pub struct Owned(pub Child);

impl Drop for Owned {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Makes sure `/usr/bin/chromium` exists, installing Debian's package when root.
pub fn ensure_chromium() {
    if Path::new(CHROMIUM).exists() {
        return;
    }
    let root = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false);
    assert!(
        root,
        "{CHROMIUM} is missing and this test is not running as root: install Debian's `chromium` package (apt-get install -y chromium) and rerun"
    );
    let install = || {
        Command::new("apt-get")
            .args(["install", "-y", "-q", "chromium"])
            .env("DEBIAN_FRONTEND", "noninteractive")
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    if !install() {
        let _ = Command::new("apt-get").args(["update", "-q"]).status();
        assert!(install(), "apt-get install -y chromium failed");
    }
    assert!(
        Path::new(CHROMIUM).exists(),
        "apt-get installed chromium but {CHROMIUM} is not there"
    );
}

/// Lines of `reader` on a channel, read by a thread.
pub fn lines<R: std::io::Read + Send + 'static>(reader: R) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(reader).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// The first line of `rx` containing `needle`, within `timeout`.
pub fn wait_line(
    rx: &mpsc::Receiver<String>,
    needle: &str,
    timeout: Duration,
    what: &str,
) -> String {
    let end = Instant::now() + timeout;
    let mut seen = Vec::new();
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        match rx.recv_timeout(left) {
            Ok(l) if l.contains(needle) => return l,
            Ok(l) => seen.push(l),
            Err(_) => break,
        }
    }
    panic!(
        "{what}: no line with `{needle}` within {timeout:?}; saw:\n{}",
        seen.join("\n")
    );
}

/// A DevTools session on one page target.
pub struct Cdp {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    /// The flattened session of the page target, once attached.
    pub session: Option<String>,
    next: u64,
}

impl Cdp {
    /// Connects to the browser's DevTools WebSocket `url`.
    pub fn connect(url: &str) -> Self {
        let (ws, _) = tungstenite::connect(url).expect("cannot connect to Chromium's DevTools");
        if let MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        }
        Self {
            ws,
            session: None,
            next: 1,
        }
    }

    /// Sends `method` and returns its `result`, skipping events; panics on an error reply.
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next;
        self.next += 1;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = &self.session {
            msg["sessionId"] = json!(s);
        }
        self.ws
            .send(Message::Text(msg.to_string().into()))
            .expect("DevTools send");
        let end = Instant::now() + Duration::from_secs(20);
        while Instant::now() < end {
            let m = self.ws.read().expect("DevTools read");
            let Message::Text(t) = m else { continue };
            let v: Value = serde_json::from_str(t.as_str()).expect("DevTools sent non-JSON");
            if v["id"] == json!(id) {
                assert!(v.get("error").is_none(), "{method} failed: {v}");
                return v["result"].clone();
            }
        }
        panic!("{method}: no answer within 20 s");
    }

    /// Evaluates `expr` in the page and returns its value (JSON-serialisable).
    pub fn eval(&mut self, expr: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": expr, "returnByValue": true, "awaitPromise": true}),
        );
        assert!(r.get("exceptionDetails").is_none(), "`{expr}` threw: {r}");
        r["result"]["value"].clone()
    }

    /// A left-button mouse event of `kind` at (x, y) CSS pixels.
    pub fn mouse(&mut self, kind: &str, x: f64, y: f64) {
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": if kind == "mouseReleased" { 0 } else { 1 }, "clickCount": 1}),
        );
    }

    /// Polls `expr` until it is true, at most `timeout`.
    pub fn wait_for(&mut self, expr: &str, timeout: Duration) {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if self.eval(expr) == json!(true) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!("`{expr}` did not hold within {timeout:?}");
    }

    /// A PNG screenshot of the viewport (`full_page`: of the whole page).
    pub fn screenshot(&mut self, full_page: bool) -> Vec<u8> {
        let shot = self.call(
            "Page.captureScreenshot",
            json!({"format": "png", "captureBeyondViewport": full_page}),
        );
        let png = base64::engine::general_purpose::STANDARD
            .decode(shot["data"].as_str().unwrap())
            .unwrap();
        assert!(png.starts_with(b"\x89PNG"));
        png
    }
}

/// A headless Chromium with a profile in `profile_dir` and one blank page of
/// `width` × `height` CSS pixels, attached; drop the [`Owned`] to end the browser.
pub fn launch(profile_dir: &Path, width: u32, height: u32) -> (Owned, Cdp) {
    ensure_chromium();
    let mut chrome = Command::new(CHROMIUM)
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--remote-debugging-port=0",
            &format!("--window-size={width},{height}"),
        ])
        .arg(format!("--user-data-dir={}", profile_dir.display()))
        .arg("about:blank")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot start chromium");
    let chrome_err = lines(chrome.stderr.take().unwrap());
    let chrome = Owned(chrome);
    let line = wait_line(
        &chrome_err,
        "DevTools listening on",
        Duration::from_secs(30),
        "chromium",
    );
    let devtools = line.split_whitespace().last().unwrap().to_string();
    let mut cdp = Cdp::connect(&devtools);
    let target = cdp.call("Target.createTarget", json!({"url": "about:blank"}));
    let attached = cdp.call(
        "Target.attachToTarget",
        json!({"targetId": target["targetId"], "flatten": true}),
    );
    cdp.session = Some(attached["sessionId"].as_str().unwrap().to_string());
    cdp.call(
        "Emulation.setDeviceMetricsOverride",
        json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}),
    );
    cdp.call("Page.enable", json!({}));
    (chrome, cdp)
}

/// `target/artifacts` (under `CARGO_TARGET_DIR` when set), where tests keep screenshots.
pub fn artifacts_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target"));
    target.join("artifacts")
}
