//! The `ephe` command line: glue between the optimizers (`ephe`), the tasks (`ephe-envs`),
//! files and plots.

use ephe_cli::{experiment, io, methods, policy, protocol_cli, simulate};

use anyhow::Result;
use clap::{Parser, Subcommand};
use ephe::{EpheConfig, Optimizer, RunOptions};
use ephe_envs::TaskKind;
use std::io::Write;
use std::path::PathBuf;

/// Black-box policy search on robot controllers: EPHE, PGPE, finite differences, CMA-ES and
/// restarts, the paper's tasks, ask/tell for outside evaluators.
#[derive(Parser)]
#[command(name = "ephe", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Optimise a toy objective with EPHE and print the learning curve.
    Demo {
        /// Number of generations.
        #[arg(long, default_value_t = 30)]
        generations: u64,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Run a task's evaluation protocol on a policy and print JSON; save it as a policy file.
    #[command(group(clap::ArgGroup::new("source").required(true).args(["params", "state", "policy"])))]
    Evaluate {
        /// pendulum, cartpole or robot (a policy file names its own).
        #[arg(long, value_parser = parse_task, required_unless_present = "policy")]
        task: Option<TaskKind>,
        /// A JSON file holding the parameter vector (an array of numbers).
        #[arg(long)]
        params: Option<PathBuf>,
        /// A state file: its mean, the deterministic policy to deploy.
        #[arg(long)]
        state: Option<PathBuf>,
        /// A policy file (`--save-policy` writes them): task, controller, parameters.
        #[arg(long)]
        policy: Option<PathBuf>,
        /// Also write the policy file of these parameters (after printing; atomically).
        #[arg(long)]
        save_policy: Option<PathBuf>,
    },
    /// Run one experiment file; write results/<name>/ (config, curves, plots, summary).
    Run {
        /// The experiment file (TOML), e.g. experiments/fig2_cartpole.toml.
        file: PathBuf,
        #[command(flatten)]
        common: RunFlags,
        /// Override the number of runs per method.
        #[arg(long)]
        runs: Option<usize>,
        /// Override the number of iterations.
        #[arg(long)]
        iterations: Option<u64>,
        /// Continue an interrupted run from its checkpoints.
        #[arg(long)]
        resume: bool,
        /// Stop every job after this many iterations, leaving checkpoints (for testing resume).
        #[arg(long)]
        stop_after: Option<u64>,
    },
    /// Run every experiment of the paper (experiments/*.toml) and write results/README.md.
    Reproduce {
        /// A reduced version for a smoke test: 3 runs of 20 iterations, into results/quick.
        #[arg(long)]
        quick: bool,
        /// Directory of the experiment files.
        #[arg(long, default_value = "experiments")]
        experiments: PathBuf,
        #[command(flatten)]
        common: RunFlags,
    },
    /// Create a state file for ask/tell from the command line (see docs/protocol.md).
    Init {
        #[command(flatten)]
        state: protocol_cli::StateFlags,
        /// Start a new run over an existing state file; the old state and journal are kept
        /// as `<state>.replaced-<k>` and `<state>.replaced-<k>.journal.jsonl`.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        method: protocol_cli::MethodFlags,
    },
    /// Print the current generation's candidates as JSON (the same ones until told).
    Ask {
        #[command(flatten)]
        state: protocol_cli::StateFlags,
    },
    /// Tell the returns of the asked candidates (a file, or - for stdin); print the report.
    Tell {
        #[command(flatten)]
        state: protocol_cli::StateFlags,
        /// The returns: an array in candidate order, or {"generation", "returns"} by id.
        #[arg(long)]
        returns: PathBuf,
    },
    /// Print the distribution, the generation and the best return so far.
    Status {
        #[command(flatten)]
        state: protocol_cli::StateFlags,
    },
    /// Run an evaluator program (JSON lines on stdin/stdout) for a number of generations.
    Drive(protocol_cli::DriveFlags),
    /// List the methods with every setting and its default (from the library's registry).
    Methods {
        /// The registry as JSON (settings with their docs and JSON Schemas).
        #[arg(long, conflicts_with = "markdown")]
        json: bool,
        /// The reference of docs/methods.md (Markdown).
        #[arg(long)]
        markdown: bool,
        /// The table of Python classes of docs/python.md (Markdown).
        #[arg(long, conflicts_with_all = ["json", "markdown"])]
        python_table: bool,
    },
    /// Serve a live, read-only web page of the runs under PATHS (drive and ask/tell states,
    /// experiment and Python run directories) on 127.0.0.1; see docs/serve.md.
    Serve {
        /// Files and directories to search for runs (default: the current directory).
        paths: Vec<PathBuf>,
        /// The address to listen on; any address but loopback needs a token (printed).
        #[arg(long, default_value = "127.0.0.1")]
        bind: std::net::IpAddr,
        /// The port (0: any free port; the address is printed).
        #[arg(long, default_value_t = 8765)]
        port: u16,
        /// The token every request must carry (default: random off loopback, none on it).
        #[arg(long)]
        token: Option<String>,
    },
    /// Run one recorded episode; write its trajectory as CSV and a plot.
    Simulate {
        /// pendulum, cartpole or robot.
        #[arg(long, value_parser = parse_task)]
        task: TaskKind,
        /// A JSON file holding the parameter vector (an array of numbers).
        #[arg(long)]
        params: PathBuf,
        /// The episode's seed (start state and noise).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Flags shared by `run` and `reproduce`.
#[derive(clap::Args)]
struct RunFlags {
    /// Results root directory (default: results, or results/quick with --quick).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads (default: all cores); results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
}

/// The most worker threads `--threads` accepts: far more than any machine's cores, far
/// fewer than would take the job's time to start.
const MAX_THREADS: usize = 512;

fn set_threads(threads: Option<usize>) -> Result<()> {
    if let Some(n) = threads {
        if !(1..=MAX_THREADS).contains(&n) {
            anyhow::bail!(
                "--threads {n}: give 1..={MAX_THREADS} (this machine has {} cores)",
                std::thread::available_parallelism().map_or(1, |c| c.get())
            );
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()?;
    }
    Ok(())
}

fn parse_task(s: &str) -> Result<TaskKind, String> {
    s.parse().map_err(|e: ephe_envs::EnvError| e.to_string())
}

fn main() {
    // A closed stdout (`>&-`): Rust's runtime reopened it as /dev/null, so the output
    // would vanish and a tell would commit unseen. Refuse to run (docs/protocol.md).
    if stdout_was_closed() {
        let _ = writeln!(
            std::io::stderr(),
            "error: stdout is closed; ephe prints its results there: redirect it (e.g. > out.json or > /dev/null) instead of closing it"
        );
        std::process::exit(1);
    }
    // The font is registered by the first figure drawn (`plot::save`, `render_svg`), not
    // here: parsing it cost every command, `ask` and `tell` included, about 0.1 ms.
    if let Err(e) = dispatch(Cli::parse()) {
        // A closed stderr must not turn the error into a panic.
        let _ = writeln!(std::io::stderr(), "error: {e:#}");
        std::process::exit(ephe_cli::drive::exit_code(&e));
    }
}

/// Whether fd 1 was closed when the process started (`ephe tell ... >&-`). Rust's runtime
/// reopens a closed stdout as /dev/null before `main`, after which a closed stdout looks
/// like a real /dev/null (a Python `subprocess.DEVNULL`, which must keep working): so it
/// is read before the runtime starts, from the `.init_array` constructor below.
#[cfg(target_os = "linux")]
static STDOUT_CLOSED_AT_START: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

#[cfg(target_os = "linux")]
extern "C" fn record_closed_stdout() {
    // F_GETFD fails (EBADF) exactly when fd 1 is not open.
    let closed = nix::fcntl::fcntl(std::io::stdout(), nix::fcntl::FcntlArg::F_GETFD).is_err();
    STDOUT_CLOSED_AT_START.store(closed, std::sync::atomic::Ordering::Relaxed);
}

/// One of the two audited unsafe items of the workspace (the other is `heap.rs`'s
/// allocator advice): a constructor in `.init_array`, which the C
/// runtime calls before `main` (and so before Rust's runtime replaces a closed fd 1).
#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
mod before_main {
    // SAFETY: placing a function pointer in `.init_array` is how ELF constructors are
    // declared; the function only calls fcntl on fd 1 and stores an atomic.
    #[used]
    #[unsafe(link_section = ".init_array")]
    static RECORD_CLOSED_STDOUT: extern "C" fn() = super::record_closed_stdout;
}

/// True when stdout was closed at start (Linux; elsewhere a closed stdout is not detected).
fn stdout_was_closed() -> bool {
    #[cfg(target_os = "linux")]
    {
        STDOUT_CLOSED_AT_START.load(std::sync::atomic::Ordering::Relaxed)
    }
    #[cfg(not(target_os = "linux"))]
    false
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo { generations, seed } => demo(generations, seed),
        Command::Evaluate {
            task,
            params,
            state,
            policy,
            save_policy,
        } => {
            let source = match (params, state, policy) {
                (Some(p), _, _) => policy::Source::Params(p),
                (_, Some(s), _) => policy::Source::State(s),
                (_, _, Some(p)) => policy::Source::Policy(p),
                // clap requires one of the three.
                _ => anyhow::bail!("give --params, --state or --policy"),
            };
            policy::evaluate(task, &source, save_policy.as_deref())
        }
        Command::Run {
            file,
            common,
            runs,
            iterations,
            resume,
            stop_after,
        } => {
            set_threads(common.threads)?;
            let args = experiment::RunArgs {
                out: common.out.unwrap_or_else(|| "results".into()),
                runs,
                iterations,
                resume,
                stop_after,
            };
            let spec = experiment::load(&file, &args)?;
            match experiment::run_spec(&spec, &args)? {
                Some(done) => {
                    eprintln!("{}: done in {:.1} s", spec.name, done.seconds);
                    io::print_line(&done.dir.join("summary.md").display().to_string())?;
                }
                None => eprintln!(
                    "{}: stopped after {} iterations per job; continue with --resume",
                    spec.name,
                    stop_after.unwrap_or(0)
                ),
            }
            Ok(())
        }
        Command::Reproduce {
            quick,
            experiments,
            common,
        } => {
            set_threads(common.threads)?;
            reproduce(quick, &experiments, common.out)
        }
        Command::Init {
            state,
            force,
            method,
        } => protocol_cli::init(&state, &method, force),
        Command::Ask { state } => protocol_cli::ask(&state),
        Command::Tell { state, returns } => protocol_cli::tell(&state, &returns),
        Command::Status { state } => protocol_cli::show_status(&state),
        Command::Drive(flags) => protocol_cli::drive_command(&flags),
        Command::Serve {
            paths,
            bind,
            port,
            token,
        } => {
            let roots = if paths.is_empty() {
                vec![".".into()]
            } else {
                paths
            };
            ephe_serve::run(ephe_serve::Options {
                roots,
                bind: std::net::SocketAddr::new(bind, port),
                token,
            })
            .map_err(|e| anyhow::anyhow!("ephe serve: {e}"))
        }
        Command::Simulate {
            task,
            params,
            seed,
            out,
        } => simulate::simulate(task, &params, seed, &out),
        Command::Methods {
            json,
            markdown,
            python_table,
        } => {
            let text = if json {
                serde_json::to_string_pretty(&ephe::methods())?
            } else if markdown {
                methods::reference()
            } else if python_table {
                methods::python_table()
            } else {
                methods::summary()
            };
            io::print_line(text.trim_end_matches('\n'))
        }
    }
}

/// Runs every experiment file, then writes the index `README.md` in the results root.
fn reproduce(quick: bool, experiments: &std::path::Path, out: Option<PathBuf>) -> Result<()> {
    let out = out.unwrap_or_else(|| if quick { "results/quick" } else { "results" }.into());
    let args = experiment::RunArgs {
        out: out.clone(),
        runs: quick.then_some(3),
        iterations: quick.then_some(20),
        ..Default::default()
    };
    let files = experiment::experiment_files(experiments)?;
    // Validate every file before running any, so a typo fails in a second, not an hour.
    let specs = files
        .iter()
        .map(|f| experiment::load(f, &args))
        .collect::<Result<Vec<_>>>()?;
    let start = std::time::Instant::now();
    let mut done = Vec::new();
    for spec in &specs {
        let finished = experiment::run_spec(spec, &args)?
            .ok_or_else(|| anyhow::anyhow!("{} was interrupted", spec.name))?;
        eprintln!("{}: done in {:.1} s", spec.name, finished.seconds);
        done.push(finished);
    }
    let seconds = start.elapsed().as_secs_f64();
    io::atomic_write(
        &out.join("README.md"),
        experiment::index_markdown(&done).as_bytes(),
    )?;
    io::atomic_write(
        &out.join("timing.json"),
        experiment::timing_json(seconds).as_bytes(),
    )?;
    eprintln!("all {} experiments done in {seconds:.1} s", done.len());
    io::print_line(&out.join("README.md").display().to_string())?;
    Ok(())
}

/// EPHE on exp(-|theta - target|^2 / 10) in 10 dimensions.
fn demo(generations: u64, seed: u64) -> Result<()> {
    let target: Vec<f64> = (0..10usize)
        .map(|i| if i.is_multiple_of(2) { 1.0 } else { -1.0 })
        .collect();
    let mut opt = EpheConfig::new(vec![0.0; 10], 2.0).seed(seed).build()?;
    let options = RunOptions {
        max_generations: generations,
        ..RunOptions::default()
    };
    io::print_line("generation  mean_return  max_return  mean_std")?;
    let objective = |t: &[f64], _| {
        let d2: f64 = t.iter().zip(&target).map(|(x, c)| (x - c).powi(2)).sum();
        (-d2 / 10.0).exp()
    };
    // The first failed line (a closed pipe, a full disk) ends the demo with its error.
    let mut printed: Result<()> = Ok(());
    ephe::run(&mut opt, objective, &options, |r, _| {
        if printed.is_ok() {
            printed = io::print_line(&format!(
                "{:>10}  {:>11.6}  {:>10.6}  {:>8.2e}",
                r.generation,
                r.returns.mean,
                r.returns.max,
                r.mean_std()
            ));
        }
    })?;
    printed?;
    io::print_line(&format!("final mean: {:?}", opt.mean()))
}
