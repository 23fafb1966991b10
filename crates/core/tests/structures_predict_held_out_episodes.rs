//! The two model structures on a planar, three-episode record of the simulator
//! (`fixtures/paper_n3_m2_sim_3ep.csv`, made as `paper_structure_matches_numpy.rs` says):
//! `select_structure` scores each by open-loop prediction of held-out episodes, the score
//! is the pooled RMSE of the folds computed again here by hand, and a model with a Koopman
//! part survives its file.

use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::koopman::{KoopmanSettings, fit_koopman};
use softctl_core::identify::residual::{
    fit_residual_model_on, pooled_prediction_errors, residuals,
};
use softctl_core::identify::static_map::fit_static_map;
use softctl_core::identify::{
    IdentifySettings, Structure, identify, select_structure, static_points_on,
};
use softctl_core::model::{LearnedModel, Provenance, RecordInfo};

fn data() -> Dataset {
    let text = include_str!("fixtures/paper_n3_m2_sim_3ep.csv");
    Dataset::parse_csv("paper_n3_m2_sim_3ep.csv", text, 0.02).unwrap()
}

fn settings() -> IdentifySettings {
    IdentifySettings {
        degree: 2,
        history: Some(3),
        holdout: 0.0,
        ..IdentifySettings::default()
    }
}

#[test]
fn auto_scores_both_structures_on_held_out_episodes() {
    let data = data();
    assert_eq!(data.episodes.len(), 3);
    let s = settings();
    let k = KoopmanSettings::default();
    let sel = select_structure(&data, &s, 3, &k).unwrap();
    assert!(sel.by_episode);
    assert_eq!(sel.folds, 3);
    let (paper, koopman) = (sel.paper.unwrap(), sel.koopman.unwrap());
    assert!(paper.is_finite() && koopman.is_finite());
    assert_eq!(
        sel.chosen,
        if koopman < paper {
            Structure::Koopman
        } else {
            Structure::Paper
        }
    );
    // the paper structure's score again: each episode predicted by the model of the other
    // two, the squared errors pooled over the predicted samples
    let (mut se, mut n) = (0.0, 0usize);
    let (mut kse, mut kn) = (0.0, 0usize);
    for held in 0..3 {
        let train: Vec<_> = (0..3)
            .filter(|&e| e != held)
            .map(|e| data.episodes[e].samples.clone())
            .collect();
        let test = [data.episodes[held].samples.clone()];
        let (eq, _) = static_points_on(&data, &train, s.degree, s.p_max);
        let map = fit_static_map(&eq, 2, s.lambda_static, s.p_max, data.layout.outputs).unwrap();
        let r = residuals(&data.samples, &map);
        let m = fit_residual_model_on(
            &data.samples,
            &r,
            &train,
            3,
            s.lambda_edmd,
            data.layout.outputs,
        )
        .unwrap();
        let e = pooled_prediction_errors(&data.samples, &map, &m, &test);
        se += e.open_loop.total.powi(2) * e.samples as f64;
        n += e.samples;
        let km = fit_koopman(&data.samples, &train, data.layout.outputs, &k).unwrap();
        let e = km.prediction_errors(&data.samples, &test);
        kse += e.open_loop.total.powi(2) * e.samples as f64;
        kn += e.samples;
    }
    assert!(((se / n as f64).sqrt() - paper).abs() <= 1e-12 * paper);
    assert!(((kse / kn as f64).sqrt() - koopman).abs() <= 1e-12 * koopman);
    eprintln!("held-out episodes, open loop: paper {paper:.2} mm, Koopman {koopman:.2} mm");
}

#[test]
fn a_model_with_a_koopman_part_survives_its_file() {
    let data = data();
    let id = identify(&data, &settings()).unwrap();
    let provenance = Provenance::in_memory("3ep", data.samples.len(), &settings());
    let mut model = id.into_model(
        RecordInfo {
            dt: data.dt,
            p_max: 241.0,
            rest: data.samples[0].tip.unwrap(),
        },
        provenance,
    );
    let all: Vec<_> = data.episodes.iter().map(|e| e.samples.clone()).collect();
    let k = fit_koopman(
        &data.samples,
        &all,
        data.layout.outputs,
        &KoopmanSettings::default(),
    )
    .unwrap();
    model.koopman = Some(k.clone());
    model.structure = Structure::Koopman;
    let text = model.to_json().unwrap();
    assert!(text.contains("\"structure\": \"koopman\""));
    let back = LearnedModel::from_json(&text).unwrap();
    assert_eq!(back.structure, Structure::Koopman);
    assert_eq!(back.koopman.as_ref(), Some(&k));
    assert_eq!(back.map.outputs(), 2);
    // a Koopman structure without its model is refused by name
    let broken = text.replacen("\"koopman\": {", "\"unused\": {", 1);
    assert!(LearnedModel::from_json(&broken).is_err());
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut without = v.clone();
    without.as_object_mut().unwrap().remove("koopman");
    let e = LearnedModel::from_json(&without.to_string()).unwrap_err();
    assert!(e.to_string().contains("koopman"), "{e}");
}
