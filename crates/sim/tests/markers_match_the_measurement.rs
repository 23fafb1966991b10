//! `Simulator::markers()`: the raw markers behind each measurement. A rig emulator streams
//! them as motion capture, so they must give back exactly the simulator's own tip, mark
//! exactly the frames it drops, and arrive one frame per 20 ms on either stepping path (or
//! one per camera period at another rate).

use approx::assert_relative_eq;
use nalgebra::Vector3;
use softctl_core::{Plant, PressureCommand};
use softctl_sim::mocap::frame_position;
use softctl_sim::{MarkerFrame, SimParams, Simulator};

fn tip_of(m: &MarkerFrame) -> Vector3<f64> {
    let mm = |v: &[Vector3<f64>; 3]| v.map(|x| x / 1e3);
    frame_position(&mm(&m.base), &mm(&m.tip_markers)) * 1e3
}

#[test]
fn markers_give_the_measured_tip_and_its_dropouts() {
    let mut params = SimParams::unit(3);
    // many dropouts and bursts, so both kinds occur in a short run
    params.mocap.drop = 0.05;
    params.mocap.occ_rate = 0.5;
    let mut sim = Simulator::new(params, 11).unwrap();
    let cmd = PressureCommand::saturate([90.0, 20.0, 140.0], 241.0).unwrap();
    let (mut dropped, mut occluded, mut valid) = (0, 0, 0);
    let mut last = sim.markers().number;
    for _ in 0..500 {
        let m = sim.step(cmd).unwrap();
        let f = *sim.markers();
        assert_eq!(f.number, last + 1, "one new frame per 20 ms step");
        last = f.number;
        assert_eq!(m.tip, f.tip, "the measurement is the frame's tip");
        let missing = f.dropped.iter().chain(&f.occluded).any(|&x| x);
        assert_eq!(f.tip.is_none(), missing);
        if let Some(tip) = f.tip {
            assert_relative_eq!(tip_of(&f), tip, epsilon = 1e-9);
            valid += 1;
        }
        dropped += usize::from(f.dropped.iter().any(|&x| x));
        occluded += usize::from(f.occluded.iter().any(|&x| x));
        // the frame seen at t_{k+1} was exposed at t_k (8 ms latency)
        assert_relative_eq!(f.t, m.t - 0.02, epsilon = 1e-9);
    }
    assert!(
        dropped > 20 && occluded > 5 && valid > 250,
        "{dropped} {occluded} {valid}"
    );
}

#[test]
fn the_inner_loop_delivers_frames_as_the_plant_does() {
    // stepping 1 ms at a time (as the valve-box emulator does) sees the same frames, each
    // delivered 8 ms after its exposure
    let params = SimParams::unit(0);
    let mut a = Simulator::new(params.clone(), 5).unwrap();
    let mut b = Simulator::new(params, 5).unwrap();
    assert_eq!(a.markers(), b.markers());
    let p = [120.0, 0.0, 60.0];
    let cmd = PressureCommand::saturate(p, 241.0).unwrap();
    let mut arrivals = Vec::new();
    for k in 0..40 {
        let mut seen = b.markers().number;
        for ms in 1..=20 {
            b.step_inner_kpa(p);
            if b.markers().number != seen {
                seen = b.markers().number;
                arrivals.push(ms);
            }
        }
        a.step(cmd).unwrap();
        assert_eq!(a.markers(), b.markers(), "step {k}");
        assert_eq!(a.time().to_bits(), b.time().to_bits());
    }
    assert!(arrivals.iter().all(|&ms| ms == 8), "{arrivals:?}");
    assert_eq!(arrivals.len(), 40);
}

#[test]
fn frame_times_count_from_t0() {
    let sim = Simulator::new(SimParams::default(), 0).unwrap();
    let f = sim.markers();
    // the initial frame was exposed one period before t = 0, after the 5 s pre-roll
    assert_relative_eq!(f.t, -0.02, epsilon = 1e-12);
    assert_eq!(f.number, 5000 / 20 - 1);
    let rest = sim.info().initial.tip.unwrap();
    assert_relative_eq!(tip_of(f), rest, epsilon = 1e-9);
}

#[test]
fn cameras_at_120_hz_stream_every_period_stamped_exactly() {
    // a Motive stream at 120 Hz (rig-sim --rate 120): frames numbered in order, stamped
    // n/120 s, each delivered 8 ms after the 1 ms step that exposed it (8 or 9 ms apart)
    let period = 1.0 / 120.0;
    let mut sim = Simulator::with_camera_period(SimParams::unit(2), 4, period).unwrap();
    assert_relative_eq!(sim.camera_period(), period);
    let first = *sim.markers();
    assert!(first.t < 0.0 && first.t > -period - 0.009, "{}", first.t);
    let p = [100.0, 30.0, 0.0];
    let mut frames = vec![first];
    let mut arrivals = Vec::new();
    for ms in 1..=1200 {
        sim.step_inner_kpa(p);
        let f = *sim.markers();
        if f.number != frames.last().unwrap().number {
            frames.push(f);
            arrivals.push(ms);
        }
    }
    assert_eq!(frames.len(), 1 + 144, "1.2 s at 120 Hz");
    for w in frames.windows(2) {
        assert_eq!(w[1].number, w[0].number + 1);
        assert_relative_eq!(w[1].t - w[0].t, period, epsilon = 1e-9);
    }
    for (f, ms) in frames[1..].iter().zip(&arrivals) {
        // delivered at the exposure's step (within 1 ms after n/120) plus 8 ms
        let late = f64::from(*ms) * 1e-3 - f.t; // t = 0 was at ms 0
        assert!((0.008 - 1e-9..0.009 + 1e-9).contains(&late), "{late}");
        if let Some(tip) = f.tip {
            assert_relative_eq!(tip_of(f), tip, epsilon = 1e-9);
        }
    }
    assert!(
        arrivals
            .windows(2)
            .all(|w| (8..=9).contains(&(w[1] - w[0])))
    );
    assert!(Simulator::with_camera_period(SimParams::unit(2), 4, 0.001).is_err());
}
