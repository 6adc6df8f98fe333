//! Scene edits and their truth masks: what the change suite (`acr bench changes`) scores against.

use acr_sim::truth::{change_mask, silhouette, View};
use acr_sim::{default_intrinsics, NoiseConfig, Rig, RigConfig, Scene, SceneEdit};

fn edited(scene: &Scene, edits: &[&str]) -> Scene {
    let edits: Vec<SceneEdit> = edits.iter().map(|e| e.parse().expect("edit")).collect();
    let k = default_intrinsics(640, 480);
    let home = scene.default_world_from_camera();
    let view = acr_sim::scene::edit::View { intrinsics: &k, world_from_camera: &home };
    acr_sim::scene::edit::apply(scene, &edits, 7, &view).expect("edits apply")
}

fn mask(before: &Scene, after: &Scene) -> acr_sim::truth::Mask {
    let k = default_intrinsics(640, 480);
    let home = before.default_world_from_camera();
    change_mask(before, after, &View { intrinsics: &k, world_from_camera: &home, supersampling: 2 }).expect("mask")
}

#[test]
fn a_removed_object_changes_exactly_its_silhouette() {
    let desk = Scene::builtin("desk", 1).expect("desk");
    let k = default_intrinsics(640, 480);
    let home = desk.default_world_from_camera();
    let view = View { intrinsics: &k, world_from_camera: &home, supersampling: 2 };
    for object in ["box2", "mug", "keyboard"] {
        let truth = mask(&desk, &edited(&desk, &[&format!("remove:{object}")]));
        let outline = silhouette(&desk, object, &view).expect("silhouette");
        // Removing an object changes no pixel it does not cover, and every pixel it covers shows
        // what was behind it: the mask is the silhouette, pixel for pixel.
        assert!(outline.count() > 500, "{object} is in view ({} px)", outline.count());
        assert_eq!(truth, outline, "{object}");
    }
}

#[test]
fn no_edit_no_change_and_every_kind_changes_something_small() {
    let desk = Scene::builtin("desk", 1).expect("desk");
    assert_eq!(mask(&desk, &desk.clone()).count(), 0, "a scene against itself");
    let pixels = 640.0 * 480.0;
    // Each edit's change, as a fraction of the image: in view, and local (a thin mark is not a
    // blot, a 2 mm move is not a removal).
    for (edit, lo, hi) in [
        ("move:box2,0.002,0,0", 0.0005, 0.02),
        ("add:desk,0.03", 0.0005, 0.02),
        ("stain:wall,0.05", 0.0003, 0.01),
        ("crack:wall,0.1", 0.0001, 0.005),
    ] {
        let truth = mask(&desk, &edited(&desk, &[edit]));
        let f = truth.count() as f64 / pixels;
        assert!((lo..hi).contains(&f), "{edit}: {f:.5} of the image changed, expected {lo}..{hi}");
    }
}

#[test]
fn edits_are_seeded_and_checked() {
    let desk = Scene::builtin("desk", 1).expect("desk");
    let a = mask(&desk, &edited(&desk, &["stain:wall,0.05"]));
    let b = mask(&desk, &edited(&desk, &["stain:wall,0.05"]));
    assert_eq!(a, b, "same seed, same stain");
    let k = default_intrinsics(640, 480);
    let home = desk.default_world_from_camera();
    let view = acr_sim::scene::edit::View { intrinsics: &k, world_from_camera: &home };
    let unknown = acr_sim::scene::edit::apply(&desk, &["remove:piano".parse().unwrap()], 7, &view)
        .expect_err("no piano on the desk")
        .to_string();
    assert!(unknown.contains("piano") && unknown.contains("box2"), "{unknown}");
    // The ceiling is out of the reference view: nothing can be placed on it there.
    let unseen =
        acr_sim::scene::edit::apply(&desk, &["stain:ceiling,0.05".parse().unwrap()], 7, &view).expect_err("not seen");
    assert!(unseen.to_string().contains("does not see"), "{unseen}");
}

#[test]
fn a_rig_shows_its_edits_after_the_first_frame() {
    let config =
        RigConfig { noise: NoiseConfig::none(), edits: vec!["remove:box2".parse().unwrap()], ..RigConfig::default() };
    let mut rig = Rig::new(config.clone()).expect("rig");
    let plain = Rig::new(RigConfig { edits: Vec::new(), ..config }).expect("rig").capture(false).0;
    let (first, _) = rig.capture(false);
    let (second, _) = rig.capture(false);
    assert_eq!(first, plain, "the reference shows the scene as it was");
    let truth = rig.truth_mask().expect("truth");
    let differ: Vec<bool> = first.data.chunks(3).zip(second.data.chunks(3)).map(|(a, b)| a != b).collect();
    assert!(truth.count() > 500);
    // Noise off, same pose: the frames differ only where the truth says.
    assert!(differ.iter().zip(&truth.set).all(|(d, t)| !d || *t), "a change outside the truth mask");
}
