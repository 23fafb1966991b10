//! The rig emulator as the rig tests start it: a `softctl rig-sim` child on loopback
//! (unit 0, seed 3, every set-point logged), killed when dropped. Included with
//! `#[path = "common/rig.rs"] mod rig;` by the tests that need it.

// not every test reads every field
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use crate::common::{self, Scratch};

/// A `softctl rig-sim` child, killed when dropped.
pub struct RigSim {
    child: Child,
    /// The rig file it wrote (`--write-config`), for `--plant rig:FILE`.
    pub config: PathBuf,
    /// Its log of every datagram the valve box received (`--log-setpoints`).
    pub setpoints: PathBuf,
}

impl RigSim {
    /// Starts the emulator for `duration` s with `extra` flags (a rate, a fault); waits for
    /// its two address lines, and shortens the rig file's calibration to 20 frames (the
    /// tests run in real time; a lab would use more).
    pub fn start(dir: &Scratch, duration: &str, extra: &[&str]) -> RigSim {
        let config = dir.join("rig.toml");
        let setpoints = dir.join("setpoints.csv");
        let mut child = Command::new(common::bin())
            .args([
                "rig-sim",
                "--duration",
                duration,
                "--unit",
                "0",
                "--seed",
                "3",
            ])
            .arg("--write-config")
            .arg(&config)
            .arg("--log-setpoints")
            .arg(&setpoints)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(dir.join("rig-sim.err")).unwrap())
            .spawn()
            .expect("cannot start softctl rig-sim");
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut sim = RigSim {
            child,
            config,
            setpoints,
        };
        for want in ["natnet ", "valvebox "] {
            let line = rx
                .recv_timeout(Duration::from_secs(15))
                .unwrap_or_else(|_| {
                    let _ = sim.child.kill();
                    panic!("rig-sim printed no `{want}` line")
                });
            assert!(line.starts_with(want), "{line}");
        }
        let text = std::fs::read_to_string(&sim.config).unwrap();
        std::fs::write(
            &sim.config,
            text.replace("calibration_frames = 50", "calibration_frames = 20"),
        )
        .unwrap();
        sim
    }

    /// `rig:FILE`, the plant option.
    pub fn plant(&self) -> String {
        format!("rig:{}", self.config.display())
    }
}

impl Drop for RigSim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
