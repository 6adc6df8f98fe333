//! Two things live here. The lab ([`lab`]): simulated relocalization episodes in one process, on a
//! session of its own with an estimator agent, behind `acr demo` and the strategy benchmarks; and
//! [`lab::local_rig::LocalRig`], the same rig and estimator with no transport. And the benchmarks
//! of `acr bench`, each a module with its `Args` and a `run`: the strategy suite ([`suite`]), what
//! the transport costs ([`overhead`], against the local rig), how one estimator serves many rigs
//! ([`rigs`]), motion safety under faults ([`soak`]), agents' memory while clients come and go ([`memory`]), what ROS 2 topics add to a frame
//! ([`ros2_latency`]), change detection after relocalization ([`changes`]); with their tools:
//! [`procs`] owns the child processes of the distributed ones, [`relay`] impairs their links.
//! Benchmarks return their reports (tables are `Display`); the command line prints them.
//! What each measures and the figures measured: docs/bench.md.

// The lab.
pub mod lab;

// The benchmarks.
pub mod changes;
pub mod memory;
pub mod overhead;
pub mod rigs;
pub mod ros2_latency;
pub mod soak;
pub mod suite;

// The benchmarks' tools.
pub mod procs;
pub mod relay;

/// Median of `v` (NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Cores this process may use.
pub fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}
