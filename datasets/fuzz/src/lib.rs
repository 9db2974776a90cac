//! What one fuzz input goes through: the whole read path of an MCAP recording as `vservo info`,
//! `vservo track --mcap` and `vservo replay` use it. Errors are fine; a panic, an abort or an
//! allocation failure is a bug.

use vservo_datasets::mcap::{decode_calibration, image_schema, McapFile, McapFrames};
use vservo_datasets::FrameSource;

/// Read `data` as an MCAP file: info, metadata, attachments, every image topic to its end or
/// its first error, every calibration message. Returns the number of frames decoded.
pub fn fuzz_one(data: &[u8]) -> usize {
    let Ok(file) = McapFile::from_bytes("fuzz.mcap", data.to_vec()) else {
        return 0;
    };
    let _ = file.info();
    let _ = file.metadata();
    let _ = file.attachments();
    let Ok(channels) = file.channels() else {
        return 0;
    };
    let mut frames = 0;
    for ch in &channels {
        if image_schema(ch).is_ok() {
            if let Ok(mut src) = McapFrames::new(&file, Some(&ch.topic)) {
                while let Ok(Some(_)) = src.next_frame() {
                    frames += 1;
                }
            }
        }
    }
    for m in file.messages().flatten() {
        let _ = decode_calibration(&m.channel, &m.data);
    }
    frames
}
