//! `softctl serve` answers the operator's page alone (docs/live.md, "Who may connect"):
//! misbehaving clients over raw TCP and tungstenite — another site's Origin, a foreign
//! Host (DNS rebinding), a missing token on a network bind — get 403 and move nothing; idle,
//! half-open and trickling connections are closed within the idle bound. All traffic goes to
//! the loopback address.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::{Message, WebSocket};

struct Server {
    child: Child,
    /// The URL printed at start.
    url: String,
    /// `127.0.0.1:PORT`.
    addr: String,
    _dir: common::Scratch,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `softctl serve` on the simulator with `extra` arguments, once it prints its address.
fn serve(name: &str, extra: &[&str]) -> Server {
    let dir = common::Scratch::new(name);
    let out = dir.join("run");
    let mut child = common::softctl(
        [
            "serve",
            "--port",
            "0",
            "--identify-seconds",
            "60",
            "--out",
            out.to_str().unwrap(),
        ]
        .iter()
        .chain(extra),
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    let line = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .next()
        .expect("serve printed nothing")
        .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no URL in {line}"))
        .to_string();
    let port = url
        .trim_start_matches("http://")
        .split('/')
        .next()
        .and_then(|a| a.rsplit(':').next())
        .unwrap()
        .to_string();
    Server {
        child,
        url,
        addr: format!("127.0.0.1:{port}"),
        _dir: dir,
    }
}

/// One raw HTTP/1.1 GET of `path` with the given headers; the status code.
fn get(addr: &str, path: &str, headers: &[(&str, &str)]) -> u16 {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut req = format!("GET {path} HTTP/1.1\r\nConnection: close\r\n");
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    let mut text = String::new();
    let _ = s.read_to_string(&mut text);
    text.split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status in {text:?}"))
}

type Ws = WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>;

/// A WebSocket to `url` with the given headers; the HTTP status of a refusal.
fn ws(url: &str, headers: &[(&str, &str)]) -> Result<Ws, u16> {
    let mut req = url.into_client_request().unwrap();
    for (k, v) in headers {
        req.headers_mut().insert(
            tungstenite::http::HeaderName::from_bytes(k.as_bytes()).unwrap(),
            HeaderValue::from_str(v).unwrap(),
        );
    }
    match tungstenite::connect(req) {
        Ok((ws, _)) => Ok(ws),
        Err(tungstenite::Error::Http(r)) => Err(r.status().as_u16()),
        Err(e) => panic!("{url}: {e}"),
    }
}

fn next_state(ws: &mut Ws) -> Value {
    loop {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["type"] == "state" {
                return v;
            }
        }
    }
}

#[test]
fn another_origin_or_host_is_refused_and_obeyed_in_nothing() {
    let s = serve("access-origin", &[]);
    let port = s.addr.rsplit(':').next().unwrap().to_string();
    let own = format!("http://127.0.0.1:{port}");
    let ws_url = format!("ws://{}/ws", s.addr);
    // the operator's page and socket work, with and without the browser's Origin
    assert_eq!(get(&s.addr, "/", &[("Host", &s.addr)]), 200);
    assert_eq!(
        get(&s.addr, "/", &[("Host", &format!("localhost:{port}"))]),
        200
    );
    let mut good = ws(&ws_url, &[("Origin", &own)]).expect("own origin refused");
    let before = next_state(&mut good);
    assert_eq!(before["running"], false, "the loop starts vented and idle");
    // another site's page, a rebound name, a foreign Host, a wrong port: 403, for the page
    // and for the socket
    let evil_host = format!("evil.example:{port}");
    for headers in [
        vec![("Origin", "http://evil.example")],
        vec![("Origin", "null")],
        vec![("Origin", &format!("http://127.0.0.1:{}", 1))],
        vec![("Host", evil_host.as_str())],
        vec![
            ("Host", evil_host.as_str()),
            ("Origin", &format!("http://{evil_host}")),
        ],
    ] {
        let mut with_host = headers.clone();
        if !with_host.iter().any(|(k, _)| *k == "Host") {
            with_host.push(("Host", &s.addr));
        }
        assert_eq!(get(&s.addr, "/", &with_host), 403, "page with {headers:?}");
        match ws(&ws_url, &headers) {
            Err(code) => assert_eq!(code, 403, "socket with {headers:?}"),
            Ok(mut w) => {
                // it must not have been let in: show that its start is obeyed
                let _ = w.send(Message::Text(r#"{"type":"start"}"#.into()));
                panic!("a socket with {headers:?} was accepted");
            }
        }
    }
    // nothing the refused clients tried reached the loop: still idle and vented
    let after = next_state(&mut good);
    assert_eq!(after["running"], false, "{after}");
    assert_eq!(after["pressure"], serde_json::json!([0.0, 0.0, 0.0]));
}

#[test]
fn a_network_bind_needs_the_printed_token() {
    // listening on every interface; the test talks to the loopback address only
    let s = serve("access-token", &["--bind", "0.0.0.0"]);
    let token = s
        .url
        .split("?token=")
        .nth(1)
        .unwrap_or_else(|| panic!("no token in {}", s.url))
        .to_string();
    assert_eq!(token.len(), 32, "{}", s.url);
    let host = [("Host", s.addr.as_str())];
    assert_eq!(get(&s.addr, "/", &host), 403, "the page without the token");
    assert_eq!(get(&s.addr, "/?token=0123", &host), 403, "a wrong token");
    assert_eq!(get(&s.addr, &format!("/?token={token}"), &host), 200);
    assert_eq!(
        ws(&format!("ws://{}/ws", s.addr), &[]).err(),
        Some(403),
        "the socket without the token"
    );
    let mut w = ws(&format!("ws://{}/ws?token={token}", s.addr), &[]).expect("with the token");
    next_state(&mut w);
    // a DNS name is refused even with the token (rebinding): only IP addresses name it
    let port = s.addr.rsplit(':').next().unwrap();
    assert_eq!(
        get(
            &s.addr,
            &format!("/?token={token}"),
            &[("Host", &format!("rebound.example:{port}"))]
        ),
        403
    );
}

/// Whether the server closes `stream` within `bound`, while `tick` runs every 100 ms.
fn closed_within(
    stream: &mut TcpStream,
    bound: Duration,
    mut tick: impl FnMut(&mut TcpStream),
) -> bool {
    stream
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let end = Instant::now() + bound;
    let mut buf = [0u8; 1024];
    while Instant::now() < end {
        match stream.read(&mut buf) {
            Ok(0) => return true,
            Ok(_) => {}
            Err(e)
                if e.kind() == std::io::ErrorKind::WouldBlock
                    || e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(_) => return true,
        }
        tick(stream);
    }
    false
}

#[test]
fn idle_half_open_and_trickling_connections_are_closed() {
    let s = serve("access-idle", &["--idle-timeout", "1"]);
    let bound = Duration::from_secs(4);
    // a connection that sends nothing
    let mut idle = TcpStream::connect(&s.addr).unwrap();
    assert!(
        closed_within(&mut idle, bound, |_| {}),
        "an idle connection stayed open"
    );
    // a request head that never completes, one byte every 100 ms: reading is not progress
    let mut trickle = TcpStream::connect(&s.addr).unwrap();
    let head = b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa";
    let mut sent = 0;
    assert!(
        closed_within(&mut trickle, bound, |s| {
            if sent < head.len() {
                let _ = s.write_all(&head[sent..sent + 1]);
                sent += 1;
            }
        }),
        "a trickling request stayed open"
    );
    // many half-open connections at once (more than are served at a time): all closed
    let t0 = Instant::now();
    let mut many: Vec<TcpStream> = (0..300)
        .map(|_| TcpStream::connect(&s.addr).unwrap())
        .collect();
    for (i, c) in many.iter_mut().enumerate() {
        let left = Duration::from_secs(10).saturating_sub(t0.elapsed());
        assert!(
            closed_within(c, left, |_| {}),
            "half-open connection {i} still open after 10 s"
        );
    }
    // and the operator still gets the page
    assert_eq!(get(&s.addr, "/", &[("Host", &s.addr)]), 200);
    // a WebSocket that is read stays open: the state stream is progress
    let mut w = ws(&format!("ws://{}/ws", s.addr), &[]).unwrap();
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(3) {
        next_state(&mut w);
    }
}
