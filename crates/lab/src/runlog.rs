//! The run log file (`log.csv`) of every closed-loop run: written in the loop's thread, or
//! — in real time, where a slow disk write must not delay a period — by a writer thread
//! fed over a channel.

use std::fs::File;
use std::io::{LineWriter, Write};

/// The log file's writer.
#[derive(Debug)]
pub enum LogWriter {
    /// Written in the caller's thread.
    Direct(LineWriter<File>),
    /// Written by its own thread.
    Threaded {
        /// Lines to write.
        tx: Option<std::sync::mpsc::Sender<String>>,
        /// The writer thread.
        writer: Option<std::thread::JoinHandle<std::io::Result<()>>>,
    },
}

impl LogWriter {
    /// A writer of `out`, in its own thread when `threaded`.
    pub fn new(mut out: LineWriter<File>, threaded: bool) -> Self {
        if !threaded {
            return Self::Direct(out);
        }
        let (tx, rx) = std::sync::mpsc::channel::<String>();
        let writer = std::thread::spawn(move || {
            for line in rx {
                out.write_all(line.as_bytes())?;
            }
            out.flush()
        });
        Self::Threaded {
            tx: Some(tx),
            writer: Some(writer),
        }
    }

    /// Writes one line (with its newline).
    pub fn write_line(&mut self, line: String) -> std::io::Result<()> {
        match self {
            Self::Direct(w) => w.write_all(line.as_bytes()),
            Self::Threaded { tx, .. } => tx
                .as_ref()
                .and_then(|tx| tx.send(line).ok())
                .ok_or_else(|| std::io::Error::other("the log writer stopped")),
        }
    }

    /// Writes out everything and reports the first write error.
    pub fn finish(&mut self) -> std::io::Result<()> {
        match self {
            Self::Direct(w) => w.flush(),
            Self::Threaded { tx, writer } => {
                drop(tx.take());
                match writer.take().map(|w| w.join()) {
                    Some(Ok(r)) => r,
                    Some(Err(_)) => Err(std::io::Error::other("the log writer panicked")),
                    None => Ok(()),
                }
            }
        }
    }
}
