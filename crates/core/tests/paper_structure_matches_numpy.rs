//! softctl's identification of the paper structure (static polynomial map + EDMDc residual
//! model on delay coordinates), for several chamber counts n, tip dimensions m and episodes,
//! against the independent numpy implementation `reference/paper_structure.py` (see its
//! docstring for what it mirrors and its one restriction: records on the period's grid).
//!
//! The fixtures (`fixtures/paper_*.csv`) and how they were made:
//!
//! ```text
//! # the simulator, 3 chambers, 3-D tip, with its dropouts (d.csv: 200 s, 10000 rows)
//! cargo build --release -p softctl
//! ./target/release/softctl collect --seconds 200 --seed 3 --out /tmp/ref/d.csv
//! # n = 3, m = 3, one episode, measured pressures: its first 70 s
//! python3 reference/reshape_record.py /tmp/ref/d.csv --rows 3500 \
//!     > crates/core/tests/fixtures/paper_n3_m3_sim_70s.csv
//! # n = 3, m = 2, three episodes of 36 s (time restarting, cut mid-hold), no measured
//! # pressures: the next 108 s without the z and P1..P3 columns
//! python3 reference/reshape_record.py /tmp/ref/d.csv --skip 3500 --rows 5400 --episodes 3 \
//!     --drop P1,P2,P3,z > crates/core/tests/fixtures/paper_n3_m2_sim_3ep.csv
//! # n = 3, m = 3 at 25 Hz (every other row of the last 130 s, no measured pressures): the
//! # equilibrium window round(0.5 s / 0.04 s) = round(12.5) is 13 samples, Rust's rounding
//! python3 reference/reshape_record.py /tmp/ref/d.csv --skip 3500 --every 2 --drop P1,P2,P3 \
//!     > crates/core/tests/fixtures/paper_n3_m3_sim_25hz.csv
//! # synthetic records (reference/synth_record.py: a known quadratic map plus a known linear
//! # residual system, dropouts, a burst of them and 2 missed frames per episode)
//! python3 reference/synth_record.py --channels 2 --outputs 2 --episodes 3 --seconds 35 \
//!     --excitation staircase --seed 1 > crates/core/tests/fixtures/paper_n2_m2_synth_staircase.csv
//! python3 reference/synth_record.py --channels 8 --outputs 3 --episodes 2 --seconds 25 \
//!     --excitation ramps --seed 2 > crates/core/tests/fixtures/paper_n8_m3_synth_ramps.csv
//! python3 reference/synth_record.py --channels 1 --outputs 2 --episodes 2 --seconds 40 \
//!     --excitation steps --seed 4 > crates/core/tests/fixtures/paper_n1_m2_synth_steps.csv
//! ```
//!
//! The references (`fixtures/paper_*.json`; each also records its arguments under `args`,
//! which this test reads its settings from), numpy 2.4.6:
//!
//! ```text
//! F=crates/core/tests/fixtures
//! python3 reference/paper_structure.py $F/paper_n3_m3_sim_70s.csv --p-max 241 --degree 2 \
//!     --history 2 --dt 0.02 > $F/paper_n3_m3_sim_70s.json
//! python3 reference/paper_structure.py $F/paper_n3_m2_sim_3ep.csv --p-max 241 --degree 3 \
//!     --history 3 --dt 0.02 > $F/paper_n3_m2_sim_3ep.json
//! python3 reference/paper_structure.py $F/paper_n3_m3_sim_25hz.csv --p-max 241 --degree 2 \
//!     --history 2 --dt 0.04 > $F/paper_n3_m3_sim_25hz.json
//! python3 reference/paper_structure.py $F/paper_n2_m2_synth_staircase.csv --p-max 300 \
//!     --degree 3 --history 2 --lambda-static 1e-3 --lambda-edmd 1e-2 --dt 0.02 \
//!     > $F/paper_n2_m2_synth_staircase.json
//! python3 reference/paper_structure.py $F/paper_n8_m3_synth_ramps.csv --p-max 241 --degree 2 \
//!     --history 1 --dt 0.02 > $F/paper_n8_m3_synth_ramps.json
//! python3 reference/paper_structure.py $F/paper_n1_m2_synth_steps.csv --p-max 241 --degree 3 \
//!     --history 0 --dt 0.02 > $F/paper_n1_m2_synth_steps.json
//! ```
//!
//! Between them: n = 1, 2, 3, 8; m = 2, 3; t_r = 0 to 3; degrees 2 and 3; 50 and 25 Hz;
//! one to three episodes; the three sources of the static points (holds, quasi-static samples, every
//! sample); dropouts and missed frames.
//!
//! Tolerance: every entry a of a quantity (W, A, B, each μ/s vector, M, ρ(A), each RMSE)
//! must satisfy |a − b| ≤ 1e-6 · max(|b|, scale), b the reference's entry and scale
//! = 1e-3 · max |b| over the quantity (so an entry a thousand times smaller than the
//! largest of its matrix is held to 1e-9 of that largest, not to 1e-6 of itself, which
//! rounding in a different but equally valid order of operations need not achieve). Counts
//! (samples, episodes, equilibria, snapshot pairs, compared samples), the static source
//! and the basis exponents must be equal.
//! `cargo test -p softctl-core --test paper_structure_matches_numpy -- --nocapture` prints
//! the measured largest relative differences.

mod numpy_check;

use nalgebra::DMatrix;
use serde_json::Value;
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::residual::pooled_prediction_errors;
use softctl_core::identify::static_map::Rmse;
use softctl_core::identify::{IdentifySettings, identify, within_episodes};

use numpy_check::Check;

const CASES: [(&str, &str, &str); 6] = [
    (
        "paper_n3_m3_sim_70s",
        include_str!("fixtures/paper_n3_m3_sim_70s.csv"),
        include_str!("fixtures/paper_n3_m3_sim_70s.json"),
    ),
    (
        "paper_n3_m2_sim_3ep",
        include_str!("fixtures/paper_n3_m2_sim_3ep.csv"),
        include_str!("fixtures/paper_n3_m2_sim_3ep.json"),
    ),
    (
        "paper_n3_m3_sim_25hz",
        include_str!("fixtures/paper_n3_m3_sim_25hz.csv"),
        include_str!("fixtures/paper_n3_m3_sim_25hz.json"),
    ),
    (
        "paper_n2_m2_synth_staircase",
        include_str!("fixtures/paper_n2_m2_synth_staircase.csv"),
        include_str!("fixtures/paper_n2_m2_synth_staircase.json"),
    ),
    (
        "paper_n8_m3_synth_ramps",
        include_str!("fixtures/paper_n8_m3_synth_ramps.csv"),
        include_str!("fixtures/paper_n8_m3_synth_ramps.json"),
    ),
    (
        "paper_n1_m2_synth_steps",
        include_str!("fixtures/paper_n1_m2_synth_steps.csv"),
        include_str!("fixtures/paper_n1_m2_synth_steps.json"),
    ),
];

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

impl Check {
    fn rmse(&mut self, what: &str, got: &Rmse, want: &Value, m: usize) {
        let axis: Vec<f64> = got.axis.iter().take(m).copied().collect();
        self.values(&format!("{what}.axis"), &axis, &vector(&want["axis"]));
        self.values(
            &format!("{what}.total"),
            &[got.total],
            &[want["total"].as_f64().unwrap()],
        );
        if m == 2 && got.axis.z.abs() > 0.0 {
            self.failures
                .push(format!("{what}: z RMSE {} of a planar tip", got.axis.z));
        }
    }
}

fn check_case(name: &str, csv: &str, json: &str) -> Check {
    let reference: Value = serde_json::from_str(json).unwrap();
    let args = &reference["args"];
    let f = |k: &str| args[k].as_f64().unwrap();
    let data = Dataset::parse_csv(name, csv, f("dt")).unwrap();
    let settings = IdentifySettings {
        degree: count(&args["degree"]),
        history: Some(count(&args["history"])),
        lambda_static: f("lambda_static"),
        lambda_edmd: f("lambda_edmd"),
        holdout: 0.0,
        p_max: f("p_max"),
        ..Default::default()
    };
    let id = identify(&data, &settings).unwrap_or_else(|e| panic!("{name}: {e}"));
    let parts = within_episodes(&data, 0..data.samples.len());
    let errors = pooled_prediction_errors(&data.samples, &id.map, &id.residual, &parts);

    let mut c = Check::default();
    let m = count(&reference["m"]);
    c.equal("n", data.layout.channels.get(), count(&reference["n"]));
    c.equal("m", data.layout.outputs.get(), m);
    c.equal("samples", data.samples.len(), count(&reference["samples"]));
    let episodes: Vec<(usize, usize)> = serde_json::from_value(reference["episodes"].clone())
        .map(|v: Vec<[usize; 2]>| v.iter().map(|e| (e[0], e[1])).collect())
        .unwrap();
    let ours: Vec<(usize, usize)> = parts.iter().map(|r| (r.start, r.end)).collect();
    c.equal("episodes", ours, episodes);
    let dropouts = data.samples.iter().filter(|s| s.tip.is_none()).count();
    c.equal("dropouts", dropouts, count(&reference["dropouts"]));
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
    let n = data.layout.channels.get();
    let ours: Vec<Vec<usize>> = id
        .map
        .basis
        .exponents()
        .iter()
        .map(|e| e[..n].iter().map(|&x| x as usize).collect())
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

    let want = &reference["prediction_errors"];
    c.rmse("static_only", &errors.static_only, &want["static_only"], m);
    c.rmse("one_step", &errors.one_step, &want["one_step"], m);
    c.rmse("open_loop", &errors.open_loop, &want["open_loop"], m);
    c.equal(
        "one-step samples",
        errors.samples,
        count(&want["one_step"]["samples"]),
    );
    c
}

#[test]
fn the_paper_structure_matches_numpy_for_every_shape() {
    let mut failures = Vec::new();
    for (name, csv, json) in CASES {
        let c = check_case(name, csv, json);
        println!("{name}: largest relative differences");
        for (what, rel) in &c.measured {
            println!("  {what:<18} {rel:.2e}");
        }
        failures.extend(c.failures.into_iter().map(|f| format!("{name}: {f}")));
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}
