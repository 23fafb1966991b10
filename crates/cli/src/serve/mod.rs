//! `softctl serve`: the live view of Section IV-B of Kumar & Barth in a browser.
//!
//! One self-contained page (`assets/live.html`, embedded, no external resources) and a
//! WebSocket at `/ws` (schema: docs/live.md) over the library's live session
//! ([`softctl_lab::live`]): the control loop runs on its own thread on the wall clock at
//! 50 Hz — reference chain (virtual marker or a trajectory → obstacle blending → projection
//! onto the workspace) → the paper's controller → the plant (`--plant sim` by default, or
//! any `exec:` plant). The server never touches the loop's state: it hands the operator's
//! messages to the session's [`LiveControls`](softctl_lab::live::LiveControls) and receives
//! the latest state through a watch channel, which every connection streams as JSON at
//! 50 Hz.
//!
//! - [`http`]: the page, the routes and the listener;
//! - [`ws`]: the socket's protocol, the validation of incoming messages and its limits;
//! - [`access`]: who may connect (`Host` and `Origin` of the served address, the token on
//!   a non-loopback bind, idle connections closed).
//!
//! Every way out vents and ends with a non-zero exit (docs/supervisor.md): a signal or the
//! server's output failing is a trip row of the log, a plant or log failure a fault, a
//! panic of the control thread the supervisor's vent on drop.
//!
//! The model comes from `--model`, or, without it, is identified at start-up from an
//! `--identify-seconds` staircase on the simulated unit `--unit` (as `reproduce` does, in
//! memory).

mod access;
mod http;
mod ws;

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use softctl_core::runtime::closed_loop::TripReason;
use softctl_lab::live::{Ending, LiveSession, LiveSpec};
use tokio::sync::watch;

/// Arguments of `softctl serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The live session: plant, model, gains, obstacle distance, log folder.
    #[command(flatten)]
    pub live: LiveSpec,
    /// TCP port (0: any free port; the address is printed on stdout).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Address to listen on. The default is loopback only; anything else exposes the
    /// actuator to the network.
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: IpAddr,
    /// Close a connection on which the server has written nothing for this long, s (an
    /// idle or half-open connection, a request that never completes, a WebSocket client
    /// that stopped reading; docs/live.md).
    #[arg(long, default_value_t = access::IDLE_TIMEOUT_S)]
    pub idle_timeout: f64,
}

/// `softctl serve`.
pub fn run(args: Args) -> Result<()> {
    args.live.validate()?;
    if !(args.idle_timeout.is_finite() && (0.1..=600.0).contains(&args.idle_timeout)) {
        bail!(
            "--idle-timeout must be within 0.1 to 600 s, got {}",
            args.idle_timeout
        );
    }
    let idle = Duration::from_secs_f64(args.idle_timeout);
    let (state_tx, state_rx) = watch::channel(Arc::new(String::new()));
    let session = LiveSession::start(
        &args.live,
        &crate::progress::Bars::default(),
        move |event| ws::publish(&state_tx, event),
    )?;
    let app = http::App {
        hello: Arc::new(ws::hello(session.facts())),
        state: state_rx,
        controls: session.controls(),
    };
    let banner = http::Banner {
        model: &session.facts().model,
        plant: &args.live.plant.plant,
    };
    let controls = session.controls();
    let done = move || softctl_lab::stop::pending().is_some() || controls.ended().is_some();
    let served = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
        .and_then(|runtime| {
            let addr = SocketAddr::new(args.bind, args.port);
            runtime.block_on(http::serve(addr, idle, app, banner, done))
        });
    // the loop ends for the signal, or because the server did (its output, its failure)
    let end = session.stop(TripReason::OutputFailure);
    let log_note = format!("the log is in {}", end.log.display());
    match end.ending {
        Ending::Panicked => {
            bail!("the control loop failed (a panic), the plant vented and stopped; {log_note}")
        }
        Ending::Fault(message) => {
            bail!("{message}; a vent was tried and the plant stopped; {log_note}")
        }
        Ending::Stopped(reason) => {
            served?;
            bail!("stopped: {reason}, the plant vented and stopped; {log_note}")
        }
    }
}
