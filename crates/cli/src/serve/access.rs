//! Who may use the live view (`softctl serve`): the page and its WebSocket move a real
//! actuator, so they answer the operator's browser alone (docs/live.md, "Who may connect").
//!
//! - **Host and Origin.** Every request's `Host` must name the served address: on a
//!   loopback bind `127.0.0.1`, `localhost` or `[::1]` (or the bound address) with the
//!   served port; on another bind that address, or on `0.0.0.0`/`::` any IP address, with
//!   the port — never a DNS name, so a page of `evil.example` whose name was rebound to this
//!   machine is refused. A request with an `Origin` (a browser's WebSocket, a script's
//!   request) must come from `http://` and one of those hosts: another site's page cannot
//!   drive the actuator through the operator's browser. Refused with 403.
//! - **Token.** On any non-loopback bind the page URL printed at start carries a random
//!   token (`/?token=…`, 128 bits from the system's random source, as Jupyter does); the
//!   page and the WebSocket are refused (403) without it. The page hands it on to `/ws`.
//! - **Idle connections.** A connection on which the server has written nothing for
//!   `--idle-timeout` (10 s) is closed — a half-open or silent connection, a request whose
//!   head never completes (however slowly it trickles in: reading does not count), an idle
//!   keep-alive, a WebSocket client that stopped reading (the state stream writes 50 times
//!   a second otherwise). At most [`MAX_CONNECTIONS`] are served at once; more wait in the
//!   kernel's queue.

use std::future::Future;
use std::io;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, StatusCode, Uri, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio::time::{Instant, Sleep};

/// Connections served at once.
pub const MAX_CONNECTIONS: usize = 256;

/// The default of `--idle-timeout`, s.
pub const IDLE_TIMEOUT_S: f64 = 10.0;

/// What a request must show to be served.
#[derive(Debug, Clone)]
pub struct Access {
    /// Host names allowed besides IP literals (lower case; IPv6 in brackets).
    names: Vec<String>,
    /// Whether any IP literal is allowed as the host (an unspecified bind).
    any_ip: bool,
    /// The served port.
    port: u16,
    /// The token the page and the WebSocket must carry, if any.
    token: Option<String>,
}

/// `ip` as it appears in a Host header: IPv6 in brackets.
fn host_literal(ip: IpAddr) -> String {
    match ip {
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

impl Access {
    /// The rules for a server bound to `local`: a token is required (and drawn here) unless
    /// the bind is a loopback address.
    pub fn for_bind(local: SocketAddr) -> io::Result<Self> {
        let ip = local.ip();
        let mut names: Vec<String> = ["127.0.0.1", "localhost", "[::1]"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        if !ip.is_unspecified() {
            names.push(host_literal(ip));
        }
        let token = if ip.is_loopback() {
            None
        } else {
            Some(random_token()?)
        };
        Ok(Self {
            names,
            any_ip: ip.is_unspecified(),
            port: local.port(),
            token,
        })
    }

    /// The token, if one is required.
    pub fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    /// Whether `authority` (`name[:port]`, the Host header or an origin's) names this
    /// server.
    fn authority_ok(&self, authority: &str) -> bool {
        let authority = authority.trim().to_ascii_lowercase();
        let (name, port) = if let Some(rest) = authority.strip_prefix('[') {
            let Some((inner, after)) = rest.split_once(']') else {
                return false;
            };
            (format!("[{inner}]"), after.strip_prefix(':'))
        } else {
            match authority.rsplit_once(':') {
                Some((n, p)) => (n.to_string(), Some(p)),
                None => (authority.clone(), None),
            }
        };
        let port_ok = match port {
            Some(p) => p.parse::<u16>().is_ok_and(|p| p == self.port),
            None => self.port == 80,
        };
        if !port_ok {
            return false;
        }
        if self.names.contains(&name) {
            return true;
        }
        let ip = name
            .strip_prefix('[')
            .and_then(|n| n.strip_suffix(']'))
            .unwrap_or(&name);
        self.any_ip && ip.parse::<IpAddr>().is_ok()
    }

    /// Checks a request; the reason when it is refused.
    pub fn check(&self, headers: &HeaderMap, uri: &Uri) -> Result<(), String> {
        let host = headers
            .get(header::HOST)
            .map(|h| h.to_str().unwrap_or(""))
            .ok_or("no Host header")?;
        if !self.authority_ok(host) {
            return Err(format!(
                "Host `{}` is not this server's address",
                host.chars().take(80).collect::<String>()
            ));
        }
        if let Some(origin) = headers.get(header::ORIGIN) {
            let origin = origin.to_str().unwrap_or("");
            let ok = origin
                .strip_prefix("http://")
                .is_some_and(|a| !a.contains('/') && self.authority_ok(a));
            if !ok {
                return Err(format!(
                    "Origin `{}` is not this server's page",
                    origin.chars().take(80).collect::<String>()
                ));
            }
        }
        if let Some(token) = &self.token {
            let given = uri
                .query()
                .unwrap_or("")
                .split('&')
                .find_map(|kv| kv.strip_prefix("token="));
            if !given.is_some_and(|g| same(g.as_bytes(), token.as_bytes())) {
                return Err(
                    "missing or wrong token: open the address softctl serve printed, with its ?token=…"
                        .into(),
                );
            }
        }
        Ok(())
    }
}

/// Compares without stopping at the first difference.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// 128 random bits from the system, in hex.
fn random_token() -> io::Result<String> {
    use std::io::Read;
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// The middleware: refuses with 403 what [`Access::check`] refuses.
pub async fn guard(State(access): State<Arc<Access>>, request: Request, next: Next) -> Response {
    match access.check(request.headers(), request.uri()) {
        Ok(()) => next.run(request).await,
        Err(why) => (StatusCode::FORBIDDEN, format!("forbidden: {why}\n")).into_response(),
    }
}

/// The listener: at most [`MAX_CONNECTIONS`] at once, each closed after `idle` without a
/// write from the server.
#[derive(Debug)]
pub struct Guarded {
    listener: TcpListener,
    idle: Duration,
    slots: Arc<Semaphore>,
}

impl Guarded {
    /// Wraps `listener`.
    pub fn new(listener: TcpListener, idle: Duration) -> Self {
        Self {
            listener,
            idle,
            slots: Arc::new(Semaphore::new(MAX_CONNECTIONS)),
        }
    }
}

impl axum::serve::Listener for Guarded {
    type Io = IdleIo;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        loop {
            // wait for a free slot before taking a connection off the queue
            // (the semaphore is never closed)
            let permit = match self.slots.clone().acquire_owned().await {
                Ok(p) => p,
                Err(_) => std::future::pending().await,
            };
            match self.listener.accept().await {
                Ok((stream, addr)) => {
                    let _ = stream.set_nodelay(true);
                    return (IdleIo::new(stream, self.idle, permit), addr);
                }
                // out of descriptors and the like: wait a little, as axum's own listener does
                Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
            }
        }
    }

    fn local_addr(&self) -> io::Result<Self::Addr> {
        self.listener.local_addr()
    }
}

/// A connection that fails with `TimedOut` once the server has written nothing for `idle`.
#[derive(Debug)]
pub struct IdleIo {
    inner: TcpStream,
    idle: Duration,
    deadline: Pin<Box<Sleep>>,
    _slot: OwnedSemaphorePermit,
}

impl IdleIo {
    fn new(inner: TcpStream, idle: Duration, slot: OwnedSemaphorePermit) -> Self {
        Self {
            inner,
            idle,
            deadline: Box::pin(tokio::time::sleep(idle)),
            _slot: slot,
        }
    }

    /// `Pending`, or the time-out error once the deadline has passed.
    fn expired<T>(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<T>> {
        match self.deadline.as_mut().poll(cx) {
            Poll::Ready(()) => Poll::Ready(Err(io::Error::new(
                io::ErrorKind::TimedOut,
                "idle connection closed",
            ))),
            Poll::Pending => Poll::Pending,
        }
    }
}

impl AsyncRead for IdleIo {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        match Pin::new(&mut this.inner).poll_read(cx, buf) {
            Poll::Pending => this.expired(cx),
            // reading does not extend the deadline: a trickle is not progress
            ready => ready,
        }
    }
}

impl AsyncWrite for IdleIo {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        match Pin::new(&mut this.inner).poll_write(cx, buf) {
            Poll::Ready(Ok(n)) => {
                if n > 0 {
                    let next = Instant::now() + this.idle;
                    this.deadline.as_mut().reset(next);
                }
                Poll::Ready(Ok(n))
            }
            Poll::Pending => this.expired(cx),
            other => other,
        }
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        match Pin::new(&mut this.inner).poll_flush(cx) {
            Poll::Pending => this.expired(cx),
            ready => ready,
        }
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(host: &str, origin: Option<&str>) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::HOST, host.parse().unwrap());
        if let Some(o) = origin {
            h.insert(header::ORIGIN, o.parse().unwrap());
        }
        h
    }

    #[test]
    fn loopback_takes_the_loopback_names_with_the_port_and_nothing_else() {
        let a = Access::for_bind("127.0.0.1:8080".parse().unwrap()).unwrap();
        assert!(a.token().is_none());
        let uri: Uri = "/ws".parse().unwrap();
        for (host, origin) in [
            ("127.0.0.1:8080", None),
            ("localhost:8080", Some("http://localhost:8080")),
            ("[::1]:8080", Some("http://[::1]:8080")),
            ("LOCALHOST:8080", Some("http://127.0.0.1:8080")),
        ] {
            assert!(
                a.check(&headers(host, origin), &uri).is_ok(),
                "{host} {origin:?}"
            );
        }
        for (host, origin) in [
            ("evil.example:8080", None),
            ("127.0.0.1:8081", None),
            ("127.0.0.1", None),
            ("192.168.1.5:8080", None),
            ("127.0.0.1:8080", Some("http://evil.example")),
            ("127.0.0.1:8080", Some("http://evil.example:8080")),
            ("127.0.0.1:8080", Some("null")),
            ("127.0.0.1:8080", Some("https://127.0.0.1:8080")),
            ("127.0.0.1:8080", Some("http://127.0.0.1:8080/x")),
            ("127.0.0.1:8080", Some("http://127.0.0.1:9999")),
        ] {
            assert!(
                a.check(&headers(host, origin), &uri).is_err(),
                "{host} {origin:?}"
            );
        }
        assert!(a.check(&HeaderMap::new(), &uri).is_err(), "no Host");
    }

    #[test]
    fn a_network_bind_needs_the_token_and_an_ip_address() {
        let a = Access::for_bind("0.0.0.0:9000".parse().unwrap()).unwrap();
        let token = a.token().unwrap().to_string();
        assert_eq!(token.len(), 32);
        let with: Uri = format!("/?token={token}").parse().unwrap();
        let wrong: Uri = "/?token=00000000000000000000000000000000".parse().unwrap();
        let none: Uri = "/".parse().unwrap();
        assert!(a.check(&headers("10.1.2.3:9000", None), &with).is_ok());
        assert!(a.check(&headers("[fe80::1]:9000", None), &with).is_ok());
        assert!(a.check(&headers("10.1.2.3:9000", None), &wrong).is_err());
        assert!(a.check(&headers("10.1.2.3:9000", None), &none).is_err());
        assert!(
            a.check(&headers("rebound.example:9000", None), &with)
                .is_err()
        );
        let b = Access::for_bind("0.0.0.0:9000".parse().unwrap()).unwrap();
        assert_ne!(b.token(), a.token(), "a new token per start");
    }
}
