//! The command-line arguments every agent and tool takes to reach Zenoh, the session they open
//! (loopback listeners, no scouting unless asked, a bounded wait for the router), and the check
//! that refuses a configuration exposing the platform to anyone who reaches its port.

use std::path::PathBuf;

use thiserror::Error;
use zenoh::Session;

/// The largest message an agent accepts by default, MiB: a 1280x720 RGB-D frame (4.6 MB) and room.
pub const DEFAULT_MAX_MESSAGE_MIB: u32 = 16;
/// How long an agent waits for its router at start by default, seconds.
pub const DEFAULT_ROUTER_WAIT_S: u32 = 30;
/// Listening endpoint when none is given: loopback, a port the OS picks.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:0";

/// The Zenoh arguments every `acr` subcommand takes.
#[derive(Clone, Debug, clap::Args)]
pub struct ZenohArgs {
    /// A Zenoh JSON5 configuration file; the flags below override it.
    #[arg(short = 'c', long = "config")]
    pub config: Option<PathBuf>,
    /// Zenoh mode: peer, client or router.
    #[arg(short = 'm', long = "mode", value_parser = ["peer", "client", "router"])]
    pub mode: Option<String>,
    /// Endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(short = 'e', long = "connect")]
    pub connect: Vec<String>,
    /// Endpoint to listen on (repeatable); default tcp/127.0.0.1:0 for peers.
    #[arg(short = 'l', long = "listen")]
    pub listen: Vec<String>,
    /// Discover peers by multicast scouting on the loopback interface (off by default: peers meet
    /// through -e or a router, and nothing answers discovery probes).
    #[arg(long = "multicast-scouting", conflicts_with = "no_multicast_scouting")]
    pub multicast_scouting: bool,
    /// No multicast scouting: the default, accepted for scripts that say so.
    #[arg(long = "no-multicast-scouting")]
    pub no_multicast_scouting: bool,
    /// The largest message this agent accepts, MiB: a 1280x720 RGB-D frame is 4.6 MB, and each
    /// pixel more is 5 bytes. Anything larger is dropped by the transport before it is read.
    #[arg(long = "max-message-mib", default_value_t = DEFAULT_MAX_MESSAGE_MIB, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub max_message_mib: u32,
    /// How long to wait for the router (-e) to be reachable at start, seconds, trying again
    /// meanwhile; 0 gives up at once.
    #[arg(long = "router-wait", default_value_t = DEFAULT_ROUTER_WAIT_S)]
    pub router_wait_s: u32,
    /// Allow listening beyond loopback without authentication (anyone who reaches the port could
    /// then command the platform): refused unless given.
    #[arg(long = "insecure")]
    pub insecure: bool,
    /// Zenoh shared memory with processes on this host (a large payload goes through /dev/shm,
    /// not the socket). Default: on for agents, off for `acr relocalize` and the ROS 2 drivers,
    /// because a receiver keeps every sender session's pool mapped as long as it runs
    /// (docs/architecture.md).
    #[arg(long = "shared-memory", value_enum)]
    pub shared_memory: Option<SharedMemory>,
}

/// Whether a session uses Zenoh's shared memory. Zenoh 1.10 never unmaps a segment it received
/// from: a long-running agent keeps each sender session's pool (16 MiB) mapped until it exits, so
/// sessions that come and go and send large payloads (a command run again and again, a ROS 2
/// node restarted) open without it, and agents that live as long as their receivers use it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SharedMemory {
    /// Announce and use shared memory with processes on this host that support it.
    On,
    /// Bytes over the socket only; nothing of this session is mapped elsewhere, nothing mapped here.
    Off,
}

impl SharedMemory {
    /// The flag's word for it: `on` or `off`.
    pub fn as_str(self) -> &'static str {
        match self {
            SharedMemory::On => "on",
            SharedMemory::Off => "off",
        }
    }
}

impl Default for ZenohArgs {
    fn default() -> Self {
        ZenohArgs {
            config: None,
            mode: None,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: false,
            no_multicast_scouting: false,
            max_message_mib: DEFAULT_MAX_MESSAGE_MIB,
            router_wait_s: DEFAULT_ROUTER_WAIT_S,
            insecure: false,
            shared_memory: None,
        }
    }
}

impl ZenohArgs {
    /// Arguments for a process-local session used by tests and `acr demo`: loopback only, no
    /// scouting, so nothing leaves the machine and nothing from outside joins.
    pub fn isolated() -> Self {
        ZenohArgs::default()
    }

    /// Arguments of a client of the router at `endpoint`.
    pub fn client_of(endpoint: &str) -> Self {
        ZenohArgs { mode: Some("client".into()), connect: vec![endpoint.to_string()], ..ZenohArgs::default() }
    }

    /// The Zenoh configuration these arguments describe, for an agent (shared memory as the
    /// configuration file says, else on, unless `--shared-memory` says otherwise).
    pub fn to_config(&self) -> Result<zenoh::Config, SessionError> {
        self.config_with(SharedMemory::On)
    }

    /// The Zenoh configuration these arguments describe, `shared_memory` applying unless
    /// `--shared-memory` was given; an `on` default keeps what a configuration file says.
    pub fn config_with(&self, shared_memory: SharedMemory) -> Result<zenoh::Config, SessionError> {
        let mut config = match &self.config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| SessionError::ReadConfig { path: path.clone(), source: ZenohMessage(e.to_string()) })?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| SessionError::Setting { key: key.to_string(), message: e.to_string() })
        };
        if let Some(mode) = &self.mode {
            set(&mut config, "mode", serde_json::to_string(mode)?)?;
        }
        let mode = self.mode.clone().unwrap_or_else(|| "peer".into());
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", serde_json::to_string(&self.listen)?)?;
        } else if self.config.is_none() && mode != "client" {
            set(&mut config, "listen/endpoints", serde_json::to_string(&[DEFAULT_LISTEN])?)?;
        }
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", serde_json::to_string(&self.connect)?)?;
        }
        if self.multicast_scouting {
            set(&mut config, "scouting/multicast/enabled", "true".into())?;
            set(&mut config, "scouting/multicast/interface", "\"lo\"".into())?;
        } else if self.config.is_none() || self.no_multicast_scouting {
            set(&mut config, "scouting/multicast/enabled", "false".into())?;
        }
        let max_bytes = u64::from(self.max_message_mib) << 20;
        set(&mut config, "transport/link/rx/max_message_size", max_bytes.to_string())?;
        if !self.connect.is_empty() {
            // Keep trying to reach the router for a while instead of failing at once.
            let wait_ms = u64::from(self.router_wait_s) * 1000;
            let per_mode = format!("{{ router: {wait_ms}, peer: {wait_ms}, client: {wait_ms} }}");
            set(&mut config, "connect/timeout_ms", per_mode)?;
            set(&mut config, "connect/exit_on_failure", "{ router: false, peer: false, client: true }".into())?;
        }
        match (self.shared_memory, shared_memory) {
            (Some(SharedMemory::On), _) => set(&mut config, "transport/shared_memory/enabled", "true".into())?,
            (Some(SharedMemory::Off), _) | (None, SharedMemory::Off) => {
                set(&mut config, "transport/shared_memory/enabled", "false".into())?
            }
            (None, SharedMemory::On) => {}
        }
        Ok(config)
    }

    /// Open the session these arguments describe, refusing one that would expose the platform
    /// (unless `--insecure`), waiting up to `--router-wait` for the router of `-e`.
    pub async fn open(&self) -> Result<Session, SessionError> {
        self.open_with(SharedMemory::On).await
    }

    /// [`open`](Self::open) with shared memory `shared_memory` unless `--shared-memory` was given:
    /// [`SharedMemory::Off`] for a session that comes and goes and sends large payloads, or
    /// receives them from sessions that do.
    pub async fn open_with(&self, shared_memory: SharedMemory) -> Result<Session, SessionError> {
        let config = self.config_with(shared_memory)?;
        if !self.insecure {
            check_exposure(&config)?;
        }
        if !self.connect.is_empty() && self.router_wait_s > 0 {
            tracing::info!(endpoints = ?self.connect, wait_s = self.router_wait_s, "connecting to the router");
        }
        zenoh::open(config).await.map_err(|e| {
            let text = e.to_string();
            // Zenoh's message ends with the source location of its error: not for people.
            let text = text.split(" at /").next().unwrap_or(&text).trim_end_matches('.').to_string();
            if self.connect.is_empty() {
                SessionError::Open { message: text }
            } else {
                SessionError::NoRouter { endpoints: self.connect.clone(), wait_s: self.router_wait_s, message: text }
            }
        })
    }
}

/// Why a Zenoh session was not opened, or its configuration not made.
#[derive(Debug, Error)]
pub enum SessionError {
    /// The configuration file (`-c`) could not be read.
    #[error("reading Zenoh config {}", .path.display())]
    ReadConfig {
        /// The file.
        path: PathBuf,
        /// What Zenoh said of it.
        source: ZenohMessage,
    },
    /// A setting Zenoh refused.
    #[error("Zenoh config {key}: {message}")]
    Setting {
        /// The setting's key.
        key: String,
        /// Zenoh's words.
        message: String,
    },
    /// A setting that could not be written as JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// The configuration would let strangers command the platform.
    #[error(transparent)]
    Exposed(#[from] Exposure),
    /// Zenoh would not open the session (no router was asked for).
    #[error("opening the Zenoh session: {message}")]
    Open {
        /// Zenoh's words, without their source location.
        message: String,
    },
    /// No router answered at the endpoints of `-e` within `--router-wait`.
    #[error(
        "no router answered at {} within {wait_s} s ({message}): is zenohd running there, and reachable? \
         (--router-wait sets how long to wait)",
        .endpoints.join(", ")
    )]
    NoRouter {
        /// The endpoints tried.
        endpoints: Vec<String>,
        /// How long they were tried, seconds.
        wait_s: u32,
        /// Zenoh's words, without their source location.
        message: String,
    },
}

/// Zenoh's words about an error, as the source of a [`SessionError`].
#[derive(Clone, Debug, Error, PartialEq)]
#[error("{0}")]
pub struct ZenohMessage(pub String);

/// A configuration that would let strangers in.
#[derive(Debug, Error, PartialEq)]
pub enum Exposure {
    /// Listeners beyond loopback with no authentication at all.
    #[error(
        "refusing to listen on {endpoints:?} without authentication: anyone who reaches it could command the \
         platform. Listen on loopback, use a secure deployment (`acr ops secure`, docs/security.md), or pass \
         --insecure on a network you trust"
    )]
    Unauthenticated {
        /// The listeners that authenticate nobody.
        endpoints: Vec<String>,
    },
    /// Listeners beyond loopback whose password dictionary authenticates nobody.
    #[error(
        "refusing to listen on {endpoints:?}: the password dictionary authenticates nobody ({reason}). Fix it, use \
         `acr ops secure` (docs/security.md), or pass --insecure on a network you trust"
    )]
    BadDictionary {
        /// The listeners that authenticate nobody.
        endpoints: Vec<String>,
        /// What is wrong with the dictionary.
        reason: String,
    },
    /// A setting of the configuration that could not be read.
    #[error("Zenoh config {key}: {message}")]
    Unreadable {
        /// The setting's key.
        key: &'static str,
        /// Zenoh's words.
        message: String,
    },
}

/// Refuse a configuration that listens beyond loopback unless every such listener authenticates
/// whoever connects: a user/password dictionary that really holds passwords, or TLS/QUIC with
/// client certificates checked against a CA (mTLS). An empty or unreadable dictionary, a line
/// with an empty password, or mTLS without a CA to check the clients' certificates against is no
/// authentication.
pub fn check_exposure(config: &zenoh::Config) -> Result<(), Exposure> {
    let get = |key: &'static str| -> Result<serde_json::Value, Exposure> {
        let text = config.get_json(key).map_err(|e| Exposure::Unreadable { key, message: e.to_string() })?;
        serde_json::from_str(&text).map_err(|e| Exposure::Unreadable { key, message: e.to_string() })
    };
    let mode = get("mode")?.as_str().unwrap_or("peer").to_string();
    let endpoints = match get("listen/endpoints")? {
        serde_json::Value::Object(per_mode) => per_mode.get(&mode).cloned().unwrap_or_default(),
        other => other,
    };
    let endpoints: Vec<String> = endpoints
        .as_array()
        .map(|a| a.iter().filter_map(|e| e.as_str().map(String::from)).collect())
        .unwrap_or_default();
    let exposed: Vec<String> = endpoints.into_iter().filter(|e| !is_loopback_endpoint(e)).collect();
    if exposed.is_empty() {
        return Ok(());
    }
    let dictionary = get("transport/auth/usrpwd/dictionary_file")?;
    let why_not = match dictionary.as_str() {
        Some(path) => match dictionary_holds_passwords(std::path::Path::new(path)) {
            Ok(()) => return Ok(()),
            Err(why) => Some(why),
        },
        None => None,
    };
    let ca = ["transport/link/tls/root_ca_certificate", "transport/link/tls/root_ca_certificate_base64"];
    let has_ca = ca
        .into_iter()
        .map(get)
        .collect::<Result<Vec<_>, _>>()?
        .iter()
        .any(|v| v.as_str().is_some_and(|s| !s.is_empty()));
    let mtls = get("transport/link/tls/enable_mtls")?.as_bool().unwrap_or(false) && has_ca;
    let unauthenticated: Vec<String> =
        exposed.into_iter().filter(|e| !(mtls && (e.starts_with("tls/") || e.starts_with("quic/")))).collect();
    match (unauthenticated.is_empty(), why_not) {
        (true, _) => Ok(()),
        (false, Some(reason)) => Err(Exposure::BadDictionary { endpoints: unauthenticated, reason }),
        (false, None) => Err(Exposure::Unauthenticated { endpoints: unauthenticated }),
    }
}

/// Whether a zenohd-style `user:password` dictionary authenticates anyone: readable, at least one
/// entry, every entry with a user and a non-empty password.
fn dictionary_holds_passwords(path: &std::path::Path) -> Result<(), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut entries = 0;
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        match line.split_once(':') {
            Some((user, password)) if !user.is_empty() && !password.is_empty() => entries += 1,
            _ => return Err(format!("{} line {}: not `user:password` with a password", path.display(), n + 1)),
        }
    }
    if entries == 0 {
        return Err(format!("{} holds no user", path.display()));
    }
    Ok(())
}

/// Whether a Zenoh endpoint (`proto/address[?metadata][#config]`) can only be reached from this
/// machine: a loopback address, `localhost`, or a Unix socket or pipe.
pub fn is_loopback_endpoint(endpoint: &str) -> bool {
    let locator = endpoint.split(['?', '#']).next().unwrap_or(endpoint);
    let Some((proto, address)) = locator.split_once('/') else { return false };
    if matches!(proto, "unixsock-stream" | "unixpipe") {
        return true;
    }
    let host = match address.rsplit_once(':') {
        Some((host, port)) if port.chars().all(|c| c.is_ascii_digit()) => host,
        _ => address,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(listen: &[&str]) -> ZenohArgs {
        ZenohArgs { listen: listen.iter().map(|s| s.to_string()).collect(), ..ZenohArgs::isolated() }
    }

    /// The typed errors print what the `anyhow` messages they replace printed.
    #[test]
    fn session_errors_keep_their_words() {
        let e = SessionError::NoRouter {
            endpoints: vec!["tcp/a:1".into(), "tcp/b:2".into()],
            wait_s: 3,
            message: "m".into(),
        };
        assert_eq!(
            e.to_string(),
            "no router answered at tcp/a:1, tcp/b:2 within 3 s (m): is zenohd running there, and reachable? \
             (--router-wait sets how long to wait)"
        );
        // The context first, Zenoh's words as its source (`acr: error: {e:#}` prints both).
        let missing = ZenohArgs { config: Some("/nonexistent/acr.json5".into()), ..ZenohArgs::default() };
        let e = missing.to_config().unwrap_err();
        assert_eq!(e.to_string(), "reading Zenoh config /nonexistent/acr.json5");
        assert!(std::error::Error::source(&e).is_some_and(|s| !s.to_string().is_empty()));
    }

    /// The command's default applies unless `--shared-memory` says otherwise, and an `off` default
    /// overrides a configuration file (whose sessions would otherwise be mapped for good by every
    /// agent they send to); an `on` default leaves the file's word.
    #[test]
    fn shared_memory_follows_the_flag_then_the_command() {
        let enabled = |args: &ZenohArgs, default| {
            let config = args.config_with(default).unwrap();
            config.get_json("transport/shared_memory/enabled").unwrap()
        };
        let plain = ZenohArgs::isolated();
        assert_eq!(enabled(&plain, SharedMemory::On), "true");
        assert_eq!(enabled(&plain, SharedMemory::Off), "false");
        let on = ZenohArgs { shared_memory: Some(SharedMemory::On), ..ZenohArgs::isolated() };
        assert_eq!(enabled(&on, SharedMemory::Off), "true");
        let off = ZenohArgs { shared_memory: Some(SharedMemory::Off), ..ZenohArgs::isolated() };
        assert_eq!(enabled(&off, SharedMemory::On), "false");
        let dir = std::env::temp_dir().join(format!("acr-net-shm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("z.json5");
        std::fs::write(&file, "{ transport: { shared_memory: { enabled: false } } }").unwrap();
        let from_file = ZenohArgs { config: Some(file.clone()), ..ZenohArgs::default() };
        assert_eq!(enabled(&from_file, SharedMemory::On), "false");
        std::fs::write(&file, "{ transport: { shared_memory: { enabled: true } } }").unwrap();
        assert_eq!(enabled(&from_file, SharedMemory::Off), "false");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn loopback_endpoints_are_recognised() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tcp/127.3.2.1:0",
            "tcp/[::1]:7447",
            "tls/localhost:7447",
            "unixsock-stream//tmp/z.sock",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert!(is_loopback_endpoint(e), "{e}");
        }
        for e in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:0",
            "tcp/10.77.0.2:7447",
            "tls/router.example:7447",
            "udp/192.168.1.2:7447",
            "serial//dev/ttyUSB0",
            "garbage",
        ] {
            assert!(!is_loopback_endpoint(e), "{e}");
        }
    }

    #[test]
    fn the_defaults_and_loopback_listeners_start() {
        check_exposure(&ZenohArgs::isolated().to_config().unwrap()).unwrap();
        check_exposure(&args(&["tcp/127.0.0.1:7447", "tcp/[::1]:7448"]).to_config().unwrap()).unwrap();
        let client = ZenohArgs {
            mode: Some("client".into()),
            connect: vec!["tcp/10.0.0.5:7447".into()],
            ..ZenohArgs::isolated()
        };
        check_exposure(&client.to_config().unwrap()).unwrap();
    }

    #[test]
    fn an_unauthenticated_listener_beyond_loopback_is_refused() {
        let err = check_exposure(&args(&["tcp/127.0.0.1:1", "tcp/0.0.0.0:7447"]).to_config().unwrap()).unwrap_err();
        assert_eq!(err, Exposure::Unauthenticated { endpoints: vec!["tcp/0.0.0.0:7447".into()] });
        assert!(err.to_string().contains("--insecure"));
        // A config file without listen endpoints gets Zenoh's default: every interface.
        let dir = std::env::temp_dir().join(format!("acr-net-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("peer.json5");
        std::fs::write(&file, "{ mode: \"peer\" }").unwrap();
        let from_file = ZenohArgs { config: Some(file), ..ZenohArgs::default() };
        assert!(matches!(check_exposure(&from_file.to_config().unwrap()), Err(Exposure::Unauthenticated { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn authenticated_listeners_beyond_loopback_start() {
        let mut mtls = args(&["tls/0.0.0.0:7447"]).to_config().unwrap();
        mtls.insert_json5("transport/link/tls/enable_mtls", "true").unwrap();
        mtls.insert_json5("transport/link/tls/root_ca_certificate", "\"/etc/acr/ca.pem\"").unwrap();
        check_exposure(&mtls).unwrap();
        // mTLS covers TLS listeners only: a plain TCP one next to it is still refused.
        let mut mixed = args(&["tls/0.0.0.0:7447", "tcp/0.0.0.0:7448"]).to_config().unwrap();
        mixed.insert_json5("transport/link/tls/enable_mtls", "true").unwrap();
        mixed.insert_json5("transport/link/tls/root_ca_certificate", "\"/etc/acr/ca.pem\"").unwrap();
        assert_eq!(
            check_exposure(&mixed),
            Err(Exposure::Unauthenticated { endpoints: vec!["tcp/0.0.0.0:7448".into()] })
        );
        let dir = std::env::temp_dir().join(format!("acr-net-dict-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let users = dir.join("users.txt");
        std::fs::write(&users, "r1-controller:c0rrect-horse\n").unwrap();
        let mut password = args(&["tcp/0.0.0.0:7447"]).to_config().unwrap();
        password
            .insert_json5("transport/auth/usrpwd/dictionary_file", &format!("{:?}", users.display().to_string()))
            .unwrap();
        check_exposure(&password).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// What looks like authentication but is none: an empty, unreadable or password-less
    /// dictionary, and mTLS with no CA to check client certificates against.
    #[test]
    fn authentication_that_authenticates_nobody_is_refused() {
        let dir = std::env::temp_dir().join(format!("acr-net-nodict-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let with_dictionary = |contents: Option<&str>| {
            let path = dir.join("users.txt");
            let _ = std::fs::remove_file(&path);
            if let Some(c) = contents {
                std::fs::write(&path, c).unwrap();
            }
            let mut config = args(&["tcp/0.0.0.0:7447"]).to_config().unwrap();
            config
                .insert_json5("transport/auth/usrpwd/dictionary_file", &format!("{:?}", path.display().to_string()))
                .unwrap();
            check_exposure(&config)
        };
        for (contents, words) in
            [(Some(""), "holds no user"), (None, "No such file"), (Some("a:b\nr1-camera:\n"), "line 2")]
        {
            match with_dictionary(contents) {
                Err(Exposure::BadDictionary { reason, .. }) => {
                    assert!(reason.contains(words), "{contents:?}: {reason}")
                }
                other => panic!("{contents:?} authenticated: {other:?}"),
            }
        }
        let mut no_ca = args(&["tls/0.0.0.0:7447"]).to_config().unwrap();
        no_ca.insert_json5("transport/link/tls/enable_mtls", "true").unwrap();
        assert!(matches!(check_exposure(&no_ca), Err(Exposure::Unauthenticated { .. })), "mTLS without a CA");
        let mut no_mtls = args(&["tls/0.0.0.0:7447"]).to_config().unwrap();
        no_mtls.insert_json5("transport/link/tls/root_ca_certificate", "\"/etc/acr/ca.pem\"").unwrap();
        assert!(
            matches!(check_exposure(&no_mtls), Err(Exposure::Unauthenticated { .. })),
            "TLS without client certificates"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
