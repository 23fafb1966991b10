//! A record in the shape of Bruder et al.'s pneumatic-arm data (RSS 2019, T-RO 2021): three
//! inputs in [0, 7], a planar tip, about 12 Hz with jittered row times, 13 training and 4
//! validation episodes of ramps. softctl reads it at the median row interval and resamples
//! every episode onto that period's grid (dataset.rs); its identification of the paper
//! structure on the training episodes, and that model's prediction errors on the
//! validation episodes, must match the numpy reference `reference/paper_structure.py`,
//! which mirrors the resampling rule, to 1e-6.
//!
//! The fixtures and how they were made (the simulator, driven over `softctl serve-plant` at
//! 50 Hz with per-chamber ramps between random levels in [0, 241] kPa, each row's command
//! held until the next row, the rows chosen 3 to 9 periods apart, 89 % of them 4 = 0.08 s;
//! inputs u = 7 P / 241; see the script's docstring):
//!
//! ```text
//! cargo build --release -p softctl
//! python3 reference/bruder_like.py ./target/release/softctl --out /tmp/bruder_fix --seed 1 \
//!     --seconds-min 35 --seconds-max 45
//! F=crates/core/tests/fixtures
//! cp /tmp/bruder_fix/train.csv $F/bruder_like_train.csv
//! cp /tmp/bruder_fix/validate.csv $F/bruder_like_validate.csv
//! # the .mat written beside them converts back to the same bytes
//! python3 reference/mat_to_csv.py /tmp/bruder_fix/bruder_like.mat --var train | cmp - $F/bruder_like_train.csv
//! python3 reference/paper_structure.py $F/bruder_like_train.csv --p-max 7 --degree 2 \
//!     --history 2 --predict $F/bruder_like_validate.csv > $F/bruder_like_train.json
//! # the resampling's corner cases, compared sample by sample
//! python3 reference/jitter_edges.py > $F/bruder_like_edges.csv
//! python3 reference/paper_structure.py $F/bruder_like_edges.csv --record-only \
//!     > $F/bruder_like_edges.json
//! ```
//!
//! (numpy 2.4.6.) The row intervals: 0.06 to 0.18 s around a 0.08 s median (Bruder's: 0.054
//! to 0.182 s around 0.083 s), 11.0 % of them more than 1 % off the median (Bruder's 11 %),
//! 10.6 % off a whole number of periods (the 0.16 s ones are two).
//!
//! Tolerance as in paper_structure_matches_numpy.rs: every entry a of a quantity must
//! satisfy |a − b| ≤ 1e-6 · max(|b|, 1e-3 · max |b| over the quantity); counts, the static
//! source and the basis exponents must be equal; the interval statistics, computed from the
//! same parsed doubles in the same order, must be equal to 1e-12.
//! `cargo test -p softctl-core --test bruder_like_matches_numpy -- --nocapture` prints the
//! measured largest relative differences and the validation errors.

mod numpy_check;

use std::ops::Range;

use nalgebra::DMatrix;
use serde_json::Value;
use softctl_core::identify::dataset::{Dataset, Timing};
use softctl_core::identify::residual::pooled_prediction_errors;
use softctl_core::identify::static_map::Rmse;
use softctl_core::identify::{IdentifySettings, identify, within_episodes};

use numpy_check::Check;

const TRAIN: &str = include_str!("fixtures/bruder_like_train.csv");
const VALIDATE: &str = include_str!("fixtures/bruder_like_validate.csv");
const REFERENCE: &str = include_str!("fixtures/bruder_like_train.json");
const EDGES: &str = include_str!("fixtures/bruder_like_edges.csv");
const EDGES_REFERENCE: &str = include_str!("fixtures/bruder_like_edges.json");

fn matrix(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn vector(v: &Value) -> Vec<f64> {
    serde_json::from_value(v.clone()).unwrap()
}

fn count(v: &Value) -> usize {
    v.as_u64().unwrap() as usize
}

fn ranges(v: &Value) -> Vec<(usize, usize)> {
    serde_json::from_value(v.clone())
        .map(|v: Vec<[usize; 2]>| v.iter().map(|e| (e[0], e[1])).collect())
        .unwrap()
}

impl Check {
    /// The same number from the same doubles: equal to 1e-12 relative.
    fn same(&mut self, what: &str, got: f64, want: f64) {
        if (got - want).abs() > 1e-12 * want.abs().max(1e-300) {
            self.failures
                .push(format!("{what}: softctl {got:e}, reference {want:e}"));
        }
    }

    fn rmse(&mut self, what: &str, got: &Rmse, want: &Value) {
        let axis = [got.axis.x, got.axis.y];
        self.values(&format!("{what}.axis"), &axis, &vector(&want["axis"]));
        self.values(
            &format!("{what}.total"),
            &[got.total],
            &[want["total"].as_f64().unwrap()],
        );
        if got.axis.z.abs() > 0.0 {
            self.failures
                .push(format!("{what}: z RMSE {} of a planar tip", got.axis.z));
        }
    }

    /// Timing against the reference's `timing` object.
    fn timing(&mut self, what: &str, got: &Timing, want: &Value) {
        let f = |k: &str| want[k].as_f64().unwrap();
        self.same(&format!("{what} dt"), got.dt, f("dt"));
        self.equal(
            &format!("{what} given"),
            got.given,
            want["given"].as_bool().unwrap(),
        );
        self.equal(
            &format!("{what} intervals"),
            got.intervals,
            count(&want["intervals"]),
        );
        self.same(&format!("{what} median"), got.median, f("median"));
        self.same(&format!("{what} min"), got.min, f("min"));
        self.same(&format!("{what} max"), got.max, f("max"));
        self.same(
            &format!("{what} off_period"),
            got.off_period,
            f("off_period"),
        );
        self.equal(
            &format!("{what} resampled"),
            got.resampled,
            count(&want["resampled"]),
        );
        self.equal(
            &format!("{what} missed"),
            got.missed,
            count(&want["missed"]),
        );
    }

    /// The record as read: samples, episodes, dropouts.
    fn record(&mut self, what: &str, data: &Dataset, want: &Value, n_episodes: usize) {
        self.equal(
            &format!("{what} samples"),
            data.samples.len(),
            count(&want["samples"]),
        );
        let ours: Vec<(usize, usize)> = data
            .episodes
            .iter()
            .map(|e| (e.samples.start, e.samples.end))
            .collect();
        self.equal(&format!("{what} episodes"), ours, ranges(&want["episodes"]));
        self.equal(
            &format!("{what} episode count"),
            data.episodes.len(),
            n_episodes,
        );
        let dropouts = data.samples.iter().filter(|s| s.tip.is_none()).count();
        self.equal(
            &format!("{what} dropouts"),
            dropouts,
            count(&want["dropouts"]),
        );
        // every episode resampled, each on its own grid from its first row
        self.equal(
            &format!("{what} resampled episodes"),
            data.episodes.iter().filter(|e| e.resampled).count(),
            n_episodes,
        );
        self.equal(
            &format!("{what} timing.resampled"),
            data.timing.resampled,
            n_episodes,
        );
        for e in &data.episodes {
            let s = &data.samples[e.samples.clone()];
            let off = s
                .iter()
                .enumerate()
                .map(|(j, x)| (x.t - (s[0].t + j as f64 * data.dt)).abs())
                .fold(0.0, f64::max);
            if off > 1e-9 {
                self.failures.push(format!(
                    "{what} episode {}: a sample {off} s off the grid",
                    e.label
                ));
            }
            if s.iter().any(|x| x.tip.is_some_and(|p| p.z != 0.0)) {
                self.failures
                    .push(format!("{what} episode {}: a planar tip with z", e.label));
            }
        }
    }
}

fn print_errors(what: &str, e: &softctl_core::identify::residual::PredictionErrors) {
    let f = |r: &Rmse| format!("{:.3} mm (x {:.3}, y {:.3})", r.total, r.axis.x, r.axis.y);
    println!(
        "{what}: static only {}; one step {}; open loop {}",
        f(&e.static_only),
        f(&e.one_step),
        f(&e.open_loop)
    );
}

#[test]
fn a_bruder_like_record_is_resampled_identified_and_scored_as_numpy_does() {
    let reference: Value = serde_json::from_str(REFERENCE).unwrap();
    let args = &reference["args"];
    let f = |k: &str| args[k].as_f64().unwrap();
    let train = Dataset::parse_csv_any_period("bruder_like_train.csv", TRAIN).unwrap();
    let validate = Dataset::parse_csv_any_period("bruder_like_validate.csv", VALIDATE).unwrap();
    let mut c = Check::default();

    // the record: 3 inputs, a planar tip, no measured pressures; jitter found and reported
    c.equal(
        "layout",
        (
            train.layout.channels.get(),
            train.layout.outputs.get(),
            train.layout.measured_pressure,
        ),
        (count(&reference["n"]), count(&reference["m"]), false),
    );
    c.timing("train", &train.timing, &reference["timing"]);
    c.record("train", &train, &reference, 13);
    let p = &reference["prediction"];
    c.timing("validate", &validate.timing, &p["timing"]);
    c.record("validate", &validate, p, 4);
    // Bruder's statistics on the 0.02 s grid: 0.06-0.18 s (0.054-0.182 s), a 0.08 s median
    // (0.083 s), about 11 % off a whole number of periods (the 0.16 s intervals are two)
    for (what, t) in [("train", &train.timing), ("validate", &validate.timing)] {
        let ok = (t.median - 0.08).abs() < 1e-9
            && (t.dt - 0.08).abs() < 1e-9
            && !t.given
            && (t.min - 0.06).abs() < 1e-9
            && (t.max - 0.18).abs() < 1e-9
            && (0.09..0.12).contains(&t.off_period);
        if !ok {
            c.failures.push(format!(
                "{what}: interval statistics {t:?} are not Bruder-like"
            ));
        }
        let summary = t.summary();
        println!("{what}: {summary}");
        if !summary.contains("episode(s) resampled onto the period") {
            c.failures.push(format!(
                "{what}: the summary says nothing of resampling: {summary}"
            ));
        }
    }

    // identification of the training episodes
    let settings = IdentifySettings {
        degree: count(&args["degree"]),
        history: Some(count(&args["history"])),
        lambda_static: f("lambda_static"),
        lambda_edmd: f("lambda_edmd"),
        holdout: 0.0,
        p_max: f("p_max"),
        ..Default::default()
    };
    assert!(
        (settings.p_max - 7.0).abs() < 1e-12,
        "the inputs are in [0, 7]"
    );
    let id = identify(&train, &settings).unwrap();
    c.equal(
        "equilibria",
        id.equilibria.len(),
        count(&reference["n_equilibria"]),
    );
    c.equal(
        "static_source",
        serde_json::to_value(id.static_source).unwrap(),
        reference["static_source"].clone(),
    );
    let exps: Vec<Vec<usize>> = serde_json::from_value(reference["exponents"].clone()).unwrap();
    let ours: Vec<Vec<usize>> = id
        .map
        .basis
        .exponents()
        .iter()
        .map(|e| e[..3].iter().map(|&x| x as usize).collect())
        .collect();
    c.equal("basis exponents", ours, exps);
    c.matrix("W", &id.map.w, &matrix(&reference["W"]));
    let r = &id.residual;
    c.equal(
        "snapshot pairs",
        r.n_snapshots,
        count(&reference["n_snapshots"]),
    );
    c.matrix("A", &r.a, &matrix(&reference["A"]));
    c.matrix("B", &r.b, &matrix(&reference["B"]));
    for (what, got) in [
        ("mu_z", &r.mu_z),
        ("mu_z_next", &r.mu_z_next),
        ("s_z", &r.s_z),
        ("mu_u", &r.mu_u),
        ("s_u", &r.s_u),
    ] {
        c.values(what, got.as_slice(), &vector(&reference[what]));
    }
    c.matrix("M", &id.m_paper, &matrix(&reference["M"]));
    c.values(
        "rho(A)",
        &[id.rho_a],
        &[reference["rho_A"].as_f64().unwrap()],
    );

    // in-sample errors over the training episodes
    let parts = within_episodes(&train, 0..train.samples.len());
    let fit = pooled_prediction_errors(&train.samples, &id.map, &id.residual, &parts);
    let want = &reference["prediction_errors"];
    for (what, got) in [
        ("train static_only", &fit.static_only),
        ("train one_step", &fit.one_step),
        ("train open_loop", &fit.open_loop),
    ] {
        c.rmse(what, got, &want[&what[6..]]);
    }
    c.equal(
        "train one-step samples",
        fit.samples,
        count(&want["one_step"]["samples"]),
    );
    print_errors("train (in sample)", &fit);

    // the validation episodes, pooled and one by one
    let episodes: Vec<Range<usize>> = validate
        .episodes
        .iter()
        .map(|e| e.samples.clone())
        .collect();
    let pooled = pooled_prediction_errors(&validate.samples, &id.map, &id.residual, &episodes);
    let check_errors = |c: &mut Check,
                        what: &str,
                        got: &softctl_core::identify::residual::PredictionErrors,
                        want: &Value| {
        c.rmse(
            &format!("{what} static_only"),
            &got.static_only,
            &want["static_only"],
        );
        c.rmse(
            &format!("{what} one_step"),
            &got.one_step,
            &want["one_step"],
        );
        c.rmse(
            &format!("{what} open_loop"),
            &got.open_loop,
            &want["open_loop"],
        );
        c.equal(
            &format!("{what} one-step samples"),
            got.samples,
            count(&want["one_step"]["samples"]),
        );
    };
    check_errors(&mut c, "validate", &pooled, &p["pooled"]);
    print_errors("validate (4 episodes pooled)", &pooled);
    let per: Vec<Value> = serde_json::from_value(p["per_episode"].clone()).unwrap();
    c.equal("validate per-episode count", per.len(), episodes.len());
    for (i, (range, want)) in episodes.iter().zip(&per).enumerate() {
        let got = pooled_prediction_errors(
            &validate.samples,
            &id.map,
            &id.residual,
            std::slice::from_ref(range),
        );
        check_errors(&mut c, &format!("validate episode {}", i + 1), &got, want);
        print_errors(&format!("validate episode {}", i + 1), &got);
    }

    println!("largest relative differences");
    for (what, rel) in &c.measured {
        println!("  {what:<34} {rel:.2e}");
    }
    assert!(c.failures.is_empty(), "\n{}", c.failures.join("\n"));
}

/// The largest |a − b| / max(|b|, 1) of two optional vectors, or a failure when one is
/// missing and the other not.
fn optional_diff(got: Option<&[f64]>, want: &Value) -> Result<f64, String> {
    match (got, want.is_null()) {
        (None, true) => Ok(0.0),
        (Some(g), false) => {
            let w = vector(want);
            if g.len() != w.len() {
                return Err(format!(
                    "{} entries, the reference has {}",
                    g.len(),
                    w.len()
                ));
            }
            Ok(g.iter()
                .zip(&w)
                .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
                .fold(0.0, f64::max))
        }
        (None, false) => Err(format!("missing, the reference has {want}")),
        (Some(g), true) => Err(format!("{g:?}, the reference has none")),
    }
}

/// The corner cases of the resampling rule, sample by sample: rows closer than a period,
/// intervals of 2.4 and 2.6 periods, dropouts and pressure-less rows next to grid times,
/// an episode on the grid with a missed frame, an episode whose last row is 1e-12 s short
/// of its last grid time (reference/jitter_edges.py; the reference's samples from
/// `python3 reference/paper_structure.py $F/bruder_like_edges.csv --record-only
/// > $F/bruder_like_edges.json`).
#[test]
fn the_resampled_samples_are_the_references_one_by_one() {
    let reference: Value = serde_json::from_str(EDGES_REFERENCE).unwrap();
    let data = Dataset::parse_csv_any_period("bruder_like_edges.csv", EDGES).unwrap();
    let mut c = Check::default();
    c.timing("edges", &data.timing, &reference["timing"]);
    c.same("edges dt", data.dt, reference["dt"].as_f64().unwrap());
    let ours: Vec<(usize, usize)> = data
        .episodes
        .iter()
        .map(|e| (e.samples.start, e.samples.end))
        .collect();
    c.equal("edges episodes", ours, ranges(&reference["episodes"]));
    let flags: Vec<bool> = serde_json::from_value(reference["resampled"].clone()).unwrap();
    c.equal(
        "edges resampled",
        data.episodes
            .iter()
            .map(|e| e.resampled)
            .collect::<Vec<_>>(),
        flags,
    );
    let want: Vec<Value> = serde_json::from_value(reference["samples"].clone()).unwrap();
    c.equal("edges samples", data.samples.len(), want.len());
    let mut worst = 0.0f64;
    for (k, (s, w)) in data.samples.iter().zip(&want).enumerate() {
        let t = w["t"].as_f64().unwrap();
        worst = worst.max((s.t - t).abs() / t.abs().max(1.0));
        if s.command.as_slice() != vector(&w["command"]).as_slice() {
            c.failures.push(format!(
                "sample {k}: command {:?}, the reference's {}",
                s.command.as_slice(),
                w["command"]
            ));
        }
        let pressure = s.pressure.as_ref().map(|p| p.as_slice().to_vec());
        let tip = s.tip.map(|p| p.as_slice().to_vec());
        for (what, got, want) in [
            ("pressure", pressure.as_deref(), &w["pressure"]),
            ("tip", tip.as_deref(), &w["tip"]),
        ] {
            match optional_diff(got, want) {
                Ok(d) => worst = worst.max(d),
                Err(e) => c.failures.push(format!("sample {k} (t = {t}): {what} {e}")),
            }
        }
    }
    println!("edges: largest difference of a time, pressure or tip {worst:.2e}");
    if worst > 1e-12 {
        c.failures.push(format!(
            "a time, pressure or tip {worst:e} off the reference"
        ));
    }
    assert!(c.failures.is_empty(), "\n{}", c.failures.join("\n"));
}
