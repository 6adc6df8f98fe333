//! The Python interpreters the tests judge acr by: `python3` with `mcap`, and the ROS 2 venv.

use std::path::{Path, PathBuf};
use std::process::Command;

/// `python3` with the `mcap` package, as `ops/setup.sh --tests` installs it; its absence fails
/// the test that needs it.
pub fn python_mcap() -> Command {
    let probe = Command::new("python3").args(["-c", "import mcap"]).output();
    assert!(
        probe.map(|o| o.status.success()).unwrap_or(false),
        "python3 with the mcap package not found: run `ops/setup.sh --tests`"
    );
    Command::new("python3")
}

/// The Python of the venv `ops/setup.sh --tests` makes for the ROS 2 compatibility tests (rosbags,
/// eclipse-zenoh, xxhash): `$ACR_TEST_VENV/bin/python`, by default under ~/.cache/acr/test-venv.
/// Its absence fails the test that needs it.
pub fn ros_python() -> Command {
    let venv = std::env::var_os("ACR_TEST_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(&std::env::var_os("HOME").expect("HOME")).join(".cache/acr/test-venv"));
    let python = venv.join("bin/python");
    let probe = Command::new(&python).args(["-c", "import rosbags, zenoh, xxhash"]).output();
    assert!(
        probe.map(|o| o.status.success()).unwrap_or(false),
        "{} with rosbags, eclipse-zenoh and xxhash not found: run `ops/setup.sh --tests`",
        python.display()
    );
    Command::new(python)
}

/// A file of tests/ros2/ (the Python side of the ROS 2 tests).
pub fn ros_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/ros2").join(name)
}
