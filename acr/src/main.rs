//! `acr`: one command line for every agent and tool. Parsing and logging here; each subcommand
//! lives in `cmd/` as `Args` + `run`.

mod cmd;
mod rig_io;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = cmd::Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_env("ACR_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,acr=info,acr_sim=info,acr_estimator=info,acr_controller=info,acr_platform=info,acr_camera=info"));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    match cmd::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("acr: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
