//! The policy artifact of a paper task: what deploying a trained controller needs and
//! nothing else (the task, the controller the task uses with its parameter count and names,
//! the parameters, the format tag and its version), written by
//! `ephe evaluate ... --save-policy FILE` and evaluated by `ephe evaluate --policy FILE`.
//!
//! It shares the format tag `ephe-policy/1` with the Python package's gymnasium policies
//! (`ephe.gym.Policy`, kind `gym-linear`); this one is of kind `paper-task`:
//! ```json
//! {"format": "ephe-policy/1", "kind": "paper-task", "task": "cartpole",
//!  "policy": {"controller": "...", "parameters": 4, "names": ["k_x", ...]},
//!  "params": [1.2, 3.4, 25.0, 6.5]}
//! ```

use crate::io::{MAX_INPUT_BYTES, atomic_write, read_file_bounded};
use anyhow::{Context, Result, bail};
use ephe::Optimizer;
use ephe_envs::{Task, TaskKind};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The format tag (and version) of policy files.
pub const FORMAT: &str = "ephe-policy/1";

/// The kind of policy for the paper's tasks (the Python package writes `gym-linear`).
pub const KIND: &str = "paper-task";

/// The controller a task's parameters set, as the policy file names it.
pub fn controller(task: &Task) -> &'static str {
    match task.kind() {
        TaskKind::Pendulum => {
            "RBF policy: u = clip(theta . Phi(phi, phidot)), 16 x 16 Gaussian grid (TASKS.md section 1)"
        }
        TaskKind::Cartpole => {
            "linear policy: u = theta . (x, xdot, theta, thetadot) (TASKS.md section 2)"
        }
        TaskKind::Robot => {
            "switching controller: a linear stabilizer near upright, a CPG elsewhere (TASKS.md section 3)"
        }
    }
}

/// The controller's shape in a policy file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shape {
    /// See [`controller`].
    pub controller: String,
    /// The number of parameters.
    pub parameters: usize,
    /// Their names, in order.
    pub names: Vec<String>,
}

/// A policy file's contents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskPolicy {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`KIND`].
    pub kind: String,
    /// The task: pendulum, cartpole or robot.
    pub task: String,
    /// The controller the parameters are for.
    pub policy: Shape,
    /// The parameters.
    pub params: Vec<f64>,
}

impl TaskPolicy {
    /// The policy of `task` with parameters `params` (checked by the caller).
    pub fn new(task: &Task, params: Vec<f64>) -> Self {
        TaskPolicy {
            format: FORMAT.into(),
            kind: KIND.into(),
            task: task.name().into(),
            policy: Shape {
                controller: controller(task).into(),
                parameters: task.dim(),
                names: task.param_names(),
            },
            params,
        }
    }

    /// The file's text: pretty JSON and a newline.
    ///
    /// # Errors
    /// Those of serde_json's serialiser, passed on; a policy never makes it fail.
    pub fn to_json(&self) -> Result<String> {
        let mut text = serde_json::to_string_pretty(self)?;
        text.push('\n');
        Ok(text)
    }
}

/// How to write a policy file, for messages.
const HOW: &str =
    "write one with `ephe evaluate --task TASK --state STATE --save-policy FILE` (or --params)";

/// Reads a policy file and checks it against the task it names (and `expected`, when
/// `--task` was given): the format and kind, every key, the controller, the parameter count
/// and names, finite values. Returns the task and the parameters.
///
/// # Errors
/// A file that cannot be read or is larger than [`MAX_INPUT_BYTES`]; text that is not JSON
/// or gives a key twice ([`ephe::strict_json::parse`]); a `format` other than [`FORMAT`]
/// or a `kind` other than [`KIND`] (a gymnasium policy is sent to Python); an unknown or
/// missing key or a value of the wrong type; an unknown task, or another than `expected`;
/// a parameter count, parameter names or a controller other than the task's; a parameter
/// that is not finite.
pub fn load(path: &Path, expected: Option<TaskKind>) -> Result<(Task, Vec<f64>)> {
    let text = read_file_bounded(path, MAX_INPUT_BYTES)
        .with_context(|| format!("reading the policy {}", path.display()))?;
    let p = path.display();
    let value = ephe::strict_json::parse(&text)
        .with_context(|| format!("{p} is not a policy file: not valid JSON; {HOW}"))?;
    let format = value.get("format").and_then(Value::as_str);
    match format {
        Some(FORMAT) => {}
        Some(f) if f.starts_with("ephe-policy/") => bail!(
            "{p} is a policy of format {f:?}, but this ephe reads {FORMAT:?}: evaluate it with the ephe that wrote it, or {HOW}"
        ),
        _ => bail!(
            "{p} is not an ephe policy (its \"format\" is {}, expected {FORMAT:?}); {HOW}",
            value
                .get("format")
                .map_or("missing".into(), Value::to_string)
        ),
    }
    match value.get("kind").and_then(Value::as_str) {
        Some(KIND) => {}
        Some("gym-linear") => bail!(
            "{p} is a gymnasium policy (kind \"gym-linear\"): evaluate it from Python, with ephe.gym.load_policy({p:?}, env).evaluate(env)"
        ),
        other => bail!(
            "{p} is a policy of kind {}, not {KIND:?} (a paper task's); {HOW}",
            other.map_or("missing".into(), |k| format!("{k:?}"))
        ),
    }
    let policy: TaskPolicy = serde_json::from_value(value)
        .with_context(|| format!("{p} is not a valid {KIND:?} policy; {HOW}"))?;
    let kind: TaskKind = policy
        .task
        .parse()
        .with_context(|| format!("in the policy {p}"))?;
    if let Some(e) = expected
        && e != kind
    {
        bail!(
            "{p} is a policy for the {}, not the {}: drop --task (the policy names its task) or give a {} policy",
            kind_name(kind),
            kind_name(e),
            kind_name(e)
        );
    }
    let task = Task::of_kind(kind);
    let own = TaskPolicy::new(&task, policy.params.clone());
    if policy.policy.parameters != task.dim() || policy.params.len() != task.dim() {
        bail!(
            "{p} holds {} parameters (it says {}), but the {}'s controller takes {} ({}): save the policy again from a run of this task",
            policy.params.len(),
            policy.policy.parameters,
            task.name(),
            task.dim(),
            task.param_order()
        );
    }
    if policy.policy != own.policy {
        bail!(
            "{p} is for another controller than the {}'s ({:?} with parameters {}); save the policy again with this ephe",
            task.name(),
            own.policy.controller,
            task.param_order()
        );
    }
    task.check_params(&policy.params)
        .with_context(|| format!("in the policy {p}"))?;
    Ok((task, policy.params))
}

fn kind_name(kind: TaskKind) -> &'static str {
    Task::of_kind(kind).name()
}

/// Where `ephe evaluate` takes its parameters from.
#[derive(Debug, Clone)]
pub enum Source {
    /// A JSON array of numbers.
    Params(PathBuf),
    /// A state file: its mean, the deterministic policy to deploy.
    State(PathBuf),
    /// A policy file.
    Policy(PathBuf),
}

impl Source {
    fn path(&self) -> &Path {
        match self {
            Source::Params(p) | Source::State(p) | Source::Policy(p) => p,
        }
    }
}

/// `ephe evaluate`: the task's evaluation protocol on the parameters of `source`, printed as
/// JSON; with `save`, then the policy file (atomically, after the output). A rejected
/// command writes nothing.
///
/// # Errors
/// A `save` path that is the input file, a directory, or an existing file other than a
/// policy; no `task` with [`Source::Params`] or [`Source::State`]; a policy that [`load`]
/// refuses, a parameter file that [`read_params`](crate::io::read_params) refuses or a state
/// file that [`crate::protocol::load`] refuses; parameters (or a state's mean) that do not
/// fit the task (a wrong count, a value that is not finite); those of
/// [`evaluate_params`](crate::simulate::evaluate_params); a policy file that cannot be
/// written after the output (see [`atomic_write`]).
pub fn evaluate(task: Option<TaskKind>, source: &Source, save: Option<&Path>) -> Result<()> {
    if let Some(out) = save {
        check_target(out, source.path())?;
    }
    let (task, params) = match source {
        Source::Policy(path) => load(path, task)?,
        Source::Params(path) | Source::State(path) => {
            let Some(kind) = task else {
                bail!("give --task (pendulum, cartpole or robot) with --params or --state");
            };
            let task = Task::of_kind(kind);
            let params = match source {
                Source::State(_) => {
                    let state = crate::protocol::load(path)?;
                    let mean = state.optimizer.mean().to_vec();
                    task.check_params(&mean).with_context(|| {
                        format!(
                            "the mean of the state {} ({}, generation {}) is not a {} policy",
                            path.display(),
                            state.optimizer.name(),
                            state.optimizer.generation(),
                            task.name()
                        )
                    })?;
                    mean
                }
                _ => {
                    let p = crate::io::read_params(path)?;
                    task.check_params(&p)
                        .with_context(|| format!("in {}", path.display()))?;
                    p
                }
            };
            (task, params)
        }
    };
    let artifact = save.map(|_| TaskPolicy::new(&task, params.clone()).to_json());
    crate::simulate::evaluate_params(&task, &params)?;
    if let (Some(out), Some(text)) = (save, artifact) {
        atomic_write(out, text?.as_bytes())
            .with_context(|| format!("writing the policy {}", out.display()))?;
    }
    Ok(())
}

/// A policy is written over nothing but a policy: never over its own input, a state file or
/// any other file.
fn check_target(out: &Path, input: &Path) -> Result<()> {
    let same = match (std::fs::canonicalize(out), std::fs::canonicalize(input)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        bail!(
            "--save-policy {} is the input file; give another path",
            out.display()
        );
    }
    if out.is_dir() {
        bail!(
            "--save-policy {} is a directory; give a file path",
            out.display()
        );
    }
    if out.exists() {
        let is_policy = read_file_bounded(out, MAX_INPUT_BYTES)
            .ok()
            .and_then(|t| ephe::strict_json::parse(&t).ok())
            .is_some_and(|v| {
                v.get("format")
                    .and_then(Value::as_str)
                    .is_some_and(|f| f.starts_with("ephe-policy/"))
            });
        if !is_policy {
            bail!(
                "--save-policy {} exists and is not an ephe policy; give another path (a policy file is only written over a policy file)",
                out.display()
            );
        }
    }
    Ok(())
}
