//! Experiments: a TOML file in, `results/<name>/` out (config, curves, final parameters,
//! figures, summary), resumable from per-job checkpoints.

pub mod figures;
pub mod methods;
pub mod output;
pub mod run;
pub mod spec;
pub mod summary;

use crate::io::atomic_write;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use run::RunControl;
use spec::ExperimentSpec;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How `ephe run` and `ephe reproduce` run an experiment.
#[derive(Debug, Clone, Default)]
pub struct RunArgs {
    /// Results root; the experiment writes to `out/<name>/`.
    pub out: PathBuf,
    /// Override the number of runs.
    pub runs: Option<usize>,
    /// Override the number of iterations.
    pub iterations: Option<u64>,
    /// Continue from the checkpoints of an interrupted run.
    pub resume: bool,
    /// Stop each job after this many iterations (leaves checkpoints to resume from).
    pub stop_after: Option<u64>,
}

/// What one finished experiment reports to the index.
#[derive(Debug, Clone)]
pub struct Finished {
    /// The spec as run.
    pub spec: ExperimentSpec,
    /// Its directory.
    pub dir: PathBuf,
    /// Per-method aggregates.
    pub summaries: Vec<output::MethodSummary>,
    /// Claim verdicts.
    pub verdicts: Vec<summary::Verdict>,
    /// Wall time in seconds.
    pub seconds: f64,
}

/// Loads `path`, applies the overrides and validates the result.
///
/// # Errors
/// Those of [`spec::load`]; overrides that make the spec invalid (see
/// [`ExperimentSpec::validate`]: `runs` or `iterations` of 0 or beyond their maximum). Each
/// message names the file.
pub fn load(path: &Path, args: &RunArgs) -> Result<ExperimentSpec> {
    let mut spec = spec::load(path)?;
    let full = (spec.runs, spec.iterations);
    if let Some(r) = args.runs {
        spec.runs = r;
    }
    if let Some(i) = args.iterations {
        spec.iterations = i;
    }
    if (spec.runs, spec.iterations) != full && !spec.discussion.is_empty() {
        spec.discussion = format!(
            "*This run was reduced to {} runs of {} iterations; the discussion below is about the \
             file's full scale, {} runs of {}.*\n\n{}",
            spec.runs, spec.iterations, full.0, full.1, spec.discussion
        );
    }
    if let Some(t) = &mut spec.figures.trajectories {
        t.run = t.run.min(spec.runs.saturating_sub(1));
    }
    spec.validate()
        .with_context(|| format!("in experiment file {} (with overrides)", path.display()))?;
    Ok(spec)
}

fn progress_bar(name: &str) -> ProgressBar {
    let bar = ProgressBar::new(0);
    if std::io::stderr().is_terminal() {
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>24} [{bar:30}] {pos}/{len} iterations, {elapsed} elapsed, ~{eta} left",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(name.to_string());
    } else {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar
}

/// Runs one experiment and writes its outputs; None when `stop_after` interrupted it.
///
/// # Errors
/// A spec that TOML cannot write (see [`output::config_and_hash`]); with `resume`, a
/// checkpoint marker that is missing, cannot be read or is of another config; without it,
/// old checkpoints that cannot be removed; a checkpoint directory or marker that cannot be
/// created or written; those of [`run::run_experiment`]; results that
/// [`ephe_report::Results::new`] refuses (a run's final parameters that do not match the
/// task's names); a data file, figure, `timing.json` or `summary.md` that cannot be drawn
/// or written; checkpoints that cannot be removed at the end.
pub fn run_spec(spec: &ExperimentSpec, args: &RunArgs) -> Result<Option<Finished>> {
    let (_, hash) = output::config_and_hash(spec)?;
    let dir = args.out.join(&spec.name);
    let checkpoints = dir.join(".checkpoint");
    let marker = checkpoints.join("config-sha256");
    if args.resume {
        // A hash is 64 hex digits; a larger file is not ours (bounded, like every read).
        match ephe::files::read_file_bounded(&marker, 4096) {
            Ok(h) if h.trim() == hash => {}
            Ok(h) => bail!(
                "cannot resume {}: its checkpoints come from config {} but the file now gives {hash}; \
                 rerun without --resume to start over",
                dir.display(),
                h.trim()
            ),
            Err(e) if marker.exists() => bail!(
                "cannot resume {}: its checkpoint marker cannot be read ({e}); rerun without --resume",
                dir.display()
            ),
            Err(_) => bail!(
                "cannot resume {}: no checkpoint found in {}; rerun without --resume",
                dir.display(),
                checkpoints.display()
            ),
        }
    } else if checkpoints.exists() {
        std::fs::remove_dir_all(&checkpoints)
            .with_context(|| format!("removing old checkpoints in {}", checkpoints.display()))?;
    }
    std::fs::create_dir_all(&checkpoints)
        .with_context(|| format!("creating {}", checkpoints.display()))?;
    atomic_write(&marker, hash.as_bytes())?;
    let control = RunControl {
        checkpoint_dir: Some(checkpoints.clone()),
        resume: args.resume,
        stop_after: args.stop_after,
    };
    let start = Instant::now();
    let bar = progress_bar(&spec.name);
    let results = run::run_experiment(spec, &control, &bar)?;
    bar.finish_and_clear();
    let Some(results) = results else {
        return Ok(None);
    };
    let seconds = start.elapsed().as_secs_f64();
    let layout = output::results_spec(spec)?;
    let records = output::records(spec, &results);
    let report = ephe_report::Results::new(&layout, &records)?;
    report.write_data(&dir)?;
    let mut files = report.write_figures(&dir)?;
    let summaries = report.summaries.clone();
    let (tag, note) = (report.tag(), report.note());
    files.extend(figures::write_extra(
        spec,
        &results,
        &summaries,
        (&tag, &note),
        &dir,
    )?);
    atomic_write(
        &dir.join("timing.json"),
        ephe_report::timing_json(seconds, layout.threads).as_bytes(),
    )?;
    report.write_summary(&dir, &files, &summary::extra_markdown(spec, &summaries))?;
    std::fs::remove_dir_all(&checkpoints)
        .with_context(|| format!("removing checkpoints in {}", checkpoints.display()))?;
    let verdicts = summary::verdicts(spec, &summaries);
    Ok(Some(Finished {
        spec: spec.clone(),
        dir,
        summaries,
        verdicts,
        seconds,
    }))
}

/// The experiment files of a directory, sorted by name.
///
/// # Errors
/// A directory that cannot be read (missing, not a directory, no permission), or one that
/// holds no `*.toml` file.
pub fn experiment_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading the experiments directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("no experiment files (*.toml) in {}", dir.display());
    }
    Ok(files)
}

/// `timing.json`: the wall time and the thread count (rayon's pool), the only figures of a
/// run that depend on the machine, in a file of their own.
pub fn timing_json(seconds: f64) -> String {
    ephe_report::timing_json(seconds, Some(rayon::current_num_threads()))
}

/// `results/README.md`: one line per experiment with its key figures and links.
pub fn index_markdown(done: &[Finished]) -> String {
    use std::fmt::Write;
    let mut s = String::from("# Results\n\n");
    let _ = writeln!(
        s,
        "Written by `ephe reproduce`. Each directory holds `summary.md`, `config.toml`, \
         `curves.csv`, `final.csv`, the figures (SVG and PNG) and `timing.json` (wall time and \
         threads; every other file is the same, byte for byte, on every run).\n"
    );
    let _ = writeln!(
        s,
        "| experiment | runs x iterations | final mean return per method (mean ± s.e.) | success rates | claims agreeing |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|");
    for f in done {
        let name = &f.spec.name;
        let last = |m: &output::MethodSummary| m.train.last().copied().unwrap_or((f64::NAN, 0.0));
        let finals: Vec<String> = f
            .summaries
            .iter()
            .map(|m| format!("{} {:.0} ± {:.0}", m.label, last(m).0, last(m).1))
            .collect();
        let rates: Vec<String> = f
            .summaries
            .iter()
            .map(|m| format!("{} {}/{}", m.label, m.successes, m.runs))
            .collect();
        let checked: Vec<&summary::Verdict> = f
            .verdicts
            .iter()
            .filter(|v| v.verdict != "not checked")
            .collect();
        let agree = checked.iter().filter(|v| v.verdict == "agrees").count();
        let _ = writeln!(
            s,
            "| [{}]({name}/summary.md) ([curves]({name}/curves.png)) | {} x {} | {} | {} | {agree} of {} |",
            f.spec.title,
            f.spec.runs,
            f.spec.iterations,
            finals.join("<br>"),
            rates.join("<br>"),
            checked.len(),
        );
    }
    s
}
