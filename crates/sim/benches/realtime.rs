//! Real-time factor of the simulator: full 1 kHz physics (RK4, inner PI, tube delay,
//! mocap), one 50 Hz plant step and whole staircase runs of growing length.
//!
//! `cargo bench -p softctl-sim` — the acceptance target is ≥ 500× real time, i.e. a 500 s
//! staircase in under 1 s on one core.

#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softctl_core::{Plant, PressureCommand};
use softctl_sim::{SimParams, Simulator};

fn staircase_run(sim: &mut Simulator, seconds: f64) {
    let levels = [
        [0.0, 0.0, 0.0],
        [200.0, 30.0, 120.0],
        [50.0, 241.0, 10.0],
        [141.0, 141.0, 141.0],
    ];
    let steps = (seconds / 0.02).round() as usize;
    for k in 0..steps {
        let cmd = PressureCommand::saturate(levels[(k / 150) % levels.len()], 241.0).unwrap();
        std::hint::black_box(sim.step(cmd).unwrap());
    }
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("simulator");
    let base = Simulator::new(SimParams::default(), 0).unwrap();
    g.throughput(Throughput::Elements(20));
    g.bench_function("plant_step_20ms", |b| {
        let mut sim = base.clone();
        let cmd = PressureCommand::saturate([120.0, 60.0, 200.0], 241.0).unwrap();
        b.iter(|| std::hint::black_box(sim.step(cmd).unwrap()))
    });
    g.sample_size(10);
    for seconds in [10.0, 100.0, 500.0] {
        // throughput in simulated milliseconds: criterion's elements/s ÷ 1000 is the
        // real-time factor
        g.throughput(Throughput::Elements((seconds * 1000.0) as u64));
        g.bench_with_input(
            BenchmarkId::new("staircase_seconds", seconds as u64),
            &seconds,
            |b, &s| {
                b.iter(|| {
                    let mut sim = base.clone();
                    staircase_run(&mut sim, s)
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
