//! The live page in a real headless Chromium (Debian's `chromium` package), driven over the
//! Chrome DevTools Protocol: the page loads, the state stream updates, a synthetic mouse
//! drag moves the reference, a bad message gets an error reply and the stream goes on, and
//! an obstacle placed near the tip changes the projected reference. A screenshot is kept as
//! `target/artifacts/live.png` (and copied to `docs/figures/live.png` when
//! `SOFTCTL_UPDATE_SCREENSHOT=1`).
//!
//! Chromium is installed with `apt-get install -y chromium` when `/usr/bin/chromium` is
//! missing and the test runs as root; otherwise the test fails, naming what to install.
//! Why CDP over a raw WebSocket and not chromedriver or playwright: the WebSocket client
//! (tungstenite) is already in the dependency tree through axum, so the test needs no
//! driver binary whose version must match the browser's, no node_modules, and no network
//! beyond the one Debian package.

mod common;

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use base64::Engine as _;
use serde_json::{Value, json};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

const CHROMIUM: &str = "/usr/bin/chromium";

/// Kills a child process it owns when dropped.
struct Owned(Child);

impl Drop for Owned {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn ensure_chromium() {
    if std::path::Path::new(CHROMIUM).exists() {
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
        std::path::Path::new(CHROMIUM).exists(),
        "apt-get installed chromium but {CHROMIUM} is not there"
    );
}

/// Lines of `reader` on a channel, read by a thread.
fn lines<R: std::io::Read + Send + 'static>(reader: R) -> mpsc::Receiver<String> {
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
fn wait_line(rx: &mpsc::Receiver<String>, needle: &str, timeout: Duration, what: &str) -> String {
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
struct Cdp {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    session: Option<String>,
    next: u64,
}

impl Cdp {
    fn connect(url: &str) -> Self {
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
    fn call(&mut self, method: &str, params: Value) -> Value {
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
    fn eval(&mut self, expr: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": expr, "returnByValue": true, "awaitPromise": true}),
        );
        assert!(r.get("exceptionDetails").is_none(), "`{expr}` threw: {r}");
        r["result"]["value"].clone()
    }

    fn mouse(&mut self, kind: &str, x: f64, y: f64) {
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": if kind == "mouseReleased" { 0 } else { 1 }, "clickCount": 1}),
        );
    }

    /// Polls `expr` until it is true, at most `timeout`.
    fn wait_for(&mut self, expr: &str, timeout: Duration) {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if self.eval(expr) == json!(true) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!("`{expr}` did not hold within {timeout:?}");
    }
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("not a point: {v}"));
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn artifacts_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target"));
    target.join("artifacts")
}

#[test]
fn live_page_streams_drags_and_avoids_an_obstacle_in_chromium() {
    ensure_chromium();
    let scratch = common::Scratch::new("live-chromium");
    // the server: simulator, model identified at start-up, any free port
    let mut server = common::softctl(["serve", "--port", "0", "--identify-seconds", "150"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot start softctl serve");
    let out = lines(server.stdout.take().unwrap());
    let _err = lines(server.stderr.take().unwrap());
    let server = Owned(server);
    let line = wait_line(&out, "http://", Duration::from_secs(60), "softctl serve");
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap()
        .to_string();
    // the browser
    let mut chrome = Command::new(CHROMIUM)
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--remote-debugging-port=0",
            "--window-size=1400,1000",
        ])
        .arg(format!(
            "--user-data-dir={}",
            scratch.join("profile").display()
        ))
        .arg("about:blank")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot start chromium");
    let chrome_err = lines(chrome.stderr.take().unwrap());
    let _chrome = Owned(chrome);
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
        json!({"width": 1400, "height": 1000, "deviceScaleFactor": 1, "mobile": false}),
    );
    cdp.call("Page.enable", json!({}));
    cdp.call("Page.navigate", json!({"url": url}));

    // 1. the page loads and the stream updates
    cdp.wait_for(
        "!!(window.softctl && softctl.hello && softctl.frames > 5)",
        Duration::from_secs(20),
    );
    let (f0, t0) = (
        cdp.eval("softctl.frames").as_f64().unwrap(),
        cdp.eval("softctl.last.t").as_f64().unwrap(),
    );
    std::thread::sleep(Duration::from_secs(1));
    let (f1, t1) = (
        cdp.eval("softctl.frames").as_f64().unwrap(),
        cdp.eval("softctl.last.t").as_f64().unwrap(),
    );
    // 50 Hz: about 50 frames and 1 s of plant time per second (generous bounds for a
    // loaded machine and a headless browser)
    // (bounds wide enough for a 2-core CI machine running other tests beside it; the
    // jitter itself is measured by `track --realtime`, not asserted here)
    assert!(f1 - f0 > 10.0, "only {} frames in 1 s", f1 - f0);
    assert!(
        (0.3..2.0).contains(&(t1 - t0)),
        "plant time advanced {} s in 1 s",
        t1 - t0
    );
    assert_eq!(cdp.eval("softctl.last.source"), json!("marker"));

    // 2. a synthetic drag of the marker in the top view moves the reference
    let before = vec3(&cdp.eval("softctl.last.reference"));
    let goal = [before[0] + 30.0, before[1] + 20.0, before[2]];
    let from = cdp.eval(&format!("softctl.screenOf('top', {before:?})"));
    let to = cdp.eval(&format!("softctl.screenOf('top', {goal:?})"));
    let (x0, y0) = (from["x"].as_f64().unwrap(), from["y"].as_f64().unwrap());
    let (x1, y1) = (to["x"].as_f64().unwrap(), to["y"].as_f64().unwrap());
    cdp.mouse("mousePressed", x0, y0);
    for i in 1..=10 {
        let s = i as f64 / 10.0;
        cdp.mouse("mouseMoved", x0 + s * (x1 - x0), y0 + s * (y1 - y0));
        std::thread::sleep(Duration::from_millis(30));
    }
    cdp.mouse("mouseReleased", x1, y1);
    let check = format!(
        "Math.hypot(softctl.last.reference[0] - {}, softctl.last.reference[1] - {}) < 2.0",
        goal[0], goal[1]
    );
    cdp.wait_for(&check, Duration::from_secs(5));
    let dragged = vec3(&cdp.eval("softctl.last.reference"));
    assert!(dist(dragged, before) > 30.0, "{before:?} → {dragged:?}");
    // the tip follows the dragged marker
    cdp.wait_for(
        &format!(
            "!!softctl.last.tip && Math.hypot(softctl.last.tip[0] - {}, softctl.last.tip[1] - {}) < 6.0",
            goal[0], goal[1]
        ),
        Duration::from_secs(10),
    );

    // 3. a bad message gets an error reply, the stream goes on
    cdp.eval(r#"softctl.ws.send('{"type":"marker","x":"oops","y":0,"z":0}'), true"#);
    cdp.wait_for(
        "document.getElementById('msg').textContent.startsWith('server:')",
        Duration::from_secs(5),
    );
    let f2 = cdp.eval("softctl.frames").as_f64().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    assert!(cdp.eval("softctl.frames").as_f64().unwrap() > f2 + 10.0);

    // 4. an obstacle near the tip (the page's button: 40 mm from the tip along X_A)
    //    changes the projected reference
    assert!(cdp.eval("softctl.last.obstacle") == Value::Null);
    let no_obstacle = vec3(&cdp.eval("softctl.last.projected"));
    let button = cdp.eval(
        "(() => { const r = document.getElementById('place').getBoundingClientRect(); return {x: r.left + r.width / 2, y: r.top + r.height / 2}; })()",
    );
    let (bx, by) = (button["x"].as_f64().unwrap(), button["y"].as_f64().unwrap());
    cdp.mouse("mousePressed", bx, by);
    cdp.mouse("mouseReleased", bx, by);
    cdp.wait_for(
        "!!softctl.last.obstacle && softctl.last.w > 0.3",
        Duration::from_secs(5),
    );
    std::thread::sleep(Duration::from_millis(500));
    let state = cdp.eval("softctl.last");
    let projected = vec3(&state["projected"]);
    let reference = vec3(&state["reference"]);
    let obstacle = vec3(&state["obstacle"]);
    assert!(
        dist(projected, reference) > 5.0,
        "projected {projected:?} stayed at the reference {reference:?} with an obstacle at {obstacle:?}"
    );
    assert!(dist(projected, no_obstacle) > 5.0);
    // L is null in a state whose tip is a marker dropout: wait for a measured one
    cdp.wait_for(
        "softctl.last.L !== null && softctl.last.L < 100",
        Duration::from_secs(5),
    );

    // 5. the screenshot, once the error line of step 3 has cleared (3 s)
    cdp.wait_for(
        "document.getElementById('msg').textContent === ''",
        Duration::from_secs(6),
    );
    std::thread::sleep(Duration::from_millis(500));
    let shot = cdp.call("Page.captureScreenshot", json!({"format": "png"}));
    let png = base64::engine::general_purpose::STANDARD
        .decode(shot["data"].as_str().unwrap())
        .unwrap();
    assert!(png.starts_with(b"\x89PNG"));
    let dir = artifacts_dir();
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("live.png"), &png).unwrap();
    if std::env::var_os("SOFTCTL_UPDATE_SCREENSHOT").is_some_and(|v| v == "1") {
        let docs = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../docs/figures/live.png");
        std::fs::write(docs, &png).unwrap();
    }
    eprintln!("screenshot: {}", dir.join("live.png").display());
    drop(cdp);
    drop(server);
}
