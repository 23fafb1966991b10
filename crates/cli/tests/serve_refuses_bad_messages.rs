//! `softctl serve` over a plain WebSocket client: the hello and the 50 Hz state stream,
//! commands that act (marker, obstacle, trajectory, stop/start), and bad input — malformed,
//! oversized, binary, too fast — answered with an error while the stream and the server go
//! on. A message beyond the WebSocket layer's limit closes that connection only.

mod common;

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

struct Owned(Child);

impl Drop for Owned {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

type Ws = WebSocket<MaybeTlsStream<TcpStream>>;

fn connect(addr: &str) -> (Ws, Value) {
    let (mut ws, _) = tungstenite::connect(format!("ws://{addr}/ws")).expect("connect /ws");
    if let MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    let hello = next_json(&mut ws);
    assert_eq!(hello["type"], "hello", "{hello}");
    (ws, hello)
}

fn next_json(ws: &mut Ws) -> Value {
    loop {
        match ws.read().expect("read") {
            Message::Text(t) => return serde_json::from_str(t.as_str()).expect("JSON"),
            _ => continue,
        }
    }
}

/// The next message of type `kind` within `timeout`.
fn next_of(ws: &mut Ws, kind: &str, timeout: Duration) -> Value {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        let v = next_json(ws);
        if v["type"] == kind {
            return v;
        }
    }
    panic!("no `{kind}` message within {timeout:?}");
}

/// The first state satisfying `ok` within `timeout`.
fn state_until(ws: &mut Ws, timeout: Duration, ok: impl Fn(&Value) -> bool) -> Value {
    let end = Instant::now() + timeout;
    let mut last = Value::Null;
    while Instant::now() < end {
        let v = next_json(ws);
        if v["type"] == "state" {
            if ok(&v) {
                return v;
            }
            last = v;
        }
    }
    panic!("no state as expected within {timeout:?}; last {last}");
}

fn send(ws: &mut Ws, text: &str) {
    ws.send(Message::Text(text.into())).expect("send");
}

#[test]
fn serve_streams_acts_on_commands_and_refuses_bad_messages() {
    let scratch = common::Scratch::new("serve-messages");
    let mut server = common::softctl(["serve", "--port", "0", "--identify-seconds", "150"])
        .arg("--out")
        .arg(scratch.join("serve-run"))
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
    let addr = line
        .split("http://")
        .nth(1)
        .and_then(|r| r.split('/').next())
        .expect("address")
        .to_string();

    // the page itself
    let mut http = TcpStream::connect(&addr).unwrap();
    // (with the served address as its Host: any other is refused, see
    // live_view_answers_its_operator_alone.rs)
    std::io::Write::write_all(
        &mut http,
        format!("GET / HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .unwrap();
    let mut page = String::new();
    std::io::Read::read_to_string(&mut http, &mut page).unwrap();
    assert!(
        page.starts_with("HTTP/1.1 200"),
        "{}",
        &page[..40.min(page.len())]
    );
    assert!(page.contains("softctl live"));

    let (mut ws, hello) = connect(&addr);
    assert_eq!(hello["r_in"], 25.0);
    assert_eq!(hello["r_out"], 100.0);
    // 50 Hz: 50 states take about a second
    let t0 = Instant::now();
    let first = next_of(&mut ws, "state", Duration::from_secs(5));
    for _ in 0..49 {
        next_of(&mut ws, "state", Duration::from_secs(5));
    }
    let elapsed = t0.elapsed().as_secs_f64();
    // wide bounds: a loaded CI machine may run late; not 10× off either way
    assert!((0.5..4.0).contains(&elapsed), "50 states in {elapsed} s");
    // the loop starts vented and idle until a page says start
    assert_eq!(first["running"], json!(false), "{first}");
    assert_eq!(first["pressure"], json!([0.0, 0.0, 0.0]), "{first}");
    for key in [
        "t",
        "tip",
        "reference",
        "projected",
        "obstacle",
        "pressure",
        "error",
    ] {
        assert!(first.get(key).is_some(), "state lacks `{key}`: {first}");
    }

    // the marker moves the reference; an unreachable marker is projected
    let m = hello["marker"].as_array().unwrap().clone();
    let (mx, my, mz) = (
        m[0].as_f64().unwrap(),
        m[1].as_f64().unwrap(),
        m[2].as_f64().unwrap(),
    );
    send(
        &mut ws,
        &json!({"type": "marker", "x": mx + 20.0, "y": my, "z": 400.0}).to_string(),
    );
    let s = state_until(&mut ws, Duration::from_secs(3), |v| {
        v["reference"][2].as_f64() == Some(400.0)
    });
    assert!(s["projected"][2].as_f64().unwrap() < 300.0, "{s}");
    // an obstacle near the reference bends the projected reference
    send(
        &mut ws,
        &json!({"type": "marker", "x": mx, "y": my, "z": mz}).to_string(),
    );
    send(
        &mut ws,
        &json!({"type": "obstacle", "x": mx + 30.0, "y": my, "z": mz}).to_string(),
    );
    let s = state_until(&mut ws, Duration::from_secs(3), |v| {
        v["w"].as_f64().unwrap_or(0.0) > 0.2
    });
    assert!(s["L"].as_f64().unwrap() < 100.0);
    send(&mut ws, r#"{"type":"clear_obstacle"}"#);
    state_until(&mut ws, Duration::from_secs(3), |v| v["obstacle"].is_null());
    // a trajectory, stop (vent) and start
    send(&mut ws, r#"{"type":"trajectory","name":"circle"}"#);
    state_until(&mut ws, Duration::from_secs(3), |v| v["source"] == "circle");
    send(&mut ws, r#"{"type":"stop"}"#);
    let s = state_until(&mut ws, Duration::from_secs(3), |v| v["running"] == false);
    assert_eq!(s["pressure"], json!([0.0, 0.0, 0.0]));
    send(&mut ws, r#"{"type":"start"}"#);
    state_until(&mut ws, Duration::from_secs(3), |v| v["running"] == true);

    // bad messages: an error reply each, and the stream goes on
    for bad in [
        "{",
        r#"{"type":"marker","x":1,"y":2}"#,
        r#"{"type":"marker","x":1,"y":2,"z":3,"extra":0}"#,
        r#"{"type":"obstacle","x":1e300,"y":0,"z":0}"#,
        r#"{"type":"stop","now":true}"#,
        r#"{"type":"trajectory","name":"../../etc/passwd"}"#,
        r#"{"type":"self_destruct"}"#,
    ] {
        send(&mut ws, bad);
        let e = next_of(&mut ws, "error", Duration::from_secs(3));
        assert!(e["message"].as_str().unwrap().len() > 5, "{bad}: {e}");
    }
    let big = format!(r#"{{"type":"trajectory","name":"{}"}}"#, "x".repeat(10_000));
    send(&mut ws, &big);
    let e = next_of(&mut ws, "error", Duration::from_secs(3));
    assert!(e["message"].as_str().unwrap().contains("4096"), "{e}");
    ws.send(Message::Binary(vec![1u8, 2, 3].into())).unwrap();
    next_of(&mut ws, "error", Duration::from_secs(3));
    // a flood: the rate limit answers, the loop keeps streaming
    for _ in 0..200 {
        send(
            &mut ws,
            &json!({"type": "marker", "x": mx, "y": my, "z": mz}).to_string(),
        );
    }
    let e = next_of(&mut ws, "error", Duration::from_secs(3));
    assert!(e["message"].as_str().unwrap().contains("rate limit"), "{e}");
    next_of(&mut ws, "state", Duration::from_secs(3));

    // beyond the WebSocket layer's 64 KiB the connection closes; the server lives on
    let huge = "y".repeat(100_000);
    let _ = ws.send(Message::Text(huge.into()));
    let end = Instant::now() + Duration::from_secs(5);
    let mut closed = false;
    while Instant::now() < end {
        match ws.read() {
            Ok(Message::Close(_)) | Err(_) => {
                closed = true;
                break;
            }
            Ok(_) => {}
        }
    }
    assert!(closed, "a 100 kB message did not close the connection");
    let (mut ws2, _) = connect(&addr);
    next_of(&mut ws2, "state", Duration::from_secs(3));
}
