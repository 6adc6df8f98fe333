#![allow(dead_code)] // each test binary uses a different part of the support code
//! Test support: `acr` child processes that are killed when dropped, free loopback ports, and
//! commands run with a deadline.
#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

mod client;
mod netns;
mod python;
mod relay;

// Unused in some test binaries, as above: each uses a different part of the support code.
#[allow(unused_imports)]
pub use client::{command, Client};
#[allow(unused_imports)]
pub use netns::Netns;
#[allow(unused_imports)]
pub use python::{python_mcap, ros_python, ros_script};
#[allow(unused_imports)]
pub use relay::{Impairment, Relay};

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A rig id the test writes as a literal (a bad literal fails the test at once).
pub fn rig_id(s: &str) -> acr_protocol::RigId {
    acr_protocol::RigId::new(s).unwrap()
}

pub fn acr() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_acr"));
    c.env("ACR_LOG", "warn");
    c
}

/// A loopback port that was free a moment ago.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The Zenoh arguments of a process that connects to `port` on loopback.
pub fn connect(port: u16) -> Vec<String> {
    vec!["-e".into(), format!("tcp/127.0.0.1:{port}"), "--no-multicast-scouting".into()]
}

/// The Zenoh arguments of an agent that other processes connect to directly (no router), on
/// loopback `port`.
pub fn listen(port: u16) -> Vec<String> {
    vec!["-l".into(), format!("tcp/127.0.0.1:{port}"), "--no-multicast-scouting".into()]
}

/// The shared-memory files process `pid` has mapped (`acr_bench::procs::shm_files`).
pub fn shm_mappings(pid: u32) -> std::collections::BTreeSet<String> {
    acr_bench::procs::shm_files(pid).expect("/proc maps of a running agent")
}

/// A background agent, killed (and reaped) on drop.
pub struct Agent(Child);

impl Agent {
    pub fn start(args: &[String]) -> Agent {
        let child = acr().args(args).stdout(Stdio::null()).stderr(Stdio::inherit()).spawn().expect("spawn acr");
        Agent(child)
    }
}

impl Agent {
    /// Its process id (for /proc).
    pub fn pid(&self) -> u32 {
        self.0.id()
    }

    /// Kill it now (SIGKILL), as a crash would.
    pub fn kill(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Start `acr args` with its output captured.
pub fn spawn(args: &[String]) -> Child {
    acr().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn acr")
}

/// Wait for `child` to finish, killing it (and failing) after `limit`.
pub fn finish(mut child: Child, limit: Duration) -> Output {
    let deadline = Instant::now() + limit;
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!("a command did not finish within {limit:?}\n{}", describe(&out));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Run `acr args` to completion, killing it after `limit`.
pub fn run(args: &[String], limit: Duration) -> Output {
    finish(spawn(args), limit)
}

pub fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// A fresh scratch folder under the target dir, removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }

    pub fn path(&self, name: &str) -> String {
        self.0.join(name).to_string_lossy().into_owned()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn json(path: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))).unwrap()
}

pub fn describe(out: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The Zenoh router binary: `$CARGO_HOME/bin/zenohd` as `ops/setup.sh --tests` installs it, else
/// `zenohd` on PATH. Its absence fails the test that needs it.
pub fn zenohd() -> PathBuf {
    let home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cargo")))
        .expect("CARGO_HOME or HOME");
    let installed = home.join("bin/zenohd");
    if installed.exists() {
        return installed;
    }
    let on_path =
        std::env::var_os("PATH").and_then(|p| std::env::split_paths(&p).map(|d| d.join("zenohd")).find(|f| f.exists()));
    on_path.expect("zenohd not found: run `ops/setup.sh --tests` (installs zenohd 1.10.2)")
}

/// A `zenohd` on 127.0.0.1:`port` (multicast scouting off, or as its configuration says), killed
/// on drop; returns once it accepts connections.
pub struct Router(Child);

impl Router {
    pub fn start(port: u16) -> Router {
        Router::with_args(&["-l", &format!("tcp/127.0.0.1:{port}"), "--no-multicast-scouting"], port)
    }

    /// `zenohd -c CONFIG` whose configuration listens on 127.0.0.1:`port` (any protocol over TCP).
    pub fn with_config(config: &Path, port: u16) -> Router {
        Router::with_args(&["-c", config.to_str().expect("utf-8 path")], port)
    }

    fn with_args(args: &[&str], port: u16) -> Router {
        let child = Command::new(zenohd())
            .args(args)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn zenohd");
        let router = Router(child);
        wait_listening(port, "zenohd");
        router
    }
}

impl Drop for Router {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Wait (at most 20 s) until `what` accepts TCP connections on 127.0.0.1:`port`.
pub fn wait_listening(port: u16, what: &str) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "{what} did not listen on {port} within 20 s");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The Zenoh arguments of a client of the router on `port`.
pub fn client_of(port: u16) -> Vec<String> {
    vec!["-m".into(), "client".into(), "-e".into(), format!("tcp/127.0.0.1:{port}"), "--no-multicast-scouting".into()]
}

/// A background `acr` whose stdout is read line by line; killed (and reaped) on drop.
pub struct Watched {
    child: Child,
    /// Each line with the time it was read.
    lines: std::sync::mpsc::Receiver<(Instant, String)>,
}

impl Watched {
    /// Its stdout is watched.
    pub fn start(args: &[String]) -> Watched {
        let mut child = acr().args(args).stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().expect("spawn acr");
        let stdout = child.stdout.take().expect("piped stdout");
        Watched::reading(child, stdout)
    }

    /// `command` (any program, e.g. `acr` inside a network namespace), its stdout watched.
    pub fn spawn(mut command: Command) -> Watched {
        let mut child = command.stdout(Stdio::piped()).spawn().expect("spawn");
        let stdout = child.stdout.take().expect("piped stdout");
        Watched::reading(child, stdout)
    }

    /// Its stderr (an agent's log, at level info) is watched; stdout is dropped.
    pub fn start_log(args: &[String]) -> Watched {
        Watched::start_filtered(args, "info")
    }

    /// As [`Watched::start_log`], logging as `filter` says (an `ACR_LOG` filter, e.g.
    /// `warn,acr_camera=debug`).
    pub fn start_filtered(args: &[String], filter: &str) -> Watched {
        let mut child = acr()
            .env("ACR_LOG", filter)
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn acr");
        let stderr = child.stderr.take().expect("piped stderr");
        Watched::reading(child, stderr)
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        self.child.try_wait().expect("wait").is_none()
    }

    fn reading(child: Child, stdout: impl std::io::Read + Send + 'static) -> Watched {
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send((Instant::now(), line)).is_err() {
                    break;
                }
            }
        });
        Watched { child, lines }
    }

    /// Wait for a line of stdout containing `needle`.
    pub fn wait_for(&self, needle: &str, limit: Duration) -> String {
        let deadline = Instant::now() + limit;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok((_, line)) if line.contains(needle) => return line,
                Ok(_) => {}
                Err(e) => panic!("no line with {needle:?} within {limit:?}: {e}"),
            }
        }
    }

    /// Send a signal by name (`INT`, `TERM`, `KILL`).
    pub fn signal(&self, name: &str) {
        let status =
            Command::new("kill").args([format!("-{name}"), self.child.id().to_string()]).status().expect("kill");
        assert!(status.success(), "kill -{name} failed");
    }

    /// Wait for the process to exit, at most `limit`; the rest of its stdout comes back.
    pub fn wait(&mut self, limit: Duration) -> (std::process::ExitStatus, Vec<String>) {
        let (status, lines) = self.wait_timed(limit);
        (status, lines.into_iter().map(|(_, l)| l).collect())
    }

    /// [`Watched::wait`], each line with the time it was read.
    pub fn wait_timed(&mut self, limit: Duration) -> (std::process::ExitStatus, Vec<(Instant, String)>) {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(status) = self.child.try_wait().expect("wait") {
                std::thread::sleep(Duration::from_millis(100));
                return (status, self.lines.try_iter().collect());
            }
            assert!(Instant::now() < deadline, "acr did not exit within {limit:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Watched {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A child process killed and reaped on drop.
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
