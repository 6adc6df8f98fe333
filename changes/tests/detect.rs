//! The detector on simulated frames against the sim's truth masks. Frames are rendered at the
//! reference pose moved by a residual of the size ACR leaves (0.3 mm, 0.02 deg), with the sim's
//! image noise (sigma 1.5 grey levels).

use acr_changes::{detect, metrics, ChangeConfig, ChangeError};
use acr_protocol::RgbImage;
use acr_sim::truth::Mask;
use acr_sim::{IlluminationChange, Rig, RigConfig};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// The reference, then a frame after the hand moved by `residual`, and the truth mask.
fn pair(scene: &str, edits: &[&str], illumination: bool, residual: Isometry3<f64>) -> (RgbImage, RgbImage, Mask) {
    pair_rendered(scene, edits, illumination, residual, RigConfig::default().supersampling)
}

/// [`pair`], rendered with `supersampling` x `supersampling` sub-samples per pixel.
fn pair_rendered(
    scene: &str,
    edits: &[&str],
    illumination: bool,
    residual: Isometry3<f64>,
    supersampling: u32,
) -> (RgbImage, RgbImage, Mask) {
    let mut config = RigConfig { scene: scene.into(), seed: 11, supersampling, ..RigConfig::default() };
    config.noise.motion = None;
    config.noise.illumination = illumination.then(IlluminationChange::default);
    config.edits = edits.iter().map(|e| e.parse().expect("edit")).collect();
    let mut rig = Rig::new(config).expect("rig");
    let (reference, _) = rig.capture(false);
    rig.execute(&residual);
    let (frame, _) = rig.capture(false);
    (reference, frame, rig.truth_mask().expect("truth"))
}

fn relocalized() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0003, 0.0002, -0.0002),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.02f64.to_radians()),
    )
}

#[test]
fn identical_images_give_an_empty_mask() {
    let (reference, _, _) = pair("desk", &[], false, Isometry3::identity());
    let changes = detect(&reference, &reference, &ChangeConfig::default()).expect("compared");
    assert_eq!(changes.mask.iter().filter(|&&m| m).count(), 0);
    assert!(changes.regions.is_empty());
}

#[test]
fn a_two_millimetre_move_is_detected_on_the_object() {
    let (reference, frame, truth) = pair("desk", &["move:box2,0.002,0,0"], false, relocalized());
    let changes = detect(&reference, &frame, &ChangeConfig::default()).expect("compared");
    let s = metrics::score(&changes.mask, &truth.set);
    let hits = changes.mask.iter().zip(&truth.set).filter(|(m, t)| **m && **t).count();
    // About 0.8 px of image motion at 1.3 m: only the box's edges and print show it, but they
    // must be flagged (a region on the box), and little else.
    assert!(hits >= 50, "{hits} pixels of the moved box flagged: {s:?}");
    assert!(s.precision.is_some_and(|p| p >= 0.5), "{s:?}");
    assert!(s.false_change_fraction <= 0.001, "{s:?}");
}

#[test]
fn a_move_under_a_pixel_is_found_by_its_shift() {
    // The wall's pipe 3 mm east at 2.3 m: about 0.7 px, twice the 0.35 px misregistration the
    // score forgives; only the pipe's edges and its band change colour. Rendered with 4x4
    // sub-samples, as the change suite is: at 2x2 an unchanged edge jumps in 0.5 px steps.
    let (reference, frame, truth) = pair_rendered("wall", &["move:pipe,0.003,0,0"], true, relocalized(), 4);
    let changes = detect(&reference, &frame, &ChangeConfig::default()).expect("compared");
    let s = metrics::score(&changes.mask, &truth.set);
    // The bar for an edit of at least 0.5% of the image: half its pixels flagged.
    assert!(truth.count() as f64 >= 0.005 * truth.set.len() as f64, "{} px", truth.count());
    assert!(s.recall.is_some_and(|r| r >= 0.5), "{s:?}");
    // The truth is one or two pixels either side of each moved edge; what is flagged around
    // them is wider (the score's smoothing), but most of what is flagged is the move.
    assert!(s.precision.is_some_and(|p| p >= 0.6), "{s:?}");
    // Without the shift, the tolerance forgives most of it.
    let forgiving = ChangeConfig { moved_px: f64::INFINITY, ..ChangeConfig::default() };
    let s = metrics::score(&detect(&reference, &frame, &forgiving).expect("compared").mask, &truth.set);
    assert!(s.recall.is_some_and(|r| r < 0.5), "{s:?}");
    // And the same wall unchanged from the same poses: nothing moved, nothing flagged.
    let (reference, frame, _) = pair_rendered("wall", &[], true, relocalized(), 4);
    let changes = detect(&reference, &frame, &ChangeConfig::default()).expect("compared");
    assert!(changes.changed_fraction <= 0.001, "{:?}", changes.regions);
}

#[test]
fn a_removal_under_changed_light_is_found_and_nothing_else() {
    // The sim's illumination change: gain 1.15, offset -8, a 20-level gradient left to right.
    let (reference, frame, truth) = pair("shelf", &["remove:box7"], true, relocalized());
    let changes = detect(&reference, &frame, &ChangeConfig::default()).expect("compared");
    let s = metrics::score(&changes.mask, &truth.set);
    assert!(s.f1.is_some_and(|f| f >= 0.9), "{s:?}");
    let (reference, frame, truth) = pair("shelf", &[], true, relocalized());
    assert_eq!(truth.count(), 0);
    let changes = detect(&reference, &frame, &ChangeConfig::default()).expect("compared");
    let s = metrics::score(&changes.mask, &truth.set);
    // The bound: at most 0.1% of the image flagged on an unchanged scene under new light.
    assert!(s.false_change_fraction <= 0.001, "{s:?}");
}

#[test]
fn frames_of_another_size_or_another_view_are_refused() {
    let (reference, frame, _) = pair("desk", &[], false, relocalized());
    let small = RgbImage { width: 320, height: 240, data: frame.data[..320 * 240 * 3].to_vec() };
    let e = detect(&reference, &small, &ChangeConfig::default()).expect_err("sizes differ");
    assert!(matches!(e, ChangeError::SizeMismatch { reference: (640, 480), image: (320, 240) }), "{e}");
    // Half a degree off: about 4.6 px of displacement, over the 2 px bound.
    let turned = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.5f64.to_radians()),
    );
    let (reference, frame, _) = pair("desk", &[], false, turned);
    match detect(&reference, &frame, &ChangeConfig::default()) {
        Err(ChangeError::Unaligned { afd_px, bound_px }) => assert!(afd_px > bound_px, "{afd_px} vs {bound_px}"),
        other => panic!("an unaligned frame was compared: {other:?}"),
    }
}

#[test]
fn the_files_say_what_the_mask_says() {
    let (reference, frame, _) = pair("desk", &["remove:mug"], false, relocalized());
    let changes = detect(&reference, &frame, &ChangeConfig::default()).expect("compared");
    let dir = std::env::temp_dir().join(format!("acr-changes-files-{}", std::process::id()));
    let files = acr_changes::output::write(&dir, &reference, &changes).expect("written");
    assert_eq!(files.len(), 3);
    // mask.png is the mask, pixel by pixel: 255 where changed, 0 elsewhere.
    let mask = image::open(dir.join("mask.png")).expect("mask.png").to_luma8();
    assert_eq!((mask.width(), mask.height()), (changes.width, changes.height));
    for (i, (p, &changed)) in mask.pixels().zip(&changes.mask).enumerate() {
        let (x, y) = (i as u32 % changes.width, i as u32 / changes.width);
        assert_eq!(p.0[0], if changed { 255 } else { 0 }, "mask.png at ({x}, {y})");
    }
    // changes.json lists the regions as detected, in their order (largest first).
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("changes.json")).expect("json")).expect("parses");
    let regions = json["regions"].as_array().expect("a list of regions");
    assert!(!changes.regions.is_empty(), "the mug's place is a region");
    assert_eq!(regions.len(), changes.regions.len());
    for (written, region) in regions.iter().zip(&changes.regions) {
        assert_eq!(written["area_px"].as_u64(), Some(region.area_px as u64), "{written}");
        let bbox: Vec<u64> = written["bbox"].as_array().expect("bbox").iter().filter_map(|v| v.as_u64()).collect();
        assert_eq!(bbox, region.bbox.map(u64::from).to_vec(), "{written}");
    }
    let areas: Vec<usize> = changes.regions.iter().map(|r| r.area_px).collect();
    assert!(areas.windows(2).all(|w| w[0] >= w[1]), "largest first: {areas:?}");
    let picture = image::open(dir.join("changes.png")).expect("changes.png").to_rgb8();
    assert_eq!((picture.width(), picture.height()), (640, 480));
    std::fs::remove_dir_all(&dir).expect("clean up");
}
