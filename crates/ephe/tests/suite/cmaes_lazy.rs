//! CMA-ES's lazy eigendecomposition (the tutorial's section B.2, pycma's and purecma's gaps) and
//! sep-CMA-ES (Ros and Hansen 2008): the schedule against a hand-computed gap, checkpoints
//! that resume bit for bit, older state files, sep-CMA-ES's learning rates and its solving,
//! and the evaluations the lazy schedule costs on the sphere and the ellipsoid.

use ephe::{Cmaes, CmaesConfig, Optimizer};

/// A cost function.
type Cost = fn(&[f64]) -> f64;

fn sphere(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}

fn ellipsoid(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    x.iter()
        .enumerate()
        .map(|(i, v)| 1e6f64.powf(i as f64 / (n - 1.0)) * v * v)
        .sum()
}

/// One generation on `f` (minimised).
fn step(opt: &mut Cmaes, f: Cost) {
    let costs: Vec<f64> = opt.ask().iter().map(f).collect();
    opt.tell(&costs).unwrap();
}

/// Evaluations until the best cost of a generation is below 1e-8 (None within `budget`).
fn evaluations_to_target(config: CmaesConfig, f: Cost, budget: u64) -> Option<u64> {
    let mut opt = config.build().unwrap();
    let mut evaluations = 0;
    while evaluations < budget {
        let costs: Vec<f64> = opt.ask().iter().map(f).collect();
        evaluations += costs.len() as u64;
        if costs.iter().copied().fold(f64::INFINITY, f64::min) < 1e-8 {
            return Some(evaluations);
        }
        opt.tell(&costs).unwrap();
    }
    None
}

fn median(mut v: Vec<u64>) -> u64 {
    v.sort();
    v[v.len() / 2]
}

/// c_1 + c_mu of the active update by hand for dimension n and population lambda:
/// w'_i = ln((lambda + 1) / 2) - ln i over the mu = lambda / 2 best, mu_eff = (sum w')^2 /
/// sum w'^2, c_1 = 2 / ((n + 1.3)^2 + mu_eff), c_mu = 2 (1/4 + mu_eff - 2 + 1/mu_eff) /
/// ((n + 2)^2 + mu_eff).
fn rates_by_hand(n: f64, lambda: usize) -> f64 {
    let half = (lambda as f64 + 1.0) / 2.0;
    let w: Vec<f64> = (1..=lambda / 2)
        .map(|i| half.ln() - (i as f64).ln())
        .collect();
    let mu_eff = w.iter().sum::<f64>().powi(2) / w.iter().map(|v| v * v).sum::<f64>();
    let c_1 = 2.0 / ((n + 1.3).powi(2) + mu_eff);
    let c_mu = 2.0 * (0.25 + mu_eff - 2.0 + 1.0 / mu_eff) / ((n + 2.0).powi(2) + mu_eff);
    c_1 + c_mu
}

/// The generations at which the first `count` asks found C decomposed.
fn schedule(opt: &mut Cmaes, count: usize) -> Vec<u64> {
    let mut seen = Vec::new();
    for _ in 0..count {
        opt.ask();
        seen.push(opt.decomposed_at().unwrap());
        step(opt, sphere);
    }
    seen
}

#[test]
fn the_gap_is_pycmas_below_64_dimensions_purecmas_from_64_and_the_schedule_follows_it() {
    // n = 50, lambda = 4: pycma's gap 1 / (10 n (c_1 + c_mu)) = 1.90 generations.
    let gap = 1.0 / (10.0 * 50.0 * rates_by_hand(50.0, 4));
    assert!((gap - 1.9017).abs() < 1e-3, "{gap}");
    let config = CmaesConfig::new(vec![1.0; 50], 0.5).population(4);
    let mut opt = config.minimize(true).build().unwrap();
    assert!((opt.parameters().decomposition_gap - gap).abs() < 1e-12 * gap);
    // Nothing is decomposed before the first ask; then every 2 generations.
    assert_eq!(opt.decomposed_at(), None);
    assert_eq!(schedule(&mut opt, 7), [0, 0, 2, 2, 4, 4, 6]);

    // n = 100, lambda = 10: purecma's 0.5 / (n (c_1 + c_mu)) = 9.47 generations (five
    // times pycma's 1.89), so every 10 generations.
    let gap = 0.5 / (100.0 * rates_by_hand(100.0, 10));
    assert!((gap - 9.4718).abs() < 1e-3, "{gap}");
    let config = CmaesConfig::new(vec![1.0; 100], 0.5).population(10);
    let mut opt = config.minimize(true).build().unwrap();
    assert!((opt.parameters().decomposition_gap - gap).abs() < 1e-12 * gap);
    let seen = schedule(&mut opt, 21);
    assert_eq!(seen[..10], [0; 10]);
    assert_eq!(seen[10..20], [10; 10]);
    assert_eq!(seen[20], 20);

    // A wait set by hand (2.5 generations) in 5 dimensions: 0, 3, 6, 9.
    let mut opt = CmaesConfig::new(vec![1.0; 5], 0.5)
        .decomposition_wait(2.5)
        .minimize(true)
        .build()
        .unwrap();
    assert_eq!(schedule(&mut opt, 10), [0, 0, 0, 3, 3, 3, 6, 6, 6, 9]);
    // Below ~90 dimensions the default gap is under one generation: every generation.
    let small = CmaesConfig::new(vec![1.0; 10], 0.5).build().unwrap();
    assert!(small.parameters().decomposition_gap < 1.0);
    let wait = CmaesConfig::new(vec![1.0; 10], 0.5).decomposition_wait(-1.0);
    assert!(wait.build().is_err());
}

/// Saves `opt` as JSON and loads it back.
fn reloaded(opt: &Cmaes) -> Cmaes {
    serde_json::from_str(&serde_json::to_string(opt).unwrap()).unwrap()
}

#[test]
fn a_checkpoint_mid_schedule_resumes_bit_for_bit() {
    for config in [
        CmaesConfig::new(vec![1.0; 100], 0.5).population(10),
        CmaesConfig::new(vec![1.0; 6], 0.5).decomposition_wait(2.5),
        CmaesConfig::new(vec![1.0; 6], 0.5).diagonal(true),
    ] {
        let config = config.minimize(true).seed(11);
        let mut straight = config.clone().build().unwrap();
        for _ in 0..12 {
            step(&mut straight, ellipsoid);
        }
        // Cut after every tell and after every ask (pending candidates) of a second run.
        for cut in 0..12 {
            let mut a = config.clone().build().unwrap();
            for _ in 0..cut {
                step(&mut a, ellipsoid);
            }
            let mut b = reloaded(&a);
            assert_eq!(a, b);
            b.ask();
            let mut b = reloaded(&b);
            let costs: Vec<f64> = b.ask().iter().map(ellipsoid).collect();
            b.tell(&costs).unwrap();
            for _ in cut + 1..12 {
                b = reloaded(&b);
                step(&mut b, ellipsoid);
            }
            assert_eq!(b, straight, "cut at {cut}");
            let bits = |o: &Cmaes| o.mean().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&b), bits(&straight));
        }
    }
}

#[test]
fn a_state_without_the_schedule_loads_and_is_decomposed() {
    // A state written before the lazy schedule: the same JSON without `decomposed_at` and
    // `decomposed_covariance`. That version decomposed every generation, which
    // `decomposition_wait = 0` does too; its pending candidates are updated with the current
    // C's B and D, exactly as it would have.
    let config = CmaesConfig::new(vec![1.0; 4], 0.5)
        .decomposition_wait(0.0)
        .minimize(true);
    let mut opt = config.build().unwrap();
    for _ in 0..3 {
        step(&mut opt, ellipsoid);
    }
    for pending in [false, true] {
        let mut now = opt.clone();
        if pending {
            now.ask();
        }
        let mut json = serde_json::to_value(&now).unwrap();
        let object = json.as_object_mut().unwrap();
        assert!(object.remove("decomposition").is_some());
        let mut old: Cmaes = serde_json::from_value(json).unwrap();
        // Pending candidates were drawn with the current C's B and D: the load decomposes
        // it for their tell; with nothing pending, the next ask does.
        let expected = pending.then(|| opt.generation());
        assert_eq!(old.decomposed_at(), expected);
        for _ in 0..5 {
            step(&mut old, ellipsoid);
            step(&mut now, ellipsoid);
        }
        assert_eq!(old, now);
    }
    // A schedule that does not fit is refused.
    let mut json = serde_json::to_value(&opt).unwrap();
    json["decomposition"]["generation"] = serde_json::json!(99);
    assert!(serde_json::from_value::<Cmaes>(json).is_err());
}

/// The optimizer of a state file of the first lazy version (`decomposed_at` and, when C
/// had changed since, the `decomposed_covariance` it decomposed), written by that version's
/// `ephe` binary: n = 6, decomposition_wait = 3, seed 7, minimising the sphere for 5
/// generations (decomposed at generations 0 and 3), then asked (`_asked`) or not (`_told`).
fn first_lazy_version(name: &str) -> serde_json::Value {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_state_of_the_first_lazy_version_continues_bit_for_bit() {
    let config = CmaesConfig::new(vec![1.0, -0.5, 2.0, 0.25, -1.5, 0.75], 0.5)
        .decomposition_wait(3.0)
        .minimize(true)
        .seed(7);
    let mut now = config.build().unwrap();
    for _ in 0..5 {
        step(&mut now, sphere);
    }
    assert_eq!(now.decomposed_at(), Some(3));
    for (name, pending) in [
        ("cmaes_lazy_v1_told.json", false),
        ("cmaes_lazy_v1_asked.json", true),
    ] {
        let mut json = first_lazy_version(name);
        // The optimizer's tag in the state file (the method) is not part of Cmaes's form.
        assert_eq!(
            json.as_object_mut().unwrap().remove("method").unwrap(),
            "cmaes"
        );
        assert_eq!(json["decomposed_at"], 3, "{name}");
        assert!(json["decomposed_covariance"].is_object(), "{name}");
        let mut old: Cmaes = serde_json::from_value(json).unwrap();
        let mut now = now.clone();
        if pending {
            now.ask();
        }
        // B and D of generation 3's C, decomposed on load, are the ones the run has.
        assert_eq!(old, now, "{name}");
        // Written in the new form, without the old keys.
        let written = serde_json::to_value(&old).unwrap();
        assert!(
            written.get("decomposed_at").is_none()
                && written.get("decomposed_covariance").is_none()
        );
        assert_eq!(written["decomposition"]["generation"], 3);
        for _ in 0..6 {
            step(&mut old, sphere);
            step(&mut now, sphere);
        }
        assert_eq!(old, now, "{name}");
    }
}

/// A change to a state's JSON.
type Edit<'a> = Box<dyn Fn(&mut serde_json::Value) + 'a>;

#[test]
fn a_loaded_decomposition_is_checked() {
    let mut opt = CmaesConfig::new(vec![1.0; 5], 0.5)
        .decomposition_wait(2.0)
        .minimize(true)
        .build()
        .unwrap();
    for _ in 0..3 {
        step(&mut opt, ellipsoid);
    }
    let good = serde_json::to_value(&opt).unwrap();
    let packed = |values: &[f64]| {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        serde_json::json!({ "f64le_base64": base64::Engine::encode(&base64::engine::general_purpose::STANDARD, bytes) })
    };
    let b = opt.decomposition().unwrap().basis.clone();
    let d = opt.decomposition().unwrap().scales.clone();
    let edits: Vec<(&str, Edit)> = vec![
        (
            "B of the wrong size",
            Box::new(|j| j["decomposition"]["basis"] = packed(&b[..20])),
        ),
        (
            "D of the wrong size",
            Box::new(|j| j["decomposition"]["scales"] = packed(&d[..4])),
        ),
        (
            "a negative D",
            Box::new(|j| {
                let mut d = d.clone();
                d[2] = -d[2];
                j["decomposition"]["scales"] = packed(&d)
            }),
        ),
        (
            "a column of B not of unit length",
            Box::new(|j| {
                let mut b = b.clone();
                b[7] *= 1.001;
                j["decomposition"]["basis"] = packed(&b)
            }),
        ),
        (
            "a D that samples beyond f64",
            Box::new(|j| {
                let mut d = d.clone();
                d[0] = 1e307;
                j["decomposition"]["scales"] = packed(&d)
            }),
        ),
        (
            "a generation after the current one",
            Box::new(|j| j["decomposition"]["generation"] = serde_json::json!(4)),
        ),
        (
            "the older form beside it",
            Box::new(|j| j["decomposed_at"] = serde_json::json!(2)),
        ),
        (
            "an unknown key",
            Box::new(|j| j["decomposition"]["extra"] = serde_json::json!(1)),
        ),
    ];
    assert!(serde_json::from_value::<Cmaes>(good.clone()).is_ok());
    for (what, edit) in edits {
        let mut json = good.clone();
        edit(&mut json);
        assert!(
            serde_json::from_value::<Cmaes>(json).is_err(),
            "{what} was accepted"
        );
    }
}

#[test]
fn sep_cmaes_rates_are_the_papers() {
    // n = 10, lambda = 10, active: the full C's c_1 = 2 / (11.3^2 + mu_eff) and c_mu (see
    // tests/cmaes.rs, pycma's values), times (n + 2) / 3 = 4 (Ros and Hansen 2008).
    let full = CmaesConfig::new(vec![0.0; 10], 1.0).build().unwrap();
    let sep = CmaesConfig::new(vec![0.0; 10], 1.0)
        .diagonal(true)
        .build()
        .unwrap();
    let (f, s) = (full.parameters(), sep.parameters());
    assert!((s.c_1 - 4.0 * 0.015283824524751714).abs() < 1e-15);
    assert!((s.c_mu - 4.0 * 0.02355177665041747).abs() < 1e-15);
    assert_eq!(
        (f.weights.clone(), f.mu_eff, f.c_sigma),
        (s.weights.clone(), s.mu_eff, s.c_sigma)
    );
    // c_mu is at most 1 - c_1: in 2 dimensions with lambda = 40, 2 (1/4 + mu_eff - 2 +
    // 1/mu_eff) / (16 + mu_eff) (n + 2) / 3 would exceed it.
    let sep2 = CmaesConfig::new(vec![0.0; 2], 1.0)
        .population(40)
        .diagonal(true)
        .build()
        .unwrap();
    let p = sep2.parameters();
    assert_eq!(p.c_mu, 1.0 - p.c_1);
    // Its C is its variances; nothing is decomposed, and the state holds no n x n matrix.
    assert!(sep.covariance().is_empty());
    assert_eq!(sep.variances(), vec![1.0; 10]);
    let json = serde_json::to_string(&sep).unwrap();
    assert!(json.contains("\"variances\""));
}

#[test]
fn sep_cmaes_solves_the_30d_sphere_and_ellipsoid() {
    for f in [sphere as Cost, ellipsoid] {
        let config = CmaesConfig::new(vec![1.0; 30], 0.5)
            .diagonal(true)
            .minimize(true)
            .seed(2);
        let evaluations = evaluations_to_target(config, f, 200_000);
        assert!(evaluations.is_some(), "sep-CMA-ES did not reach 1e-8");
    }
    // The separable ellipsoid is where sep-CMA-ES beats the full C (fewer evaluations).
    let sep = CmaesConfig::new(vec![1.0; 30], 0.5)
        .diagonal(true)
        .minimize(true);
    let full = CmaesConfig::new(vec![1.0; 30], 0.5).minimize(true);
    let (s, f) = (
        evaluations_to_target(sep, ellipsoid, 200_000).unwrap(),
        evaluations_to_target(full, ellipsoid, 200_000).unwrap(),
    );
    assert!(s < f, "sep {s} vs full {f}");
}

#[test]
fn the_lazy_schedule_costs_no_evaluations() {
    // The median over 5 seeds of the evaluations to 1e-8 within 10 % of decomposing every
    // generation: at n = 100 on the sphere (the default, purecma's gap, 5.9 generations at the default
    // lambda), and on the 10-d ellipsoid with a wait of 3 generations (beyond the default
    // gap of 0.26, which decomposes every generation there).
    let cases: [(usize, Cost, Option<f64>); 2] = [(100, sphere, None), (10, ellipsoid, Some(3.0))];
    for (n, f, wait) in cases {
        let runs = |lazy: bool| {
            median(
                (0..5)
                    .map(|seed| {
                        let mut c = CmaesConfig::new(vec![1.0; n], 0.5)
                            .minimize(true)
                            .seed(seed);
                        c = match (lazy, wait) {
                            (false, _) => c.decomposition_wait(0.0),
                            (true, Some(w)) => c.decomposition_wait(w),
                            (true, None) => c,
                        };
                        evaluations_to_target(c, f, 1_000_000).unwrap()
                    })
                    .collect(),
            )
        };
        let (every, lazy) = (runs(false), runs(true));
        let ratio = lazy as f64 / every as f64;
        assert!(
            (0.9..=1.1).contains(&ratio),
            "n = {n}: lazy {lazy} vs every generation {every} evaluations"
        );
        eprintln!("n = {n}: lazy {lazy}, every generation {every} evaluations");
    }
}

#[test]
fn a_full_c_too_large_for_its_state_file_is_refused() {
    // n = 5001: C and B would need about 400 MB of base64 in the state file.
    let n = ephe::cmaes::MAX_FULL_DIM + 1;
    let e = CmaesConfig::new(vec![0.0; n], 1.0).build().unwrap_err();
    assert!(e.to_string().contains("diagonal = true"), "{e}");
    let sep = CmaesConfig::new(vec![0.0; n], 1.0).diagonal(true).build();
    assert!(sep.is_ok());
}
