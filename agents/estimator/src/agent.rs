//! The estimator agent: serves reference registration (`estimator/reference/{hash}`) and
//! estimates (`estimator/estimate`, [`crate::pipeline::estimate`]: guided when the request has a
//! prediction, the profile's settings otherwise) for every rig, on a pool of worker threads sized
//! to the cores behind a bounded queue. A full queue answers `Busy` at once; an unknown reference
//! answers `UnknownReference` (after a restart) so the controller registers again.

use acr_protocol::sync::lock;
use std::sync::atomic::{AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};

use acr_net::request;
use acr_protocol::{
    encode, keys, AgentId, EstimateError, EstimateErrorCode, EstimateRequest, EstimatorStatus, EstimatorStatusRequest,
    Message, ReferenceRegistered, ReferenceRegistration, PROTOCOL_VERSION,
};
use serde::{Deserialize, Serialize};
use tracing::{info, warn};
use zenoh::query::Query;
use zenoh::Wait;

use crate::pipeline::estimate;
use crate::screen::{self, Budget};
use crate::{Pipeline, Reference, ReferenceCache};

/// Agent settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentConfig {
    /// Liveliness id (`acr/v1/alive/estimator/{id}`).
    pub id: AgentId,
    /// Worker threads; 0 means one per core.
    pub workers: usize,
    /// Requests waiting beyond those being worked on; one more is answered `Busy`.
    pub queue: usize,
    /// References kept (LRU).
    pub cache_capacity: usize,
    /// Threads of OpenCV's own parallel loops (process-wide). `None` keeps OpenCV's default, one
    /// per core inside every request: the lowest latency for one rig, but one request then keeps
    /// more than one core busy and more workers add less throughput. `Some(1)` runs each request
    /// on its own worker's thread: the most requests per second when several rigs share it
    /// (docs/bench.md, `acr bench rigs`).
    pub opencv_threads: Option<usize>,
    /// How much it takes on: pixels per image, bytes waiting in the queue.
    #[serde(default)]
    pub budget: Budget,
    /// Profile and guided matching (`--profile`, `--no-guided`).
    pub pipeline: Pipeline,
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            id: AgentId::from_static("e1"),
            workers: 0,
            queue: 8,
            cache_capacity: 64,
            opencv_threads: None,
            budget: Budget::default(),
            pipeline: Pipeline::default(),
        }
    }
}

enum Job {
    Register(Query, ReferenceRegistration),
    Estimate(Query, EstimateRequest),
}

/// A job with the bytes its request took, for the queue's byte budget.
struct Queued {
    job: Job,
    bytes: usize,
}

/// What the estimator is doing, for `estimator/status`.
#[derive(Default)]
struct Load {
    queued: AtomicU32,
    queued_bytes: AtomicUsize,
    working: AtomicU32,
    answered: AtomicU64,
}

/// Serve until the session closes.
pub async fn serve(session: &zenoh::Session, config: AgentConfig) -> anyhow::Result<()> {
    config.pipeline.validate().map_err(|e| anyhow::anyhow!("estimator config: {e}"))?;
    let workers = match config.workers {
        0 => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        n => n,
    };
    if let Some(n) = config.opencv_threads {
        anyhow::ensure!(n > 0, "opencv threads must be at least 1");
        opencv::core::set_num_threads(i32::try_from(n)?)?;
    }
    let cache = Arc::new(ReferenceCache::new(config.cache_capacity));
    let estimator = Arc::new(config.pipeline.clone());
    let (tx, rx) = sync_channel::<Queued>(config.queue);
    let rx = Arc::new(Mutex::new(rx));
    let load = Arc::new(Load::default());
    let handles: Vec<_> = (0..workers)
        .map(|i| {
            let (rx, cache, estimator, load) = (rx.clone(), cache.clone(), estimator.clone(), load.clone());
            std::thread::Builder::new()
                .name(format!("estimator-{i}"))
                .spawn(move || worker(&rx, &cache, &estimator, &load))
        })
        .collect::<Result<_, _>>()?;

    let reference_keys = format!("{}/estimator/reference/*", keys::ROOT);
    let estimate_key_parsed = keys::estimator_estimate();
    let estimate_key = estimate_key_parsed.expr();
    let references = session.declare_queryable(&reference_keys).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let estimates = session.declare_queryable(&estimate_key).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let statuses =
        session.declare_queryable(keys::estimator_status().expr()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let _token = acr_net::declare_alive(session, acr_protocol::keys::AgentRole::Estimator, &config.id).await?;
    let opencv_threads = opencv::core::get_num_threads()?;
    let (profile, guided) = (config.pipeline.profile, config.pipeline.guided.enabled);
    info!(id = %config.id, workers, queue = config.queue, opencv_threads, %profile, guided, "estimator serving");
    loop {
        let job = tokio::select! {
            q = references.recv_async() => match q {
                Ok(q) => screened(q, |q| screen::registration(q, &config.budget).map(|(r, n)| (Job::Register(q.clone(), r), n))),
                Err(_) => break,
            },
            q = estimates.recv_async() => match q {
                Ok(q) => screened(q, |q| {
                    screen::estimate(q, &estimate_key_parsed, &config.budget).map(|(r, n)| (Job::Estimate(q.clone(), r), n))
                }),
                Err(_) => break,
            },
            q = statuses.recv_async() => match q {
                Ok(q) => {
                    answer_status(&q, &config, workers, &cache, &load);
                    None
                }
                Err(_) => break,
            },
        };
        if let Some(job) = job {
            submit(&tx, job, &load, config.budget.max_queued_bytes);
        }
    }
    drop(tx);
    for h in handles {
        let _ = h.join();
    }
    Ok(())
}

/// The job a query asks for, or nothing when `screen` refused it (and said why).
fn screened(query: Query, screen: impl FnOnce(&Query) -> Result<(Job, usize), EstimateError>) -> Option<Queued> {
    match screen(&query) {
        Ok((job, bytes)) => Some(Queued { job, bytes }),
        Err(e) => {
            warn!(key = %query.key_expr(), code = e.code.as_str(), error = %e.message, "refused");
            reply_err(&query, &e);
            None
        }
    }
}

fn answer_status(query: &Query, config: &AgentConfig, workers: usize, cache: &ReferenceCache, load: &Load) {
    if let Err(e) = request::<EstimatorStatusRequest>(query) {
        reply_err(query, &screen::refusal("EstimatorStatusRequest", &e));
        return;
    }
    let count = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
    let status = EstimatorStatus {
        v: PROTOCOL_VERSION,
        id: config.id.clone(),
        workers: count(workers),
        queue_capacity: count(config.queue),
        queued: load.queued.load(Ordering::Relaxed),
        working: load.working.load(Ordering::Relaxed),
        references: count(cache.len()),
        answered: load.answered.load(Ordering::Relaxed),
    };
    reply_ok(query, &status);
}

fn submit(tx: &SyncSender<Queued>, queued: Queued, load: &Load, max_bytes: usize) {
    let refuse = |queued: &Queued, why: &str| {
        let query = match &queued.job {
            Job::Register(q, _) | Job::Estimate(q, _) => q,
        };
        reply_err(query, &EstimateError::new(EstimateErrorCode::Busy, format!("estimator {why}; retry later")));
    };
    // Counted before it is sent, so that a worker taking it at once never counts below zero.
    let bytes = queued.bytes;
    let before = load.queued_bytes.fetch_add(bytes, Ordering::Relaxed);
    if before > 0 && before + bytes > max_bytes {
        load.queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
        return refuse(&queued, "queue holds its budget of bytes");
    }
    load.queued.fetch_add(1, Ordering::Relaxed);
    match tx.try_send(queued) {
        Ok(()) => {}
        Err(TrySendError::Full(queued) | TrySendError::Disconnected(queued)) => {
            load.queued.fetch_sub(1, Ordering::Relaxed);
            load.queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
            refuse(&queued, "queue is full");
        }
    }
}

fn worker(rx: &Mutex<Receiver<Queued>>, cache: &ReferenceCache, pipeline: &Pipeline, load: &Load) {
    loop {
        let Queued { job, bytes } = match lock(rx).recv() {
            Ok(queued) => queued,
            Err(_) => return,
        };
        load.queued.fetch_sub(1, Ordering::Relaxed);
        load.queued_bytes.fetch_sub(bytes, Ordering::Relaxed);
        load.working.fetch_add(1, Ordering::Relaxed);
        work(job, cache, pipeline);
        load.working.fetch_sub(1, Ordering::Relaxed);
        load.answered.fetch_add(1, Ordering::Relaxed);
    }
}

fn work(job: Job, cache: &ReferenceCache, pipeline: &Pipeline) {
    match job {
        Job::Register(query, reg) => {
            let answer = match cache.get(&reg.hash) {
                Some(r) => Ok(r),
                None => Reference::register(pipeline, &reg.intrinsics, &reg.image).map(|(r, _)| {
                    let r = Arc::new(r);
                    cache.insert(r.clone());
                    r
                }),
            };
            match answer {
                Ok(r) => {
                    info!(hash = %reg.hash, features = r.keypoints, "reference registered");
                    let msg = ReferenceRegistered { v: PROTOCOL_VERSION, hash: reg.hash, features: r.keypoints as u32 };
                    reply_ok(&query, &msg);
                }
                Err(e) => reply_err(&query, &e),
            }
        }
        Job::Estimate(query, req) => {
            let answer = match cache.get(&req.reference) {
                Some(reference) => estimate(pipeline, &reference, &req.frame, req.method, req.prediction.as_ref()),
                None => Err(EstimateError::new(
                    EstimateErrorCode::UnknownReference,
                    format!("reference {} is not registered here; register it again", req.reference),
                )),
            };
            match answer {
                Ok(e) => reply_ok(&query, &e),
                Err(e) => reply_err(&query, &e),
            }
        }
    }
}

fn reply_ok<M: Message>(query: &Query, msg: &M) {
    if let Err(e) = query.reply(query.key_expr().clone(), encode(msg)).wait() {
        warn!(key = %query.key_expr(), error = %e, "reply failed");
    }
}

fn reply_err(query: &Query, err: &EstimateError) {
    if let Err(e) = query.reply_err(encode(err)).wait() {
        warn!(key = %query.key_expr(), error = %e, "error reply failed");
    }
}
