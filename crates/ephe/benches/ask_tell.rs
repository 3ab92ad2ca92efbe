//! One ask + tell at dim = 256, N = 20 for each method (no environment).
use criterion::{Criterion, criterion_group, criterion_main};
use ephe::{EpheConfig, FdConfig, MethodConfig, Optimizer, PgpeConfig};
use std::hint::black_box;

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
    // Distinct positive returns, fixed across generations.
    let returns: Vec<f64> = (0..20).map(|i| 1.0 + ((i * 7) % 20) as f64).collect();
    let mut group = c.benchmark_group("ask_tell_dim256_n20");
    for config in configs {
        let name = config.name();
        let mut opt = config.build().unwrap();
        group.bench_function(name, |b| {
            b.iter(|| {
                black_box(opt.ask());
                black_box(opt.tell(&returns).unwrap());
            })
        });
    }
    group.finish();
}

criterion_group!(benches, ask_tell);
criterion_main!(benches);
