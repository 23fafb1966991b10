//! SIGINT, SIGTERM and SIGHUP end a run the way a trip does: vent, the log's last row naming
//! the signal, a non-zero exit (docs/supervisor.md, "Every way out of a run").
//!
//! [`install`] runs first in `main`, before any other thread exists: it blocks the three
//! signals in the main thread, so every thread softctl starts later (exec-plant pipes, the
//! log writer, the live view's runtime) inherits the mask and none of them can be killed in
//! the middle of a period, and starts one thread that waits for them (`sigwait`). Child
//! processes (exec plants) start with an empty mask: the standard library resets it.
//!
//! While a plant is open (every plant `softctl_lab::plant_spec::open` returns holds a
//! `softctl_lab::stop::Watch`) a signal becomes a stop request (`softctl_lab::stop`): the
//! loop trips at the next period, and the plant itself refuses every further command with
//! the vent. With no plant open (identification, a report, the
//! time before the plant is up) nothing is commanded and there is nothing to vent: the
//! signal ends the process with its default action, as if softctl did not handle it.
//!
//! A signal the process was started with ignored (`nohup` ignores SIGHUP, a background job
//! of a non-interactive shell ignores SIGINT) stays ignored: it is left out of the set.
//! Why not the `ctrlc` crate: its handler does not say which signal came, and the log must.

use softctl_lab::stop::{self, Cause};

/// SIGINT, SIGTERM and SIGHUP.
#[cfg(unix)]
const HANDLED: [nix::sys::signal::Signal; 3] = [
    nix::sys::signal::Signal::SIGINT,
    nix::sys::signal::Signal::SIGTERM,
    nix::sys::signal::Signal::SIGHUP,
];

#[cfg(unix)]
fn cause(signal: nix::sys::signal::Signal) -> Cause {
    match signal {
        nix::sys::signal::Signal::SIGTERM => Cause::Terminate,
        nix::sys::signal::Signal::SIGHUP => Cause::HangUp,
        _ => Cause::Interrupt,
    }
}

/// Signals ignored by the process since it started (`SigIgn` of /proc/self/status), as
/// a mask with bit `n − 1` for signal `n`; none where that file cannot be read.
#[cfg(unix)]
fn ignored_at_start() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("SigIgn:"))
                .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        })
        .unwrap_or(0)
}

/// Blocks SIGINT, SIGTERM and SIGHUP in this thread (call it first in `main`) and starts
/// the thread that receives them.
pub fn install() {
    #[cfg(unix)]
    {
        use nix::sys::signal::SigSet;
        let ignored = ignored_at_start();
        let mut set = SigSet::empty();
        for s in HANDLED {
            if ignored & (1u64 << (s as i32 - 1)) == 0 {
                set.add(s);
            }
        }
        if set.thread_block().is_err() {
            return;
        }
        let waiter = std::thread::Builder::new()
            .name("softctl-signals".into())
            .spawn(move || {
                loop {
                    let Ok(signal) = set.wait() else { continue };
                    stop::request(cause(signal));
                    if !stop::watching() {
                        default_action(signal);
                    }
                }
            });
        if waiter.is_err() {
            // nobody would receive them: let them act as before
            let _ = set.thread_unblock();
        }
    }
    #[cfg(not(unix))]
    {
        // elsewhere Ctrl-C alone, through the console handler
        let _ = ctrlc::set_handler(|| stop::request(Cause::Interrupt));
    }
}

/// Ends the process with `signal`'s default action (terminate), from the waiting thread.
#[cfg(unix)]
fn default_action(signal: nix::sys::signal::Signal) -> ! {
    let mut one = nix::sys::signal::SigSet::empty();
    one.add(signal);
    let _ = one.thread_unblock();
    let _ = nix::sys::signal::raise(signal);
    // not reached when the default action applies; the shell's convention otherwise
    std::process::exit(128 + signal as i32)
}
