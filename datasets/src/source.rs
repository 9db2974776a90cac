//! The frame-source abstraction: anything that yields camera frames.

use crate::error::Result;
use vservo_vision::Frame;

/// A source of frames: a renderer, a recorded file, an image sequence, a live camera.
pub trait FrameSource {
    /// The next frame; `Ok(None)` at the end of the stream, an error when a frame exists but
    /// cannot be produced (unreadable file...).
    fn next_frame(&mut self) -> Result<Option<Frame>>;
}
