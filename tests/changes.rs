//! Change detection end to end: `acr demo --changes`, `acr relocalize --changes` across processes
//! over Zenoh on loopback (a sim that edits its scene after the reference, with new light), `acr
//! changes` refusing what it cannot compare, and `acr bench changes` writing its JSON. Bounds are
//! the targets where they apply (docs/changes.md): F1 >= 0.8, false changes <= 0.1%.

mod support;

use std::time::Duration;
use support::*;

const JOB_LIMIT: Duration = Duration::from_secs(240);
const QUICK: Duration = Duration::from_secs(60);

/// The numbers after `label` on the line that holds it, e.g. `F1 0.994`.
fn figure(stdout: &str, label: &str) -> f64 {
    let at = stdout.find(label).unwrap_or_else(|| panic!("no {label:?} in:\n{stdout}")) + label.len();
    let text: String = stdout[at..].trim_start().chars().take_while(|c| c.is_ascii_digit() || *c == '.').collect();
    text.parse().unwrap_or_else(|_| panic!("{label:?} is followed by {text:?}"))
}

#[test]
fn demo_with_changes_ends_with_a_picture_of_what_changed() {
    let scratch = Scratch::new("demo-changes");
    let dir = scratch.path("out");
    let out = run(&args(&["demo", "--changes", "--out", &dir]), JOB_LIMIT);
    assert!(out.status.success(), "demo --changes: {}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("scene edits after the reference: remove:mug, stain:wall,0.06"), "{stdout}");
    for file in ["changes.png", "mask.png", "changes.json", "summary.json"] {
        assert!(std::path::Path::new(&format!("{dir}/{file}")).exists(), "{file} in {dir}");
    }
    // A removed mug (1% of the image) and a 6 cm stain: the median target is F1 0.8.
    assert!(figure(&stdout, "F1") >= 0.8, "{stdout}");
    assert!(figure(&stdout, "false changes") <= 0.1, "at most 0.1% of the image: {stdout}");
    let changes = json(&format!("{dir}/changes.json"));
    assert!(changes["regions"].as_array().is_some_and(|r| !r.is_empty()), "{changes}");
}

#[test]
fn relocalize_with_changes_across_processes_under_new_light() {
    let port = free_port();
    let scratch = Scratch::new("relocalize-changes");
    let sim =
        args(&["sim", "--rig", "c1", "--scene", "shelf", "--seed", "6", "--edit", "remove:box7", "--illumination"]);
    let _sim = Agent::start(&[sim, listen(port)].concat());
    let _estimator = Agent::start(&[args(&["estimator", "--id", "e-changes"]), connect(port)].concat());
    let reference = scratch.path("ref.png");
    let out = run(&[args(&["capture", "--rig", "c1", "--out", &reference]), connect(port)].concat(), QUICK);
    assert!(out.status.success(), "capture: {}", describe(&out));
    let mv = args(&["move", "--rig", "c1", "--rotate-deg", "8", "--axis", "1,2,0", "--translate-mm", "50,-30,40"]);
    assert!(run(&[mv, connect(port)].concat(), QUICK).status.success());
    let dir = scratch.path("out");
    let reloc = args(&["relocalize", "--rig", "c1", "--reference", &reference, "--out", &dir, "--changes"]);
    let out = run(&[reloc, connect(port)].concat(), JOB_LIMIT);
    assert!(out.status.success(), "relocalize --changes: {}", describe(&out));
    let changes = json(&format!("{dir}/changes.json"));
    let regions = changes["regions"].as_array().expect("regions");
    // box7 covers about 1.1% of the shelf's reference view; its place is the largest region.
    let largest = regions.first().expect("a changed region")["area_px"].as_f64().unwrap();
    assert!(largest >= 0.005 * 640.0 * 480.0, "{changes}");
    assert!(changes["changed_fraction"].as_f64().unwrap() < 0.03, "little else flagged under new light: {changes}");
}

#[test]
fn changes_refuses_another_size_and_an_unaligned_frame() {
    let scratch = Scratch::new("changes-refuses");
    let render = |name: &str, extra: &[&str]| {
        let dir = scratch.path(name);
        let out = run(&[args(&["sim", "render", "--out", &dir, "--seed", "2"]), args(extra)].concat(), QUICK);
        assert!(out.status.success(), "render {name}: {}", describe(&out));
        format!("{dir}/rgb.png")
    };
    // Looking north (+y) across the desk, and the same view turned 1 degree about the vertical:
    // about 10 px of displacement, five times the detector's bound.
    let north = "0.1,-0.1,1.1,-0.7071068,0,0,0.7071068";
    let home = render("home", &["--camera-pose", north]);
    let small = render("small", &["--camera-pose", north, "--width", "320", "--height", "240"]);
    let turned = render("turned", &["--camera-pose", "0.1,-0.1,1.1,-0.7070799,-0.0061706,0.0061706,0.7070799"]);
    let compare = |image: &str| {
        run(&args(&["changes", "--reference", &home, "--image", image, "--out", &scratch.path("o")]), QUICK)
    };
    let same = compare(&home);
    assert!(same.status.success(), "{}", describe(&same));
    assert!(String::from_utf8_lossy(&same.stdout).contains("changes: 0 region(s)"), "{}", describe(&same));
    let other = compare(&small);
    assert!(!other.status.success() && describe(&other).contains("compares one view"), "{}", describe(&other));
    let unaligned = compare(&turned);
    assert!(!unaligned.status.success() && describe(&unaligned).contains("not aligned"), "{}", describe(&unaligned));
}

#[test]
fn bench_changes_writes_one_object_per_case_and_method() {
    let scratch = Scratch::new("bench-changes");
    let suite = scratch.path("suite.toml");
    std::fs::write(
        &suite,
        "[[case]]\nscene = \"desk\"\nseed = 3\nedit = \"remove:box2\"\nillumination = true\n\n\
         [[case]]\nscene = \"wall\"\nseed = 4\nsupersampling = 2\n",
    )
    .unwrap();
    let out_json = scratch.path("changes.json");
    let out = run(&args(&["bench", "changes", "--suite", &suite, "--json", &out_json]), JOB_LIMIT);
    assert!(out.status.success(), "bench changes: {}", describe(&out));
    let cases = json(&out_json)["cases"].as_array().cloned().expect("cases");
    assert_eq!(cases.len(), 6, "two cases x three methods");
    let methods: Vec<&str> = cases.iter().map(|c| c["method"].as_str().unwrap()).collect();
    assert_eq!(methods, ["acr", "homography", "absdiff", "acr", "homography", "absdiff"]);
    for c in &cases {
        for field in ["scene", "seed", "edit", "illumination", "method", "precision", "recall", "f1", "iou"] {
            assert!(c.get(field).is_some(), "{field} in {c}");
        }
        assert!(c["changed_fraction_truth"].is_number() && c["false_change_fraction"].is_number(), "{c}");
    }
    assert_eq!(cases[0]["edit"], "remove:box2");
    // The bench renders 4x4 unless a case says otherwise.
    assert_eq!((cases[0]["supersampling"].as_u64(), cases[3]["supersampling"].as_u64()), (Some(4), Some(2)));
    assert!(cases[3]["edit"].is_null() && cases[3]["f1"].is_null(), "no edit: F1 undefined: {}", cases[3]);
    assert!(cases[0]["f1"].as_f64().unwrap() >= 0.8, "acr on a removal: {}", cases[0]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("homography") && stdout.contains("absdiff"), "the table has both baselines:\n{stdout}");
}

#[test]
fn a_bad_edit_is_refused_before_anything_runs() {
    let out = run(&args(&["sim", "render", "--out", "/nonexistent/never", "--edit", "remove:piano"]), QUICK);
    assert!(!out.status.success());
    let text = describe(&out);
    assert!(text.contains("piano") && text.contains("box2"), "names the edit and the objects there are: {text}");
}
