//! `ephe evaluate` and `ephe simulate`: one parameter vector on one task.

use crate::io::{atomic_write, read_params};
use crate::plot::{LineChart, Panels, Series, save};
use anyhow::{Context, Result, bail};
use ephe_envs::{Task, TaskKind, Trajectory};
use serde::Serialize;
use std::path::Path;

/// Reads the parameters for `task` and checks their number and values.
fn load(task: &Task, params: &Path) -> Result<Vec<f64>> {
    let p = read_params(params)?;
    task.check_params(&p)
        .with_context(|| format!("in {}", params.display()))?;
    Ok(p)
}

/// What `ephe evaluate` prints.
#[derive(Serialize)]
struct EvaluateOutput<'a> {
    task: &'a str,
    protocol: &'static str,
    returns: Vec<f64>,
    mean: f64,
    successes: usize,
    episodes: usize,
    success: bool,
}

/// Runs the task's evaluation protocol and prints the result as JSON.
///
/// # Errors
/// Those of [`read_params`]; parameters of the wrong number for the task or not finite
/// ([`Task::check_params`]); those of [`evaluate_params`].
pub fn evaluate(kind: TaskKind, params: &Path) -> Result<()> {
    let task = Task::of_kind(kind);
    let p = load(&task, params)?;
    evaluate_params(&task, &p)
}

/// Runs the task's evaluation protocol on checked parameters and prints the result as
/// JSON (what `ephe evaluate` prints, whatever the parameters came from).
///
/// # Errors
/// Parameters that [`Task::evaluate`] refuses (a wrong count, a value that is not
/// finite); an episode whose return is not finite (parameters too large for f64
/// arithmetic); a closed stdout.
pub fn evaluate_params(task: &Task, p: &[f64]) -> Result<()> {
    let kind = task.kind();
    let ev = task.evaluate(p)?;
    if let Some((k, r)) = ev.returns.iter().enumerate().find(|(_, r)| !r.is_finite()) {
        bail!(
            "episode {k} of the evaluation returned {r}: these parameters drive the {} beyond f64 arithmetic; give smaller values",
            task.name()
        );
    }
    let out = EvaluateOutput {
        task: task.name(),
        protocol: match kind {
            TaskKind::Pendulum => "10 fixed starts phi0_k = -pi + (k + 0.5) 2 pi / 10, at rest",
            TaskKind::Cartpole => "noise off, 10 fixed starts (TASKS.md section 2)",
            TaskKind::Robot => "10 noisy episodes from rest at 60 deg, fixed noise seeds",
        },
        episodes: ev.returns.len(),
        returns: ev.returns,
        mean: ev.mean,
        successes: ev.successes,
        success: ev.success,
    };
    crate::io::print_line(&serde_json::to_string_pretty(&out)?)?;
    Ok(())
}

/// Runs one recorded episode and writes `trajectory.csv` and `trajectory.svg/.png`.
///
/// # Errors
/// As [`evaluate`] for the parameters; an episode that leaves f64 arithmetic (a return,
/// an action or a state that is not finite); a directory `out` that cannot be created;
/// `trajectory.csv` or a figure that cannot be drawn or written (see [`atomic_write`] and
/// [`save`]); a closed stdout.
pub fn simulate(kind: TaskKind, params: &Path, seed: u64, out: &Path) -> Result<()> {
    let task = Task::of_kind(kind);
    let p = load(&task, params)?;
    let ep = task.episode_recorded(&p, seed)?;
    let tr = ep.trajectory.as_ref().expect("recorded");
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !ep.ret.is_finite() || !finite(&tr.actions) || !tr.states.iter().all(|s| finite(s)) {
        bail!(
            "the episode left f64 arithmetic (return {}): these parameters are too large for the {}; give smaller values",
            ep.ret,
            task.name()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    atomic_write(
        &out.join("trajectory.csv"),
        trajectory_csv(&task, tr)?.as_bytes(),
    )?;
    let dt = 0.02;
    let time: Vec<f64> = (0..tr.actions.len()).map(|t| t as f64 * dt).collect();
    let names = task.state_names();
    let mut panels: Vec<LineChart> = names
        .iter()
        .enumerate()
        .map(|(i, name)| single(name, &time, tr.states.iter().map(|s| s[i])))
        .collect();
    panels.push(single("action u", &time, tr.actions.iter().copied()));
    if kind == TaskKind::Robot {
        panels.push(single(
            "mode (0 stabilizer, 1 CPG)",
            &time,
            tr.modes.iter().map(|&m| m as f64),
        ));
    }
    let title = format!(
        "{}: one episode, seed {seed}, return {:.1}, {} steps, success {}",
        task.name(),
        ep.ret,
        ep.steps,
        ep.success
    );
    save(&Panels { title, panels }, out, "trajectory", "")?;
    crate::io::print_line(
        &serde_json::json!({"return": ep.ret, "steps": ep.steps, "end": ep.end, "success": ep.success,
            "files": ["trajectory.csv", "trajectory.svg", "trajectory.png"]})
        .to_string(),
    )
}

/// A one-series panel.
pub fn single(name: &str, time: &[f64], y: impl Iterator<Item = f64>) -> LineChart {
    LineChart {
        title: String::new(),
        x_label: "time [s]".into(),
        y_label: name.into(),
        series: vec![Series {
            label: String::new(),
            points: time.iter().copied().zip(y).collect(),
            band: None,
        }],
    }
}

/// The trajectory as CSV: t, the state, the observation, the action, the reward, the mode.
///
/// # Errors
/// Those of the `csv` writer, passed on; writing into memory, it has none in practice.
pub fn trajectory_csv(task: &Task, tr: &Trajectory) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let names = task.state_names();
    let mut header = vec!["t".to_string()];
    header.extend(names.iter().map(|n| n.to_string()));
    header.extend(names.iter().map(|n| format!("obs_{n}")));
    header.extend(["action", "reward", "mode"].map(String::from));
    w.write_record(&header)?;
    for t in 0..tr.actions.len() {
        let mut row = vec![t.to_string()];
        row.extend(tr.states[t].iter().map(|v| v.to_string()));
        row.extend(tr.observations[t].iter().map(|v| v.to_string()));
        row.push(tr.actions[t].to_string());
        row.push(tr.rewards[t].to_string());
        row.push(tr.modes[t].to_string());
        w.write_record(&row)?;
    }
    Ok(String::from_utf8(w.into_inner()?)?)
}
