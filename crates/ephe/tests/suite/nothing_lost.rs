//! Issue 17's library defects, each reproduced: what `build` accepts can be read back; a
//! restarts tell blames only the batch just told; FD restarts that could never fire are
//! refused; a checkpoint's progress and a CMA-ES covariance are checked; a NaN return is
//! an invalid episode in the loop.

use ephe::restart::RestartsConfig;
use ephe::runner::{Checkpoint, Outcome, Progress, Runner, StopRules};
use ephe::state::State;
use ephe::{
    AnyOptimizer, CmaesConfig, EpheConfig, Error, FdConfig, MethodConfig, Optimizer, PgpeConfig,
};

/// Every config that builds gives a state that loads: an initial std (or FD perturbation)
/// so large that sampling overflows is refused by `build`, as loading refuses it.
#[test]
fn whatever_builds_can_be_read_back() {
    let huge = [1e308, 2e307];
    for s in huge {
        let configs = [
            MethodConfig::Ephe(EpheConfig::new(vec![0.0, 0.0], s)),
            MethodConfig::EpheFull(EpheConfig::new(vec![0.0, 0.0], s)),
            MethodConfig::Pgpe(
                PgpeConfig::new(vec![0.0, 0.0], s)
                    .learning_rate_mean(0.1)
                    .learning_rate_std(0.1),
            ),
            MethodConfig::Fd(FdConfig::new(vec![0.0, 0.0], s, 0.1)),
            MethodConfig::Cmaes(CmaesConfig::new(vec![0.0, 0.0], s)),
        ];
        for config in configs {
            let name = config.name();
            let e = config.clone().build().unwrap_err().to_string();
            // CMA-ES's sigma (the stds' mean) already overflows at 1e308.
            assert!(
                e.contains("range of f64")
                    || e.contains("perturbed beyond the range")
                    || e.contains("sigma must be finite"),
                "{name} {s}: {e}"
            );
            assert!(State::new(config, 0).is_err(), "{name}");
        }
    }
    // Below the limit, a built optimizer round-trips through its state file.
    for config in [
        MethodConfig::Ephe(EpheConfig::new(vec![0.0, 0.0], 1e300)),
        MethodConfig::Fd(FdConfig::new(vec![0.0, 0.0], 1e300, 0.1)),
    ] {
        let mut state = State::new(config, 0).unwrap();
        state.ask();
        let back = State::from_json(&state.to_json().unwrap()).unwrap();
        assert_eq!(back, state);
    }
}

/// IPOP around raw-weight EPHE after one restart: a run of population 2N told in two
/// batches. A non-positive return in the first batch is refused there, naming its index in
/// that batch, instead of being stored and blamed when the second batch is told.
#[test]
fn a_restarts_tell_blames_only_the_batch_just_told() {
    let base = MethodConfig::Ephe(EpheConfig::new(vec![0.0; 2], 1.0).population(4).elite(2));
    let mut config = RestartsConfig::ipop(base);
    // Restart after the first generation: its returns span less than 10.
    config.tol_fun = Some(10.0);
    config.tol_fun_generations = 1;
    let mut opt = config.build().unwrap();
    opt.ask();
    opt.tell(&[1.0, 2.0, 3.0, 4.0]).unwrap();
    assert_eq!((opt.restarts(), opt.run_population()), (1, 8));
    opt.ask();
    let e = opt.tell(&[5.0, -1.0, 1.0, 1.0]).unwrap_err();
    assert!(
        matches!(e, Error::NonPositiveReturn { index: 1, value } if value == -1.0),
        "{e}"
    );
    // The batch can be corrected, and the generation completes.
    opt.tell(&[5.0, 1.0, 1.0, 1.0]).unwrap();
    opt.ask();
    opt.tell(&[1.0, 1.0, 2.0, 1.0]).unwrap();
    assert_eq!(opt.generation(), 3);
}

#[test]
fn restarts_of_finite_differences_need_a_trigger_that_can_fire() {
    let fd = MethodConfig::Fd(FdConfig::new(vec![0.0; 2], 0.5, 0.1));
    let e = RestartsConfig::ipop(fd.clone()).build().unwrap_err();
    assert!(e.to_string().contains("min_std_ratio = 0"), "{e}");
    let mut config = RestartsConfig::ipop(fd);
    config.min_std_ratio = 0.0;
    config.patience = Some(3);
    config.build().unwrap();
}

fn progress(generations: u64, best_generation: u64) -> Progress {
    Progress {
        generations,
        episodes: generations * 20,
        best_return: Some(1.0),
        best_params: Some(vec![0.0; 3]),
        best_generation,
        ..Progress::default()
    }
}

/// A checkpoint's counters are checked before the loop trusts them: a best generation
/// after the last one used to underflow in the patience rule.
#[test]
fn a_checkpoint_with_impossible_progress_is_refused() {
    assert!(progress(5, 5).validate().is_ok());
    let e = progress(5, 9).validate().unwrap_err();
    assert!(e.to_string().contains("generation 9"), "{e}");
    let mut p = progress(5, 2);
    p.invalid_episodes = p.episodes + 1;
    assert!(p.validate().is_err());
    let mut p = progress(5, 2);
    p.best_return = Some(f64::NAN);
    assert!(p.validate().is_err());

    let mut opt = EpheConfig::new(vec![0.0; 3], 1.0).build().unwrap();
    let rules = StopRules {
        patience: Some(3),
        ..StopRules::generations(10)
    };
    let e = Runner::new(&mut opt)
        .stop(rules)
        .resume(progress(5, 9))
        .run(&mut ephe::runner::Parallel(|_: &[f64], _| 1.0))
        .unwrap_err();
    assert!(matches!(e, Error::InvalidState(_)), "{e}");
    assert_eq!(opt.generation(), 0, "nothing ran");

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ck.json");
    let text = serde_json::json!({"optimizer": opt, "progress": progress(5, 9)}).to_string();
    std::fs::write(&path, text).unwrap();
    let e = Checkpoint::<ephe::Ephe>::load(&path).unwrap_err();
    assert!(e.to_string().contains("progress"), "{e}");
}

/// A CMA-ES state whose C is symmetric with a positive diagonal but not positive definite
/// is refused, naming the cause (its negative eigenvalue used to be clamped silently).
#[test]
fn a_covariance_that_is_not_positive_definite_is_refused() {
    let opt = CmaesConfig::new(vec![0.0, 0.0], 1.0).build().unwrap();
    let mut v = serde_json::to_value(&opt).unwrap();
    v["covariance"] = serde_json::json!([1.0, 2.0, 2.0, 1.0]);
    let e = serde_json::from_value::<ephe::Cmaes>(v).unwrap_err();
    assert!(e.to_string().contains("not positive definite"), "{e}");
}

/// Symmetric with a positive diagonal, not positive definite: the eigenvalues of
/// [[1,2,2],[2,1,2],[2,2,1]] are 5, -1, -1.
const NOT_DEFINITE: [f64; 9] = [1.0, 2.0, 2.0, 2.0, 1.0, 2.0, 2.0, 2.0, 1.0];

/// The fingerprint of the n x n matrix `c` computed here, apart from the crate: the
/// xxh3-128 of its lower triangle, row by row, as little-endian bytes.
fn lower_fingerprint(c: &[f64], n: usize) -> String {
    let lower: Vec<u8> = (0..n)
        .flat_map(|i| (0..=i).map(move |j| (i, j)))
        .flat_map(|(i, j)| c[i * n + j].to_le_bytes())
        .collect();
    format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&lower))
}

/// A full C is written with its fingerprint, the xxh3-128 of its packed bytes (computed
/// here from the file's base64 with the `base64` and `xxhash-rust` crates); a load that
/// finds C unchanged skips the Cholesky check, one that finds it changed makes it. The
/// fingerprint is a cache, not a seal: a C given a matching one is trusted, which is what
/// shows the check skipped.
#[test]
fn the_covariance_fingerprint_skips_only_the_check_of_an_unchanged_c() {
    use base64::Engine;
    let opt = CmaesConfig::new(vec![0.0, 0.0, 0.0], 0.5).build().unwrap();
    let v = serde_json::to_value(&opt).unwrap();
    let fingerprint = |v: &serde_json::Value| {
        let text = v["covariance"]["lower_f64le_base64"].as_str().unwrap();
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(text)
            .unwrap();
        format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes))
    };
    assert_eq!(v["covariance_definite_xxh3"], fingerprint(&v).as_str());
    let back: ephe::Cmaes = serde_json::from_value(v.clone()).unwrap();
    assert_eq!(back, opt);
    assert_eq!(serde_json::to_value(&back).unwrap(), v);

    // Not positive definite: refused without a fingerprint and with the one of the old C,
    // accepted with its own.
    let bad_c = NOT_DEFINITE;
    let mut changed = v.clone();
    changed["covariance"] = serde_json::json!(bad_c);
    let e = serde_json::from_value::<ephe::Cmaes>(changed.clone()).unwrap_err();
    assert!(e.to_string().contains("not positive definite"), "{e}");
    changed
        .as_object_mut()
        .unwrap()
        .remove("covariance_definite_xxh3");
    let e = serde_json::from_value::<ephe::Cmaes>(changed.clone()).unwrap_err();
    assert!(e.to_string().contains("not positive definite"), "{e}");
    changed["covariance_definite_xxh3"] = lower_fingerprint(&bad_c, 3).into();
    assert!(serde_json::from_value::<ephe::Cmaes>(changed).is_ok());

    // A malformed fingerprint, or one for sep-CMA-ES, is refused.
    let mut malformed = v.clone();
    malformed["covariance_definite_xxh3"] = "ABC".into();
    let e = serde_json::from_value::<ephe::Cmaes>(malformed).unwrap_err();
    assert!(e.to_string().contains("32 lowercase hex digits"), "{e}");
    let mut config = CmaesConfig::new(vec![0.0, 0.0, 0.0], 0.5);
    config.diagonal = true;
    let mut sep = serde_json::to_value(config.build().unwrap()).unwrap();
    assert!(sep.get("covariance_definite_xxh3").is_none());
    sep["covariance_definite_xxh3"] = fingerprint(&v).into();
    let e = serde_json::from_value::<ephe::Cmaes>(sep).unwrap_err();
    assert!(e.to_string().contains("sep-CMA-ES"), "{e}");
}

/// ephe_full writes its C with the same fingerprint; a load that finds C unchanged leaves
/// the factorisation to the next sampling, and gives the same candidates as the optimizer
/// it was written from. A C not positive definite is refused unless given a matching
/// fingerprint by hand, and even then sampling neither fails nor panics.
#[test]
fn ephe_full_factorises_an_unchanged_c_only_when_it_samples() {
    use base64::Engine;
    let mut opt = EpheConfig::new(vec![0.0, 0.0, 0.0], 0.5)
        .population(8)
        .elite(4)
        .build_full()
        .unwrap();
    opt.ask();
    opt.tell(&[1.0, 5.0, 2.0, 8.0, 3.0, 7.0, 4.0, 6.0]).unwrap();
    let v = serde_json::to_value(&opt).unwrap();
    let text = v["covariance"]["lower_f64le_base64"].as_str().unwrap();
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(text)
        .unwrap();
    let expected = format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes));
    assert_eq!(v["covariance_definite_xxh3"], expected.as_str());
    let mut back: ephe::EpheFull = serde_json::from_value(v.clone()).unwrap();
    assert_eq!(back.ask().as_slice(), opt.ask().as_slice());

    let bad_c = NOT_DEFINITE;
    let mut changed = v.clone();
    changed["covariance"] = serde_json::json!(bad_c);
    let e = serde_json::from_value::<ephe::EpheFull>(changed.clone()).unwrap_err();
    assert!(e.to_string().contains("not positive definite"), "{e}");
    changed["covariance_definite_xxh3"] = lower_fingerprint(&bad_c, 3).into();
    let mut forged: ephe::EpheFull = serde_json::from_value(changed).unwrap();
    assert!(forged.ask().as_slice().iter().all(|x| x.is_finite()));
    let mut malformed = v;
    malformed["covariance_definite_xxh3"] = "0".repeat(31).into();
    let e = serde_json::from_value::<ephe::EpheFull>(malformed).unwrap_err();
    assert!(e.to_string().contains("32 lowercase hex digits"), "{e}");
}

/// A NaN or infinite return is an invalid episode, retried with the next seed, in the
/// library's loop (which `ephe.optimize`, Ray and `drive` all run on).
#[test]
fn a_non_finite_return_is_an_invalid_episode() {
    let mut opt: AnyOptimizer = MethodConfig::Ephe(EpheConfig::new(vec![0.0; 2], 1.0))
        .build()
        .unwrap();
    let out = Runner::new(&mut opt)
        .stop(StopRules::generations(2))
        .run(&mut |params: &[&[f64]],
                   contexts: &[ephe::EvalContext]|
         -> ephe::Result<Vec<Outcome>> {
            Ok(params
                .iter()
                .zip(contexts)
                .map(|(_, c)| match (c.sample, c.attempt) {
                    (0, 0) => Outcome::Return(f64::NAN),
                    (1, 0) => Outcome::Return(f64::INFINITY),
                    _ => Outcome::Return(1.0 + c.sample as f64),
                })
                .collect())
        })
        .unwrap();
    assert_eq!(out.reports.len(), 2);
    assert_eq!(out.progress.invalid_episodes, 4);
    let e = Runner::new(&mut opt)
        .stop(StopRules::generations(1))
        .max_invalid(1)
        .run(
            &mut |params: &[&[f64]], _: &[ephe::EvalContext]| -> ephe::Result<Vec<Outcome>> {
                Ok(params.iter().map(|_| Outcome::Return(f64::NAN)).collect())
            },
        )
        .unwrap_err();
    assert!(
        matches!(&e, Error::TooManyInvalid { reason, .. } if reason.contains("NaN")),
        "{e}"
    );
}

/// A streamed atomic write whose filling fails after writing part of the file (past the
/// 64 kB buffer, so bytes reached the temporary file) leaves the old file byte for byte,
/// and no temporary file beside it; one that succeeds replaces it whole.
#[test]
fn a_streamed_write_that_fails_midway_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("state.json");
    std::fs::write(&path, b"old contents\n").unwrap();
    let e = ephe::files::write_atomically_with(&path, true, |out| {
        out.write_all(&[b'x'; 200_000]).unwrap();
        Err(Error::InvalidState("cannot serialise".into()))
    })
    .unwrap_err();
    assert!(e.to_string().contains("cannot serialise"), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), b"old contents\n");
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["state.json"], "{names:?}");
    ephe::files::write_atomically_with(&path, false, |out| {
        out.write_all(&[b'y'; 200_000])
            .map_err(|e| Error::InvalidState(e.to_string()))
    })
    .unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), vec![b'y'; 200_000]);
}
