//! `acr platform --driver exec -- COMMAND [ARGS]`: any platform behind a child process that
//! speaks JSON lines on stdin and stdout (docs/drivers.md has the protocol and a complete Python
//! example for an HTTP platform). One request per line, one answer per line:
//!
//! - `{"op": "state"}` → `{"ok": true}`: asked once after each start, to see the child is up;
//! - `{"op": "home"}` → `{"ok": true}`: only when acr is told to home the platform at start;
//! - `{"op": "move", "id": 7, "rotation": [rx, ry, rz], "translation": [x, y, z]}` →
//!   `{"id": 7, "ok": true}` once the hand has settled, or `{"id": 7, "ok": false, "moved":
//!   false, "error": "..."}`. The motion is `before_from_after` in the hand frame: translate
//!   by `translation` (metres) then rotate by the rotation vector `rotation` (axis times angle,
//!   radians) about the hand's origin. Each child's move ids count from 1.
//!
//! A child that dies, stays silent past the timeout, prints a line longer than
//! [`MAX_LINE_BYTES`], or answers with anything else during a move leaves the move's outcome
//! unknown ([`MotionDriverError::Unknown`]): the child is killed, the motion reported `unknown` (the
//! job ends; the id is never sent again), and a new child is started only when the next motion
//! comes, which is the next job's. `ok: false` with `moved: false` is a refusal before anything
//! moved; `ok: false` otherwise is a failure that may have moved the hand.
//!
//! The child runs in a process group of its own, and is killed with the whole group (whatever
//! it forked, a `sh` wrapper's real driver included), when it fails and when the driver is
//! dropped; no new child starts while a killed group is still there ([`ExecError::Lingering`]).
//! What the child says is passed on clipped to [`MAX_REASON_BYTES`].

mod group;
mod lines;

use std::io::Write;
use std::os::unix::process::CommandExt;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::Duration;

use nalgebra::Isometry3;
use serde::Deserialize;
use thiserror::Error;

use crate::{Executed, MotionDriverError, PlatformDriver};
use group::Group;
pub use group::GROUP_EXIT_WAIT;
use lines::{clip, Received};
pub use lines::{MAX_LINE_BYTES, MAX_REASON_BYTES};

/// How long a child may take to answer.
#[derive(Clone, Debug)]
pub struct ExecTimeouts {
    /// To answer `state` (and `home`) after it starts.
    pub start: Duration,
    /// To answer a move: the slowest motion the platform makes, settling included.
    pub motion: Duration,
}

impl Default for ExecTimeouts {
    fn default() -> Self {
        ExecTimeouts { start: Duration::from_secs(10), motion: Duration::from_secs(30) }
    }
}

/// A child that cannot serve as a driver.
#[derive(Debug, Error)]
pub enum ExecError {
    /// No command to run.
    #[error("no driver command given (acr platform --driver exec -- COMMAND [ARGS])")]
    NoCommand,
    /// The child could not be started.
    #[error("starting driver {program:?}: {source}")]
    Spawn {
        /// The driver's program.
        program: String,
        /// Why not.
        source: std::io::Error,
    },
    /// The child did not answer in time.
    #[error("driver {program:?} did not answer {op} within {timeout:?}")]
    Silent {
        /// The driver's program.
        program: String,
        /// The request unanswered.
        op: &'static str,
        /// How long it was waited for.
        timeout: Duration,
    },
    /// The child is gone.
    #[error("driver {program:?} exited or closed its output")]
    Exited {
        /// The driver's program.
        program: String,
    },
    /// The child answered something that is no answer.
    #[error("driver {program:?} answered {op} with {line:?}: {why}")]
    Garbage {
        /// The driver's program.
        program: String,
        /// The request.
        op: &'static str,
        /// The line it answered (clipped).
        line: String,
        /// Why it is no answer.
        why: String,
    },
    /// The child said no.
    #[error("driver {program:?} refused {op}: {error}")]
    Refused {
        /// The driver's program.
        program: String,
        /// The request.
        op: &'static str,
        /// The child's words (clipped).
        error: String,
    },
    /// The request could not be written to the child.
    #[error("writing to driver {program:?}: {source}")]
    Write {
        /// The driver's program.
        program: String,
        /// Why not.
        source: std::io::Error,
    },
    /// The child printed a line longer than [`MAX_LINE_BYTES`] (read no further): a protocol
    /// error, the child is killed.
    #[error("driver {program:?} answered {op} with a line longer than {limit} bytes")]
    LineTooLong {
        /// The driver's program.
        program: String,
        /// The request.
        op: &'static str,
        /// The limit, in bytes.
        limit: usize,
    },
    /// A killed child's process group was still there [`GROUP_EXIT_WAIT`] later: no new child
    /// is started while it may still move the platform.
    #[error(
        "driver {program:?}: process group {group} is still running after it was killed; no new driver is started"
    )]
    Lingering {
        /// The driver's program.
        program: String,
        /// The process group id.
        group: i32,
    },
}

/// One answer line. Unknown fields are ignored, so a child may say more.
#[derive(Debug, Deserialize)]
struct Answer {
    ok: bool,
    #[serde(default)]
    id: Option<u64>,
    #[serde(default)]
    moved: Option<bool>,
    #[serde(default)]
    error: Option<String>,
}

struct Running {
    /// Kept for its handles; it is reaped through its group.
    _child: Child,
    group: Group,
    stdin: ChildStdin,
    lines: Receiver<Received>,
    /// The group was killed and waited for.
    ended: bool,
}

impl Running {
    /// Kill the child's whole group and wait up to [`GROUP_EXIT_WAIT`]; whether it is gone.
    fn end(&mut self) -> bool {
        self.ended = true;
        self.group.kill();
        self.group.wait_gone(GROUP_EXIT_WAIT)
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if !self.ended && !self.end() {
            tracing::warn!(group = self.group.id(), "exec driver's process group still running after it was killed");
        }
    }
}

/// The exec driver: the child and how to start it again.
pub struct ExecDriver {
    command: Vec<String>,
    timeouts: ExecTimeouts,
    running: Option<Running>,
    /// A killed child's group that was not gone in time: no child starts before it is.
    lingering: Option<Group>,
    /// The running child's next move id (each child's count from 1).
    next_id: u64,
}

impl ExecDriver {
    /// Start `command` and check that it answers `state`; home the platform if `home`.
    pub fn start(command: Vec<String>, timeouts: ExecTimeouts, home: bool) -> Result<Self, ExecError> {
        if command.is_empty() {
            return Err(ExecError::NoCommand);
        }
        let mut driver = ExecDriver { command, timeouts, running: None, lingering: None, next_id: 1 };
        driver.spawn()?;
        if home {
            driver.simple("home")?;
        }
        Ok(driver)
    }

    fn program(&self) -> String {
        self.command[0].clone()
    }

    /// Start a child in a process group of its own, once no killed group is left, and ask it `state`.
    fn spawn(&mut self) -> Result<(), ExecError> {
        if let Some(group) = self.lingering {
            if !group.wait_gone(GROUP_EXIT_WAIT) {
                return Err(ExecError::Lingering { program: self.program(), group: group.id() });
            }
            self.lingering = None;
        }
        let mut child = Command::new(&self.command[0])
            .args(&self.command[1..])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .map_err(|source| ExecError::Spawn { program: self.program(), source })?;
        let (stdin, stdout, group) = match (child.stdin.take(), child.stdout.take(), Group::of(&child)) {
            (Some(i), Some(o), Some(g)) => (i, o, g),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(ExecError::Exited { program: self.program() });
            }
        };
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || lines::forward(stdout, &tx));
        self.running = Some(Running { _child: child, group, stdin, lines, ended: false });
        self.next_id = 1;
        tracing::info!(program = %self.program(), group = group.id(), "exec driver started");
        self.simple("state")
    }

    /// Kill the running child's group, if any; one that does not go in time is kept in
    /// `lingering`, and no child starts before it is gone.
    fn stop(&mut self) {
        if let Some(mut running) = self.running.take() {
            if !running.end() {
                tracing::warn!(program = %self.program(), group = running.group.id(), "exec driver's process group still running after it was killed");
                self.lingering = Some(running.group);
            }
        }
    }

    /// Send one request line and wait up to `timeout` for the answer line.
    fn ask(&mut self, request: &serde_json::Value, op: &'static str, timeout: Duration) -> Result<Answer, ExecError> {
        let program = self.program();
        let running = self.running.as_mut().ok_or(ExecError::Exited { program: program.clone() })?;
        let mut line = request.to_string();
        line.push('\n');
        running.stdin.write_all(line.as_bytes()).and_then(|()| running.stdin.flush()).map_err(|source| match source
            .kind()
        {
            std::io::ErrorKind::BrokenPipe => ExecError::Exited { program: program.clone() },
            _ => ExecError::Write { program: program.clone(), source },
        })?;
        let line = match running.lines.recv_timeout(timeout) {
            Ok(Received::Line(line)) => line,
            Ok(Received::TooLong) => return Err(ExecError::LineTooLong { program, op, limit: MAX_LINE_BYTES }),
            Err(RecvTimeoutError::Timeout) => return Err(ExecError::Silent { program, op, timeout }),
            Ok(Received::Unreadable) | Err(RecvTimeoutError::Disconnected) => {
                return Err(ExecError::Exited { program })
            }
        };
        serde_json::from_str(&line).map_err(|e| ExecError::Garbage {
            program,
            op,
            line: clip(&line),
            why: e.to_string(),
        })
    }

    /// `state` or `home`: an answer with `ok: true`, within the start timeout. A child that
    /// does not give it is killed.
    fn simple(&mut self, op: &'static str) -> Result<(), ExecError> {
        let answer =
            self.ask(&serde_json::json!({ "op": op }), op, self.timeouts.start).inspect_err(|_| self.stop())?;
        if !answer.ok {
            self.stop();
            let error = clip(&answer.error.unwrap_or_default());
            return Err(ExecError::Refused { program: self.program(), op, error });
        }
        Ok(())
    }
}

impl PlatformDriver for ExecDriver {
    fn execute(&mut self, hand_motion: &Isometry3<f64>) -> Result<Executed, MotionDriverError> {
        if self.running.is_none() {
            // The previous child failed during an earlier job (which then ended): a new one.
            self.spawn().map_err(|e| MotionDriverError::NotSent(e.to_string()))?;
        }
        let id = self.next_id;
        self.next_id += 1;
        let r = hand_motion.rotation.scaled_axis();
        let t = hand_motion.translation.vector;
        let request =
            serde_json::json!({"op": "move", "id": id, "rotation": [r.x, r.y, r.z], "translation": [t.x, t.y, t.z]});
        let unknown = |driver: &mut ExecDriver, why: String| {
            // Killed with its whole group: a child that lost track of a move must not finish it later.
            driver.stop();
            MotionDriverError::Unknown(why)
        };
        let answer = match self.ask(&request, "move", self.timeouts.motion) {
            Ok(a) => a,
            Err(e) => return Err(unknown(self, e.to_string())),
        };
        if answer.id != Some(id) {
            let answered = answer.id.map_or_else(|| "without an id".to_string(), |other| format!("move {other}"));
            let why = format!("driver {:?} answered {answered} for move {id}", self.program());
            return Err(unknown(self, why));
        }
        let error = |default: &str| answer.error.as_deref().map_or_else(|| default.to_string(), clip);
        match (answer.ok, answer.moved) {
            (true, _) => Ok(Executed::default()),
            (false, Some(false)) => Err(MotionDriverError::NotSent(error("refused"))),
            (false, _) => Err(MotionDriverError::Failed(error("move failed"))),
        }
    }
}

#[cfg(test)]
mod tests;
