//! Golden values: a fixed seed gives fixed means and stds after 5 generations on a fixed
//! objective. Update them only after a deliberate change of an algorithm or of the seeding.
mod common;
use common::assert_close;
use ephe::{EpheConfig, FdConfig, MethodConfig, Optimizer, PgpeConfig, RunOptions, run};

/// 1 / (1 + |theta - (1, -1, 0.5)|^2): positive and free of libm calls.
fn objective(theta: &[f64]) -> f64 {
    let c = [1.0, -1.0, 0.5];
    1.0 / (1.0
        + theta
            .iter()
            .zip(&c)
            .map(|(t, c)| (t - c).powi(2))
            .sum::<f64>())
}

fn five_generations(config: MethodConfig) -> (Vec<f64>, Option<Vec<f64>>) {
    let mut opt = config.with_seed(42).build().unwrap();
    let options = RunOptions {
        max_generations: 5,
        ..RunOptions::default()
    };
    run(&mut opt, |t, _| objective(t), &options, |_, _| {}).unwrap();
    println!("{:?} {:?}", opt.mean(), opt.std());
    (opt.mean().to_vec(), opt.std().map(<[f64]>::to_vec))
}

#[test]
fn ephe_golden() {
    let (m, s) = five_generations(MethodConfig::Ephe(EpheConfig::new(vec![0.0; 3], 1.0)));
    assert_close(&m, &MEAN_EPHE, 1e-12);
    assert_close(&s.unwrap(), &STD_EPHE, 1e-12);
}

#[test]
fn pgpe_golden() {
    let c = PgpeConfig::new(vec![0.0; 3], 1.0, 0.5, 0.1);
    let (m, s) = five_generations(MethodConfig::Pgpe(c));
    assert_close(&m, &MEAN_PGPE, 1e-12);
    assert_close(&s.unwrap(), &STD_PGPE, 1e-12);
}

#[test]
fn pgpe_symmetric_golden() {
    let c = PgpeConfig::new(vec![0.0; 3], 1.0, 0.5, 0.1).symmetric(true);
    let (m, s) = five_generations(MethodConfig::Pgpe(c));
    assert_close(&m, &MEAN_PGPE_SYM, 1e-12);
    assert_close(&s.unwrap(), &STD_PGPE_SYM, 1e-12);
}

#[test]
fn fd_golden() {
    let (m, s) = five_generations(MethodConfig::Fd(FdConfig::new(vec![0.0; 3], 0.5, 1.0)));
    assert_close(&m, &MEAN_FD, 1e-12);
    assert!(s.is_none());
}

const MEAN_EPHE: [f64; 3] = [0.9418261445022807, -0.9519295755901598, 0.38312803013668173];
const STD_EPHE: [f64; 3] = [0.141331350978052, 0.1214066445241376, 0.0633124747805756];
const MEAN_PGPE: [f64; 3] = [
    0.15571340967467523,
    -0.16879930013808514,
    0.10072779060024602,
];
const STD_PGPE: [f64; 3] = [0.9795445365831488, 0.9683004337673964, 0.9741248071299499];
const MEAN_PGPE_SYM: [f64; 3] = [
    0.1275508874028095,
    -0.17821833062992726,
    0.07886896785704343,
];
const STD_PGPE_SYM: [f64; 3] = [0.9869996949178125, 0.9525212650319996, 0.9745343906849644];
const MEAN_FD: [f64; 3] = [1.0499463484222678, -1.0362059420705, 0.4404837693486072];
