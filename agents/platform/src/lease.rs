//! Who may move the rig: one job at a time holds the platform's lease, and only its acquirer
//! knows the lease's secret ([`LeaseSecret`], drawn from the operating system at each grant,
//! answered to the acquirer alone): every motion, renewal, release and repeated acquisition
//! carries it. A lease ends when its job releases it, when its holder's liveliness token goes
//! away, or when it expires (no renewal and no motion for its time to live). Pure: the caller
//! gives the instant and what it knows of the token.

use std::time::{Duration, Instant};

use acr_protocol::{AgentError, AgentErrorCode, LeaseHolder, LeaseOp, LeaseRequest, LeaseSecret};

/// The lease as the platform holds it.
#[derive(Clone, Debug, PartialEq)]
pub struct Held {
    /// The job holding it.
    pub job: u64,
    /// Who runs the job, as it said.
    pub holder: String,
    /// How long it lasts without a motion or a renewal.
    pub ttl: Duration,
    /// When it ends unless renewed.
    pub expires_at: Instant,
    /// What proves a request comes from the acquirer.
    pub secret: LeaseSecret,
}

/// The rig's lease, if anyone holds it.
#[derive(Debug, Default)]
pub struct LeaseBook {
    held: Option<Held>,
}

/// A fresh secret: 16 bytes from the operating system's generator.
fn draw_secret() -> Result<LeaseSecret, AgentError> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes).map_err(|e| {
        AgentError::new(AgentErrorCode::Internal, format!("no random bytes for the lease's secret: {e}"))
    })?;
    Ok(LeaseSecret::from_bytes(bytes))
}

impl LeaseBook {
    /// The lease in force at `now`: none once it has expired.
    pub fn current(&self, now: Instant) -> Option<&Held> {
        self.held.as_ref().filter(|h| now < h.expires_at)
    }

    /// Who holds it now, for [`acr_protocol::PlatformState::lease`] (never its secret).
    pub fn holder(&self, now: Instant) -> Option<LeaseHolder> {
        self.current(now).map(|h| LeaseHolder { job: h.job, holder: h.holder.clone() })
    }

    /// What `req` needs before it can be decided at `now`: whether the holder's liveliness token
    /// must be seen (a new acquisition), or its refusal at once (the rig held by another job), so
    /// that nobody is kept waiting for a token that would not change the answer.
    pub fn needs_token(&self, req: &LeaseRequest, now: Instant) -> Result<bool, AgentError> {
        match (req.op, self.current(now)) {
            (LeaseOp::Acquire, Some(h)) if h.job != req.job => Err(busy(h, now)),
            (LeaseOp::Acquire, None) => Ok(true),
            _ => Ok(false),
        }
    }

    /// Apply `req` at `now`; `token_alive` says whether the holder's liveliness token is there
    /// (checked by the caller before a new acquisition). The lease after it, or why not.
    pub fn apply(&mut self, req: &LeaseRequest, now: Instant, token_alive: bool) -> Result<Option<Held>, AgentError> {
        let ttl = Duration::from_millis(req.ttl_ms);
        match (req.op, self.current(now).cloned()) {
            (LeaseOp::Acquire, Some(h)) if h.job != req.job => Err(busy(&h, now)),
            (_, Some(h)) if h.job == req.job && !h.secret.matches(&req.secret) => Err(AgentError::new(
                AgentErrorCode::NotHolder,
                format!(
                    "job {}'s lease is held, and this request does not carry its secret: only its acquirer may \
                     renew, release or ask for it again",
                    req.job
                ),
            )),
            (LeaseOp::Acquire, Some(mut h)) => {
                h.ttl = ttl;
                h.expires_at = now + ttl;
                self.held = Some(h.clone());
                Ok(Some(h))
            }
            (LeaseOp::Acquire, None) if !token_alive => Err(AgentError::new(
                AgentErrorCode::TokenMissing,
                format!(
                    "job {}: no liveliness token of the holder on its exact key; declare it before asking for the lease",
                    req.job
                ),
            )),
            (LeaseOp::Acquire, None) => {
                let held = Held { job: req.job, holder: req.holder.clone(), ttl, expires_at: now + ttl, secret: draw_secret()? };
                self.held = Some(held.clone());
                Ok(Some(held))
            }
            (LeaseOp::Renew, Some(mut h)) if h.job == req.job => {
                h.ttl = ttl;
                h.expires_at = now + ttl;
                self.held = Some(h.clone());
                Ok(Some(h))
            }
            (LeaseOp::Release, Some(h)) if h.job == req.job => {
                self.held = None;
                Ok(None)
            }
            (LeaseOp::Renew | LeaseOp::Release, Some(h)) => Err(AgentError::new(
                AgentErrorCode::NotHolder,
                format!("job {} does not hold the lease: {} holds it for job {}", req.job, h.holder, h.job),
            )),
            (LeaseOp::Renew | LeaseOp::Release, None) => Err(AgentError::new(
                AgentErrorCode::NotHolder,
                format!("job {} does not hold the lease: nobody does (it ended or expired)", req.job),
            )),
        }
    }

    /// The holder's token of `job` went away: its lease ends now.
    pub fn token_gone(&mut self, job: u64) -> bool {
        if self.held.as_ref().is_some_and(|h| h.job == job) {
            self.held = None;
            return true;
        }
        false
    }

    /// A motion under `job` at `now` keeps the lease alive for another time to live.
    pub fn touch(&mut self, job: u64, now: Instant) {
        if let Some(h) = self.held.as_mut().filter(|h| h.job == job) {
            h.expires_at = now + h.ttl;
        }
    }
}

fn busy(h: &Held, now: Instant) -> AgentError {
    let left = h.expires_at.saturating_duration_since(now).as_secs_f64();
    AgentError::new(
        AgentErrorCode::RigBusy,
        format!("the rig is held by {} for job {} (expires in {left:.1} s unless renewed)", h.holder, h.job),
    )
}
