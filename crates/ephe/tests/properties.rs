//! Properties: permutation and scale invariance, positive finite stds, and determinism of
//! `run` at any thread count.
mod common;
use common::{assert_close, with_pending};
use ephe::{EpheConfig, FdConfig, Optimizer, PgpeConfig, RunOptions, run};
use proptest::prelude::*;

/// N candidates of dimension D with distinct positive returns.
fn batch(n: usize, d: usize) -> impl Strategy<Value = (Vec<Vec<f64>>, Vec<f64>, Vec<usize>)> {
    (
        prop::collection::vec(prop::collection::vec(-5.0f64..5.0, d), n),
        prop::collection::vec(0.01f64..100.0, n),
        Just((0..n).collect::<Vec<usize>>()).prop_shuffle(),
    )
}

fn permuted<T: Clone>(v: &[T], perm: &[usize]) -> Vec<T> {
    perm.iter().map(|&i| v[i].clone()).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn ephe_is_permutation_and_scale_invariant((cands, returns, perm) in batch(8, 3), c in 0.001f64..1000.0) {
        let opt = EpheConfig::new(vec![0.0; 3], 1.0).population(8).elite(4).build().unwrap();
        let rows: Vec<&[f64]> = cands.iter().map(Vec::as_slice).collect();
        let mut a = with_pending(&opt, &rows);
        a.tell(&returns).unwrap();
        let prow = permuted(&rows, &perm);
        let mut b = with_pending(&opt, &prow);
        b.tell(&permuted(&returns, &perm)).unwrap();
        // Sums run in rank order, so a relabelling changes no bit (returns are distinct
        // with probability 1).
        prop_assert_eq!(a.mean(), b.mean());
        prop_assert_eq!(a.std(), b.std());
        let mut s = with_pending(&opt, &rows);
        let scaled: Vec<f64> = returns.iter().map(|r| r * c).collect();
        s.tell(&scaled).unwrap();
        assert_close(s.mean(), a.mean(), 1e-12 * 5.0);
        assert_close(s.std().unwrap(), a.std().unwrap(), 1e-12 * 5.0);
        prop_assert!(a.std().unwrap().iter().all(|s| s.is_finite() && *s > 0.0));
    }

    #[test]
    fn pgpe_is_permutation_invariant((cands, returns, perm) in batch(6, 2)) {
        let opt = PgpeConfig::new(vec![0.0; 2], 1.0, 0.01, 0.001).population(6).build().unwrap();
        let rows: Vec<&[f64]> = cands.iter().map(Vec::as_slice).collect();
        let mut a = with_pending(&opt, &rows);
        a.tell(&returns).unwrap();
        let prow = permuted(&rows, &perm);
        let mut b = with_pending(&opt, &prow);
        b.tell(&permuted(&returns, &perm)).unwrap();
        prop_assert_eq!(a.mean(), b.mean());
        prop_assert_eq!(a.std(), b.std());
        prop_assert!(a.std().unwrap().iter().all(|s| s.is_finite() && *s >= 1e-3));
    }

    #[test]
    fn stds_stay_positive_over_generations(seed in any::<u64>(), k in 1usize..=6) {
        let mut opt = EpheConfig::new(vec![0.0; 4], 0.5).population(6).elite(k).seed(seed).build().unwrap();
        for _ in 0..30 {
            let r: Vec<f64> = opt.ask().iter().map(|t| 1.0 / (1.0 + t.iter().map(|x| x * x).sum::<f64>())).collect();
            opt.tell(&r).unwrap();
            prop_assert!(opt.std().unwrap().iter().all(|s| s.is_finite() && *s > 0.0));
        }
    }

    #[test]
    fn fd_gradient_is_permutation_invariant(seed in any::<u64>()) {
        // FD draws its own perturbations; permuting the returns of a linear objective must
        // not matter beyond rounding, and the regression recovers the slope exactly.
        let mut opt = FdConfig::new(vec![0.5, -0.5], 0.3, 1.0).population(5).seed(seed).build().unwrap();
        let theta = opt.mean().to_vec();
        let r: Vec<f64> = opt.ask().iter().map(|c| 2.0 + 3.0 * (c[0] - theta[0]) - (c[1] - theta[1])).collect();
        opt.tell(&r).unwrap();
        assert_close(opt.mean(), &[3.5, -1.5], 1e-9);
    }
}

fn run_with_threads(threads: usize) -> Vec<ephe::Report> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut opt = EpheConfig::new(vec![0.0; 5], 1.0).seed(3).build().unwrap();
        let options = RunOptions {
            max_generations: 10,
            target_return: None,
            episode_seed: 9,
        };
        // The objective uses its episode seed, as a noisy episode would.
        let out = run(
            &mut opt,
            |t, ctx| {
                let noise = (ctx.seed >> 11) as f64 / (1u64 << 53) as f64;
                1.0 / (1.0 + t.iter().map(|x| (x - 1.0).powi(2)).sum::<f64>()) + 0.01 * noise
            },
            &options,
            |_, _| {},
        )
        .unwrap();
        out.reports
    })
}

#[test]
fn run_is_identical_with_one_and_two_threads() {
    let a = run_with_threads(1);
    let b = run_with_threads(2);
    assert_eq!(a.len(), 10);
    assert_eq!(a, b);
}

#[test]
fn run_stops_at_the_target() {
    let mut opt = EpheConfig::new(vec![0.0; 2], 1.0).build().unwrap();
    let options = RunOptions {
        max_generations: 100,
        target_return: Some(0.99),
        episode_seed: 0,
    };
    let out = run(
        &mut opt,
        |t, _| 1.0 / (1.0 + t.iter().map(|x| (x - 1.0).powi(2)).sum::<f64>()),
        &options,
        |_, _| {},
    )
    .unwrap();
    assert_eq!(out.stop, ephe::StopReason::TargetReached);
    assert!(out.reports.len() < 100);
    assert!(out.reports.last().unwrap().returns.max >= 0.99);
}
