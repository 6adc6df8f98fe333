//! The impairment relay of `acr_bench` (delay, jitter, a bandwidth limit, a cut cable) between a test's processes.

/// The impairment relay (`acr_bench::relay`) on a runtime of its own, for tests outside tokio.
pub struct Relay {
    relay: Option<acr_bench::relay::Relay>,
    runtime: Option<tokio::runtime::Runtime>,
}

pub use acr_bench::relay::Impairment;

impl Relay {
    pub fn start(listen_port: u16, target_port: u16, imp: Impairment) -> Relay {
        let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
        let relay =
            runtime.block_on(acr_bench::relay::Relay::start(listen_port, target_port, imp)).expect("relay bind");
        Relay { relay: Some(relay), runtime: Some(runtime) }
    }

    /// Hold (true) or release (false) all traffic, as a cable pulled and plugged back.
    pub fn cut(&self, on: bool) {
        if let Some(r) = &self.relay {
            r.cut(on);
        }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        if let (Some(rt), Some(relay)) = (self.runtime.take(), self.relay.take()) {
            let _guard = rt.enter();
            drop(relay);
            rt.shutdown_background();
        }
    }
}
