//! The exec driver against small shell children.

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

/// A file in the temp dir for `test`, absent.
fn scratch(test: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("acr-exec-{}-{test}", std::process::id()));
    let _ = std::fs::remove_file(&path);
    path
}

/// Shell that forks a grandchild (which writes its pid to `file`, then sleeps for 30 s in the
/// child's process group) and goes on only once the pid is written: whatever the child answers
/// next, the grandchild exists.
fn grandchild(file: &std::path::Path) -> String {
    let f = file.display();
    format!("sh -c 'echo $$ > {f}; exec sleep 30' & while [ ! -s {f} ]; do :; done; ")
}

/// Whether the process whose pid `file` holds can still run (it is listed and not a zombie:
/// this machine's init does not reap orphans).
fn still_runs(file: &std::path::Path) -> bool {
    let pid = std::fs::read_to_string(file).expect("the grandchild wrote its pid");
    let stat = std::fs::read_to_string(format!("/proc/{}/stat", pid.trim())).unwrap_or_default();
    let state = stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next());
    let _ = std::fs::remove_file(file);
    state.is_some_and(|s| !matches!(s, "Z" | "X"))
}

#[test]
fn a_forked_grandchild_dies_with_a_child_whose_move_is_unknown() {
    let file = scratch("grandchild-unknown");
    // The move is answered with garbage once the grandchild is there: the outcome is unknown.
    let script = format!("{STATE_OK} read l; {} echo garbage; sleep 30", grandchild(&file));
    let mut d = sh(&script, Duration::from_secs(5)).unwrap();
    assert!(matches!(d.execute(&step()), Err(MotionDriverError::Unknown(_))));
    // The driver waited for the group to go before it answered.
    assert!(!still_runs(&file), "the grandchild outlived its child's unknown move");
}

#[test]
fn a_forked_grandchild_dies_when_the_driver_is_dropped() {
    let file = scratch("grandchild-drop");
    let d = sh(&format!("{} {STATE_OK} sleep 30", grandchild(&file)), Duration::from_secs(5)).unwrap();
    drop(d);
    assert!(!still_runs(&file), "the grandchild outlived the driver");
}

#[test]
fn no_child_starts_while_a_killed_group_is_still_there() {
    let script = format!("{STATE_OK} while read l; do echo '{{\"id\": 1, \"ok\": true}}'; done");
    let mut d = sh(&script, Duration::from_secs(5)).unwrap();
    d.stop();
    // A group that does not go: one this test started, and kills only later.
    let mut other = Command::new("sleep").arg("30").process_group(0).spawn().unwrap();
    d.lingering = Group::of(&other);
    match d.execute(&step()) {
        Err(MotionDriverError::NotSent(why)) => assert!(why.contains("still running after it was killed"), "{why}"),
        other => panic!("{other:?}"),
    }
    assert!(d.running.is_none(), "no child was started");
    d.lingering.unwrap().kill();
    assert_eq!(d.execute(&step()), Ok(Executed::default()), "once it is gone, a new child serves");
    let _ = other.wait();
}

#[test]
fn a_line_past_the_limit_is_a_protocol_error_and_the_child_text_is_clipped() {
    let huge = format!("{STATE_OK} read l; head -c 8000000 /dev/zero | tr '\\0' x; echo; sleep 30");
    let mut d = sh(&huge, Duration::from_secs(5)).unwrap();
    match d.execute(&step()) {
        Err(MotionDriverError::Unknown(why)) => {
            assert!(why.contains(&format!("a line longer than {MAX_LINE_BYTES} bytes")), "{}", clip(&why));
            assert!(why.len() < 200, "{}", clip(&why));
        }
        other => panic!("{:?}", other.map_err(|e| clip(&e.to_string()))),
    }
    let long_error = format!(
        "{STATE_OK} read l; printf '{{\"id\": 1, \"ok\": false, \"moved\": false, \"error\": \"%s\"}}\\n' $(head -c 20000 /dev/zero | tr '\\0' e); sleep 30"
    );
    let mut d = sh(&long_error, Duration::from_secs(5)).unwrap();
    match d.execute(&step()) {
        Err(MotionDriverError::NotSent(why)) => {
            assert!(why.starts_with(&"e".repeat(MAX_REASON_BYTES)) && why.ends_with("(19488 more bytes cut)"), "{why}");
        }
        other => panic!("{:?}", other.map_err(|e| clip(&e.to_string()))),
    }
}

#[test]
fn a_wrong_id_is_told_the_right_way_round() {
    for (answer, words) in [
        ("{\"id\": 101, \"ok\": true}", "answered move 101 for move 1"),
        ("{\"ok\": true}", "answered without an id for move 1"),
    ] {
        let mut d = sh(&format!("{STATE_OK} read l; echo '{answer}'; sleep 30"), Duration::from_secs(5)).unwrap();
        match d.execute(&step()) {
            Err(MotionDriverError::Unknown(why)) => assert_eq!(why, format!("driver \"sh\" {words}")),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn each_new_child_counts_its_move_ids_from_1() {
    // Always answers id 1: right for each child's first move only.
    let script = format!("{STATE_OK} while read l; do echo '{{\"id\": 1, \"ok\": true}}'; done");
    let mut d = sh(&script, Duration::from_secs(5)).unwrap();
    assert_eq!(d.execute(&step()), Ok(Executed::default()));
    assert!(
        matches!(d.execute(&step()), Err(MotionDriverError::Unknown(_))),
        "move 2 answered as 1: the child is killed"
    );
    assert_eq!(d.execute(&step()), Ok(Executed::default()), "the new child's first move is its move 1");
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
