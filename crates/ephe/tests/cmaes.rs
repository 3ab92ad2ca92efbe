//! CMA-ES against the tutorial's formulas and on problems where step-size control matters.

use ephe::{AnyOptimizer, CmaesConfig, Error, MethodConfig, Optimizer};

#[test]
fn the_default_parameters_are_the_tutorials() {
    // n = 10: lambda = 4 + floor(3 ln 10) = 10, mu = 5 (the values pycma prints too).
    let opt = CmaesConfig::new(vec![0.0; 10], 1.0).build().unwrap();
    let p = opt.parameters();
    assert_eq!(opt.population(), 10);
    assert_eq!(p.mu, 5);
    let w = [0.456273, 0.270753, 0.162231, 0.085234, 0.02551];
    for (a, b) in p.weights.iter().zip(w) {
        assert!((a - b).abs() < 1e-6);
    }
    assert!((p.mu_eff - 3.1672992814107017).abs() < 1e-12);
    assert!((p.c_sigma - 0.28442858794636744).abs() < 1e-12);
    assert!((p.d_sigma - 1.2844285879463675).abs() < 1e-12);
    assert!((p.c_c - 0.29499038303562225).abs() < 1e-12);
    assert!((p.c_1 - 0.015283824524751714).abs() < 1e-12);
    assert!((p.c_mu - 0.02015428276120837).abs() < 1e-12);
}

#[test]
fn one_update_by_hand() {
    let n = 3;
    let mut opt = CmaesConfig::new(vec![0.5, -0.5, 1.0], 0.3)
        .seed(5)
        .build()
        .unwrap();
    let p = opt.parameters().clone();
    let x = opt.ask().to_vecs();
    let returns: Vec<f64> = x
        .iter()
        .map(|t| -t.iter().map(|v| v * v).sum::<f64>())
        .collect();
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| returns[b].total_cmp(&returns[a]));
    let (m0, sigma) = ([0.5, -0.5, 1.0], 0.3);
    // y_i = (x_i - m) / sigma, y_w = sum w_i y_i; m' = m + sigma y_w.
    let y: Vec<Vec<f64>> = order[..p.mu]
        .iter()
        .map(|&k| (0..n).map(|i| (x[k][i] - m0[i]) / sigma).collect())
        .collect();
    let yw: Vec<f64> = (0..n)
        .map(|i| y.iter().zip(&p.weights).map(|(yk, w)| w * yk[i]).sum())
        .collect();
    opt.tell(&returns).unwrap();
    for i in 0..n {
        assert!((opt.mean()[i] - (m0[i] + sigma * yw[i])).abs() < 1e-12);
    }
    // C_0 = I, so p_sigma = sqrt(c_s (2 - c_s) mu_eff) y_w, and sigma follows Eq. 44.
    let ps: Vec<f64> = yw
        .iter()
        .map(|v| (p.c_sigma * (2.0 - p.c_sigma) * p.mu_eff).sqrt() * v)
        .collect();
    let ps_norm = ps.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sigma1 = sigma * ((p.c_sigma / p.d_sigma) * (ps_norm / p.chi_n - 1.0)).exp();
    assert!((opt.sigma() - sigma1).abs() < 1e-12);
    // h_sigma, p_c and C' (Eqs. 45, 47).
    let h = ps_norm / (1.0 - (1.0 - p.c_sigma).powi(2)).sqrt()
        < (1.4 + 2.0 / (n as f64 + 1.0)) * p.chi_n;
    let h = if h { 1.0 } else { 0.0 };
    let pc: Vec<f64> = yw
        .iter()
        .map(|v| h * (p.c_c * (2.0 - p.c_c) * p.mu_eff).sqrt() * v)
        .collect();
    let delta = (1.0 - h) * p.c_c * (2.0 - p.c_c);
    for i in 0..n {
        for j in 0..n {
            let eye = if i == j { 1.0 } else { 0.0 };
            let rank_mu: f64 = y
                .iter()
                .zip(&p.weights)
                .map(|(yk, w)| w * yk[i] * yk[j])
                .sum();
            let c = (1.0 + p.c_1 * delta - p.c_1 - p.c_mu) * eye
                + p.c_1 * pc[i] * pc[j]
                + p.c_mu * rank_mu;
            assert!(
                (opt.covariance()[j * n + i] - c).abs() < 1e-12,
                "C[{i}][{j}]"
            );
        }
    }
}

/// A narrow valley along theta_0 = theta_1, its optimum at (1, 1).
fn valley(t: &[f64]) -> f64 {
    (-(50.0 * (t[0] - t[1]).powi(2) + (t[0] + t[1] - 2.0).powi(2))).exp()
}

#[test]
fn it_travels_the_valley_that_stalls_ephe() {
    // EPHE (diagonal or full) stalls in 19 of 20 of these runs (see ephe_full's docs).
    let mut failures = Vec::new();
    for seed in 0..20 {
        let mut opt = CmaesConfig::new(vec![0.0, 0.0], 1.0)
            .seed(seed)
            .build()
            .unwrap();
        for _ in 0..150 {
            let r: Vec<f64> = opt.ask().iter().map(valley).collect();
            opt.tell(&r).unwrap();
        }
        let err = ((opt.mean()[0] - 1.0).powi(2) + (opt.mean()[1] - 1.0).powi(2)).sqrt();
        if err > 1e-3 {
            failures.push((seed, err));
        }
    }
    assert!(failures.len() <= 1, "{failures:?}");
}

#[test]
fn it_solves_the_shifted_quadratic_in_10_dimensions() {
    let target: Vec<f64> = (0..10)
        .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
        .collect();
    let f = |t: &[f64]| {
        let d2: f64 = t.iter().zip(&target).map(|(x, c)| (x - c).powi(2)).sum();
        (-d2 / 10.0).exp()
    };
    let mut failures = 0;
    for seed in 0..20 {
        let mut opt = CmaesConfig::new(vec![0.0; 10], 2.0)
            .seed(seed)
            .build()
            .unwrap();
        for _ in 0..120 {
            let r: Vec<f64> = opt.ask().iter().map(f).collect();
            opt.tell(&r).unwrap();
        }
        let d: f64 = opt
            .mean()
            .iter()
            .zip(&target)
            .map(|(x, c)| (x - c).powi(2))
            .sum();
        if d.sqrt() > 0.05 {
            failures += 1;
        }
    }
    assert!(failures <= 1, "{failures} of 20 failed");
}

#[test]
fn it_checkpoints_and_rejects_bad_settings() {
    let config: MethodConfig = serde_json::from_str(
        r#"{"method": "cmaes", "initial_mean": [0.0, 0.0], "initial_std": [1.0, 0.5], "seed": 2}"#,
    )
    .unwrap();
    let mut opt = config.build().unwrap();
    for _ in 0..4 {
        let r: Vec<f64> = opt.ask().iter().map(valley).collect();
        opt.tell(&r).unwrap();
    }
    let mut resumed: AnyOptimizer =
        serde_json::from_str(&serde_json::to_string(&opt).unwrap()).unwrap();
    resumed.validate().unwrap();
    for _ in 0..4 {
        let a: Vec<f64> = opt.ask().iter().map(valley).collect();
        let b: Vec<f64> = resumed.ask().iter().map(valley).collect();
        assert_eq!(opt.tell(&a).unwrap(), resumed.tell(&b).unwrap());
    }
    assert!(
        CmaesConfig::new(vec![0.0], 1.0)
            .population(1)
            .build()
            .is_err()
    );
    assert!(matches!(
        CmaesConfig::new(vec![0.0, 0.0], -1.0).build(),
        Err(Error::NotPositive { .. })
    ));
    let mut opt = CmaesConfig::new(vec![0.0, 0.0], 1.0).build().unwrap();
    opt.ask();
    assert!(matches!(
        opt.tell(&[1.0]),
        Err(Error::WrongReturnCount { .. })
    ));
    assert!(matches!(
        opt.tell(&[f64::NAN; 6]),
        Err(Error::NonFiniteReturn { .. })
    ));
}
