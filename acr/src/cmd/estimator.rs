//! `acr estimator`: the estimator agent, serving every rig until Ctrl-C.

use std::process::ExitCode;

use acr_estimator::agent::{serve, AgentConfig};
use acr_estimator::screen::Budget;
use acr_estimator::{GuidedConfig, Pipeline, Profile};
use acr_net::ZenohArgs;
use acr_protocol::AgentId;
use clap::Args;

#[derive(Args, Debug)]
pub struct EstimatorArgs {
    /// Liveliness id of this estimator (several may serve the same keys).
    #[arg(long, default_value = "e1")]
    pub id: AgentId,
    /// Worker threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    pub workers: usize,
    /// Requests allowed to wait; one more is answered Busy.
    #[arg(long, default_value_t = AgentConfig::default().queue)]
    pub queue: usize,
    /// References kept in the feature cache.
    #[arg(long, default_value_t = AgentConfig::default().cache_capacity)]
    pub cache: usize,
    /// Threads of OpenCV's parallel loops inside each request (default: OpenCV's, one per core).
    /// 1 gives the most requests per second when several rigs share this estimator
    /// (docs/bench.md, `acr bench rigs`); the default gives one rig the shortest iterations.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub opencv_threads: Option<u32>,
    /// Estimator settings: default (SIFT), low-texture, fast (ORB) or auto (default, then
    /// low-texture for a frame where it finds too little).
    #[arg(long, default_value_t = Profile::Auto)]
    pub profile: Profile,
    /// Ignore requests' predictions: every frame takes the full path (the pipeline before guided
    /// matching, for comparisons).
    #[arg(long)]
    pub no_guided: bool,
    /// Most pixels in one image (frame or reference); a larger one is refused as frame_too_large.
    #[arg(long, default_value_t = Budget::default().max_pixels)]
    pub max_pixels: u64,
    /// Most MiB of requests waiting in the queue; one more is answered busy.
    #[arg(long, default_value_t = (Budget::default().max_queued_bytes >> 20) as u64 + 1)]
    pub max_queued_mib: u64,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Run `acr estimator`: the exit code says how it ended.
pub async fn run(args: &EstimatorArgs) -> anyhow::Result<ExitCode> {
    let config = AgentConfig {
        id: args.id.clone(),
        workers: args.workers,
        queue: args.queue,
        cache_capacity: args.cache,
        opencv_threads: args.opencv_threads.map(|n| n as usize),
        budget: Budget {
            max_pixels: args.max_pixels,
            max_queued_bytes: usize::try_from(args.max_queued_mib << 20).unwrap_or(usize::MAX),
        },
        pipeline: Pipeline {
            profile: args.profile,
            guided: GuidedConfig { enabled: !args.no_guided, ..GuidedConfig::default() },
        },
    };
    let session = args.zenoh.open().await?;
    super::serve_until_signal(session.clone(), serve(&session, config)).await
}
