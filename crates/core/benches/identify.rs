#![allow(missing_docs)] // criterion_group! generates an undocumented pub fn

//! Identification cost against record length: the paper's fit (equilibria, static map
//! d = 2, residuals, EDMDc t_r = 2) on 25k, 100k and 1M samples, and the full report
//! (Table I d = 1-4 with 5-fold CV, held-out prediction, workspace) on 25k.
//!
//! Data: the committed 150 s fixture (simulated unit 1, with dropouts) repeated end to end
//! with its times shifted, so every size is a realistic staircase record.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softctl_core::identify::dataset::{Dataset, Sample};
use softctl_core::identify::residual::{fit_residual_model, residuals};
use softctl_core::identify::static_map::{equilibria, fit_static_map};
use softctl_core::identify::{IdentifySettings, identify};

fn record(n: usize) -> Dataset {
    let text = include_str!("../tests/fixtures/staircase_unit1_150s.csv");
    let base = Dataset::parse_csv("fixture", text, 0.02).unwrap().samples;
    let samples: Vec<Sample> = (0..n)
        .map(|k| Sample {
            t: k as f64 * 0.02,
            ..base[k % base.len()]
        })
        .collect();
    Dataset::from_samples(
        "bench",
        samples,
        0.02,
        softctl_core::identify::dataset::Layout::PAPER,
    )
}

/// The paper's identification: eq. (1)-(5) and (7)-(11).
fn fit(d: &Dataset) -> f64 {
    let eq = equilibria(&d.samples, d.dt);
    let map = fit_static_map(
        &eq,
        2,
        1e-4,
        241.0,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    let r = residuals(&d.samples, &map);
    let m = fit_residual_model(
        &d.samples,
        &r,
        0..d.samples.len(),
        2,
        1e-4,
        softctl_core::chambers::Outputs::SPATIAL,
    )
    .unwrap();
    m.a[(0, 0)]
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("identify");
    g.sample_size(20);
    for n in [25_000usize, 100_000, 1_000_000] {
        let d = record(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("fit_d2_tr2", n), &d, |b, d| {
            b.iter(|| std::hint::black_box(fit(d)))
        });
    }
    let d = record(25_000);
    g.bench_function("full_report_25000", |b| {
        b.iter(|| std::hint::black_box(identify(&d, &IdentifySettings::default()).unwrap().rho_a))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
