//! The exec child runs in a process group of its own (the group's id is the child's pid), so
//! that whatever it started, a `sh` wrapper's real driver or a forked helper, ends with it: the
//! whole group is killed, and it counts as gone only once no process of it can run any more.

use std::process::Child;
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::sys::signal::{killpg, Signal};
use nix::sys::wait::{waitpid, WaitPidFlag, WaitStatus};
use nix::unistd::Pid;

/// How long a killed child's process group may take to be gone before no new child is started.
pub const GROUP_EXIT_WAIT: Duration = Duration::from_secs(2);

/// How often a killed group is looked at while it goes.
const POLL: Duration = Duration::from_millis(5);

/// The process group of a child started with `process_group(0)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Group(Pid);

impl Group {
    /// The group `child` leads (None for a pid beyond `i32`, which no kernel hands out).
    pub(super) fn of(child: &Child) -> Option<Self> {
        i32::try_from(child.id()).ok().map(|pid| Group(Pid::from_raw(pid)))
    }

    /// The group's id, for messages.
    pub(super) fn id(&self) -> i32 {
        self.0.as_raw()
    }

    /// SIGKILL to every process of the group. Sent while the leader is not reaped yet, so the
    /// id cannot name another group; a group already gone is no error.
    pub(super) fn kill(&self) {
        let _ = killpg(self.0, Signal::SIGKILL);
    }

    /// Whether no process of the group can run: none left (signal 0 finds nobody), or only
    /// zombies (an init that does not reap orphans, as in many containers, leaves the killed
    /// grandchildren as zombies for ever). Reaps this process's own children in the group first.
    pub(super) fn gone(&self) -> bool {
        let members = Pid::from_raw(-self.0.as_raw());
        while let Ok(status) = waitpid(members, Some(WaitPidFlag::WNOHANG)) {
            if status == WaitStatus::StillAlive {
                break;
            }
        }
        match killpg(self.0, None) {
            Err(Errno::ESRCH) => true,
            _ => !has_running_member(self.0.as_raw()),
        }
    }

    /// Wait up to `within` for the group to be gone; whether it is.
    pub(super) fn wait_gone(&self, within: Duration) -> bool {
        let deadline = Instant::now() + within;
        loop {
            if self.gone() {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(POLL);
        }
    }
}

/// Whether a process of group `pgid` that is not a zombie is listed in /proc (true when /proc
/// cannot be read: then nobody can tell, and the group is taken to be there).
fn has_running_member(pgid: i32) -> bool {
    let Ok(entries) = std::fs::read_dir("/proc") else { return true };
    entries.filter_map(Result::ok).any(|entry| {
        let is_pid = entry.file_name().to_str().is_some_and(|n| n.bytes().all(|b| b.is_ascii_digit()));
        // A process that ended between the listing and the read is not running.
        let stat =
            if is_pid { std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default() } else { String::new() };
        // `pid (comm) state ppid pgrp ...`: comm may hold spaces and parentheses, so after the last `)`.
        let mut fields = stat.rsplit_once(')').map(|(_, rest)| rest).unwrap_or_default().split_whitespace();
        match (fields.next(), fields.nth(1)) {
            (Some(state), Some(group)) => group == pgid.to_string() && !matches!(state, "Z" | "X"),
            _ => false,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::CommandExt;
    use std::process::Command;

    #[test]
    fn a_live_group_is_not_gone_and_a_killed_one_goes() {
        let mut child = Command::new("sleep").arg("30").process_group(0).spawn().unwrap();
        let group = Group::of(&child).unwrap();
        assert!(!group.wait_gone(Duration::from_millis(100)), "sleep runs");
        group.kill();
        assert!(group.wait_gone(GROUP_EXIT_WAIT));
        let _ = child.wait();
    }
}
