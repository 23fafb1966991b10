//! The inversion of eq. (6) against an independent scipy implementation, and its
//! properties on the identified map of the committed fixture.
//!
//! `fixtures/inversion_cases.json` is what `reference/inversion.py` (scipy
//! `least_squares(method="trf")` from 56 starts, see its docstring) computed for 34 cases
//! on the d = 2 map W of `fixtures/reference_unit1_150s.json`:
//! `python3 reference/inversion.py > crates/core/tests/fixtures/inversion_cases.json`.
//! The scipy comparisons use that W exactly (the Rust fit agrees with it to ~1e-12, not
//! bit for bit); the properties use the map fitted here from the staircase CSV.
//!
//! - offline solver: cost within 1e-9 relative + 1e-12 mm² of scipy's best on every case,
//!   and u within 1e-5 where the optimum is unique (the fixture's `unique`: no other local
//!   minimum within 1e-7 of the cost, and a reduced Hessian with smallest eigenvalue
//!   ≥ 1e-2; the fold cases have two exact preimages and are compared by cost only);
//! - real-time solver, warm-started from `u_prev` with its default budget of 10
//!   iterations: cost within 1e-6 relative + 1e-12 on every inside case, and never above
//!   the cost at its start on any case.

use std::sync::OnceLock;

use nalgebra::{DMatrix, Matrix3, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use softctl_core::control::inversion::{
    Inverter, OfflineInverter, OfflineSettings, RealTimeInverter, RealTimeSettings, Regularization,
    Termination,
};
use softctl_core::identify::dataset::Dataset;
use softctl_core::identify::static_map::{Basis, StaticMap, equilibria, fit_static_map};

const P_MAX: f64 = 241.0;

fn fixture() -> Value {
    serde_json::from_str(include_str!("fixtures/inversion_cases.json")).unwrap()
}

fn vec3(v: &Value) -> Vector3<f64> {
    let a: Vec<f64> = serde_json::from_value(v.clone()).unwrap();
    Vector3::new(a[0], a[1], a[2])
}

/// The map scipy inverted: W of `reference_unit1_150s.json`, bit for bit.
fn scipy_map(fx: &Value) -> StaticMap {
    let rows: Vec<Vec<f64>> = serde_json::from_value(fx["W"].clone()).unwrap();
    StaticMap {
        basis: Basis::new(softctl_core::chambers::Channels::THREE, 2),
        w: DMatrix::from_fn(rows.len(), 3, |i, j| rows[i][j]),
        p_max: P_MAX,
    }
}

/// The d = 2 map identified from the committed staircase (fitted once).
fn identified_map() -> &'static StaticMap {
    static MAP: OnceLock<StaticMap> = OnceLock::new();
    MAP.get_or_init(|| {
        let text = include_str!("fixtures/staircase_unit1_150s.csv");
        let data = Dataset::parse_csv("staircase_unit1_150s.csv", text, 0.02).unwrap();
        fit_static_map(
            &equilibria(&data.samples, data.dt),
            2,
            1e-4,
            P_MAX,
            softctl_core::chambers::Outputs::SPATIAL,
        )
        .unwrap()
    })
}

fn regularization(case: &Value) -> Regularization {
    Regularization {
        lambda_p: case["lambda_p"].as_f64().unwrap(),
        lambda_dp: case["lambda_dp"].as_f64().unwrap(),
    }
}

fn offline(reg: Regularization) -> OfflineInverter {
    OfflineInverter::new(OfflineSettings {
        regularization: reg,
        ..Default::default()
    })
    .unwrap()
}

fn real_time(reg: Regularization) -> RealTimeInverter {
    RealTimeInverter::new(RealTimeSettings {
        regularization: reg,
        ..Default::default()
    })
    .unwrap()
}

fn cost_close(got: f64, want: f64, rel: f64) -> bool {
    (got - want).abs() <= rel * want.abs() + 1e-12
}

#[test]
fn inversion_fixture_map_is_the_identified_map() {
    let (a, b) = (scipy_map(&fixture()), identified_map().clone());
    let scale = a.w.amax();
    assert!((a.w - b.w).amax() <= 1e-9 * scale);
}

#[test]
fn offline_inversion_reaches_the_scipy_optimum_on_every_case() {
    let fx = fixture();
    let map = scipy_map(&fx);
    let mut failures = Vec::new();
    let mut worst_cost: f64 = 0.0;
    let mut worst_u: f64 = 0.0;
    for case in fx["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let (p_ref, u_prev) = (vec3(&case["p_ref"]), vec3(&case["u_prev"]));
        let (u_want, cost_want) = (vec3(&case["u"]), case["cost"].as_f64().unwrap());
        let sol = offline(regularization(case))
            .invert(
                &map,
                &p_ref,
                &softctl_core::chambers::Pressures::from(u_prev * P_MAX),
            )
            .unwrap();
        let rel = (sol.cost - cost_want).abs() / cost_want.max(1e-300);
        let du = (sol.u.fixed::<3>() - u_want).amax();
        let unique = case["unique"].as_bool().unwrap();
        eprintln!(
            "{name:>20}: J = {:<14.8e} scipy {cost_want:<14.8e} ΔJ/J = {rel:.1e}  |Δu| = {du:.1e}{}  {} it {:?}",
            sol.cost,
            if unique { "" } else { " (not unique)" },
            sol.iterations,
            sol.termination
        );
        if !cost_close(sol.cost, cost_want, 1e-9) {
            failures.push(format!("{name}: cost {} vs scipy {cost_want}", sol.cost));
        }
        if unique && du > 1e-5 {
            failures.push(format!(
                "{name}: u {:?} vs scipy {:?}",
                sol.u.fixed::<3>(),
                u_want
            ));
        }
        if cost_want > 1e-6 {
            worst_cost = worst_cost.max(rel);
        }
        if unique {
            worst_u = worst_u.max(du);
        }
        assert!(
            sol.pressure
                .fixed::<3>()
                .iter()
                .all(|p| (0.0..=P_MAX).contains(p))
        );
    }
    eprintln!(
        "worst relative cost gap {worst_cost:.1e} (J > 1e-6), worst |Δu| {worst_u:.1e} (unique)"
    );
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn real_time_inversion_reaches_the_optimum_on_inside_cases_within_its_budget() {
    let fx = fixture();
    let map = scipy_map(&fx);
    let mut failures = Vec::new();
    let mut inside = 0;
    for case in fx["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let (p_ref, u_prev) = (vec3(&case["p_ref"]), vec3(&case["u_prev"]));
        let cost_want = case["cost"].as_f64().unwrap();
        let gn = real_time(regularization(case));
        let mut costs = Vec::new();
        let sol = gn
            .invert_observed(&map, &p_ref, &(u_prev * P_MAX).into(), |it| {
                costs.push(it.cost)
            })
            .unwrap();
        let is_inside = case["kind"].as_str() == Some("inside");
        eprintln!(
            "{name:>20}: J = {:<14.8e} scipy {cost_want:<14.8e} start {:<12.6e} {} it {:?}",
            sol.cost, sol.initial_cost, sol.iterations, sol.termination
        );
        if sol.cost > sol.initial_cost || costs.windows(2).any(|w| w[1] > w[0]) {
            failures.push(format!("{name}: cost went up: {costs:?}"));
        }
        if is_inside {
            inside += 1;
            if !cost_close(sol.cost, cost_want, 1e-6) {
                failures.push(format!(
                    "{name}: cost {} vs scipy {cost_want} after {} iterations",
                    sol.cost, sol.iterations
                ));
            }
        }
        // never better than the global optimum (beyond rounding)
        assert!(sol.cost >= cost_want * (1.0 - 1e-9) - 1e-12, "{name}");
    }
    assert!(inside >= 15);
    assert!(failures.is_empty(), "{failures:#?}");
}

/// A typical tracking sequence: a 10 mm/s circle at 50 Hz, warm-started step after step,
/// converges in a few iterations at every step.
#[test]
fn real_time_inversion_tracks_a_slow_circle_in_few_iterations() {
    let map = identified_map().clone();
    let mut gn = RealTimeInverter::default();
    let lm = OfflineInverter::default();
    let centre = map.predict(&Vector3::repeat(100.0));
    let mut worst = 0;
    for k in 0..500 {
        let th = 2.0 * std::f64::consts::PI * 10.0 * 0.02 * k as f64
            / (2.0 * std::f64::consts::PI * 30.0);
        let p_ref = centre + Vector3::new(30.0 * th.cos(), 30.0 * th.sin(), 0.0);
        let prev = gn.previous;
        let sol = gn.step(&map, &p_ref).unwrap();
        let best = lm.invert(&map, &p_ref, &prev).unwrap();
        assert_eq!(sol.termination, Termination::Converged, "step {k}: {sol:?}");
        assert!(
            cost_close(sol.cost, best.cost, 1e-6),
            "step {k}: {} vs {}",
            sol.cost,
            best.cost
        );
        if k > 0 {
            worst = worst.max(sol.iterations);
        }
    }
    eprintln!("most iterations after the first step: {worst}");
    assert!(worst <= 4);
}

/// The regularization bias with the paper's weights (module doc of `inversion`): on 200
/// seeded reachable references with the previous command held (`u_prev = u*`).
#[test]
fn inversion_bias_with_the_paper_weights_is_small_on_the_identified_map() {
    let map = identified_map().clone();
    let (gn, lm) = (RealTimeInverter::default(), OfflineInverter::default());
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (mut worst, mut sum) = (0.0f64, 0.0);
    for _ in 0..200 {
        let u_star = Vector3::from_fn(|_, _| rng.random_range(0.1..0.9));
        let p_ref = map.predict(&(u_star * P_MAX));
        let a = gn
            .invert(
                &map,
                &p_ref,
                &softctl_core::chambers::Pressures::from(u_star * P_MAX),
            )
            .unwrap();
        let b = lm
            .invert(
                &map,
                &p_ref,
                &softctl_core::chambers::Pressures::from(u_star * P_MAX),
            )
            .unwrap();
        // rigorous: J(û) ≤ J(u*) = λ_P ‖u*‖² for both (GN starts at u* and never goes up)
        let bound = (10.0 * u_star.norm_squared()).sqrt();
        for sol in [a, b] {
            assert!((sol.tip - p_ref).norm() <= bound + 1e-9);
        }
        let e = (b.tip - p_ref).norm();
        worst = worst.max(e);
        sum += e;
    }
    eprintln!(
        "bias at λ = 10, holding: mean {:.3} mm, max {worst:.3} mm",
        sum / 200.0
    );
    assert!(worst < 1.5, "{worst}");
}

fn lambdas() -> impl Strategy<Value = Regularization> {
    prop_oneof![
        Just(Regularization::paper()),
        Just(Regularization {
            lambda_p: 0.1,
            lambda_dp: 0.1
        }),
        Just(Regularization::none()),
        Just(Regularization {
            lambda_p: 0.0,
            lambda_dp: 10.0
        }),
    ]
}

fn cube() -> impl Strategy<Value = Vector3<f64>> {
    (0.0..=1.0f64, 0.0..=1.0f64, 0.0..=1.0f64).prop_map(|(a, b, c)| Vector3::new(a, b, c))
}

fn inner_cube() -> impl Strategy<Value = Vector3<f64>> {
    (0.1..=0.9f64, 0.1..=0.9f64, 0.1..=0.9f64).prop_map(|(a, b, c)| Vector3::new(a, b, c))
}

/// A reference near the workspace (±300 mm) or anywhere in a large box (±1e6 mm).
fn reference() -> impl Strategy<Value = Vector3<f64>> {
    prop_oneof![
        (-300.0..300.0f64, -300.0..300.0f64, -100.0..400.0f64),
        (-1e6..1e6f64, -1e6..1e6f64, -1e6..1e6f64),
    ]
    .prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

fn sigma_min(j: &Matrix3<f64>) -> f64 {
    j.singular_values().min()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn inversion_returns_a_finite_bounded_pressure_and_gauss_newton_never_goes_up(
        p_ref in reference(), u_prev in cube(), reg in lambdas(),
    ) {
        let map = identified_map().clone();
        let prev = u_prev * P_MAX;
        let mut costs = [f64::NAN; 16];
        let mut n = 0;
        let a = real_time(reg).invert_observed(&map, &p_ref, &prev.into(), |it| {
            costs[n] = it.cost;
            n += 1;
        }).unwrap();
        let b = offline(reg).invert(&map, &p_ref, &softctl_core::chambers::Pressures::from(prev)).unwrap();
        for sol in [a, b] {
            prop_assert!(sol.pressure.fixed::<3>().iter().all(|p| p.is_finite() && (0.0..=P_MAX).contains(p)));
            prop_assert!(sol.cost.is_finite() && sol.cost <= sol.initial_cost);
        }
        prop_assert!(n >= 1 && n == a.iterations + 1);
        prop_assert!(costs[..n].windows(2).all(|w| w[1] <= w[0]), "{:?}", &costs[..n]);
    }

    #[test]
    fn inversion_of_the_static_map_is_the_identity_inside_the_workspace(
        u_star in inner_cube(), u_prev in cube(),
    ) {
        let map = identified_map().clone();
        let p_ref = map.predict(&(u_star * P_MAX));
        let sol = offline(Regularization::none()).invert(&map, &p_ref, &softctl_core::chambers::Pressures::from(u_prev * P_MAX)).unwrap();
        prop_assert!((sol.tip - p_ref).norm() < 1e-6, "{:?} for u* = {:?}", sol, u_star);
    }

    #[test]
    fn inversion_bias_with_the_paper_weights_obeys_its_bounds(
        u_star in inner_cube(), u_prev in cube(),
    ) {
        let map = identified_map().clone();
        let p_ref = map.predict(&(u_star * P_MAX));
        let reg = Regularization::paper();
        let sol = offline(reg).invert(&map, &p_ref, &softctl_core::chambers::Pressures::from(u_prev * P_MAX)).unwrap();
        let e = (sol.tip - p_ref).norm();
        // J(û) ≤ J(u*): ‖e‖² ≤ λ_P ‖u*‖² + λ_ΔP ‖u* − u_prev‖²  (≤ 7.4 mm here)
        let cost_bound = (reg.lambda_p * u_star.norm_squared()
            + reg.lambda_dp * (u_star - u_prev).norm_squared()).sqrt();
        prop_assert!(e <= cost_bound * (1.0 + 1e-9) + 1e-9, "{} > {}", e, cost_bound);
        // interior stationarity: J_fᵀ e = −(λ_P û + λ_ΔP (û − u_prev)) exactly
        let interior = sol.u.fixed::<3>().iter().all(|&v| v > 1e-9 && v < 1.0 - 1e-9);
        let (_, jf) = map.predict_with_jacobian(&sol.pressure.fixed::<3>());
        let s = sigma_min(&jf);
        if interior && s > 1.0 {
            let g_reg = sol.u.fixed::<3>() * reg.lambda_p + (sol.u.fixed::<3>() - u_prev) * reg.lambda_dp;
            let stationary_bound = g_reg.norm() / s;
            prop_assert!(e <= stationary_bound * (1.0 + 1e-6) + 1e-7,
                "{} > {} (σ_min {})", e, stationary_bound, s);
        }
    }
}
