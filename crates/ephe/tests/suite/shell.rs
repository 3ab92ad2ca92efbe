//! The shared shell of every method (`ephe::shell`): the checkpoint keeps the keys it always
//! had, is as strict as before, and the shell's guards hold for every method alike.

use ephe::ars::ArsConfig;
use ephe::{AnyOptimizer, CmaesConfig, EpheConfig, FdConfig, MethodConfig, Optimizer, PgpeConfig};
use serde_json::{Value, json};

/// One config of each method the shell serves, over three parameters.
fn configs() -> Vec<MethodConfig> {
    let start = vec![0.5, -0.25, 1.0];
    vec![
        MethodConfig::Ephe(EpheConfig::new(start.clone(), 0.5).mirrored(true)),
        MethodConfig::EpheFull(EpheConfig::new(start.clone(), 0.5)),
        MethodConfig::Pgpe(
            PgpeConfig::new(start.clone(), 0.5)
                .learning_rate_mean(0.1)
                .learning_rate_std(0.05),
        ),
        MethodConfig::Fd(FdConfig::new(start.clone(), 0.5, 0.1)),
        MethodConfig::Cmaes(CmaesConfig::new(start.clone(), 0.5)),
        MethodConfig::Cmaes(CmaesConfig::new(start.clone(), 0.5).diagonal(true)),
        MethodConfig::Ars(ArsConfig::new(start)),
    ]
}

/// Returns that every method takes (positive, for EPHE's raw weights).
fn returns(opt: &mut AnyOptimizer) -> Vec<f64> {
    opt.ask()
        .iter()
        .map(|t| 1.0 / (1.0 + t.iter().map(|v| v * v).sum::<f64>()))
        .collect()
}

/// An optimizer after two generations, with the third asked.
fn asked(config: MethodConfig) -> AnyOptimizer {
    let mut opt = config.build().unwrap();
    for _ in 0..2 {
        let r = returns(&mut opt);
        opt.tell(&r).unwrap();
    }
    opt.ask();
    opt
}

#[test]
fn the_checkpoint_keeps_its_keys_at_the_top_of_the_optimizer() {
    for config in configs() {
        let opt = asked(config);
        let json = serde_json::to_value(&opt).unwrap();
        let object = json.as_object().unwrap();
        // The shared part is flattened: the same keys as before the shell, at the same level.
        for key in ["method", "config", "generation", "pending"] {
            assert!(
                object.contains_key(key),
                "{}: no {key} in {json}",
                opt.name()
            );
        }
        assert!(!object.contains_key("core"), "{}", opt.name());
        assert_eq!(object["generation"], json!(2), "{}", opt.name());
        let back: AnyOptimizer = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(back, opt, "{}", opt.name());
        assert_eq!(back.pending(), opt.pending(), "{}", opt.name());
    }
}

#[test]
fn an_unknown_or_missing_key_is_still_refused() {
    for config in configs() {
        let opt = asked(config);
        let good = serde_json::to_value(&opt).unwrap();
        let mut extra = good.clone();
        extra["sigma_boost"] = json!(2.0);
        let e = serde_json::from_value::<AnyOptimizer>(extra).unwrap_err();
        assert!(e.to_string().contains("sigma_boost"), "{}: {e}", opt.name());
        for key in ["config", "generation"] {
            let mut missing = good.clone();
            missing.as_object_mut().unwrap().remove(key);
            assert!(
                serde_json::from_value::<AnyOptimizer>(missing).is_err(),
                "{}: a state without {key} was accepted",
                opt.name()
            );
        }
        // A pending candidate of the wrong length is refused by the shared checks.
        let mut short = good.clone();
        short["pending"] = json!([[0.0, 0.0]]);
        let refused = serde_json::from_value::<AnyOptimizer>(short)
            .map_err(|e| e.to_string())
            .and_then(|o| o.validate().map_err(|e| e.to_string()));
        assert!(refused.is_err(), "{}", opt.name());
    }
}

#[test]
fn a_tell_that_would_leave_an_unreadable_counter_is_refused_and_changes_nothing() {
    for config in configs() {
        let opt = asked(config);
        let mut json = serde_json::to_value(&opt).unwrap();
        json["generation"] = json!(u64::MAX - 1);
        if json.get("decomposition").is_some_and(|d| !d.is_null()) {
            json["decomposition"]["generation"] = json!(u64::MAX - 1);
        }
        let mut edge: AnyOptimizer = serde_json::from_value(json).unwrap();
        edge.validate().unwrap();
        let before = edge.clone();
        let r = returns(&mut edge);
        let e = edge.tell(&r).unwrap_err();
        assert!(e.to_string().contains("maximum"), "{}: {e}", opt.name());
        assert_eq!(edge, before, "{}", opt.name());
    }
    // Restarts count their own generations: the same guard.
    let config = MethodConfig::Restarts(ephe::restart::RestartsConfig::ipop(MethodConfig::Ephe(
        EpheConfig::new(vec![0.5, -0.25, 1.0], 0.5),
    )));
    let opt = asked(config);
    let mut json = serde_json::to_value(&opt).unwrap();
    json["generation"] = json!(u64::MAX - 1);
    let mut edge: AnyOptimizer = serde_json::from_value(json).unwrap();
    edge.validate().unwrap();
    let before = edge.clone();
    let r = returns(&mut edge);
    let e = edge.tell(&r).unwrap_err();
    assert!(e.to_string().contains("maximum"), "restarts: {e}");
    assert_eq!(edge, before);
}

#[test]
fn minimising_is_the_shells_for_every_method() {
    // Telling costs c to a minimising optimizer is telling -c to a maximising one, bit for
    // bit, whatever the method: one place negates.
    for config in configs() {
        let mut max = config.clone().build().unwrap();
        let flipped: Value = {
            let mut j = serde_json::to_value(&config).unwrap();
            j["minimize"] = json!(true);
            j
        };
        let mut min = serde_json::from_value::<MethodConfig>(flipped)
            .unwrap()
            .build()
            .unwrap();
        if max.name() == "ephe" || max.name() == "ephe_full" {
            // Raw weights need positive returns: -c is not; a shifted weighting would be
            // another config, so EPHE's minimising is checked by its own tests.
            continue;
        }
        for _ in 0..3 {
            let r = returns(&mut max);
            assert_eq!(min.ask(), max.ask());
            let costs: Vec<f64> = r.iter().map(|v| -v).collect();
            let a = max.tell(&r).unwrap();
            let b = min.tell(&costs).unwrap();
            assert_eq!(a.mean, b.mean, "{}", max.name());
        }
    }
}
