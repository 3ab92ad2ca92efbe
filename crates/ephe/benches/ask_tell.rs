//! One ask + tell at dim = 256, N = 20 for each method (no environment), and CMA-ES at
//! dim 16, 64 and 256 with its default lambda and with lambda = 20, with the full C and as
//! sep-CMA-ES (`diagonal`).
use criterion::{Criterion, criterion_group, criterion_main};
use ephe::{CmaesConfig, EpheConfig, FdConfig, MethodConfig, Optimizer, PgpeConfig};
use std::hint::black_box;

/// Distinct positive returns, fixed across generations.
fn returns(n: usize) -> Vec<f64> {
    (0..n).map(|i| 1.0 + ((i * 7) % n) as f64).collect()
}

fn ask_tell(c: &mut Criterion) {
    let dim = 256;
    let configs = [
        MethodConfig::Ephe(EpheConfig::new(vec![0.0; dim], 1.0)),
        MethodConfig::Pgpe(
            PgpeConfig::new(vec![0.0; dim], 1.0)
                .learning_rate_mean(1e-3)
                .learning_rate_std(1e-4),
        ),
        MethodConfig::Fd(FdConfig::new(vec![0.0; dim], 3.46, 0.1)),
    ];
    let r = returns(20);
    let mut group = c.benchmark_group("ask_tell_dim256_n20");
    for config in configs {
        let name = config.name();
        let mut opt = config.build().unwrap();
        group.bench_function(name, |b| {
            b.iter(|| {
                black_box(opt.ask());
                black_box(opt.tell(&r).unwrap());
            })
        });
    }
    group.finish();
}

/// CMA-ES ask + tell; the returns are a fixed ranking, so C keeps changing (as on a real
/// problem) and the lazy schedule's decompositions are amortised over the iterations. With
/// returns unrelated to the candidates C drifts without bound, so every 200 generations
/// the optimizer starts again (its build is amortised too).
fn cmaes(c: &mut Criterion) {
    let mut group = c.benchmark_group("cmaes_ask_tell");
    for dim in [16, 64, 256] {
        let default = CmaesConfig::new(vec![0.0; dim], 1.0).lambda();
        let mut lambdas = vec![default];
        if default != 20 {
            lambdas.push(20);
        }
        for (lambda, kind) in lambdas.iter().flat_map(|&l| [(l, "full"), (l, "sep")]) {
            let config = CmaesConfig::new(vec![0.0; dim], 1.0)
                .population(lambda)
                .diagonal(kind == "sep");
            let mut opt = config.clone().build().unwrap();
            let r = returns(lambda);
            group.bench_function(format!("{kind}/dim{dim}/lambda{lambda}"), |b| {
                b.iter(|| {
                    if opt.generation() == 200 {
                        opt = config.clone().build().unwrap();
                    }
                    black_box(opt.ask());
                    black_box(opt.tell(&r).unwrap());
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, ask_tell, cmaes);
criterion_main!(benches);
