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
//! Centerline and AprilTag trackers are not wired to recorded streams yet.

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Deserialize;
use std::io::Write;
use std::path::Path;
use vservo_calib::ImagePoint;
use vservo_datasets::mcap::foxglove::{
    Color, ImageAnnotations, PointsAnnotation, PointsType, TextAnnotation,
};
use vservo_datasets::mcap::{FrameCompression, McapFile, McapFrames, McapWriter, ReadMode};
use vservo_vision::{
    BlobKind, BlobParams, BlobTracker, MeLineTracker, MeParams, Polarity, Tracked,
};

fn default_threshold() -> u8 {
    150
}

/// A tracker file.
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
}

/// Read and check a tracker file.
pub fn load_config(path: &Path) -> Result<TrackerConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("tracker config {}: cannot read", path.display()))?;
    let c: TrackerConfig = toml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "tracker config {}: {}",
            path.display(),
            e.to_string().replace('\n', " ")
        )
    })?;
    match &c {
        TrackerConfig::Blobs { seeds, .. } => {
            if seeds.is_empty() {
                bail!("tracker config {}: `seeds` is empty", path.display());
            }
            if seeds.iter().flatten().any(|v| !v.is_finite()) {
                bail!("tracker config {}: a seed is not finite", path.display());
            }
        }
        TrackerConfig::Line { init, me, .. } => {
            if init.iter().any(|v| !v.is_finite()) {
                bail!("tracker config {}: `init` is not finite", path.display());
            }
            me.validate()
                .with_context(|| format!("tracker config {}: [me]", path.display()))?;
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
    let (mut w, _) = crate::sequence_csv::open(out, header, 0, false)?;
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
