//! `vservo track --mcap in.mcap --topic T --config tracker.toml --out features.csv
//! [--annotate out.mcap]`: run a configured tracker over a recorded image topic, write one CSV
//! row per frame (and per blob), and optionally an MCAP with the frames and
//! `foxglove.ImageAnnotations` of what was tracked.
//!
//! The tracker file (TOML) says which tracker and how it starts:
//!
//! ```toml
//! kind = "blobs"            # grey-level blobs, seeded in the first frame
//! seeds = [[320.5, 240.0], [400.0, 250.0]]
//! threshold = 150           # optional (default 150)
//! dark = false              # optional: blobs darker than the background
//! min_area_px = 20.0        # optional
//! max_area_px = 20000.0     # optional
//! ```
//!
//! ```toml
//! kind = "line"             # one straight edge, moving edges
//! init = [100.0, 50.0, 400.0, 60.0]   # two points U1,V1,U2,V2 on it in the first frame
//! reinit = false           # optional: start again from `init` when the line is lost
//! [me]                      # optional MeParams fields
//! range_px = 8
//! ```
//!
//! ```toml
//! kind = "object"           # object features (vservo_vision::measure_object), every frame
//! preset = "plug"           # optional: "plug" (default) or "socket" colours
//! roi = [0, 0, 640, 480]    # optional: x, y, w, h where to look (full frame by default)
//! [params]                  # optional ObjectParams fields over the preset
//! min_area_px = 150.0
//! ```
//!
//! ```toml
//! kind = "apriltag"         # AprilTag detection, every frame
//! family = "tag36h11"       # optional (default tag36h11)
//! decimate = 1.0            # optional quad decimation (>= 1)
//! min_decision_margin = 20.0  # optional
//! ```

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Deserialize;
use std::io::Write;
use std::path::Path;
use vservo_calib::opencv::{GrayView, TagDetection, TagDetector, TagFamily};
use vservo_calib::ImagePoint;
use vservo_datasets::mcap::foxglove::{
    Color, ImageAnnotations, PointsAnnotation, PointsType, TextAnnotation,
};
use vservo_datasets::mcap::{FrameCompression, McapFile, McapFrames, McapWriter, ReadMode};
use vservo_vision::{
    measure_object, BlobKind, BlobParams, BlobTracker, MeLineTracker, MeParams, ObjectParams,
    PartialReason, PixelRect, Polarity, Tracked,
};

fn default_threshold() -> u8 {
    150
}

/// A tracker file.
///
/// CSV columns per tracker kind (one row per frame, and per blob / tag; pixel centres at integer
/// coordinates, empty fields for what is not measured):
/// - `blobs`: `frame,stamp_ns,index,u,v,area,status` (status `ok` / `lost`).
/// - `line`: `frame,stamp_ns,a,b,c,rho,theta,sites,status` (pixel line `a u + b v + c = 0`,
///   normal form `u cos θ + v sin θ = ρ`).
/// - `object`: `frame,stamp_ns,rho,theta,centroid_u,centroid_v,tip_u,tip_v,terminal_u,terminal_v,
///   area,length,width,partial,status`: the centerline `u cos θ + v sin θ = ρ` (pixels, radians,
///   θ ∈ (−π/2, π/2]), the body centroid, the tip point n (Eq. 12 of
///   uncalibrated-peg-in-hole: centroid of the tip mark, empty when lost), the terminal point t
///   (end of the body on the tip side, on the centerline), body area (px²), length and width
///   (px); `partial` is empty, `border`, `too_short` or `no_edges`; status `ok` / `lost` (no body
///   found: every value empty).
/// - `apriltag`: `frame,stamp_ns,id,u0,v0,u1,v1,u2,v2,u3,v3,centre_u,centre_v,margin,status`:
///   one row per detected tag (corners in the AprilTag library's order, counter-clockwise from
///   the printed tag's bottom-left), one `none` row for a frame without a tag.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum TrackerConfig {
    /// Grey-level blobs seeded in the first frame.
    Blobs {
        /// Seed pixels (u, v) of the blobs in the first frame.
        seeds: Vec<[f64; 2]>,
        /// Grey threshold.
        #[serde(default = "default_threshold")]
        threshold: u8,
        /// Blobs darker than the background.
        #[serde(default)]
        dark: bool,
        /// Smallest blob area, px².
        min_area_px: Option<f64>,
        /// Largest blob area, px².
        max_area_px: Option<f64>,
    },
    /// One straight edge tracked by moving edges.
    Line {
        /// Two points U1, V1, U2, V2 on the edge in the first frame, pixels.
        init: [f64; 4],
        /// Moving-edge parameters.
        #[serde(default)]
        me: MeParams,
        /// Start again from `init` in a frame where the line is lost (a live view whose edge
        /// moves out of the image, as on Aravis's fake camera). Default false.
        #[serde(default)]
        reinit: bool,
    },
    /// Object features of one coloured object (plug or socket), measured in every frame.
    Object {
        /// Colour preset the `params` start from: `plug` (default) or `socket`.
        #[serde(default)]
        preset: ObjectPreset,
        /// Where to look: x, y, w, h pixels (full frame when absent).
        roi: Option<[u32; 4]>,
        /// `ObjectParams` fields over the preset's (partial tables are allowed).
        #[serde(default)]
        params: Option<toml::Table>,
    },
    /// AprilTags detected in every frame.
    Apriltag {
        /// Tag family, the library's name (default `tag36h11`).
        #[serde(default = "default_family")]
        family: String,
        /// Quad decimation (>= 1, default 1).
        decimate: Option<f32>,
        /// Smallest decision margin of a kept detection.
        min_decision_margin: Option<f32>,
    },
}

fn default_family() -> String {
    "tag36h11".into()
}

/// The colour presets of [`TrackerConfig::Object`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectPreset {
    /// `ObjectParams::plug()`.
    #[default]
    Plug,
    /// `ObjectParams::socket()`.
    Socket,
}

/// The object parameters of a preset with the fields of `table` over them.
fn object_params(preset: ObjectPreset, table: Option<&toml::Table>) -> Result<ObjectParams> {
    let base = match preset {
        ObjectPreset::Plug => ObjectParams::plug(),
        ObjectPreset::Socket => ObjectParams::socket(),
    };
    let Some(t) = table else {
        return Ok(base);
    };
    let mut merged = toml::Table::try_from(&base).context("object parameters")?;
    for (k, v) in t {
        if !merged.contains_key(k) {
            bail!("[params]: unknown field `{k}`");
        }
        merged.insert(k.clone(), v.clone());
    }
    let p: ObjectParams = toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| anyhow::anyhow!("[params]: {}", e.message()))?;
    p.validate().context("[params]")?;
    Ok(p)
}

/// Read and check a tracker file.
pub fn load_config(path: &Path) -> Result<TrackerConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("tracker config {}: cannot read", path.display()))?;
    config_from_toml(&text, &format!("tracker config {}", path.display()))
}

/// Parse and check the TOML text of a tracker file; errors start with `name`.
pub fn config_from_toml(text: &str, name: &str) -> Result<TrackerConfig> {
    let c: TrackerConfig = toml::from_str(text)
        .map_err(|e| anyhow::anyhow!("{name}: {}", e.to_string().replace('\n', " ")))?;
    match &c {
        TrackerConfig::Blobs { seeds, .. } => {
            if seeds.is_empty() {
                bail!("{name}: `seeds` is empty");
            }
            if seeds.iter().flatten().any(|v| !v.is_finite()) {
                bail!("{name}: a seed is not finite");
            }
        }
        TrackerConfig::Line { init, me, .. } => {
            if init.iter().any(|v| !v.is_finite()) {
                bail!("{name}: `init` is not finite");
            }
            me.validate().with_context(|| format!("{name}: [me]"))?;
        }
        TrackerConfig::Object {
            preset,
            roi,
            params,
        } => {
            object_params(*preset, params.as_ref()).with_context(|| name.to_string())?;
            if let Some(r) = roi {
                if r[2] == 0 || r[3] == 0 {
                    bail!("{name}: `roi` {r:?} is empty");
                }
            }
        }
        TrackerConfig::Apriltag { .. } => {
            // Family, decimation and margin are checked by building the detector.
            FrameTracker::new(&c).with_context(|| name.to_string())?;
        }
    }
    Ok(c)
}

/// Counts of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackMcapStats {
    /// Frames processed.
    pub frames: usize,
    /// Lost (frame, feature) pairs.
    pub lost: usize,
}

enum Tracker {
    Blobs(Box<BlobTracker>, Vec<ImagePoint>),
    Line(Box<MeLineTracker>, [f64; 4], bool),
    Object(Box<ObjectParams>, Option<PixelRect>),
    Apriltag(TagThread),
}

/// An AprilTag detector on its own thread (the library's detector is not `Send`, the
/// [`FrameTracker`] must be: `track --camera` runs it on a pipeline thread). The thread ends when
/// the tracker is dropped.
struct TagThread {
    images: std::sync::mpsc::Sender<image::GrayImage>,
    found: std::sync::mpsc::Receiver<std::result::Result<Vec<TagDetection>, String>>,
}

impl TagThread {
    fn start(family: TagFamily, decimate: Option<f32>, margin: Option<f32>) -> Result<Self> {
        let (images, rx) = std::sync::mpsc::channel::<image::GrayImage>();
        let (tx, found) = std::sync::mpsc::channel();
        let (ready_tx, ready) = std::sync::mpsc::channel::<std::result::Result<(), String>>();
        std::thread::Builder::new()
            .name("apriltag".into())
            .spawn(move || {
                let made = (|| -> vservo_calib::Result<TagDetector> {
                    let mut d = TagDetector::new(family)?;
                    if let Some(v) = decimate {
                        d.set_decimate(v)?;
                    }
                    if let Some(v) = margin {
                        d.set_min_decision_margin(v)?;
                    }
                    Ok(d)
                })();
                let mut det = match made {
                    Ok(d) => {
                        let _ = ready_tx.send(Ok(()));
                        d
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.to_string()));
                        return;
                    }
                };
                for img in rx {
                    let r = GrayView::new(img.width(), img.height(), img.as_raw())
                        .and_then(|v| det.detect(&v))
                        .map_err(|e| e.to_string());
                    if tx.send(r).is_err() {
                        break;
                    }
                }
            })
            .context("AprilTag thread")?;
        match ready.recv() {
            Ok(Ok(())) => Ok(Self { images, found }),
            Ok(Err(e)) => bail!("{e}"),
            Err(_) => bail!("AprilTag thread ended while building the detector"),
        }
    }

    fn detect(&self, img: image::GrayImage) -> Result<Vec<TagDetection>> {
        self.images
            .send(img)
            .map_err(|_| anyhow::anyhow!("AprilTag thread ended"))?;
        match self.found.recv() {
            Ok(r) => r.map_err(|e| anyhow::anyhow!(e)),
            Err(_) => bail!("AprilTag thread ended"),
        }
    }
}

/// What [`FrameTracker::track`] found in one frame.
#[derive(Debug, Clone, Default)]
pub struct TrackedFrame {
    /// The CSV rows of the frame (no trailing newline), columns of [`FrameTracker::csv_header`].
    pub rows: Vec<String>,
    /// Foxglove annotations of what was tracked.
    pub annotations: ImageAnnotations,
    /// Features tracked in the frame.
    pub tracked: usize,
    /// Features lost in the frame.
    pub lost: usize,
    /// Tracked points (blob centroids, or the two extremities of the line), pixels.
    pub points: Vec<ImagePoint>,
}

/// The per-frame tracking of a [`TrackerConfig`], shared by `track --mcap` and
/// `track --camera`: the first frame initialises the tracker (seeds, two points), later ones
/// track.
pub struct FrameTracker {
    header: &'static str,
    tracker: Tracker,
    k: usize,
}

impl FrameTracker {
    /// A tracker of `config`, not yet initialised.
    pub fn new(config: &TrackerConfig) -> Result<Self> {
        let (header, tracker) = match config {
            TrackerConfig::Blobs {
                seeds,
                threshold,
                dark,
                min_area_px,
                max_area_px,
            } => {
                let mut p = BlobParams::white_dots();
                p.kind = BlobKind::Gray {
                    threshold: *threshold,
                    polarity: if *dark {
                        Polarity::Dark
                    } else {
                        Polarity::Bright
                    },
                };
                if let Some(v) = min_area_px {
                    p.min_area_px = *v;
                }
                if let Some(v) = max_area_px {
                    p.max_area_px = *v;
                }
                (
                    "frame,stamp_ns,index,u,v,area,status",
                    Tracker::Blobs(
                        Box::new(BlobTracker::new(p)?),
                        seeds.iter().map(|s| ImagePoint::new(s[0], s[1])).collect(),
                    ),
                )
            }
            TrackerConfig::Line { init, me, reinit } => (
                "frame,stamp_ns,a,b,c,rho,theta,sites,status",
                Tracker::Line(Box::new(MeLineTracker::new(me.clone())?), *init, *reinit),
            ),
            TrackerConfig::Object {
                preset,
                roi,
                params,
            } => (
                "frame,stamp_ns,rho,theta,centroid_u,centroid_v,tip_u,tip_v,terminal_u,terminal_v,area,length,width,partial,status",
                Tracker::Object(
                    Box::new(object_params(*preset, params.as_ref())?),
                    roi.map(|r| PixelRect::new(r[0], r[1], r[2], r[3])),
                ),
            ),
            TrackerConfig::Apriltag {
                family,
                decimate,
                min_decision_margin,
            } => {
                let family: TagFamily = family.parse()?;
                (
                    "frame,stamp_ns,id,u0,v0,u1,v1,u2,v2,u3,v3,centre_u,centre_v,margin,status",
                    Tracker::Apriltag(TagThread::start(family, *decimate, *min_decision_margin)?),
                )
            }
        };
        Ok(Self {
            header,
            tracker,
            k: 0,
        })
    }

    /// The CSV header of the rows.
    pub fn csv_header(&self) -> &'static str {
        self.header
    }

    /// Frames seen so far.
    pub fn frames(&self) -> usize {
        self.k
    }

    /// Initialise on the first frame, track on the later ones. Errors are the tracker's
    /// (bad seeds, empty frame); a lost feature is a `lost` row.
    pub fn track(&mut self, frame: &vservo_vision::Frame) -> Result<TrackedFrame> {
        let k = self.k;
        let t = frame.stamp_ns;
        let mut out = TrackedFrame::default();
        let ann = &mut out.annotations;
        match &mut self.tracker {
            Tracker::Blobs(tr, seeds) => {
                let found = if k == 0 {
                    tr.init_from_seeds(frame, seeds)?
                } else {
                    tr.track(frame)?
                };
                let mut pts = Vec::new();
                for (i, m) in found.iter().enumerate() {
                    match m {
                        Tracked::Tracked(b) => {
                            out.rows.push(format!(
                                "{k},{t},{i},{:.4},{:.4},{:.1},ok",
                                b.centroid.u_px, b.centroid.v_px, b.area_px
                            ));
                            out.tracked += 1;
                            out.points.push(b.centroid);
                            pts.push(fx(&b.centroid));
                            ann.texts.push(TextAnnotation {
                                stamp_ns: t,
                                position: [b.centroid.u_px + 8.0, b.centroid.v_px - 8.0],
                                text: i.to_string(),
                                font_size: 12.0,
                                text_color: Color::rgb8(40, 220, 40),
                                background_color: Color::default(),
                            });
                        }
                        Tracked::Lost { .. } => {
                            out.lost += 1;
                            out.rows.push(format!("{k},{t},{i},,,,lost"));
                        }
                    }
                }
                ann.points.push(PointsAnnotation {
                    stamp_ns: t,
                    kind: PointsType::Points,
                    points: pts,
                    outline_color: Color::rgb8(40, 220, 40),
                    fill_color: Color::rgb8(40, 220, 40),
                    thickness: 6.0,
                });
            }
            Tracker::Line(tr, init, reinit) => {
                let p1 = ImagePoint::new(init[0], init[1]);
                let p2 = ImagePoint::new(init[2], init[3]);
                let mut m = if k == 0 {
                    tr.init_from_points(frame, p1, p2)?
                } else {
                    tr.track(frame)?
                };
                if *reinit && k > 0 && matches!(m, Tracked::Lost { .. }) {
                    m = tr.init_from_points(frame, p1, p2)?;
                }
                match m {
                    Tracked::Tracked(l) => {
                        let (rho, theta) = l.line.to_polar();
                        out.rows.push(format!(
                            "{k},{t},{:.9},{:.9},{:.6},{:.6},{:.9},{},ok",
                            l.line.a, l.line.b, l.line.c, rho, theta, l.sites
                        ));
                        out.tracked += 1;
                        out.points.extend_from_slice(&l.extremities);
                        ann.points.push(PointsAnnotation {
                            stamp_ns: t,
                            kind: PointsType::LineStrip,
                            points: vec![fx(&l.extremities[0]), fx(&l.extremities[1])],
                            outline_color: Color::rgb8(255, 255, 0),
                            fill_color: Color::default(),
                            thickness: 2.0,
                        });
                    }
                    Tracked::Lost { .. } => {
                        out.lost += 1;
                        out.rows
                            .push(format!("{k},{t},,,,,,{},lost", tr.sites().len()));
                    }
                }
            }
            Tracker::Object(params, roi) => {
                let (w, h) = frame.image.dimensions();
                // Only the normalised coefficients of the lines depend on the intrinsics, and
                // they are not written: a nominal camera of the frame's size.
                let camera = vservo_calib::Camera::new(
                    f64::from(w.max(1)),
                    f64::from(w.max(1)),
                    0.5 * f64::from(w),
                    0.5 * f64::from(h),
                    w,
                    h,
                )?;
                match measure_object(frame, &camera, params, *roi)? {
                    Tracked::Tracked(m) => {
                        let opt = |p: &Tracked<ImagePoint>| match p {
                            Tracked::Tracked(p) => format!("{:.4},{:.4}", p.u_px, p.v_px),
                            Tracked::Lost { .. } => ",".to_string(),
                        };
                        let partial = match &m.partial {
                            None => "",
                            Some(PartialReason::TouchesBorder) => "border",
                            Some(PartialReason::TooShort { .. }) => "too_short",
                            Some(PartialReason::EdgesNotFound) => "no_edges",
                        };
                        let l = &m.centerline;
                        out.rows.push(format!(
                            "{k},{t},{:.6},{:.9},{:.4},{:.4},{},{},{:.1},{:.3},{:.3},{partial},ok",
                            l.rho_px,
                            l.theta_rad,
                            m.centroid.u_px,
                            m.centroid.v_px,
                            opt(&m.tip),
                            opt(&m.terminal),
                            m.area_px,
                            m.length_px,
                            m.width_px
                        ));
                        out.tracked += 1;
                        // The centerline drawn over the body: the centroid's foot ± length / 2.
                        let (sn, cs) = l.theta_rad.sin_cos();
                        let s = m.centroid.u_px * cs + m.centroid.v_px * sn - l.rho_px;
                        let foot = [m.centroid.u_px - s * cs, m.centroid.v_px - s * sn];
                        let half = 0.5 * m.length_px;
                        let ends = [
                            ImagePoint::new(foot[0] + half * sn, foot[1] - half * cs),
                            ImagePoint::new(foot[0] - half * sn, foot[1] + half * cs),
                        ];
                        ann.points.push(PointsAnnotation {
                            stamp_ns: t,
                            kind: PointsType::LineStrip,
                            points: vec![fx(&ends[0]), fx(&ends[1])],
                            outline_color: Color::rgb8(255, 255, 0),
                            fill_color: Color::default(),
                            thickness: 2.0,
                        });
                        out.points.push(m.centroid);
                        let mut marks = Vec::new();
                        for p in [&m.tip, &m.terminal] {
                            if let Tracked::Tracked(p) = p {
                                out.points.push(*p);
                                marks.push(fx(p));
                            }
                        }
                        ann.points.push(PointsAnnotation {
                            stamp_ns: t,
                            kind: PointsType::Points,
                            points: marks,
                            outline_color: Color::rgb8(255, 0, 255),
                            fill_color: Color::rgb8(255, 0, 255),
                            thickness: 6.0,
                        });
                    }
                    Tracked::Lost { .. } => {
                        out.lost += 1;
                        out.rows.push(format!("{k},{t},,,,,,,,,,,,,lost"));
                    }
                }
            }
            Tracker::Apriltag(det) => {
                let mut tags = det.detect(frame.image.to_gray())?;
                tags.sort_by_key(|d| d.id);
                if tags.is_empty() {
                    out.rows.push(format!("{k},{t},,,,,,,,,,,,,none"));
                }
                for d in &tags {
                    let c = &d.corners;
                    out.rows.push(format!(
                        "{k},{t},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.2},ok",
                        d.id,
                        c[0].u_px,
                        c[0].v_px,
                        c[1].u_px,
                        c[1].v_px,
                        c[2].u_px,
                        c[2].v_px,
                        c[3].u_px,
                        c[3].v_px,
                        d.centre.u_px,
                        d.centre.v_px,
                        d.decision_margin
                    ));
                    out.tracked += 1;
                    out.points.push(d.centre);
                    let mut quad: Vec<[f64; 2]> = c.iter().map(fx).collect();
                    quad.push(fx(&c[0]));
                    ann.points.push(PointsAnnotation {
                        stamp_ns: t,
                        kind: PointsType::LineStrip,
                        points: quad,
                        outline_color: Color::rgb8(0, 200, 255),
                        fill_color: Color::default(),
                        thickness: 2.0,
                    });
                    ann.texts.push(TextAnnotation {
                        stamp_ns: t,
                        position: fx(&d.centre),
                        text: d.id.to_string(),
                        font_size: 14.0,
                        text_color: Color::rgb8(0, 200, 255),
                        background_color: Color::default(),
                    });
                }
            }
        }
        self.k += 1;
        Ok(out)
    }
}

/// The pixel → Foxglove annotation coordinate shift (Foxglove's origin is the top-left pixel's
/// corner; vservo's is that pixel's centre).
fn fx(p: &ImagePoint) -> [f64; 2] {
    [p.u_px + 0.5, p.v_px + 0.5]
}

/// Run the tracker of `config` over `topic` of `input`; see the module doc for the outputs.
pub fn track_mcap(
    input: &Path,
    topic: Option<&str>,
    config: &TrackerConfig,
    out: &Path,
    annotate: Option<&Path>,
    progress: bool,
) -> Result<TrackMcapStats> {
    track_mcap_live(input, topic, config, out, annotate, progress, None)
}

/// [`track_mcap`], streaming what `annotate` writes (each frame and its annotations) to a live
/// view too.
pub fn track_mcap_live(
    input: &Path,
    topic: Option<&str>,
    config: &TrackerConfig,
    out: &Path,
    annotate: Option<&Path>,
    progress: bool,
    live: Option<&crate::runtime::live::LiveLink>,
) -> Result<TrackMcapStats> {
    let ann_schema = vservo_datasets::mcap::SchemaSpec::known(
        vservo_datasets::mcap::foxglove::IMAGE_ANNOTATIONS,
    )
    .context("no schema foxglove.ImageAnnotations")?;
    let file = McapFile::open(input)?;
    let mut frames = McapFrames::new(&file, topic)?;
    let topic = frames.topic().to_string();
    let total = if file.mode() == ReadMode::Indexed {
        file.info()?
            .topics
            .iter()
            .find(|t| t.topic == topic)
            .map(|t| t.message_count as usize)
    } else {
        None
    };
    let mut tracker = FrameTracker::new(config)?;
    let header = tracker.csv_header();
    let (mut w, _) = crate::tools::sequence_csv::open(out, header, 0, false)?;
    let bar = match (progress, total) {
        (false, _) => ProgressBar::hidden(),
        (true, Some(n)) => ProgressBar::new(n as u64).with_style(
            ProgressStyle::with_template("[{bar:30}] {pos}/{len} frames")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        ),
        (true, None) => ProgressBar::new_spinner().with_style(
            ProgressStyle::with_template("{spinner} {pos} frames")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        ),
    };
    let mut ann_out = match annotate {
        Some(p) => Some(McapWriter::create(p)?),
        None => None,
    };
    let ann_topic = format!("{}/annotations", topic.trim_end_matches('/'));
    let mut stats = TrackMcapStats { frames: 0, lost: 0 };
    while let Some(frame) = vservo_datasets::FrameSource::next_frame(&mut frames)? {
        let k = tracker.frames();
        let t = frame.stamp_ns;
        let what = || format!("{} frame {k} (stamp {t} ns)", input.display());
        let found = tracker.track(&frame).with_context(what)?;
        for row in &found.rows {
            writeln!(w, "{row}")?;
        }
        stats.lost += found.lost;
        if let Some(a) = ann_out.as_mut() {
            a.write_frame(&topic, &frame, FrameCompression::Raw)?;
            a.write_annotations(&ann_topic, &found.annotations, t)?;
        }
        if let Some(l) = live {
            l.frame(&topic, &frame, t, false)?;
            l.message(&ann_topic, &ann_schema, t, || found.annotations.encode())?;
            l.end_step()?;
        }
        stats.frames += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    w.flush()?;
    if let Some(a) = ann_out {
        a.finish()?;
    }
    Ok(stats)
}
