//! `acr record`: subscribe to every key of some rigs and write what they publish (frames,
//! platform states, controller statuses) to an MCAP file until Ctrl-C or SIGTERM, which close it
//! cleanly; see `record` for the file's layout.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use acr_net::ZenohArgs;
use acr_protocol::keys::{self, Key};
use clap::Args;

use acr_protocol::RigId;
use acr_record::{publication_type, Role};

#[derive(Args, Debug)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Rigs to record (repeatable, or comma-separated).
    #[arg(long = "rig", required = true, value_delimiter = ',')]
    pub rigs: Vec<RigId>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr record`: the exit code says how it ended.
pub async fn run(args: &RecordArgs) -> anyhow::Result<ExitCode> {
    let patterns: Vec<String> = args.rigs.iter().map(keys::rig_pattern).collect();
    let recording = super::relocalize::start_recording(&args.out)?;
    let session = args.zenoh.open().await?;
    let mut subscribers = Vec::new();
    for pattern in &patterns {
        let recorder = recording.recorder();
        let subscriber = session
            .declare_subscriber(pattern)
            .callback(move |sample| {
                let expr = sample.key_expr().as_str();
                match Key::parse(expr).ok().as_ref().and_then(publication_type) {
                    Some(type_name) => recorder.raw(
                        expr.to_string(),
                        Role::Publication,
                        type_name,
                        sample.payload().to_bytes().into_owned(),
                    ),
                    None => tracing::debug!(key = expr, "not a publication of the protocol; not recorded"),
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {pattern}: {e}"))?;
        subscribers.push(subscriber);
    }
    println!("recording {} to {} (Ctrl-C to stop)", patterns.join(" "), args.out.display());
    std::io::stdout().flush()?;
    acr_net::shutdown_signal().await;
    for subscriber in subscribers {
        subscriber.undeclare().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let stats = recording.finish()?;
    println!("{}: {stats}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
