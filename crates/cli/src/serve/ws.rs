//! The WebSocket protocol of the live view (docs/live.md): the `hello` a connection gets
//! first, the state stream (one JSON message per period of the loop), and the validation of
//! incoming messages.
//!
//! Incoming messages are validated: at most [`MAX_MESSAGE_BYTES`] of text, JSON of the
//! [`ClientMessage`] schema with no unknown fields, finite coordinates within
//! ±[`MAX_COORDINATE`] mm, and at most [`RATE_LIMIT`] messages per second per connection
//! (burst [`RATE_BURST`]). A bad message gets an `{"type":"error"}` reply and is dropped; a
//! good one becomes a command of the session ([`LiveControls`]).

use std::sync::Arc;
use std::time::Instant;

use axum::extract::ws::{Message, WebSocket};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use serde_json::json;
use softctl_lab::live::{Dropped, LiveControls, LiveEvent, LiveFacts, LiveState, Source};
use tokio::sync::watch;

/// Largest accepted client message, bytes.
pub const MAX_MESSAGE_BYTES: usize = 4096;

/// Messages per second a connection may send (token bucket rate).
pub const RATE_LIMIT: f64 = 100.0;

/// Token bucket size: messages a connection may send at once.
pub const RATE_BURST: f64 = 50.0;

/// Largest accepted |coordinate| of a marker or obstacle, mm.
pub const MAX_COORDINATE: f64 = 1000.0;

/// The trajectories a client may pick, besides `marker`.
pub const TRAJECTORIES: [&str; 4] = ["circle", "helix", "lemniscate", "staircase"];

/// A message from the page.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMessage {
    /// Move the virtual marker (mm, actuator frame); it becomes the reference source.
    Marker {
        /// x, mm.
        x: f64,
        /// y, mm.
        y: f64,
        /// z, mm.
        z: f64,
    },
    /// Place or move the obstacle (mm).
    Obstacle {
        /// x, mm.
        x: f64,
        /// y, mm.
        y: f64,
        /// z, mm.
        z: f64,
    },
    /// Remove the obstacle. (Variants without fields are written `{}` so that
    /// `deny_unknown_fields` applies to them too: serde ignores extra fields of unit
    /// variants of an internally tagged enum.)
    ClearObstacle {},
    /// Pick the reference source: `marker` or one of [`TRAJECTORIES`] (starts now).
    Trajectory {
        /// Its name.
        name: String,
    },
    /// Start control (resets the controller's integral).
    Start {},
    /// Stop control: the chambers are vented (0 kPa) until the next start.
    Stop {},
}

/// Parses and validates one text message from a client.
pub fn parse_message(text: &str) -> Result<ClientMessage, String> {
    if text.len() > MAX_MESSAGE_BYTES {
        return Err(format!(
            "message of {} bytes, the limit is {MAX_MESSAGE_BYTES}",
            text.len()
        ));
    }
    let m: ClientMessage =
        serde_json::from_str(text).map_err(|e| format!("invalid message: {e}"))?;
    match &m {
        ClientMessage::Marker { x, y, z } | ClientMessage::Obstacle { x, y, z } => {
            for (name, v) in [("x", x), ("y", y), ("z", z)] {
                if !(v.is_finite() && v.abs() <= MAX_COORDINATE) {
                    return Err(format!(
                        "{name} = {v} mm: coordinates must be finite and within ±{MAX_COORDINATE} mm"
                    ));
                }
            }
        }
        ClientMessage::Trajectory { name }
            if name != "marker" && !TRAJECTORIES.contains(&name.as_str()) =>
        {
            return Err(format!(
                "unknown trajectory `{}`: use marker, {}",
                name.chars().take(40).collect::<String>(),
                TRAJECTORIES.join(", ")
            ));
        }
        _ => {}
    }
    Ok(m)
}

/// Hands a validated message to the session.
fn apply(m: ClientMessage, controls: &LiveControls) -> Result<(), Dropped> {
    match m {
        ClientMessage::Marker { x, y, z } => controls.set_marker(Vector3::new(x, y, z)),
        ClientMessage::Obstacle { x, y, z } => controls.set_obstacle(Some(Vector3::new(x, y, z))),
        ClientMessage::ClearObstacle {} => controls.set_obstacle(None),
        // parse_message let only the names of sources through
        ClientMessage::Trajectory { name } => {
            controls.set_source(Source::from_name(&name).unwrap_or(Source::Marker))
        }
        ClientMessage::Start {} => controls.start_control(),
        ClientMessage::Stop {} => controls.stop_control(),
    }
}

/// A token bucket: `rate` tokens per second, at most `burst`.
#[derive(Debug)]
struct Bucket {
    tokens: f64,
    last: Instant,
}

impl Bucket {
    fn new() -> Self {
        Self {
            tokens: RATE_BURST,
            last: Instant::now(),
        }
    }
    fn take(&mut self) -> bool {
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * RATE_LIMIT).min(RATE_BURST);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// One message of the state stream (docs/live.md): `{"type":"state", …the state}`.
#[derive(Debug, Serialize)]
struct StateMessage<'a> {
    r#type: &'static str,
    #[serde(flatten)]
    state: &'a LiveState,
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The first message of every connection: what the session runs, and the limits above.
pub fn hello(facts: &LiveFacts) -> String {
    json!({
        "type": "hello",
        "dt": facts.dt,
        "p_max": facts.p_max,
        "workspace": facts.workspace,
        "rest": arr(&facts.rest),
        "marker": arr(&facts.marker),
        "r_in": facts.obstacle.r_in,
        "r_out": facts.obstacle.r_out,
        "obstacle_distance": format!("{:?}", facts.obstacle_distance).to_lowercase(),
        "trajectories": Source::ALL.map(Source::name),
        "plant": facts.plant,
        "model": facts.model,
        "gains": softctl_lab::gains::GainsFile::from(&facts.gains),
        "rho_A_aug": facts.rho,
        "limits": {"max_message_bytes": MAX_MESSAGE_BYTES, "rate_per_s": RATE_LIMIT, "burst": RATE_BURST, "max_coordinate": MAX_COORDINATE},
    })
    .to_string()
}

/// Publishes one event of the session to every connection (called on the control thread:
/// it never blocks). A state replaces the last one; a fault is the stream's last message.
pub fn publish(stream: &watch::Sender<Arc<String>>, event: &LiveEvent) {
    match event {
        LiveEvent::State(state) => {
            let msg = StateMessage {
                r#type: "state",
                state,
            };
            if let Ok(text) = serde_json::to_string(&msg) {
                stream.send_replace(Arc::new(text));
            }
        }
        LiveEvent::Fault(message) => {
            let _ = stream.send(Arc::new(
                json!({"type": "fault", "message": message}).to_string(),
            ));
        }
    }
}

fn error_text(message: &str) -> String {
    json!({"type": "error", "message": message}).to_string()
}

/// One connection: the hello, then the state stream out and the operator's messages in,
/// until either side closes.
pub async fn session(
    mut socket: WebSocket,
    hello: Arc<String>,
    mut state: watch::Receiver<Arc<String>>,
    controls: LiveControls,
) {
    if socket
        .send(Message::Text(hello.as_str().into()))
        .await
        .is_err()
    {
        return;
    }
    let mut bucket = Bucket::new();
    loop {
        tokio::select! {
            changed = state.changed() => {
                if changed.is_err() {
                    break;
                }
                let text = state.borrow_and_update().clone();
                if socket.send(Message::Text(text.as_str().into())).await.is_err() {
                    break;
                }
            }
            incoming = socket.recv() => {
                let reply = match incoming {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                    Some(Ok(Message::Text(text))) => {
                        if !bucket.take() {
                            Some(error_text(&format!("rate limit: at most {RATE_LIMIT} messages per second")))
                        } else {
                            match parse_message(text.as_str()) {
                                Ok(m) => match apply(m, &controls) {
                                    Ok(()) => None,
                                    Err(Dropped) => Some(error_text("control loop busy or stopped; message dropped")),
                                },
                                Err(e) => Some(error_text(&e)),
                            }
                        }
                    }
                    Some(Ok(Message::Binary(_))) => Some(error_text("binary messages are not accepted; send JSON text")),
                    Some(Ok(_)) => None,
                };
                if let Some(r) = reply
                    && socket.send(Message::Text(r.into())).await.is_err()
                {
                    break;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn valid_messages_parse() {
        assert_eq!(
            parse_message(r#"{"type":"marker","x":1,"y":2.5,"z":210}"#),
            Ok(ClientMessage::Marker {
                x: 1.0,
                y: 2.5,
                z: 210.0
            })
        );
        assert_eq!(
            parse_message(r#"{"type":"stop"}"#),
            Ok(ClientMessage::Stop {})
        );
        assert_eq!(
            parse_message(r#"{"type":"clear_obstacle"}"#),
            Ok(ClientMessage::ClearObstacle {})
        );
        assert!(parse_message(r#"{"type":"trajectory","name":"helix"}"#).is_ok());
    }

    #[test]
    fn bad_messages_are_refused_with_a_reason() {
        for bad in [
            "",
            "not json",
            "[]",
            r#"{"type":"marker","x":1,"y":2}"#,
            r#"{"type":"marker","x":1,"y":2,"z":3,"w":4}"#,
            r#"{"type":"marker","x":"1","y":2,"z":3}"#,
            r#"{"type":"marker","x":1e400,"y":2,"z":3}"#,
            r#"{"type":"marker","x":1e6,"y":2,"z":3}"#,
            r#"{"type":"obstacle","x":null,"y":2,"z":3}"#,
            r#"{"type":"start","extra":true}"#,
            r#"{"type":"trajectory","name":"spiral"}"#,
            r#"{"type":"launch"}"#,
            r#"{"x":1}"#,
        ] {
            assert!(parse_message(bad).is_err(), "accepted {bad}");
        }
        let big = format!(r#"{{"type":"trajectory","name":"{}"}}"#, "a".repeat(5000));
        assert!(parse_message(&big).unwrap_err().contains("limit"));
    }

    #[test]
    fn the_trajectories_are_the_sessions_sources() {
        let names: Vec<&str> = Source::ALL.iter().map(|s| s.name()).collect();
        assert_eq!(names[0], "marker");
        assert_eq!(names[1..], TRAJECTORIES);
        for name in names {
            let m = parse_message(&format!(r#"{{"type":"trajectory","name":"{name}"}}"#));
            assert!(m.is_ok(), "{name}");
            assert_eq!(Source::from_name(name).map(Source::name), Some(name));
        }
    }

    #[test]
    fn the_bucket_limits_bursts() {
        let mut b = Bucket::new();
        let taken = (0..200).filter(|_| b.take()).count();
        assert!((50..=52).contains(&taken), "{taken}");
    }
}
