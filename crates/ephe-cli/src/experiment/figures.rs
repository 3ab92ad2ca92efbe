//! The experiment's own figures: trajectories (Fig. 6) and the learning-rate sweep. The
//! learning curves (Figs. 1, 2, 4, 7-9), success bars (Table 1) and final parameters
//! (Fig. 5) are the generic layout's ([`ephe_report::Results::write_figures`]).

use super::output::MethodSummary;
use super::run::RunResult;
use super::spec::{ExperimentSpec, TrajectoriesSpec};
use anyhow::{Context, Result};
use ephe::Optimizer;
use ephe::seed::{self, Stream};
use ephe_envs::{Episode, Task};
use ephe_report::plot::{LineChart, Panels, Series, save};
use ephe_report::stats::{mean, std_error};
use rand_distr::{Distribution, Normal};
use std::path::{Path, PathBuf};

/// Writes the experiment's own figures (the generic ones are [`ephe_report`]'s): the
/// learning-rate sweep and the sampled trajectories, when the spec asks for them; returns
/// the files written. `tag` and `note` are the generic figures' (see
/// [`ephe_report::Results::tag`]).
///
/// # Errors
/// Those of [`sampled_episodes`]; a figure that cannot be drawn or written (see
/// [`save`]).
pub fn write_extra(
    spec: &ExperimentSpec,
    results: &[RunResult],
    summaries: &[MethodSummary],
    (tag, note): (&str, &str),
    dir: &Path,
) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    if spec.figures.sweep {
        files.extend(save(
            &sweep_chart(spec, summaries, tag),
            dir,
            "sweep",
            note,
        )?);
    }
    if let Some(t) = &spec.figures.trajectories {
        let episodes = sampled_episodes(spec, results, t)?;
        files.extend(save(
            &trajectory_panels(spec, t, &episodes),
            dir,
            "trajectories",
            note,
        )?);
    }
    Ok(files)
}

/// Final evaluation return against log10 of the rate factor, one line per sweep group;
/// methods outside the sweep (EPHE, which has no rate) as flat reference lines.
fn sweep_chart(spec: &ExperimentSpec, summaries: &[MethodSummary], tag: &str) -> LineChart {
    let mut groups: Vec<String> = Vec::new();
    for m in &spec.methods {
        if let Some(s) = &m.sweep
            && !groups.contains(&s.group)
        {
            groups.push(s.group.clone());
        }
    }
    let xs: Vec<f64> = spec
        .methods
        .iter()
        .filter_map(|m| m.sweep.as_ref().map(|s| s.factor.log10()))
        .collect();
    let (x0, x1) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let mut series: Vec<Series> = groups
        .iter()
        .map(|g| {
            let mut pts: Vec<(f64, f64, f64)> = spec
                .methods
                .iter()
                .zip(summaries)
                .filter_map(|(m, s)| {
                    let sw = m.sweep.as_ref().filter(|sw| &sw.group == g)?;
                    Some((
                        sw.factor.log10(),
                        mean(&s.final_eval),
                        std_error(&s.final_eval),
                    ))
                })
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            Series {
                label: g.clone(),
                points: pts.iter().map(|p| (p.0, p.1)).collect(),
                band: Some(pts.iter().map(|p| (p.1 - p.2, p.1 + p.2)).collect()),
            }
        })
        .collect();
    for (m, s) in spec.methods.iter().zip(summaries) {
        if m.sweep.is_none() {
            let y = mean(&s.final_eval);
            let e = std_error(&s.final_eval);
            series.push(Series {
                label: format!("{} (no rate to tune)", s.label),
                points: vec![(x0, y), (x1, y)],
                band: Some(vec![(y - e, y + e); 2]),
            });
        }
    }
    LineChart {
        title: format!("{}: final evaluation return, mean ± s.e. {tag}", spec.title),
        x_label: "log10(learning rate / the paper's rate)".into(),
        y_label: "final evaluation return".into(),
        series,
    }
}

/// Fig. 6: policies drawn from the final distribution N(eta, sigma^2) of one run, each
/// run for one noisy episode. Policy k uses the stream `[Analysis, run, k]` for its
/// parameters and the episode seed `derive(seed, [Analysis, run, k, 1])`.
///
/// # Errors
/// A `t` that the spec's validation would refuse (a method not in `spec`, a run not in
/// `results`, a method without a distribution); a std that is not finite (refused by
/// [`Normal::new`]); drawn parameters that [`Task::episode_recorded`] refuses (not
/// finite).
pub fn sampled_episodes(
    spec: &ExperimentSpec,
    results: &[RunResult],
    t: &TrajectoriesSpec,
) -> Result<Vec<Episode>> {
    let m = spec
        .methods
        .iter()
        .position(|m| m.label == t.method)
        .context("the trajectories' method was validated")?;
    let res = results
        .iter()
        .find(|r| r.method == m && r.run == t.run)
        .context("the trajectories' run was validated")?;
    let eta = res.optimizer.mean();
    let sigma = res
        .optimizer
        .std()
        .context("the trajectories' method has a distribution")?;
    (0..t.policies as u64)
        .map(|k| {
            let path = [Stream::Analysis as u64, t.run as u64, k];
            let mut rng = seed::rng(spec.seed, &path);
            let params: Vec<f64> = eta
                .iter()
                .zip(sigma)
                .map(|(&e, &s)| Ok(Normal::new(e, s)?.sample(&mut rng)))
                .collect::<Result<_>>()?;
            let ep_seed = seed::derive(spec.seed, &[path[0], path[1], path[2], 1]);
            Ok(spec.task.episode_recorded(&params, ep_seed)?)
        })
        .collect()
}

fn trajectory_panels(spec: &ExperimentSpec, t: &TrajectoriesSpec, episodes: &[Episode]) -> Panels {
    let dt = 0.02;
    let names = spec.task.state_names();
    let degrees = matches!(spec.task, Task::Robot(_));
    let series_of = |f: &dyn Fn(&ephe_envs::Trajectory, usize) -> f64| -> Vec<Series> {
        episodes
            .iter()
            .filter_map(|e| e.trajectory.as_ref())
            .map(|tr| Series {
                label: String::new(),
                points: (0..tr.actions.len())
                    .map(|i| (i as f64 * dt, f(tr, i)))
                    .collect(),
                band: None,
            })
            .collect()
    };
    let panel = |y_label: String, series: Vec<Series>| LineChart {
        title: String::new(),
        x_label: "time [s]".into(),
        y_label,
        series,
    };
    let mut panels = Vec::new();
    // The tilt and its rate (the paper's Fig. 6), in degrees for the robot.
    for (i, name) in names.iter().enumerate().take(2) {
        let scale = if degrees {
            180.0 / std::f64::consts::PI
        } else {
            1.0
        };
        let label = match (i, degrees) {
            (0, true) => format!("{name} [deg]"),
            (_, true) => format!("{name} [deg/s]"),
            _ => (*name).to_string(),
        };
        panels.push(panel(label, series_of(&|tr, t| tr.states[t][i] * scale)));
    }
    panels.push(panel("control u".into(), series_of(&|tr, t| tr.actions[t])));
    if degrees {
        panels.push(panel(
            "mode (0 stabilizer, 1 CPG)".into(),
            series_of(&|tr, t| f64::from(tr.modes[t])),
        ));
    }
    let ok = episodes.iter().filter(|e| e.success).count();
    Panels {
        title: format!(
            "{} policies sampled from {}'s final distribution (run {}): {ok} succeed",
            episodes.len(),
            t.method,
            t.run
        ),
        panels,
    }
}
