//! Zenoh plumbing shared by every agent and tool: the common command-line arguments, opening a
//! session with deliberate defaults (and refusing one that would expose the platform), typed
//! queries with timeouts, typed replies, feeds, liveliness, and the shutdown signal.
//!
//! Defaults chosen against Zenoh's traps: peers listen on loopback only (not every interface)
//! unless `-l` says otherwise; multicast scouting stays on the loopback interface; a query with no
//! queryable yet (declarations still propagating after start) is retried until its deadline.

mod alive;
mod args;
mod feed;
mod query;
pub mod survey;

pub use alive::{
    any_alive, declare_alive, declare_sole, is_alive, token_alive, token_appears, LivelinessQueryError, SoleError,
    TokenError, DUPLICATE_WAIT,
};
pub use args::{
    check_exposure, is_loopback_endpoint, Exposure, SessionError, SharedMemory, ZenohArgs, ZenohMessage,
    DEFAULT_LISTEN, DEFAULT_MAX_MESSAGE_MIB, DEFAULT_ROUTER_WAIT_S,
};
pub use feed::{publish, Feed, PublishError};
pub use query::{
    accept, query, query_all, query_once, reply, reply_err, request, QueryError, ReplyError, MAX_SMALL_REQUEST_BYTES,
};

/// Why a list given to [`parse_list`] is not `N` numbers.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
pub enum ListError {
    /// An item is not a number.
    #[error("{item:?}: {error}")]
    NotANumber {
        /// The item as given.
        item: String,
        /// Why it is not a number.
        error: std::num::ParseFloatError,
    },
    /// Not as many numbers as expected.
    #[error("expected {expected} comma-separated numbers, got {got}")]
    Count {
        /// How many were expected.
        expected: usize,
        /// How many were given.
        got: usize,
    },
}

/// Parse "a,b,c" into `N` numbers (a clap value parser for vectors, poses and lists).
pub fn parse_list<const N: usize>(s: &str) -> Result<[f64; N], ListError> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|error| ListError::NotANumber { item: x.to_string(), error }))
        .collect::<Result<_, _>>()?;
    v.try_into().map_err(|v: Vec<f64>| ListError::Count { expected: N, got: v.len() })
}

/// Wait for Ctrl-C or SIGTERM. If the SIGTERM handler cannot be installed, Ctrl-C alone.
pub async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(mut term) => {
            tokio::select! {
                _ = ctrl_c => {},
                _ = term.recv() => {},
            }
        }
        Err(e) => {
            tracing::warn!(error = %e, "no SIGTERM handler; stopping on Ctrl-C only");
            let _ = ctrl_c.await;
        }
    }
}
