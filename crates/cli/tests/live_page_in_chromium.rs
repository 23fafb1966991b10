//! The live page in a real headless Chromium (Debian's `chromium` package), driven over the
//! Chrome DevTools Protocol: the page loads, the state stream updates, a synthetic mouse
//! drag moves the reference, a bad message gets an error reply and the stream goes on, and
//! an obstacle placed near the tip changes the projected reference. A screenshot is kept as
//! `target/artifacts/live.png` (and copied to `docs/figures/live.png` when
//! `SOFTCTL_UPDATE_SCREENSHOT=1`).
//!
//! Chromium and the DevTools session: `common/chromium.rs`.
#![allow(clippy::float_cmp)] // a vented command is exactly 0 kPa

#[path = "common/chromium.rs"]
mod chromium;
mod common;

use std::path::PathBuf;
use std::process::Stdio;
use std::time::Duration;

use chromium::{Owned, artifacts_dir, lines, wait_line};
use serde_json::{Value, json};

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("not a point: {v}"));
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn live_page_streams_drags_and_avoids_an_obstacle_in_chromium() {
    let scratch = common::Scratch::new("live-chromium");
    // the server: simulator, model identified at start-up, any free port
    let log_dir = scratch.join("serve-run");
    let mut server = common::softctl(["serve", "--port", "0", "--identify-seconds", "150"])
        .arg("--out")
        .arg(&log_dir)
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
    let (_chrome, mut cdp) = chromium::launch(&scratch.join("profile"), 1400, 1000);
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
    // the loop starts vented and idle: nothing is commanded until the page says start
    assert_eq!(cdp.eval("softctl.last.running"), json!(false));
    #[allow(clippy::float_cmp)] // a vented loop commands exactly 0 kPa
    {
        assert_eq!(
            vec3(&cdp.eval("softctl.last.pressure")),
            [0.0; 3],
            "pressure commanded before start"
        );
    }
    cdp.eval("document.getElementById('start').click(), true");
    cdp.wait_for("softctl.last.running === true", Duration::from_secs(5));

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
    // a frame with a tip measurement: L is null in the ~1.4 % of frames the simulated
    // motion capture drops
    let state = cdp.eval(
        "(async () => { for (let i = 0; i < 100; i++) { const s = softctl.last; if (s.L !== null && s.tip) return s; await new Promise(r => setTimeout(r, 20)); } return softctl.last; })()",
    );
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
    let png = cdp.screenshot(false);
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
