//! What the frames of an RGB-D capture fused so far show from the next frame's pose, for
//! [`crate::scene::capture`]'s fusion (it adds only the cells they miss): the depth the renderer
//! draws of the partial scene, one sample a pixel. It lives beside the renderer so that scenes do
//! not depend on the renderer that draws them.

use std::path::Path;

use super::Renderer;
use crate::scene::{capture, Scene};
use crate::SimError;

/// Builds the scene of the capture at `path` ([`capture::fuse`]), each frame's coverage drawn by
/// one renderer.
pub(crate) fn load_capture(path: &Path) -> Result<Scene, SimError> {
    let mut renderer = Renderer::new();
    capture::fuse(path, |scene, pinhole, world_from_camera| renderer.draw(scene, pinhole, world_from_camera, 1).depth)
}
