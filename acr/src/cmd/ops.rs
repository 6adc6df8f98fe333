//! `acr ops secure`: write a secure deployment (CA, identities, router ACL, agent configs);
//! `acr ops rig-config`: print the example rig configuration.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Subcommand};

use acr_ops::secure::{generate, Auth, Plan};
use acr_protocol::RigId;

#[derive(Args, Debug)]
pub struct OpsArgs {
    #[command(subcommand)]
    pub command: OpsCommand,
}

#[derive(Subcommand, Debug)]
pub enum OpsCommand {
    /// Write a deployment with TLS, an identity per agent and default-deny access control.
    Secure(SecureArgs),
    /// Print an example rig configuration (every field, its default and meaning) to start a
    /// `--rig-config` file from: `acr ops rig-config > rig.toml`.
    RigConfig,
}

#[derive(Args, Debug)]
pub struct SecureArgs {
    /// The rigs, comma-separated (each gets camera, platform, sim and controller identities).
    #[arg(long, value_delimiter = ',', required = true)]
    pub rigs: Vec<RigId>,
    /// An empty or new folder to write into.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value = "mtls")]
    pub auth: Auth,
    /// A name or address the agents reach the router at (repeatable; the first one is used in
    /// the agents' configurations, all go into the router's certificate).
    #[arg(long = "router-host", default_value = "127.0.0.1")]
    pub router_hosts: Vec<String>,
    #[arg(long, default_value_t = 7447)]
    pub port: u16,
    /// The address zenohd listens on (default: the first router host if it is an address).
    #[arg(long)]
    pub listen: Option<String>,
    /// Where the files will be installed on the machines (default: --out, made absolute).
    #[arg(long)]
    pub install_dir: Option<PathBuf>,
    /// Validity of every certificate, days.
    #[arg(long, default_value_t = 825)]
    pub days: u32,
}

/// Run `acr ops`: the exit code says how it ended.
pub fn run(args: &OpsArgs) -> anyhow::Result<ExitCode> {
    let s = match &args.command {
        OpsCommand::Secure(s) => s,
        OpsCommand::RigConfig => {
            print!("{}", acr_ops::rig_config::EXAMPLE);
            return Ok(ExitCode::SUCCESS);
        }
    };
    let listen = match &s.listen {
        Some(l) => l.clone(),
        None => match s.router_hosts[0].parse::<std::net::IpAddr>() {
            Ok(a) => a.to_string(),
            Err(_) => anyhow::bail!(
                "--router-host {:?} is a name: give the address to listen on with --listen",
                s.router_hosts[0]
            ),
        },
    };
    std::fs::create_dir_all(&s.out)?;
    let install_dir = match &s.install_dir {
        Some(d) => d.clone(),
        None => std::fs::canonicalize(&s.out)?,
    };
    let plan = Plan {
        rigs: s.rigs.clone(),
        auth: s.auth,
        router_hosts: s.router_hosts.clone(),
        port: s.port,
        listen,
        install_dir,
        days: s.days,
    };
    let written = generate(&plan, &s.out)?;
    println!("wrote {} files into {} ({:?} authentication):", written.len(), s.out.display(), s.auth);
    for f in &written {
        println!("  {}", f.display());
    }
    println!(
        "router: zenohd -c {}/router.json5; each agent: acr ... -c {}/IDENTITY.json5",
        plan.install_dir.display(),
        plan.install_dir.display()
    );
    Ok(ExitCode::SUCCESS)
}
