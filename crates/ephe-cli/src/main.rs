//! The `ephe` command line.

use anyhow::Result;
use clap::{Parser, Subcommand};
use ephe::{EpheConfig, Optimizer, RunOptions};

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
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Demo { generations, seed } => demo(generations, seed),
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
