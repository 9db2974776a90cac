//! UVC / V4L2 devices, video files, image-sequence patterns and GStreamer pipelines through
//! OpenCV's `VideoCapture`.
//!
//! Frames arrive as BGR (or grey) `Mat`s and become RGB (grey) [`Frame`]s. There is no hardware
//! timestamp: a file's frames are stamped with their position in the file
//! (`CAP_PROP_POS_MSEC`), a device's with the host clock when `read` returned. Frame ids count
//! from 0; OpenCV does not report drops.

use super::metrics::CaptureCounters;
use super::pipeline::{host_now_ns, LiveFrame, LiveSource};
use super::{CameraSettings, DeviceInfo};
use crate::error::{DatasetsError, Result};
use crate::source::FrameSource;
use image::{GrayImage, RgbImage};
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio;
use vservo_vision::{Frame, FrameImage};

/// What to open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OpenCvTarget {
    /// A V4L2 device index (`/dev/videoN`).
    Index(i32),
    /// A video file or an image-sequence pattern (`img_%03d.png`).
    Path(String),
    /// A GStreamer pipeline ending in `appsink`.
    Gstreamer(String),
}

impl OpenCvTarget {
    /// `gst:PIPELINE`, a number (device index) or a path.
    pub fn parse(s: &str) -> Self {
        if let Some(p) = s.strip_prefix("gst:") {
            Self::Gstreamer(p.into())
        } else if let Ok(i) = s.parse::<i32>() {
            Self::Index(i)
        } else {
            Self::Path(s.into())
        }
    }

    fn name(&self) -> String {
        match self {
            Self::Index(i) => format!("opencv:{i}"),
            Self::Path(p) => format!("opencv:{p}"),
            Self::Gstreamer(p) => format!("opencv:gst:{p}"),
        }
    }

    fn is_device(&self) -> bool {
        matches!(self, Self::Index(_))
    }
}

/// The V4L2 devices of `/sys/class/video4linux` (index, name); nothing is opened.
pub fn list_v4l2() -> Vec<DeviceInfo> {
    let Ok(dir) = std::fs::read_dir("/sys/class/video4linux") else {
        return Vec::new();
    };
    let mut out: Vec<(i32, DeviceInfo)> = dir
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let node = e.file_name().to_string_lossy().into_owned();
            let index: i32 = node.strip_prefix("video")?.parse().ok()?;
            let model = std::fs::read_to_string(e.path().join("name"))
                .map(|s| s.trim().to_string())
                .unwrap_or_default();
            Some((
                index,
                DeviceInfo {
                    backend: "opencv".into(),
                    id: index.to_string(),
                    vendor: String::new(),
                    model,
                    serial: String::new(),
                    address: format!("/dev/{node}"),
                    protocol: "V4L2".into(),
                },
            ))
        })
        .collect();
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, d)| d).collect()
}

/// An open `VideoCapture`.
pub struct OpenCvCamera {
    name: String,
    target: OpenCvTarget,
    cap: videoio::VideoCapture,
    mat: Mat,
    next_id: u64,
    counters: CaptureCounters,
}

fn cv_err(name: &str, what: &str) -> impl Fn(opencv::Error) -> DatasetsError {
    let (name, what) = (name.to_string(), what.to_string());
    move |e| DatasetsError::Live {
        camera: name.clone(),
        problem: format!("{what}: {}", e.message),
    }
}

impl OpenCvCamera {
    /// Open `target`; for a device, apply the frame rate, exposure, gain and size (the region's
    /// width and height; OpenCV has no offset) of `settings` where the driver accepts them.
    pub fn open(target: &OpenCvTarget, settings: &CameraSettings) -> Result<Self> {
        settings.validate()?;
        let name = target.name();
        let cap = match target {
            OpenCvTarget::Index(i) => videoio::VideoCapture::new(*i, videoio::CAP_ANY),
            OpenCvTarget::Path(p) => videoio::VideoCapture::from_file(p, videoio::CAP_ANY),
            OpenCvTarget::Gstreamer(p) => {
                videoio::VideoCapture::from_file(p, videoio::CAP_GSTREAMER)
            }
        }
        .map_err(cv_err(&name, "cannot open"))?;
        if !cap.is_opened().map_err(cv_err(&name, "cannot open"))? {
            return Err(DatasetsError::Live {
                camera: name,
                problem:
                    "VideoCapture could not open it (no such device or file, or no backend for it)"
                        .into(),
            });
        }
        if settings
            .pixel_format
            .as_deref()
            .is_some_and(|f| f != "BGR8")
        {
            return Err(DatasetsError::Live {
                camera: name,
                problem: format!(
                    "pixel format `{}` cannot be chosen with OpenCV (it delivers BGR8)",
                    settings.pixel_format.as_deref().unwrap_or_default()
                ),
            });
        }
        let mut cam = Self {
            name,
            target: target.clone(),
            cap,
            mat: Mat::default(),
            next_id: 0,
            counters: CaptureCounters::default(),
        };
        if target.is_device() {
            let mut set = |prop: i32, v: f64, what: &str| -> Result<()> {
                let ok = cam
                    .cap
                    .set(prop, v)
                    .map_err(cv_err(&cam.name, &format!("set {what}")))?;
                if !ok {
                    return Err(DatasetsError::Live {
                        camera: cam.name.clone(),
                        problem: format!("the driver refused {what} = {v}"),
                    });
                }
                Ok(())
            };
            if let Some([_, _, w, h]) = settings.roi {
                set(videoio::CAP_PROP_FRAME_WIDTH, f64::from(w), "width")?;
                set(videoio::CAP_PROP_FRAME_HEIGHT, f64::from(h), "height")?;
            }
            if let Some(hz) = settings.frame_rate_hz {
                set(videoio::CAP_PROP_FPS, hz, "frame rate")?;
            }
            if let Some(us) = settings.exposure_us {
                // V4L2 exposure_absolute is in units of 100 us.
                set(videoio::CAP_PROP_EXPOSURE, us / 100.0, "exposure")?;
            }
            if let Some(g) = settings.gain {
                set(videoio::CAP_PROP_GAIN, g, "gain")?;
            }
        }
        Ok(cam)
    }

    /// Frames per second the capture reports (0 when unknown).
    pub fn frame_rate_hz(&self) -> f64 {
        self.cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0)
    }
}

/// A `Mat` of 8-bit grey, BGR or BGRA pixels → a frame image.
fn image_of(name: &str, mat: &Mat) -> Result<(FrameImage, &'static str)> {
    let (w, h) = (mat.cols(), mat.rows());
    let err = |p: String| DatasetsError::Live {
        camera: name.into(),
        problem: p,
    };
    if w <= 0 || h <= 0 {
        return Err(err(format!("empty frame {w}x{h}")));
    }
    let channels = mat.channels();
    if mat.depth() != opencv::core::CV_8U || !(channels == 1 || channels == 3 || channels == 4) {
        return Err(err(format!(
            "frame of OpenCV type {} is not supported (8-bit grey, BGR or BGRA)",
            mat.typ()
        )));
    }
    let (w, h) = (w as u32, h as u32);
    let mut buf = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h as i32 {
        let row = mat
            .row(y)
            .and_then(|r| r.data_bytes().map(|b| b.to_vec()))
            .map_err(|e| err(format!("row {y}: {}", e.message)))?;
        match channels {
            1 => buf.extend_from_slice(&row[..w as usize]),
            c => {
                for p in row.chunks_exact(c as usize).take(w as usize) {
                    buf.extend_from_slice(&[p[2], p[1], p[0]]);
                }
            }
        }
    }
    if channels == 1 {
        let g = GrayImage::from_raw(w, h, buf).ok_or_else(|| err("frame size".into()))?;
        Ok((FrameImage::Gray(g), "Mono8"))
    } else {
        let c = RgbImage::from_raw(w, h, buf).ok_or_else(|| err("frame size".into()))?;
        Ok((FrameImage::Rgb(c), "BGR8"))
    }
}

impl LiveSource for OpenCvCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_live(&mut self) -> Result<Option<LiveFrame>> {
        let ok = self
            .cap
            .read(&mut self.mat)
            .map_err(cv_err(&self.name, "read"))?;
        if !ok || self.mat.empty() {
            if self.target.is_device() {
                return Err(DatasetsError::Live {
                    camera: self.name.clone(),
                    problem: "the device stopped delivering frames (unplugged?)".into(),
                });
            }
            return Ok(None);
        }
        let arrival = host_now_ns();
        let (image, format) = image_of(&self.name, &self.mat)?;
        let stamp = if self.target.is_device() {
            arrival
        } else {
            let ms = self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(0.0);
            if ms.is_finite() && ms > 0.0 {
                (ms * 1e6) as u64
            } else {
                // No position (image sequences): a 25 Hz clock from the frame index.
                self.next_id * 40_000_000
            }
        };
        let id = self.next_id;
        self.next_id += 1;
        self.counters.frames += 1;
        Ok(Some(LiveFrame {
            frame: Frame::new(stamp, self.name.clone(), image),
            frame_id: id,
            arrival_ns: arrival,
            pixel_format: format.into(),
        }))
    }

    fn counters(&self) -> CaptureCounters {
        self.counters
    }
}

impl FrameSource for OpenCvCamera {
    fn next_frame(&mut self) -> Result<Option<Frame>> {
        Ok(self.next_live()?.map(|f| f.frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_parse() {
        assert_eq!(OpenCvTarget::parse("0"), OpenCvTarget::Index(0));
        assert_eq!(
            OpenCvTarget::parse("gst:videotestsrc ! appsink"),
            OpenCvTarget::Gstreamer("videotestsrc ! appsink".into())
        );
        assert_eq!(
            OpenCvTarget::parse("a/b.avi"),
            OpenCvTarget::Path("a/b.avi".into())
        );
    }

    /// A white square moving 2 px per frame on grey, as the test's reference.
    fn square(k: u32) -> RgbImage {
        RgbImage::from_fn(64, 48, |x, y| {
            let inside = (10 + 2 * k..20 + 2 * k).contains(&x) && (15..25).contains(&y);
            if inside {
                image::Rgb([250, 250, 250])
            } else {
                image::Rgb([40, 60, 80])
            }
        })
    }

    /// A video file written by OpenCV (MJPG in AVI, OpenCV's built-in encoder) reads back
    /// through the same interface: 20 frames, RGB, increasing stamps and ids, then the end.
    #[test]
    fn mjpg_avi_file_reads_back() {
        use opencv::core::Size;
        let dir = std::env::temp_dir().join(format!("vservo-live-avi-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("clip.avi");
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
        let mut w = videoio::VideoWriter::new(
            path.to_str().unwrap(),
            fourcc,
            25.0,
            Size::new(64, 48),
            true,
        )
        .unwrap();
        assert!(w.is_opened().unwrap(), "no MJPG writer");
        for k in 0..20 {
            // RGB -> BGR bytes for OpenCV.
            let bgr: Vec<u8> = square(k)
                .pixels()
                .flat_map(|p| [p[2], p[1], p[0]])
                .collect();
            let m = Mat::new_rows_cols_with_data(48, 64 * 3, &bgr).unwrap();
            let m = m.reshape(3, 48).unwrap();
            w.write(&m).unwrap();
        }
        w.release().unwrap();
        let mut cam = OpenCvCamera::open(
            &OpenCvTarget::Path(path.to_str().unwrap().into()),
            &CameraSettings::default(),
        )
        .unwrap();
        let mut n = 0u32;
        let mut last_stamp = None;
        while let Some(f) = cam.next_live().unwrap() {
            assert_eq!(f.frame_id, u64::from(n));
            assert_eq!(f.pixel_format, "BGR8");
            let FrameImage::Rgb(c) = &f.frame.image else {
                panic!("rgb expected")
            };
            assert_eq!(c.dimensions(), (64, 48));
            // JPEG is lossy: the square's centre is bright, the background is the grey-blue.
            let centre = c.get_pixel(15 + 2 * n, 20);
            assert!(centre.0.iter().all(|&v| v > 200), "frame {n}: {centre:?}");
            let bg = c.get_pixel(2, 40);
            assert!((i32::from(bg[2]) - 80).abs() < 12 && (i32::from(bg[0]) - 40).abs() < 12);
            assert!(last_stamp.is_none_or(|l| f.frame.stamp_ns > l));
            last_stamp = Some(f.frame.stamp_ns);
            n += 1;
        }
        assert_eq!(n, 20);
        assert_eq!(cam.counters().frames, 20);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A GStreamer pipeline string (GStreamer's own test source), when OpenCV was built with
    /// GStreamer and the base plugins are installed; skipped with the reason otherwise.
    #[test]
    fn gstreamer_pipeline() {
        let target = OpenCvTarget::parse(
            "gst:videotestsrc num-buffers=5 ! video/x-raw,width=64,height=48 ! videoconvert ! video/x-raw,format=BGR ! appsink",
        );
        let mut cam = match OpenCvCamera::open(&target, &CameraSettings::default()) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("skipped: no GStreamer capture here: {e}");
                return;
            }
        };
        let mut n = 0;
        while let Some(f) = cam.next_live().unwrap() {
            assert_eq!(f.frame.image.dimensions(), (64, 48));
            assert_eq!(f.frame_id, n);
            n += 1;
        }
        assert_eq!(n, 5);
    }

    #[test]
    fn missing_files_are_clear_errors() {
        let e = OpenCvCamera::open(
            &OpenCvTarget::Path("/nonexistent/clip.avi".into()),
            &CameraSettings::default(),
        )
        .err()
        .expect("error")
        .to_string();
        assert!(e.contains("/nonexistent/clip.avi"), "{e}");
        assert!(!e.contains('\n'), "{e}");
    }
}
