//! Tracking mode for the object features of [`crate::measure_object`]: after one full
//! measurement, each frame only searches around the predicted silhouette edges, the body's two
//! ends and the tip mark.
//!
//! Per frame ([`ObjectTracker::track`]), from the last measurement extrapolated at constant
//! velocity from the last two (edges' angles and ρ, ends, tip point):
//!
//! 1. **Edges**: 1-D profiles of the body-colour chroma channel (read straight from the RGB
//!    frame, with the chroma direction of the last full measurement) across each of the last two
//!    silhouette edges, between the body's ends trimmed by `end_trim_widths` widths (as the full
//!    measurement does: no end caps, no tip mark). A first pass over ±`search_px` takes on each
//!    profile the inside → outside drop nearest to the predicted edge; a total-least-squares
//!    line with MAD outlier rejection is fitted; it stands for the first pass of the full
//!    measurement's sub-pixel stage (which starts from the Hough line), and the
//!    `refine_iterations - 1` (at least 1) other passes follow, as there (±`edge_search_px`
//!    around the line of the pass before, the same profiles, fit and outlier rejection). The centerline is the bisector of the two edges, as in the full measurement.
//! 2. **Ends**: a profile along the new centerline through each last end (±`search_px`); the end
//!    is the outermost crossing of the half level between the chroma inside and outside.
//!    The terminal point is the tip-side end (on the centerline, sub-pixel; the full
//!    measurement's is the region's extreme pixel centre + ½ px, on the centerline).
//! 3. **Tip point**: the soft-membership centroid of the tip-mark component (the same blob
//!    measurement as the full path) in a window around its last bounding box, moved with the
//!    tip-side end.
//!
//! Consistency checks, any failing one re-initialises with a full-frame measurement of the same
//! frame and says why ([`ReinitReason`]): too few edge points on an edge, the width or length
//! changed by more than `max_width_change` / `max_length_change`, an end or the tip not found,
//! the body near the image border, another frame size. A full measurement that is lost or
//! partial is returned as it is, and the next frame is measured in full again.

// `!(x > y)` is used on purpose: it is also true when x is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use image::RgbImage;
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImagePoint};

use crate::blob::PixelRect;
use crate::detect::candidates;
use crate::error::{Result, VisionError};
use crate::frame::{Frame, FrameImage};
use crate::measurement::Tracked;
use crate::object::{
    bisector, edge_distance, edge_pass, measure_full, refine_edge, tip_blob_params, tracked_point,
    ChromaSource, Line, ObjectMeasurement, ObjectParams, RgbChroma, TrackSeed,
};

/// Settings of the tracking mode (the feature extraction itself is set by [`ObjectParams`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ObjectTrackerParams {
    /// Half length of the first edge pass and of the end profiles, pixels: the largest
    /// departure of an edge or an end from its constant-velocity prediction (from the last two
    /// frames; the first frame after a full measurement has no velocity: the largest motion).
    /// Default 8 (VGA-sized motions; scale it with the frame for the same physical motion).
    pub search_px: f64,
    /// An edge is lost when fewer than this fraction of its profiles find it in the first pass.
    /// Default 0.5.
    pub min_edge_fraction: f64,
    /// Re-initialise when the width between the edges changes by more than this fraction from
    /// one frame to the next. Default 0.15.
    pub max_width_change: f64,
    /// Re-initialise when the length between the two ends changes by more than this fraction.
    /// Default 0.15.
    pub max_length_change: f64,
    /// Re-initialise when a corner of the tracked body comes closer to the image border than
    /// this, pixels (the full measurement then reports it partial). Default 2.
    pub border_margin_px: f64,
}

impl Default for ObjectTrackerParams {
    fn default() -> Self {
        Self {
            search_px: 8.0,
            min_edge_fraction: 0.5,
            max_width_change: 0.15,
            max_length_change: 0.15,
            border_margin_px: 2.0,
        }
    }
}

impl ObjectTrackerParams {
    /// Check the ranges; [`VisionError::InvalidParams`] names the first bad field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, problem: String| {
            Err(VisionError::InvalidParams { field, problem })
        };
        if !(self.search_px.is_finite() && self.search_px >= 1.0 && self.search_px <= 200.0) {
            return bad(
                "search_px",
                format!("{} is not in [1, 200]", self.search_px),
            );
        }
        if !(self.min_edge_fraction.is_finite() && (0.0..=1.0).contains(&self.min_edge_fraction)) {
            return bad(
                "min_edge_fraction",
                format!("{} is not in [0, 1]", self.min_edge_fraction),
            );
        }
        for (field, x) in [
            ("max_width_change", self.max_width_change),
            ("max_length_change", self.max_length_change),
        ] {
            if !(x.is_finite() && x > 0.0) {
                return bad(field, format!("{x} must be finite and > 0"));
            }
        }
        if !(self.border_margin_px.is_finite() && self.border_margin_px >= 0.0) {
            return bad(
                "border_margin_px",
                format!("{} must be finite and >= 0", self.border_margin_px),
            );
        }
        Ok(())
    }
}

/// Why a frame was measured in full rather than tracked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ReinitReason {
    /// Nothing to track: the first frame, after [`ObjectTracker::reset`], or the last
    /// measurement was lost or partial.
    NotTracking,
    /// The frame's size differs from the last one's.
    FrameSizeChanged {
        /// Last frame's size, pixels.
        previous: (u32, u32),
        /// This frame's size.
        now: (u32, u32),
    },
    /// Too few profiles found an edge (0: the edge on the −normal side, 1: the other).
    EdgeLost {
        /// Which edge.
        edge: usize,
        /// Profiles that found it.
        found: usize,
        /// Profiles searched.
        profiles: usize,
    },
    /// The width between the edges changed too much.
    WidthChanged {
        /// Last width, pixels.
        previous_px: f64,
        /// This frame's.
        now_px: f64,
    },
    /// The length between the ends changed too much.
    LengthChanged {
        /// Last length, pixels.
        previous_px: f64,
        /// This frame's.
        now_px: f64,
    },
    /// An end of the body was not found on the centerline (0: the far end, 1: the tip end).
    EndNotFound {
        /// Which end.
        end: usize,
    },
    /// The tip mark was not found around its last position.
    TipNotFound,
    /// The body came within `border_margin_px` of the image border.
    NearBorder,
    /// The body is too short between its trimmed ends for edge profiles.
    TooShort,
}

/// How a frame was measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ObjectTrackMode {
    /// Searched around the last measurement only.
    Tracked,
    /// Measured on the full frame ([`crate::measure_object`]), for this reason.
    FullFrame {
        /// Why.
        reason: ReinitReason,
    },
}

/// One frame's result of an [`ObjectTracker`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectTrack {
    /// The features. In tracking mode no region is segmented: `centerline_moments` is the
    /// centerline, `centerline_hough` is `None`, `centroid` the midpoint of the two ends,
    /// `area_px` length × width, `width_px` the distance between the edges at that midpoint,
    /// `bbox` the box around the two edges between the ends.
    pub measurement: Tracked<ObjectMeasurement>,
    /// Tracked or measured in full, and why.
    pub mode: ObjectTrackMode,
}

#[derive(Debug, Clone)]
struct State {
    /// The last measurement.
    seed: TrackSeed,
    /// The one before, when that frame was tracked or measured in full too (motion prediction).
    prev: Option<TrackSeed>,
    dims: (u32, u32),
    length_px: f64,
}

/// `last` extrapolated at constant velocity from `before`: each edge's normal angle and ρ, the
/// ends and the tip point linearly; the tip's box moved with the tip.
fn predict(last: &TrackSeed, before: Option<&TrackSeed>) -> TrackSeed {
    let Some(b) = before else {
        return last.clone();
    };
    let pi = std::f64::consts::PI;
    let line = |l: &Line, o: &Line| {
        let (t1, t0) = (l.n[1].atan2(l.n[0]), o.n[1].atan2(o.n[0]));
        let dt = (t1 - t0 + pi).rem_euclid(2.0 * pi) - pi;
        let t = t1 + dt;
        Line {
            n: [t.cos(), t.sin()],
            rho: 2.0 * l.rho - o.rho,
        }
    };
    let point = |p: [f64; 2], q: [f64; 2]| [2.0 * p[0] - q[0], 2.0 * p[1] - q[1]];
    let edges = [
        line(&last.edges[0], &b.edges[0]),
        line(&last.edges[1], &b.edges[1]),
    ];
    TrackSeed {
        edges,
        centre: bisector(&edges[0], &edges[1]).unwrap_or(last.centre),
        ends: [
            point(last.ends[0], b.ends[0]),
            point(last.ends[1], b.ends[1]),
        ],
        tip: point(last.tip, b.tip),
        ..last.clone()
    }
}

/// Object features of one object through a sequence of frames: a full measurement
/// ([`crate::measure_object`]) to start and whenever tracking fails a consistency check, a local
/// search around the last measurement otherwise (see the module docs).
#[derive(Debug, Clone)]
pub struct ObjectTracker {
    params: ObjectParams,
    tracking: ObjectTrackerParams,
    state: Option<State>,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn unit(a: [f64; 2], b: [f64; 2]) -> Option<[f64; 2]> {
    let d = dist(a, b);
    (d > 1e-9).then(|| [(b[0] - a[0]) / d, (b[1] - a[1]) / d])
}

/// Profiles of the first (wide) edge pass per edge, at most: it only has to bring the line within
/// the ±`edge_search_px` of the sub-pixel passes, which use up to 160.
const WIDE_PROFILES: f64 = 32.0;

/// Sample step of the first edge pass, pixels (the sub-pixel passes: 0.25).
const WIDE_STEP_PX: f64 = 0.5;

/// Edge on the profile through `p0` along `out` (inside → outside, chroma
/// decreasing), ±`half` px, sampled every [`WIDE_STEP_PX`]: of the local maxima of the drop whose sum within 1.25 px exceeds
/// `min_drop`, the one nearest to `p0`; its position is the centroid of the drop within 1.25 px
/// (as [`crate::object`]'s profile edge). Offset along `out`, pixels.
fn nearest_edge(
    src: &impl ChromaSource,
    p0: [f64; 2],
    out: [f64; 2],
    half: f64,
    min_drop: f64,
) -> Option<f64> {
    const STEP: f64 = WIDE_STEP_PX;
    // On the stack up to a 64 px half length.
    crate::object::with_profile_drops::<257, _>(src, p0, out, half, STEP, |drops, k| {
        let span = (1.25 / STEP) as usize;
        let pos = |i: usize| (i as f64 + 0.5) * STEP - k as f64 * STEP;
        let window = |i: usize| (i.saturating_sub(span), (i + span).min(drops.len() - 1));
        let positive_sum = |(a, b): (usize, usize)| drops[a..=b].iter().map(|g| g.max(0.0)).sum();
        // Local maxima, nearest to the centre first: scan outwards from the middle.
        let centre = drops.len() / 2;
        let mut best: Option<(f64, usize, f64)> = None;
        for d in 0..=centre {
            for i in [centre.wrapping_sub(d), centre + d] {
                if i >= drops.len() || (d == 0 && i != centre) {
                    continue;
                }
                let g = drops[i];
                let left = if i > 0 {
                    drops[i - 1]
                } else {
                    f64::NEG_INFINITY
                };
                let right = drops.get(i + 1).copied().unwrap_or(f64::NEG_INFINITY);
                if !(g > 0.0 && g >= left && g > right) {
                    continue;
                }
                let total: f64 = positive_sum(window(i));
                if !(total > min_drop) {
                    continue;
                }
                let dist = pos(i).abs();
                if best.is_none_or(|(bd, _, _)| dist < bd) {
                    best = Some((dist, i, total));
                }
            }
            if best.is_some_and(|(bd, _, _)| bd < (d as f64) * STEP) {
                break;
            }
        }
        let (_, i, total) = best?;
        let (a, b) = window(i);
        let moment: f64 = (a..=b).map(|j| drops[j].max(0.0) * pos(j)).sum();
        Some(moment / total)
    })
}

/// The end of the body on the profile through `p0` along `out` (inside → outside), ±`half` px:
/// the outermost crossing of the half level between the first (inside) and last (outside)
/// samples, linearly interpolated. `None` when the two differ by less than `min_drop`.
fn end_on_profile(
    src: &impl ChromaSource,
    p0: [f64; 2],
    out: [f64; 2],
    half: f64,
    min_drop: f64,
) -> Option<f64> {
    const STEP: f64 = 0.25;
    let k = (half / STEP).ceil() as i64;
    let mut vals = Vec::with_capacity(2 * k as usize + 1);
    for i in -k..=k {
        let t = i as f64 * STEP;
        vals.push(src.chroma_at(p0[0] + t * out[0], p0[1] + t * out[1])?);
    }
    // Inside and outside levels: means of the first and last 1 px.
    let m = (1.0 / STEP) as usize;
    let inside = vals[..m].iter().sum::<f64>() / m as f64;
    let outside = vals[vals.len() - m..].iter().sum::<f64>() / m as f64;
    if !(inside - outside > min_drop) {
        return None;
    }
    let level = 0.5 * (inside + outside);
    // Outermost sample at or above the level, then the crossing towards the next one.
    let j = (0..vals.len() - 1).rev().find(|&j| vals[j] >= level)?;
    let (a, b) = (vals[j], vals[j + 1]);
    let f = if a > b { (a - level) / (a - b) } else { 0.0 };
    Some((j as f64 + f) * STEP - k as f64 * STEP)
}

impl ObjectTracker {
    /// A tracker with validated parameters, not yet initialised.
    pub fn new(params: ObjectParams, tracking: ObjectTrackerParams) -> Result<Self> {
        params.validate()?;
        tracking.validate()?;
        Ok(Self {
            params,
            tracking,
            state: None,
        })
    }

    /// The feature-extraction parameters.
    pub fn params(&self) -> &ObjectParams {
        &self.params
    }

    /// The tracking-mode parameters.
    pub fn tracking_params(&self) -> &ObjectTrackerParams {
        &self.tracking
    }

    /// True when the next frame will be tracked (not measured in full).
    pub fn is_tracking(&self) -> bool {
        self.state.is_some()
    }

    /// Forget the last measurement: the next frame is measured in full.
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Measure the object in `frame`: tracked from the last measurement when there is one and
    /// every consistency check passes, else measured in full (see the module docs).
    ///
    /// Errors: as [`crate::measure_object`] (empty or grey frame, OpenCV failure).
    pub fn track(&mut self, frame: &Frame, camera: &Camera) -> Result<ObjectTrack> {
        let reason = match self.state.take() {
            None => ReinitReason::NotTracking,
            Some(state) => match self.track_from(&state, frame, camera)? {
                Ok((m, next)) => {
                    self.state = Some(next);
                    return Ok(ObjectTrack {
                        measurement: Tracked::Tracked(m),
                        mode: ObjectTrackMode::Tracked,
                    });
                }
                Err(reason) => reason,
            },
        };
        let (m, seed) = measure_full(frame, camera, &self.params, None)?;
        let dims = frame.image.dimensions();
        self.state = seed.map(|seed| State {
            length_px: dist(seed.ends[0], seed.ends[1]),
            seed,
            prev: None,
            dims,
        });
        Ok(ObjectTrack {
            measurement: m,
            mode: ObjectTrackMode::FullFrame { reason },
        })
    }

    /// One tracking step; `Ok(Err(reason))` when a check fails.
    fn track_from(
        &self,
        st: &State,
        frame: &Frame,
        camera: &Camera,
    ) -> Result<std::result::Result<(ObjectMeasurement, State), ReinitReason>> {
        let dims = frame.image.dimensions();
        let FrameImage::Rgb(rgb) = &frame.image else {
            // The full measurement reports the error.
            return Ok(Err(ReinitReason::NotTracking));
        };
        if dims != st.dims {
            return Ok(Err(ReinitReason::FrameSizeChanged {
                previous: st.dims,
                now: dims,
            }));
        }
        Ok(self.track_rgb(st, frame, rgb, camera))
    }

    fn track_rgb(
        &self,
        st: &State,
        frame: &Frame,
        rgb: &RgbImage,
        camera: &Camera,
    ) -> std::result::Result<(ObjectMeasurement, State), ReinitReason> {
        let p = &self.params;
        let tp = &self.tracking;
        let last = &st.seed;
        let seed = &predict(last, st.prev.as_ref());
        let src = RgbChroma::new(rgb, seed.chroma_dir);
        let min_drop = 0.3 * seed.body_chroma;
        let [far, tip_end] = seed.ends;
        let axis = unit(far, tip_end).ok_or(ReinitReason::TooShort)?;
        let length = dist(far, tip_end);
        let trim = p.end_trim_widths * seed.width_px;
        let s_fit = (trim, length - trim);
        if !(s_fit.1 - s_fit.0 >= 5.0) {
            return Err(ReinitReason::TooShort);
        }
        let flip = |l: Line| Line {
            n: [-l.n[0], -l.n[1]],
            rho: -l.rho,
        };
        // Edges: outward normals are −n for edge 0 and +n for edge 1.
        let mut edges = [seed.edges[0], seed.edges[1]];
        for (k, edge) in edges.iter_mut().enumerate() {
            let out = if k == 0 { flip(*edge) } else { *edge };
            let find = |p0, n| nearest_edge(&src, p0, n, tp.search_px, min_drop);
            let lost = ReinitReason::EdgeLost {
                edge: k,
                found: 0,
                profiles: 0,
            };
            let (wide, found, profiles) =
                edge_pass(out, far, axis, s_fit, WIDE_PROFILES, find).ok_or(lost)?;
            if (found as f64) < tp.min_edge_fraction * profiles as f64 {
                return Err(ReinitReason::EdgeLost {
                    edge: k,
                    found,
                    profiles,
                });
            }
            // The wide pass stands for the first of the full measurement's passes (which
            // starts from the Hough line): `refine_iterations - 1` sub-pixel passes follow it.
            let fine_params = ObjectParams {
                refine_iterations: p.refine_iterations.saturating_sub(1).max(1),
                ..p.clone()
            };
            let fine = refine_edge(&src, wide, far, axis, s_fit, &fine_params, min_drop).ok_or(
                ReinitReason::EdgeLost {
                    edge: k,
                    found,
                    profiles,
                },
            )?;
            *edge = (if k == 0 { flip(fine) } else { fine }).oriented(seed.centre.n);
        }
        let centre = bisector(&edges[0], &edges[1])
            .ok_or(ReinitReason::EdgeLost {
                edge: 0,
                found: 0,
                profiles: 0,
            })?
            .oriented(seed.centre.n);
        // Ends along the new centerline.
        let axis_new = {
            let a = [centre.n[1], -centre.n[0]];
            if a[0] * axis[0] + a[1] * axis[1] < 0.0 {
                [-a[0], -a[1]]
            } else {
                a
            }
        };
        let mut ends = [far, tip_end];
        for (k, e) in ends.iter_mut().enumerate() {
            let out = if k == 0 {
                [-axis_new[0], -axis_new[1]]
            } else {
                axis_new
            };
            let p0 = centre.foot(*e);
            let t = end_on_profile(&src, p0, out, tp.search_px, min_drop)
                .ok_or(ReinitReason::EndNotFound { end: k })?;
            *e = [p0[0] + t * out[0], p0[1] + t * out[1]];
        }
        let length_new = dist(ends[0], ends[1]);
        if !((length_new - st.length_px).abs() <= tp.max_length_change * st.length_px) {
            return Err(ReinitReason::LengthChanged {
                previous_px: st.length_px,
                now_px: length_new,
            });
        }
        let mid = [
            0.5 * (ends[0][0] + ends[1][0]),
            0.5 * (ends[0][1] + ends[1][1]),
        ];
        let width = edge_distance(&centre, &edges, mid).unwrap_or(f64::NAN);
        if !((width - last.width_px).abs() <= tp.max_width_change * last.width_px) {
            return Err(ReinitReason::WidthChanged {
                previous_px: last.width_px,
                now_px: width,
            });
        }
        // Corners: the edges at the normals through the two ends.
        let (w, h) = (rgb.width() as f64, rgb.height() as f64);
        let mut corners = Vec::with_capacity(4);
        for e in &ends {
            for edge in &edges {
                // Point of `edge` on the normal of `centre` through `e`.
                let den = centre.n[0] * edge.n[0] + centre.n[1] * edge.n[1];
                let t = -edge.dist(*e) / den;
                corners.push([e[0] + t * centre.n[0], e[1] + t * centre.n[1]]);
            }
        }
        let margin = tp.border_margin_px;
        let inside = |q: &[f64; 2]| {
            q[0].is_finite()
                && q[1].is_finite()
                && q[0] >= margin
                && q[1] >= margin
                && q[0] <= w - 1.0 - margin
                && q[1] <= h - 1.0 - margin
        };
        if !corners.iter().all(inside) {
            return Err(ReinitReason::NearBorder);
        }
        // Tip mark: the window of its last component moved with the tip-side end.
        let (du, dv) = (ends[1][0] - last.ends[1][0], ends[1][1] - last.ends[1][1]);
        let pred = [last.tip[0] + du, last.tip[1] + dv];
        let (wi, hi) = (rgb.width(), rgb.height());
        let grow = tp.search_px.ceil() as u32 + 4;
        let mut window = seed.tip_bbox.shifted_grown_clipped(du, dv, grow, wi, hi);
        let tip_params = tip_blob_params(p);
        let pred_pt = ImagePoint::new(pred[0], pred[1]);
        let mut found = None;
        for _ in 0..2 {
            let cands =
                candidates(frame, &tip_params, window).map_err(|_| ReinitReason::TipNotFound)?;
            let nearest = cands.iter().min_by(|a, b| {
                a.stat
                    .centroid
                    .distance_px(&pred_pt)
                    .total_cmp(&b.stat.centroid.distance_px(&pred_pt))
            });
            match nearest {
                Some(c) if c.truncated => {
                    window = window.union(&c.stat.bbox.grown_clipped(grow, wi, hi));
                }
                Some(c) => {
                    found = c.verdict.as_ref().ok().cloned();
                    break;
                }
                None => break,
            }
        }
        let blob = found.ok_or(ReinitReason::TipNotFound)?;
        let tip = [blob.centroid.u_px, blob.centroid.v_px];
        if !(centre.dist(tip).abs() <= width && dist(tip, pred) <= tp.search_px + 0.5 * width) {
            return Err(ReinitReason::TipNotFound);
        }
        let end_diameter_px = edge_distance(&centre, &edges, ends[1]);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for q in &corners {
            x0 = x0.min(q[0]);
            y0 = y0.min(q[1]);
            x1 = x1.max(q[0]);
            y1 = y1.max(q[1]);
        }
        let bbox = PixelRect::new(
            x0.floor() as u32,
            y0.floor() as u32,
            (x1.ceil() - x0.floor()) as u32 + 1,
            (y1.ceil() - y0.floor()) as u32 + 1,
        )
        .grown_clipped(0, wi, hi);
        let centerline = centre.to_image(camera);
        let m = ObjectMeasurement {
            centerline,
            centerline_moments: centerline,
            centerline_hough: None,
            edges: Some([edges[0].to_image(camera), edges[1].to_image(camera)]),
            centroid: ImagePoint::new(mid[0], mid[1]),
            tip: Tracked::Tracked(blob.centroid),
            terminal: tracked_point(ends[1]),
            terminal_from_tip: tracked_point(centre.foot(tip)),
            end_diameter_px,
            area_px: length_new * width,
            length_px: length_new,
            width_px: width,
            bbox,
            partial: None,
        };
        let next = State {
            seed: TrackSeed {
                edges,
                centre,
                ends,
                tip,
                tip_bbox: blob.bbox,
                width_px: width,
                chroma_dir: seed.chroma_dir,
                body_chroma: seed.body_chroma,
            },
            prev: Some(last.clone()),
            dims: st.dims,
            length_px: length_new,
        };
        Ok((m, next))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    /// An orange band from `a` to `b` of half-width `hw` on grey (4x4 supersampled), with a
    /// magenta disc of radius `hw / 3` at 0.85 of its length when `mark`.
    fn band(a: [f64; 2], b: [f64; 2], hw: f64, mark: bool) -> Frame {
        let (w, h) = (240u32, 160u32);
        let d = [b[0] - a[0], b[1] - a[1]];
        let len = d[0].hypot(d[1]);
        let dir = [d[0] / len, d[1] / len];
        let tip = [a[0] + 0.85 * d[0], a[1] + 0.85 * d[1]];
        let img = RgbImage::from_fn(w, h, |x, y| {
            let mut acc = [0.0f64; 3];
            for i in 0..4 {
                for j in 0..4 {
                    let u = x as f64 - 0.375 + 0.25 * i as f64;
                    let v = y as f64 - 0.375 + 0.25 * j as f64;
                    let (pu, pv) = (u - a[0], v - a[1]);
                    let s = pu * dir[0] + pv * dir[1];
                    let t = -pu * dir[1] + pv * dir[0];
                    let c = if mark && (u - tip[0]).hypot(v - tip[1]) <= hw / 3.0 {
                        [230.0, 30.0, 200.0]
                    } else if (0.0..=len).contains(&s) && t.abs() <= hw {
                        [230.0, 120.0, 20.0]
                    } else {
                        [100.0, 100.0, 100.0]
                    };
                    for k in 0..3 {
                        acc[k] += c[k] / 16.0;
                    }
                }
            }
            Rgb(acc.map(|c| c.round() as u8))
        });
        Frame::new(0, "cam", FrameImage::Rgb(img))
    }

    fn reason(r: &ObjectTrack) -> Option<&ReinitReason> {
        match &r.mode {
            ObjectTrackMode::Tracked => None,
            ObjectTrackMode::FullFrame { reason } => Some(reason),
        }
    }

    #[test]
    fn failed_checks_reinitialise_and_say_why() {
        let camera = Camera::from_hfov(60.0, 240, 160).unwrap();
        let (a, b) = ([40.0, 50.0], [190.0, 100.0]);
        let mut t =
            ObjectTracker::new(ObjectParams::plug(), ObjectTrackerParams::default()).unwrap();
        let first = t.track(&band(a, b, 12.0, true), &camera).unwrap();
        assert_eq!(reason(&first), Some(&ReinitReason::NotTracking));
        assert!(t.is_tracking(), "{first:?}");
        // Moved by (1.2, 0.7) px: tracked, on the moved band.
        let moved = t
            .track(&band([41.2, 50.7], [191.2, 100.7], 12.0, true), &camera)
            .unwrap();
        assert_eq!(moved.mode, ObjectTrackMode::Tracked, "{moved:?}");
        let m = moved.measurement.tracked().unwrap();
        // The centerline passes through the moved band's middle, within 0.1 px.
        let mid = [0.5 * (41.2 + 191.2), 0.5 * (50.7 + 100.7)];
        assert!(
            m.centerline
                .signed_distance_px(&ImagePoint::new(mid[0], mid[1]))
                .abs()
                < 0.1,
            "{m:?}"
        );
        // The tip mark gone: re-initialised for that reason; the full measurement has no tip.
        let no_mark = t
            .track(&band([41.2, 50.7], [191.2, 100.7], 12.0, false), &camera)
            .unwrap();
        assert_eq!(
            reason(&no_mark),
            Some(&ReinitReason::TipNotFound),
            "{no_mark:?}"
        );
        assert!(!no_mark.measurement.tracked().unwrap().tip.is_tracked());
        assert!(!t.is_tracking());
        // Back with its mark: full measurement (nothing to track), then a band 40% wider.
        t.track(&band(a, b, 12.0, true), &camera).unwrap();
        assert!(t.is_tracking());
        let wider = t.track(&band(a, b, 16.8, true), &camera).unwrap();
        assert!(
            matches!(reason(&wider), Some(ReinitReason::WidthChanged { .. })),
            "{wider:?}"
        );
        assert!(wider.measurement.is_tracked());
        // Another frame size: re-initialised, not an error.
        let big = Frame::new(0, "cam", FrameImage::Rgb(RgbImage::new(320, 200)));
        let r = t.track(&big, &camera).unwrap();
        assert!(
            matches!(reason(&r), Some(ReinitReason::FrameSizeChanged { .. })),
            "{r:?}"
        );
        assert!(!r.measurement.is_tracked());
    }

    #[test]
    fn bad_params_are_named() {
        let bad = ObjectTrackerParams {
            search_px: 0.5,
            ..ObjectTrackerParams::default()
        };
        let e = ObjectTracker::new(ObjectParams::plug(), bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("search_px") && !e.contains('\n'), "{e}");
    }
}
