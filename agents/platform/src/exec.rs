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
//!   radians) about the hand's origin.
//!
//! A child that dies, stays silent past the timeout, or answers with anything else during a move
//! leaves the move's outcome unknown ([`MotionDriverError::Unknown`]): the child is killed, the motion
//! reported `unknown` (the job ends; the id is never sent again), and a new child is started only
//! when the next motion comes, which is the next job's. `ok: false` with `moved: false` is a
//! refusal before anything moved; `ok: false` otherwise is a failure that may have moved the hand.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::Duration;

use nalgebra::Isometry3;
use serde::Deserialize;
use thiserror::Error;

use crate::{Executed, MotionDriverError, PlatformDriver};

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
        /// The line it answered.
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
        /// The child's words.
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
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<std::io::Result<String>>,
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The exec driver: the child and how to start it again.
pub struct ExecDriver {
    command: Vec<String>,
    timeouts: ExecTimeouts,
    running: Option<Running>,
    next_id: u64,
}

impl ExecDriver {
    /// Start `command` and check that it answers `state`; home the platform if `home`.
    pub fn start(command: Vec<String>, timeouts: ExecTimeouts, home: bool) -> Result<Self, ExecError> {
        if command.is_empty() {
            return Err(ExecError::NoCommand);
        }
        let mut driver = ExecDriver { command, timeouts, running: None, next_id: 1 };
        driver.spawn()?;
        if home {
            driver.simple("home")?;
        }
        Ok(driver)
    }

    fn program(&self) -> String {
        self.command[0].clone()
    }

    fn spawn(&mut self) -> Result<(), ExecError> {
        let mut child = Command::new(&self.command[0])
            .args(&self.command[1..])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| ExecError::Spawn { program: self.program(), source })?;
        let (stdin, stdout) = match (child.stdin.take(), child.stdout.take()) {
            (Some(i), Some(o)) => (i, o),
            _ => return Err(ExecError::Exited { program: self.program() }),
        };
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let failed = line.is_err();
                if tx.send(line).is_err() || failed {
                    break;
                }
            }
        });
        self.running = Some(Running { child, stdin, lines });
        tracing::info!(program = %self.program(), "exec driver started");
        self.simple("state")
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
            Ok(Ok(line)) => line,
            Err(RecvTimeoutError::Timeout) => return Err(ExecError::Silent { program, op, timeout }),
            Ok(Err(_)) | Err(RecvTimeoutError::Disconnected) => return Err(ExecError::Exited { program }),
        };
        serde_json::from_str(&line).map_err(|e| ExecError::Garbage { program, op, line, why: e.to_string() })
    }

    /// `state` or `home`: an answer with `ok: true`, within the start timeout.
    fn simple(&mut self, op: &'static str) -> Result<(), ExecError> {
        let answer = self.ask(&serde_json::json!({ "op": op }), op, self.timeouts.start).inspect_err(|_| {
            self.running = None;
        })?;
        if !answer.ok {
            let error = answer.error.unwrap_or_default();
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
            // Killed: a child that lost track of a move must not finish it later.
            driver.running = None;
            MotionDriverError::Unknown(why)
        };
        let answer = match self.ask(&request, "move", self.timeouts.motion) {
            Ok(a) => a,
            Err(e) => return Err(unknown(self, e.to_string())),
        };
        if answer.id != Some(id) {
            let why = format!("driver {:?} answered move {id} for move {:?}", self.program(), answer.id);
            return Err(unknown(self, why));
        }
        match (answer.ok, answer.moved) {
            (true, _) => Ok(Executed::default()),
            (false, Some(false)) => Err(MotionDriverError::NotSent(answer.error.unwrap_or_else(|| "refused".into()))),
            (false, _) => Err(MotionDriverError::Failed(answer.error.unwrap_or_else(|| "move failed".into()))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A child written in shell, answering as the script says.
    fn sh(script: &str, motion: Duration) -> Result<ExecDriver, ExecError> {
        let timeouts = ExecTimeouts { start: Duration::from_secs(5), motion };
        ExecDriver::start(vec!["sh".into(), "-c".into(), script.into()], timeouts, false)
    }

    const STATE_OK: &str = "read l; echo '{\"ok\": true}'; ";

    fn step() -> Isometry3<f64> {
        Isometry3::translation(0.01, 0.0, 0.0)
    }

    #[test]
    fn a_child_that_answers_moves() {
        let script = format!("{STATE_OK} while read l; do id=$(echo \"$l\" | sed 's/.*\"id\":\\([0-9]*\\).*/\\1/'); echo \"{{\\\"id\\\": $id, \\\"ok\\\": true}}\"; done");
        let mut d = sh(&script, Duration::from_secs(5)).unwrap();
        assert_eq!(d.execute(&step()), Ok(Executed::default()));
        assert_eq!(d.execute(&step()), Ok(Executed::default()));
    }

    #[test]
    fn death_silence_and_garbage_leave_the_outcome_unknown() {
        let died = format!("{STATE_OK} read l; exit 3");
        let silent = format!("{STATE_OK} read l; sleep 30");
        let garbage = format!("{STATE_OK} read l; echo 'moving...'");
        for (script, words) in [(died, "exited"), (silent, "did not answer"), (garbage, "moving...")] {
            let mut d = sh(&script, Duration::from_millis(500)).unwrap();
            match d.execute(&step()) {
                Err(MotionDriverError::Unknown(why)) => assert!(why.contains(words), "{why}"),
                other => panic!("{script}: {other:?}"),
            }
            assert!(d.running.is_none(), "the child is killed, restarted only for the next motion");
        }
    }

    #[test]
    fn refusals_and_failures_are_told_apart() {
        let refuses = format!("{STATE_OK} read l; echo '{{\"id\": 1, \"ok\": false, \"moved\": false, \"error\": \"estop\"}}'; read l; echo '{{\"id\": 2, \"ok\": false, \"error\": \"jammed\"}}'; sleep 5");
        let mut d = sh(&refuses, Duration::from_secs(5)).unwrap();
        assert_eq!(d.execute(&step()), Err(MotionDriverError::NotSent("estop".into())));
        assert_eq!(d.execute(&step()), Err(MotionDriverError::Failed("jammed".into())));
    }

    #[test]
    fn a_child_that_does_not_start_is_an_error_before_serving() {
        assert!(matches!(sh("exit 1", Duration::from_secs(1)), Err(ExecError::Exited { .. })));
        assert!(matches!(
            sh("read l; echo '{\"ok\": false, \"error\": \"no power\"}'", Duration::from_secs(1)),
            Err(ExecError::Refused { .. })
        ));
        assert!(matches!(ExecDriver::start(vec![], ExecTimeouts::default(), false), Err(ExecError::NoCommand)));
        assert!(matches!(
            ExecDriver::start(vec!["/nonexistent/driver".into()], ExecTimeouts::default(), false),
            Err(ExecError::Spawn { .. })
        ));
    }
}
