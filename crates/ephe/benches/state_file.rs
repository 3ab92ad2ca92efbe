//! A state file's round trip at n = 256 (what every `ephe ask` and `ephe tell` pays on top
//! of the update): `State::from_json` (parse, check) and `State::to_json`, and the same
//! in CBOR (`from_bytes`, `to_cbor`), of a CMA-ES and an ephe_full state after 30
//! generations, and of a diagonal EPHE state for scale.
use criterion::{Criterion, criterion_group, criterion_main};
use ephe::state::State;
use ephe::{CmaesConfig, EpheConfig, MethodConfig};
use std::hint::black_box;

/// A state of `config` after 30 told generations with a fixed ranking of the returns.
fn told_state(config: MethodConfig) -> State {
    let mut state = State::new(config, 7).unwrap();
    for _ in 0..30 {
        let n = state.ask().candidates.len();
        let returns: Vec<f64> = (0..n).map(|i| 1.0 + ((i * 7) % n) as f64).collect();
        state.tell(&returns).unwrap();
    }
    state
}

fn state_file(c: &mut Criterion) {
    let dim = 256;
    let configs = [
        MethodConfig::Cmaes(CmaesConfig::new(vec![0.5; dim], 0.3).population(20)),
        MethodConfig::EpheFull(EpheConfig::new(vec![0.5; dim], 0.3)),
        MethodConfig::Ephe(EpheConfig::new(vec![0.5; dim], 0.3)),
    ];
    let mut group = c.benchmark_group("state_file_dim256");
    for config in configs {
        let name = config.name();
        let state = told_state(config);
        let text = state.to_json().unwrap();
        group.bench_function(format!("{name}/from_json"), |b| {
            b.iter(|| black_box(State::from_json(black_box(&text)).unwrap()))
        });
        group.bench_function(format!("{name}/to_json"), |b| {
            b.iter(|| black_box(state.to_json().unwrap()))
        });
        let bytes = state.to_cbor().unwrap();
        group.bench_function(format!("{name}/from_cbor"), |b| {
            b.iter(|| black_box(State::from_bytes(black_box(&bytes)).unwrap()))
        });
        group.bench_function(format!("{name}/to_cbor"), |b| {
            b.iter(|| black_box(state.to_cbor().unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, state_file);
criterion_main!(benches);
