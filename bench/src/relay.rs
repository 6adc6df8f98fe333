//! An impairment relay on loopback, standing in for netem (which the kernels here lack): every
//! byte is delayed by a delay plus up to a jitter (order kept), paced to a bandwidth, and held
//! while the link is cut. Tests and `acr bench soak` put it between agents and the router.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// What the relay does to the traffic.
#[derive(Clone, Copy, Debug)]
pub struct Impairment {
    /// Added to every chunk of traffic, each way.
    pub delay: Duration,
    /// Up to this much more, at random.
    pub jitter: Duration,
    /// Bandwidth, each way.
    pub bytes_per_s: f64,
}

impl Impairment {
    /// No delay, no jitter, no bandwidth limit to speak of: a link that can only be cut.
    pub const NONE: Impairment = Impairment { delay: Duration::ZERO, jitter: Duration::ZERO, bytes_per_s: 1e12 };
}

/// A relay from `127.0.0.1:listen` to `127.0.0.1:target`, running on the current tokio runtime
/// until dropped.
pub struct Relay {
    cut: Arc<AtomicBool>,
    accept: tokio::task::JoinHandle<()>,
}

impl Relay {
    /// Listen on `listen_port` and relay each connection to `target_port`, impaired by `imp`.
    pub async fn start(listen_port: u16, target_port: u16, imp: Impairment) -> std::io::Result<Relay> {
        let cut = Arc::new(AtomicBool::new(false));
        let listener = tokio::net::TcpListener::bind(("127.0.0.1", listen_port)).await?;
        let c = cut.clone();
        let accept = tokio::spawn(async move {
            while let Ok((inbound, _)) = listener.accept().await {
                let Ok(outbound) = tokio::net::TcpStream::connect(("127.0.0.1", target_port)).await else { continue };
                let (ri, wi) = inbound.into_split();
                let (ro, wo) = outbound.into_split();
                tokio::spawn(pump(ri, wo, imp, c.clone()));
                tokio::spawn(pump(ro, wi, imp, c.clone()));
            }
        });
        Ok(Relay { cut, accept })
    }

    /// Hold (true) or release (false) all traffic, as a cable pulled and plugged back.
    pub fn cut(&self, on: bool) {
        self.cut.store(on, Ordering::SeqCst);
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.accept.abort();
    }
}

/// One direction: read, stamp, release in order after the delay, paced to the bandwidth.
async fn pump(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    imp: Impairment,
    cut: Arc<AtomicBool>,
) {
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(tokio::time::Instant, Vec<u8>)>();
    let writer = tokio::spawn(async move {
        // A small deterministic jitter sequence keeps runs repeatable.
        let mut state: u64 = 0x9e3779b97f4a7c15;
        let mut last_release = tokio::time::Instant::now();
        while let Some((stamp, chunk)) = rx.recv().await {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let jitter = imp.jitter.mul_f64((state >> 11) as f64 / (1u64 << 53) as f64);
            let release = (stamp + imp.delay + jitter).max(last_release);
            tokio::time::sleep_until(release).await;
            while cut.load(Ordering::SeqCst) {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            if to.write_all(&chunk).await.is_err() {
                return;
            }
            let pace = Duration::from_secs_f64(chunk.len() as f64 / imp.bytes_per_s);
            last_release = tokio::time::Instant::now() + pace;
        }
    });
    let mut buf = vec![0u8; 64 * 1024];
    while let Ok(n) = from.read(&mut buf).await {
        if n == 0 || tx.send((tokio::time::Instant::now(), buf[..n].to_vec())).is_err() {
            break;
        }
    }
    drop(tx);
    let _ = writer.await;
}
