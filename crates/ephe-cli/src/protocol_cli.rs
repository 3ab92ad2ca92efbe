//! The flags of `ephe init | ask | tell | status | drive` and their commands.

use crate::drive::{DriveOptions, drive};
use crate::io::{MAX_INPUT_BYTES, print_line, read_bounded, read_file_bounded};
use crate::protocol::{AskRecord, State, set_aside, status, tell_command};
use anyhow::{Context, Result, bail};
use clap::Args;
use ephe::MethodConfig;
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The state file a command works on, and what to do when another command holds it.
#[derive(Args, Debug, Clone)]
pub struct StateFlags {
    /// The state file.
    #[arg(long)]
    pub state: PathBuf,
    /// When another ephe command is using the state, wait for it instead of failing.
    #[arg(long)]
    pub wait: bool,
}

impl StateFlags {
    /// The state's path, resolved once (links followed, the directory canonical), so the
    /// lock and the write reach one file by whatever name it is given
    /// ([`ephe::files::resolve`]).
    fn path(&self) -> Result<PathBuf> {
        Ok(ephe::files::resolve(&self.state)?)
    }

    /// The resolved path of an existing state (see [`existing_state`]) and its lock, held
    /// for the rest of the command: what `ask` and `tell` start with.
    fn lock_existing(&self) -> Result<(PathBuf, crate::lock::StateLock)> {
        let path = self.path()?;
        existing_state(&path)?;
        let lock = crate::lock::acquire(&path, self.wait)?;
        Ok((path, lock))
    }
}

/// Checks that `path` (resolved) is an existing regular file before anything is created
/// beside it (its lock file): a command on a missing state, a directory or a device
/// creates nothing.
///
/// # Errors
/// `path` does not exist, is not a regular file (a directory or a device), or cannot be
/// examined (e.g. no permission on its directory).
pub fn existing_state(path: &Path) -> Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => bail!(
            "{} is not a state file (it is a directory or a device); give the path of a file written by `ephe init`",
            path.display()
        ),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
            "{} does not exist; create a run there with `ephe init --state {} --method ...`",
            path.display(),
            path.display()
        ),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// The longest `--timeout` or `--grace` accepted, in seconds (about 116 days).
pub const MAX_SECONDS: f64 = 1e7;

/// Parses a number of seconds in (0, MAX_SECONDS] (`zero_ok` admits 0) for `flag`.
fn seconds(flag: &str, value: f64, zero_ok: bool) -> Result<Duration> {
    let low_ok = if zero_ok { value >= 0.0 } else { value > 0.0 };
    if !(low_ok && value <= MAX_SECONDS) {
        bail!(
            "--{flag} {value}: give a number of seconds {} 0 and at most {MAX_SECONDS:e}",
            if zero_ok { "of at least" } else { "above" }
        );
    }
    Ok(Duration::from_secs_f64(value))
}

/// How to build the optimizer: a TOML file or flags.
#[derive(Args, Debug, Clone, Default)]
pub struct MethodFlags {
    /// A TOML file with the method's config (`method = "ephe"`, `initial_mean = [...]`, ...).
    #[arg(long, conflicts_with = "method")]
    pub config: Option<PathBuf>,
    /// The method (`ephe methods` lists each with its settings).
    #[arg(long, value_parser = crate::methods::parser())]
    pub method: Option<String>,
    /// A JSON array, e.g. "\[1, 1, 10, 1\]".
    #[arg(long, help = crate::methods::flag_help("initial_mean"))]
    pub initial_mean: Option<String>,
    /// A number or a JSON array.
    #[arg(long, help = crate::methods::flag_help("initial_std"))]
    pub initial_std: Option<String>,
    /// N.
    #[arg(long, help = crate::methods::flag_help("population"))]
    pub population: Option<usize>,
    /// K.
    #[arg(long, help = crate::methods::flag_help("elite"))]
    pub elite: Option<usize>,
    /// EPHE's weights.
    #[arg(long, help = crate::methods::flag_help("weights"))]
    pub weights: Option<String>,
    /// A number or a JSON array.
    #[arg(long, help = crate::methods::flag_help("learning_rate_mean"))]
    pub learning_rate_mean: Option<String>,
    /// A number or a JSON array.
    #[arg(long, help = crate::methods::flag_help("learning_rate_std"))]
    pub learning_rate_std: Option<String>,
    /// PGPE's symmetric sampling.
    #[arg(long, help = crate::methods::flag_help("symmetric"))]
    pub symmetric: bool,
    /// Tell costs (lower is better) instead of returns: tell negates them.
    #[arg(long, help = crate::methods::flag_help("minimize"))]
    pub minimize: bool,
    /// A number or a JSON array.
    #[arg(long, help = crate::methods::flag_help("perturbation"))]
    pub perturbation: Option<String>,
    /// A number or a JSON array.
    #[arg(long, help = crate::methods::flag_help("learning_rate"))]
    pub learning_rate: Option<String>,
    /// Seed of the optimizer's sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Root of the episode seeds handed to the evaluator.
    #[arg(long, default_value_t = 0)]
    pub episode_seed: u64,
    /// Any key of the method's config, as KEY=VALUE with VALUE in JSON (a bare word is a
    /// string), e.g. `--set std_floor=1e-6 --set 'bounds={"lower": -5, "upper": 5}'`;
    /// repeatable. The keys are the TOML files' (docs/protocol.md).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl MethodFlags {
    /// Applies the `--set KEY=VALUE` settings on top of the others.
    fn apply_set(&self, obj: &mut Map<String, Value>) -> Result<()> {
        for item in &self.set {
            let Some((key, text)) = item.split_once('=') else {
                bail!("--set {item:?}: write KEY=VALUE, e.g. --set std_floor=1e-6");
            };
            let value = serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.into()));
            obj.insert(key.trim().to_string(), value);
        }
        Ok(())
    }

    /// The config the flags or the file describe, checked by building it.
    ///
    /// # Errors
    /// With `--config`: a file that cannot be read or is larger than [`MAX_INPUT_BYTES`],
    /// or TOML that does not parse. Without it: no `--method`, or a per-parameter flag
    /// (`--initial-mean`, `--initial-std`, ...) that is not JSON. Either way: a `--set`
    /// without `=`; settings that do not make a [`MethodConfig`] (an unknown key, a missing
    /// required one, a value of the wrong type); a config that [`MethodConfig::build`]
    /// refuses (a setting out of its range).
    pub fn config(&self) -> Result<MethodConfig> {
        let config: MethodConfig = if let Some(path) = &self.config {
            let text = read_file_bounded(path, MAX_INPUT_BYTES)?;
            let Value::Object(mut obj) =
                toml::from_str::<Value>(&text).with_context(|| format!("in {}", path.display()))?
            else {
                bail!("{} is not a table of settings", path.display());
            };
            self.apply_set(&mut obj)?;
            serde_json::from_value(Value::Object(obj))
                .with_context(|| format!("in {}", path.display()))?
        } else {
            let Some(method) = &self.method else {
                bail!(
                    "give --config <file.toml> or --method {} with its settings (`ephe methods` lists them)",
                    ephe::method_names().join("|")
                );
            };
            let mut obj = Map::new();
            obj.insert("method".into(), Value::String(method.clone()));
            obj.insert("seed".into(), self.seed.into());
            let json =
                |flag: &str, text: &Option<String>, obj: &mut Map<String, Value>| -> Result<()> {
                    if let Some(t) = text {
                        let v: Value = serde_json::from_str(t).with_context(|| {
                            format!("--{flag} {t:?} is not a number or a JSON array")
                        })?;
                        obj.insert(flag.replace('-', "_"), v);
                    }
                    Ok(())
                };
            json("initial-mean", &self.initial_mean, &mut obj)?;
            json("initial-std", &self.initial_std, &mut obj)?;
            json("learning-rate-mean", &self.learning_rate_mean, &mut obj)?;
            json("learning-rate-std", &self.learning_rate_std, &mut obj)?;
            json("perturbation", &self.perturbation, &mut obj)?;
            json("learning-rate", &self.learning_rate, &mut obj)?;
            if let Some(n) = self.population {
                obj.insert("population".into(), n.into());
            }
            if let Some(k) = self.elite {
                obj.insert("elite".into(), k.into());
            }
            if let Some(w) = &self.weights {
                obj.insert("weights".into(), Value::String(w.clone()));
            }
            if self.symmetric {
                obj.insert("symmetric".into(), true.into());
            }
            if self.minimize {
                obj.insert("minimize".into(), true.into());
            }
            self.apply_set(&mut obj)?;
            serde_json::from_value(Value::Object(obj)).context(
                "the flags do not make a valid method config (a flag given to a method that does not have it, or a required one missing)",
            )?
        };
        config.clone().build()?;
        Ok(config)
    }
}

/// `ephe init`: writes a new state file. It refuses to replace one unless `force`, and
/// then keeps the old state and journal under new names (see [`set_aside`]).
///
/// # Errors
/// Those of [`MethodFlags::config`]; a state path that [`ephe::files::resolve`] refuses
/// (its directory does not exist); the lock (see [`crate::lock::acquire`]); an existing
/// path without `force`, or with `force` one that is not a state file; a journal beside it
/// that is not a regular file ([`check_set_aside`](crate::protocol::check_set_aside)); a
/// closed stdout; an old run that cannot be set aside ([`set_aside`]); a new state that
/// cannot be written ([`save`](crate::protocol::save)). The old run is moved and the new
/// state written only after the status is printed.
pub fn init(flags: &StateFlags, method: &MethodFlags, force: bool) -> Result<()> {
    let state = &flags.state;
    // Everything that does not need the state is checked before its lock is taken.
    let config = method.config()?;
    let path = flags.path()?;
    let lock = crate::lock::acquire(&path, flags.wait)?;
    if std::fs::symlink_metadata(&path).is_ok() {
        if !force {
            bail!(
                "{} exists; it holds a run in progress. Choose another path, or pass --force to start a new run there (the old state and journal are kept under new names)",
                state.display()
            );
        }
        // Only a run is set aside: never a directory, a device or another file. A state
        // that no longer validates (an older ephe's) is still a state.
        existing_state(&path)?;
        if !crate::protocol::looks_like_a_state(&path) {
            bail!(
                "--force sets aside only a state file, and {} is not one; move it yourself",
                path.display()
            );
        }
    }
    crate::protocol::check_set_aside(&path)?;
    let s = State::new(config, method.episode_seed)?;
    print_line(&serde_json::to_string_pretty(&status(&s))?)?;
    if let Some(old) = set_aside(&path)? {
        eprintln!(
            "the previous run is kept as {} (and its journal beside it)",
            old.display()
        );
    }
    crate::protocol::save(&s, &path, &lock)
}

/// `ephe ask`: prints the pending candidates (drawing them first if needed). Newly drawn
/// candidates are recorded beside the state file ([`AskRecord`]); the state file is
/// written only when the draw first brought up to date derived data the state keeps
/// ([`ephe::Optimizer::refresh_for_ask`]: CMA-ES's lazy eigendecomposition, when its
/// schedule finds it due), before the record, so that the tell finds it done.
///
/// # Errors
/// A state path that [`ephe::files::resolve`] refuses; a state that does not exist or is
/// not a regular file ([`existing_state`]); the lock (see [`crate::lock::acquire`]: held by
/// another process without `wait`); a state that [`load`](crate::protocol::load) refuses;
/// a refreshed state that cannot be saved (see [`crate::protocol::save_encoded`]); a record
/// of the ask that cannot be written ([`AskRecord::write`]); a closed stdout.
pub fn ask(flags: &StateFlags) -> Result<()> {
    use ephe::Optimizer;
    let (path, lock) = flags.lock_existing()?;
    crate::heap::prepare_for_state_file(&path);
    let (s, mut bytes) = crate::protocol::load_with_bytes(&path)?;
    let generation = s.optimizer.generation();
    // Asked before: the same candidates, from the record (a draw on another kind of CPU
    // could differ in its last bits). A record that is not one, or whose candidates do not
    // fit (edited), leaves the state as it was: they are drawn again and recorded anew.
    let mut s = ephe::asked::restore(s, &bytes, &path);
    let had_pending = s.optimizer.pending().is_some();
    // Derived data brought up to date for this draw (CMA-ES's decomposition, O(n^3):
    // about 8 ms at 256 parameters here) is saved in the state first, the same run with
    // nothing pending, and the record is of the bytes so saved: the tell that takes the
    // candidates back finds it done. Saved before anything is printed, so that printed
    // candidates always have their record.
    let refreshed =
        !had_pending && s.optimizer.takes_pending_back() && s.optimizer.refresh_for_ask();
    if refreshed {
        bytes = s.encode(ephe::state::Encoding::for_path(&path))?;
        crate::protocol::save_encoded(&bytes, &path, &lock)?;
    }
    let out = s.ask();
    if had_pending || !s.optimizer.takes_pending_back() {
        print_line(&serde_json::to_string_pretty(&out)?)?;
        if !had_pending {
            // Restarts: the candidates go into the state, unsynced (an ask again draws
            // them again from the state before, bit for bit on this machine).
            crate::protocol::save_redrawable(&s, &path, &lock)?;
        }
        return Ok(());
    }
    // The candidates are recorded beside the state first (a record without the output
    // only means asking again), then printed.
    let pending = s.optimizer.pending().expect("just asked");
    AskRecord::of(&bytes, generation, pending).write(&path)?;
    print_line(&serde_json::to_string_pretty(&out)?)
}

/// `ephe tell`: reads returns from a file or `-` (stdin).
///
/// # Errors
/// Returns that cannot be read (a missing file, more than [`MAX_INPUT_BYTES`], not
/// UTF-8); the state's path, existence and lock as for [`ask`]; those of
/// [`tell_command`].
pub fn tell(flags: &StateFlags, returns: &Path) -> Result<()> {
    let text = if returns == Path::new("-") {
        read_bounded(
            std::io::stdin().lock(),
            MAX_INPUT_BYTES,
            "the returns on stdin",
        )?
    } else {
        read_file_bounded(returns, MAX_INPUT_BYTES)
            .with_context(|| format!("reading the returns from {}", returns.display()))?
    };
    let (path, lock) = flags.lock_existing()?;
    tell_command(&path, &lock, &text).map(drop)
}

/// `ephe status`.
///
/// # Errors
/// A state path that [`ephe::files::resolve`] refuses; a state that does not exist or is
/// not a regular file ([`existing_state`]); the lock held by another process without
/// `wait` (see [`crate::lock::acquire_for_reading`]); a state that
/// [`load`](crate::protocol::load) refuses; a closed stdout.
pub fn show_status(flags: &StateFlags) -> Result<()> {
    let path = flags.path()?;
    existing_state(&path)?;
    let _lock = crate::lock::acquire_for_reading(&path, flags.wait)?;
    // An ask in progress shows as pending, whether the state or its record holds it.
    crate::heap::prepare_for_state_file(&path);
    let (s, bytes) = crate::protocol::load_with_bytes(&path)?;
    let s = ephe::asked::restore(s, &bytes, &path);
    print_line(&serde_json::to_string_pretty(&status(&s))?)
}

/// Flags of `ephe drive`.
#[derive(Args, Debug, Clone)]
pub struct DriveFlags {
    /// The state file; created from the method flags when it does not exist.
    #[arg(long)]
    pub state: PathBuf,
    /// When another ephe command is using the state, wait for it instead of failing.
    #[arg(long)]
    pub wait: bool,
    /// Generations to run.
    #[arg(long, default_value_t = 30)]
    pub generations: u64,
    /// Stop early, after the first generation whose best return reaches this value.
    #[arg(long)]
    pub target: Option<f64>,
    /// An episode budget of the whole run (its progress counts the episodes of every
    /// call): a generation starts only if its N episodes fit.
    #[arg(long)]
    pub max_episodes: Option<u64>,
    /// Stop when the run's best return has not improved for this many generations.
    #[arg(long)]
    pub patience: Option<u64>,
    /// Stop when the generation's returns and the last 10 best returns each span less
    /// than this (pycma's TolFun).
    #[arg(long)]
    pub tol_fun: Option<f64>,
    /// Stop when the mean of the stds falls below this.
    #[arg(long)]
    pub min_std: Option<f64>,
    /// Evaluator processes at once.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Seconds to wait for one reply before restarting the evaluator.
    #[arg(long, default_value_t = 600.0)]
    pub timeout: f64,
    /// Seconds an evaluator has to exit after its stdin is closed (and again after
    /// SIGTERM) before it is killed.
    #[arg(long, default_value_t = 5.0)]
    pub grace: f64,
    /// Re-evaluations of a candidate reported invalid before stopping.
    #[arg(long, default_value_t = 3)]
    pub max_invalid: u32,
    /// Restarts of crashed or hung evaluators before stopping.
    #[arg(long, default_value_t = 3)]
    pub max_restarts: u32,
    #[command(flatten)]
    pub method: MethodFlags,
    /// The evaluator command and its arguments, after `--`.
    #[arg(last = true, required = true)]
    pub command: Vec<String>,
}

/// `ephe drive`.
///
/// # Errors
/// A `--target` that is not finite; a `--timeout` outside (0, [`MAX_SECONDS`]] or a
/// `--grace` outside [0, [`MAX_SECONDS`]]; those of [`DriveOptions::check`] and, with
/// method flags, of [`MethodFlags::config`]; a state path that [`ephe::files::resolve`]
/// refuses or that names something other than a regular file; the lock (see
/// [`crate::lock::acquire`]); a state created by another command while this one waited for
/// the lock; a missing state without method flags, or an existing one with them; those of
/// [`drive`].
pub fn drive_command(flags: &DriveFlags) -> Result<()> {
    if flags.target.is_some_and(|t| !t.is_finite()) {
        bail!("--target must be a finite number");
    }
    let options = DriveOptions {
        command: flags.command.clone(),
        workers: flags.workers,
        generations: flags.generations,
        target: flags.target,
        rules: ephe::runner::StopRules {
            max_episodes: flags.max_episodes,
            patience: flags.patience,
            tol_fun: flags.tol_fun,
            min_std: flags.min_std,
            ..ephe::runner::StopRules::default()
        },
        timeout: seconds("timeout", flags.timeout, false)?,
        grace: seconds("grace", flags.grace, true)?,
        max_invalid: flags.max_invalid,
        max_restarts: flags.max_restarts,
    };
    options.check()?;
    let has_method = flags.method.config.is_some() || flags.method.method.is_some();
    let config = if has_method {
        Some(flags.method.config()?)
    } else {
        None
    };
    let path = ephe::files::resolve(&flags.state)?;
    let exists = std::fs::symlink_metadata(&path).is_ok();
    if exists {
        existing_state(&path)?;
    }
    let lock = crate::lock::acquire(&path, flags.wait)?;
    // Checked again under the lock: with --wait, another drive may have created it.
    if !exists && std::fs::symlink_metadata(&path).is_ok() {
        bail!(
            "{} was created by another command while this one waited for it; drop the method flags to continue that run, or choose a new --state",
            flags.state.display()
        );
    }
    let state = if !exists {
        let Some(config) = config else {
            bail!(
                "{} does not exist; give the method flags (--method ... or --config) to start a run there",
                flags.state.display()
            );
        };
        // A new run is written with its first generation: a drive that fails before
        // that leaves no file behind.
        Some(State::new(config, flags.method.episode_seed)?)
    } else if has_method {
        bail!(
            "{} exists, so its method is already set; drop the method flags to continue it, or choose a new --state",
            flags.state.display()
        );
    } else {
        None
    };
    drive(&path, &lock, state, &options)
}
