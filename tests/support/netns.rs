//! Network namespaces for tests across real links: router, rig and workstation hosts.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::describe;

/// A network of namespaces built by ops/netns/netns.sh (router, rig and workstation hosts with
/// veth links), removed on drop. Needs root, as CI has.
pub struct Netns {
    pub prefix: String,
}

fn netns_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../ops/netns/netns.sh")
}

impl Netns {
    pub fn up() -> Netns {
        let prefix = format!("a{}", std::process::id() % 10_000_000);
        let out = Command::new("bash").arg(netns_script()).args(["up", &prefix]).output().expect("run netns.sh");
        assert!(out.status.success(), "netns.sh up (needs root): {}", describe(&out));
        Netns { prefix }
    }

    /// A command run inside host `host` (router, rig or ws).
    pub fn command(&self, host: &str, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &format!("{}-{host}", self.prefix)]).arg(program);
        c
    }

    /// Take the rig's link down (true) or up (false).
    pub fn cut(&self, on: bool) {
        let out = Command::new("bash")
            .arg(netns_script())
            .args(["cut", &self.prefix, if on { "on" } else { "off" }])
            .output()
            .expect("run netns.sh");
        assert!(out.status.success(), "netns.sh cut: {}", describe(&out));
    }

    /// Wait until `host` can open a TCP connection to addr:port.
    pub fn wait_for(&self, host: &str, addr: &str, port: u16) {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let probe = self
                .command(host, Path::new("bash"))
                .args(["-c", &format!("exec 3<>/dev/tcp/{addr}/{port}")])
                .stderr(Stdio::null())
                .status()
                .expect("probe");
            if probe.success() {
                return;
            }
            assert!(Instant::now() < deadline, "{addr}:{port} not reachable from {host} within 20 s");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("bash").arg(netns_script()).args(["down", &self.prefix]).output();
    }
}
