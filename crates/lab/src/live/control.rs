//! The control thread of a live session: opens the plant (it lives and dies on this thread),
//! runs the closed loop on the wall clock, applies the operator's commands at the start of
//! each period, and ends — venting — once the session's end is decided.

use std::sync::mpsc;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use nalgebra::Vector3;
use softctl_core::control::controller::{Controller, ControllerConfig};
use softctl_core::control::feedback::Gains;
use softctl_core::control::inversion::RealTimeInverter;
use softctl_core::model::LearnedModel;
use softctl_core::reference::chain::{ReferenceChain, ReferenceSource, SharedPoint};
use softctl_core::reference::obstacle::ObstacleConfig;
use softctl_core::reference::trajectory::Trajectory;
use softctl_core::runtime::closed_loop::{
    ClosedLoop, DivergenceGuard, LoopRow, RunError, Status, TripReason,
};
use softctl_core::{Plant, PlantInfo};

use super::{Ending, LiveEvent, LiveSpec, LiveState, Source};
use crate::plant_spec;
use crate::realtime::Pacer;
use crate::runlog::LogWriter;

/// What the control thread is told.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Command {
    Marker(Vector3<f64>),
    Obstacle(Option<Vector3<f64>>),
    Source(Source),
    Start,
    Stop,
}

/// Why the session ends, once decided: set by the front end ([`super::LiveSession::stop`]),
/// by the control thread (a plant or log failure), or — through [`EndOnDrop`] — by a panic
/// of the control thread.
pub(super) type EndCell = Arc<Mutex<Option<TripReason>>>;

pub(super) fn end_reason(end: &EndCell) -> Option<TripReason> {
    *end.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Sets `reason` unless a reason is already set.
pub(super) fn end_with(end: &EndCell, reason: TripReason) {
    let mut e = end.lock().unwrap_or_else(PoisonError::into_inner);
    if e.is_none() {
        *e = Some(reason);
    }
}

/// Marks the session ended by a panic when the control thread unwinds (the plant, dropped
/// before it, has been vented and stopped by the supervisor), so the front end stops too.
struct EndOnDrop(EndCell);

impl Drop for EndOnDrop {
    fn drop(&mut self) {
        end_with(&self.0, TripReason::Panic);
    }
}

/// Everything the control thread needs.
pub(super) struct Context {
    pub model: LearnedModel,
    pub spec: LiveSpec,
    pub obstacle_config: ObstacleConfig,
    pub marker: SharedPoint,
    pub obstacle: SharedPoint,
    pub commands: mpsc::Receiver<Command>,
    pub sink: Box<dyn FnMut(&LiveEvent) + Send>,
    pub end: EndCell,
    pub ready: mpsc::SyncSender<Result<PlantInfo, String>>,
    pub log: LogWriter,
    pub gains: Gains,
}

/// How the control thread ended.
#[derive(Debug)]
pub(super) struct Thread {
    pub ending: Ending,
    pub log_complete: bool,
    pub plant_stopped: bool,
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

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The trajectory of `source` in `model`'s workspace from `rest` at `speed`, as `softctl
/// track` builds it (`None`: the marker, or a trajectory that cannot be built there).
fn trajectory(
    source: Source,
    model: &LearnedModel,
    rest: Vector3<f64>,
    speed: f64,
) -> Option<Trajectory> {
    match source {
        Source::Marker => None,
        named => crate::track::trajectory(named.name(), model, Some(rest), speed).ok(),
    }
}

/// Stops the plant session (one more vent, then `stop`) and finishes the log.
fn close(plant: &mut dyn Plant, log: &mut LogWriter, ending: Ending) -> Thread {
    let plant_stopped = plant.stop().is_ok();
    let log_complete = log.finish().is_ok();
    Thread {
        ending,
        log_complete,
        plant_stopped,
    }
}

/// The control thread: opens the plant, reports its facts through `ready`, then runs the
/// loop until the session's end is decided.
pub(super) fn run(c: Context) -> Thread {
    let Context {
        model,
        spec,
        obstacle_config,
        marker,
        obstacle,
        commands,
        mut sink,
        end,
        ready,
        mut log,
        gains,
    } = c;
    let _end_on_drop = EndOnDrop(end.clone());
    let mut plant = match plant_spec::open(&spec.plant, spec.seed).and_then(|(p, _)| {
        plant_spec::same_channels(&*p, &model, std::path::Path::new("the model"))?;
        plant_spec::same_period(&*p, &model, std::path::Path::new("the model"))?;
        Ok(p)
    }) {
        Ok(p) => {
            let _ = ready.send(Ok(p.info().clone()));
            p
        }
        Err(e) => {
            let message = crate::observe::one_line(&e);
            let _ = ready.send(Err(message.clone()));
            return Thread {
                ending: Ending::Fault(message),
                log_complete: log.finish().is_ok(),
                plant_stopped: false,
            };
        }
    };
    let rest = plant.info().initial.tip.unwrap_or(model.rest);
    let config = ControllerConfig {
        gains: Some(gains),
        p_max: Some(plant.p_max()),
        ..ControllerConfig::default()
    };
    let chain = match ReferenceChain::new(Box::new(marker.clone()))
        .with_obstacle(Box::new(obstacle.clone()), obstacle_config)
    {
        Ok(chain) => chain.with_workspace(model.workspace),
        Err(e) => {
            sink(&LiveEvent::Fault(e.to_string()));
            let closed = close(&mut *plant, &mut log, Ending::Fault(e.to_string()));
            end_with(&end, TripReason::PlantFailure);
            return closed;
        }
    };
    let policy = crate::realtime::elevate();
    let controller = match Controller::<RealTimeInverter>::from_model(&model, config) {
        Ok(controller) => controller,
        Err(e) => {
            let closed = close(&mut *plant, &mut log, Ending::Fault(e.to_string()));
            end_with(&end, TripReason::PlantFailure);
            return closed;
        }
    };
    let guard = DivergenceGuard::for_workspace(&model.workspace, plant.dt());
    let mut lp = ClosedLoop::new(&*plant, controller, chain, 0.0).with_guard(Box::new(guard));
    // the loop starts vented and idle: nothing is commanded until the operator says start
    lp.venting = true;
    let mut source = Source::Marker;
    let mut pacer = Pacer::new(
        Duration::try_from_secs_f64(plant.dt()).unwrap_or(Duration::from_millis(20)),
        Duration::from_micros(spec.spin_us),
    );
    let mut jitter = None;
    let mut k = 0u64;
    let mut trip_text: Option<String> = None;
    let ending = loop {
        // a stop request, or the session's end: vent, and the row that says why
        if let Some(reason) = crate::stop::pending().or_else(|| end_reason(&end)) {
            if lp.trip().map(|t| t.reason) != Some(reason) {
                let _ = lp.abort(
                    &mut *plant,
                    &mut |row: &LoopRow| log.write_line(row.to_csv_line(true)),
                    reason,
                );
            }
            end_with(&end, reason);
            break Ending::Stopped(reason);
        }
        pacer.wait();
        // commands first, so a drag acts within the period it arrived in
        while let Ok(cmd) = commands.try_recv() {
            match cmd {
                Command::Marker(p) => {
                    let _ = marker.set(Some(p));
                    if source != Source::Marker {
                        source = Source::Marker;
                        lp.chain.set_source(Box::new(marker.clone()));
                    }
                }
                Command::Obstacle(p) => {
                    let _ = obstacle.set(p);
                }
                Command::Source(picked) => {
                    // a trajectory that cannot be built in this workspace leaves the marker
                    source = match trajectory(picked, &model, rest, spec.speed) {
                        Some(trajectory) => {
                            lp.chain.set_source(Box::new(Started {
                                trajectory,
                                t0: lp.time(),
                            }));
                            picked
                        }
                        None => {
                            lp.chain.set_source(Box::new(marker.clone()));
                            Source::Marker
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
                sink(&LiveEvent::Fault(message.clone()));
                end_with(&end, reason);
                break Ending::Fault(message);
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
        sink(&LiveEvent::State(LiveState {
            t: row.row.t,
            tip: row.row.tip.as_ref().map(arr),
            reference: arr(&r.nominal),
            modified: arr(&r.modified),
            projected: arr(&r.projected),
            obstacle: r.obstacle.as_ref().map(arr),
            distance: row.tip_obstacle_distance(),
            w: r.weight(),
            pressure: row.row.command.as_slice().to_vec(),
            pressure_measured: lp.measurement().pressure.as_slice().to_vec(),
            error: row.row.tip.map(|p| (r.projected - p).norm()),
            running: !lp.venting,
            source,
            trip: trip_text.clone(),
            jitter: jitter.clone(),
        }));
    };
    // the vent was sent (the trip, the abort, or tried by the supervisor on a failure); end
    // the plant session (one more vent, then `stop`)
    close(&mut *plant, &mut log, ending)
}
