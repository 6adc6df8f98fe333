//! The bounds on every file a scene is read from: only regular files (not `/dev/zero`, a FIFO
//! or a folder), at most a named number of bytes read (`Read::take`), and images checked from
//! their header ([`acr_protocol::png::check_image_file`]) before a pixel is decoded; and the
//! bounds on what a mesh may hold, checked before anything is allocated for it.

use std::io::{Cursor, Read};
use std::path::Path;

use acr_protocol::png::{self, PngError};
use image::{DynamicImage, ImageReader};

use crate::SimError;

/// Most vertices (or texture coordinates) one glTF accessor or OBJ object may hold.
pub const MAX_VERTICES: usize = 1 << 22;
/// Most vertex indices one glTF primitive may hold (its triangles are bounded by
/// [`MAX_TRIANGLES`] too).
pub const MAX_INDICES: usize = 3 * MAX_TRIANGLES;
/// Most triangles one mesh scene may hold (a two-sided face counts twice): about 180 bytes each.
pub const MAX_TRIANGLES: usize = 1 << 22;
/// Largest mesh file (glTF, GLB, OBJ) or glTF buffer file read, bytes.
pub const MAX_MESH_FILE_BYTES: u64 = 512 << 20;
/// Largest text file read (scene.toml, associations.txt, frames_gt.txt, MTL), bytes.
pub const MAX_TEXT_FILE_BYTES: u64 = 64 << 20;
/// Largest image file read (photographs, depth maps, textures), bytes.
pub const MAX_IMAGE_FILE_BYTES: u64 = png::MAX_IMAGE_FILE_BYTES;

/// The bytes of the regular file at `path`, refused when over `max`.
pub(crate) fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, std::io::Error> {
    use std::io::{Error, ErrorKind};
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(Error::new(ErrorKind::InvalidInput, "not a regular file"));
    }
    let over = |len: u64| Error::new(ErrorKind::InvalidData, format!("{len} bytes, over the {max} accepted"));
    if meta.len() > max {
        return Err(over(meta.len()));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path)?.take(max.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        return Err(over(bytes.len() as u64)); // it grew since
    }
    Ok(bytes)
}

/// The regular text file at `path`, at most [`MAX_TEXT_FILE_BYTES`].
pub(crate) fn read_text(path: &Path) -> Result<String, SimError> {
    let error = |source| SimError::SceneFile { path: path.to_owned(), source };
    let bytes = read_bounded(path, MAX_TEXT_FILE_BYTES).map_err(error)?;
    String::from_utf8(bytes).map_err(|e| error(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))
}

/// The image file at `path`, decoded once its header passed.
pub(crate) fn open_image(path: &Path) -> Result<DynamicImage, SimError> {
    png::open_image(path).map_err(|e| match e {
        PngError::Image { path, source } => SimError::Image { path, source },
        PngError::Content { path, what } => SimError::ImageContent { path, what },
    })
}

/// An image in memory (a glTF's), decoded once its header's size passed.
pub(crate) fn decode_image(bytes: &[u8]) -> Result<DynamicImage, String> {
    png::decode_checked(|| Ok(ImageReader::new(Cursor::new(bytes)).with_guessed_format()?)).map_err(|e| e.to_string())
}
