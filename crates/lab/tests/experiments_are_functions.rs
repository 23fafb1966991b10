//! The lab's experiments called as a program calls them, with no binary: a zoo actuator of
//! another structure than the built-in simulator (`zoo:modal`, lightly damped modes, its
//! own frame) from collection to a tracking run, with the files each step writes read back.

use std::path::PathBuf;

use softctl_lab::collect::{self, CollectSpec};
use softctl_lab::identify::{self, IdentifySpec};
use softctl_lab::model_io::read_model;
use softctl_lab::observe::Silent;
use softctl_lab::plant_spec::PlantSpec;
use softctl_lab::track::{self, ModeArg, TrackSpec};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("softctl-lab-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn collect_identify_track_on_a_zoo_actuator() {
    let dir = scratch("zoo");
    let plant = PlantSpec {
        plant: "zoo:modal".into(),
        ..PlantSpec::default()
    };
    let data = dir.join("data.csv");
    let spec = CollectSpec {
        plant: plant.clone(),
        seconds: 300.0,
        out: data.clone(),
        ..CollectSpec::default()
    };
    let collected = collect::collect(&spec, &Silent).unwrap();
    // every period of the record, measured and written, and the sidecar says it is whole
    let rows = (300.0 / collected.meta.dt).round() as usize;
    assert_eq!(collected.samples.len(), rows);
    assert!(collected.meta.complete);
    let written = std::fs::read_to_string(&data).unwrap();
    assert_eq!(
        written.lines().count(),
        rows + 1,
        "header and one line per sample"
    );

    let model_path = dir.join("model.json");
    let id = IdentifySpec {
        data: vec![data],
        out: model_path.clone(),
        ..IdentifySpec::default()
    };
    let (_, model) = identify::identify_file(&id, &Silent).unwrap();
    let gains = model
        .default_gains()
        .expect("a default controller chosen on the model");
    // the file written is the model returned
    let loaded = read_model(&model_path).unwrap();
    assert_eq!(loaded.default_gains(), Some(gains));
    assert_eq!(loaded.dt.to_bits(), model.dt.to_bits());

    // the model's own controller against its feedforward alone, on the same helix
    let run = |mode: ModeArg, out: &str| {
        let spec = TrackSpec {
            model: model_path.clone(),
            plant: plant.clone(),
            trajectory: "helix".into(),
            mode,
            duration: Some(40.0),
            out: dir.join(out),
            ..TrackSpec::default()
        };
        track::track(&spec, &Silent).unwrap()
    };
    let (pi, log) = run(ModeArg::FfFb, "pi");
    let (ff, _) = run(ModeArg::Ff, "ff");
    assert!(pi.complete && ff.complete);
    assert_eq!(log.len(), (40.0 / model.dt).round() as usize);
    assert!(
        pi.rmse_mm < 0.8 * ff.rmse_mm,
        "feedback through the learned map beats the feedforward alone: {} vs {} mm",
        pi.rmse_mm,
        ff.rmse_mm
    );
    eprintln!(
        "zoo:modal helix 10 mm/s: FF+FB {:.2} mm, FF {:.2} mm",
        pi.rmse_mm, ff.rmse_mm
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn predict_scores_a_record_the_model_never_saw() {
    use softctl_lab::model_io::read_dataset;
    use softctl_lab::predict::{PredictSpec, predict};
    let dir = scratch("predict");
    let plant = PlantSpec {
        plant: "zoo:stiff4hz".into(),
        ..PlantSpec::default()
    };
    let record = |seed: u64, seconds: f64, name: &str| {
        let out = dir.join(name);
        let spec = CollectSpec {
            plant: plant.clone(),
            seed,
            seconds,
            out: out.clone(),
            ..CollectSpec::default()
        };
        collect::collect(&spec, &Silent).unwrap();
        out
    };
    let train = record(0, 300.0, "train.csv");
    let fresh = record(7, 120.0, "fresh.csv");
    let model_path = dir.join("model.json");
    let id = IdentifySpec {
        data: vec![train],
        out: model_path.clone(),
        ..IdentifySpec::default()
    };
    identify::identify_file(&id, &Silent).unwrap();
    let spec = PredictSpec {
        model: model_path.clone(),
        data: vec![fresh.clone()],
        json: false,
    };
    let p = predict(&spec).unwrap();

    // the static map's error computed here, row by row, from the file and the model alone
    let model = read_model(&model_path).unwrap();
    let (data, _, _) = read_dataset(&fresh).unwrap();
    let (mut sum, mut n) = (0.0, 0usize);
    for s in &data.samples {
        if let Some(tip) = s.tip {
            sum += (tip - model.map.predict(&s.command)).norm_squared();
            n += 1;
        }
    }
    let by_hand = (sum / n as f64).sqrt();
    assert!(
        (p.static_only.total - by_hand).abs() <= 1e-9 * by_hand,
        "{} vs {by_hand}",
        p.static_only.total
    );
    assert_eq!(p.rows, data.samples.len());
    // the residual dynamics predict what the static map cannot, one step ahead
    assert!(p.samples > p.rows / 2);
    assert!(
        p.one_step.total < 0.5 * p.static_only.total,
        "one step {} vs static {}",
        p.one_step.total,
        p.static_only.total
    );
    assert!(p.open_loop.total.is_finite());
    eprintln!(
        "zoo:stiff4hz, a fresh 120 s record: static {:.2}, one step {:.2}, open loop {:.2} mm",
        p.static_only.total, p.one_step.total, p.open_loop.total
    );
    let _ = std::fs::remove_dir_all(&dir);
}
