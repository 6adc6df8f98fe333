//! Suite files are checked before any scenario runs: a wrong scene, a number that is not finite
//! or a misspelt field is refused at once, and the error names the file, the scenario and the
//! field (before, `scene = "kitchen"` waited 30 s for a platform and an infinite hand-eye angle
//! ran into "too few features").

use std::path::{Path, PathBuf};

use acr_bench::suite::read_suite;

const GOOD: &str = r#"
[[scenario]]
scene = "desk"
seed = 1
rotate_deg = 5.0
axis = [0.0, 1.0, 0.0]
translate_mm = [10.0, 0.0, 0.0]
"#;

/// The error of reading a suite whose second scenario is `second`, with the file's path.
fn error_of(name: &str, second: &str) -> (String, PathBuf) {
    let dir = std::env::temp_dir().join(format!("acr-suite-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("suite.toml");
    std::fs::write(&path, format!("{GOOD}\n[[scenario]]\n{second}\n")).expect("write suite");
    let err = format!("{:#}", read_suite(&path).expect_err("the suite is refused"));
    let _ = std::fs::remove_dir_all(&dir);
    (err, path)
}

fn assert_names(err: &str, path: &Path, field: &str) {
    assert!(err.contains(&path.display().to_string()), "names the file: {err}");
    assert!(err.contains(field), "names the field {field}: {err}");
}

#[test]
fn an_unknown_scene_is_refused_with_file_scenario_and_field() {
    let (err, path) = error_of(
        "kitchen",
        "scene = \"kitchen\"\nseed = 2\nrotate_deg = 5.0\naxis = [0.0, 1.0, 0.0]\ntranslate_mm = [0.0, 0.0, 0.0]",
    );
    assert_names(&err, &path, "field scene");
    assert!(err.contains("scenario 2"), "names the scenario: {err}");
    assert!(err.contains("kitchen"), "{err}");
}

#[test]
fn a_missing_capture_folder_is_refused_up_front() {
    let (err, path) = error_of(
        "missing",
        "scene = \"rgbd:no/such/folder\"\nseed = 2\nrotate_deg = 5.0\naxis = [0.0, 1.0, 0.0]\ntranslate_mm = [0.0, 0.0, 0.0]",
    );
    assert_names(&err, &path, "does not exist");
    assert!(err.contains("scenario 2"), "{err}");
}

#[test]
fn numbers_that_are_not_finite_are_refused_by_field() {
    let (err, path) = error_of(
        "inf",
        "scene = \"desk\"\nseed = 2\nhand_eye_deg = inf\nrotate_deg = 5.0\naxis = [0.0, 1.0, 0.0]\ntranslate_mm = [0.0, 0.0, 0.0]",
    );
    assert_names(&err, &path, "field hand_eye_deg");
    let (err, path) = error_of(
        "nan",
        "scene = \"desk\"\nseed = 2\nrotate_deg = nan\naxis = [0.0, 1.0, 0.0]\ntranslate_mm = [0.0, 0.0, 0.0]",
    );
    assert_names(&err, &path, "field rotate_deg");
    let (err, path) = error_of(
        "axis",
        "scene = \"desk\"\nseed = 2\nrotate_deg = 5.0\naxis = [0.0, 0.0, 0.0]\ntranslate_mm = [0.0, 0.0, 0.0]",
    );
    assert_names(&err, &path, "field axis");
}

#[test]
fn a_misspelt_field_is_refused() {
    let (err, path) = error_of(
        "typo",
        "scene = \"desk\"\nseed = 2\nrotate_degs = 5.0\naxis = [0.0, 1.0, 0.0]\ntranslate_mm = [0.0, 0.0, 0.0]",
    );
    assert_names(&err, &path, "rotate_degs");
}

#[test]
fn a_good_suite_reads() {
    let dir = std::env::temp_dir().join(format!("acr-suite-{}-good", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("suite.toml");
    std::fs::write(&path, GOOD).expect("write suite");
    let suite = read_suite(&path).expect("a good suite");
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(suite.len(), 1);
    assert_eq!(suite[0].scene, "desk");
}
