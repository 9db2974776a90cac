//! Frames from numbered image files, e.g. `dir/image.%04d.pgm`.
//!
//! The pattern is printf-like with exactly one placeholder in the file name: `%d` (no padding)
//! or `%0Nd` (zero-padded to N digits; wider numbers are accepted without leading zeros); `%%` is
//! a literal `%`. [`ImageSequence::from_pattern`] lists the directory once and keeps every file
//! whose name matches, in increasing number order; gaps in the numbering are allowed and kept
//! (timestamps follow the file numbers, so a gap is a gap in time).

use crate::error::{DatasetsError, Result};
use crate::source::FrameSource;
use image::{DynamicImage, ImageReader};
use std::path::{Path, PathBuf};
use vservo_vision::{Frame, FrameImage};

/// A numbered image sequence on disk, read lazily frame by frame.
#[derive(Debug, Clone)]
pub struct ImageSequence {
    pattern: String,
    files: Vec<(u64, PathBuf)>,
    numbers: Vec<u64>,
    next: usize,
    period_ns: u64,
    camera_id: String,
}

/// The parsed file-name part of a pattern.
struct NamePattern {
    prefix: String,
    suffix: String,
    /// `Some(N)` for `%0Nd`.
    zero_pad: Option<usize>,
}

impl NamePattern {
    fn parse(pattern: &str, name: &str) -> Result<NamePattern> {
        let bad = |problem: &str| DatasetsError::BadPattern {
            pattern: pattern.to_string(),
            problem: problem.to_string(),
        };
        let mut prefix = String::new();
        let mut suffix = String::new();
        let mut zero_pad = None;
        let mut found = false;
        let mut chars = name.chars().peekable();
        while let Some(c) = chars.next() {
            let out = if found { &mut suffix } else { &mut prefix };
            if c != '%' {
                out.push(c);
                continue;
            }
            if chars.peek() == Some(&'%') {
                chars.next();
                out.push('%');
                continue;
            }
            if found {
                return Err(bad("more than one %d placeholder"));
            }
            let mut spec = String::new();
            while let Some(&d) = chars.peek() {
                if d.is_ascii_digit() {
                    spec.push(d);
                    chars.next();
                } else {
                    break;
                }
            }
            if chars.next() != Some('d') {
                return Err(bad("placeholder must be %d or %0Nd"));
            }
            if !spec.is_empty() {
                if !spec.starts_with('0') || spec.len() < 2 {
                    return Err(bad("only zero padding (%0Nd) is supported"));
                }
                let width: usize = spec[1..].parse().map_err(|_| bad("bad %0Nd width"))?;
                if width == 0 || width > 20 {
                    return Err(bad("%0Nd width must be in 1..=20"));
                }
                zero_pad = Some(width);
            }
            found = true;
        }
        if !found {
            return Err(bad("no %d or %0Nd placeholder in the file name"));
        }
        Ok(NamePattern {
            prefix,
            suffix,
            zero_pad,
        })
    }

    /// The frame number of a file name, if it matches.
    fn matches(&self, file_name: &str) -> Option<u64> {
        let digits = file_name
            .strip_prefix(&self.prefix)?
            .strip_suffix(&self.suffix)?;
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let leading_zero = digits.len() > 1 && digits.starts_with('0');
        let ok = match self.zero_pad {
            None => !leading_zero,
            Some(w) => digits.len() == w || (digits.len() > w && !leading_zero),
        };
        if ok {
            digits.parse().ok()
        } else {
            None
        }
    }
}

impl ImageSequence {
    /// Default frame period: 1/30 s.
    pub const DEFAULT_PERIOD_NS: u64 = 33_333_333;

    /// Find the files of `pattern` (see the module docs).
    ///
    /// The camera id defaults to the name of the directory holding the files (`"mire-2"` for
    /// `.../mire-2/image.%04d.pgm`), or `"image_sequence"` when it has none; the period to
    /// [`ImageSequence::DEFAULT_PERIOD_NS`]. Errors: a pattern without a valid placeholder in
    /// its file name ([`DatasetsError::BadPattern`]), an unlistable directory, or no matching
    /// file ([`DatasetsError::NoFilesForPattern`]).
    pub fn from_pattern(pattern: &str) -> Result<Self> {
        let path = Path::new(pattern);
        let bad = |problem: &str| DatasetsError::BadPattern {
            pattern: pattern.to_string(),
            problem: problem.to_string(),
        };
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| bad("no file name"))?;
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if dir.to_string_lossy().contains('%') && !name.contains('%') {
            return Err(bad(
                "the placeholder must be in the file name, not the directory",
            ));
        }
        let np = NamePattern::parse(pattern, name)?;
        let entries = std::fs::read_dir(&dir).map_err(|e| DatasetsError::UnreadableDirectory {
            path: dir.clone(),
            reason: e.to_string(),
        })?;
        let mut files: Vec<(u64, PathBuf)> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let n = np.matches(e.file_name().to_str()?)?;
                Some((n, e.path()))
            })
            .collect();
        if files.is_empty() {
            return Err(DatasetsError::NoFilesForPattern {
                pattern: pattern.to_string(),
            });
        }
        files.sort();
        files.dedup_by_key(|f| f.0);
        let camera_id = dir
            .canonicalize()
            .ok()
            .and_then(|d| d.file_name().and_then(|n| n.to_str()).map(str::to_string))
            .unwrap_or_else(|| "image_sequence".to_string());
        let numbers = files.iter().map(|f| f.0).collect();
        Ok(ImageSequence {
            pattern: pattern.to_string(),
            files,
            numbers,
            next: 0,
            period_ns: Self::DEFAULT_PERIOD_NS,
            camera_id,
        })
    }

    /// Set the frame period: frame number `k` gets `stamp_ns = k × period_ns`.
    pub fn with_period_ns(mut self, period_ns: u64) -> Self {
        self.period_ns = period_ns;
        self
    }

    /// Set the camera id of the frames.
    pub fn with_camera_id(mut self, camera_id: impl Into<String>) -> Self {
        self.camera_id = camera_id.into();
        self
    }

    /// The pattern as given.
    pub fn pattern(&self) -> &str {
        &self.pattern
    }

    /// The camera id of the frames.
    pub fn camera_id(&self) -> &str {
        &self.camera_id
    }

    /// The frame numbers found, increasing.
    pub fn frame_numbers(&self) -> &[u64] {
        &self.numbers
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// True when there is no frame (never, after a successful [`ImageSequence::from_pattern`]).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// The file at position `index` of the sequence.
    pub fn path(&self, index: usize) -> Option<&Path> {
        self.files.get(index).map(|(_, p)| p.as_path())
    }

    /// Go back to the first frame.
    pub fn rewind(&mut self) {
        self.next = 0;
    }

    /// Read the frame at position `index` of the sequence (not its file number); `Ok(None)`
    /// past the end.
    pub fn read_frame(&self, index: usize) -> Result<Option<Frame>> {
        let Some((number, path)) = self.files.get(index) else {
            return Ok(None);
        };
        let image = read_image(path)?;
        Ok(Some(Frame::new(
            number.saturating_mul(self.period_ns),
            self.camera_id.clone(),
            image,
        )))
    }
}

impl FrameSource for ImageSequence {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        let frame = self.read_frame(self.next)?;
        if frame.is_some() {
            self.next += 1;
        }
        Ok(frame)
    }
}

/// Decode an image file: grey formats become [`FrameImage::Gray`] (16-bit and alpha reduced to
/// 8-bit luma), everything else [`FrameImage::Rgb`].
pub fn read_image(path: &Path) -> Result<FrameImage> {
    let unreadable = |reason: String| DatasetsError::UnreadableImage {
        path: path.to_path_buf(),
        reason,
    };
    let img = ImageReader::open(path)
        .map_err(|e| unreadable(e.to_string()))?
        .with_guessed_format()
        .map_err(|e| unreadable(e.to_string()))?
        .decode()
        .map_err(|e| unreadable(e.to_string()))?;
    Ok(match img {
        DynamicImage::ImageLuma8(g) => FrameImage::Gray(g),
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLumaA16(_) => FrameImage::Gray(img.to_luma8()),
        other => FrameImage::Rgb(other.to_rgb8()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vservo-datasets-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn sequence_of_written_pgms() {
        let dir = temp_dir("seq").join("cam_a");
        std::fs::create_dir_all(&dir).unwrap();
        for k in [3u64, 4, 5, 7] {
            let img = GrayImage::from_pixel(4, 3, Luma([k as u8 * 10]));
            img.save(dir.join(format!("image.{k:04}.pgm"))).unwrap();
        }
        // Decoys: wrong width, wrong suffix, %d-style name.
        GrayImage::new(2, 2).save(dir.join("image.12.pgm")).unwrap();
        std::fs::write(dir.join("image.0006.txt"), b"x").unwrap();
        let pattern = format!("{}/image.%04d.pgm", dir.display());
        let mut seq = ImageSequence::from_pattern(&pattern)
            .unwrap()
            .with_period_ns(1000);
        assert_eq!(seq.frame_numbers(), &[3, 4, 5, 7]);
        assert_eq!(seq.camera_id(), "cam_a");
        let mut got = Vec::new();
        while let Some(f) = seq.next_frame().unwrap() {
            let FrameImage::Gray(g) = &f.image else {
                panic!("expected grey")
            };
            got.push((f.stamp_ns, g.get_pixel(0, 0)[0], f.camera_id.clone()));
        }
        assert_eq!(
            got,
            vec![
                (3000, 30, "cam_a".into()),
                (4000, 40, "cam_a".into()),
                (5000, 50, "cam_a".into()),
                (7000, 70, "cam_a".into())
            ]
        );
        // %d pattern finds only the unpadded file.
        let seq = ImageSequence::from_pattern(&format!("{}/image.%d.pgm", dir.display())).unwrap();
        assert_eq!(seq.frame_numbers(), &[12]);
        // Colour PNG -> Rgb.
        RgbImage::from_pixel(2, 2, Rgb([1, 2, 3]))
            .save(dir.join("c1.png"))
            .unwrap();
        let mut seq = ImageSequence::from_pattern(&format!("{}/c%d.png", dir.display())).unwrap();
        assert!(matches!(
            seq.next_frame().unwrap().unwrap().image,
            FrameImage::Rgb(_)
        ));
        assert!(seq.next_frame().unwrap().is_none());
    }

    #[test]
    fn errors_name_the_input() {
        let dir = temp_dir("err");
        let e = ImageSequence::from_pattern(&format!("{}/image.pgm", dir.display()))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("image.pgm") && e.contains("placeholder") && !e.contains('\n'),
            "{e}"
        );
        let pattern = format!("{}/none.%04d.pgm", dir.display());
        let e = ImageSequence::from_pattern(&pattern)
            .unwrap_err()
            .to_string();
        assert!(e.contains(&pattern) && e.contains("no file"), "{e}");
        assert!(ImageSequence::from_pattern(&format!("{}/a.%4d.pgm", dir.display())).is_err());
        assert!(ImageSequence::from_pattern(&format!("{}/a.%d.%d.pgm", dir.display())).is_err());
        std::fs::write(dir.join("bad.0001.pgm"), b"P5 not really").unwrap();
        let mut seq =
            ImageSequence::from_pattern(&format!("{}/bad.%04d.pgm", dir.display())).unwrap();
        let e = seq.next_frame().unwrap_err().to_string();
        assert!(
            e.contains("bad.0001.pgm") && e.contains("cannot read"),
            "{e}"
        );
    }

    /// ViSP's mire-2 sequence from Debian's `visp-images-data` (read in place, GPL-2).
    #[test]
    fn visp_mire2_sequence() {
        let pattern = "/usr/share/visp-images-data/ViSP-images/mire-2/image.%04d.pgm";
        let mut seq = ImageSequence::from_pattern(pattern).unwrap_or_else(|e| {
            panic!("{e}: install the Debian package visp-images-data (.ci/run does)")
        });
        // The installed sequence has frames 1..=501 (the brief said 500).
        assert_eq!(seq.len(), 501);
        assert_eq!(seq.frame_numbers().first(), Some(&1));
        assert_eq!(seq.frame_numbers().last(), Some(&501));
        assert_eq!(seq.camera_id(), "mire-2");
        let first = seq.next_frame().unwrap().unwrap();
        assert_eq!(first.stamp_ns, ImageSequence::DEFAULT_PERIOD_NS);
        let FrameImage::Gray(g) = &first.image else {
            panic!("mire-2 is grey")
        };
        assert!(g.width() > 0 && g.height() > 0);
        let last = seq.read_frame(500).unwrap().unwrap();
        assert_eq!(last.image.dimensions(), first.image.dimensions());
    }
}
