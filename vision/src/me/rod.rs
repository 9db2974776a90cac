//! Rod features (Fig. 5 of uncalibrated-peg-in-hole): the two edge lines, the end-face line,
//! the contour points `y_p1`, `y_p2` where the edges meet the end face, and the vanishing point
//! `y_v` of the edges; tracked with three [`MeLineTracker`]s.

use serde::{Deserialize, Serialize};
use vservo_calib::ImagePoint;

use super::init::{detect_rod_edges, HoughInitParams};
use super::line_tracker::{gray_of, HalfPlane, MeLine, MeLineTracker};
use super::params::MeParams;
use super::pixel_line::PixelLine;
use super::vanishing::{vanishing_point, VanishingPoint};
use crate::error::Result;
use crate::frame::Frame;
use crate::measurement::{LostReason, Tracked};

/// The image features of a rod in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RodFeatures {
    /// The two edge (silhouette) lines, in the order given at initialisation.
    pub edges: [MeLine; 2],
    /// The end-face line.
    pub end_face: MeLine,
    /// `y_p1`, `y_p2`: intersections of edge 1 and edge 2 with the end-face line (Eq. 9).
    pub contour_points: [ImagePoint; 2],
    /// `y_v`: vanishing point of the two edges (Eq. 8).
    pub vanishing: VanishingPoint,
}

/// The contour points and vanishing point of three lines (edges, end face); `None` when an
/// edge is parallel to the end face.
pub fn rod_geometry(
    edges: &[PixelLine; 2],
    end_face: &PixelLine,
) -> Option<([ImagePoint; 2], VanishingPoint)> {
    let p1 = edges[0].intersection(end_face)?;
    let p2 = edges[1].intersection(end_face)?;
    Some(([p1, p2], vanishing_point(&edges[0], &edges[1])))
}

/// Settings of a [`RodTracker`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RodParams {
    /// Moving-edge parameters of the two edges. Default [`MeParams::default`].
    pub edge: MeParams,
    /// Moving-edge parameters of the (short) end face. Default: sample step 3 px, at least 4
    /// sites, otherwise [`MeParams::default`].
    pub end_face: MeParams,
    /// Sites are kept this far from the corners: edge sites from the end-face line, end-face
    /// sites from the edges, pixels (the masks there see two edges). Default 6.
    pub corner_margin_px: f64,
    /// Hough settings of [`RodTracker::init_auto`]. Default [`HoughInitParams::default`].
    pub hough: HoughInitParams,
}

impl Default for RodParams {
    fn default() -> Self {
        RodParams {
            edge: MeParams::default(),
            end_face: MeParams {
                sample_step_px: 3.0,
                min_sites: 4,
                ..MeParams::default()
            },
            corner_margin_px: 6.0,
            hough: HoughInitParams::default(),
        }
    }
}

/// Tracks a rod's two edges and end face and computes [`RodFeatures`] every frame.
#[derive(Debug, Clone)]
pub struct RodTracker {
    params: RodParams,
    edges: [MeLineTracker; 2],
    end: MeLineTracker,
    /// A point on the rod, away from the end face (sets the side of the edge bounds).
    body_point: ImagePoint,
}

fn first_lost(items: &[&Tracked<MeLine>]) -> Option<LostReason> {
    items.iter().find_map(|t| t.lost_reason().cloned())
}

impl RodTracker {
    /// A tracker with validated parameters, not yet initialised.
    pub fn new(params: RodParams) -> Result<Self> {
        let e = MeLineTracker::new(params.edge.clone())?;
        Ok(RodTracker {
            edges: [e.clone(), e],
            end: MeLineTracker::new(params.end_face.clone())?,
            params,
            body_point: ImagePoint::default(),
        })
    }

    /// Initialise from two points on each edge and two on the end face (user clicks). The
    /// end-face points should be near the two corners.
    pub fn init_from_points(
        &mut self,
        frame: &Frame,
        edge1: [ImagePoint; 2],
        edge2: [ImagePoint; 2],
        end_face: [ImagePoint; 2],
    ) -> Result<Tracked<RodFeatures>> {
        let gray = gray_of(frame)?;
        let e1 = self.edges[0].init_gray(&gray, edge1[0], edge1[1])?;
        let e2 = self.edges[1].init_gray(&gray, edge2[0], edge2[1])?;
        if let Some(reason) = first_lost(&[&e1, &e2]) {
            return Ok(Tracked::lost(reason));
        }
        self.init_end(&gray, end_face)
    }

    /// Automatic initialisation: the two edges from Hough lines in `params.hough.roi`
    /// ([`detect_rod_edges`]), tracked along their whole length inside the region; the end
    /// face from the two edge extremities farthest from the image border.
    pub fn init_auto(&mut self, frame: &Frame) -> Result<Tracked<RodFeatures>> {
        let gray = gray_of(frame)?;
        let Some(lines) = detect_rod_edges(&gray, &self.params.hough)? else {
            return Ok(Tracked::lost(LostReason::NoContrast));
        };
        let (w, h) = gray.dimensions();
        let roi = self
            .params
            .hough
            .roi
            .unwrap_or(crate::blob::PixelRect::full(w, h));
        let mut results = Vec::new();
        for (k, line) in lines.iter().enumerate() {
            // Clip to the region of interest (inside the image).
            let clipped = line
                .clip_to_image(roi.x_end().min(w), roi.y_end().min(h), 4.0)
                .and_then(|(a, b)| {
                    let lo = (f64::from(roi.x) + 4.0, f64::from(roi.y) + 4.0);
                    let keep = |p: &ImagePoint| p.u_px >= lo.0 && p.v_px >= lo.1;
                    let s = |p: &ImagePoint| line.abscissa_px(p);
                    // Walk inward from the ends until inside the ROI's top-left bound too.
                    let (mut sa, mut sb) = (s(&a), s(&b));
                    let step = 1.0f64.copysign(sb - sa);
                    let mut guard = 0;
                    while !keep(&line.point_at(sa)) && guard < 100_000 {
                        sa += step;
                        guard += 1;
                    }
                    while !keep(&line.point_at(sb)) && guard < 200_000 {
                        sb -= step;
                        guard += 1;
                    }
                    ((sb - sa) * step > 2.0).then(|| (line.point_at(sa), line.point_at(sb)))
                });
            let Some((a, b)) = clipped else {
                return Ok(Tracked::lost(LostReason::NoContrast));
            };
            results.push(self.edges[k].init_gray(&gray, a, b)?);
        }
        if let Some(reason) = first_lost(&results.iter().collect::<Vec<_>>()) {
            return Ok(Tracked::lost(reason));
        }
        let (Some(m1), Some(m2)) = (self.edges[0].last().copied(), self.edges[1].last().copied())
        else {
            return Ok(Tracked::lost(LostReason::PreviouslyLost));
        };
        let border = |p: &ImagePoint| {
            p.u_px
                .min(p.v_px)
                .min(f64::from(w) - 1.0 - p.u_px)
                .min(f64::from(h) - 1.0 - p.v_px)
        };
        // Pair the extremities of the two edges that are near each other.
        let pair = |i: usize| {
            let a = m1.extremities[i];
            let j = if a.distance_px(&m2.extremities[0]) < a.distance_px(&m2.extremities[1]) {
                0
            } else {
                1
            };
            [a, m2.extremities[j]]
        };
        let (p0, p1) = (pair(0), pair(1));
        let tip = if border(&p0[0]).min(border(&p0[1])) >= border(&p1[0]).min(border(&p1[1])) {
            p0
        } else {
            p1
        };
        self.init_end(&gray, tip)
    }

    fn init_end(
        &mut self,
        gray: &image::GrayImage,
        end_face: [ImagePoint; 2],
    ) -> Result<Tracked<RodFeatures>> {
        let (Some(m1), Some(m2)) = (self.edges[0].last().copied(), self.edges[1].last().copied())
        else {
            return Ok(Tracked::lost(LostReason::PreviouslyLost));
        };
        let mid = ImagePoint::new(
            0.5 * (end_face[0].u_px + end_face[1].u_px),
            0.5 * (end_face[0].v_px + end_face[1].v_px),
        );
        // A point on the rod body: the far ends of the edges, whichever is farther from `mid`.
        let far = |m: &MeLine| {
            if m.extremities[0].distance_px(&mid) > m.extremities[1].distance_px(&mid) {
                m.extremities[0]
            } else {
                m.extremities[1]
            }
        };
        let (f1, f2) = (far(&m1), far(&m2));
        self.body_point = ImagePoint::new(0.5 * (f1.u_px + f2.u_px), 0.5 * (f1.v_px + f2.v_px));
        // The end-face points, projected between the edges.
        let a = m1.line.project(&end_face[0]);
        let b = m2.line.project(&end_face[1]);
        self.set_end_bounds(
            &m1.line,
            &m2.line,
            &ImagePoint::new(0.5 * (a.u_px + b.u_px), 0.5 * (a.v_px + b.v_px)),
        );
        let end = self.end.init_gray(gray, a, b)?;
        if let Some(reason) = end.lost_reason() {
            return Ok(Tracked::lost(reason.clone()));
        }
        self.features(m1, m2)
    }

    fn set_end_bounds(&mut self, e1: &PixelLine, e2: &PixelLine, inside: &ImagePoint) {
        let m = self.params.corner_margin_px;
        self.end.set_bounds(&[
            HalfPlane::containing(*e1, inside, m),
            HalfPlane::containing(*e2, inside, m),
        ]);
    }

    fn features(&mut self, m1: MeLine, m2: MeLine) -> Result<Tracked<RodFeatures>> {
        let Some(end) = self.end.last().copied() else {
            return Ok(Tracked::lost(LostReason::PreviouslyLost));
        };
        let bound = HalfPlane::containing(end.line, &self.body_point, self.params.corner_margin_px);
        for e in &mut self.edges {
            e.set_bounds(&[bound]);
        }
        match rod_geometry(&[m1.line, m2.line], &end.line) {
            Some((contour_points, vanishing)) => Ok(Tracked::Tracked(RodFeatures {
                edges: [m1, m2],
                end_face: end,
                contour_points,
                vanishing,
            })),
            None => Ok(Tracked::lost(LostReason::AmbiguousOrder)),
        }
    }

    /// Track the three lines in a new frame and compute the features.
    pub fn track(&mut self, frame: &Frame) -> Result<Tracked<RodFeatures>> {
        let gray = gray_of(frame)?;
        let e1 = self.edges[0].track_gray(&gray)?;
        let e2 = self.edges[1].track_gray(&gray)?;
        if let Some(reason) = first_lost(&[&e1, &e2]) {
            return Ok(Tracked::lost(reason));
        }
        let (Some(m1), Some(m2)) = (e1.tracked().copied(), e2.tracked().copied()) else {
            return Ok(Tracked::lost(LostReason::PreviouslyLost));
        };
        let mid = self
            .end
            .last()
            .map(|m| {
                m.line.point_at(
                    0.5 * (m.line.abscissa_px(&m.extremities[0])
                        + m.line.abscissa_px(&m.extremities[1])),
                )
            })
            .unwrap_or(self.body_point);
        self.set_end_bounds(&m1.line, &m2.line, &mid);
        let end = self.end.track_gray(&gray)?;
        if let Some(reason) = end.lost_reason() {
            return Ok(Tracked::lost(reason.clone()));
        }
        self.features(m1, m2)
    }
}
