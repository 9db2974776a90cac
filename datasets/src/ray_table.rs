//! Camera rays per pixel, cached per camera.
//!
//! Every ray of the renderer is the undistorted normalised point `(x, y)` of a pixel position
//! (direction `(x, y, 1)` in the camera frame), so lens distortion is rendered exactly. Without
//! distortion the rays are computed on the fly (`K⁻¹`). With distortion, the pixel-centre rays
//! come from [`Camera::normalized_from_pixel`] and are kept in a table that is cached per camera
//! (process-wide, the last [`RAY_TABLE_CACHE_SIZE`] distorted cameras); the sub-pixel rays of
//! anti-aliasing refine the pixel-centre ray by Newton iterations on the distortion model
//! (converged to 1e-13 in normalised units; falling back to `normalized_from_pixel`).

use nalgebra::Matrix2;
use std::sync::{Arc, Mutex};
use vservo_calib::{Camera, Distortion, ImagePoint, NormalizedPoint};

/// Side of the square pixel tiles used for culling.
pub(crate) const TILE_PX: u32 = 8;

/// How many distorted cameras keep their ray table in the cache.
pub const RAY_TABLE_CACHE_SIZE: usize = 4;

/// A bounding rectangle on the normalised plane: `[x_min, x_max, y_min, y_max]`.
pub(crate) type NormRect = [f64; 4];

/// Pixel-centre rays of a distorted camera and the normalised bounding rectangle of each tile.
pub(crate) struct RayTable {
    camera: Camera,
    xy: Vec<[f64; 2]>,
    valid: Vec<bool>,
    tile_rects: Vec<NormRect>,
    /// Per tile: every pixel-centre ray of the tile is valid.
    tile_valid: Vec<bool>,
}

impl RayTable {
    fn build(camera: &Camera) -> RayTable {
        let (w, h) = (camera.width_px as usize, camera.height_px as usize);
        let mut xy = vec![[0.0; 2]; w * h];
        let mut valid = vec![false; w * h];
        for v in 0..h {
            for u in 0..w {
                if let Some(n) = camera.normalized_from_pixel(ImagePoint::new(u as f64, v as f64)) {
                    if n.x_norm.is_finite() && n.y_norm.is_finite() {
                        xy[v * w + u] = [n.x_norm, n.y_norm];
                        valid[v * w + u] = true;
                    }
                }
            }
        }
        let (tx_n, ty_n) = tile_counts(camera);
        let mut tile_rects = Vec::with_capacity((tx_n * ty_n) as usize);
        let mut tile_valid = Vec::with_capacity((tx_n * ty_n) as usize);
        for ty in 0..ty_n {
            for tx in 0..tx_n {
                let mut r = [
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                ];
                let mut span = 0.0f64;
                let (u0, v0) = ((tx * TILE_PX) as usize, (ty * TILE_PX) as usize);
                let mut all_valid = true;
                for v in v0..(v0 + TILE_PX as usize).min(h) {
                    for u in u0..(u0 + TILE_PX as usize).min(w) {
                        let i = v * w + u;
                        if !valid[i] {
                            all_valid = false;
                            continue;
                        }
                        let p = xy[i];
                        r = [
                            r[0].min(p[0]),
                            r[1].max(p[0]),
                            r[2].min(p[1]),
                            r[3].max(p[1]),
                        ];
                        for j in [(u + 1 < w).then_some(i + 1), (v + 1 < h).then_some(i + w)]
                            .into_iter()
                            .flatten()
                        {
                            if valid[j] {
                                span = span
                                    .max((xy[j][0] - p[0]).abs())
                                    .max((xy[j][1] - p[1]).abs());
                            }
                        }
                    }
                }
                // A full pixel span of margin covers the sub-pixel rays of the border pixels.
                let m = 1.01 * span + 1e-12;
                tile_rects.push([r[0] - m, r[1] + m, r[2] - m, r[3] + m]);
                tile_valid.push(all_valid);
            }
        }
        RayTable {
            camera: camera.clone(),
            xy,
            valid,
            tile_rects,
            tile_valid,
        }
    }
}

/// The sample offsets (px) of the sheared `n × n` lattice, in sample order: sample `(i, j)` at
/// `((i n + j + ½)/n² − ½, (j n + i + ½)/n² − ½)`, one per `1/n × 1/n` cell, each in a row and a
/// column of its own.
pub(crate) fn lattice_offsets(n: u32) -> Vec<(f64, f64)> {
    let nn = (n * n) as f64;
    (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| {
            (
                ((i * n + j) as f64 + 0.5) / nn - 0.5,
                ((j * n + i) as f64 + 0.5) / nn - 0.5,
            )
        })
        .collect()
}

/// Number of tiles along u and v.
pub(crate) fn tile_counts(camera: &Camera) -> (u32, u32) {
    (
        camera.width_px.div_ceil(TILE_PX),
        camera.height_px.div_ceil(TILE_PX),
    )
}

/// The process-wide cache of ray tables (most recent last).
static CACHE: Mutex<Vec<Arc<RayTable>>> = Mutex::new(Vec::new());

/// The rays of one camera.
pub(crate) enum Rays {
    /// No distortion: `x = (u - cx) / fx`, `y = (v - cy) / fy`.
    Pinhole {
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    },
    /// With distortion: the cached table.
    Table(Arc<RayTable>),
}

impl Rays {
    /// Rays of `camera`, from the cache when a table for an equal camera exists.
    pub(crate) fn for_camera(camera: &Camera) -> Rays {
        if camera.distortion.is_zero() {
            return Rays::Pinhole {
                fx: camera.fx_px,
                fy: camera.fy_px,
                cx: camera.cx_px,
                cy: camera.cy_px,
                width: camera.width_px,
                height: camera.height_px,
            };
        }
        {
            let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(pos) = cache.iter().position(|t| t.camera == *camera) {
                let t = cache.remove(pos);
                cache.push(t.clone());
                return Rays::Table(t);
            }
        }
        // Build outside the lock (it takes a while for big sensors).
        let table = Arc::new(RayTable::build(camera));
        let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
        cache.push(table.clone());
        while cache.len() > RAY_TABLE_CACHE_SIZE {
            cache.remove(0);
        }
        Rays::Table(table)
    }

    /// Normalised ray of the centre of pixel (u, v); `None` where the distortion cannot be inverted.
    #[inline]
    pub(crate) fn centre(&self, u: u32, v: u32) -> Option<[f64; 2]> {
        match self {
            Rays::Pinhole { fx, fy, cx, cy, .. } => {
                Some([(u as f64 - cx) / fx, (v as f64 - cy) / fy])
            }
            Rays::Table(t) => {
                let i = v as usize * t.camera.width_px as usize + u as usize;
                t.valid[i].then_some(t.xy[i])
            }
        }
    }

    /// Normalised ray of the point (u + du, v + dv), |du|, |dv| <= 0.5.
    #[inline]
    pub(crate) fn sub(&self, u: u32, v: u32, du: f64, dv: f64) -> Option<[f64; 2]> {
        match self {
            Rays::Pinhole { fx, fy, cx, cy, .. } => {
                Some([(u as f64 + du - cx) / fx, (v as f64 + dv - cy) / fy])
            }
            Rays::Table(t) => {
                let c = &t.camera;
                let target = [
                    (u as f64 + du - c.cx_px) / c.fx_px,
                    (v as f64 + dv - c.cy_px) / c.fy_px,
                ];
                self.centre(u, v)
                    .and_then(|start| refine(&c.distortion, target, start))
                    .or_else(|| {
                        c.normalized_from_pixel(ImagePoint::new(u as f64 + du, v as f64 + dv))
                            .map(|n| [n.x_norm, n.y_norm])
                    })
            }
        }
    }

    /// The sub-pixel ray generator of pixel (u, v) (see [`PixelRays`]).
    #[inline]
    pub(crate) fn pixel(&self, u: u32, v: u32) -> PixelRays<'_> {
        let chord = match self {
            Rays::Pinhole { .. } => None,
            Rays::Table(t) => self.centre(u, v).and_then(|c| {
                let d = &t.camera.distortion;
                let j = d.jacobian(c[0], c[1]);
                let inv = Matrix2::new(j[0], j[1], j[2], j[3]).try_inverse()?;
                let p = d.distort(NormalizedPoint::new(c[0], c[1]));
                Some(Chord {
                    centre: c,
                    distorted: [p.x_norm, p.y_norm],
                    jinv: [inv[(0, 0)], inv[(0, 1)], inv[(1, 0)], inv[(1, 1)]],
                })
            }),
        };
        PixelRays {
            rays: self,
            u,
            v,
            chord,
        }
    }

    /// Whether [`Rays::centre`] is `Some` for every pixel of the tile.
    pub(crate) fn tile_all_valid(&self, tx: u32, ty: u32) -> bool {
        match self {
            Rays::Pinhole { .. } => true,
            Rays::Table(t) => t.tile_valid[(ty * tile_counts(&t.camera).0 + tx) as usize],
        }
    }

    /// Conservative normalised bounding rectangle of the rays of a tile.
    pub(crate) fn tile_rect(&self, tx: u32, ty: u32) -> NormRect {
        match self {
            Rays::Pinhole {
                fx,
                fy,
                cx,
                cy,
                width,
                height,
            } => {
                let u0 = (tx * TILE_PX) as f64 - 0.5;
                let u1 = (((tx + 1) * TILE_PX).min(*width)) as f64 - 0.5;
                let v0 = (ty * TILE_PX) as f64 - 0.5;
                let v1 = (((ty + 1) * TILE_PX).min(*height)) as f64 - 0.5;
                [
                    (u0 - cx) / fx,
                    (u1 - cx) / fx,
                    (v0 - cy) / fy,
                    (v1 - cy) / fy,
                ]
            }
            Rays::Table(t) => t.tile_rects[(ty * tile_counts(&t.camera).0 + tx) as usize],
        }
    }
}

/// Per-pixel state of the chord iterations: the pixel-centre ray, its distorted image and the
/// inverse Jacobian of the distortion there.
struct Chord {
    centre: [f64; 2],
    distorted: [f64; 2],
    jinv: [f64; 4],
}

/// Sub-pixel rays of one pixel.
///
/// With distortion, the ray of `(u + du, v + dv)` starts from the first-order guess
/// `centre + J⁻¹ (target - distort(centre))` and is refined by chord iterations
/// `x ← x - J⁻¹ (distort(x) - target)` with the centre's inverse Jacobian `J⁻¹` (one model
/// evaluation per iteration) until the residual is below 1e-13 in normalised units, the same
/// convergence test as the Newton fallback ([`Rays::sub`]), which is used when the chord does not
/// converge in 12 iterations.
pub(crate) struct PixelRays<'a> {
    rays: &'a Rays,
    u: u32,
    v: u32,
    chord: Option<Chord>,
}

impl PixelRays<'_> {
    /// Normalised ray of the point (u + du, v + dv), |du|, |dv| <= 0.5.
    #[inline]
    pub(crate) fn sub(&self, du: f64, dv: f64) -> Option<[f64; 2]> {
        let Rays::Table(t) = self.rays else {
            return self.rays.sub(self.u, self.v, du, dv);
        };
        let Some(ch) = &self.chord else {
            return self.rays.sub(self.u, self.v, du, dv);
        };
        let c = &t.camera;
        let target = [
            (self.u as f64 + du - c.cx_px) / c.fx_px,
            (self.v as f64 + dv - c.cy_px) / c.fy_px,
        ];
        let j = &ch.jinv;
        let (ex, ey) = (ch.distorted[0] - target[0], ch.distorted[1] - target[1]);
        let mut x = ch.centre[0] - (j[0] * ex + j[1] * ey);
        let mut y = ch.centre[1] - (j[2] * ex + j[3] * ey);
        for _ in 0..12 {
            let p = c.distortion.distort(NormalizedPoint::new(x, y));
            let (ex, ey) = (p.x_norm - target[0], p.y_norm - target[1]);
            if ex.abs() < 1e-13 && ey.abs() < 1e-13 {
                return Some([x, y]);
            }
            x -= j[0] * ex + j[1] * ey;
            y -= j[2] * ex + j[3] * ey;
            if !(x.is_finite() && y.is_finite()) {
                break;
            }
        }
        self.rays.sub(self.u, self.v, du, dv)
    }
}

/// Rays per lockstep batch of [`PixelRays::sub_all`].
const BATCH: usize = 16;

impl PixelRays<'_> {
    /// `out` (cleared first) gets [`PixelRays::sub`] of every offset `(du, dv)`, in order, bit for
    /// bit: the chord iterations of up to [`BATCH`] rays run in lockstep, iteration by iteration,
    /// each ray doing exactly the operations of `sub` (the same first guess, the same model
    /// evaluations, convergence test and updates, the same fallback when it does not converge
    /// or leaves the finite numbers); only the interleaving differs, so the CPU overlaps the
    /// independent dependency chains of the rays instead of waiting on one at a time.
    pub(crate) fn sub_all(&self, offsets: &[(f64, f64)], out: &mut Vec<Option<[f64; 2]>>) {
        out.clear();
        let (Rays::Table(t), Some(ch)) = (self.rays, &self.chord) else {
            out.extend(offsets.iter().map(|&(du, dv)| self.sub(du, dv)));
            return;
        };
        let c = &t.camera;
        let j = &ch.jinv;
        for batch in offsets.chunks(BATCH) {
            let m = batch.len();
            let base = out.len();
            out.resize(base + m, None);
            let (mut x, mut y) = ([0.0f64; BATCH], [0.0f64; BATCH]);
            let (mut tx, mut ty) = ([0.0f64; BATCH], [0.0f64; BATCH]);
            // 0: iterating, 1: converged, 2: fallback.
            let mut state = [0u8; BATCH];
            for (k, &(du, dv)) in batch.iter().enumerate() {
                tx[k] = (self.u as f64 + du - c.cx_px) / c.fx_px;
                ty[k] = (self.v as f64 + dv - c.cy_px) / c.fy_px;
                let (ex, ey) = (ch.distorted[0] - tx[k], ch.distorted[1] - ty[k]);
                x[k] = ch.centre[0] - (j[0] * ex + j[1] * ey);
                y[k] = ch.centre[1] - (j[2] * ex + j[3] * ey);
            }
            for _ in 0..12 {
                let mut busy = false;
                for k in 0..m {
                    if state[k] != 0 {
                        continue;
                    }
                    let p = c.distortion.distort(NormalizedPoint::new(x[k], y[k]));
                    let (ex, ey) = (p.x_norm - tx[k], p.y_norm - ty[k]);
                    if ex.abs() < 1e-13 && ey.abs() < 1e-13 {
                        out[base + k] = Some([x[k], y[k]]);
                        state[k] = 1;
                        continue;
                    }
                    x[k] -= j[0] * ex + j[1] * ey;
                    y[k] -= j[2] * ex + j[3] * ey;
                    if !(x[k].is_finite() && y[k].is_finite()) {
                        state[k] = 2;
                        continue;
                    }
                    busy = true;
                }
                if !busy {
                    break;
                }
            }
            for (k, &(du, dv)) in batch.iter().enumerate() {
                if state[k] != 1 {
                    out[base + k] = self.rays.sub(self.u, self.v, du, dv);
                }
            }
        }
    }
}

/// Newton iterations solving `distort(n) = target` from `start`.
fn refine(d: &Distortion, target: [f64; 2], start: [f64; 2]) -> Option<[f64; 2]> {
    let (mut x, mut y) = (start[0], start[1]);
    for _ in 0..10 {
        let p = d.distort(NormalizedPoint::new(x, y));
        let (ex, ey) = (p.x_norm - target[0], p.y_norm - target[1]);
        if ex.abs() < 1e-13 && ey.abs() < 1e-13 {
            return Some([x, y]);
        }
        let j = d.jacobian(x, y);
        let inv = Matrix2::new(j[0], j[1], j[2], j[3]).try_inverse()?;
        x -= inv[(0, 0)] * ex + inv[(0, 1)] * ey;
        y -= inv[(1, 0)] * ex + inv[(1, 1)] * ey;
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sub_pixel_rays_match_calib() {
        let cam = Camera::new(500.0, 510.0, 80.0, 60.0, 160, 120)
            .unwrap()
            .with_distortion(Distortion {
                k1: -0.25,
                k2: 0.08,
                p1: 0.001,
                p2: -0.002,
                k3: 0.0,
            });
        let rays = Rays::for_camera(&cam);
        for (u, v, du, dv) in [
            (0u32, 0u32, -0.5, -0.5),
            (159, 119, 0.5, 0.5),
            (80, 10, 0.3, -0.2),
        ] {
            let got = rays.sub(u, v, du, dv).unwrap();
            let want = cam
                .normalized_from_pixel(ImagePoint::new(u as f64 + du, v as f64 + dv))
                .unwrap();
            assert!((got[0] - want.x_norm).abs() < 1e-12 && (got[1] - want.y_norm).abs() < 1e-12);
        }
        // The per-pixel chord generator agrees with the Newton rays.
        for (u, v) in [(0u32, 0u32), (159, 119), (80, 10), (3, 100)] {
            let px = rays.pixel(u, v);
            for (du, dv) in [(-0.5, -0.5), (0.5, 0.5), (0.2, -0.4), (0.0, 0.0)] {
                let a = px.sub(du, dv).unwrap();
                let b = rays.sub(u, v, du, dv).unwrap();
                assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
            }
        }
        // The lockstep batches are `sub` bit for bit (all lattices up to 7 × 7: one batch, full
        // batches and a remainder).
        let mut got = Vec::new();
        for (u, v) in [(0u32, 0u32), (159, 119), (80, 10), (3, 100), (120, 7)] {
            let px = rays.pixel(u, v);
            for n in 1..=7 {
                let offsets = lattice_offsets(n);
                px.sub_all(&offsets, &mut got);
                let want: Vec<_> = offsets.iter().map(|&(du, dv)| px.sub(du, dv)).collect();
                let bits = |r: &[Option<[f64; 2]>]| {
                    r.iter()
                        .map(|p| p.map(|p| p.map(f64::to_bits)))
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&got), bits(&want), "pixel ({u}, {v}), n = {n}");
            }
        }
        // Tile rectangles contain the rays of their pixels' corners.
        let (tx_n, ty_n) = tile_counts(&cam);
        for ty in 0..ty_n {
            for tx in 0..tx_n {
                let r = rays.tile_rect(tx, ty);
                let (u, v) = (tx * TILE_PX, ty * TILE_PX);
                let p = rays.sub(u, v, -0.5, -0.5).unwrap();
                assert!(p[0] >= r[0] && p[0] <= r[1] && p[1] >= r[2] && p[1] <= r[3]);
            }
        }
    }
}
