//! The `ephe` command line: glue between the optimizers (`ephe`), the tasks (`ephe-envs`),
//! files and plots.

mod io;
mod plot;
mod simulate;
mod stats;

use anyhow::Result;
use clap::{Parser, Subcommand};
use ephe::{EpheConfig, Optimizer, RunOptions};
use ephe_envs::TaskKind;
use std::path::PathBuf;

/// Black-box policy search on robot controllers: EPHE, PGPE and finite differences.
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
    /// Run a task's evaluation protocol on a parameter vector and print JSON.
    Evaluate {
        /// pendulum, cartpole or robot.
        #[arg(long, value_parser = parse_task)]
        task: TaskKind,
        /// A JSON file holding the parameter vector (an array of numbers).
        #[arg(long)]
        params: PathBuf,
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

fn parse_task(s: &str) -> Result<TaskKind, String> {
    s.parse().map_err(|e: ephe_envs::EnvError| e.to_string())
}

fn main() {
    plot::register_font();
    if let Err(e) = dispatch(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo { generations, seed } => demo(generations, seed),
        Command::Evaluate { task, params } => simulate::evaluate(task, &params),
        Command::Simulate {
            task,
            params,
            seed,
            out,
        } => simulate::simulate(task, &params, seed, &out),
    }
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
    println!("generation  mean_return  max_return  mean_std");
    let objective = |t: &[f64], _| {
        let d2: f64 = t.iter().zip(&target).map(|(x, c)| (x - c).powi(2)).sum();
        (-d2 / 10.0).exp()
    };
    ephe::run(&mut opt, objective, &options, |r, _| {
        println!(
            "{:>10}  {:>11.6}  {:>10.6}  {:>8.2e}",
            r.generation,
            r.returns.mean,
            r.returns.max,
            r.mean_std()
        );
    })?;
    println!("final mean: {:?}", opt.mean());
    Ok(())
}
