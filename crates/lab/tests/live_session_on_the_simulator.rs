//! A live session on the built-in simulator through the library alone (no binary, no HTTP):
//! the model identified at start-up, control started, the virtual marker moved — the tip
//! follows it —, a trajectory picked, control stopped — the chambers vent —, and `stop`
//! ends the session vented with a complete log whose last row names the reason.
#![allow(clippy::float_cmp)] // a vented command is exactly 0 kPa

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use softctl_core::runtime::closed_loop::{TripReason, obstacle_log_header};
use softctl_lab::live::{Ending, LiveEvent, LiveSession, LiveSpec, LiveState, Source};
use softctl_lab::observe::Silent;

/// The latest state and the faults the sink heard.
#[derive(Default)]
struct Heard {
    last: Option<LiveState>,
    periods: usize,
    faults: Vec<String>,
}

fn v(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

/// Waits (on the wall clock: the loop runs in real time) until `ok` holds for the latest
/// state, or panics after `seconds` with `what` and that state.
fn wait_for(
    heard: &Mutex<Heard>,
    seconds: f64,
    what: &str,
    ok: impl Fn(&LiveState) -> bool,
) -> LiveState {
    let start = Instant::now();
    loop {
        {
            let h = heard.lock().unwrap();
            assert!(h.faults.is_empty(), "{:?}", h.faults);
            if let Some(s) = h.last.as_ref().filter(|s| ok(s)) {
                return s.clone();
            }
            assert!(
                start.elapsed().as_secs_f64() < seconds,
                "{what}: not within {seconds} s; last state {:?}",
                h.last
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn the_marker_moves_the_tip_and_stop_vents_with_a_complete_log() {
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("live-session-sim");
    let _ = std::fs::remove_dir_all(&out);
    let spec = LiveSpec {
        identify_seconds: 150.0,
        out: out.clone(),
        ..LiveSpec::default()
    };
    let heard = Arc::new(Mutex::new(Heard::default()));
    let sink = heard.clone();
    let session = LiveSession::start(&spec, &Silent, move |event: &LiveEvent| {
        let mut h = sink.lock().unwrap();
        match event {
            LiveEvent::State(s) => {
                h.last = Some(s.clone());
                h.periods += 1;
            }
            LiveEvent::Fault(m) => h.faults.push(m.clone()),
        }
    })
    .expect("start the live session");
    let facts = session.facts().clone();
    assert_eq!(facts.dt, 0.02);
    assert!(facts.rho < 1.0, "{facts:?}");
    assert!(facts.model.contains("identified at start-up"), "{facts:?}");
    let controls = session.controls();

    // it starts vented and idle, the marker in the band above the rest pose
    // (the first periods may run before the marker is placed)
    let idle = wait_for(&heard, 10.0, "the marker placed", |s| {
        (v(s.reference) - facts.marker).norm() < 1e-9
    });
    assert!(!idle.running && idle.pressure == [0.0; 3], "{idle:?}");
    assert_eq!(idle.source, Source::Marker);
    let rest_error = (facts.marker - facts.rest).norm();
    assert!(
        rest_error > 5.0,
        "the marker starts at the rest pose: {facts:?}"
    );

    // control on: the tip goes to the marker
    controls.start_control().unwrap();
    let at = wait_for(&heard, 15.0, "the tip at the marker", |s| {
        s.running && s.error.is_some_and(|e| e < 2.0)
    });

    // the marker moved halfway to the rest pose, well away from the tip: it follows
    let target = facts.marker + 0.5 * (facts.rest - facts.marker);
    let away = (v(at.tip.unwrap()) - target).norm();
    assert!(away > 5.0, "{away} mm: {at:?}");
    controls.set_marker(target).unwrap();
    let moved = wait_for(&heard, 15.0, "the tip at the moved marker", |s| {
        (v(s.reference) - target).norm() < 1e-9
            && s.tip.is_some_and(|p| (v(p) - target).norm() < 2.0)
    });
    assert!(moved.running && moved.trip.is_none(), "{moved:?}");
    // and holds there (the period's jitter is measured from the 50th period on)
    let held = wait_for(&heard, 10.0, "the tip held at the moved marker", |s| {
        s.jitter.is_some() && s.tip.is_some_and(|p| (v(p) - target).norm() < 2.0)
    });
    assert!(held.t > moved.t && held.running, "{held:?}");

    // a trajectory, then the obstacle on the tip's path, then control off: vented
    controls.set_source(Source::Circle).unwrap();
    wait_for(&heard, 5.0, "the circle", |s| s.source == Source::Circle);
    controls.set_obstacle(Some(target)).unwrap();
    wait_for(&heard, 5.0, "the obstacle", |s| {
        s.obstacle.is_some_and(|o| (v(o) - target).norm() < 1e-9)
    });
    controls.stop_control().unwrap();
    let vented = wait_for(&heard, 5.0, "the vent", |s| !s.running);
    assert_eq!(vented.pressure, [0.0; 3], "{vented:?}");
    assert_eq!(session.ended(), None);

    // the end: asked to, vented, the plant stopped and the log complete
    let periods = heard.lock().unwrap().periods;
    let end = session.stop(TripReason::Interrupted);
    assert_eq!(
        end.ending,
        Ending::Stopped(TripReason::Interrupted),
        "{end:?}"
    );
    assert!(end.log_complete && end.plant_stopped, "{end:?}");
    assert_eq!(end.log, out.join("log.csv"));
    let log = std::fs::read_to_string(&end.log).unwrap();
    let lines: Vec<&str> = log.lines().collect();
    assert_eq!(lines[0], obstacle_log_header());
    // every period is a row, and one more: the trip row of the stop
    assert!(
        lines.len() > periods,
        "{} rows, {periods} periods",
        lines.len()
    );
    let last: Vec<&str> = lines.last().unwrap().split(',').collect();
    assert_eq!(last[19], "trip:interrupted", "{last:?}");
    assert_eq!(&last[13..16], &["0.000", "0.000", "0.000"], "{last:?}");
    assert!(heard.lock().unwrap().faults.is_empty());
}
