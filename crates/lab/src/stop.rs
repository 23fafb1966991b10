//! Stop requests: how a front end asks the runs in progress to end cleanly.
//!
//! A request (the CLI's SIGINT, SIGTERM or SIGHUP, a notebook's interrupt) ends a run the
//! way a trip does: the loop's [`StopGuard`] trips at the next period, the plant vents, the
//! log's last row names the cause, and batches of runs stop with [`stop_if_requested`]
//! instead of counting an interrupted run as a result (docs/supervisor.md, "Every way out of
//! a run"). Every plant [`crate::plant_spec::open`] returns holds a [`Watch`] and refuses
//! every command after a request with the vent, so nothing is commanded once one came.
//!
//! The state is process-wide, like the signals that set it. [`watching`] tells the front
//! end whether a plant is open: with none, there is nothing to vent and a signal may take
//! its default action.

use std::sync::atomic::{AtomicBool, AtomicU8, AtomicUsize, Ordering};

use softctl_core::runtime::closed_loop::{Guard, LogRow, TripReason};

/// The first request's cause ([`Cause`] as a number), 0 before any.
static CAUSE: AtomicU8 = AtomicU8::new(0);

/// Open plants that act on a request ([`Watch`]es alive).
static WATCHERS: AtomicUsize = AtomicUsize::new(0);

/// Set by any request.
static FLAG: AtomicBool = AtomicBool::new(false);

/// Why a stop was requested: the three signals a terminal or a service manager sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// Ctrl-C (SIGINT), or an interrupt from an embedding program.
    Interrupt,
    /// SIGTERM: a service manager or `kill`.
    Terminate,
    /// SIGHUP: the terminal went away.
    HangUp,
}

impl Cause {
    /// The trip reason a run stopped by this cause logs.
    pub fn reason(self) -> TripReason {
        match self {
            Cause::Interrupt => TripReason::Interrupted,
            Cause::Terminate => TripReason::Terminated,
            Cause::HangUp => TripReason::HangUp,
        }
    }

    /// The signal's name for messages: `SIGINT`, `SIGTERM`, `SIGHUP`.
    pub fn name(self) -> &'static str {
        match self {
            Cause::Interrupt => "SIGINT",
            Cause::Terminate => "SIGTERM",
            Cause::HangUp => "SIGHUP",
        }
    }

    fn code(self) -> u8 {
        match self {
            Cause::Interrupt => 1,
            Cause::Terminate => 2,
            Cause::HangUp => 3,
        }
    }
}

/// Asks every run in progress to stop; the first request's cause is the one reported.
pub fn request(cause: Cause) {
    let _ = CAUSE.compare_exchange(0, cause.code(), Ordering::SeqCst, Ordering::SeqCst);
    FLAG.store(true, Ordering::SeqCst);
}

/// The first request's cause, if one came.
pub fn requested() -> Option<Cause> {
    match CAUSE.load(Ordering::SeqCst) {
        1 => Some(Cause::Interrupt),
        2 => Some(Cause::Terminate),
        3 => Some(Cause::HangUp),
        _ => None,
    }
}

/// The trip reason of the first request, if one came.
pub fn pending() -> Option<TripReason> {
    requested().map(Cause::reason)
}

/// The flag any request sets (for loops that poll an `AtomicBool`).
pub fn flag() -> &'static AtomicBool {
    &FLAG
}

/// Whether any plant is open, so that a request will be acted on by a run.
pub fn watching() -> bool {
    WATCHERS.load(Ordering::SeqCst) > 0
}

/// Keeps a plant answerable to stop requests while it lives. Held by every opened plant.
#[derive(Debug)]
pub struct Watch(());

impl Watch {
    /// Starts watching.
    #[allow(clippy::new_without_default)]
    pub fn new() -> Self {
        WATCHERS.fetch_add(1, Ordering::SeqCst);
        Watch(())
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        WATCHERS.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The error a batch of runs ends with once a stop was requested.
#[derive(Debug, Clone, Copy, thiserror::Error)]
#[error("stopped by {}: {}, the plant vented", .0.name(), .0.reason())]
pub struct Stopped(pub Cause);

/// An error once a stop was requested: for a batch of runs (verification, validation,
/// robustness) to stop instead of counting a run the request stopped as a result.
pub fn stop_if_requested() -> Result<(), Stopped> {
    match requested() {
        Some(cause) => Err(Stopped(cause)),
        None => Ok(()),
    }
}

/// A guard of the closed loop that trips on the first request, naming it.
#[derive(Debug, Clone, Copy, Default)]
pub struct StopGuard;

impl Guard for StopGuard {
    fn check(&mut self, _: &LogRow) -> Option<TripReason> {
        pending()
    }
}

/// The signal's name for a trip reason a request caused: `SIGINT`, `SIGTERM`, `SIGHUP`.
pub fn name(reason: TripReason) -> &'static str {
    match reason {
        TripReason::HangUp => Cause::HangUp.name(),
        TripReason::Terminated => Cause::Terminate.name(),
        _ => Cause::Interrupt.name(),
    }
}
