//! `acr bench`: the strategy suite (no subcommand), and the benchmarks of distributed runs:
//! `overhead` (one process versus agents through `zenohd`) and `rigs` (one estimator, many rigs).
//! What each measures and the figures measured: docs/bench.md.

mod overhead;
mod procs;
mod rigs;
mod suite;

use std::process::ExitCode;

use acr_protocol::net::ZenohArgs;
use clap::{Args, Subcommand};

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub command: Option<BenchCommand>,
    #[command(flatten)]
    pub suite: suite::SuiteArgs,
}

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// The same episode in one process (no transport) and through zenohd, interleaved.
    Overhead(overhead::OverheadArgs),
    /// One estimator, 1..N rigs as closed-loop clients: requests per second and fairness.
    Rigs(rigs::RigsArgs),
}

pub async fn run(zenoh: &ZenohArgs, args: &BenchArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        None => suite::run(&args.suite).await,
        Some(BenchCommand::Overhead(a)) => procs::interruptible(overhead::run(zenoh, a)).await,
        Some(BenchCommand::Rigs(a)) => procs::interruptible(rigs::run(zenoh, a)).await,
    }
}

/// Median of `v` (NaN when empty).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Cores this process may use.
fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}
