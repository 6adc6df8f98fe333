//! The truth of a change, which only the simulator knows: the pixels of a view whose visible
//! surface or texture differs between a scene and its edited copy. A pixel is changed when any of
//! its sub-samples sees another object (a removed, added or moved object's silhouette, exactly),
//! or when its noise-free colour differs by more than [`TRUTH_LEVELS`] in a channel (a stain, a
//! crack, the texture of a moved object that slid under the pixel).

use acr_protocol::Intrinsics;
use nalgebra::Isometry3;

use crate::render::Renderer;
use crate::{Scene, SimError};

/// Smallest colour difference of a noise-free pixel (grey levels, any channel) that is a change.
pub const TRUTH_LEVELS: u8 = 8;

/// A per-pixel mask, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Whether each pixel is set, row-major.
    pub set: Vec<bool>,
}

impl Mask {
    /// How many pixels are set.
    pub fn count(&self) -> usize {
        self.set.iter().filter(|&&s| s).count()
    }

    /// The fraction of the image set.
    pub fn fraction(&self) -> f64 {
        self.count() as f64 / self.set.len().max(1) as f64
    }

    /// 0 or 255 per pixel, as a grey image is written.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.set.iter().map(|&s| if s { 255 } else { 0 }).collect()
    }
}

/// A view: the camera and where it is.
#[derive(Clone, Copy)]
pub struct View<'a> {
    /// The camera (distortion-free).
    pub intrinsics: &'a Intrinsics,
    /// Where the camera is.
    pub world_from_camera: &'a Isometry3<f64>,
    /// Sub-samples per pixel and axis.
    pub supersampling: u32,
}

/// The truth mask of `view` between `before` and `after` (see the module's rule).
pub fn change_mask(before: &Scene, after: &Scene, view: &View<'_>) -> Result<Mask, SimError> {
    let (a, labels_a) = labelled(before, view)?;
    let (b, labels_b) = labelled(after, view)?;
    let (w, s) = (view.intrinsics.width as usize, view.supersampling as usize);
    let sw = w * s;
    let set = (0..a.rgb.data.len() / 3)
        .map(|i| {
            let (u, v) = (i % w, i / w);
            let colour = (0..3).any(|c| a.rgb.data[3 * i + c].abs_diff(b.rgb.data[3 * i + c]) > TRUTH_LEVELS);
            colour
                || (0..s).any(|j| {
                    let row = (v * s + j) * sw + u * s;
                    labels_a[row..row + s] != labels_b[row..row + s]
                })
        })
        .collect();
    Ok(Mask { width: a.rgb.width, height: a.rgb.height, set })
}

/// The pixels of `view` where any sub-sample sees object `object` of `scene`.
pub fn silhouette(scene: &Scene, object: &str, view: &View<'_>) -> Result<Mask, SimError> {
    let label = scene.object_label(object).ok_or_else(|| SimError::UnknownObject {
        edit: format!("silhouette:{object}"),
        scene: scene.name().to_owned(),
        known: scene.objects().iter().filter(|o| !o.is_empty()).cloned().collect(),
    })?;
    let (frame, labels) = labelled(scene, view)?;
    let (w, s) = (view.intrinsics.width as usize, view.supersampling as usize);
    let sw = w * s;
    let set = (0..frame.depth.len())
        .map(|i| {
            let (u, v) = (i % w, i / w);
            (0..s).any(|j| labels[(v * s + j) * sw + u * s..][..s].contains(&label))
        })
        .collect();
    Ok(Mask { width: frame.rgb.width, height: frame.rgb.height, set })
}

fn labelled(scene: &Scene, view: &View<'_>) -> Result<(crate::RenderedFrame, Vec<u32>), SimError> {
    Renderer::new().render_labelled(scene, view.intrinsics, view.world_from_camera, view.supersampling)
}
