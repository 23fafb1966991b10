//! Standard output and standard error that fail instead of panicking.
//!
//! Rust ignores SIGPIPE, so a write to a closed pipe (`softctl inspect … | head -1`) or a
//! full disk (`> /dev/full`) is an error, and `println!` turns it into a panic (exit 101,
//! a backtrace note). Everything softctl prints on stdout goes through [`write`] (the
//! [`outln!`] macro), which returns the error: the command then ends with one line,
//! `softctl: error: cannot write to standard output: …`, and a non-zero exit, venting
//! first if a plant is open. Notes on stderr go through [`note!`], which drops a failed
//! write (there is nowhere left to report it).

use std::io::Write;

use anyhow::{Result, anyhow};

/// Writes `text` to stdout and flushes it.
pub fn write(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .map_err(|e| anyhow!("cannot write to standard output: {e}"))
}

/// Writes `text` to stderr, ignoring a failure.
pub fn note(text: &str) {
    let mut err = std::io::stderr().lock();
    let _ = err.write_all(text.as_bytes());
    let _ = err.flush();
}

/// `println!` that returns `anyhow::Result<()>` instead of panicking ([`write`]).
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::out::write(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// `eprintln!` that never panics ([`note`]).
macro_rules! note {
    ($($arg:tt)*) => {
        $crate::out::note(&format!("{}\n", format_args!($($arg)*)))
    };
}
