//! The lab: simulated relocalization episodes in one process (`acr demo`, the strategy suite) on a
//! session of its own with an estimator agent in it; each episode gets a fresh sim rig, captures a
//! reference, moves the rig away by a [`Perturbation`] and relocalizes. [`local_rig::LocalRig`] is
//! the same rig and estimator with no transport at all.

pub mod local_rig;

use std::path::Path;

use acr_estimator::agent::AgentConfig;
use acr_estimator::Pipeline;
use acr_jobs::{capture_frame, relocalize, send_motion, JobSettings, JobSpec, Outcome, Timeouts, Watch};
use acr_net::ZenohArgs;
use acr_platform::PlatformLimits;
use acr_protocol::{MotionOutcome, RigId};
use acr_sim::RigConfig;
use clap::Args;
use nalgebra::Isometry3;
use zenoh::Session;

/// The hand motion that takes the rig away from the reference pose.
#[derive(Args, Debug, Clone, serde::Deserialize)]
pub struct Perturbation {
    /// Perturbation: rotation angle (degrees) about --axis ...
    #[arg(long, default_value_t = 12.0, allow_hyphen_values = true)]
    pub rotate_deg: f64,
    // No doc comment: clap would show it in --help.
    #[allow(missing_docs)]
    #[arg(long, value_parser = acr_net::parse_list::<3>, default_value = "1,2,0", allow_hyphen_values = true)]
    pub axis: [f64; 3],
    /// ... and translation "x,y,z" in millimetres, both in the hand frame.
    #[arg(long, value_parser = acr_net::parse_list::<3>, default_value = "80,-40,60", allow_hyphen_values = true)]
    pub translate_mm: [f64; 3],
}

impl Perturbation {
    /// The hand motion `before_from_after`.
    pub fn hand_motion(&self) -> Result<Isometry3<f64>, acr_jobs::HandMotionError> {
        acr_jobs::hand_motion(self.rotate_deg, self.axis, self.translate_mm)
    }
}

/// A session with an estimator agent running in it; agents stop when it is dropped.
pub struct Lab {
    /// The lab's session: its episodes' rigs, its estimator and their jobs are on it.
    pub session: Session,
    estimator: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl Lab {
    /// A lab whose estimator runs the default pipeline.
    pub async fn start() -> anyhow::Result<Lab> {
        Self::start_with(Vec::new(), Pipeline::default()).await
    }

    /// A lab whose estimator runs `pipeline` (profile, guided matching).
    pub async fn with_pipeline(pipeline: Pipeline) -> anyhow::Result<Lab> {
        Self::start_with(Vec::new(), pipeline).await
    }

    /// A lab whose session also connects to `endpoints` (a router, e.g. the ROS 2 system's, for
    /// `acr demo --ros2`); otherwise as isolated as [`Lab::start`]: loopback, no scouting.
    pub async fn start_connected(endpoints: Vec<String>) -> anyhow::Result<Lab> {
        Self::start_with(endpoints, Pipeline::default()).await
    }

    async fn start_with(endpoints: Vec<String>, pipeline: Pipeline) -> anyhow::Result<Lab> {
        let session = ZenohArgs { connect: endpoints, ..ZenohArgs::isolated() }.open().await?;
        let s = session.clone();
        let config = AgentConfig { pipeline, ..AgentConfig::default() };
        let estimator = tokio::spawn(async move { acr_estimator::agent::serve(&s, config).await });
        Ok(Lab { session, estimator })
    }

    /// One episode on a fresh sim rig: reference, perturbation, relocalization.
    pub async fn episode(&self, rig: &RigId, config: RigConfig, plan: &EpisodePlan<'_>) -> anyhow::Result<Outcome> {
        let session = self.session.clone();
        let id = rig.clone();
        let sim =
            tokio::spawn(
                async move { acr_sim::agent::serve_rig(&session, &id, config, PlatformLimits::default()).await },
            );
        let outcome = run_episode(&self.session, rig, plan).await;
        // Wait until the rig's services are really gone, so the next episode cannot meet them.
        sim.abort();
        let _ = sim.await;
        outcome
    }

    /// Stop the estimator and close the session.
    pub async fn close(self) -> anyhow::Result<()> {
        self.estimator.abort();
        self.session.close().await.map_err(|e| anyhow::anyhow!("{e}"))
    }
}

/// What one episode does once its rig is up.
pub struct EpisodePlan<'a> {
    /// How the rig is moved away from the reference.
    pub perturbation: &'a Perturbation,
    /// How the job runs.
    pub job: &'a JobSettings,
    /// Where to save the reference image (and its intrinsics beside it), if anywhere.
    pub reference_out: Option<&'a Path>,
    /// How the job is watched.
    pub watch: &'a Watch,
    /// Told once the rig has moved away, before the job starts (`acr demo` says so).
    pub moved: Option<&'a (dyn Fn(&Perturbation) + Sync)>,
}

async fn run_episode(session: &Session, rig: &RigId, plan: &EpisodePlan<'_>) -> anyhow::Result<Outcome> {
    let EpisodePlan { perturbation: p, job, reference_out, watch, moved: on_moved } = *plan;
    let timeouts = Timeouts::default();
    let reference = capture_frame(session, rig, false, &timeouts).await?;
    if let Some(path) = reference_out {
        acr_jobs::write_reference(path, &reference.rgb, &reference.intrinsics)?;
    }
    let moved = send_motion(session, rig, &p.hand_motion()?, &timeouts).await?;
    if moved.outcome == MotionOutcome::Refused {
        anyhow::bail!("the perturbation was refused: {}", moved.reason);
    }
    if let Some(on_moved) = on_moved {
        on_moved(p);
    }
    let spec = JobSpec {
        rig: rig.clone(),
        job: acr_protocol::random_id(),
        reference: reference.rgb,
        intrinsics: reference.intrinsics,
        settings: job.clone(),
    };
    relocalize(session, spec, watch).await
}
