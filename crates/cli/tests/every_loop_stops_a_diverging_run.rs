//! Every way of running the loop has the same guard: gains the model predicts unstable, run
//! anyway with `--allow-unstable`, are stopped and vented on the wall clock with an
//! obstacle (`track --realtime --obstacle`) and in the live view (`serve`), as in a batch
//! run (tests/track_trips_safely.rs).

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;
use tungstenite::Message;
use tungstenite::stream::MaybeTlsStream;

struct Owned(Child);

impl Drop for Owned {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn model(dir: &common::Scratch) -> String {
    let data = dir.join("d.csv");
    let model = dir.join("m.json");
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
    assert!(
        common::run(["collect", "--seconds", "150", "--out", d, "--quiet"])
            .status
            .success()
    );
    let out = common::run(["identify", "--data", d, "--out", m, "--holdout", "0"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    m.to_string()
}

#[test]
fn realtime_with_an_obstacle_stops_unstable_gains() {
    let dir = common::Scratch::new("diverge-realtime");
    let m = model(&dir);
    // an obstacle that stays far away: the layer is there, the reference is nominal
    let obstacle = dir.join("o.csv");
    std::fs::write(&obstacle, "t,x,y,z\n0,500,500,500\n100,500,500,500\n").unwrap();
    let run = dir.join("run");
    let started = Instant::now();
    let out = common::run([
        "track",
        "--model",
        &m,
        "--trajectory",
        "circle",
        "--realtime",
        "--obstacle",
        obstacle.to_str().unwrap(),
        "--kp",
        "10",
        "--ki",
        "1",
        "--allow-unstable",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let line = common::assert_one_error_line(&err, &["safety trip", "vented"]);
    assert!(
        line.contains("oscillation") || line.contains("divergence"),
        "{line}"
    );
    // the circle lasts over a minute: the guard stopped it within seconds
    assert!(started.elapsed() < Duration::from_secs(30));
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    let last: Vec<&str> = log.lines().last().unwrap().split(',').collect();
    assert!(last[19].starts_with("trip:"), "{last:?}");
    assert_eq!(&last[13..16], &["0.000", "0.000", "0.000"]);
    // the obstacle columns are there: the same log as every guided run
    assert_eq!(last.len(), 28);
}

#[test]
fn the_live_view_stops_unstable_gains() {
    let dir = common::Scratch::new("diverge-serve");
    let m = model(&dir);
    let mut server = common::softctl([
        "serve",
        "--port",
        "0",
        "--model",
        &m,
        "--kp",
        "10",
        "--ki",
        "1",
        "--allow-unstable",
        "--out",
    ])
    .arg(dir.join("serve-run"))
    .stdout(Stdio::piped())
    .stderr(Stdio::null())
    .spawn()
    .expect("start softctl serve");
    let stdout = server.stdout.take().unwrap();
    let _server = Owned(server);
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    let line = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("serve printed no address");
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .expect("address")
        .trim_end_matches('/')
        .to_string();
    let ws_url = format!("{}/ws", url.replacen("http://", "ws://", 1));
    let (mut ws, _) = tungstenite::connect(ws_url).expect("connect /ws");
    if let MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    fn next(ws: &mut tungstenite::WebSocket<MaybeTlsStream<std::net::TcpStream>>) -> Value {
        loop {
            if let Message::Text(t) = ws.read().expect("read") {
                return serde_json::from_str::<Value>(t.as_str()).unwrap();
            }
        }
    }
    assert_eq!(next(&mut ws)["type"], "hello");
    // the circle, then start: the unstable loop oscillates until the guard vents it
    ws.send(Message::Text(
        r#"{"type":"trajectory","name":"circle"}"#.into(),
    ))
    .unwrap();
    ws.send(Message::Text(r#"{"type":"start"}"#.into()))
        .unwrap();
    let end = Instant::now() + Duration::from_secs(40);
    let mut ran = false;
    let stopped = loop {
        assert!(Instant::now() < end, "no trip within 40 s");
        let v = next(&mut ws);
        if v["type"] != "state" {
            continue;
        }
        ran |= v["running"] == true;
        if ran && v["running"] == false {
            break v;
        }
    };
    let trip = stopped["trip"].as_str().unwrap_or("");
    assert!(
        trip.contains("oscillation") || trip.contains("divergence"),
        "{stopped}"
    );
    // vented from then on
    let after = next(&mut ws);
    assert_eq!(
        after["pressure"],
        serde_json::json!([0.0, 0.0, 0.0]),
        "{after}"
    );
    let log = std::fs::read_to_string(dir.join("serve-run").join("log.csv")).unwrap();
    assert!(
        log.lines().any(|l| l.contains(",trip:")),
        "no trip row in the log"
    );
}
