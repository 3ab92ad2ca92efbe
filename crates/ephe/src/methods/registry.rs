//! Every method, declared once: the traits a method's module implements, and the
//! registry the front ends read its names, settings, defaults and docs from.
//!
//! A method is an optimizer type that implements [`Method`], with a config type that
//! implements [`Settings`]; its module holds both, and one line of
//! [`crate::method`]'s `methods!` list makes it a variant of [`MethodConfig`],
//! [`AnyOptimizer`](crate::AnyOptimizer) and [`Details`](crate::Details). Everything else
//! derives from that:
//! - [`methods`](fn@crate::method::methods) lists each method's [`MethodInfo`]: its name, summary, the settings with
//!   their docs (the config's doc comments, through its JSON Schema), their types and the
//!   defaults the library applies (found by building a config from the required settings
//!   alone, so they cannot disagree with what a run gets);
//! - the `ephe` command line takes its `--method` values and flag help from it, the Python
//!   package generates its method classes and stubs from it (`_ephe.methods()`), and the
//!   defaults tables of the docs are generated from it; tests fail when any of them drifts.

use crate::error::Result;
use crate::method::MethodConfig;
use crate::optimizer::Optimizer;
use schemars::JsonSchema;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value};

/// What every method's config can do, whatever its own settings: the seed, the sense of
/// the returns, and the transformations the experiment files and restarts apply.
pub trait Settings: Clone + Serialize + DeserializeOwned + JsonSchema {
    /// The seed of the sampling streams.
    fn seed(&self) -> u64;
    /// Sets the seed of the sampling streams.
    fn set_seed(&mut self, seed: u64);
    /// True when the method is told costs to minimise.
    fn minimizes(&self) -> bool;
    /// Multiplies the initial spread (initial std; FD's perturbation) by `factor`.
    fn scale_std(&mut self, factor: f64);
    /// Multiplies the population (and EPHE's K) by `factor`; None when the product
    /// overflows or the method cannot be scaled.
    fn scale_population(&mut self, factor: usize) -> Option<()>;
    /// The initial mean (theta_0 for finite differences).
    fn initial_mean(&self) -> &[f64];
    /// Sets the initial mean (theta_0 for finite differences).
    fn set_initial_mean(&mut self, mean: Vec<f64>);
    /// The box every candidate is clipped to, for a method that takes bounds.
    fn bounds(&self) -> Option<&crate::bounds::Bounds> {
        None
    }
    /// True when the update needs positive returns (EPHE with the paper's raw weights), so
    /// that restarts must not hand it shifted ones.
    fn needs_positive_returns(&self) -> bool {
        false
    }
    /// True when the spread of the candidates never changes (FD's perturbation, ARS's
    /// noise), so that a restart on a shrunken std could never fire.
    fn spread_is_fixed(&self) -> bool {
        false
    }
    /// The mean std of the candidates' spread around the mean, for a method whose
    /// reports carry no std (finite differences), over `dim` parameters; None for the
    /// others, whose reports say it.
    ///
    /// # Errors
    /// The config's error for a spread it would refuse (a perturbation that is not
    /// positive, or of another length than `dim`).
    fn spread_std(&self, _dim: usize) -> Result<Option<f64>> {
        Ok(None)
    }
}

/// A method: an optimizer built from a config, with the names and docs the front ends show.
pub trait Method: Optimizer + Sized {
    /// Its config.
    type Config: Settings;
    /// The `method = "..."` tag of configs and state files.
    const NAME: &'static str;
    /// The name of its class in the Python package.
    const CLASS: &'static str;
    /// One sentence on what it is, with its reference.
    const SUMMARY: &'static str;
    /// The settings given before the keyword ones (Python's positional arguments), in order;
    /// every setting the config requires is among them.
    const ARGUMENTS: &'static [&'static str];
    /// Checks the config and builds the optimizer.
    ///
    /// # Errors
    /// [`crate::Error`] naming the setting to change when the config is invalid.
    fn build(config: Self::Config) -> Result<Self>;
    /// The config it was built from.
    fn config(&self) -> &Self::Config;
    /// Checks a deserialised state (a checkpoint) for consistency.
    ///
    /// # Errors
    /// [`crate::Error::InvalidState`] (or the config's error) for an inconsistent state.
    fn validate(&self) -> Result<()>;
    /// A small valid config (two parameters), from which the registry reads the defaults.
    fn example() -> Self::Config;
}

/// One setting of a method's config.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Setting {
    /// Its key in TOML and JSON (and the Python keyword).
    pub key: String,
    /// What it is: the config field's doc comment as plain text on one line (intra-doc
    /// links become their names), as every front end shows it.
    pub doc: String,
    /// The value a config gets when the setting is left out; None when it is required.
    pub default: Option<Value>,
    /// True when a config must give it (it is one of [`MethodInfo::arguments`]).
    pub required: bool,
    /// Its type in words: "integer", "number", "boolean", "number or array of numbers",
    /// "one of raw, shifted, rank", "table", ...
    pub kind: String,
    /// Its JSON Schema (with `$ref`s resolved one level), for front ends that type it.
    pub schema: Value,
}

/// A method as the front ends see it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodInfo {
    /// The `method` tag.
    pub name: &'static str,
    /// The Python class name.
    pub class: &'static str,
    /// One sentence on what it is (plain text: no intra-doc links).
    pub summary: &'static str,
    /// The settings given first, in order (Python's positional arguments).
    pub arguments: Vec<&'static str>,
    /// Every setting of its config, the arguments first, then by key.
    pub settings: Vec<Setting>,
}

impl MethodInfo {
    /// The setting `key`, if the method has it.
    pub fn setting(&self, key: &str) -> Option<&Setting> {
        self.settings.iter().find(|s| s.key == key)
    }
}

/// The registry entry of method `M`, derived from its config's schema and defaults.
pub(crate) fn info<M: Method>(wrap: fn(M::Config) -> MethodConfig) -> MethodInfo {
    let schema =
        serde_json::to_value(schemars::schema_for!(M::Config)).expect("a JSON Schema serialises");
    let defaults = Defaults::of::<M>(wrap);
    let definitions = schema.get("$defs").cloned().unwrap_or(Value::Null);
    let properties = schema
        .get("properties")
        .and_then(Value::as_object)
        .cloned()
        .unwrap_or_default();
    let mut settings: Vec<Setting> = properties
        .into_iter()
        .map(|(key, field)| {
            let field = resolve(&field, &definitions);
            let required = M::ARGUMENTS.contains(&key.as_str());
            let default = if required {
                None
            } else {
                Some(defaults.get(&key, &field))
            };
            Setting {
                doc: plain(
                    field
                        .get("description")
                        .and_then(Value::as_str)
                        .unwrap_or(""),
                ),
                kind: kind_of(&field),
                key,
                default,
                required,
                schema: field,
            }
        })
        .collect();
    let position = |s: &Setting| {
        M::ARGUMENTS
            .iter()
            .position(|a| *a == s.key)
            .unwrap_or(usize::MAX)
    };
    settings.sort_by(|a, b| position(a).cmp(&position(b)).then(a.key.cmp(&b.key)));
    MethodInfo {
        name: M::NAME,
        class: M::CLASS,
        summary: M::SUMMARY,
        arguments: M::ARGUMENTS.to_vec(),
        settings,
    }
}

/// A doc comment as plain text on one line: intra-doc links become their names.
pub(crate) fn plain(doc: &str) -> String {
    let mut out = String::new();
    let mut rest = doc;
    // `[`x`](link)` and `[`x`]` become `x`.
    while let Some(start) = rest.find("[`") {
        out.push_str(&rest[..start]);
        let after = &rest[start + 2..];
        let Some(end) = after.find("`]") else {
            out.push_str(&rest[start..]);
            rest = "";
            break;
        };
        out.push('`');
        out.push_str(&after[..end].replace("crate::", "ephe::"));
        out.push('`');
        rest = &after[end + 2..];
        if rest.starts_with('(')
            && let Some(close) = rest.find(')')
        {
            rest = &rest[close + 1..];
        }
    }
    out.push_str(rest);
    out.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The defaults a run gets: the example's arguments alone, read through serde as any
/// config file is, and written back out. A setting serde leaves out when it holds its
/// default (`skip_serializing_if`) is found by trying the values its schema allows: the
/// default is the one that is left out.
struct Defaults {
    given: Map<String, Value>,
    full: Map<String, Value>,
}

/// Reads a table as a config file is read, and writes it back out.
fn round_trip(table: Map<String, Value>) -> Option<Map<String, Value>> {
    let config: MethodConfig = serde_json::from_value(Value::Object(table)).ok()?;
    match serde_json::to_value(config).ok()? {
        Value::Object(out) => Some(out),
        _ => None,
    }
}

impl Defaults {
    fn of<M: Method>(wrap: fn(M::Config) -> MethodConfig) -> Defaults {
        let Ok(Value::Object(example)) = serde_json::to_value(wrap(M::example())) else {
            unreachable!("a config is a table");
        };
        let mut given: Map<String, Value> = example
            .into_iter()
            .filter(|(k, _)| M::ARGUMENTS.contains(&k.as_str()))
            .collect();
        given.insert("method".into(), Value::String(M::NAME.into()));
        let mut full = round_trip(given.clone()).expect("the arguments alone make a config");
        full.remove("method");
        Defaults { given, full }
    }

    /// The default of `key`, whose schema is `field`.
    fn get(&self, key: &str, field: &Value) -> Value {
        if let Some(v) = self.full.get(key) {
            return v.clone();
        }
        for candidate in allowed_values(field) {
            let mut table = self.given.clone();
            table.insert(key.into(), candidate.clone());
            if round_trip(table).is_some_and(|out| !out.contains_key(key)) {
                return candidate;
            }
        }
        Value::Null
    }
}

/// The values to try for a setting's default: null, the booleans, an enum's names, and the
/// schema's own `default` (a number serde leaves out when it holds it).
fn allowed_values(field: &Value) -> Vec<Value> {
    let mut out = vec![Value::Null, Value::Bool(false), Value::Bool(true)];
    out.extend(field.get("default").cloned());
    if let Some(Value::Array(arms)) = field.get("oneOf") {
        out.extend(arms.iter().filter_map(|a| a.get("const").cloned()));
    }
    out
}

/// The field's schema with a `$ref` (or one `anyOf` arm's) replaced by its definition.
fn resolve(field: &Value, definitions: &Value) -> Value {
    let lookup = |v: &Value| -> Option<Value> {
        let name = v.get("$ref")?.as_str()?.strip_prefix("#/$defs/")?;
        definitions.get(name).cloned()
    };
    let mut out = field.clone();
    if let Some(def) = lookup(field) {
        let Value::Object(map) = &mut out else {
            return out;
        };
        map.remove("$ref");
        if let Value::Object(d) = def {
            for (k, v) in d {
                if k != "description" {
                    map.entry(k).or_insert(v);
                }
            }
        }
    }
    if let Some(Value::Array(arms)) = out.get("anyOf").cloned() {
        let arms: Vec<Value> = arms
            .iter()
            .map(|a| lookup(a).unwrap_or_else(|| a.clone()))
            .collect();
        out["anyOf"] = Value::Array(arms);
    }
    out
}

/// A setting's type in words, from its schema.
fn kind_of(field: &Value) -> String {
    if let Some(Value::Array(arms)) = field.get("oneOf") {
        let names: Vec<&str> = arms
            .iter()
            .filter_map(|a| a.get("const").and_then(Value::as_str))
            .collect();
        if names.len() == arms.len() {
            return format!("one of {}", names.join(", "));
        }
    }
    if let Some(Value::Array(arms)) = field.get("anyOf") {
        let kinds: Vec<String> = arms
            .iter()
            .filter(|a| a.get("type").and_then(Value::as_str) != Some("null"))
            .map(kind_of)
            .collect();
        return kinds.join(" or ");
    }
    let one = |t: &str| match t {
        "array" => {
            let item = field.get("items").map(kind_of).unwrap_or_default();
            format!("array of {item}s")
        }
        "object" => "table".to_string(),
        other => other.to_string(),
    };
    match field.get("type") {
        Some(Value::String(t)) => one(t),
        Some(Value::Array(ts)) => ts
            .iter()
            .filter_map(Value::as_str)
            .filter(|t| *t != "null")
            .map(one)
            .collect::<Vec<_>>()
            .join(" or "),
        _ if field.get("oneOf").is_some() || field.get("properties").is_some() => {
            "table".to_string()
        }
        _ => "value".to_string(),
    }
}

/// The [`Settings`] methods on the fields every config has (`seed`, `minimize`,
/// `initial_mean`, and with `bounds` its `bounds`), for a config's `impl Settings`.
macro_rules! common_settings {
    (bounds) => {
        crate::registry::common_settings!();
        fn bounds(&self) -> Option<&crate::bounds::Bounds> {
            self.bounds.as_ref()
        }
    };
    () => {
        fn seed(&self) -> u64 {
            self.seed
        }
        fn set_seed(&mut self, seed: u64) {
            self.seed = seed;
        }
        fn minimizes(&self) -> bool {
            self.minimize
        }
        fn initial_mean(&self) -> &[f64] {
            &self.initial_mean
        }
        fn set_initial_mean(&mut self, mean: Vec<f64>) {
            self.initial_mean = mean;
        }
    };
}
pub(crate) use common_settings;

/// The setters of the `seed` and `minimize` fields every method's config has.
macro_rules! seed_minimize_setters {
    () => {
        /// Sets the seed of the sampling streams (default 0).
        pub fn seed(mut self, seed: u64) -> Self {
            self.seed = seed;
            self
        }

        /// Tell costs (minimised) instead of returns (maximised).
        pub fn minimize(mut self, minimize: bool) -> Self {
            self.minimize = minimize;
            self
        }
    };
}
pub(crate) use seed_minimize_setters;

/// The setters every config with a `bounds` field has: `seed`, `minimize` and `bounds`
/// (one definition instead of four).
macro_rules! common_setters {
    () => {
        crate::registry::seed_minimize_setters!();

        /// Keeps every candidate in the box (see [`crate::bounds`]).
        pub fn bounds(mut self, bounds: crate::bounds::Bounds) -> Self {
            self.bounds = Some(bounds);
            self
        }
    };
}
pub(crate) use common_setters;

/// A config's `build` for an optimizer of type `$ty` (one definition instead of three):
/// the optimizer assembled from the checked settings, then given the checks of a loaded
/// one.
macro_rules! checked_build {
    ($ty:ty) => {
        /// Checks every setting and builds the optimizer. The built optimizer passes the
        /// same checks as a loaded one (its `validate`), so whatever is built can be saved
        /// and read back (an initial std so large that sampling overflows is refused here).
        ///
        /// # Errors
        /// A setting out of range, named with what to change.
        pub fn build(self) -> Result<$ty> {
            let built = self.assemble()?;
            built.validate().map_err(crate::error::as_setting)?;
            Ok(built)
        }
    };
}
pub(crate) use checked_build;
