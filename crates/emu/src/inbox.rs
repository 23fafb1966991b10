//! [`Inbox`]: a UDP socket's datagrams with a precise wait, for the emulators' loops.
//!
//! A socket's receive timeout (`SO_RCVTIMEO`) is counted in kernel ticks: on a 250 Hz
//! kernel a 1 ms timeout sleeps 8 ms. A server loop that waits for "a datagram or the next
//! millisecond" that way advances its clock in 8 ms jumps, so a 1 kHz inner loop delivers
//! camera frames in bunches (at 120 Hz every other frame came with the next one) and a
//! stream meant to be 1 kHz goes out at 125 Hz. The inbox reads the socket on its own
//! thread, blocking (a datagram wakes it at once), and hands each datagram over a channel,
//! whose timed wait is precise to tens of microseconds. The server keeps the socket for
//! sending.

use std::io::{self, ErrorKind};
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, TryRecvError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the reader looks at its stop flag when no datagram comes (a socket timeout,
/// so in kernel ticks: about 24 ms on a 250 Hz kernel).
const READER_POLL: Duration = Duration::from_millis(20);

/// One datagram: its bytes (at most the inbox's buffer) and its sender.
pub(crate) type Datagram = (Vec<u8>, SocketAddr);

/// The datagrams arriving on a socket, read by a thread of their own (module docs).
#[derive(Debug)]
pub(crate) struct Inbox {
    rx: Receiver<io::Result<Datagram>>,
    stop: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
}

impl Inbox {
    /// Starts reading a clone of `socket` with a buffer of `max_len` bytes (longer
    /// datagrams are truncated to it, as a `recv_from` into such a buffer does).
    pub(crate) fn spawn(socket: &UdpSocket, name: &str, max_len: usize) -> io::Result<Inbox> {
        let reader = socket.try_clone()?;
        reader.set_read_timeout(Some(READER_POLL))?;
        let (tx, rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || {
                let mut buf = vec![0u8; max_len];
                while !flag.load(Ordering::Relaxed) {
                    let got = match reader.recv_from(&mut buf) {
                        Ok((n, peer)) => Ok((buf[..n.min(max_len)].to_vec(), peer)),
                        // a timeout, or an ICMP error from an earlier send to a peer that
                        // has gone: nothing arrived
                        Err(e)
                            if matches!(
                                e.kind(),
                                ErrorKind::WouldBlock
                                    | ErrorKind::TimedOut
                                    | ErrorKind::Interrupted
                                    | ErrorKind::ConnectionRefused
                                    | ErrorKind::ConnectionReset
                            ) =>
                        {
                            continue;
                        }
                        Err(e) => Err(e),
                    };
                    let fatal = got.is_err();
                    // the server has gone: so does the reader
                    if tx.send(got).is_err() || fatal {
                        return;
                    }
                }
            })?;
        Ok(Inbox {
            rx,
            stop,
            reader: Some(handle),
        })
    }

    /// The next datagram, waiting until `deadline` (`None` then); an error is the socket's.
    pub(crate) fn recv_until(&self, deadline: Instant) -> io::Result<Option<Datagram>> {
        let left = deadline.saturating_duration_since(Instant::now());
        let got = if left.is_zero() {
            self.rx.try_recv().map_err(|e| match e {
                TryRecvError::Empty => RecvTimeoutError::Timeout,
                TryRecvError::Disconnected => RecvTimeoutError::Disconnected,
            })
        } else {
            self.rx.recv_timeout(left)
        };
        match got {
            Ok(d) => d.map(Some),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(io::Error::other(
                "the socket's reader thread ended without an error",
            )),
        }
    }
}

impl Drop for Inbox {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.reader.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timed_wait_is_precise_and_a_datagram_wakes_it_at_once() {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let inbox = Inbox::spawn(&socket, "inbox-test", 16).unwrap();
        let mut late = Vec::new();
        for _ in 0..20 {
            let deadline = Instant::now() + Duration::from_millis(1);
            assert!(inbox.recv_until(deadline).unwrap().is_none());
            late.push(Instant::now().duration_since(deadline));
        }
        late.sort();
        // a socket timeout of 1 ms sleeps a kernel tick or two (4-8 ms at 250 Hz)
        assert!(late[10] < Duration::from_millis(4), "{late:?}");
        let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
        peer.send_to(&[7u8; 40], socket.local_addr().unwrap())
            .unwrap();
        let (d, from) = inbox
            .recv_until(Instant::now() + Duration::from_secs(2))
            .unwrap()
            .unwrap();
        assert_eq!((d, from), (vec![7u8; 16], peer.local_addr().unwrap()));
        let started = Instant::now();
        drop(inbox);
        assert!(started.elapsed() < Duration::from_millis(200));
    }
}
