//! The live view's HTTP side: the page at `/`, the WebSocket at `/ws` ([`super::ws`]), both
//! behind the access guard ([`super::access`]), on a listener that closes idle connections.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use axum::Router;
use axum::extract::State;
use axum::extract::ws::WebSocketUpgrade;
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use softctl_lab::live::LiveControls;
use tokio::sync::watch;

use super::{access, ws};

/// The page, embedded in the binary.
pub const PAGE: &str = include_str!("../../assets/live.html");

/// State shared by the HTTP handlers.
#[derive(Debug, Clone)]
pub struct App {
    /// The first message of every WebSocket ([`ws::hello`]).
    pub hello: Arc<String>,
    /// The latest message of the state stream ([`ws::publish`]).
    pub state: watch::Receiver<Arc<String>>,
    /// The session's commands.
    pub controls: LiveControls,
}

async fn page() -> Html<&'static str> {
    Html(PAGE)
}

async fn socket(upgrade: WebSocketUpgrade, State(app): State<App>) -> Response {
    // the protocol limit is generous so that an oversized message gets a reply, not a
    // dropped connection; the application limit is ws::MAX_MESSAGE_BYTES
    upgrade
        .max_message_size(64 * 1024)
        .max_frame_size(64 * 1024)
        .on_upgrade(move |s| ws::session(s, app.hello, app.state.clone(), app.controls))
        .into_response()
}

/// What the server's start says on stdout, besides the URL.
#[derive(Debug)]
pub struct Banner<'a> {
    /// Where the model came from.
    pub model: &'a str,
    /// The `--plant` given.
    pub plant: &'a str,
}

/// Serves `app` on `addr` until `done` says so: prints the page's URL (with the token on
/// a non-loopback bind) on stdout first. Fails if it cannot listen, print or serve.
pub async fn serve(
    addr: SocketAddr,
    idle: Duration,
    app: App,
    banner: Banner<'_>,
    done: impl Fn() -> bool + Send + 'static,
) -> Result<()> {
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .with_context(|| format!("cannot listen on {addr}"))?;
    let local = listener.local_addr()?;
    let access = Arc::new(
        access::Access::for_bind(local)
            .context("cannot draw the page's token from /dev/urandom")?,
    );
    let router = Router::new()
        .route("/", get(page))
        .route("/ws", get(socket))
        .with_state(app)
        .layer(axum::middleware::from_fn_with_state(
            access.clone(),
            access::guard,
        ));
    let url = match access.token() {
        Some(token) => format!("http://{local}/?token={token}"),
        None => format!("http://{local}/"),
    };
    outln!(
        "softctl serve: {url} ({}; plant: {})",
        banner.model,
        banner.plant
    )?;
    let listener = access::Guarded::new(listener, idle);
    axum::serve(listener, router)
        .with_graceful_shutdown(async move {
            while !done() {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
        .await
        .context("server failed")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_is_self_contained() {
        for needle in ["http://", "https://", "<link", "src=\"", "import "] {
            assert!(!PAGE.contains(needle), "page refers to `{needle}`");
        }
        assert!(PAGE.contains("/ws"));
    }
}
