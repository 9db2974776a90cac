//! Frame-to-frame blob tracking in a window around the last position (like ViSP's vpDot2).

use vservo_calib::ImagePoint;

use crate::blob::{Blob, BlobParams, PixelRect};
use crate::detect::{candidates, check_frame, Candidate};
use crate::error::{Result, VisionError};
use crate::frame::Frame;
use crate::measurement::{LostReason, Tracked};

/// How many times the search window is grown when the nearest component is cut by its edge.
const MAX_WINDOW_GROWTHS: usize = 3;

#[derive(Debug, Clone)]
struct TrackState {
    /// Last good position (or the seed when never found).
    anchor: ImagePoint,
    /// Last good bounding box (or a square around the seed).
    anchor_bbox: PixelRect,
    /// Last good area, if ever found.
    anchor_area_px: Option<f64>,
    /// Last frame-to-frame displacement (u, v), pixels.
    displacement_px: (f64, f64),
    /// Lost in an earlier frame.
    lost: bool,
}

/// Tracks a fixed set of blobs from frame to frame.
///
/// For each blob, [`BlobTracker::track`] segments and labels only a window around the last
/// position (the last bounding box, shifted by the last displacement when
/// `predict_motion`, grown by `search_margin_px`; the window is grown, at most 3 times, when the
/// component nearest the prediction is cut by its edge) and picks the acceptable component
/// nearest the prediction, with `|jump| <= max_jump_px` and an area change within
/// `max_area_ratio`. When none is found and `full_frame_fallback` is set, the full frame is
/// searched (once per frame for all blobs) for the nearest acceptable blob within `max_jump_px`.
/// Otherwise the blob is `Lost`.
///
/// A lost blob stays lost until re-initialised ([`BlobTracker::init_from_seeds`]) — except with
/// `full_frame_fallback`, which re-acquires it when an acceptable blob comes within
/// `max_jump_px` of its last good position. Two blobs never share a component: when two tracked
/// centroids are closer than `min_separation_px` both are reported `Lost { Ambiguous }`.
#[derive(Debug, Clone)]
pub struct BlobTracker {
    params: BlobParams,
    tracks: Vec<TrackState>,
}

struct Choice {
    result: Tracked<Blob>,
}

impl BlobTracker {
    /// A tracker with no blobs yet. Errors when `params` are invalid.
    pub fn new(params: BlobParams) -> Result<Self> {
        params.validate()?;
        Ok(Self {
            params,
            tracks: Vec::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &BlobParams {
        &self.params
    }

    /// Replace the parameters (e.g. acceptance limits that follow a predicted blob size), keeping
    /// the tracks. Errors when `params` are invalid (the old ones are kept).
    pub fn set_params(&mut self, params: BlobParams) -> Result<()> {
        params.validate()?;
        self.params = params;
        Ok(())
    }

    /// Move the search anchor of blob `index` to `at` (a predicted position) when it is lost:
    /// with `full_frame_fallback` the next [`track`](Self::track) re-acquires it near `at`
    /// instead of near its last good position, and its area is not compared with the area it
    /// had before it was lost. Does nothing for a tracked blob or an index out of range; returns
    /// whether the anchor moved.
    pub fn reanchor_lost(&mut self, index: usize, at: ImagePoint) -> bool {
        match self.tracks.get_mut(index) {
            Some(t) if t.lost && at.is_finite() => {
                t.anchor = at;
                t.displacement_px = (0.0, 0.0);
                t.anchor_area_px = None;
                true
            }
            _ => false,
        }
    }

    /// Number of tracked (or lost) blobs.
    pub fn len(&self) -> usize {
        self.tracks.len()
    }

    /// True before initialisation.
    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }

    /// (Re-)initialise from one seed pixel per blob: each seed takes the acceptable blob whose
    /// bounding box contains it, or else the nearest acceptable blob whose centroid is within
    /// `seed_radius_px`; a seed without one is `Lost` (with the reason of the nearest rejected
    /// component when there is one). Full-frame detection is used.
    ///
    /// Errors: a seed outside the image (names the seed and the image size), empty frame,
    /// OpenCV failure.
    pub fn init_from_seeds(
        &mut self,
        frame: &Frame,
        seeds: &[ImagePoint],
    ) -> Result<Vec<Tracked<Blob>>> {
        let (w, h) = check_frame(frame, &self.params)?;
        for (index, s) in seeds.iter().enumerate() {
            let inside = s.is_finite()
                && s.u_px >= -0.5
                && s.v_px >= -0.5
                && s.u_px < w as f64 - 0.5
                && s.v_px < h as f64 - 0.5;
            if !inside {
                return Err(VisionError::SeedOutsideImage {
                    index,
                    u_px: s.u_px,
                    v_px: s.v_px,
                    width_px: w,
                    height_px: h,
                });
            }
        }
        let cands = candidates(frame, &self.params, PixelRect::full(w, h))?;
        let r = self.params.seed_radius_px;
        let mut results: Vec<Tracked<Blob>> = seeds
            .iter()
            .map(|s| {
                let containing = cands
                    .iter()
                    .filter(|c| c.stat.bbox.contains(s))
                    .min_by(|a, b| {
                        a.stat
                            .centroid
                            .distance_px(s)
                            .total_cmp(&b.stat.centroid.distance_px(s))
                    });
                let near = |c: &&Candidate| c.stat.centroid.distance_px(s) <= r;
                let nearest_ok = cands
                    .iter()
                    .filter(|c| c.verdict.is_ok())
                    .filter(near)
                    .min_by(|a, b| {
                        a.stat
                            .centroid
                            .distance_px(s)
                            .total_cmp(&b.stat.centroid.distance_px(s))
                    });
                match (containing, nearest_ok) {
                    (Some(Candidate { verdict: Ok(b), .. }), _) => Tracked::Tracked(b.clone()),
                    (_, Some(Candidate { verdict: Ok(b), .. })) => Tracked::Tracked(b.clone()),
                    (
                        Some(Candidate {
                            verdict: Err(e), ..
                        }),
                        _,
                    ) => Tracked::lost(e.clone()),
                    _ => {
                        let nearest = cands.iter().filter(near).min_by(|a, b| {
                            a.stat
                                .centroid
                                .distance_px(s)
                                .total_cmp(&b.stat.centroid.distance_px(s))
                        });
                        match nearest.map(|c| &c.verdict) {
                            Some(Err(e)) => Tracked::lost(e.clone()),
                            _ => Tracked::lost(LostReason::NotFound {
                                window: PixelRect::around(s, r, w, h),
                            }),
                        }
                    }
                }
            })
            .collect();
        resolve_collisions(&mut results, self.params.min_separation_px);
        self.tracks = seeds
            .iter()
            .zip(&results)
            .map(|(s, res)| match res {
                Tracked::Tracked(b) => TrackState {
                    anchor: b.centroid,
                    anchor_bbox: b.bbox,
                    anchor_area_px: Some(b.area_px),
                    displacement_px: (0.0, 0.0),
                    lost: false,
                },
                Tracked::Lost { .. } => TrackState {
                    anchor: *s,
                    anchor_bbox: PixelRect::around(s, r, w, h),
                    anchor_area_px: None,
                    displacement_px: (0.0, 0.0),
                    lost: true,
                },
            })
            .collect();
        Ok(results)
    }

    /// Track every blob into `frame` (see the type docs for the search). One result per blob, in
    /// the order of the seeds. Errors: empty frame, OpenCV failure.
    pub fn track(&mut self, frame: &Frame) -> Result<Vec<Tracked<Blob>>> {
        let (w, h) = check_frame(frame, &self.params)?;
        let p = self.params.clone();
        let mut full: Option<Vec<Candidate>> = None;
        let mut results = Vec::with_capacity(self.tracks.len());
        for t in &self.tracks {
            let (du, dv) = if p.predict_motion {
                t.displacement_px
            } else {
                (0.0, 0.0)
            };
            let pred = ImagePoint::new(t.anchor.u_px + du, t.anchor.v_px + dv);
            let mut local = if t.lost {
                Choice {
                    result: Tracked::lost(LostReason::PreviouslyLost),
                }
            } else {
                let mut window =
                    t.anchor_bbox
                        .shifted_grown_clipped(du, dv, p.search_margin_px, w, h);
                let mut cands = candidates(frame, &p, window)?;
                for _ in 0..MAX_WINDOW_GROWTHS {
                    let nearest = cands.iter().min_by(|a, b| {
                        a.stat
                            .centroid
                            .distance_px(&pred)
                            .total_cmp(&b.stat.centroid.distance_px(&pred))
                    });
                    match nearest {
                        Some(c) if c.truncated => {
                            window =
                                window.union(&c.stat.bbox.grown_clipped(p.search_margin_px, w, h));
                            cands = candidates(frame, &p, window)?;
                        }
                        _ => break,
                    }
                }
                choose(&cands, &pred, t.anchor_area_px, &p, window)
            };
            if !local.result.is_tracked() && p.full_frame_fallback {
                if full.is_none() {
                    full = Some(candidates(frame, &p, PixelRect::full(w, h))?);
                }
                let all = full.as_deref().unwrap_or(&[]);
                let fb = choose(all, &pred, t.anchor_area_px, &p, PixelRect::full(w, h));
                if fb.result.is_tracked() {
                    local = fb;
                }
            }
            results.push(local.result);
        }
        resolve_collisions(&mut results, p.min_separation_px);
        for (t, r) in self.tracks.iter_mut().zip(&results) {
            match r {
                Tracked::Tracked(b) => {
                    t.displacement_px = (
                        b.centroid.u_px - t.anchor.u_px,
                        b.centroid.v_px - t.anchor.v_px,
                    );
                    if t.lost {
                        t.displacement_px = (0.0, 0.0);
                    }
                    t.anchor = b.centroid;
                    t.anchor_bbox = b.bbox;
                    t.anchor_area_px = Some(b.area_px);
                    t.lost = false;
                }
                Tracked::Lost { .. } => t.lost = true,
            }
        }
        Ok(results)
    }
}

/// The acceptable candidate nearest `pred`, or the reason of the nearest rejected one.
fn choose(
    cands: &[Candidate],
    pred: &ImagePoint,
    last_area: Option<f64>,
    p: &BlobParams,
    window: PixelRect,
) -> Choice {
    let check = |c: &Candidate| -> std::result::Result<(Blob, f64), LostReason> {
        let b = c.verdict.clone()?;
        let jump = b.centroid.distance_px(pred);
        if jump > p.max_jump_px {
            return Err(LostReason::TooFar {
                jump_px: jump,
                max: p.max_jump_px,
            });
        }
        if let Some(a0) = last_area {
            let ratio = b.area_px / a0.max(1.0);
            if ratio > p.max_area_ratio || ratio < 1.0 / p.max_area_ratio {
                return Err(LostReason::AreaChanged {
                    ratio,
                    max_ratio: p.max_area_ratio,
                });
            }
        }
        Ok((b, jump))
    };
    let mut best: Option<(Blob, f64)> = None;
    let mut nearest_reject: Option<(LostReason, f64)> = None;
    for c in cands.iter().filter(|c| !c.truncated) {
        match check(c) {
            Ok((b, jump)) => {
                if best.as_ref().is_none_or(|(_, j)| jump < *j) {
                    best = Some((b, jump));
                }
            }
            Err(e) => {
                let d = c.stat.centroid.distance_px(pred);
                if d <= p.max_jump_px + p.search_margin_px as f64
                    && nearest_reject.as_ref().is_none_or(|(_, d0)| d < *d0)
                {
                    nearest_reject = Some((e, d));
                }
            }
        }
    }
    let result = match (best, nearest_reject) {
        (Some((b, _)), _) => Tracked::Tracked(b),
        (None, Some((e, _))) => Tracked::lost(e),
        (None, None) => Tracked::lost(LostReason::NotFound { window }),
    };
    Choice { result }
}

/// Two tracked blobs closer than `min_separation_px` are the same component: both become
/// `Lost { Ambiguous }`.
fn resolve_collisions(results: &mut [Tracked<Blob>], min_separation_px: f64) {
    let n = results.len();
    let mut clash: Vec<Option<usize>> = vec![None; n];
    for i in 0..n {
        for j in (i + 1)..n {
            if let (Some(a), Some(b)) = (results[i].tracked(), results[j].tracked()) {
                if a.centroid.distance_px(&b.centroid) < min_separation_px.max(1e-9) {
                    clash[i] = Some(j);
                    clash[j] = Some(i);
                }
            }
        }
    }
    for (r, c) in results.iter_mut().zip(clash) {
        if let Some(other) = c {
            *r = Tracked::lost(LostReason::Ambiguous { other });
        }
    }
}
