//! docs/deploy.md's walkthrough, run as written: every ```sh HOST``` block of the doc, in order,
//! on hosts of our own (network namespaces from ops/netns/netns.sh: the router host, the robot,
//! the workstation), with the doc's addresses put to theirs. Lines ending in `&` are agents,
//! kept running until the test ends; every other block must exit 0 within its time limit. The
//! `build` block is what CI checks (.ci/run's edge configuration, ops/setup.sh's zenohd). Needs root.

mod support;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use support::*;

/// A block of tools: a capture, a move and a relocalization in debug builds on a loaded machine.
const BLOCK_LIMIT: Duration = Duration::from_secs(300);
/// The doc's addresses: the workstation (router) as the robot and the workstation reach it.
const DOC_ROUTER: &str = "10.0.0.5";
const RIG_SIDE: &str = "10.77.0.1";
const WS_SIDE: &str = "10.78.0.1";

struct Block {
    host: String,
    lines: Vec<String>,
}

/// The ```sh HOST``` blocks of `text`, in order.
fn blocks(text: &str) -> Vec<Block> {
    let mut out = Vec::new();
    let mut open: Option<Block> = None;
    for line in text.lines() {
        match (&mut open, line.strip_prefix("```sh ")) {
            (None, Some(host)) => open = Some(Block { host: host.trim().to_string(), lines: Vec::new() }),
            (Some(_), _) if line.trim() == "```" => out.extend(open.take()),
            (Some(b), _) => b.lines.push(line.to_string()),
            (None, None) => {}
        }
    }
    assert!(open.is_none(), "an unclosed block in docs/deploy.md");
    out
}

/// An agent or a block's shell, killed with everything it started when dropped.
struct Group(Child);

impl Drop for Group {
    fn drop(&mut self) {
        let _ = Command::new("kill").args(["-s", "KILL", "--", &format!("-{}", self.0.id())]).status();
        let _ = self.0.wait();
    }
}

#[test]
fn the_deploy_walkthrough_runs_as_written() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let doc = std::fs::read_to_string(root.join("docs/deploy.md")).expect("docs/deploy.md");
    let walk = blocks(&doc);
    let hosts: Vec<&str> = walk.iter().map(|b| b.host.as_str()).collect();
    for needed in ["build", "router", "robot", "workstation"] {
        assert!(hosts.contains(&needed), "docs/deploy.md has no ```sh {needed}``` block");
    }
    let net = Netns::up();
    let scratch = Scratch::new("deploy");
    // `acr` and `zenohd` on the PATH, as step 1 says; each machine a folder of its own.
    let bin = scratch.0.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    std::os::unix::fs::symlink(env!("CARGO_BIN_EXE_acr"), bin.join("acr")).unwrap();
    std::os::unix::fs::symlink(zenohd(), bin.join("zenohd")).unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let home = |host: &str| -> PathBuf {
        let dir = scratch.0.join(host);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    };
    let mut env: HashMap<String, Vec<(String, String)>> = HashMap::new();
    let mut agents = Vec::new();
    let mut ran = 0;
    for block in &walk {
        let (ns, addressed) = match block.host.as_str() {
            "build" => {
                check_build_block(&root, &block.lines);
                continue;
            }
            "router" => ("router", block.lines.iter().map(|l| router_line(l)).collect::<Vec<_>>()),
            "robot" => ("rig", block.lines.iter().map(|l| l.replace(DOC_ROUTER, RIG_SIDE)).collect()),
            "workstation" => ("ws", block.lines.iter().map(|l| l.replace(DOC_ROUTER, WS_SIDE)).collect()),
            other => panic!("docs/deploy.md: a block for host {other:?} (build, router, robot, workstation)"),
        };
        let code: Vec<&String> =
            addressed.iter().filter(|l| !l.trim().is_empty() && !l.trim().starts_with('#')).collect();
        let shell = |script: &str| {
            let mut c = net.command(ns, Path::new("bash"));
            c.args(["-c", script]).current_dir(home(&block.host)).env("PATH", &path).env("ACR_LOG", "warn");
            for (k, v) in env.get(&block.host).into_iter().flatten() {
                c.env(k, v);
            }
            std::os::unix::process::CommandExt::process_group(&mut c, 0);
            c
        };
        if code.iter().all(|l| l.trim_start().starts_with("export ")) {
            for line in code {
                let (name, value) = line.trim_start()["export ".len()..].split_once('=').expect("export NAME=VALUE");
                env.entry(block.host.clone()).or_default().push((name.into(), value.trim_matches('"').into()));
            }
        } else if code.iter().all(|l| l.trim_end().ends_with('&')) {
            for line in code {
                let agent = line.trim_end().trim_end_matches('&');
                let child = shell(&format!("exec {agent}")).stdout(Stdio::null()).stderr(Stdio::inherit()).spawn();
                agents.push(Group(child.expect("start an agent")));
            }
            if block.host == "router" {
                net.wait_for("rig", RIG_SIDE, 7447);
                net.wait_for("ws", WS_SIDE, 7447);
            }
        } else {
            let script = format!("set -euo pipefail\n{}", addressed.join("\n"));
            let child = shell(&script).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("run a block");
            let out = finish(child, BLOCK_LIMIT);
            assert!(
                out.status.success(),
                "docs/deploy.md, {} block:\n{}\n{}",
                block.host,
                addressed.join("\n"),
                describe(&out)
            );
            ran += 1;
        }
    }
    assert!(ran >= 5, "{ran} blocks of tools ran");
    // What the walkthrough promised: every job converged, and the robot listens on nothing.
    for rig in ["r1", "r2", "r3"] {
        let summary = json(&home("workstation").join(format!("out/{rig}/summary.json")).to_string_lossy());
        assert_eq!(summary["converged"], true, "{rig}: {summary}");
    }
    let listening = net.command("rig", Path::new("ss")).args(["-H", "-ltn"]).output().expect("ss");
    assert!(
        String::from_utf8_lossy(&listening.stdout).trim().is_empty(),
        "the robot listens: {}",
        describe(&listening)
    );
    drop(agents);
}

/// The router listens on both of its addresses where the doc's workstation has one.
fn router_line(line: &str) -> String {
    let doc = format!("-l tcp/{DOC_ROUTER}:7447");
    assert!(!line.contains(DOC_ROUTER) || line.contains(&doc), "a router line this test cannot address: {line}");
    line.replace(&doc, &format!("-l tcp/{RIG_SIDE}:7447 -l tcp/{WS_SIDE}:7447"))
}

/// The build block is what CI checks: the edge configuration of .ci/run and the zenohd of
/// ops/setup.sh.
fn check_build_block(root: &Path, lines: &[String]) {
    let ci = std::fs::read_to_string(root.join(".ci/run")).expect(".ci/run");
    let setup = std::fs::read_to_string(root.join("ops/setup.sh")).expect("ops/setup.sh");
    let version = setup.lines().find_map(|l| l.strip_prefix("ZENOHD_VERSION=")).expect("ZENOHD_VERSION in setup.sh");
    for line in lines.iter().map(|l| l.trim()).filter(|l| !l.is_empty()) {
        if line.contains("--no-default-features") {
            // CI type-checks this configuration (`cargo clippy -p acr --no-default-features`).
            assert_eq!(line, "cargo build -p acr --no-default-features", "an unchecked edge build line");
            assert!(ci.contains("-p acr --no-default-features"), ".ci/run does not check the edge build");
        } else if line.starts_with("cargo install zenohd") {
            assert!(line.contains(&format!("--version {version}")), "`{line}`: setup.sh installs zenohd {version}");
        } else {
            assert_eq!(line, "ops/setup.sh && cargo build --release -p acr", "an unchecked build line");
        }
    }
}
