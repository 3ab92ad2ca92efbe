//! A method entry of an experiment file (`[[methods]]`): the library's method config plus
//! the experiment's own keys. Which keys a method has, their defaults and their checks
//! come from `ephe::MethodConfig` alone (its serde schema and `build`), so a method, or a
//! key of one, is declared once, in the library.
//!
//! Values relative to the task, resolved for each run before the config is built:
//! - any per-parameter setting may be `{ box_fraction = f }` (f (hi - lo)) or
//!   `{ box_squared = a }` (a (hi - lo)^2), for tasks with a parameter box (the robot);
//! - `initial_mean` may be a number (every parameter), an array, or `"uniform"` (each run
//!   draws its start from U(lo, hi), from the stream `[Init, run]`);
//! - an array must hold one value per parameter of the task;
//! - the same holds inside `base`, the restarted method of `method = "restarts"`.
//!
//! Each run's seed is `derive(seed, [Run, run])`, the same for every method (common random
//! numbers); an entry may not set `seed`.

use anyhow::{Context, Result, bail};
use ephe::MethodConfig;
use ephe::seed::{self, Stream};
use ephe_envs::Task;
use rand::RngExt;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// A method entry's settings: JSON values, which hold every TOML value and, unlike TOML's
/// i64, any u64 (so that an absurd population reaches the library's range check).
type Table = Map<String, Value>;

/// One `[[methods]]` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodSpec {
    /// Name in plots, CSV files and claims; unique within the experiment.
    pub label: String,
    /// Place in a learning-rate sweep: the family it belongs to and the rate's factor
    /// relative to the paper's rate (the x axis of the sweep figure).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<super::spec::SweepPoint>,
    /// The paper's success rate for this method (drawn beside ours).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_success: Option<f64>,
    /// `method = "<name>"` (any of `ephe methods`) and the method's keys, as
    /// `ephe::MethodConfig` takes them, with task-relative values (see the module docs).
    #[serde(flatten)]
    pub settings: Table,
}

impl MethodSpec {
    /// The `method` key.
    pub fn method_name(&self) -> &str {
        self.settings
            .get("method")
            .and_then(Value::as_str)
            .unwrap_or("")
    }

    /// Checks the keys that are the experiment's, not the method's.
    ///
    /// # Errors
    /// A `seed` in the entry or in its `base`; a `paper_success` outside [0, 1]; a
    /// `sweep.factor` that is not a finite positive number.
    pub fn check(&self) -> Result<()> {
        let base_seed = self
            .settings
            .get("base")
            .and_then(Value::as_object)
            .is_some_and(|b| b.contains_key("seed"));
        if self.settings.contains_key("seed") || base_seed {
            bail!(
                "`seed` is set for each run from the experiment's seed (the same for every method); remove it"
            );
        }
        if let Some(p) = self.paper_success
            && !(0.0..=1.0).contains(&p)
        {
            bail!("paper_success = {p}: a rate lies in [0, 1]");
        }
        if let Some(s) = &self.sweep
            && !(s.factor.is_finite() && s.factor > 0.0)
        {
            bail!("sweep.factor = {}: it must be a positive number", s.factor);
        }
        Ok(())
    }

    /// The library config of run `r` of an experiment with this `seed` on `task`: the
    /// settings with their task-relative values resolved, the run's seed, checked by
    /// building it.
    ///
    /// # Errors
    /// An array with another number of values than the task has parameters; a
    /// `box_fraction` or `box_squared` whose factor is not a number; one of those, or
    /// `initial_mean = "uniform"`, on a task without a parameter box; another string for
    /// `initial_mean`; settings that do not make a [`MethodConfig`] (an unknown key, a
    /// missing required one, a value of the wrong type); a config that
    /// [`MethodConfig::build`] refuses (a setting out of its range).
    pub fn config(&self, task: &Task, seed: u64, r: usize) -> Result<MethodConfig> {
        let mut table = Table::new();
        for (key, value) in &self.settings {
            table.insert(key.clone(), resolve(task, seed, r, key, value)?);
        }
        let run_seed = seed::derive(seed, &[Stream::Run as u64, r as u64]);
        let config: MethodConfig = serde_json::from_value(Value::Object(table)).with_context(|| {
            format!(
                "method = {:?}: a key it does not have, a required one missing, or a value of the wrong type",
                self.method_name()
            )
        })?;
        let config = config.with_seed(run_seed);
        // Build once to run every check of the library (K <= N, sigma > 0, lengths...).
        config.clone().build()?;
        Ok(config)
    }

    /// Writes out the library's defaults for every key the method has and the entry left
    /// out, so that `config.toml` is the complete configuration.
    ///
    /// # Errors
    /// Those of [`MethodSpec::config`] for run 0 (a built config always serialises to a
    /// table).
    pub fn fill_defaults(&mut self, task: &Task, seed: u64) -> Result<()> {
        // Seed 0: the run seeds are derived, not written (and TOML holds no u64).
        let built = self.config(task, seed, 0)?.with_seed(0);
        let Value::Object(full) =
            serde_json::to_value(&built).context("writing the method's config")?
        else {
            bail!("a method config is not a table");
        };
        fill(&mut self.settings, full);

        Ok(())
    }
}

/// Inserts the keys of `full` that `settings` leaves out (but `seed`), and does the same
/// inside `base`, the restarted method's table.
fn fill(settings: &mut Table, full: Table) {
    for (key, value) in full {
        match (settings.get_mut(&key), value) {
            (Some(Value::Object(given)), Value::Object(all)) if key == "base" => fill(given, all),
            (None, value) if key != "seed" => {
                settings.insert(key, value);
            }
            _ => {}
        }
    }
}

/// One setting's value for run `r`: box-relative values and `initial_mean` forms
/// resolved, arrays checked against the task's number of parameters.
fn resolve(task: &Task, seed: u64, r: usize, key: &str, value: &Value) -> Result<Value> {
    let dim = task.dim();
    let floats = |v: Vec<f64>| Value::Array(v.into_iter().map(Value::from).collect());
    let parameter_box = |what: &str| {
        task.parameter_box().with_context(|| {
            format!(
                "{what} needs a parameter box, and task {} has none; give explicit values",
                task.name()
            )
        })
    };
    Ok(match value {
        Value::Array(items) => {
            if items.len() != dim {
                bail!(
                    "{key} has {} values but task {} takes {dim} parameters ({})",
                    items.len(),
                    task.name(),
                    task.param_order()
                );
            }
            value.clone()
        }
        Value::Object(t)
            if t.len() == 1
                && (t.contains_key("box_fraction") || t.contains_key("box_squared")) =>
        {
            let (lo, hi) = parameter_box(key)?;
            let (name, factor) = t.iter().next().expect("one entry");
            let Some(f) = factor.as_f64() else {
                bail!("{key}.{name} = {factor}: give a number");
            };
            let width = lo.iter().zip(&hi).map(|(l, h)| h - l);
            floats(if name == "box_fraction" {
                width.map(|w| f * w).collect()
            } else {
                width.map(|w| f * w * w).collect()
            })
        }
        // The base method of `method = "restarts"`: its keys are resolved alike.
        Value::Object(t) if key == "base" => Value::Object(
            t.iter()
                .map(|(k, v)| Ok((k.clone(), resolve(task, seed, r, k, v)?)))
                .collect::<Result<Table>>()?,
        ),
        Value::String(s) if key == "initial_mean" => {
            if s != "uniform" {
                bail!(
                    "initial_mean = {s:?}: write a number, an array of {dim} numbers, or \"uniform\""
                );
            }
            let (lo, hi) = parameter_box("initial_mean = \"uniform\"")?;
            let mut rng = seed::rng(seed, &[Stream::Init as u64, r as u64]);
            floats(
                lo.iter()
                    .zip(&hi)
                    .map(|(&l, &h)| rng.random_range(l..h))
                    .collect(),
            )
        }
        // A number for the initial mean sets every parameter (the library takes an array).
        Value::Number(_) if key == "initial_mean" => Value::Array(vec![value.clone(); dim]),
        other => other.clone(),
    })
}
