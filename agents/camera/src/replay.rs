//! A camera driver that serves recorded frames (`acr camera --driver replay`).

use std::collections::VecDeque;

use acr_protocol::Frame;

use crate::{Acknowledged, CameraDriver, CameraDriverError, Capture};

/// A recording's frames, served in recorded order, each once. [`Camera`](crate::Camera) gives them a fresh seq,
/// stamp and acknowledged motion.
pub struct Replayed {
    frames: VecDeque<Frame>,
    served: usize,
}

impl Replayed {
    /// Serve `frames` in this order.
    pub fn new(frames: Vec<Frame>) -> Self {
        Replayed { frames: frames.into(), served: 0 }
    }
}

impl CameraDriver for Replayed {
    fn capture(&mut self, _after: &Acknowledged, with_depth: bool) -> Result<Capture, CameraDriverError> {
        let frame = self.frames.pop_front().ok_or_else(|| {
            CameraDriverError::Exhausted(format!(
                "recording exhausted: all {} recorded frames have been served",
                self.served
            ))
        })?;
        self.served += 1;
        // A frame recorded without depth stays RGB-only, as a camera without depth would answer.
        Ok(Capture {
            intrinsics: frame.intrinsics,
            rgb: frame.rgb,
            depth: frame.depth.filter(|_| with_depth),
            stamp_ns: None,
        })
    }
}
