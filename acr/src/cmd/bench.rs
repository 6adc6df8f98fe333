//! `acr bench`: the strategy suite (no subcommand), and the benchmarks of distributed runs:
//! `overhead` (one process versus agents through `zenohd`), `rigs` (one estimator, many rigs), `soak`,
//! `memory` (agents' memory while clients come and go), `ros2` and `changes` (change detection after relocalization).
//! The benchmarks live in `acr-bench`; docs/bench.md has what each measures and the figures.

use std::process::ExitCode;

use acr_bench::{changes, memory, overhead, procs, rigs, ros2_latency, soak, suite};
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
    /// Jobs on two rigs while agents, the router and links fail: nothing may move twice.
    Soak(soak::SoakArgs),
    /// Agents' resident memory while relocalize runs and ROS 2 publisher sessions come and go.
    Memory(memory::MemoryArgs),
    /// Latency of a 640x480 RGB-D frame from ROS 2 topics to an acr frame, against plain Zenoh.
    Ros2(ros2_latency::Ros2LatencyArgs),
    /// Change detection after a real relocalization, against the sim's truth, beside two baselines.
    Changes(changes::ChangesArgs),
}

/// Run `acr bench`: the exit code says how it ended.
pub async fn run(args: &BenchArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        None => {
            println!("{}", suite::estimator_line(&args.suite));
            let report = suite::run(&args.suite).await?;
            // The tables first: a file that cannot be written costs the file, not the figures.
            print!("{report}");
            report.write_files()?;
            Ok(ExitCode::SUCCESS)
        }
        Some(BenchCommand::Overhead(a)) => procs::interruptible(overhead::run(a)).await,
        Some(BenchCommand::Rigs(a)) => procs::interruptible(rigs::run(a)).await,
        Some(BenchCommand::Soak(a)) => procs::interruptible(soak::run(a)).await,
        Some(BenchCommand::Ros2(a)) => procs::interruptible(ros2_latency::run(a)).await,
        Some(BenchCommand::Memory(a)) => {
            let report = procs::interruptible(memory::run(a)).await?;
            print!("{report}");
            if let Some(path) = &a.json {
                report.write_json(path)?;
            }
            Ok(if report.ok() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
        }
        Some(BenchCommand::Changes(a)) => {
            let report = changes::run(a).await?;
            print!("{report}");
            if let Some(path) = &a.json {
                report.write_json(path)?;
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
