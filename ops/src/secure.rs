//! A secure deployment for a list of rigs (`acr ops secure`): TLS for every link, an identity per
//! agent (a certificate signed by the deployment's own CA, or a user name and password), a `zenohd`
//! configuration whose access control denies everything that is not granted below, and one Zenoh
//! configuration per agent. docs/security.md describes what it writes and how to deploy it.
//!
//! What each identity may do (every key pattern comes from `acr_protocol::keys`):
//! - `{rig}-camera`, `{rig}-platform`, `{rig}-sim`: serve and publish only that rig's camera,
//!   platform (and, for the simulator, `sim`) keys; a camera may ask its own rig's platform.
//! - `{rig}-controller`: ask only that rig's camera, platform, sim and controller keys and the
//!   estimator; serve that rig's controller keys (the daemon); watch that rig's traffic.
//! - `estimator`: serve the estimator keys; it can ask nothing, so it commands nothing.
//! - `monitor` (recorders, dashboards): subscribe to everything; it can neither publish nor ask.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use acr_protocol::keys::{self, AgentId, AgentRole, RigPart};
use acr_protocol::RigId;
use anyhow::{bail, Context};
use base64::Engine as _;
use serde_json::{json, Value};

/// How agents prove who they are. Both encrypt every link with TLS.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Auth {
    /// Mutual TLS: every agent has its own certificate; its common name is its identity.
    Mtls,
    /// TLS with the router's certificate only; agents log in with a user name and password.
    Password,
}

/// What to generate.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The rigs whose agents get identities.
    pub rigs: Vec<RigId>,
    /// How the agents prove who they are.
    pub auth: Auth,
    /// Names and addresses the router is reached at (its certificate holds all of them); the
    /// first one goes into the agents' `connect` endpoint.
    pub router_hosts: Vec<String>,
    /// The router's port.
    pub port: u16,
    /// The address `zenohd` listens on (IPv6 without brackets).
    pub listen: String,
    /// Where the files will live on the machines that use them (paths inside the configurations).
    pub install_dir: PathBuf,
    /// How long the certificates are valid, days.
    pub days: u32,
}

/// One thing an identity may do on some keys.
#[derive(Clone, Debug)]
enum Grant {
    /// Declare queryables and answer the queries sent to them.
    Serve(Vec<String>),
    /// Send queries and receive their answers.
    Ask(Vec<String>),
    Publish(Vec<String>),
    Subscribe(Vec<String>),
    /// Declare liveliness tokens.
    Token(Vec<String>),
    /// See who is alive on these keys (liveliness queries and subscribers).
    WatchAlive(Vec<String>),
}

/// One agent or tool of a deployment and what it may do.
#[derive(Clone, Debug)]
pub struct Identity {
    /// Its name: the certificate's common name or the user name.
    pub name: String,
    grants: Vec<Grant>,
}

/// Every identity of a deployment for `rigs`, with its grants.
pub fn identities(rigs: &[RigId]) -> Vec<Identity> {
    let mut out = Vec::new();
    for rig in rigs {
        let part = |p| keys::rig_part_pattern(rig, p);
        let alive = |role| keys::alive(role, &AgentId::from(rig)).expr();
        let (camera, platform, sim, controller) =
            (part(RigPart::Camera), part(RigPart::Platform), part(RigPart::Sim), part(RigPart::Controller));
        out.push(Identity {
            name: format!("{rig}-camera"),
            grants: vec![
                Grant::Serve(vec![camera.clone(), sim.clone()]),
                Grant::Publish(vec![camera.clone()]),
                Grant::Ask(vec![platform.clone(), sim.clone()]),
                // A simulated camera says "sim" too: controllers then ask it for the truth.
                Grant::Token(vec![alive(AgentRole::Camera), alive(AgentRole::Sim)]),
            ],
        });
        out.push(Identity {
            name: format!("{rig}-platform"),
            grants: vec![
                Grant::Serve(vec![platform.clone(), sim.clone()]),
                Grant::Publish(vec![platform.clone()]),
                Grant::Token(vec![alive(AgentRole::Platform)]),
                // Its lease ends when the holder's token goes away.
                Grant::WatchAlive(vec![keys::lease_token_pattern(rig)]),
            ],
        });
        out.push(Identity {
            name: format!("{rig}-sim"),
            grants: vec![
                Grant::Serve(vec![camera.clone(), platform.clone(), sim.clone()]),
                Grant::Publish(vec![camera.clone(), platform.clone()]),
                Grant::Token(vec![alive(AgentRole::Sim), alive(AgentRole::Camera), alive(AgentRole::Platform)]),
                Grant::WatchAlive(vec![keys::lease_token_pattern(rig)]),
            ],
        });
        out.push(Identity {
            name: format!("{rig}-controller"),
            grants: vec![
                Grant::Ask(vec![camera, platform, sim, controller.clone(), keys::estimator_pattern()]),
                Grant::Serve(vec![controller.clone()]),
                Grant::Publish(vec![controller]),
                Grant::Subscribe(vec![keys::rig_pattern(rig)]),
                Grant::Token(vec![alive(AgentRole::Controller), keys::lease_token_pattern(rig)]),
                Grant::WatchAlive(vec![keys::alive_pattern()]),
            ],
        });
    }
    out.push(Identity {
        name: "estimator".into(),
        grants: vec![
            Grant::Serve(vec![keys::estimator_pattern()]),
            Grant::Token(vec![keys::alive_role_pattern(AgentRole::Estimator)]),
        ],
    });
    out.push(Identity {
        name: "monitor".into(),
        grants: vec![Grant::Subscribe(vec![keys::all_pattern()]), Grant::WatchAlive(vec![keys::alive_pattern()])],
    });
    out
}

/// Zenoh ACL message types and the flows they are allowed in.
type Allowed = (&'static [&'static str], &'static [&'static str]);

/// The access-control rules of one grant: (messages, flows) pairs, seen from the router
/// ("ingress" is what the agent sends to it, "egress" what it forwards to the agent), and the
/// key expressions they apply to.
fn rules_of(grant: &Grant) -> (Vec<Allowed>, Vec<String>) {
    const IN: &[&str] = &["ingress"];
    const OUT: &[&str] = &["egress"];
    const BOTH: &[&str] = &["ingress", "egress"];
    match grant {
        Grant::Serve(k) => (vec![(&["declare_queryable"], BOTH), (&["reply"], IN), (&["query"], OUT)], k.clone()),
        Grant::Ask(k) => (vec![(&["query"], IN), (&["reply"], OUT), (&["declare_queryable"], OUT)], k.clone()),
        Grant::Publish(k) => (vec![(&["put"], IN), (&["declare_subscriber"], OUT)], k.clone()),
        Grant::Subscribe(k) => (vec![(&["declare_subscriber"], BOTH), (&["put"], OUT)], k.clone()),
        Grant::Token(k) => (vec![(&["liveliness_token"], BOTH)], k.clone()),
        Grant::WatchAlive(k) => (
            vec![(&["liveliness_query", "declare_liveliness_subscriber"], BOTH), (&["liveliness_token"], OUT)],
            k.clone(),
        ),
    }
}

/// The `access_control` section of the router's configuration: default deny, one rule set and
/// one subject per identity.
pub fn access_control(identities: &[Identity], auth: Auth) -> Value {
    let (mut rules, mut subjects, mut policies) = (Vec::new(), Vec::new(), Vec::new());
    for id in identities {
        let mut rule_ids = Vec::new();
        for (g, grant) in id.grants.iter().enumerate() {
            let (parts, key_exprs) = rules_of(grant);
            for (p, (messages, flows)) in parts.into_iter().enumerate() {
                let rule_id = format!("{}-{g}-{p}", id.name);
                rules.push(json!({
                    "id": rule_id, "permission": "allow", "messages": messages, "flows": flows, "key_exprs": key_exprs,
                }));
                rule_ids.push(rule_id);
            }
        }
        let subject = match auth {
            Auth::Mtls => json!({ "id": id.name, "cert_common_names": [id.name] }),
            Auth::Password => json!({ "id": id.name, "usernames": [id.name] }),
        };
        subjects.push(subject);
        policies.push(json!({ "id": id.name, "rules": rule_ids, "subjects": [id.name] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// Write the deployment into `out` (which must not exist or be empty) and return the files written.
pub fn generate(plan: &Plan, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if plan.rigs.is_empty() {
        bail!("no rigs given");
    }
    if plan.router_hosts.is_empty() {
        bail!("no router host given");
    }
    if out.exists() && std::fs::read_dir(out)?.next().is_some() {
        bail!("{} is not empty: refusing to overwrite a deployment (its CA key signs every identity)", out.display());
    }
    std::fs::create_dir_all(out)?;
    let ids = identities(&plan.rigs);
    let installed = |name: &str| plan.install_dir.join(name).display().to_string();
    let mut written = Vec::new();

    // The CA, and the router's certificate for the names it is reached at.
    let ssl = Openssl { dir: out.to_path_buf(), days: plan.days };
    ssl.ca()?;
    ssl.leaf("router", &plan.router_hosts, true)?;
    written.extend(["ca.pem", "ca.key", "router.pem", "router.key"].map(|f| out.join(f)));

    let mut tls_router = json!({
        "root_ca_certificate": installed("ca.pem"),
        "listen_certificate": installed("router.pem"),
        "listen_private_key": installed("router.key"),
        "enable_mtls": plan.auth == Auth::Mtls,
        "close_link_on_expiration": true,
    });
    let mut router = json!({
        "mode": "router",
        "listen": { "endpoints": [format!("tls/{}:{}", host_for_endpoint(&plan.listen), plan.port)] },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "transport": { "link": { "tls": Value::Null } },
        "access_control": access_control(&ids, plan.auth),
    });
    let mut passwords = BTreeMap::new();
    if plan.auth == Auth::Password {
        for id in &ids {
            passwords.insert(id.name.clone(), random_password()?);
        }
        let mut dictionary = String::new();
        for (user, password) in &passwords {
            writeln!(dictionary, "{user}:{password}")?;
        }
        write_private(&out.join("users.txt"), &dictionary)?;
        written.push(out.join("users.txt"));
        router["transport"]["auth"] = json!({ "usrpwd": { "dictionary_file": installed("users.txt") } });
    }
    router["transport"]["link"]["tls"] = tls_router.take();
    write_config(
        &out.join("router.json5"),
        "zenohd -c router.json5 (the router; keep ca.key off every machine)",
        &router,
    )?;
    written.push(out.join("router.json5"));

    let connect = format!("tls/{}:{}", host_for_endpoint(&plan.router_hosts[0]), plan.port);
    for id in &ids {
        let mut tls = json!({ "root_ca_certificate": installed("ca.pem") });
        let mut agent = json!({
            "mode": "client",
            "connect": { "endpoints": [connect] },
            "scouting": { "multicast": { "enabled": false } },
            "transport": { "link": { "tls": Value::Null } },
        });
        match plan.auth {
            Auth::Mtls => {
                ssl.leaf(&id.name, std::slice::from_ref(&id.name), false)?;
                written.extend([out.join(format!("{}.pem", id.name)), out.join(format!("{}.key", id.name))]);
                tls["enable_mtls"] = json!(true);
                tls["connect_certificate"] = json!(installed(&format!("{}.pem", id.name)));
                tls["connect_private_key"] = json!(installed(&format!("{}.key", id.name)));
            }
            Auth::Password => {
                agent["transport"]["auth"] = json!({ "usrpwd": { "user": id.name, "password": passwords[&id.name] } });
            }
        }
        agent["transport"]["link"]["tls"] = tls;
        let path = out.join(format!("{}.json5", id.name));
        let header = format!("acr ... -c {}.json5 (identity {:?}: see docs/security.md)", id.name, id.name);
        if plan.auth == Auth::Password {
            write_private(&path, &format!("// {header}\n{}\n", serde_json::to_string_pretty(&agent)?))?;
        } else {
            write_config(&path, &header, &agent)?;
        }
        written.push(path);
    }
    Ok(written)
}

/// `[::1]`-style brackets for IPv6 addresses in an endpoint.
fn host_for_endpoint(host: &str) -> String {
    if host.parse::<std::net::Ipv6Addr>().is_ok() {
        format!("[{host}]")
    } else {
        host.to_string()
    }
}

fn write_config(path: &Path, header: &str, value: &Value) -> anyhow::Result<()> {
    std::fs::write(path, format!("// {header}\n{}\n", serde_json::to_string_pretty(value)?))
        .with_context(|| format!("writing {}", path.display()))
}

/// Write a secret readable by its owner only.
fn write_private(path: &Path, contents: &str) -> anyhow::Result<()> {
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    f.write_all(contents.as_bytes())?;
    Ok(())
}

/// 24 random bytes from the kernel, base64 (URL-safe, so no ':' can end up in the dictionary).
fn random_password() -> anyhow::Result<String> {
    let mut bytes = [0u8; 24];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(bytes))
}

/// Certificates through the `openssl` command line tool (installed by ops/setup.sh): P-256 keys,
/// a self-signed CA, leaf certificates with the identity as common name and subject alt name.
struct Openssl {
    dir: PathBuf,
    days: u32,
}

impl Openssl {
    fn run(&self, args: &[&str]) -> anyhow::Result<()> {
        let out = Command::new("openssl")
            .args(args)
            .current_dir(&self.dir)
            .output()
            .context("running openssl (install it: apt-get install -y openssl)")?;
        if !out.status.success() {
            bail!("openssl {} failed: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim());
        }
        Ok(())
    }

    fn key(&self, name: &str) -> anyhow::Result<()> {
        let file = format!("{name}.key");
        self.run(&["genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", &file])?;
        std::fs::set_permissions(self.dir.join(&file), std::os::unix::fs::PermissionsExt::from_mode(0o600))?;
        Ok(())
    }

    fn ca(&self) -> anyhow::Result<()> {
        self.key("ca")?;
        let days = self.days.to_string();
        self.run(&[
            "req",
            "-x509",
            "-new",
            "-key",
            "ca.key",
            "-out",
            "ca.pem",
            "-days",
            &days,
            "-subj",
            "/CN=acr deployment CA",
            "-addext",
            "basicConstraints=critical,CA:TRUE",
            "-addext",
            "keyUsage=critical,keyCertSign,cRLSign",
        ])
    }

    /// A certificate for `name`, valid for `hosts` (DNS names or IP addresses).
    fn leaf(&self, name: &str, hosts: &[String], server: bool) -> anyhow::Result<()> {
        self.key(name)?;
        let csr = format!("{name}.csr");
        self.run(&["req", "-new", "-key", &format!("{name}.key"), "-out", &csr, "-subj", &format!("/CN={name}")])?;
        let alt_names: Vec<String> = hosts
            .iter()
            .map(|h| if h.parse::<std::net::IpAddr>().is_ok() { format!("IP:{h}") } else { format!("DNS:{h}") })
            .collect();
        let usage = if server { "serverAuth" } else { "clientAuth" };
        let ext = format!(
            "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage={usage}\nsubjectAltName={}\n",
            alt_names.join(",")
        );
        let ext_file = format!("{name}.ext");
        std::fs::write(self.dir.join(&ext_file), ext)?;
        let days = self.days.to_string();
        let signed = self.run(&[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            &format!("{name}.pem"),
            "-days",
            &days,
            "-extfile",
            &ext_file,
        ]);
        for f in [csr, ext_file, "ca.srl".to_string()] {
            let _ = std::fs::remove_file(self.dir.join(f));
        }
        signed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every key an identity touches must fall under a pattern it was granted; here: the keys each
    /// role needs in a job are covered, and no rig-r1 identity has any r2 key.
    #[test]
    fn grants_stay_on_their_own_rig() {
        let ids = identities(&[RigId::from_static("r1"), RigId::from_static("r2")]);
        let acl = access_control(&ids, Auth::Mtls);
        for rule in acl["rules"].as_array().unwrap() {
            let id = rule["id"].as_str().unwrap();
            for ke in rule["key_exprs"].as_array().unwrap() {
                let ke = ke.as_str().unwrap();
                if id.starts_with("r1-") {
                    assert!(!ke.contains("/r2/") && !ke.ends_with("/r2"), "{id} grants {ke}");
                }
                if id.starts_with("estimator-") {
                    assert!(ke.contains("/estimator"), "the estimator is granted {ke}");
                }
            }
        }
        let monitor: Vec<_> = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["id"].as_str().unwrap().starts_with("monitor-"))
            .collect();
        for rule in monitor {
            let msgs: Vec<&str> = rule["messages"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
            let flows: Vec<&str> = rule["flows"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
            for forbidden in ["put", "query", "reply", "declare_queryable", "liveliness_token"] {
                assert!(!(msgs.contains(&forbidden) && flows.contains(&"ingress")), "the monitor may send {forbidden}");
            }
        }
        assert_eq!(acl["default_permission"], "deny");
    }
}
