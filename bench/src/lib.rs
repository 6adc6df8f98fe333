//! Benchmarks and the lab they run in: simulated episodes in one process ([`lab`], also behind
//! `acr demo`), the strategy suite ([`suite`]), what the transport costs ([`overhead`], against
//! [`local_rig::LocalRig`], the same rig and estimator with no transport) and how one estimator
//! serves many rigs ([`rigs`]), motion safety under faults ([`soak`]), what ROS 2 topics add to a
//! frame ([`ros2_latency`]), change detection after relocalization ([`changes`]); [`procs`] owns the child processes of the distributed ones.
//! What each measures and the figures measured: docs/bench.md.

pub mod changes;
pub mod lab;
pub mod local_rig;
pub mod overhead;
pub mod procs;
pub mod relay;
pub mod rigs;
pub mod ros2_latency;
pub mod soak;
pub mod suite;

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
