//! `softctl serve`: the live view of Section IV-B of Kumar & Barth in a browser.
//!
//! One self-contained page (`assets/live.html`, embedded, no external resources) and a
//! WebSocket at `/ws` (schema: docs/live.md). The control loop runs on its own thread on the
//! wall clock at 50 Hz ([`softctl_lab::realtime::Pacer`]): reference chain (virtual marker or a
//! trajectory → obstacle blending → projection onto the workspace) → the paper's controller
//! → the plant (`--plant sim` by default, or any `exec:` plant). The server never touches
//! the loop's state: it sends commands over a channel and receives the latest state through
//! a watch channel, which every connection streams as JSON at 50 Hz.
//!
//! Incoming messages are validated: at most [`MAX_MESSAGE_BYTES`] of text, JSON of the
//! [`ClientMessage`] schema with no unknown fields, finite coordinates within
//! ±[`MAX_COORDINATE`] mm, and at most [`RATE_LIMIT`] messages per second per connection
//! (burst [`RATE_BURST`]). A bad message gets an `{"type":"error"}` reply and is dropped.
//! Before any of that a request must come from the operator's page ([`crate::access`]:
//! `Host` and `Origin` of the served address, the token on a non-loopback bind, idle
//! connections closed).
//!
//! Every way out vents and ends with a non-zero exit (docs/supervisor.md): a signal or the
//! server's output failing is a trip row of the log ([`ClosedLoop::abort`]), a plant or log
//! failure a fault, a panic of the control thread the supervisor's vent on drop.
//!
//! The model comes from `--model`, or, without it, is identified at start-up from a
//! [`--identify-seconds`](Args::identify_seconds) staircase on the simulated unit `--unit`
//! (as `reproduce` does, in memory).

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use axum::Router;
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use serde_json::json;
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::identify::IdentifySettings;
use softctl_core::identify::dataset::{Dataset, Sample};
use softctl_core::identify::excitation::{Staircase, StaircaseConfig};
use softctl_core::model::LearnedModel;
use softctl_core::reference::chain::{ReferenceChain, ReferenceSource, SharedPoint};
use softctl_core::reference::obstacle::ObstacleConfig;
use softctl_core::reference::trajectory::{Kind, ReachableBand, Trajectory, TrajectoryConfig};
use softctl_core::runtime::closed_loop::{
    ClosedLoop, DivergenceGuard, LoopRow, RunError, Status, TripReason, obstacle_log_header,
};
use softctl_core::{Plant, PlantInfo, PressureCommand};
use tokio::sync::watch;

use softctl_lab::model_io::read_model;
use softctl_lab::plant_spec::{self, PlantArgs};
use softctl_lab::realtime::Pacer;
use softctl_lab::runlog::LogWriter;
use softctl_lab::track::ObstacleDistanceArg;

/// The page, embedded in the binary.
pub const PAGE: &str = include_str!("../assets/live.html");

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

/// Arguments of `softctl serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub plant: PlantArgs,
    /// Noise seed of the simulated plant.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// TCP port (0: any free port; the address is printed on stdout).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Address to listen on. The default is loopback only; anything else exposes the
    /// actuator to the network.
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: IpAddr,
    /// Model file from `softctl identify`; without it a model is identified at start-up
    /// from a simulated staircase of `--identify-seconds` on unit `--unit`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Length of the start-up staircase when no `--model` is given, s.
    #[arg(long, default_value_t = 300.0)]
    pub identify_seconds: f64,
    /// Where the obstacle distance L is measured from (`reference`, default; `tip`: as the
    /// paper writes it).
    #[arg(long, value_enum, default_value = "reference")]
    pub obstacle_distance: ObstacleDistanceArg,
    #[command(flatten)]
    pub gains: softctl_lab::gains::GainArgs,
    /// Busy-wait before each deadline, µs.
    #[arg(long, default_value_t = 500)]
    pub spin_us: u64,
    /// Speed of the helix, lemniscate and staircase, mm/s.
    #[arg(long, default_value_t = 20.0)]
    pub speed: f64,
    /// Close a connection on which the server has written nothing for this long, s (an
    /// idle or half-open connection, a request that never completes, a WebSocket client
    /// that stopped reading; docs/live.md).
    #[arg(long, default_value_t = crate::access::IDLE_TIMEOUT_S)]
    pub idle_timeout: f64,
    /// Folder for the session's `log.csv` (the columns of `track --obstacle`'s log; the
    /// rows while vented and idle included).
    #[arg(long, default_value = "serve-run")]
    pub out: PathBuf,
}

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

/// What the control thread is told.
#[derive(Debug, Clone, PartialEq)]
enum Command {
    Marker(Vector3<f64>),
    Obstacle(Option<Vector3<f64>>),
    Source(String),
    Start,
    Stop,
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

fn to_command(m: ClientMessage) -> Command {
    match m {
        ClientMessage::Marker { x, y, z } => Command::Marker(Vector3::new(x, y, z)),
        ClientMessage::Obstacle { x, y, z } => Command::Obstacle(Some(Vector3::new(x, y, z))),
        ClientMessage::ClearObstacle {} => Command::Obstacle(None),
        ClientMessage::Trajectory { name } => Command::Source(name),
        ClientMessage::Start {} => Command::Start,
        ClientMessage::Stop {} => Command::Stop,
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

/// One message of the state stream (docs/live.md).
#[derive(Debug, Clone, Serialize)]
struct StateMessage {
    r#type: &'static str,
    t: f64,
    tip: Option<[f64; 3]>,
    reference: [f64; 3],
    modified: [f64; 3],
    projected: [f64; 3],
    obstacle: Option<[f64; 3]>,
    #[serde(rename = "L")]
    distance: Option<f64>,
    w: f64,
    pressure: [f64; 3],
    pressure_measured: [f64; 3],
    error: Option<f64>,
    running: bool,
    source: String,
    /// The safety trip that stopped control, until the next start.
    trip: Option<String>,
    jitter: Option<softctl_lab::realtime::Jitter>,
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// A trajectory whose clock starts when it was picked.
struct Started {
    trajectory: Trajectory,
    t0: f64,
}

impl ReferenceSource for Started {
    fn position(&mut self, t: f64) -> Vector3<f64> {
        self.trajectory.position(t - self.t0)
    }
}

/// Identifies a model from a `seconds` staircase on the simulated unit `unit`, in memory.
pub fn identify_on_simulator(unit: u64, seed: u64, seconds: f64) -> Result<LearnedModel> {
    let dt = softctl_core::DT;
    let config = StaircaseConfig {
        seconds,
        hold: 3.0,
        p_min: 0.0,
        p_max: softctl_core::P_MAX_KPA,
        seed,
    };
    let staircase = Staircase::new(&config, dt).context("bad staircase")?;
    let mut sim = softctl_sim::Simulator::new(
        softctl_sim::SimParams::unit(unit),
        softctl_lab::collect::noise_seed(seed),
    )?;
    let mut m = sim.info().initial;
    let mut samples = Vec::with_capacity(staircase.len());
    for k in 0..staircase.len() {
        let command = PressureCommand::saturate(staircase.command(k), softctl_core::P_MAX_KPA)?;
        samples.push(Sample::new(&m, command));
        m = sim.step(command)?;
    }
    let data = Dataset {
        name: format!("{seconds} s staircase on sim unit {unit}"),
        samples,
        dt,
    };
    let settings = IdentifySettings {
        holdout: 0.0,
        ..IdentifySettings::default()
    };
    let rest = sim.info().initial.tip.unwrap_or_else(Vector3::zeros);
    let provenance = softctl_core::model::Provenance {
        seed: Some(seed),
        plant: Some(format!("sim unit {unit}")),
        ..softctl_core::model::Provenance::in_memory(&data.name, data.samples.len(), &settings)
    };
    let (_, model, _) = softctl_lab::identify::learn(
        &data,
        &settings,
        rest,
        provenance,
        &crate::progress::Bars::default(),
    )
    .context("cannot identify the start-up model")?;
    Ok(model)
}

/// Everything the control thread needs.
struct ControlContext {
    model: LearnedModel,
    args: Args,
    marker: SharedPoint,
    obstacle: SharedPoint,
    commands: mpsc::Receiver<Command>,
    state: watch::Sender<Arc<String>>,
    end: EndCell,
    ready: mpsc::SyncSender<Result<PlantInfo, String>>,
    log: LogWriter,
    gains: Gains,
}

/// Why the session ends, once decided: set by the server (a signal, its output failing),
/// by the control thread (a plant or log failure), or — through [`EndOnDrop`] — by a panic
/// of the control thread. The server shuts down as soon as it is set.
type EndCell = Arc<std::sync::Mutex<Option<TripReason>>>;

fn end_reason(end: &EndCell) -> Option<TripReason> {
    *end.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Sets `reason` unless a reason is already set.
fn end_with(end: &EndCell, reason: TripReason) {
    let mut e = end
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if e.is_none() {
        *e = Some(reason);
    }
}

/// Marks the session ended by a panic when the control thread unwinds (the plant, dropped
/// before it, has been vented and stopped by the supervisor), so the server stops too.
struct EndOnDrop(EndCell);

impl Drop for EndOnDrop {
    fn drop(&mut self) {
        end_with(&self.0, TripReason::Panic);
    }
}

/// How the control thread ended.
#[derive(Debug)]
enum End {
    /// Asked to (a signal, the server's output failing): the trip row is logged, vented.
    Stopped(TripReason),
    /// The plant or the log failed: the message; vented (tried).
    Fault(String),
    /// The plant never came up (reported through `ready`).
    NotStarted,
}

/// The control thread: opens the plant (it lives and dies on this thread), reports its
/// facts through `ready`, then runs the loop until the session's end is decided.
fn control_thread(c: ControlContext) -> End {
    let _end_on_drop = EndOnDrop(c.end.clone());
    let mut plant = match plant_spec::open(&c.args.plant, c.args.seed).and_then(|(p, _)| {
        plant_spec::same_period(&*p, &c.model, std::path::Path::new("the model"))?;
        Ok(p)
    }) {
        Ok(p) => {
            let _ = c.ready.send(Ok(p.info().clone()));
            p
        }
        Err(e) => {
            let _ = c.ready.send(Err(format!("{e:#}")));
            return End::NotStarted;
        }
    };
    let rest = plant.info().initial.tip.unwrap_or(c.model.rest);
    let config = ControllerConfig {
        gains: Some(c.gains),
        p_max: Some(plant.p_max()),
        ..ControllerConfig::default()
    };
    let obstacle_config = ObstacleConfig {
        distance_from: c.args.obstacle_distance.into(),
        ..ObstacleConfig::paper()
    };
    let chain = match ReferenceChain::new(Box::new(c.marker.clone()))
        .with_obstacle(Box::new(c.obstacle.clone()), obstacle_config)
    {
        Ok(chain) => chain.with_workspace(c.model.workspace),
        Err(e) => {
            let _ = c.state.send(Arc::new(
                json!({"type": "fault", "message": e.to_string()}).to_string(),
            ));
            let _ = plant.stop();
            end_with(&c.end, TripReason::PlantFailure);
            return End::Fault(e.to_string());
        }
    };
    let policy = softctl_lab::realtime::elevate();
    let controller = match Controller::<RealTimeInverter>::from_model(&c.model, config) {
        Ok(controller) => controller,
        Err(e) => {
            let _ = plant.stop();
            end_with(&c.end, TripReason::PlantFailure);
            return End::Fault(e.to_string());
        }
    };
    let guard = DivergenceGuard::for_workspace(&c.model.workspace, plant.dt());
    let mut lp = ClosedLoop::new(&*plant, controller, chain, 0.0).with_guard(Box::new(guard));
    // the loop starts vented and idle: nothing is commanded until the page says start
    lp.venting = true;
    let mut log = c.log;
    let mut source = "marker".to_string();
    let mut pacer = Pacer::new(
        Duration::try_from_secs_f64(plant.dt()).unwrap_or(Duration::from_millis(20)),
        Duration::from_micros(c.args.spin_us),
    );
    let mut jitter = None;
    let mut k = 0u64;
    let mut trip_text: Option<String> = None;
    let end = loop {
        // a signal, or the server's end: vent, and the row that says why
        if let Some(reason) = softctl_lab::stop::pending().or_else(|| end_reason(&c.end)) {
            if lp.trip().map(|t| t.reason) != Some(reason) {
                let _ = lp.abort(
                    &mut *plant,
                    &mut |row: &LoopRow| log.write_line(row.to_csv_line(true)),
                    reason,
                );
            }
            end_with(&c.end, reason);
            break End::Stopped(reason);
        }
        pacer.wait();
        // commands first, so a drag acts within the period it arrived in
        while let Ok(cmd) = c.commands.try_recv() {
            match cmd {
                Command::Marker(p) => {
                    let _ = c.marker.set(Some(p));
                    if source != "marker" {
                        source = "marker".into();
                        lp.chain.set_source(Box::new(c.marker.clone()));
                    }
                }
                Command::Obstacle(p) => {
                    let _ = c.obstacle.set(p);
                }
                Command::Source(name) => {
                    let traj = match name.as_str() {
                        "marker" => None,
                        "circle" => Trajectory::circle(&c.model.workspace, rest, 0.1).ok(),
                        other => {
                            let kind = match other {
                                "helix" => Kind::Helix,
                                "lemniscate" => Kind::Lemniscate,
                                _ => Kind::Staircase,
                            };
                            Trajectory::generate(
                                kind,
                                &c.model.workspace,
                                rest,
                                c.args.speed,
                                &TrajectoryConfig::default(),
                            )
                            .ok()
                        }
                    };
                    // a trajectory that cannot be built in this workspace leaves the marker
                    source = match traj {
                        Some(trajectory) => {
                            lp.chain.set_source(Box::new(Started {
                                trajectory,
                                t0: lp.time(),
                            }));
                            name
                        }
                        None => {
                            lp.chain.set_source(Box::new(c.marker.clone()));
                            "marker".into()
                        }
                    };
                }
                Command::Start => {
                    if lp.venting {
                        trip_text = None;
                        lp.resume();
                    }
                }
                Command::Stop => lp.venting = true,
            }
        }
        let mut last = None;
        let status = lp.step(&mut *plant, &mut |row: &LoopRow| -> std::io::Result<()> {
            last = Some(*row);
            log.write_line(row.to_csv_line(true))
        });
        let status = match status {
            Ok(s) => s,
            Err(e) => {
                let (message, reason) = match e {
                    RunError::Plant { t, source } => (
                        format!("plant failed at t = {t:.2} s: {source}"),
                        TripReason::PlantFailure,
                    ),
                    RunError::Log(e) => {
                        let _ = lp.vent(&mut *plant);
                        (
                            format!("cannot write the log: {e}"),
                            TripReason::OutputFailure,
                        )
                    }
                };
                let _ = c.state.send(Arc::new(
                    json!({"type": "fault", "message": message}).to_string(),
                ));
                end_with(&c.end, reason);
                break End::Fault(message);
            }
        };
        if let Status::Tripped(t) = status {
            trip_text = Some(format!("t = {:.2} s: {}", t.t, t.reason));
        }
        let Some(row) = last else { continue };
        k += 1;
        if k.is_multiple_of(50) {
            let mut j = pacer.take_window();
            j.policy.clone_from(&policy);
            jitter = Some(j);
        }
        let r = &row.reference;
        let msg = StateMessage {
            r#type: "state",
            t: row.row.t,
            tip: row.row.tip.as_ref().map(arr),
            reference: arr(&r.nominal),
            modified: arr(&r.modified),
            projected: arr(&r.projected),
            obstacle: r.obstacle.as_ref().map(arr),
            distance: row.tip_obstacle_distance(),
            w: r.weight(),
            pressure: arr(&row.row.command),
            pressure_measured: arr(&lp.measurement().pressure),
            error: row.row.tip.map(|p| (r.projected - p).norm()),
            running: !lp.venting,
            source: source.clone(),
            trip: trip_text.clone(),
            jitter: jitter.clone(),
        };
        if let Ok(text) = serde_json::to_string(&msg) {
            c.state.send_replace(Arc::new(text));
        }
    };
    // the vent was sent (the trip, the abort, or tried by the supervisor on a failure); end
    // the plant session (one more vent, then `stop`)
    let _ = plant.stop();
    let _ = log.finish();
    end
}

/// State shared by the HTTP handlers.
#[derive(Clone)]
struct App {
    hello: Arc<String>,
    state: watch::Receiver<Arc<String>>,
    commands: mpsc::SyncSender<Command>,
}

async fn page() -> Html<&'static str> {
    Html(PAGE)
}

async fn ws(upgrade: WebSocketUpgrade, State(app): State<App>) -> Response {
    // the protocol limit is generous so that an oversized message gets a reply, not a
    // dropped connection; the application limit is MAX_MESSAGE_BYTES
    upgrade
        .max_message_size(64 * 1024)
        .max_frame_size(64 * 1024)
        .on_upgrade(move |socket| session(socket, app))
        .into_response()
}

fn error_text(message: &str) -> String {
    json!({"type": "error", "message": message}).to_string()
}

async fn session(mut socket: WebSocket, app: App) {
    if socket
        .send(Message::Text(app.hello.as_str().into()))
        .await
        .is_err()
    {
        return;
    }
    let mut state = app.state.clone();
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
                                Ok(m) => match app.commands.try_send(to_command(m)) {
                                    Ok(()) => None,
                                    Err(_) => Some(error_text("control loop busy or stopped; message dropped")),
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

/// `softctl serve`.
pub fn run(args: Args) -> Result<()> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        bail!(
            "--speed must be a positive number of mm/s, got {}",
            args.speed
        );
    }
    if !(args.idle_timeout.is_finite() && (0.1..=600.0).contains(&args.idle_timeout)) {
        bail!(
            "--idle-timeout must be within 0.1 to 600 s, got {}",
            args.idle_timeout
        );
    }
    let idle = Duration::from_secs_f64(args.idle_timeout);
    let (model, model_note) = match &args.model {
        Some(path) => (read_model(path)?, format!("model {}", path.display())),
        None => {
            if args.plant.plant != "sim" {
                bail!(
                    "--plant {} needs --model: a model is identified on the fly only for the simulator",
                    args.plant.plant
                );
            }
            if !(args.identify_seconds.is_finite()
                && (30.0..=3600.0).contains(&args.identify_seconds))
            {
                bail!(
                    "--identify-seconds must be within 30 to 3600 s, got {}",
                    args.identify_seconds
                );
            }
            note!(
                "no --model: identifying one from a {} s simulated staircase on unit {}",
                args.identify_seconds,
                args.plant.unit
            );
            (
                identify_on_simulator(args.plant.unit, args.seed, args.identify_seconds)?,
                format!(
                    "identified at start-up from a {} s staircase on sim unit {}",
                    args.identify_seconds, args.plant.unit
                ),
            )
        }
    };
    // the gains, checked on the model before the plant is opened (on the circle the live
    // view offers, from the model's rest pose)
    let (gains, _) = softctl_lab::gains::resolve(&args.gains, &model)?;
    let circle = Trajectory::circle(&model.workspace, model.rest, 0.1)?;
    let check = softctl_lab::gains::check(
        &model,
        &gains,
        softctl_core::control::feedback::FeedbackMap::Jacobian,
        false,
        &softctl_core::analysis::tuning::task_of(&model, &circle, "circle"),
        args.gains.allow_unstable,
    )?;
    let (cmd_tx, cmd_rx) = mpsc::sync_channel(256);
    let (state_tx, state_rx) = watch::channel(Arc::new(String::new()));
    let (ready_tx, ready_rx) = mpsc::sync_channel(1);
    let end: EndCell = Arc::new(std::sync::Mutex::new(None));
    let marker = SharedPoint::new(None);
    let obstacle = SharedPoint::new(None);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let log_path = args.out.join("log.csv");
    let mut log = LogWriter::new(
        std::io::LineWriter::new(
            std::fs::File::create(&log_path)
                .with_context(|| format!("cannot write {}", log_path.display()))?,
        ),
        true,
    );
    log.write_line(format!("{}\n", obstacle_log_header()))
        .with_context(|| format!("cannot write {}", log_path.display()))?;
    let ctx = ControlContext {
        gains,
        log,
        model: model.clone(),
        args: args.clone(),
        marker: marker.clone(),
        obstacle,
        commands: cmd_rx,
        state: state_tx,
        end: end.clone(),
        ready: ready_tx,
    };
    let control = std::thread::Builder::new()
        .name("softctl-control".into())
        .spawn(move || control_thread(ctx))
        .context("cannot start the control thread")?;
    let info = match ready_rx.recv() {
        Ok(Ok(info)) => info,
        Ok(Err(e)) => {
            let _ = control.join();
            bail!("{e}");
        }
        Err(_) => {
            let _ = control.join();
            bail!("the control thread ended before the plant was up");
        }
    };
    let rest = info
        .initial
        .tip
        .unwrap_or_else(|| model.map.predict(&Vector3::zeros()));
    // the marker starts in the middle of the reachable band above the rest pose
    let marker_start = ReachableBand::new(&model.workspace, rest)
        .map(|b| {
            let (x, y) = b.axis();
            Vector3::new(x, y, 0.5 * (b.floor() + b.ceiling(x, y)))
        })
        .unwrap_or(rest);
    let _ = marker.set(Some(marker_start));
    let obstacle_config = ObstacleConfig::paper();
    let hello = json!({
        "type": "hello",
        "dt": info.dt,
        "p_max": info.p_max.min(model.p_max),
        "workspace": model.workspace,
        "rest": arr(&rest),
        "marker": arr(&marker_start),
        "r_in": obstacle_config.r_in,
        "r_out": obstacle_config.r_out,
        "obstacle_distance": format!("{:?}", args.obstacle_distance).to_lowercase(),
        "trajectories": ["marker", "circle", "helix", "lemniscate", "staircase"],
        "plant": info.description,
        "model": model_note,
        "gains": softctl_lab::gains::GainsFile::from(&gains),
        "rho_A_aug": check.rho,
        "limits": {"max_message_bytes": MAX_MESSAGE_BYTES, "rate_per_s": RATE_LIMIT, "burst": RATE_BURST, "max_coordinate": MAX_COORDINATE},
    })
    .to_string();
    let app = App {
        hello: Arc::new(hello),
        state: state_rx,
        commands: cmd_tx,
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let served = runtime.block_on(async {
        let addr = SocketAddr::new(args.bind, args.port);
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("cannot listen on {addr}"))?;
        let local = listener.local_addr()?;
        let access = Arc::new(
            crate::access::Access::for_bind(local)
                .context("cannot draw the page's token from /dev/urandom")?,
        );
        let router = Router::new()
            .route("/", get(page))
            .route("/ws", get(ws))
            .with_state(app)
            .layer(axum::middleware::from_fn_with_state(
                access.clone(),
                crate::access::guard,
            ));
        let url = match access.token() {
            Some(token) => format!("http://{local}/?token={token}"),
            None => format!("http://{local}/"),
        };
        outln!(
            "softctl serve: {url} ({model_note}; plant: {})",
            args.plant.plant
        )?;
        let listener = crate::access::Guarded::new(listener, idle);
        let end_server = end.clone();
        axum::serve(listener, router)
            .with_graceful_shutdown(async move {
                while softctl_lab::stop::pending().is_none() && end_reason(&end_server).is_none() {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            })
            .await
            .context("server failed")
    });
    // the loop ends for the signal, or because the server did (its output, its failure)
    end_with(
        &end,
        softctl_lab::stop::pending().unwrap_or(TripReason::OutputFailure),
    );
    drop(runtime);
    let log_note = format!("the log is in {}", log_path.display());
    match control.join() {
        Err(_) => {
            bail!("the control loop failed (a panic), the plant vented and stopped; {log_note}")
        }
        Ok(End::Fault(message)) => {
            bail!("{message}; a vent was tried and the plant stopped; {log_note}")
        }
        Ok(End::NotStarted) => bail!("the plant was not started"),
        Ok(End::Stopped(reason)) => {
            served?;
            bail!("stopped: {reason}, the plant vented and stopped; {log_note}")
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
    fn the_bucket_limits_bursts() {
        let mut b = Bucket::new();
        let taken = (0..200).filter(|_| b.take()).count();
        assert!((50..=52).contains(&taken), "{taken}");
    }

    #[test]
    fn the_page_is_self_contained() {
        for needle in ["http://", "https://", "<link", "src=\"", "import "] {
            assert!(!PAGE.contains(needle), "page refers to `{needle}`");
        }
        assert!(PAGE.contains("/ws"));
    }
}
