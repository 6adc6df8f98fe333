//! Who is on the network (`acr status`): every acr agent's liveliness token, then one query each
//! where there is something to ask: a platform's state, a running job's status, every
//! estimator's load.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use acr_protocol::keys::{self, AgentId, AgentRole, Key};
use acr_protocol::{
    AgentError, ControllerStatus, EstimateError, EstimatorStatus, EstimatorStatusRequest, PlatformState, RigId,
    StateRequest, PROTOCOL_VERSION,
};
use thiserror::Error;
use tracing::Instrument;
use zenoh::Session;

use crate::{query, query_all, LivelinessQueryError, QueryError};

/// Why a rig's platform state could not be had.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum StateUnknown {
    /// The platform answered with an error.
    #[error("{0}")]
    Refused(AgentError),
    /// No usable answer (none in time, or one that could not be decoded): the query's error.
    #[error("{0}")]
    Unanswered(String),
}

/// What one rig's agents say.
#[derive(Clone, Debug, Default)]
pub struct RigSurvey {
    /// The roles alive for this rig (sim, camera, platform, controller).
    pub roles: BTreeSet<AgentRole>,
    /// The platform's state, or why it could not be had.
    pub platform: Option<Result<PlatformState, StateUnknown>>,
    /// The running job's latest status; `None` with a controller alive means no job is running.
    pub job: Option<ControllerStatus>,
}

/// The network as the survey saw it.
#[derive(Clone, Debug, Default)]
pub struct Survey {
    /// Every rig with at least one agent alive.
    pub rigs: BTreeMap<RigId, RigSurvey>,
    /// Every estimator alive, with its load when it answered.
    pub estimators: BTreeMap<AgentId, Option<EstimatorStatus>>,
}

/// Survey the network, waiting at most `timeout` for each round of answers.
pub async fn survey(session: &Session, timeout: Duration) -> Result<Survey, LivelinessQueryError> {
    let mut out = Survey::default();
    let pattern = keys::alive_pattern();
    let tokens = session
        .liveliness()
        .get(&pattern)
        .timeout(timeout)
        .await
        .map_err(|e| LivelinessQueryError { pattern: pattern.clone(), message: e.to_string() })?;
    while let Ok(reply) = tokens.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        match Key::parse(sample.key_expr().as_str()) {
            Ok(Key::Alive { role: AgentRole::Estimator, id }) => {
                out.estimators.insert(id, None);
            }
            Ok(Key::Alive { role, id }) => match RigId::new(id.as_str()) {
                Ok(rig) => {
                    out.rigs.entry(rig).or_default().roles.insert(role);
                }
                Err(e) => tracing::debug!(error = %e, "a rig agent's token with no rig id"),
            },
            _ => tracing::debug!(key = %sample.key_expr(), "not an acr liveliness token"),
        }
    }
    for (rig, found) in &mut out.rigs {
        ask_rig(session, rig, found, timeout).instrument(tracing::debug_span!("survey", rig = %rig)).await;
    }
    if !out.estimators.is_empty() {
        let request = EstimatorStatusRequest { v: PROTOCOL_VERSION };
        let answers =
            query_all::<_, EstimatorStatus, EstimateError>(session, &keys::estimator_status(), &request, timeout, None)
                .await;
        for status in answers.into_iter().flatten().flatten() {
            out.estimators.insert(status.id.clone(), Some(status));
        }
    }
    Ok(out)
}

/// Ask the agents of `rig` found alive what there is to ask: the platform's state, the job's status.
async fn ask_rig(session: &Session, rig: &RigId, found: &mut RigSurvey, timeout: Duration) {
    let state = StateRequest { v: PROTOCOL_VERSION, rig: rig.clone() };
    if found.roles.contains(&AgentRole::Platform) || found.roles.contains(&AgentRole::Sim) {
        let answer = query::<_, PlatformState, AgentError>(session, &keys::platform_state(rig), &state, timeout).await;
        found.platform = Some(match answer {
            Ok(Ok(s)) => Ok(s),
            Ok(Err(e)) => Err(StateUnknown::Refused(e)),
            Err(e) => Err(StateUnknown::Unanswered(e.to_string())),
        });
    }
    if found.roles.contains(&AgentRole::Controller) {
        let key = keys::controller_status(rig);
        match query::<_, ControllerStatus, AgentError>(session, &key, &state, timeout).await {
            Ok(Ok(status)) => found.job = Some(status),
            Ok(Err(_)) | Err(QueryError::NoReply { .. }) => {}
            Err(e) => tracing::debug!(error = %e, "controller status"),
        }
    }
}
