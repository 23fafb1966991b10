//! The Koopman (EDMDc) model of `identify::koopman` against systems whose answer is known:
//! a linear system in delay coordinates is recovered exactly at degree 1, a quadratic one
//! is predicted better at degree 2 than at 1, dropouts and ranges split the snapshot
//! windows, bad records are refused by name, and the lift is what its documentation says.
#![allow(clippy::float_cmp)]
// structural zeros and ones, and IEEE infinities, are exact
// `fit_koopman` takes a list of ranges (the episodes); one range is a list of one
#![allow(clippy::single_range_in_vec_init)]

use std::ops::Range;

use nalgebra::{DMatrix, Matrix2, Matrix3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use softctl_core::chambers::{Outputs, Pressures};
use softctl_core::identify::dataset::{Dataset, Sample};
use softctl_core::identify::koopman::{
    KoopmanError, KoopmanModel, KoopmanSettings, Lift, MAX_LIFTED, fit_koopman,
};
use softctl_core::identify::pipeline::within_episodes;
use softctl_core::identify::residual::PredictionErrors;

const DT: f64 = 0.02;

fn sample(k: usize, u: &[f64], tip: Option<Vector3<f64>>) -> Sample {
    Sample {
        t: k as f64 * DT,
        command: Pressures::from_slice(u).unwrap(),
        pressure: None,
        tip,
    }
}

/// The spatial test system in delay coordinates (physical units, mm and kPa):
/// `y_{k+1} = F1 y_k + F2 y_{k−1} + H u_k + c`.
fn spatial_system() -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>, Vector3<f64>) {
    let f1 = Matrix3::new(0.6, 0.1, 0.0, -0.05, 0.7, 0.02, 0.0, 0.03, 0.5);
    let f2 = Matrix3::new(0.2, 0.0, 0.01, 0.0, 0.1, 0.0, 0.02, 0.0, 0.3);
    let h = Matrix3::new(0.05, -0.02, 0.01, 0.0, 0.04, -0.01, 0.02, 0.01, 0.03);
    (f1, f2, h, Vector3::new(1.0, -2.0, 60.0))
}

/// `len` rows of the spatial system from `y0` (both lags), random commands in [0, 241] kPa
/// held 3 rows; `dropped(k)` removes the tip of row k.
fn spatial_record(
    len: usize,
    seed: u64,
    y0: Vector3<f64>,
    dropped: impl Fn(usize) -> bool,
) -> Vec<Sample> {
    let (f1, f2, h, c) = spatial_system();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut y, mut y_prev) = (y0, y0);
    let mut u = Vector3::zeros();
    (0..len)
        .map(|k| {
            if k % 3 == 0 {
                u = Vector3::from_fn(|_, _| rng.random::<f64>() * 241.0);
            }
            let s = sample(k, u.as_slice(), (!dropped(k)).then_some(y));
            let next = f1 * y + f2 * y_prev + h * u + c;
            (y_prev, y) = (y, next);
            s
        })
        .collect()
}

fn all_finite(e: &PredictionErrors) -> bool {
    [e.static_only, e.one_step, e.open_loop]
        .iter()
        .all(|r| r.total.is_finite() && r.axis.iter().all(|v| v.is_finite()))
}

fn settings(delays: usize, degree: usize, lambda: f64) -> KoopmanSettings {
    KoopmanSettings {
        delays,
        degree,
        lambda,
    }
}

#[test]
fn degree_one_recovers_a_linear_delay_system_exactly_as_lambda_goes_to_zero() {
    let samples = spatial_record(3000, 5, Vector3::new(0.0, 0.0, 200.0), |_| false);
    let (f1, f2, _, _) = spatial_system();
    // the true spectrum: the companion matrix [[F1, F2], [I, 0]]
    let mut companion = DMatrix::zeros(6, 6);
    companion.view_mut((0, 0), (3, 3)).copy_from(&f1);
    companion.view_mut((0, 3), (3, 3)).copy_from(&f2);
    companion
        .view_mut((3, 0), (3, 3))
        .copy_from(&Matrix3::identity());
    let rho_true = softctl_core::linalg::spectral_radius(&companion).unwrap();
    for lambda in [0.0, 1e-12, 1e-9] {
        let model = fit_koopman(
            &samples,
            &[0..2000],
            Outputs::SPATIAL,
            &settings(1, 1, lambda),
        )
        .unwrap();
        // [1; y_k; y_{k−1}; u_{k−1}]
        assert_eq!(model.lifted_len(), 1 + 9);
        let e = model.prediction_errors(&samples, &[2000..3000]);
        assert!(
            e.one_step.total < 1e-8 && e.open_loop.total < 1e-8,
            "λ = {lambda}: {e:?}"
        );
        // the baseline (persistence) is far from it
        assert!(e.static_only.total > 1.0, "{e:?}");
        assert_eq!(e.samples, 998);
        // the lifted dynamics have the system's spectrum (and zeros for the input lags)
        let rho = model.spectral_radius().unwrap();
        assert!((rho - rho_true).abs() < 1e-7, "ρ {rho} vs {rho_true}");
        assert!(rho < 1.0);
    }
}

#[test]
fn a_planar_single_chamber_system_with_more_delays_than_it_needs() {
    // m = 2, n = 1, true order 2
    let f1 = Matrix2::new(0.5, 0.2, -0.1, 0.6);
    let f2 = Matrix2::new(0.2, 0.0, 0.05, 0.1);
    let h = Vector2::new(0.3, -0.1);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut y, mut yp) = (Vector2::new(3.0, -1.0), Vector2::zeros());
    let samples: Vec<Sample> = (0..2500)
        .map(|k| {
            let u = rng.random::<f64>() * 100.0;
            let s = sample(k, &[u], Some(Vector3::new(y.x, y.y, 0.0)));
            (yp, y) = (y, f1 * y + f2 * yp + h * u);
            s
        })
        .collect();
    let fit = |d, lambda| {
        fit_koopman(
            &samples,
            &[0..2000],
            Outputs::PLANAR,
            &settings(d, 1, lambda),
        )
    };
    // at its order, exact
    let exact = fit(1, 0.0).unwrap();
    let e = exact.prediction_errors(&samples, &[2000..2500]);
    assert!(e.one_step.total < 1e-8 && e.open_loop.total < 1e-8, "{e:?}");
    assert_eq!(e.open_loop.axis.z, 0.0);
    // with d = 3 the oldest lag is an exact linear function of the others on noiseless
    // data: the unregularised normal matrix is singular, and said so
    assert_eq!(
        fit(3, 0.0),
        Err(KoopmanError::RankDeficient { n: 1 + 11 + 1 })
    );
    // a ridge picks one of the equivalent models, which predicts as well
    let ridged = fit(3, 1e-6).unwrap();
    // n_x = 2·4 + 1·3 = 11
    assert_eq!(ridged.state_len(), 11);
    let e = ridged.prediction_errors(&samples, &[2000..2500]);
    assert!(e.one_step.total < 1e-6 && e.open_loop.total < 1e-6, "{e:?}");
}

/// A planar, two-chamber system with a quadratic nonlinearity in the tip and in the last
/// command: `y_{k+1} = F1 y_k + F2 y_{k−1} + H u_k + N(y_k, u_{k−1})`, commands in [−1, 1]
/// held `hold` rows.
fn quadratic_record(len: usize, seed: u64, hold: usize) -> Vec<Sample> {
    let f1 = Matrix2::new(0.3, 0.06, -0.06, 0.24);
    let f2 = Matrix2::new(0.12, 0.0, 0.0, 0.12);
    let h = Matrix2::new(0.32, 0.08, -0.08, 0.24);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut y, mut yp) = (Vector2::zeros(), Vector2::zeros());
    let mut u_prev = Vector2::zeros();
    let mut u = Vector2::zeros();
    (0..len)
        .map(|k| {
            if k % hold == 0 {
                u = Vector2::from_fn(|_, _| 2.0 * rng.random::<f64>() - 1.0);
            }
            let s = sample(k, u.as_slice(), Some(Vector3::new(y.x, y.y, 0.0)));
            let nl = Vector2::new(
                0.3 * y.x * y.x - 0.2 * y.x * y.y,
                0.25 * y.y * u_prev.x + 0.2 * u_prev.y * u_prev.y - 0.1 * y.y * y.y,
            );
            (yp, y) = (y, f1 * y + f2 * yp + h * u + nl);
            u_prev = u;
            assert!(y.norm() < 10.0, "the test system must stay bounded");
            s
        })
        .collect()
}

#[test]
fn a_quadratic_system_is_predicted_better_at_degree_two_than_one() {
    let samples = quadratic_record(8000, 3, 5);
    let fit = |p| fit_koopman(&samples, &[0..6000], Outputs::PLANAR, &settings(1, p, 0.0)).unwrap();
    let (linear, quadratic) = (fit(1), fit(2));
    // open loop over the horizon of an MPC: the held-out rows cut into ranges of 10, each
    // simulated from its own first measured state (8 steps ahead)
    let windows: Vec<Range<usize>> = (6000..8000).step_by(10).map(|s| s..s + 10).collect();
    let e1 = linear.prediction_errors(&samples, &windows);
    let e2 = quadratic.prediction_errors(&samples, &windows);
    eprintln!("10-row windows, p = 1: {e1:?}\np = 2: {e2:?}");
    // y_{k+1} is linear in ψ(x̃_k) of degree 2 and in u_k: exact one step ahead
    assert!(e2.one_step.total < 1e-8, "{e2:?}");
    assert!(e1.one_step.total > 1e-2, "{e1:?}");
    // open loop the degree-2 rows of ψ are themselves approximated (y_{k+1}² is of degree
    // 4, y_{k+1} u_k bilinear), and still the lift wins clearly
    assert!(
        e2.open_loop.total < 0.75 * e1.open_loop.total,
        "p = 2 {} vs p = 1 {}",
        e2.open_loop.total,
        e1.open_loop.total
    );
    assert!(all_finite(&e1) && all_finite(&e2));
    // over the whole held-out record both are linear filters of the commands once the
    // initial state is forgotten (ψ_{k+1} = A ψ_k + B ũ_k is LTI from u to y): the lift
    // buys accuracy over a horizon, not in the long run
    let long1 = linear
        .prediction_errors(&samples, &[6000..8000])
        .open_loop
        .total;
    let long2 = quadratic
        .prediction_errors(&samples, &[6000..8000])
        .open_loop
        .total;
    eprintln!("one 2000-row range: p = 1 {long1}, p = 2 {long2}");
    assert!((long2 - long1).abs() < 0.1 * long1, "{long1} {long2}");
}

/// Independent count of the snapshot pairs of `range`: k with every tip from k − d to
/// k + 1 measured, all inside the range.
fn brute_force_pairs(samples: &[Sample], range: Range<usize>, d: usize) -> usize {
    (range.start + d..range.end.saturating_sub(1))
        .filter(|&k| (k - d..=k + 1).all(|j| samples[j].tip.is_some()))
        .count()
}

#[test]
fn dropouts_split_the_snapshot_windows() {
    // every 11th tip and a burst of 4 missing
    let dropped = |k: usize| k % 11 == 3 || (1200..1204).contains(&k);
    let samples = spatial_record(3000, 7, Vector3::new(5.0, 5.0, 190.0), dropped);
    // d = 1 is the system's order (exact at λ = 0); d = 2, 3 are redundant on noiseless
    // data and need a ridge
    for (d, lambda, tol) in [(1, 0.0, 1e-8), (2, 1e-6, 1e-6), (3, 1e-6, 1e-6)] {
        let model = fit_koopman(
            &samples,
            &[0..2000],
            Outputs::SPATIAL,
            &settings(d, 1, lambda),
        )
        .unwrap();
        assert_eq!(model.n_pairs, brute_force_pairs(&samples, 0..2000, d));
        // a pair across a dropout would have no consistent delay state: the fit is exact
        let e = model.prediction_errors(&samples, &[2000..3000]);
        assert!(
            e.one_step.total < tol && e.open_loop.total < tol,
            "d = {d}: {e:?}"
        );
    }
}

#[test]
fn two_ranges_fit_as_the_same_data_with_a_dropout_between_and_never_pair_across() {
    // two recordings of one system from far-apart states: joined, the pairs at the seam
    // would pretend the tip jumped 300 mm in one period
    let first = spatial_record(1500, 11, Vector3::new(0.0, 0.0, 200.0), |_| false);
    let second = spatial_record(1500, 12, Vector3::new(300.0, -300.0, 0.0), |_| false);
    let held_out = spatial_record(1000, 13, Vector3::new(10.0, 0.0, 180.0), |_| false);
    let joined: Vec<Sample> = first.iter().chain(&second).copied().collect();
    let (a, b) = (0..1500, 1500..3000);
    let s = settings(1, 1, 0.0);
    let two = fit_koopman(&joined, &[a.clone(), b.clone()], Outputs::SPATIAL, &s).unwrap();
    // the same rows with one dropout row between them, as one range
    let mut gap = first.clone();
    gap.push(sample(0, &[1.0, 2.0, 3.0], None));
    gap.extend(second.iter().copied());
    let one_range = fit_koopman(&gap, &[0..gap.len()], Outputs::SPATIAL, &s).unwrap();
    assert_eq!(two, one_range);
    assert_eq!(two.n_pairs, 2 * 1498);
    // joined without either, the d + 1 = 2 seam pairs are used and spoil the model
    let seam = fit_koopman(&joined, &[0..3000], Outputs::SPATIAL, &s).unwrap();
    assert_eq!(seam.n_pairs, two.n_pairs + 2);
    let e_two = two.prediction_errors(&held_out, &[0..1000]);
    let e_seam = seam.prediction_errors(&held_out, &[0..1000]);
    assert!(e_two.one_step.total < 1e-8, "{e_two:?}");
    assert!(e_seam.one_step.total > 1e-4, "{e_seam:?}");
    // prediction restarts the open loop in each range; over the seam it cannot be right
    let per_range = two.prediction_errors(&joined, &[a, b]);
    assert!(per_range.open_loop.total < 1e-8, "{per_range:?}");
    assert_eq!(per_range.samples, 2 * 1498);
    let across = two.prediction_errors(&joined, &[0..3000]);
    assert!(across.open_loop.total > 10.0, "{across:?}");
}

#[test]
fn the_episodes_of_a_dataset_are_its_ranges() {
    let first = spatial_record(800, 21, Vector3::new(0.0, 0.0, 200.0), |_| false);
    let second = spatial_record(700, 22, Vector3::new(50.0, -50.0, 150.0), |k| k % 17 == 5);
    // a record with an episode column, written at full precision, time restarting
    let mut text = String::from("t,episode,P1_cmd,P2_cmd,P3_cmd,x,y,z\n");
    for (label, part) in [("a", &first), ("b", &second)] {
        for s in part.iter() {
            let u = s.command.as_slice();
            let tip = s
                .tip
                .map_or(",,".to_string(), |p| format!("{},{},{}", p.x, p.y, p.z));
            text.push_str(&format!(
                "{},{label},{},{},{},{tip}\n",
                s.t, u[0], u[1], u[2]
            ));
        }
    }
    let data = Dataset::parse_csv("two.csv", &text, DT).unwrap();
    assert_eq!(data.episodes.len(), 2);
    let ranges = within_episodes(&data, 0..data.samples.len());
    let s = settings(1, 2, 1e-6);
    let from_data = fit_koopman(&data.samples, &ranges, Outputs::SPATIAL, &s).unwrap();
    let joined: Vec<Sample> = first.iter().chain(&second).copied().collect();
    let by_hand = fit_koopman(&joined, &[0..800, 800..1500], Outputs::SPATIAL, &s).unwrap();
    assert_eq!(from_data, by_hand);
}

#[test]
fn bad_records_and_settings_are_refused_by_name() {
    let good = spatial_record(600, 1, Vector3::new(0.0, 0.0, 200.0), |_| false);
    let all = [0..good.len()];
    let spatial = |samples: &[Sample], s: &KoopmanSettings| {
        fit_koopman(samples, &[0..samples.len()], Outputs::SPATIAL, s)
    };
    let default = KoopmanSettings::default();

    // a chamber whose command never changes
    let mut constant = good.clone();
    for s in &mut constant {
        s.command[1] = 100.0;
    }
    let e = spatial(&constant, &default).unwrap_err();
    assert!(
        matches!(&e, KoopmanError::ConstantSignal { what, .. } if what == "input P2_cmd"),
        "{e}"
    );
    assert!(e.to_string().starts_with("input P2_cmd is constant"), "{e}");
    // a planar record (z = 0) identified as a spatial tip
    let mut flat = good.clone();
    for s in &mut flat {
        if let Some(p) = s.tip.as_mut() {
            p.z = 0.0;
        }
    }
    let e = spatial(&flat, &default).unwrap_err();
    assert!(
        matches!(&e, KoopmanError::ConstantSignal { what, .. } if what == "tip z"),
        "{e}"
    );
    assert!(fit_koopman(&flat, &all, Outputs::PLANAR, &default).is_ok());

    // too few pairs: 50 rows give k = 1 … 48; N = 55, n = 3
    let e = spatial(&good[..50], &default).unwrap_err();
    assert_eq!(
        e,
        KoopmanError::TooFewPairs {
            found: 48,
            needed: 4 * 58,
            lifted: 55
        }
    );
    assert!(e.to_string().contains("at least 232 needed"), "{e}");

    // absurd sizes, named
    let e = spatial(&good, &settings(20, 3, 1e-6)).unwrap_err();
    // n_x = 3·21 + 3·20 = 123, N = C(126, 3)
    assert_eq!(
        e,
        KoopmanError::TooLarge {
            lifted: 325_500,
            state: 123,
            degree: 3
        }
    );
    assert!(e.to_string().contains("325500 functions"), "{e}");
    assert!(e.to_string().contains(&format!("more than {MAX_LIFTED}")));
    assert!(matches!(
        spatial(&good, &settings(usize::MAX, 2, 0.0)),
        Err(KoopmanError::TooLarge {
            lifted: usize::MAX,
            ..
        })
    ));
    for p in [0, 7] {
        assert_eq!(
            spatial(&good, &settings(1, p, 0.0)),
            Err(KoopmanError::BadDegree(p))
        );
    }
    for l in [-1e-3, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            spatial(&good, &settings(1, 2, l)),
            Err(KoopmanError::BadLambda(_))
        ));
    }

    // no data, bad data
    assert_eq!(
        fit_koopman(&good, &[], Outputs::SPATIAL, &default),
        Err(KoopmanError::NoSamples)
    );
    assert_eq!(
        fit_koopman(&good, &[700..900, 5..5], Outputs::SPATIAL, &default),
        Err(KoopmanError::NoSamples)
    );
    let mut nan = good.clone();
    nan[123].tip = Some(Vector3::new(f64::NAN, 0.0, 0.0));
    assert_eq!(
        spatial(&nan, &default),
        Err(KoopmanError::NonFinite {
            index: 123,
            what: "tip"
        })
    );
    nan[123].tip = None;
    nan[77].command[0] = f64::INFINITY;
    assert_eq!(
        spatial(&nan, &default),
        Err(KoopmanError::NonFinite {
            index: 77,
            what: "command"
        })
    );
    let mut mixed = good.clone();
    mixed[300].command = Pressures::from_slice(&[1.0, 2.0]).unwrap();
    assert_eq!(
        spatial(&mixed, &default),
        Err(KoopmanError::ChannelMismatch {
            index: 300,
            found: 2,
            expected: 3
        })
    );

    // two tip coordinates that always agree: the lift has two equal functions
    let mut twins = good.clone();
    for s in &mut twins {
        if let Some(p) = s.tip.as_mut() {
            p.y = p.x;
        }
    }
    let e = spatial(&twins, &settings(1, 1, 0.0)).unwrap_err();
    assert_eq!(e, KoopmanError::RankDeficient { n: 13 });
    // a ridge makes it solvable, and what it gives is finite
    let ridged = spatial(&twins, &settings(1, 2, 1e-3)).unwrap();
    assert!(
        ridged
            .a
            .iter()
            .chain(ridged.b.iter())
            .all(|v| v.is_finite())
    );
    assert!(all_finite(&ridged.prediction_errors(&twins, &all)));
}

#[test]
fn nothing_it_returns_is_nan() {
    // a simulated staircase with dropouts (the identification fixture)
    let text = include_str!("fixtures/staircase_unit1_150s.csv");
    let data = Dataset::parse_csv("staircase_unit1_150s.csv", text, 0.02).unwrap();
    let n = data.samples.len();
    let train = within_episodes(&data, 0..n * 4 / 5);
    let test = within_episodes(&data, n * 4 / 5..n);
    for p in [1, 2] {
        let s = settings(1, p, 1e-6);
        let model = fit_koopman(&data.samples, &train, data.layout.outputs, &s).unwrap();
        assert!(model.validate().is_ok());
        let e = model.prediction_errors(&data.samples, &test);
        eprintln!(
            "fixture, p = {p}: N = {}, ρ = {:.4}, {e:?}",
            model.lifted_len(),
            model.spectral_radius().unwrap()
        );
        assert!(all_finite(&e), "{e:?}");
        assert!(e.samples > 1000);
        assert!(model.spectral_radius().unwrap().is_finite());
        // one step ahead, the model beats persistence on a record that moves
        assert!(e.one_step.total < e.static_only.total, "{e:?}");
    }

    // a record whose tips are not finite here and there: they are dropouts to the
    // prediction, and an unstable model diverges to +∞, not NaN
    let model = fit_koopman(
        &data.samples,
        &train,
        data.layout.outputs,
        &KoopmanSettings::default(),
    )
    .unwrap();
    let mut noisy = data.samples.clone();
    for k in (0..n).step_by(97) {
        noisy[k].tip = Some(Vector3::new(f64::NAN, 1.0, f64::INFINITY));
    }
    noisy[500].command[2] = f64::NAN;
    let e = model.prediction_errors(&noisy, &[0..n]);
    assert!(all_finite(&e), "{e:?}");
    let mut unstable = model.clone();
    for i in 1..unstable.a.nrows() {
        for j in 0..unstable.a.ncols() {
            unstable.a[(i, j)] *= 3.0;
        }
    }
    let e = unstable.prediction_errors(&data.samples, &[0..n]);
    for r in [e.static_only, e.one_step, e.open_loop] {
        assert!(
            !r.total.is_nan() && !r.axis.iter().any(|v| v.is_nan()),
            "{e:?}"
        );
    }
    assert_eq!(e.open_loop.total, f64::INFINITY);
    // an inconsistent model predicts nothing rather than panic
    let mut broken = model.clone();
    broken.b = DMatrix::zeros(3, 3);
    let e = broken.prediction_errors(&data.samples, &[0..n]);
    assert_eq!((e.samples, e.one_step.total), (0, f64::INFINITY));
}

#[test]
fn a_model_file_round_trips_and_a_tampered_one_is_refused() {
    let samples = quadratic_record(2000, 4, 2);
    let model = fit_koopman(
        &samples,
        &[0..2000],
        Outputs::PLANAR,
        &KoopmanSettings::default(),
    )
    .unwrap();
    let json = serde_json::to_string(&model).unwrap();
    let back: KoopmanModel = serde_json::from_str(&json).unwrap();
    assert_eq!(back, model);
    let mut tampered = model.clone();
    tampered.settings.delays = 2;
    let e = serde_json::from_str::<KoopmanModel>(&serde_json::to_string(&tampered).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("inconsistent Koopman model"), "{e}");
    let mut negative = model.clone();
    negative.s_u[0] = -1.0;
    assert!(
        serde_json::from_str::<KoopmanModel>(&serde_json::to_string(&negative).unwrap()).is_err()
    );
    // and a stored model predicts as the fitted one
    assert_eq!(
        back.prediction_errors(&samples, &[0..2000]),
        model.prediction_errors(&samples, &[0..2000])
    );
}

/// C(n, k) by Pascal's triangle.
fn binomial(n: usize, k: usize) -> usize {
    let mut row = vec![1usize];
    for _ in 0..n {
        let mut next = vec![1usize; row.len() + 1];
        for i in 1..row.len() {
            next[i] = row[i - 1] + row[i];
        }
        row = next;
    }
    row[k]
}

/// Every exponent vector of `n` variables with total degree ≤ `p`, in the documented order:
/// by degree, then descending lexicographic order of the exponents.
fn documented_order(n: usize, p: usize) -> Vec<Vec<u32>> {
    let mut all: Vec<Vec<u32>> = vec![vec![]];
    for _ in 0..n {
        all = all
            .into_iter()
            .flat_map(|e| {
                (0..=p as u32).map(move |a| {
                    let mut e = e.clone();
                    e.push(a);
                    e
                })
            })
            .filter(|e| e.iter().sum::<u32>() as usize <= p)
            .collect();
    }
    all.sort_by(|a, b| {
        let (da, db) = (a.iter().sum::<u32>(), b.iter().sum::<u32>());
        da.cmp(&db).then_with(|| b.cmp(a))
    });
    all
}

#[test]
fn the_lift_is_every_monomial_up_to_the_degree_in_the_documented_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for (n_x, p) in [(1, 1), (1, 6), (2, 3), (5, 2), (9, 2), (7, 3), (4, 5)] {
        let lift = Lift::new(n_x, p).unwrap();
        assert_eq!(lift.len(), binomial(n_x + p, p), "n_x = {n_x}, p = {p}");
        assert_eq!(Lift::size(n_x, p), lift.len());
        let exps = lift.exponents();
        assert_eq!(exps, documented_order(n_x, p), "n_x = {n_x}, p = {p}");
        let x: Vec<f64> = (0..n_x).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let psi = lift.eval(&x);
        // the constant, then x itself: x is linear in ψ
        assert_eq!(psi[0], 1.0);
        assert_eq!(&psi.as_slice()[1..=n_x], x.as_slice());
        for (v, e) in psi.iter().zip(&exps) {
            let want: f64 = x.iter().zip(e).map(|(x, &k)| x.powi(k as i32)).product();
            assert!((v - want).abs() <= 1e-14 * want.abs().max(1.0), "{e:?}");
        }
    }
    // the default model's: n = m = 3, d = 1, p = 2
    assert_eq!(
        KoopmanSettings::default()
            .lifted_len(softctl_core::Channels::THREE, Outputs::SPATIAL)
            .unwrap(),
        binomial(11, 2)
    );
}
