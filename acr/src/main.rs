//! `acr`: one command line for every agent and tool. Parsing and logging here; each subcommand
//! lives in `cmd/` as `Args` + `run`, over the libraries that do the work.

mod cmd;

use clap::Parser;

const AGENT_LOG: &str =
    "warn,acr=info,acr_sim=info,acr_estimator=info,acr_platform=info,acr_camera=info,acr_controller=info,acr_jobs=info";

fn main() -> std::process::ExitCode {
    // A subcommand of the full build asked of the edge build: say why it is missing.
    if let Some(why) = std::env::args().skip(1).find(|a| !a.starts_with('-')).and_then(|a| cmd::absent_here(&a)) {
        eprintln!("acr: error: {why}");
        return std::process::ExitCode::from(2);
    }
    let cli = cmd::Cli::parse();
    // Agents log their work; tools print their results and log only warnings unless ACR_LOG says.
    let default = if cli.command.is_agent() { AGENT_LOG } else { "warn" };
    let filter = tracing_subscriber::EnvFilter::try_from_env("ACR_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    match cmd::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("acr: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
