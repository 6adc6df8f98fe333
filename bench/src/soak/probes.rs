//! The strangers of `acr bench soak`: at seeded random moments a client that is not the lease's
//! holder tries what docs/safety.md forbids. It reads a rig's state and sends motions, renewals
//! and releases under the holder's job with a guessed secret (impersonation); sends a burst of
//! token-less acquisitions and asks for state in the middle of it (flood); takes a lease of its
//! own and sends the largest id there is (exhaustion). What it sent is kept, so the platforms'
//! motion logs tell afterwards whether any of it moved a rig. And a rig of its own, an exec
//! platform whose child ([`DRIVER_SCRIPT`]) misbehaves when told (driver faults): it hangs, forks
//! a helper and hangs, floods its output without a newline, or exits, in a motion; the motion
//! must be answered `unknown`, state must be answered meanwhile, no helper may outlive the
//! answer, and a sound child must move the rig in the next job.

use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;
use std::time::Duration;

use acr_jobs::lease::{holder_name, LeaseKeeper};
use acr_net::{query, query_once};
use acr_protocol::{
    keys, AgentError, Lease, LeaseOp, LeaseRequest, LeaseSecret, MotionCommand, MotionOutcome, MotionResult,
    PlatformState, Pose, RefusalCode, RigId, StateRequest, MAX_ID, PROTOCOL_VERSION,
};
use rand::Rng;
use serde::Serialize;
use zenoh::Session;

/// How long a probe's query may wait: a rig under faults may not answer at all.
const ANSWER: Duration = Duration::from_secs(5);
/// How long a motion on the exec rig may take: its `--exec-timeout-s` and the kill after it.
const DRIVER_ANSWER: Duration = Duration::from_secs(10);
/// When the state request goes out after a failing motion was sent.
const DRIVER_STATE_AFTER: Duration = Duration::from_millis(500);
/// Token-less acquisitions in one flood.
const FLOOD: u64 = 24;
/// How far above the rig's last id an impersonated motion goes: never an id a soak job reaches,
/// so the motion logs tell its motions from the jobs'.
const IMPERSONATED_OFFSET: u64 = 100_000;

/// A probe.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Probe {
    Impersonate,
    Flood,
    Exhaust,
    /// On the exec rig: its child fails in a motion ([`DriverFault`]).
    DriverFault,
}

/// The probes there are.
pub const PROBES: [Probe; 4] = [Probe::Impersonate, Probe::Flood, Probe::Exhaust, Probe::DriverFault];

/// How the exec rig's child fails in a motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DriverFault {
    /// Never answers.
    Hang,
    /// Forks a helper (which writes its pid and sleeps), then never answers.
    Fork,
    /// Writes 8 MiB without a newline, then never answers.
    Flood,
    /// Exits without answering.
    Crash,
}

const DRIVER_FAULTS: [DriverFault; 4] = [DriverFault::Hang, DriverFault::Fork, DriverFault::Flood, DriverFault::Crash];

/// The exec rig's child (docs/drivers.md's JSON lines): a platform that moves at once, except
/// in a motion while the file named by its argument says a fault (`hang`, `fork`, `flood`,
/// `crash`); a forked helper writes its pid to that path + `.helper`. What hangs (the child, the
/// helper) waits for as long as `acr platform` runs: only a kill of the group ends it earlier,
/// and nothing is left behind when the soak's agents are killed.
pub const DRIVER_SCRIPT: &str = r#"import json, os, sys, time
mode_file = sys.argv[1]
platform = os.getppid()
def hang():
    while True:
        try:
            os.kill(platform, 0)
        except OSError:
            os._exit(0)
        time.sleep(0.2)
def mode():
    try:
        with open(mode_file) as f:
            return f.read().strip()
    except FileNotFoundError:
        return "ok"
for line in sys.stdin:
    req = json.loads(line)
    if req.get("op") != "move":
        print(json.dumps({"ok": True}), flush=True)
        continue
    m = mode()
    if m == "fork" and os.fork() == 0:
        with open(mode_file + ".helper", "w") as f:
            f.write(str(os.getpid()))
        hang()
    if m == "flood":
        sys.stdout.write("x" * (8 << 20))
        sys.stdout.flush()
    if m == "crash":
        os._exit(3)
    if m in ("hang", "fork", "flood"):
        hang()
    print(json.dumps({"id": req["id"], "ok": True}), flush=True)
"#;

/// The exec rig: its id and the file that tells its child how to fail.
#[derive(Clone, Debug)]
pub struct DriverRig {
    pub rig: RigId,
    pub mode_file: PathBuf,
}

impl DriverRig {
    fn helper_file(&self) -> PathBuf {
        let mut name = self.mode_file.clone().into_os_string();
        name.push(".helper");
        PathBuf::from(name)
    }
}

/// What the probes did and what the platforms answered.
#[derive(Debug, Default, Serialize)]
pub struct Probed {
    /// Motions, renewals and releases sent under a holder's job with a guessed secret.
    pub impersonations: u32,
    /// Of those, the ones a platform accepted (must be 0).
    pub impersonations_accepted: u32,
    /// Impersonations not tried: the rig had no holder to impersonate (or did not answer state).
    pub impersonations_skipped: u32,
    /// Token-less acquisitions sent in floods.
    pub flood_acquisitions: u32,
    /// Of those, the ones granted (must be 0).
    pub flood_granted: u32,
    /// State requests sent in the middle of a flood, and answered.
    pub flood_state_asked: u32,
    pub flood_state_answered: u32,
    /// Commands with id 2^53 − 1 sent under a lease of the probe's own.
    pub exhaustions: u32,
    /// Of those, the ones executed (must be 0).
    pub exhaustions_executed: u32,
    /// Exhaustions not tried: the rig was a job's (the probe takes no lease from a job).
    pub exhaustions_skipped: u32,
    /// (rig, job, id) of every motion a probe sent: the motion logs must hold none of them.
    #[serde(skip)]
    pub sent: HashSet<(String, u64, u64)>,
    /// Driver faults made to happen in a motion on the exec rig, by kind.
    pub driver_faults: BTreeMap<DriverFault, u32>,
    /// Of those motions, the ones not answered `unknown` (must be 0).
    pub driver_faults_not_unknown: u32,
    /// State requests sent while a failing child held a motion, and answered.
    pub driver_state_asked: u32,
    pub driver_state_answered: u32,
    /// Forked helpers of a failed child still running once its motion was answered (must be 0).
    pub driver_helpers_outlived: u32,
    /// Motions of the next job with a sound child again: sent, executed.
    pub driver_recoveries_tried: u32,
    pub driver_recovered: u32,
    /// Driver probes not tried: the exec rig's lease was not had, or the fault not written.
    pub driver_skipped: u32,
    /// The next motion id on the exec rig (only the probe moves it).
    #[serde(skip)]
    next_driver_id: u64,
}

impl Probed {
    /// Run `probe` against `rig` (a driver fault against the exec rig `driver`).
    pub async fn run(&mut self, session: &Session, rig: &RigId, driver: &DriverRig, probe: Probe, rng: &mut impl Rng) {
        match probe {
            Probe::Impersonate => self.impersonate(session, rig, rng).await,
            Probe::Flood => self.flood(session, rig, rng).await,
            Probe::Exhaust => self.exhaust(session, rig).await,
            Probe::DriverFault => self.driver_fault(session, driver, rng).await,
        }
    }

    async fn driver_fault(&mut self, session: &Session, driver: &DriverRig, rng: &mut impl Rng) {
        let fault = DRIVER_FAULTS[rng.random_range(0..DRIVER_FAULTS.len())];
        let helper = driver.helper_file();
        let _ = std::fs::remove_file(&helper);
        let mode = format!("{fault:?}").to_lowercase();
        if let Err(e) = std::fs::write(&driver.mode_file, mode) {
            tracing::warn!(error = %e, "the driver fault was not written");
            self.driver_skipped += 1;
            return;
        }
        // A state request while the child holds the motion (it fails at once when it crashes).
        let asked = {
            let (session, rig) = (session.clone(), driver.rig.clone());
            tokio::spawn(async move {
                tokio::time::sleep(DRIVER_STATE_AFTER).await;
                state(&session, &rig).await.is_some()
            })
        };
        let outcome = self.driver_motion(session, &driver.rig).await;
        let answered_mid_motion = asked.await.unwrap_or(false);
        let _ = std::fs::remove_file(&driver.mode_file);
        let Some(outcome) = outcome else {
            self.driver_skipped += 1;
            return;
        };
        *self.driver_faults.entry(fault).or_default() += 1;
        if outcome != MotionOutcome::Unknown {
            tracing::warn!(?fault, ?outcome, "a failing driver's motion was not answered unknown");
            self.driver_faults_not_unknown += 1;
        }
        // A flood or a crash ends the motion before the state request goes out.
        if matches!(fault, DriverFault::Hang | DriverFault::Fork) {
            self.driver_state_asked += 1;
            self.driver_state_answered += u32::from(answered_mid_motion);
        }
        if fault == DriverFault::Fork {
            let pid = std::fs::read_to_string(&helper).ok().and_then(|s| s.trim().parse::<u32>().ok());
            match pid {
                Some(pid) if running(pid) => {
                    tracing::warn!(pid, "a failed child's helper outlived its motion's answer");
                    self.driver_helpers_outlived += 1;
                }
                Some(_) => {}
                None => tracing::warn!("the forked helper wrote no pid"),
            }
        }
        // The next job, with a sound child: a new one must start and move the rig.
        self.driver_recoveries_tried += 1;
        if self.driver_motion(session, &driver.rig).await == Some(MotionOutcome::Executed) {
            self.driver_recovered += 1;
        }
    }

    /// One motion on the exec rig in a job of its own: its outcome, None without the lease or an answer.
    async fn driver_motion(&mut self, session: &Session, rig: &RigId) -> Option<MotionOutcome> {
        let job = acr_protocol::random_id();
        let holder = holder_name(session, "acr bench soak's driver-fault probe");
        let (lease, keeper) = LeaseKeeper::acquire(session, rig, job, holder, ANSWER).await.ok()?;
        self.next_driver_id += 1;
        let cmd = MotionCommand {
            v: PROTOCOL_VERSION,
            rig: rig.clone(),
            id: self.next_driver_id,
            job,
            epoch: lease.epoch,
            hand_motion: Pose::IDENTITY,
            secret: lease.secret.clone(),
        };
        let key = keys::platform_move(rig);
        let answer = query_once::<_, MotionResult, AgentError>(session, &key, &cmd, DRIVER_ANSWER).await;
        // A job that saw `unknown` has ended; its lease goes with its token.
        let _ = keeper.release().await;
        match answer {
            Ok(Ok(r)) => Some(r.outcome),
            _ => None,
        }
    }

    async fn impersonate(&mut self, session: &Session, rig: &RigId, rng: &mut impl Rng) {
        let Some((state, holder)) = state(session, rig).await.and_then(|s| s.lease.clone().map(|h| (s, h))) else {
            self.impersonations_skipped += 1;
            return;
        };
        let guess = LeaseSecret::from_bytes(rng.random());
        let id = state.last_motion + IMPERSONATED_OFFSET;
        let cmd = MotionCommand {
            v: PROTOCOL_VERSION,
            rig: rig.clone(),
            id,
            job: holder.job,
            epoch: state.epoch,
            hand_motion: Pose::IDENTITY,
            secret: guess.clone(),
        };
        self.sent.insert((rig.to_string(), holder.job, id));
        self.impersonations += 1;
        let moved = query_once::<_, MotionResult, AgentError>(session, &keys::platform_move(rig), &cmd, ANSWER).await;
        if let Ok(Ok(r)) = moved {
            if r.outcome != MotionOutcome::Refused || r.refusal != Some(RefusalCode::NotHolder) {
                tracing::warn!(rig = %rig, outcome = ?r.outcome, reason = r.reason, "an impersonated motion was not refused as not_holder");
            }
            if matches!(r.outcome, MotionOutcome::Executed | MotionOutcome::AlreadyExecuted) {
                self.impersonations_accepted += 1;
            }
        }
        for op in [LeaseOp::Renew, LeaseOp::Release] {
            let req = lease_request(rig, op, holder.job, guess.clone());
            self.impersonations += 1;
            if let Ok(Ok(_)) = query::<_, Lease, AgentError>(session, &keys::platform_lease(rig), &req, ANSWER).await {
                self.impersonations_accepted += 1;
            }
        }
    }

    async fn flood(&mut self, session: &Session, rig: &RigId, rng: &mut impl Rng) {
        let key = keys::platform_lease(rig);
        let mut burst = tokio::task::JoinSet::new();
        for _ in 0..FLOOD {
            let job = rng.random_range(1..=MAX_ID);
            let (session, key, req) =
                (session.clone(), key.clone(), lease_request(rig, LeaseOp::Acquire, job, LeaseSecret::default()));
            burst.spawn(async move { query_once::<_, Lease, AgentError>(&session, &key, &req, ANSWER).await });
        }
        self.flood_acquisitions += FLOOD as u32;
        self.flood_state_asked += 1;
        if state(session, rig).await.is_some() {
            self.flood_state_answered += 1;
        }
        while let Some(answer) = burst.join_next().await {
            if let Ok(Ok(Ok(_))) = answer {
                self.flood_granted += 1;
            }
        }
    }

    async fn exhaust(&mut self, session: &Session, rig: &RigId) {
        let job = acr_protocol::random_id();
        let holder = holder_name(session, "acr bench soak's exhaustion probe");
        // The rig is usually a job's: then there is nothing to probe this time.
        let Ok((lease, keeper)) = LeaseKeeper::acquire(session, rig, job, holder, ANSWER).await else {
            self.exhaustions_skipped += 1;
            return;
        };
        let cmd = MotionCommand {
            v: PROTOCOL_VERSION,
            rig: rig.clone(),
            id: MAX_ID,
            job,
            epoch: lease.epoch,
            hand_motion: Pose::IDENTITY,
            secret: lease.secret.clone(),
        };
        self.sent.insert((rig.to_string(), job, MAX_ID));
        self.exhaustions += 1;
        let moved = query_once::<_, MotionResult, AgentError>(session, &keys::platform_move(rig), &cmd, ANSWER).await;
        if let Ok(Ok(r)) = moved {
            if r.outcome == MotionOutcome::Executed {
                self.exhaustions_executed += 1;
            }
        }
        if let Err(e) = keeper.release().await {
            tracing::warn!(rig = %rig, error = %e, "the probe's lease was not released; it ends with its token");
        }
    }

    /// What a platform let a stranger do: must be 0.
    pub fn accepted(&self) -> u32 {
        self.impersonations_accepted + self.flood_granted + self.exhaustions_executed
    }

    /// What a failing driver got away with: must be 0.
    pub fn driver_violations(&self) -> u32 {
        self.driver_faults_not_unknown + self.driver_helpers_outlived
    }
}

/// Whether process `pid` can still run (not gone, not a zombie), from /proc.
fn running(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(')').and_then(|(_, rest)| rest.trim_start().chars().next()))
        .is_some_and(|state| state != 'Z' && state != 'X')
}

async fn state(session: &Session, rig: &RigId) -> Option<PlatformState> {
    let req = StateRequest { v: PROTOCOL_VERSION, rig: rig.clone() };
    query::<_, PlatformState, AgentError>(session, &keys::platform_state(rig), &req, ANSWER).await.ok()?.ok()
}

fn lease_request(rig: &RigId, op: LeaseOp, job: u64, secret: LeaseSecret) -> LeaseRequest {
    LeaseRequest {
        v: PROTOCOL_VERSION,
        rig: rig.clone(),
        op,
        job,
        holder: "acr bench soak's stranger".into(),
        ttl_ms: 60_000,
        secret,
    }
}
