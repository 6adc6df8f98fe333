//! `acr replay`: publish a recording's protocol messages again on their Zenoh keys, byte for byte,
//! with the recorded timing (scaled by `--rate`), so that a monitor or a client of an estimator can
//! run against recorded data; `--info` prints what the file holds instead.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use acr_net::ZenohArgs;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use zenoh::qos::CongestionControl;

use acr_record::{self as record, Role};

/// Pause between checks for a subscriber before the replay starts.
const MATCH_POLL: Duration = Duration::from_millis(100);
/// Time left for the last messages to leave before the session closes.
const LINGER: Duration = Duration::from_millis(500);
const PROGRESS_TEMPLATE: &str = "{bar:40} {pos}/{len} messages [{elapsed}]";

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The MCAP file (from `acr record` or `--record`).
    pub file: PathBuf,
    /// Playback speed: 2 replays twice as fast, 0.5 at half speed.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Wait up to this long (seconds) for a subscriber of the recorded keys before starting.
    #[arg(long, default_value_t = 10.0)]
    pub wait: f64,
    /// Print the file's channels, schemas and message counts as JSON, and exit.
    #[arg(long)]
    pub info: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr replay`: the exit code says how it ended.
pub async fn run(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    let contents = record::read(&args.file)?;
    if let Some(reason) = &contents.truncated {
        tracing::warn!(file = %args.file.display(), reason, "the recording ends early");
    }
    if args.info {
        let info = serde_json::json!({
            "file": args.file,
            "complete": contents.truncated.is_none(),
            "truncated": contents.truncated,
            "messages": contents.messages,
            "protocol_messages": contents.protocol.len(),
            "chunks": contents.chunks,
            "channels": contents.channels,
        });
        println!("{}", serde_json::to_string_pretty(&info)?);
        return Ok(ExitCode::SUCCESS);
    }
    if !(args.rate.is_finite() && args.rate > 0.0) {
        anyhow::bail!("--rate must be a positive number, not {}", args.rate);
    }
    let wait = Duration::try_from_secs_f64(args.wait).map_err(|e| anyhow::anyhow!("--wait {}: {e}", args.wait))?;
    // What agents said; requests (commands to a live rig) and error replies stay in the file.
    let messages: Vec<_> =
        contents.protocol.iter().filter(|m| matches!(m.role, Role::Publication | Role::Reply)).collect();
    let Some(first) = messages.first() else {
        anyhow::bail!("{} holds no protocol messages to replay", args.file.display());
    };
    let t0 = first.log_time;

    let session = args.zenoh.open().await?;
    let mut publishers = HashMap::new();
    for m in &messages {
        if !publishers.contains_key(m.key.as_str()) {
            let publisher = session
                .declare_publisher(m.key.clone())
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(|e| anyhow::anyhow!("publisher on {}: {e}", m.key))?;
            publishers.insert(m.key.as_str(), publisher);
        }
    }
    let deadline = Instant::now() + wait;
    loop {
        let mut matched = false;
        for publisher in publishers.values() {
            matched |= publisher.matching_status().await.map_err(|e| anyhow::anyhow!("{e}"))?.matching();
        }
        if matched {
            break;
        }
        if Instant::now() >= deadline {
            tracing::warn!("no subscriber of the recorded keys after {wait:?}; replaying anyway");
            break;
        }
        tokio::time::sleep(MATCH_POLL).await;
    }

    let bar = ProgressBar::new(messages.len() as u64);
    bar.set_style(ProgressStyle::with_template(PROGRESS_TEMPLATE)?);
    let start = tokio::time::Instant::now();
    for m in &messages {
        let offset = Duration::from_nanos(m.log_time.saturating_sub(t0)).div_f64(args.rate);
        tokio::time::sleep_until(start + offset).await;
        if let Some(publisher) = publishers.get(m.key.as_str()) {
            publisher.put(m.bytes.clone()).await.map_err(|e| anyhow::anyhow!("publish on {}: {e}", m.key))?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    tokio::time::sleep(LINGER).await;
    for (_, publisher) in publishers {
        publisher.undeclare().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    println!(
        "replayed {} messages from {} in {:.1} s",
        messages.len(),
        args.file.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
