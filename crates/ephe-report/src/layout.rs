//! The results directory: its data model ([`ResultsSpec`], [`RunRecord`], [`Row`]), its
//! files, and the per-method aggregates ([`MethodSummary`]) the tables and figures are
//! drawn from.

use crate::plot::{BarChart, LineChart, Series, StripPanels, Threshold, WithThreshold, save};
use crate::stats::{mean, std_error, wilson};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// One row of `curves.csv`: one iteration of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Row {
    /// Iteration, from 1 (row i of a run is iteration i + 1).
    pub iteration: u64,
    /// Mean return of the iteration's episodes (the paper's curves).
    pub mean_return: f64,
    /// Best return of the iteration.
    pub max_return: f64,
    /// Worst return of the iteration.
    pub min_return: f64,
    /// Return of the updated mean policy on the evaluation episodes (None: not evaluated;
    /// an empty cell).
    #[serde(default)]
    pub eval_return: Option<f64>,
    /// Mean over parameters of the search distribution's std after the update (None: no
    /// distribution, or diverged; an empty cell).
    #[serde(default)]
    pub mean_std: Option<f64>,
    /// The run had diverged (non-finite parameters or returns) by this iteration.
    #[serde(default)]
    pub diverged: bool,
}

/// The evaluation of a run's final policy (the mean).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FinalEvaluation {
    /// Mean return over the evaluation episodes.
    pub mean: f64,
    /// Episodes that succeeded.
    pub successes: usize,
    /// Episodes evaluated.
    pub episodes: usize,
    /// The run counts as a success (the CLI's rule: at least 9 of its 10 episodes).
    pub success: bool,
}

/// One run of one method: its rows and its final policy.
///
/// Cumulative training episodes are not recorded: `curves.csv` keeps the columns the CLI
/// has always written, so that `ephe reproduce` writes the same bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// The method's label (the `method` column); methods appear in the order of their first
    /// record.
    pub label: String,
    /// The run's index.
    pub run: usize,
    /// One row per iteration, in order.
    pub rows: Vec<Row>,
    /// The final parameters (`final.csv`'s parameter columns).
    pub final_params: Vec<f64>,
    /// The final policy's evaluation (None: not evaluated or diverged; `final.csv` then
    /// reads 0 and no success).
    #[serde(default)]
    pub evaluation: Option<FinalEvaluation>,
    /// The iteration at which the run diverged, if it did.
    #[serde(default)]
    pub diverged_at: Option<u64>,
}

/// `summary.md`'s paragraph above the final-policy table, when the spec gives none.
pub const DEFAULT_FINAL_NOTE: &str = "The final mean (the policy to deploy) on the evaluation \
     episodes; a run succeeds when at least 9 of every 10 of its evaluation episodes succeed.";

fn default_final_note() -> String {
    DEFAULT_FINAL_NOTE.to_string()
}

/// What the directory says about the experiment besides its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResultsSpec {
    /// The experiment's name (`config.toml`'s first comment).
    pub name: String,
    /// `summary.md`'s title and the figures' titles.
    pub title: String,
    /// A paragraph under the title (empty: none).
    #[serde(default)]
    pub description: String,
    /// The task's name.
    pub task: String,
    /// The seed, as the summary prints it.
    #[serde(default)]
    pub seed: String,
    /// Runs per method (the summary's line and the figures' titles).
    pub runs: usize,
    /// Iterations per run: the curves' length (a run with fewer rows stopped early; the
    /// aggregates of later iterations are over the runs that reached them).
    pub iterations: u64,
    /// The resolved configuration as TOML; `config.toml` is this text under two comment
    /// lines, and the hash is the first 16 hex digits of its SHA-256.
    #[serde(default)]
    pub config_toml: String,
    /// Names of the parameters (`final.csv`'s last columns), one per final parameter.
    pub param_names: Vec<String>,
    /// A return drawn as a dashed line on the curves (a success threshold).
    #[serde(default)]
    pub success_return: Option<f64>,
    /// The paragraph above the final-policy table.
    #[serde(default = "default_final_note")]
    pub final_policies_note: String,
    /// Reference success rates by label (the paper's): Some adds a `paper` column to the
    /// final-policy table ("-" for labels without one) and marks on the success figure.
    #[serde(default)]
    pub paper_success: Option<BTreeMap<String, f64>>,
    /// Draw `success.svg`/`.png`: success rates with 95 % Wilson intervals.
    #[serde(default)]
    pub success_figure: bool,
    /// Draw `parameters.svg`/`.png`: each run's final parameters, a panel per parameter.
    #[serde(default)]
    pub parameters_figure: bool,
    /// Worker threads, for `timing.json` (None: not written).
    #[serde(default)]
    pub threads: Option<usize>,
}

impl Default for ResultsSpec {
    fn default() -> Self {
        ResultsSpec {
            name: String::new(),
            title: String::new(),
            description: String::new(),
            task: String::new(),
            seed: String::new(),
            runs: 0,
            iterations: 0,
            config_toml: String::new(),
            param_names: Vec::new(),
            success_return: None,
            final_policies_note: default_final_note(),
            paper_success: None,
            success_figure: false,
            parameters_figure: false,
            threads: None,
        }
    }
}

/// `config.toml`'s text for the TOML `body`, and the hash: the first 16 hex digits of the
/// body's SHA-256.
pub fn config_and_hash(name: &str, body: &str) -> (String, String) {
    let digest = Sha256::digest(body.as_bytes());
    let hash: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
    let text = format!(
        "# ephe experiment {name}, fully resolved (defaults filled in).\n# config sha256 {hash}\n{body}"
    );
    (text, hash)
}

/// `timing.json`: the wall time (rounded to milliseconds) and the thread count, the only
/// figures of a run that depend on the machine, in a file of their own.
pub fn timing_json(seconds: f64, threads: Option<usize>) -> String {
    let mut map = serde_json::Map::new();
    map.insert(
        "seconds".into(),
        serde_json::json!((seconds * 1000.0).round() / 1000.0),
    );
    if let Some(t) = threads {
        map.insert("threads".into(), serde_json::json!(t));
    }
    let mut text = serde_json::Value::Object(map).to_string();
    text.push('\n');
    text
}

/// The first line of every CSV file: the config hash, as a `#` comment.
fn hash_line(hash: &str) -> String {
    format!("# config sha256 {hash}\n")
}

/// Formats a float so that it reads back to the same bits (Rust's shortest round trip).
fn num(x: f64) -> String {
    format!("{x}")
}

fn csv_text(w: csv::Writer<Vec<u8>>) -> Result<String> {
    let bytes = w
        .into_inner()
        .map_err(|e| Error::Invalid(format!("writing CSV: {}", e.error())))?;
    String::from_utf8(bytes).map_err(|e| Error::Invalid(format!("CSV is not UTF-8: {e}")))
}

/// The iterations reported in the curve tables (those the run reached), plus the last.
pub fn report_iterations(iterations: u64) -> Vec<u64> {
    let mut its: Vec<u64> = [1, 10, 30, 50, 100]
        .into_iter()
        .filter(|&i| i <= iterations)
        .collect();
    if its.last() != Some(&iterations) {
        its.push(iterations);
    }
    its
}

/// `mean ± s.e.` with one decimal.
pub fn pm(v: (f64, f64)) -> String {
    format!("{:.1} ± {:.1}", v.0, v.1)
}

/// Per-method aggregates over runs.
#[derive(Debug, Clone)]
pub struct MethodSummary {
    /// Label.
    pub label: String,
    /// Per iteration (index i = iteration i + 1): mean and standard error over runs of the
    /// iteration's mean return.
    pub train: Vec<(f64, f64)>,
    /// Per iteration: how many runs reached it.
    pub train_n: Vec<usize>,
    /// The same for the evaluation return of the mean policy.
    pub eval: Vec<(f64, f64)>,
    /// Per iteration: how many runs have an evaluation return there.
    pub eval_n: Vec<usize>,
    /// Per iteration: mean over runs of the mean std (NaN when none has one).
    pub std: Vec<f64>,
    /// Runs whose final policy succeeded.
    pub successes: usize,
    /// Runs.
    pub runs: usize,
    /// Runs that diverged.
    pub diverged: usize,
    /// The final evaluation return of each run (0 when not evaluated).
    pub final_eval: Vec<f64>,
    /// The final parameters of each run.
    pub final_params: Vec<Vec<f64>>,
}

/// Aggregates `runs` per label, in the order of the labels' first records, over
/// `iterations` iterations.
pub fn summarise(runs: &[RunRecord], iterations: u64) -> Vec<MethodSummary> {
    let mut labels: Vec<&str> = Vec::new();
    for r in runs {
        if !labels.contains(&r.label.as_str()) {
            labels.push(&r.label);
        }
    }
    labels
        .iter()
        .map(|&label| {
            let group: Vec<&RunRecord> = runs.iter().filter(|r| r.label == label).collect();
            let per_iter = |f: &dyn Fn(&Row) -> Option<f64>| -> (Vec<(f64, f64)>, Vec<usize>) {
                (0..iterations as usize)
                    .map(|i| {
                        let v: Vec<f64> = group
                            .iter()
                            .filter_map(|r| r.rows.get(i).and_then(f))
                            .collect();
                        ((mean(&v), std_error(&v)), v.len())
                    })
                    .unzip()
            };
            let (train, train_n) = per_iter(&|r| Some(r.mean_return));
            let (eval, eval_n) = per_iter(&|r| r.eval_return);
            let std = (0..iterations as usize)
                .map(|i| {
                    let v: Vec<f64> = group
                        .iter()
                        .filter_map(|r| r.rows.get(i).and_then(|row| row.mean_std))
                        .collect();
                    if v.is_empty() { f64::NAN } else { mean(&v) }
                })
                .collect();
            MethodSummary {
                label: label.to_string(),
                train,
                train_n,
                eval,
                eval_n,
                std,
                successes: group
                    .iter()
                    .filter(|r| r.evaluation.as_ref().is_some_and(|e| e.success))
                    .count(),
                runs: group.len(),
                diverged: group.iter().filter(|r| r.diverged_at.is_some()).count(),
                final_eval: group
                    .iter()
                    .map(|r| r.evaluation.as_ref().map_or(0.0, |e| e.mean))
                    .collect(),
                final_params: group.iter().map(|r| r.final_params.clone()).collect(),
            }
        })
        .collect()
}

/// Mean ± standard error curves, one series per method, over the iterations some run
/// reached (`count` > 0): the chart of `curves.svg` (pick `train`, `train_n`) and
/// `eval_curves.svg` (pick `eval`, `eval_n`), also drawn by the live page of `ephe serve`.
pub fn curve_chart(
    title: String,
    y_label: &str,
    summaries: &[MethodSummary],
    pick: impl Fn(&MethodSummary) -> (&[(f64, f64)], &[usize]),
) -> LineChart {
    LineChart {
        title,
        x_label: "iteration".into(),
        y_label: y_label.into(),
        series: summaries
            .iter()
            .map(|s| {
                let (c, n) = pick(s);
                let kept: Vec<(usize, (f64, f64))> = c
                    .iter()
                    .zip(n)
                    .enumerate()
                    .filter(|(_, (_, n))| **n > 0)
                    .map(|(i, (c, _))| (i, *c))
                    .collect();
                Series {
                    label: s.label.clone(),
                    points: kept
                        .iter()
                        .map(|(i, (m, _))| ((i + 1) as f64, *m))
                        .collect(),
                    band: Some(kept.iter().map(|(_, (m, e))| (m - e, m + e)).collect()),
                }
            })
            .collect(),
    }
}

/// A table of one curve (mean ± s.e. per iteration) at the iterations `its`, a row per
/// method.
/// A table of `curve` at iterations `its`, one row per method; with `counts`, a cell no run
/// has a value for (an iteration whose mean was not evaluated) shows "-".
fn curve_table(
    s: &mut String,
    sums: &[MethodSummary],
    its: &[u64],
    curve: impl Fn(&MethodSummary) -> &[(f64, f64)],
    counts: Option<fn(&MethodSummary) -> &[usize]>,
) {
    let _ = write!(s, "| method |");
    for i in its {
        let _ = write!(s, " it. {i} |");
    }
    let _ = write!(s, "\n|---|");
    for _ in its {
        let _ = write!(s, "---:|");
    }
    s.push('\n');
    for m in sums {
        let _ = write!(s, "| {} |", m.label);
        for &i in its {
            let k = i as usize - 1;
            if counts.is_some_and(|c| c(m).get(k) == Some(&0)) {
                s.push_str(" - |");
            } else {
                let _ = write!(s, " {} |", pm(curve(m)[k]));
            }
        }
        s.push('\n');
    }
}

/// A results directory in the making: the spec, the runs, the config's text and hash and
/// the aggregates. [`write_results`] runs every step; a front end that adds sections or
/// figures calls them itself.
#[derive(Debug, Clone)]
pub struct Results<'a> {
    /// The spec.
    pub spec: &'a ResultsSpec,
    /// The runs, in the order of `curves.csv` and `final.csv`.
    pub runs: &'a [RunRecord],
    /// `config.toml`'s text.
    pub config_text: String,
    /// The config hash (16 hex digits).
    pub hash: String,
    /// Per-method aggregates, in the order of the labels' first records.
    pub summaries: Vec<MethodSummary>,
}

impl<'a> Results<'a> {
    /// Checks the runs against the spec and aggregates them.
    ///
    /// # Errors
    /// [`Error::Invalid`] when the spec has no iterations or a run's final parameters do not
    /// match the parameter names.
    pub fn new(spec: &'a ResultsSpec, runs: &'a [RunRecord]) -> Result<Self> {
        if spec.iterations == 0 {
            return Err(Error::Invalid("the spec has 0 iterations".into()));
        }
        for r in runs {
            if r.final_params.len() != spec.param_names.len() {
                return Err(Error::Invalid(format!(
                    "run {} of {} has {} final parameters but the spec names {}",
                    r.run,
                    r.label,
                    r.final_params.len(),
                    spec.param_names.len()
                )));
            }
        }
        let (config_text, hash) = config_and_hash(&spec.name, &spec.config_toml);
        Ok(Results {
            spec,
            runs,
            config_text,
            hash,
            summaries: summarise(runs, spec.iterations),
        })
    }

    /// `curves.csv`: one row per (method, run, iteration), in the runs' order.
    ///
    /// # Errors
    /// [`Error::Csv`] (in practice never: the CSV is written to memory).
    pub fn curves_csv(&self) -> Result<String> {
        let mut w = csv::Writer::from_writer(hash_line(&self.hash).into_bytes());
        w.write_record([
            "method",
            "run",
            "iteration",
            "mean_return",
            "max_return",
            "min_return",
            "eval_return",
            "mean_std",
            "diverged",
        ])?;
        for res in self.runs {
            for row in &res.rows {
                w.write_record([
                    res.label.clone(),
                    res.run.to_string(),
                    row.iteration.to_string(),
                    num(row.mean_return),
                    num(row.max_return),
                    num(row.min_return),
                    row.eval_return.map(num).unwrap_or_default(),
                    row.mean_std.map(num).unwrap_or_default(),
                    u8::from(row.diverged).to_string(),
                ])?;
            }
        }
        csv_text(w)
    }

    /// `final.csv`: each run's final parameters, their evaluation return, successes and
    /// success, and the iteration of divergence.
    ///
    /// # Errors
    /// [`Error::Csv`] (in practice never).
    pub fn final_csv(&self) -> Result<String> {
        let mut w = csv::Writer::from_writer(hash_line(&self.hash).into_bytes());
        let mut header: Vec<String> = [
            "method",
            "run",
            "eval_return",
            "eval_successes",
            "success",
            "diverged_at",
        ]
        .map(String::from)
        .to_vec();
        header.extend(self.spec.param_names.iter().cloned());
        w.write_record(&header)?;
        for res in self.runs {
            let (ret, succ, ok) = match &res.evaluation {
                Some(e) => (num(e.mean), e.successes.to_string(), e.success),
                None => ("0".into(), "0".into(), false),
            };
            let mut rec = vec![
                res.label.clone(),
                res.run.to_string(),
                ret,
                succ,
                u8::from(ok).to_string(),
                res.diverged_at.map(|i| i.to_string()).unwrap_or_default(),
            ];
            rec.extend(res.final_params.iter().map(|&x| num(x)));
            w.write_record(&rec)?;
        }
        csv_text(w)
    }

    /// Writes `config.toml`, `curves.csv` and `final.csv` into `dir`, each atomically.
    ///
    /// # Errors
    /// [`Error::File`] when a file cannot be written.
    pub fn write_data(&self, dir: &Path) -> Result<()> {
        write(&dir.join("config.toml"), &self.config_text)?;
        write(&dir.join("curves.csv"), &self.curves_csv()?)?;
        write(&dir.join("final.csv"), &self.final_csv()?)
    }

    /// The figures' title suffix: `(<runs> runs)`.
    pub fn tag(&self) -> String {
        format!("({} runs)", self.spec.runs)
    }

    /// The note in each figure's corner: `ephe, config sha256 <hash>`.
    pub fn note(&self) -> String {
        format!("ephe, config sha256 {}", self.hash)
    }

    /// Writes the generic figures into `dir`: `curves` and `eval_curves` (with the success
    /// return dashed, if any), then `success` and `parameters` when the spec asks for them;
    /// returns the files written (SVG then PNG of each).
    ///
    /// # Errors
    /// [`Error::Draw`] or a file error.
    pub fn write_figures(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let (spec, sums) = (self.spec, &self.summaries);
        let (tag, note) = (self.tag(), self.note());
        let threshold = spec.success_return.map(|value| Threshold {
            label: "success return".into(),
            value,
        });
        let mut files = Vec::new();
        let train = curve_chart(
            format!("{}: return per iteration, mean ± s.e. {tag}", spec.title),
            "return",
            sums,
            |s| (&s.train, &s.train_n),
        );
        let figure = WithThreshold {
            chart: &train,
            threshold: threshold.clone(),
        };
        files.extend(save(&figure, dir, "curves", &note)?);
        let eval = curve_chart(
            format!("{}: the mean policy, evaluated {tag}", spec.title),
            "evaluation return",
            sums,
            |s| (&s.eval, &s.eval_n),
        );
        let figure = WithThreshold {
            chart: &eval,
            threshold,
        };
        files.extend(save(&figure, dir, "eval_curves", &note)?);
        if spec.success_figure {
            let bars = BarChart {
                title: format!("{}: successful runs, 95 % Wilson {tag}", spec.title),
                y_label: "success rate".into(),
                bars: sums
                    .iter()
                    .map(|s| {
                        let (lo, hi) = wilson(s.successes, s.runs);
                        (s.label.clone(), s.successes as f64 / s.runs as f64, lo, hi)
                    })
                    .collect(),
                references: sums
                    .iter()
                    .map(|s| {
                        spec.paper_success
                            .as_ref()
                            .and_then(|p| p.get(&s.label).copied())
                    })
                    .collect(),
            };
            files.extend(save(&bars, dir, "success", &note)?);
        }
        if spec.parameters_figure {
            let strips = StripPanels {
                title: format!("{}: final parameters of each run {tag}", spec.title),
                groups: sums.iter().map(|s| s.label.clone()).collect(),
                panels: spec
                    .param_names
                    .iter()
                    .enumerate()
                    .map(|(p, name)| {
                        let groups = sums
                            .iter()
                            .map(|s| s.final_params.iter().map(|v| v[p]).collect())
                            .collect();
                        (name.clone(), groups)
                    })
                    .collect(),
            };
            files.extend(save(&strips, dir, "parameters", &note)?);
        }
        Ok(files)
    }

    /// `summary.md`: the title, the description, the run's line, the learning-curve,
    /// evaluation-curve and final-policy tables, then `extra` verbatim (more sections, each
    /// starting with "\n## "), the PNGs among `figures` (file names) and the data files.
    pub fn summary_markdown(&self, figures: &[String], extra: &str) -> String {
        let (spec, sums) = (self.spec, &self.summaries);
        let mut s = String::new();
        let _ = writeln!(s, "# {}\n", spec.title);
        if !spec.description.is_empty() {
            let _ = writeln!(s, "{}\n", spec.description.trim());
        }
        let _ = writeln!(
            s,
            "Task `{}`; {} runs of {} iterations per method; seed {}; config sha256 `{}` \
             (`config.toml`). The run's wall time is in `timing.json`, kept out of this file so \
             that every result file is the same, byte for byte, at any thread count.\n",
            spec.task, spec.runs, spec.iterations, spec.seed, self.hash,
        );
        let its = report_iterations(spec.iterations);
        let _ = writeln!(
            s,
            "## Learning curves\n\nMean return of each iteration's episodes, mean ± standard error over the runs \
             (the quantity of the paper's curves).\n"
        );
        curve_table(&mut s, sums, &its, |m| &m.train, None);
        let _ = writeln!(
            s,
            "\n## Evaluation curves\n\nEvaluation return of the mean policy (the deployed one) after each \
             iteration, on the task's evaluation protocol, mean ± standard error over the runs.\n"
        );
        curve_table(&mut s, sums, &its, |m| &m.eval, Some(|m| &m.eval_n));
        let _ = writeln!(
            s,
            "\n## Final policies\n\n{}\n",
            spec.final_policies_note.trim()
        );
        let paper = spec.paper_success.as_ref();
        let _ = writeln!(
            s,
            "| method | evaluation return | successful runs | rate (95 % Wilson) |{} diverged runs | final mean std |",
            if paper.is_some() { " paper |" } else { "" }
        );
        let _ = writeln!(
            s,
            "|---|---:|---:|---:|{}---:|---:|",
            if paper.is_some() { "---:|" } else { "" }
        );
        for m in sums {
            let (lo, hi) = wilson(m.successes, m.runs);
            let paper_cell = paper.map_or(String::new(), |p| {
                format!(
                    " {} |",
                    p.get(&m.label)
                        .map_or("-".into(), |p| format!("{:.0} %", 100.0 * p))
                )
            });
            let _ = writeln!(
                s,
                "| {} | {} | {}/{} | {:.0} % ({:.0}-{:.0} %) |{paper_cell} {} | {:.3e} |",
                m.label,
                pm((mean(&m.final_eval), std_error(&m.final_eval))),
                m.successes,
                m.runs,
                100.0 * m.successes as f64 / m.runs as f64,
                100.0 * lo,
                100.0 * hi,
                m.diverged,
                m.std.last().copied().unwrap_or(f64::NAN),
            );
        }
        s.push_str(extra);
        let _ = writeln!(s, "\n## Figures\n");
        for f in figures.iter().filter(|f| f.ends_with(".png")) {
            let _ = writeln!(s, "![{f}]({f})\n");
        }
        let _ = writeln!(
            s,
            "Data: `curves.csv` (one row per method, run and iteration) and `final.csv` (each run's final parameters)."
        );
        s
    }

    /// Writes `summary.md` into `dir` (see [`Results::summary_markdown`]); `figures` are
    /// paths or file names.
    ///
    /// # Errors
    /// [`Error::File`] when it cannot be written.
    pub fn write_summary(&self, dir: &Path, figures: &[PathBuf], extra: &str) -> Result<()> {
        let names: Vec<String> = figures
            .iter()
            .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        write(
            &dir.join("summary.md"),
            &self.summary_markdown(&names, extra),
        )
    }
}

/// Writes `text` to `path` atomically and durably.
fn write(path: &Path, text: &str) -> Result<()> {
    Ok(ephe::files::write_atomically(path, text.as_bytes(), true)?)
}

/// Writes the whole results directory `dir` (created if missing): `config.toml`,
/// `curves.csv`, `final.csv`, the figures (SVG and PNG), `timing.json` (`seconds` of wall
/// time) and `summary.md`, each atomically.
///
/// # Errors
/// [`Error::Invalid`] when the runs do not fit the spec (see [`Results::new`]), otherwise a
/// file or drawing error.
pub fn write_results(
    dir: &Path,
    spec: &ResultsSpec,
    runs: &[RunRecord],
    seconds: f64,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        what: format!("creating {}", dir.display()),
        source,
    })?;
    let results = Results::new(spec, runs)?;
    results.write_data(dir)?;
    let figures = results.write_figures(dir)?;
    write(
        &dir.join("timing.json"),
        &timing_json(seconds, spec.threads),
    )?;
    results.write_summary(dir, &figures, "")
}
