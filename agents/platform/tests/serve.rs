//! The platform agent over Zenoh, in one process on an isolated session (loopback, no scouting):
//! what a stranger, a slow or panicking driver, or a flood of lease requests can do to a rig.
//! The driver here stands for an arm: it tells the test when a motion reached it and waits for
//! the test to say how the motion ends, so "while a motion runs" is a fact, not a time.

#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use acr_net::{query, query_once, ZenohArgs};
use acr_platform::{Executed, MotionDriverError, Platform, PlatformDriver, PlatformLimits, LEASES_IN_FLIGHT};
use acr_protocol::keys;
use acr_protocol::{
    encode, AgentError, AgentErrorCode, Lease, LeaseOp, LeaseRequest, LeaseSecret, MotionCommand, MotionOutcome,
    MotionResult, PlatformState, Pose, RefusalCode, RigId, StateRequest, PROTOCOL_VERSION,
};
use zenoh::Session;

/// Long enough for any answer on a loaded 2-core machine; a test waits this long only when the
/// agent does not answer, which is a failure.
const ANSWER: Duration = Duration::from_secs(20);

/// How a motion the driver holds ends.
enum End {
    Settle,
    Panic,
}

/// A driver that says each motion it receives on `reached` and ends it as told on `ends`.
struct Gate {
    reached: tokio::sync::mpsc::UnboundedSender<()>,
    ends: mpsc::Receiver<End>,
}

impl PlatformDriver for Gate {
    fn execute(&mut self, _: &nalgebra::Isometry3<f64>) -> Result<Executed, MotionDriverError> {
        let _ = self.reached.send(());
        match self.ends.recv_timeout(ANSWER) {
            Ok(End::Settle) => Ok(Executed::default()),
            Ok(End::Panic) => panic!("the test's driver panics mid-motion"),
            Err(_) => Err(MotionDriverError::Unknown("the test never ended the motion".into())),
        }
    }
}

struct Rig {
    session: Session,
    rig: RigId,
    reached: tokio::sync::mpsc::UnboundedReceiver<()>,
    ends: mpsc::Sender<End>,
}

/// A platform agent for rig `name` behind a [`Gate`], serving on its own isolated session.
async fn start(name: &'static str) -> Rig {
    let session = ZenohArgs::isolated().open().await.unwrap();
    let rig = RigId::from_static(name);
    let (reached_tx, reached) = tokio::sync::mpsc::unbounded_channel();
    let (ends, ends_rx) = mpsc::channel();
    let platform = Platform::new(&rig, Gate { reached: reached_tx, ends: ends_rx }, PlatformLimits::default()).unwrap();
    let served = session.clone();
    tokio::spawn(async move { acr_platform::serve(&served, Arc::new(Mutex::new(platform)), |_| {}).await });
    Rig { session, rig, reached, ends }
}

impl Rig {
    async fn state(&self) -> PlatformState {
        let req = StateRequest { v: PROTOCOL_VERSION, rig: self.rig.clone() };
        query::<_, PlatformState, AgentError>(&self.session, &keys::platform_state(&self.rig), &req, ANSWER)
            .await
            .expect("state answered")
            .expect("a state")
    }

    fn lease_request(&self, op: LeaseOp, job: u64, secret: &LeaseSecret) -> LeaseRequest {
        LeaseRequest {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            op,
            job,
            holder: format!("test job {job}"),
            ttl_ms: 60_000,
            secret: secret.clone(),
        }
    }

    async fn lease(&self, req: &LeaseRequest) -> Result<Lease, AgentError> {
        query::<_, Lease, AgentError>(&self.session, &keys::platform_lease(&self.rig), req, ANSWER)
            .await
            .expect("lease answered")
    }

    /// Job `job`'s lease, its holder's token declared first.
    async fn hold(&self, job: u64) -> (Lease, zenoh::liveliness::LivelinessToken) {
        let token = self.session.liveliness().declare_token(keys::lease_token(&self.rig, job).expr()).await.unwrap();
        let lease = self.lease(&self.lease_request(LeaseOp::Acquire, job, &LeaseSecret::default())).await.unwrap();
        (lease, token)
    }

    fn command(&self, lease: &Lease, id: u64, secret: &LeaseSecret) -> MotionCommand {
        MotionCommand {
            v: PROTOCOL_VERSION,
            rig: self.rig.clone(),
            id,
            job: lease.job,
            epoch: lease.epoch,
            hand_motion: Pose::IDENTITY,
            secret: secret.clone(),
        }
    }

    /// Send `cmd` once; its answer comes from the returned task.
    fn send(&self, cmd: MotionCommand) -> tokio::task::JoinHandle<Result<MotionResult, AgentError>> {
        let (session, key) = (self.session.clone(), keys::platform_move(&self.rig));
        tokio::spawn(async move {
            query_once::<_, MotionResult, AgentError>(&session, &key, &cmd, ANSWER).await.expect("motion answered")
        })
    }
}

/// While the driver holds a motion, the agent answers state (before: not at all until the motion
/// ended, 30 s with an exec driver), and a stranger who read the holder's job from that state
/// cannot move, renew, release or re-acquire under it without the lease's secret, which no
/// state carries.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn state_is_answered_and_strangers_refused_while_a_motion_runs() {
    let mut r = start("s1").await;
    let (lease, _token) = r.hold(7).await;
    assert!(!lease.secret.is_empty(), "the acquirer is told the secret");
    let moving = r.send(r.command(&lease, 1, &lease.secret));
    r.reached.recv().await.expect("the motion reached the driver");

    let state = r.state().await;
    assert_eq!((state.motions_executed, state.lease.as_ref().map(|l| l.job)), (0, Some(7)), "mid-motion");
    let bytes = encode(&state);
    let secret = lease.secret.as_str().as_bytes();
    assert!(!bytes.windows(secret.len()).any(|w| w == secret), "the state does not carry the secret");

    // The stranger knows the job, the epoch and the last id; not the secret.
    let guessed = LeaseSecret::from_bytes([0; 16]);
    let stranger = r.send(r.command(&lease, 2, &guessed)).await.unwrap().unwrap();
    assert_eq!((stranger.outcome, stranger.refusal), (MotionOutcome::Refused, Some(RefusalCode::NotHolder)));
    for op in [LeaseOp::Renew, LeaseOp::Release, LeaseOp::Acquire] {
        for secret in [LeaseSecret::default(), guessed.clone()] {
            // A renewal or release without any secret does not even decode.
            let expected = match (op, secret.is_empty()) {
                (LeaseOp::Renew | LeaseOp::Release, true) => AgentErrorCode::Invalid,
                _ => AgentErrorCode::NotHolder,
            };
            let refused = r.lease(&r.lease_request(op, 7, &secret)).await.unwrap_err();
            assert_eq!(refused.code, expected, "{op:?} without the secret: {}", refused.message);
        }
    }
    assert!(!moving.is_finished(), "the holder's motion is still with the driver");

    r.ends.send(End::Settle).unwrap();
    assert_eq!(moving.await.unwrap().unwrap().outcome, MotionOutcome::Executed);
    let after = r.state().await;
    assert_eq!((after.motions_executed, after.last_motion), (1, 1), "only the holder's motion moved the rig");
    assert!(r.reached.try_recv().is_err(), "no stranger's motion reached the driver");
    // The holder still holds it: its secret renews it.
    assert_eq!(r.lease(&r.lease_request(LeaseOp::Renew, 7, &lease.secret)).await.unwrap().job, 7);
    r.session.close().await.unwrap();
}

/// A driver that panics mid-motion leaves the hand where nobody knows: the motion is answered
/// `unknown` (before: an untyped error, the id not spent) and nothing reaches a driver again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_driver_that_panics_mid_motion_moves_nothing_more() {
    let mut r = start("s2").await;
    let (lease, _token) = r.hold(7).await;
    let moving = r.send(r.command(&lease, 1, &lease.secret));
    r.reached.recv().await.expect("the motion reached the driver");
    r.ends.send(End::Panic).unwrap();
    let lost = moving.await.unwrap().unwrap();
    assert_eq!(lost.outcome, MotionOutcome::Unknown, "{}", lost.reason);
    assert!(lost.reason.contains("panicked"), "{}", lost.reason);

    // A new job on the same platform: refused, nothing reaches the driver.
    r.lease(&r.lease_request(LeaseOp::Release, 7, &lease.secret)).await.unwrap();
    let (next, _next_token) = r.hold(8).await;
    let refused = r.send(r.command(&next, next.last_motion + 1, &next.secret)).await.unwrap().unwrap();
    assert_eq!((refused.outcome, refused.refusal), (MotionOutcome::Refused, Some(RefusalCode::Driver)));
    assert!(refused.reason.contains("driver was lost"), "{}", refused.reason);
    assert!(r.reached.try_recv().is_err(), "nothing reached a driver after the panic");
    assert_eq!(r.state().await.motions_executed, 0);
    r.session.close().await.unwrap();
}

/// Token-less acquisitions of a free rig, many at once: at most [`LEASES_IN_FLIGHT`] wait for a
/// token, the rest are answered `busy` at once, and state is answered before any of the waiting
/// ones ends (before: each held the agent's loop for the token wait, 2 s, state behind them
/// all). When the flood is over, a holder with its token takes the lease and moves.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_tokenless_acquisitions_delays_nothing() {
    const FLOOD: u64 = 12;
    let mut r = start("s3").await;
    let lease_key = keys::platform_lease(&r.rig);
    r.state().await; // serving
    let (answers, mut answered) = tokio::sync::mpsc::unbounded_channel();
    for job in 100..100 + FLOOD {
        let (session, key, tx) = (r.session.clone(), lease_key.clone(), answers.clone());
        let req = r.lease_request(LeaseOp::Acquire, job, &LeaseSecret::default());
        tokio::spawn(async move {
            let answer = query_once::<_, Lease, AgentError>(&session, &key, &req, ANSWER).await;
            let _ = tx.send((answer.expect("acquisition answered"), Instant::now()));
        });
    }
    drop(answers);
    // State is asked once the flood is in the agent (one of it answered): before the change the
    // first answer came after the first token wait, and state after all the others.
    let first = answered.recv().await.expect("an answer");
    r.state().await;
    let state_at = Instant::now();
    let (mut busy, mut missing) = (0, 0);
    let mut tally = |(answer, at): (Result<Lease, AgentError>, Instant)| match answer.map(|l| l.job).map_err(|e| e.code)
    {
        Err(AgentErrorCode::Busy) => busy += 1,
        Err(AgentErrorCode::TokenMissing) => {
            missing += 1;
            assert!(state_at < at, "state waited for a token-less acquisition");
        }
        other => panic!("a token-less acquisition got {other:?}"),
    };
    tally(first);
    while let Some(next) = answered.recv().await {
        tally(next);
    }
    assert_eq!(busy + missing, FLOOD);
    assert!(missing <= LEASES_IN_FLIGHT as u64, "{missing} waited for a token at once");

    let (lease, _token) = r.hold(7).await;
    let moving = r.send(r.command(&lease, 1, &lease.secret));
    r.reached.recv().await.expect("the holder's motion reached the driver");
    r.ends.send(End::Settle).unwrap();
    assert_eq!(moving.await.unwrap().unwrap().outcome, MotionOutcome::Executed);
    r.session.close().await.unwrap();
}
