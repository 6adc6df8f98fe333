//! The processes of a distributed benchmark: a `zenohd` on loopback and `acr` agents as its
//! clients (this same binary), owned by a guard that kills and reaps them all when dropped: on
//! success, on an error, on a panic, and on Ctrl-C or SIGTERM (see [`interruptible`]).

use std::future::Future;
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use acr_net::{SharedMemory, ZenohArgs};
use acr_protocol::keys::AgentRole;
use acr_protocol::AgentId;
use anyhow::Context;
use zenoh::Session;

/// How long a spawned router or agent may take to come up.
pub const START_LIMIT: Duration = Duration::from_secs(30);
const POLL: Duration = Duration::from_millis(50);
/// Children log only warnings, so that the benchmark's table stays readable.
const CHILD_LOG: &str = "warn";

/// Run a benchmark; Ctrl-C or SIGTERM drops it (and with it its [`Children`]) and fails.
pub async fn interruptible<T>(bench: impl Future<Output = anyhow::Result<T>>) -> anyhow::Result<T> {
    tokio::select! {
        r = bench => r,
        _ = acr_net::shutdown_signal() => anyhow::bail!("interrupted; child processes stopped"),
    }
}

/// Named child processes, killed and reaped on drop.
#[derive(Default)]
pub struct Children(Vec<(String, Child)>);

impl Children {
    fn spawn(&mut self, name: &str, mut command: Command, stderr: Stdio) -> anyhow::Result<()> {
        let child = command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .with_context(|| format!("starting {name}"))?;
        self.0.push((name.to_string(), child));
        Ok(())
    }

    /// Start this binary as `acr ARGS` plus the client arguments of `router`.
    pub fn acr(&mut self, name: &str, args: &[String], router: &Router) -> anyhow::Result<()> {
        self.spawn(name, acr_command(args, router)?, Stdio::inherit())
    }

    /// As [`Children::acr`], its standard error appended to `log`.
    pub fn acr_logged(&mut self, name: &str, args: &[String], router: &Router, log: &Path) -> anyhow::Result<()> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .with_context(|| format!("opening {}", log.display()))?;
        self.spawn(name, acr_command(args, router)?, Stdio::from(file))
    }

    /// Stop one child by name.
    pub fn stop(&mut self, name: &str) {
        if let Some(i) = self.0.iter().position(|(n, _)| n == name) {
            let (_, mut child) = self.0.remove(i);
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// The process id of the child `name`.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, c)| c.id())
    }

    /// Fail if any child has exited (it was meant to serve until stopped).
    pub fn check(&mut self) -> anyhow::Result<()> {
        for (name, child) in &mut self.0 {
            if let Some(status) = child.try_wait()? {
                anyhow::bail!("{name} exited early ({status})");
            }
        }
        Ok(())
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            let _ = child.kill();
        }
        for (_, child) in &mut self.0 {
            let _ = child.wait();
        }
    }
}

/// `acr ARGS` (this binary) as a client of `router`: the client arguments go before a `--`
/// (what follows it is an exec driver's command, not acr's).
fn acr_command(args: &[String], router: &Router) -> anyhow::Result<Command> {
    let mut command = Command::new(std::env::current_exe().context("locating the acr binary")?);
    let at = args.iter().position(|a| a == "--").unwrap_or(args.len());
    command.args(&args[..at]).args(router.client_args()).args(&args[at..]).env("ACR_LOG", CHILD_LOG);
    Ok(command)
}

/// Run `acr ARGS` (this binary) as a client of `router` to its end, its standard error appended
/// to `log`; killed after `limit` (an error). Blocks: call it from `spawn_blocking`.
pub fn run_acr(args: &[String], router: &Router, log: &Path, limit: Duration) -> anyhow::Result<ExitStatus> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("opening {}", log.display()))?;
    let mut child = acr_command(args, router)?
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(file))
        .spawn()
        .with_context(|| format!("starting acr {}", args.join(" ")))?;
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            anyhow::bail!("acr {} did not finish within {limit:?} (log: {})", args.join(" "), log.display());
        }
        std::thread::sleep(POLL);
    }
}

/// Resident memory of process `pid` (`VmRSS`), MiB, from /proc; None elsewhere or once it is gone.
pub fn rss_mib(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kib: f64 =
        status.lines().find_map(|l| l.strip_prefix("VmRSS:"))?.trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib / 1024.0)
}

/// The shared-memory files (`/dev/shm/...`, Zenoh's segments among them, whether their owner
/// unlinked them yet or not) process `pid` has mapped; None elsewhere or once it is gone.
pub fn shm_files(pid: u32) -> Option<std::collections::BTreeSet<String>> {
    let maps = std::fs::read_to_string(format!("/proc/{pid}/maps")).ok()?;
    let files = maps
        .lines()
        .filter_map(|line| line.split_whitespace().nth(5))
        .filter(|path| path.starts_with("/dev/shm/"))
        .map(str::to_string)
        .collect();
    Some(files)
}

/// A loopback port that was free a moment ago.
pub fn free_port() -> anyhow::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// A `zenohd` listening on 127.0.0.1 with multicast scouting off.
pub struct Router {
    /// Where it listens (`tcp/127.0.0.1:PORT`).
    pub endpoint: String,
}

impl Router {
    /// Start `zenohd` on a free loopback port and wait until it accepts connections.
    pub fn start(children: &mut Children, zenohd: &Path) -> anyhow::Result<Router> {
        Router::start_on(children, zenohd, free_port()?)
    }

    /// Start `zenohd` (the child `zenohd`) on loopback `port` and wait until it accepts connections.
    pub fn start_on(children: &mut Children, zenohd: &Path, port: u16) -> anyhow::Result<Router> {
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut command = Command::new(zenohd);
        command.args(["-l", &endpoint, "--no-multicast-scouting"]).env("RUST_LOG", CHILD_LOG);
        children.spawn("zenohd", command, Stdio::inherit())?;
        let deadline = Instant::now() + START_LIMIT;
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            children.check()?;
            if Instant::now() > deadline {
                anyhow::bail!("zenohd did not listen on {endpoint} within {START_LIMIT:?}");
            }
            std::thread::sleep(POLL);
        }
        Ok(Router { endpoint })
    }

    /// The Zenoh arguments of a client of this router.
    pub fn client_args(&self) -> Vec<String> {
        ["-m", "client", "-e", &self.endpoint, "--no-multicast-scouting"].map(String::from).to_vec()
    }

    /// A client session of this router, with shared memory as agents have it.
    pub async fn session(&self) -> anyhow::Result<Session> {
        self.session_with(SharedMemory::On).await
    }

    /// A client session of this router, shared memory `on` or `off` (as the ROS 2 drivers open).
    pub async fn session_with(&self, shared_memory: SharedMemory) -> anyhow::Result<Session> {
        let args = ZenohArgs {
            mode: Some("client".into()),
            connect: vec![self.endpoint.clone()],
            no_multicast_scouting: true,
            ..ZenohArgs::default()
        };
        Ok(args.open_with(shared_memory).await?)
    }
}

/// `zenohd`: the path given, else the first on PATH, else `$CARGO_HOME/bin` (or `~/.cargo/bin`,
/// where `cargo install` and `ops/setup.sh --tests` put it).
pub fn find_zenohd(given: Option<&Path>) -> anyhow::Result<PathBuf> {
    if let Some(path) = given {
        anyhow::ensure!(path.exists(), "--zenohd {}: no such file", path.display());
        return Ok(path.to_path_buf());
    }
    let on_path =
        std::env::var_os("PATH").and_then(|p| std::env::split_paths(&p).map(|d| d.join("zenohd")).find(|f| f.exists()));
    let cargo_home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cargo")));
    on_path
        .or_else(|| cargo_home.map(|h| h.join("bin/zenohd")).filter(|f| f.exists()))
        .ok_or_else(|| anyhow::anyhow!("zenohd not found on PATH nor in ~/.cargo/bin: pass --zenohd PATH"))
}

/// Wait until agent `role`/`id` has declared its liveliness token, failing early if a child died.
pub async fn wait_alive(
    session: &Session,
    children: &mut Children,
    role: AgentRole,
    id: &AgentId,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + START_LIMIT;
    loop {
        children.check()?;
        if acr_net::is_alive(session, role, id, Duration::from_millis(500)).await? {
            return Ok(());
        }
        if Instant::now() > deadline {
            anyhow::bail!("{role} {id} not alive within {START_LIMIT:?}");
        }
        tokio::time::sleep(POLL).await;
    }
}

/// CPU time of process `pid` so far (all its live threads), from Linux's schedstat; None elsewhere.
pub fn cpu_time(pid: u32) -> Option<Duration> {
    let mut ns = 0u64;
    for task in std::fs::read_dir(format!("/proc/{pid}/task")).ok()?.flatten() {
        let stat = std::fs::read_to_string(task.path().join("schedstat")).ok()?;
        ns += stat.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(Duration::from_nanos(ns))
}

/// Busy and total time of all cores so far, in the kernel's ticks (/proc/stat); None elsewhere.
pub fn machine_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let ticks: Vec<u64> =
        stat.lines().next()?.split_whitespace().skip(1).map(|t| t.parse().ok()).collect::<Option<_>>()?;
    // user nice system idle iowait irq softirq steal ...: idle and iowait are not busy.
    let total: u64 = ticks.iter().take(8).sum();
    let idle = ticks.get(3)? + ticks.get(4)?;
    Some((total - idle, total))
}

/// Where the cores went over a stretch of time: the machine as a whole, a child and this process.
pub struct CpuMeter {
    start: Instant,
    machine: Option<(u64, u64)>,
    child: Option<(u32, Duration)>,
    this: Option<Duration>,
}

/// Cores used on average (1.0 = one core all the time).
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct CpuUse {
    /// The whole machine's busy cores.
    pub machine_busy_cores: Option<f64>,
    /// The child process measured.
    pub child_cores: Option<f64>,
    /// This process.
    pub this_process_cores: Option<f64>,
}

impl CpuMeter {
    /// Start measuring the machine, this process and `child` (a pid), from now.
    pub fn start(child: Option<u32>) -> CpuMeter {
        CpuMeter {
            start: Instant::now(),
            machine: machine_ticks(),
            child: child.and_then(|pid| Some((pid, cpu_time(pid)?))),
            this: cpu_time(std::process::id()),
        }
    }

    /// The cores used on average since [`CpuMeter::start`].
    pub fn stop(&self) -> CpuUse {
        let wall = self.start.elapsed().as_secs_f64();
        let cores =
            |before: Duration, after: Option<Duration>| after.map(|a| a.saturating_sub(before).as_secs_f64() / wall);
        let machine = self.machine.zip(machine_ticks()).and_then(|((b0, t0), (b1, t1))| {
            (t1 > t0).then(|| (b1 - b0) as f64 / (t1 - t0) as f64 * crate::cores() as f64)
        });
        CpuUse {
            machine_busy_cores: machine,
            child_cores: self.child.and_then(|(pid, before)| cores(before, cpu_time(pid))),
            this_process_cores: self.this.and_then(|before| cores(before, cpu_time(std::process::id()))),
        }
    }
}
