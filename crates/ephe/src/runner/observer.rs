//! Observers: called after every generation with its report, the optimizer and the run's
//! [`Progress`], in the order they were added (argmin's observers are the model). One can
//! log, write a checkpoint, draw a progress bar, or stop the run by returning
//! [`Control::Stop`].

use super::progress::Progress;
use crate::error::{Error, Result};
use crate::optimizer::{Optimizer, Report};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What an observer tells the loop.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Control {
    /// Go on.
    Continue,
    /// Stop after this generation, with this message ([`StopReason::Observer`](super::StopReason::Observer)).
    Stop(String),
}

/// Sees every generation; see the module documentation.
pub trait Observer<O: ?Sized> {
    /// Called after each told generation. An `Err` ends the run with that error.
    ///
    /// # Errors
    /// Whatever the observer cannot do (a log or a checkpoint it cannot write): the loop
    /// stops with it, after the generation was told.
    fn observe(&mut self, report: &Report, optimizer: &O, progress: &Progress) -> Result<Control>;
}

impl<O: ?Sized, F> Observer<O> for F
where
    F: FnMut(&Report, &O, &Progress) -> Result<Control>,
{
    fn observe(&mut self, report: &Report, optimizer: &O, progress: &Progress) -> Result<Control> {
        self(report, optimizer, progress)
    }
}

fn io_error(what: &str, e: std::io::Error) -> Error {
    Error::Observer(format!("{what}: {e}"))
}

/// The evaluation of the mean made after the generation `progress` just counted, if any.
fn this_generations_evaluation(progress: &Progress) -> Option<&super::Evaluation> {
    progress
        .evaluations
        .last()
        .filter(|e| e.generation == progress.generations)
}

/// Writes one JSON object per generation: `{"generation", "episodes", "best_return",
/// "report"}` and, after a generation whose mean was evaluated, `"evaluation"` (an
/// [`Evaluation`](super::Evaluation)); flushed at once.
#[derive(Debug)]
pub struct JsonLines<W: Write>(pub W);

impl<O: ?Sized, W: Write> Observer<O> for JsonLines<W> {
    fn observe(&mut self, report: &Report, _: &O, progress: &Progress) -> Result<Control> {
        let mut line = serde_json::json!({
            "generation": report.generation,
            "episodes": progress.episodes,
            "best_return": progress.best_return,
            "report": report,
        });
        if let Some(e) = this_generations_evaluation(progress) {
            line["evaluation"] = serde_json::json!(e);
        }
        writeln!(self.0, "{line}")
            .and_then(|()| self.0.flush())
            .map_err(|e| io_error("writing the JSON-lines log", e))?;
        Ok(Control::Continue)
    }
}

/// Writes a CSV row per generation (a header first): generation, episodes, mean_return,
/// max_return, min_return, mean_std (empty for methods without a std), best_return,
/// eval_return (the mean policy's evaluation after this generation; empty when it was not
/// evaluated or no evaluation episode was valid).
#[derive(Debug)]
pub struct Csv<W: Write> {
    out: W,
    header_written: bool,
}

impl<W: Write> Csv<W> {
    /// A CSV log into `out`.
    pub fn new(out: W) -> Self {
        Csv {
            out,
            header_written: false,
        }
    }

    /// A CSV log appended to `out`, which already holds the header (a resumed run's log).
    pub fn appending(out: W) -> Self {
        Csv {
            out,
            header_written: true,
        }
    }
}

impl<O: ?Sized, W: Write> Observer<O> for Csv<W> {
    fn observe(&mut self, report: &Report, _: &O, progress: &Progress) -> Result<Control> {
        let mut text = String::new();
        if !self.header_written {
            text.push_str(
                "generation,episodes,mean_return,max_return,min_return,mean_std,best_return,eval_return\n",
            );
            self.header_written = true;
        }
        let std = report.std.as_ref().map(|_| report.mean_std().to_string());
        let r = &report.returns;
        let eval = this_generations_evaluation(progress)
            .and_then(|e| e.mean_return)
            .map(|m| m.to_string());
        text.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            report.generation,
            progress.episodes,
            r.mean,
            r.max,
            r.min,
            std.unwrap_or_default(),
            progress
                .best_return
                .map(|b| b.to_string())
                .unwrap_or_default(),
            eval.unwrap_or_default()
        ));
        self.out
            .write_all(text.as_bytes())
            .and_then(|()| self.out.flush())
            .map_err(|e| io_error("writing the CSV log", e))?;
        Ok(Control::Continue)
    }
}

/// What a checkpoint file holds: the optimizer, the loop's progress and the root of the
/// episode seeds. Resuming from it ([`Checkpoint::runner`]) gives the numbers of an
/// uninterrupted run, bit for bit, at any thread count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint<O> {
    /// The optimizer, with its generation counter.
    pub optimizer: O,
    /// The loop's counters.
    pub progress: Progress,
    /// The root of the run's episode seeds ([`Runner::episode_seed`](super::Runner::episode_seed)).
    /// None in checkpoints written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode_seed: Option<u64>,
}

impl<O: serde::de::DeserializeOwned> Checkpoint<O> {
    /// Reads a checkpoint written by [`Checkpointer`], older ones (without the episode seed)
    /// included. Check the optimizer with its `validate()` before use.
    ///
    /// # Errors
    /// [`Error::File`] when the file cannot be read, [`Error::NotAStateFile`] when it is
    /// not a checkpoint or a state file, [`Error::InvalidState`] when its optimizer or its
    /// progress is inconsistent.
    pub fn load(path: &Path) -> Result<Checkpoint<O>> {
        let text = crate::files::read_file_bounded(path, crate::files::MAX_STATE_BYTES)?;
        let not_one = |e: serde_json::Error| {
            Error::InvalidState(format!("{} is not a checkpoint: {e}", path.display()))
        };
        let mut value: serde_json::Value = crate::strict_json::parse(&text).map_err(not_one)?;
        // Checkpoints written before CMA-ES's `active` setting resume as they were written.
        crate::state::upgrade(&mut value);
        let checkpoint: Checkpoint<O> = serde_json::from_value(value).map_err(not_one)?;
        checkpoint.progress.validate()?;
        Ok(checkpoint)
    }
}

impl<O: Optimizer> Checkpoint<O> {
    /// The loop that continues this checkpoint: its optimizer, its episode seed root and
    /// its progress (add the stop rules, observers and a new [`Checkpointer`], then run).
    ///
    /// # Errors
    /// [`Error::InvalidState`] for a checkpoint written before the episode seed was
    /// recorded: resume it with `Runner::new(&mut checkpoint.optimizer)`, the run's
    /// `.episode_seed(..)` and `.resume(checkpoint.progress)`.
    pub fn runner(&mut self) -> Result<super::Runner<'_, O>> {
        let Some(seed) = self.episode_seed else {
            return Err(Error::InvalidState(
                "this checkpoint was written before checkpoints recorded the episode seed; \
                 resume it with Runner::new(&mut checkpoint.optimizer).episode_seed(<the run's seed>)\
                 .resume(checkpoint.progress)"
                    .into(),
            ));
        };
        Ok(super::Runner::new(&mut self.optimizer)
            .episode_seed(seed)
            .resume(self.progress.clone()))
    }
}

/// Writes a [`Checkpoint`] every `every` generations, atomically (a temporary file in the
/// same directory, synced, then renamed over `path`), so a crash never leaves a torn file.
#[derive(Debug, Clone)]
pub struct Checkpointer {
    path: PathBuf,
    every: u64,
    episode_seed: u64,
}

impl Checkpointer {
    /// A checkpoint to `path` after every generation, of a run whose episode seed root is
    /// `episode_seed` (the one given to [`Runner::episode_seed`](super::Runner::episode_seed);
    /// 0 when none was given). It is part of the checkpoint, so the run resumed from it
    /// ([`Checkpoint::runner`]) draws the same episodes.
    pub fn new(path: impl Into<PathBuf>, episode_seed: u64) -> Self {
        Checkpointer {
            path: path.into(),
            every: 1,
            episode_seed,
        }
    }

    /// Only every `n`-th generation (at least 1).
    pub fn every(mut self, n: u64) -> Self {
        self.every = n.max(1);
        self
    }
}

impl<O: Optimizer + Serialize + ?Sized> Observer<O> for Checkpointer {
    fn observe(&mut self, _: &Report, optimizer: &O, progress: &Progress) -> Result<Control> {
        if progress.generations.is_multiple_of(self.every) {
            #[derive(Serialize)]
            struct View<'a, O: ?Sized> {
                optimizer: &'a O,
                progress: &'a Progress,
                episode_seed: u64,
            }
            let text = serde_json::to_string(&View {
                optimizer,
                progress,
                episode_seed: self.episode_seed,
            })
            .map_err(|e| Error::Observer(format!("serialising the checkpoint: {e}")))?;
            crate::files::write_atomically(&self.path, text.as_bytes(), true)
                .map_err(|e| Error::Observer(format!("the checkpoint: {e}")))?;
        }
        Ok(Control::Continue)
    }
}
