//! The moving-edge line tracker ([`MeLineTracker`]), in the spirit of ViSP's `vpMeLine`.

use std::borrow::Cow;

use image::GrayImage;
use serde::{Deserialize, Serialize};
use vservo_calib::ImagePoint;

use super::fit::robust_line_fit;
use super::params::MeParams;
use super::pixel_line::PixelLine;
use super::site::{search_site, EdgeMasks, MeSite, Reference};
use crate::error::{Result, VisionError};
use crate::frame::{Frame, FrameImage};
use crate::measurement::{LostReason, Tracked};

/// What the tracker measured in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeLine {
    /// The fitted line (pixels, canonical form).
    pub line: PixelLine,
    /// The two ends of the tracked segment (projections of the extreme sites on the line),
    /// ordered by abscissa along [`PixelLine::direction`].
    pub extremities: [ImagePoint; 2],
    /// Number of sites that passed the search and the robust fit.
    pub sites: usize,
    /// Robust residual scale of the fit, pixels.
    pub scale_px: f64,
}

impl MeLine {
    /// Length of the tracked segment, pixels.
    pub fn length_px(&self) -> f64 {
        self.extremities[0].distance_px(&self.extremities[1])
    }
}

/// A half plane to which a tracker's sites are restricted (e.g. the end-face sites of a rod
/// between its two edges): the points at least `min_distance_px` from `line` on the side of
/// `inside` (a point of the half plane).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HalfPlane {
    /// The boundary line.
    pub line: PixelLine,
    /// +1 when the half plane is on the side of the line's normal, -1 otherwise.
    pub side: f64,
    /// Smallest accepted distance to the line, pixels.
    pub min_distance_px: f64,
}

impl HalfPlane {
    /// The half plane of `line` holding `inside`, `min_distance_px` away from the line.
    pub fn containing(line: PixelLine, inside: &ImagePoint, min_distance_px: f64) -> Self {
        let side = if line.signed_distance_px(inside) >= 0.0 {
            1.0
        } else {
            -1.0
        };
        HalfPlane {
            line,
            side,
            min_distance_px,
        }
    }

    /// True when `p` lies in the half plane.
    pub fn contains(&self, p: &ImagePoint) -> bool {
        self.side * self.line.signed_distance_px(p) >= self.min_distance_px
    }
}

/// A moving-edge tracker of one straight edge.
///
/// Each frame ([`MeLineTracker::track`]): the sites are moved by the motion predicted from the
/// last two frames, in whole pixels (`predict_motion`); every site searches the edge along the
/// line normal (oriented masks, likelihood threshold, contrast test; see [`MeParams`]), and when
/// fewer than `retry_fraction` of them pass, they search again with `retry_range_px`; the line is
/// re-estimated by IRLS with Tukey weights on a MAD scale and the outlier sites (weight 0) are
/// dropped; holes longer than 1.5 sample steps are filled with new sites at the sample step;
/// both extremities are extended one step at a time while the edge continues (a new site must
/// pass the search and lie within `extension_tolerance_px` of the line); when fewer than
/// `resample_fraction` of the expected sites remain the whole segment is re-sampled; the line
/// is refitted and reported `Lost` when fewer than `min_sites` sites support it.
///
/// New sites (holes, extremities, re-sampling) use the contrast test against the median
/// response of the current sites. Once lost, a tracker stays lost until re-initialised.
#[derive(Debug, Clone)]
pub struct MeLineTracker {
    params: MeParams,
    masks: EdgeMasks,
    line: Option<PixelLine>,
    sites: Vec<MeSite>,
    dims: (u32, u32),
    lost: bool,
    bounds: Vec<HalfPlane>,
    last: Option<MeLine>,
    /// The line of the frame before the last one, when both were tracked (motion prediction).
    before_last: Option<PixelLine>,
}

/// The grey view of a frame (borrowed when already grey).
pub(crate) fn gray_of(frame: &Frame) -> Result<Cow<'_, GrayImage>> {
    let (w, h) = frame.image.dimensions();
    if w == 0 || h == 0 {
        return Err(VisionError::EmptyImage {
            camera_id: frame.camera_id.clone(),
            width_px: w,
            height_px: h,
        });
    }
    Ok(match &frame.image {
        FrameImage::Gray(g) => Cow::Borrowed(g),
        FrameImage::Rgb(_) => Cow::Owned(frame.image.to_gray()),
    })
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(|x, y| x.total_cmp(y));
    match values.len() {
        0 => 0.0,
        n if n % 2 == 1 => values[n / 2],
        n => 0.5 * (values[n / 2 - 1] + values[n / 2]),
    }
}

impl MeLineTracker {
    /// A tracker with validated `params`, not yet initialised.
    pub fn new(params: MeParams) -> Result<Self> {
        params.validate()?;
        Ok(MeLineTracker {
            masks: EdgeMasks::new(params.mask_size),
            params,
            line: None,
            sites: Vec::new(),
            dims: (0, 0),
            lost: true,
            bounds: Vec::new(),
            last: None,
            before_last: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &MeParams {
        &self.params
    }

    /// The current sites.
    pub fn sites(&self) -> &[MeSite] {
        &self.sites
    }

    /// The last measurement, if the tracker is not lost.
    pub fn last(&self) -> Option<&MeLine> {
        if self.lost {
            None
        } else {
            self.last.as_ref()
        }
    }

    /// True before initialisation and after the line was lost.
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    /// Restrict the sites to the intersection of these half planes (replaces earlier bounds;
    /// an empty slice removes them).
    pub fn set_bounds(&mut self, bounds: &[HalfPlane]) {
        self.bounds = bounds.to_vec();
    }

    /// Initialise on `frame` from two points on the edge (as a user would click them): sites
    /// every `sample_step_px` between them search the strongest edge of the majority polarity,
    /// then the first frame is processed as by [`MeLineTracker::track`].
    ///
    /// Errors: empty frame, a point outside the image or not finite
    /// ([`VisionError::SeedOutsideImage`]), two points closer than 1 px
    /// ([`VisionError::InvalidParams`] with field `init points`).
    pub fn init_from_points(
        &mut self,
        frame: &Frame,
        p1: ImagePoint,
        p2: ImagePoint,
    ) -> Result<Tracked<MeLine>> {
        let gray = gray_of(frame)?;
        self.init_gray(&gray, p1, p2)
    }

    /// [`MeLineTracker::init_from_points`] on a grey image.
    pub fn init_gray(
        &mut self,
        image: &GrayImage,
        p1: ImagePoint,
        p2: ImagePoint,
    ) -> Result<Tracked<MeLine>> {
        let (w, h) = image.dimensions();
        if w == 0 || h == 0 {
            return Err(VisionError::EmptyImage {
                camera_id: String::new(),
                width_px: w,
                height_px: h,
            });
        }
        for (index, p) in [p1, p2].iter().enumerate() {
            let inside = p.is_finite()
                && p.u_px >= 0.0
                && p.v_px >= 0.0
                && p.u_px <= f64::from(w) - 1.0
                && p.v_px <= f64::from(h) - 1.0;
            if !inside {
                return Err(VisionError::SeedOutsideImage {
                    index,
                    u_px: p.u_px,
                    v_px: p.v_px,
                    width_px: w,
                    height_px: h,
                });
            }
        }
        let line = match PixelLine::through_points(&p1, &p2) {
            Some(l) if p1.distance_px(&p2) >= 1.0 => l,
            _ => {
                return Err(VisionError::InvalidParams {
                    field: "init points",
                    problem: format!(
                        "({}, {}) and ({}, {}) px are less than 1 px apart",
                        p1.u_px, p1.v_px, p2.u_px, p2.v_px
                    ),
                })
            }
        };
        self.dims = (w, h);
        self.line = Some(line);
        self.lost = false;
        self.last = None;
        self.before_last = None;
        let (s1, s2) = (line.abscissa_px(&p1), line.abscissa_px(&p2));
        let (lo, hi) = (s1.min(s2), s1.max(s2));
        let positions = sample_positions(&line, lo, hi, self.params.sample_step_px);
        let normal = line.b.atan2(line.a);
        let first: Vec<MeSite> = positions
            .iter()
            .filter_map(|p| {
                search_site(
                    image,
                    &self.masks,
                    &self.params,
                    p,
                    normal,
                    Reference::Strongest(0.0),
                )
            })
            .collect();
        let positive = first.iter().filter(|s| s.response_grey > 0.0).count();
        let polarity = if 2 * positive >= first.len() {
            1.0
        } else {
            -1.0
        };
        self.sites = positions
            .iter()
            .filter_map(|p| {
                search_site(
                    image,
                    &self.masks,
                    &self.params,
                    p,
                    normal,
                    Reference::Strongest(polarity),
                )
            })
            .collect();
        Ok(self.process(image))
    }

    /// Track the edge in a new frame (same size as the first one).
    pub fn track(&mut self, frame: &Frame) -> Result<Tracked<MeLine>> {
        let gray = gray_of(frame)?;
        let (w, h) = gray.dimensions();
        if !self.lost && (w, h) != self.dims {
            return Err(VisionError::UnsupportedImage {
                camera_id: frame.camera_id.clone(),
                problem: format!(
                    "{w}x{h} px frame, the line was initialised on {}x{} px",
                    self.dims.0, self.dims.1
                ),
            });
        }
        self.track_gray(&gray)
    }

    /// [`MeLineTracker::track`] on a grey image.
    pub fn track_gray(&mut self, image: &GrayImage) -> Result<Tracked<MeLine>> {
        if self.lost {
            return Ok(Tracked::lost(LostReason::PreviouslyLost));
        }
        let (w, h) = image.dimensions();
        if (w, h) != self.dims {
            return Err(VisionError::UnsupportedImage {
                camera_id: String::new(),
                problem: format!(
                    "{w}x{h} px image, the line was initialised on {}x{} px",
                    self.dims.0, self.dims.1
                ),
            });
        }
        let Some(line) = self.line else {
            return Ok(Tracked::lost(LostReason::PreviouslyLost));
        };
        let predicted = match (self.params.predict_motion, self.before_last) {
            (true, Some(before)) => line.extrapolated_from(&before).unwrap_or(line),
            _ => line,
        };
        let starts = self.search_starts(&line, &predicted);
        let mut found = self.search_sites(image, &line, &starts, self.params.range_px);
        let retry = self.params.retry_range_px;
        if retry > self.params.range_px
            && (found.len() as f64) < self.params.retry_fraction * self.sites.len() as f64
        {
            let wide = self.search_sites(image, &line, &starts, retry);
            if wide.len() > found.len() {
                found = wide;
            }
        }
        let shifted = starts
            .iter()
            .zip(&self.sites)
            .any(|(q, s)| *q != s.position);
        self.sites = found;
        if shifted {
            self.line = Some(predicted);
        }
        let m = self.process(image);
        self.before_last = m.is_tracked().then_some(line);
        Ok(m)
    }

    /// Where each current site (on `line`) starts its search: moved along `line`'s normal by the
    /// whole number of pixels nearest to its distance to `predicted`. Whole pixels only: the
    /// candidates stay on the grid of offsets the site had, so the sub-pixel estimate cannot
    /// feed the prediction (a fractional shift changes the sampling phase, and on sharp edges
    /// the estimate with it: a ±¼ px oscillation of a static edge, measured on the rod of
    /// peg-in-hole).
    fn search_starts(&self, line: &PixelLine, predicted: &PixelLine) -> Vec<ImagePoint> {
        // The distance from the site's foot on `line` to `predicted`, along `line`'s normal.
        let sign = if predicted.a * line.a + predicted.b * line.b >= 0.0 {
            1.0
        } else {
            -1.0
        };
        self.sites
            .iter()
            .map(|s| {
                let p = s.position;
                let k = if predicted == line {
                    0.0
                } else {
                    let cos = (predicted.a * line.a + predicted.b * line.b).abs().max(0.1);
                    (-sign * predicted.signed_distance_px(&line.project(&p)) / cos).round()
                };
                if k == 0.0 {
                    p
                } else {
                    ImagePoint::new(p.u_px + k * line.a, p.v_px + k * line.b)
                }
            })
            .collect()
    }

    /// The current sites searched from `starts` along `line`'s normal over `range_px`; the
    /// sites that pass.
    fn search_sites(
        &self,
        image: &GrayImage,
        line: &PixelLine,
        starts: &[ImagePoint],
        range_px: u32,
    ) -> Vec<MeSite> {
        let normal = line.b.atan2(line.a);
        let params = MeParams {
            range_px,
            ..self.params.clone()
        };
        self.sites
            .iter()
            .zip(starts)
            .filter_map(|(s, from)| {
                search_site(
                    image,
                    &self.masks,
                    &params,
                    from,
                    normal,
                    Reference::Previous(s.response_grey),
                )
            })
            .collect()
    }

    fn allowed(&self, p: &ImagePoint) -> bool {
        let (w, h) = self.dims;
        let m = (self.params.mask_size / 2 + 1) as f64;
        p.u_px >= m
            && p.v_px >= m
            && p.u_px <= f64::from(w) - 1.0 - m
            && p.v_px <= f64::from(h) - 1.0 - m
            && self.bounds.iter().all(|b| b.contains(p))
    }

    /// Robust fit of the current sites, dropping outliers; false when too few remain.
    fn refit(&mut self) -> bool {
        let pts: Vec<ImagePoint> = self.sites.iter().map(|s| s.position).collect();
        let Some(fit) = robust_line_fit(
            &pts,
            self.line,
            self.params.tukey_c,
            self.params.min_scale_px,
            self.params.irls_iterations,
        ) else {
            return false;
        };
        let mut k = 0;
        self.sites.retain(|_| {
            k += 1;
            fit.weights[k - 1] > 0.0
        });
        self.line = Some(fit.line);
        let n = self.sites.len();
        self.last = Some(MeLine {
            line: fit.line,
            extremities: [ImagePoint::default(); 2],
            sites: n,
            scale_px: fit.scale_px,
        });
        n >= self.params.min_sites
    }

    /// Search a new site at `p` on the line, with the median response as reference.
    fn new_site(
        &self,
        image: &GrayImage,
        line: &PixelLine,
        p: &ImagePoint,
        reference: f64,
    ) -> Option<MeSite> {
        if !self.allowed(p) {
            return None;
        }
        let site = search_site(
            image,
            &self.masks,
            &self.params,
            p,
            line.b.atan2(line.a),
            Reference::Previous(reference),
        )?;
        (line.signed_distance_px(&site.position).abs() <= self.params.extension_tolerance_px
            && self.allowed(&site.position))
        .then_some(site)
    }

    fn lose(&mut self, reason: LostReason) -> Tracked<MeLine> {
        self.lost = true;
        Tracked::lost(reason)
    }

    fn too_few(&mut self) -> Tracked<MeLine> {
        let found = self.sites.len();
        if found == 0 {
            self.lose(LostReason::NoContrast)
        } else {
            self.lose(LostReason::TooFewSites {
                found,
                min: self.params.min_sites,
            })
        }
    }

    /// The common part of a frame: bounds, fit, holes, extremities, re-sampling, final fit.
    fn process(&mut self, image: &GrayImage) -> Tracked<MeLine> {
        let sites = std::mem::take(&mut self.sites);
        self.sites = sites
            .into_iter()
            .filter(|s| self.allowed(&s.position))
            .collect();
        if self.sites.len() < self.params.min_sites || !self.refit() {
            return self.too_few();
        }
        let step = self.params.sample_step_px;
        let Some(line) = self.line else {
            return self.too_few();
        };
        let mut resp: Vec<f64> = self.sites.iter().map(|s| s.response_grey).collect();
        let reference = median(&mut resp);
        // Order along the line, fill holes.
        let mut sorted: Vec<(f64, MeSite)> = self
            .sites
            .iter()
            .map(|s| (line.abscissa_px(&s.position), *s))
            .collect();
        sorted.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut filled: Vec<MeSite> = Vec::with_capacity(sorted.len() * 2);
        for (i, (s, site)) in sorted.iter().enumerate() {
            if i > 0 {
                let prev = sorted[i - 1].0;
                let gap = s - prev;
                if gap > 1.5 * step {
                    let k = (gap / step).round().max(2.0) as usize;
                    for j in 1..k {
                        let q = line.point_at(prev + gap * j as f64 / k as f64);
                        if let Some(ns) = self.new_site(image, &line, &q, reference) {
                            filled.push(ns);
                        }
                    }
                }
            }
            filled.push(*site);
        }
        // Extend both extremities while the edge continues.
        let (mut lo, mut hi) = (
            sorted.first().map_or(0.0, |x| x.0),
            sorted.last().map_or(0.0, |x| x.0),
        );
        for dir in [-1.0, 1.0] {
            let mut s = if dir < 0.0 { lo } else { hi };
            for _ in 0..self.params.max_extension_sites {
                s += dir * step;
                let q = line.point_at(s);
                match self.new_site(image, &line, &q, reference) {
                    Some(ns) => filled.push(ns),
                    None => break,
                }
            }
            if dir < 0.0 {
                lo = s;
            } else {
                hi = s;
            }
        }
        self.sites = filled;
        // Re-sample the whole segment when too few sites remain.
        let expected = ((hi - lo) / step).max(1.0);
        if (self.sites.len() as f64) < self.params.resample_fraction * expected {
            let positions = sample_positions(&line, lo + step, hi - step, step);
            self.sites = positions
                .iter()
                .filter_map(|q| self.new_site(image, &line, q, reference))
                .collect();
        }
        if self.sites.len() < self.params.min_sites || !self.refit() {
            return self.too_few();
        }
        let Some(line) = self.line else {
            return self.too_few();
        };
        let (mut smin, mut smax) = (f64::INFINITY, f64::NEG_INFINITY);
        for s in &self.sites {
            let a = line.abscissa_px(&s.position);
            smin = smin.min(a);
            smax = smax.max(a);
        }
        let Some(last) = self.last.as_mut() else {
            return self.too_few();
        };
        last.extremities = [line.point_at(smin), line.point_at(smax)];
        Tracked::Tracked(*last)
    }
}

/// Points of `line` every `step` px from abscissa `lo` to `hi` (both ends included).
fn sample_positions(line: &PixelLine, lo: f64, hi: f64, step: f64) -> Vec<ImagePoint> {
    if !(hi >= lo) {
        return Vec::new();
    }
    let n = ((hi - lo) / step).floor() as usize;
    let span = hi - lo;
    let n = n.max(1);
    (0..=n)
        .map(|i| line.point_at(lo + span * i as f64 / n as f64))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    /// A dark/bright step along the line through (x0, 0) with slope `du_dv`, anti-aliased.
    fn oblique(width: u32, height: u32, x0: f64, du_dv: f64) -> GrayImage {
        GrayImage::from_fn(width, height, |x, y| {
            let mut acc = 0.0f64;
            for i in 0..4 {
                for j in 0..4 {
                    let u = x as f64 - 0.375 + 0.25 * j as f64;
                    let v = y as f64 - 0.375 + 0.25 * i as f64;
                    acc += if u > x0 + du_dv * v { 200.0 } else { 40.0 };
                }
            }
            Luma([(acc / 16.0).round() as u8])
        })
    }

    #[test]
    fn tracks_a_moving_oblique_edge_and_extends_it() {
        let mut t = MeLineTracker::new(MeParams::default()).unwrap();
        let img = oblique(200, 150, 60.0, 0.3);
        let m = t
            .init_gray(
                &img,
                ImagePoint::new(60.0 + 0.3 * 50.0, 50.0),
                ImagePoint::new(60.0 + 0.3 * 90.0, 90.0),
            )
            .unwrap();
        let m = *m.tracked().unwrap();
        // Extended over (almost) the whole image height.
        assert!(m.length_px() > 120.0, "{m:?}");
        for k in 1..6 {
            let x0 = 60.0 + 2.5 * k as f64;
            let img = oblique(200, 150, x0, 0.3);
            let r = t.track_gray(&img).unwrap();
            let m = *r.tracked().unwrap_or_else(|| panic!("frame {k}: {r:?}"));
            let truth = PixelLine::through_points(
                &ImagePoint::new(x0, 0.0),
                &ImagePoint::new(x0 + 0.3 * 100.0, 100.0),
            )
            .unwrap();
            assert!(m.line.angle_to_rad(&truth).to_degrees() < 0.1, "{m:?}");
            let mid = m.line.point_at(
                0.5 * (m.line.abscissa_px(&m.extremities[0])
                    + m.line.abscissa_px(&m.extremities[1])),
            );
            assert!(truth.signed_distance_px(&mid).abs() < 0.1, "{m:?}");
        }
    }

    /// An edge that starts, moves by 14 px along u (13.4 px along its normal, more than the
    /// default 10 px range) per frame and stops: the second search catches the start and the
    /// stop, the prediction the frames in between; without either the line is lost at once.
    #[test]
    fn follows_an_edge_faster_than_the_search_range() {
        let x0s = [40.0, 40.0, 54.0, 68.0, 82.0, 96.0, 110.0, 110.0, 110.0];
        let init = |t: &mut MeLineTracker| {
            let img = oblique(260, 150, x0s[0], 0.3);
            let (p, q) = (
                ImagePoint::new(x0s[0] + 0.3 * 40.0, 40.0),
                ImagePoint::new(x0s[0] + 0.3 * 100.0, 100.0),
            );
            assert!(t.init_gray(&img, p, q).unwrap().is_tracked());
        };
        let mut t = MeLineTracker::new(MeParams::default()).unwrap();
        init(&mut t);
        for (k, &x0) in x0s.iter().enumerate().skip(1) {
            let r = t.track_gray(&oblique(260, 150, x0, 0.3)).unwrap();
            let m = *r.tracked().unwrap_or_else(|| panic!("frame {k}: {r:?}"));
            let truth = PixelLine::through_points(
                &ImagePoint::new(x0, 0.0),
                &ImagePoint::new(x0 + 30.0, 100.0),
            )
            .unwrap();
            let mid = m.line.point_at(
                0.5 * (m.line.abscissa_px(&m.extremities[0])
                    + m.line.abscissa_px(&m.extremities[1])),
            );
            assert!(
                m.line.angle_to_rad(&truth).to_degrees() < 0.1
                    && truth.signed_distance_px(&mid).abs() < 0.1,
                "frame {k}: {m:?}"
            );
        }
        let plain = MeParams {
            predict_motion: false,
            retry_range_px: 0,
            ..MeParams::default()
        };
        let mut t = MeLineTracker::new(plain).unwrap();
        init(&mut t);
        assert!(t
            .track_gray(&oblique(260, 150, x0s[1], 0.3))
            .unwrap()
            .is_tracked());
        assert!(!t
            .track_gray(&oblique(260, 150, x0s[2], 0.3))
            .unwrap()
            .is_tracked());
    }

    /// The prediction alone (no second search): an edge moving 9 px along u per frame (8.6 px
    /// along its normal, within the 10 px range) that speeds up to 18 px (17.2 px) is followed,
    /// because each search starts from the line extrapolated at the last speed; without the
    /// prediction the line is lost at the first fast frame.
    #[test]
    fn the_prediction_alone_follows_an_edge_that_speeds_up() {
        let x0s = [40.0, 49.0, 58.0, 76.0, 94.0, 112.0, 130.0];
        let run = |predict_motion: bool| -> Vec<bool> {
            let mut t = MeLineTracker::new(MeParams {
                predict_motion,
                retry_range_px: 0,
                ..MeParams::default()
            })
            .unwrap();
            let (p, q) = (
                ImagePoint::new(x0s[0] + 0.3 * 40.0, 40.0),
                ImagePoint::new(x0s[0] + 0.3 * 100.0, 100.0),
            );
            assert!(t
                .init_gray(&oblique(280, 150, x0s[0], 0.3), p, q)
                .unwrap()
                .is_tracked());
            x0s.iter()
                .skip(1)
                .map(|&x0| {
                    let r = t.track_gray(&oblique(280, 150, x0, 0.3)).unwrap();
                    let Some(m) = r.tracked() else {
                        return false;
                    };
                    let truth = PixelLine::through_points(
                        &ImagePoint::new(x0, 0.0),
                        &ImagePoint::new(x0 + 30.0, 100.0),
                    )
                    .unwrap();
                    let mid = m.line.point_at(
                        0.5 * (m.line.abscissa_px(&m.extremities[0])
                            + m.line.abscissa_px(&m.extremities[1])),
                    );
                    m.line.angle_to_rad(&truth).to_degrees() < 0.1
                        && truth.signed_distance_px(&mid).abs() < 0.1
                })
                .collect()
        };
        assert_eq!(run(true), vec![true; x0s.len() - 1]);
        assert_eq!(
            run(false),
            vec![true, true, false, false, false, false],
            "without the prediction"
        );
    }

    /// The prediction moves sites by whole pixels only: on a static edge the line settles and
    /// stays (a fractional shift would change the sampling phase and, through the sub-pixel
    /// estimate, feed an oscillation).
    #[test]
    fn a_static_edge_stays_put() {
        let mut t = MeLineTracker::new(MeParams::default()).unwrap();
        let img = oblique(200, 150, 60.3, 0.27);
        let (p, q) = (ImagePoint::new(70.0, 40.0), ImagePoint::new(86.0, 100.0));
        assert!(t.init_gray(&img, p, q).unwrap().is_tracked());
        let mut lines = Vec::new();
        for k in 0..12 {
            let r = t.track_gray(&img).unwrap();
            lines.push(
                r.tracked()
                    .unwrap_or_else(|| panic!("frame {k}: {r:?}"))
                    .line,
            );
        }
        let at = ImagePoint::new(80.0, 75.0);
        for (k, l) in lines.iter().enumerate().skip(2) {
            let d = (l.signed_distance_px(&at) - lines[1].signed_distance_px(&at)).abs();
            assert!(d < 0.01, "frame {k}: moved {d} px");
        }
    }

    #[test]
    fn uniform_image_is_lost_then_stays_lost_and_errors_are_one_line() {
        let mut t = MeLineTracker::new(MeParams::default()).unwrap();
        let flat = GrayImage::from_pixel(100, 80, Luma([128]));
        let r = t
            .init_gray(
                &flat,
                ImagePoint::new(10.0, 10.0),
                ImagePoint::new(60.0, 60.0),
            )
            .unwrap();
        assert!(!r.is_tracked());
        assert_eq!(
            t.track_gray(&flat).unwrap().lost_reason(),
            Some(&LostReason::PreviouslyLost)
        );
        let e = t
            .init_gray(
                &flat,
                ImagePoint::new(10.0, 10.0),
                ImagePoint::new(10.0, 10.0),
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("init points") && !e.contains('\n'), "{e}");
        let e = t
            .init_gray(
                &flat,
                ImagePoint::new(-1.0, 10.0),
                ImagePoint::new(10.0, 10.0),
            )
            .unwrap_err();
        assert!(matches!(e, VisionError::SeedOutsideImage { index: 0, .. }));
        let e = t
            .init_gray(
                &flat,
                ImagePoint::new(1.0, 10.0),
                ImagePoint::new(f64::NAN, 10.0),
            )
            .unwrap_err();
        assert!(matches!(e, VisionError::SeedOutsideImage { index: 1, .. }));
    }
}
