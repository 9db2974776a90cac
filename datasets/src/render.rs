//! Deterministic ray-casting renderer of analytic scenes.
//!
//! One ray per pixel centre (pixel (u, v) covers `[u-0.5, u+0.5] × [v-0.5, v+0.5]`, centres at
//! integer coordinates as in calib), exact ray–primitive intersections, nearest hit wins
//! (z-buffer). Rays are the undistorted normalised points of the pixels, so distortion is exact.
//!
//! Anti-aliasing is adaptive: after the one-sample pass, every pixel whose hit id (primitive, face
//! and checker square) differs from one of its 8 neighbours is re-rendered with `n × n` samples on
//! a sheared regular lattice: sample `(i, j)` sits at offset
//! `((i n + j + ½) / n² - ½, (j n + i + ½) / n² - ½)`, one sample per `1/n × 1/n` cell and a
//! distinct row and column for each of the `n²` samples (so axis-aligned edges get their coverage
//! to `1/(2n²)`); no jitter. Features thinner than about a pixel that no pixel centre sees are
//! missed, as in any adaptive scheme. Exception: an edge pixel whose 3×3 neighbourhood sees one
//! planar checker face of one primitive (only the squares differ) gets the exact area fractions
//! of the two square colours inside its footprint, the parallelogram given by the hit points of
//! the centre rays of its 4-neighbours on the face (first order in the pixel size: error far
//! below one grey level); footprints crossing more than one square boundary per axis are
//! supersampled. Sub-pixel rays of a distorted camera use chord iterations with the pixel
//! centre's inverse distortion Jacobian (see `ray_table`).
//!
//! Culling: each primitive's local bounding box is projected to a rectangle on the normalised
//! plane (exact for the box hull when all 8 corners are in front of the camera; the whole image
//! otherwise, and for unbounded planes); each 8×8 tile keeps the primitives whose rectangle
//! overlaps its own. A tile whose list is a single plane that provably covers the whole tile
//! rectangle with one square (checker) and one colour is filled without tracing its pixels
//! (margin 1e-9 against rounding, so the result equals per-pixel tracing). A bounded primitive
//! is also kept off the tiles that its bounding capsule cannot reach (see `Capsule`): a long
//! thin rod crossing the image diagonally covers most of its bounding rectangle's tiles
//! otherwise. Both culls are conservative, so they change which rays are traced but not one
//! pixel of the image.
//!
//! [`render`] runs the fast path (`render_fast`: the same per-pixel arithmetic on bands of tile
//! rows over several threads, with a few more proven skips; bit for bit this module's reference
//! loops, [`render_reference`], for every thread count, tested on random scenes).
//!
//! Post-processing, in this order on the 8-bit anti-aliased image: separable Gaussian blur
//! (borders replicated), then Gaussian noise per channel from `ChaCha8Rng::seed_from_u64(seed)`
//! in raster order (R, G, B; four samples per generator word from a 2¹⁶-quantile table, tails
//! cut at ±4.17 σ, see `noise`), then rounding and clamping to 8 bits.

use crate::capsule::Capsule;
use crate::error::{DatasetsError, Result};
use crate::intersect::intersect;
use crate::marker_truth::{marker_geometry, MarkerTruth};
use crate::post::post_process;
use crate::ray_table::{tile_counts, NormRect, Rays, TILE_PX};
use crate::scene::{isometry_is_finite, FramePoses, Material, Scene, Shape};
use image::RgbImage;
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, MIN_DEPTH_M};

/// The touched tiles (`txu × tyu`, row-major) and their 8 neighbours.
pub(crate) fn active_tiles(touched: &[bool], txu: usize, tyu: usize) -> Vec<bool> {
    let mut active = vec![false; txu * tyu];
    for ty in 0..tyu {
        for tx in 0..txu {
            if touched[ty * txu + tx] {
                for a in ty.saturating_sub(1)..(ty + 2).min(tyu) {
                    for b in tx.saturating_sub(1)..(tx + 2).min(txu) {
                        active[a * txu + b] = true;
                    }
                }
            }
        }
    }
    active
}

/// Largest accepted `supersample`.
pub const MAX_SUPERSAMPLE: u32 = 32;

/// Rendering options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RenderOptions {
    /// `n`: edge pixels get `n × n` samples (1 = no anti-aliasing), in `1..=MAX_SUPERSAMPLE`.
    pub supersample: u32,
    /// Standard deviation of the additive Gaussian noise, grey levels (0 = none).
    pub noise_sigma_grey: f64,
    /// Standard deviation of the Gaussian blur, pixels (0 = none).
    pub blur_sigma_px: f64,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for RenderOptions {
    /// 4 × 4 anti-aliasing, no noise, no blur, seed 0.
    fn default() -> Self {
        RenderOptions {
            supersample: 4,
            noise_sigma_grey: 0.0,
            blur_sigma_px: 0.0,
            seed: 0,
        }
    }
}

impl RenderOptions {
    /// Check the ranges of the options.
    pub fn validate(&self) -> Result<()> {
        let bad = |problem: String| Err(DatasetsError::InvalidOptions { problem });
        if !(1..=MAX_SUPERSAMPLE).contains(&self.supersample) {
            return bad(format!(
                "supersample = {} is not in 1..={MAX_SUPERSAMPLE}",
                self.supersample
            ));
        }
        if !(self.noise_sigma_grey.is_finite() && self.noise_sigma_grey >= 0.0) {
            return bad(format!(
                "noise_sigma_grey = {} must be finite and >= 0",
                self.noise_sigma_grey
            ));
        }
        if !(self.blur_sigma_px.is_finite()
            && self.blur_sigma_px >= 0.0
            && self.blur_sigma_px <= 100.0)
        {
            return bad(format!(
                "blur_sigma_px = {} must be in [0, 100]",
                self.blur_sigma_px
            ));
        }
        Ok(())
    }
}

/// A rendered image and the ground truth of its markers.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// The pixels.
    pub image: RgbImage,
    /// One entry per primitive with `is_marker`, in scene order.
    pub markers: Vec<MarkerTruth>,
}

/// A primitive in camera-ready form.
pub(crate) struct Prepared {
    shape: Shape,
    /// `prim_from_cam` rotation (applied to camera-frame ray directions).
    prim_from_cam_rot: Matrix3<f64>,
    /// Camera centre in the primitive frame.
    origin_local: Point3<f64>,
    /// Unit direction to the light in the primitive frame.
    light_local: Vector3<f64>,
    material: Material,
    pub(crate) rect: NormRect,
    /// Bounding capsule in the camera frame (`None`: no capsule cull).
    pub(crate) capsule: Option<Capsule>,
    /// `1 / square_m` of a checker material (0 otherwise).
    inv_square: f64,
}

/// Rectangle that contains every normalised point.
const FULL_RECT: NormRect = [
    f64::NEG_INFINITY,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::INFINITY,
];

/// Hit id of the background.
pub(crate) const BACKGROUND_ID: u32 = 0;

fn hit_id(prim: usize, face: u8, parity: u8) -> u32 {
    ((prim as u32 + 1) << 4) | (u32::from(face) << 1) | u32::from(parity)
}

pub(crate) fn prim_of_id(id: u32) -> Option<usize> {
    (id != BACKGROUND_ID).then(|| (id >> 4) as usize - 1)
}

pub(crate) fn rect_overlaps(a: &NormRect, b: &NormRect) -> bool {
    a[0] <= b[1] && b[0] <= a[1] && a[2] <= b[3] && b[2] <= a[3]
}

/// Normalised bounding rectangle of a primitive (see the module docs).
fn bounding_rect(shape: &Shape, cam_from_prim: &Isometry3<f64>) -> NormRect {
    let Some(h) = shape.local_half_extents_m() else {
        return FULL_RECT;
    };
    let mut r = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    for k in 0..8 {
        let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
        let p = cam_from_prim * Point3::new(s(1) * h[0], s(2) * h[1], s(4) * h[2]);
        if !(p.z > MIN_DEPTH_M) {
            return FULL_RECT;
        }
        let (x, y) = (p.x / p.z, p.y / p.z);
        r = [r[0].min(x), r[1].max(x), r[2].min(y), r[3].max(y)];
    }
    // A hair of margin against rounding.
    let m = 1e-9 * (1.0 + r[1].abs().max(r[0].abs()).max(r[2].abs()).max(r[3].abs()));
    [r[0] - m, r[1] + m, r[2] - m, r[3] + m]
}

pub(crate) fn prepare(
    scene: &Scene,
    poses: &FramePoses,
    cam_from_world: &Isometry3<f64>,
    capsule_cull: bool,
) -> Result<Vec<Prepared>> {
    let l = Vector3::from(scene.light_dir_world).normalize();
    scene
        .primitives
        .iter()
        .map(|p| {
            let world_from_prim = p.world_from_primitive(poses)?;
            let cam_from_prim = cam_from_world * world_from_prim;
            let prim_from_cam = cam_from_prim.inverse();
            Ok(Prepared {
                shape: p.shape.clone(),
                prim_from_cam_rot: *prim_from_cam.rotation.to_rotation_matrix().matrix(),
                origin_local: Point3::from(prim_from_cam.translation.vector),
                light_local: world_from_prim.rotation.inverse() * l,
                material: p.material.clone(),
                rect: bounding_rect(&p.shape, &cam_from_prim),
                capsule: if capsule_cull {
                    Capsule::new(&p.shape, &cam_from_prim)
                } else {
                    None
                },
                inv_square: match p.material {
                    Material::Checker { square_m, .. } => 1.0 / square_m,
                    _ => 0.0,
                },
            })
        })
        .collect()
}

pub(crate) fn rgb_f(c: [u8; 3]) -> [f32; 3] {
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

/// Trace the ray `(x, y, 1)` (camera frame) against the listed primitives: hit id and colour.
#[inline]
pub(crate) fn trace(
    prims: &[Prepared],
    list: &[u32],
    xy: [f64; 2],
    ambient: f64,
    background: [f32; 3],
) -> (u32, [f32; 3]) {
    let d_cam = Vector3::new(xy[0], xy[1], 1.0);
    let mut best_t = f64::INFINITY;
    let mut best: Option<(usize, crate::intersect::Hit, Vector3<f64>)> = None;
    for &i in list {
        let p = &prims[i as usize];
        let r = &p.rect;
        if xy[0] < r[0] || xy[0] > r[1] || xy[1] < r[2] || xy[1] > r[3] {
            continue;
        }
        let d = p.prim_from_cam_rot * d_cam;
        if let Some(hit) = intersect(&p.shape, &p.origin_local, &d, MIN_DEPTH_M) {
            if hit.t < best_t {
                best_t = hit.t;
                best = Some((i as usize, hit, d));
            }
        }
    }
    let Some((i, hit, d)) = best else {
        return (BACKGROUND_ID, background);
    };
    shade(prims, i, &hit, &d, ambient)
}

/// Hit id and colour of primitive `i` hit at `hit` by the ray of local direction `d`.
#[inline]
fn shade(
    prims: &[Prepared],
    i: usize,
    hit: &crate::intersect::Hit,
    d: &Vector3<f64>,
    ambient: f64,
) -> (u32, [f32; 3]) {
    let p = &prims[i];
    let mut n = hit.normal_local;
    if n.dot(d) > 0.0 {
        n = -n;
    }
    let lambert = (ambient + (1.0 - ambient) * n.dot(&p.light_local).max(0.0)) as f32;
    let (colour, parity) = match p.material {
        Material::Lambert { rgb } => (rgb_f(rgb).map(|c| c * lambert), 0u8),
        Material::Flat { rgb } => (rgb_f(rgb), 0u8),
        Material::Checker { rgb_a, rgb_b, .. } => {
            let skip = planar_axis(&p.shape, hit.face);
            let mut cell = 0i64;
            for k in 0..3 {
                if Some(k) != skip {
                    cell += floor_i64(hit.point_local[k] * p.inv_square);
                }
            }
            let parity = cell.rem_euclid(2) as u8;
            let c = if parity == 0 { rgb_a } else { rgb_b };
            (rgb_f(c).map(|c| c * lambert), parity)
        }
    };
    (hit_id(i, hit.face, parity), colour)
}

/// The local axis along the normal of a planar face (disc, plane, cylinder cap, box face), whose
/// coordinate is constant on it and dropped from the checker pattern; `None` for curved faces.
#[inline]
fn planar_axis(shape: &Shape, face: u8) -> Option<usize> {
    match (shape, face) {
        (Shape::Disc { .. } | Shape::Plane { .. }, _) | (Shape::Cylinder { .. }, 1 | 2) => Some(2),
        (Shape::Box { .. }, f) => Some((f / 2) as usize),
        _ => None,
    }
}

/// Lambert factor and checker colours of a planar checker face of primitive `p` (the normal
/// flipped towards the ray `d`, as in [`trace`]).
fn checker_face_colours(
    p: &Prepared,
    normal: &Vector3<f64>,
    d: &Vector3<f64>,
    ambient: f64,
) -> Option<[[f32; 3]; 2]> {
    let Material::Checker { rgb_a, rgb_b, .. } = p.material else {
        return None;
    };
    let n = if normal.dot(d) > 0.0 {
        -normal
    } else {
        *normal
    };
    let lambert = (ambient + (1.0 - ambient) * n.dot(&p.light_local).max(0.0)) as f32;
    Some([
        rgb_f(rgb_a).map(|c| c * lambert),
        rgb_f(rgb_b).map(|c| c * lambert),
    ])
}

/// Area of a convex polygon given by `n` vertices.
fn polygon_area(poly: &[[f64; 2]]) -> f64 {
    let m = poly.len();
    (0..m)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % m]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        .abs()
        * 0.5
}

/// Clip a convex polygon to the half plane `x[k] <= c` (Sutherland–Hodgman); at most 8 vertices.
fn clip_below(poly: &[[f64; 2]], k: usize, c: f64, out: &mut [[f64; 2]; 8]) -> usize {
    let mut n = 0;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (fa, fb) = (a[k] - c, b[k] - c);
        if fa <= 0.0 && n < 8 {
            out[n] = a;
            n += 1;
        }
        if (fa <= 0.0) != (fb <= 0.0) && n < 8 {
            let t = fa / (fa - fb);
            out[n] = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            n += 1;
        }
    }
    n
}

/// Fraction of a pixel's footprint (the parallelogram `c ± ½ ga ± ½ gb` in checker-cell units)
/// that lies in cells of the same parity as the cell of its lowest corner, and that parity;
/// `None` when the footprint crosses more than one cell line along either axis or is degenerate.
fn checker_coverage(c: [f64; 2], ga: [f64; 2], gb: [f64; 2]) -> Option<(f64, i64)> {
    let corner = |sa: f64, sb: f64| {
        [
            c[0] + sa * ga[0] + sb * gb[0],
            c[1] + sa * ga[1] + sb * gb[1],
        ]
    };
    let poly = [
        corner(-0.5, -0.5),
        corner(0.5, -0.5),
        corner(0.5, 0.5),
        corner(-0.5, 0.5),
    ];
    let area = (ga[0] * gb[1] - ga[1] * gb[0]).abs();
    if !(area > 1e-18) {
        return None;
    }
    let lo = |k: usize| poly.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
    let hi = |k: usize| poly.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
    let (a0, a1, b0, b1) = (
        floor_i64(lo(0)),
        floor_i64(hi(0)),
        floor_i64(lo(1)),
        floor_i64(hi(1)),
    );
    if a1 - a0 > 1 || b1 - b0 > 1 {
        return None;
    }
    let parity = (a0 + b0).rem_euclid(2);
    let mut buf = [[0.0; 2]; 8];
    let mut buf2 = [[0.0; 2]; 8];
    let frac = |k: usize, line: f64, buf: &mut [[f64; 2]; 8]| {
        let n = clip_below(&poly, k, line, buf);
        (polygon_area(&buf[..n]) / area).clamp(0.0, 1.0)
    };
    let same = match (a1 > a0, b1 > b0) {
        (false, false) => 1.0,
        (true, false) => frac(0, a1 as f64, &mut buf),
        (false, true) => frac(1, b1 as f64, &mut buf),
        (true, true) => {
            let alpha = frac(0, a1 as f64, &mut buf);
            let beta = frac(1, b1 as f64, &mut buf2);
            let n = clip_below(&poly, 0, a1 as f64, &mut buf);
            let m = clip_below(&buf[..n], 1, b1 as f64, &mut buf2);
            let q = (polygon_area(&buf2[..m]) / area).clamp(0.0, 1.0);
            (1.0 - alpha - beta + 2.0 * q).clamp(0.0, 1.0)
        }
    };
    Some((same, parity))
}

/// Hit id and colour shared by every ray of the normalised rectangle `rect` when its primitive
/// list is a single plane that every such ray hits inside its bounds and (checker) inside one
/// square, with a margin of 1e-9 (relative) against rounding; `None` when that cannot be shown.
///
/// The map from the normalised plane to the plane's local xy is projective, so when the four
/// corner rays hit in front of the camera the hits of the whole rectangle lie in the convex
/// quadrilateral of the corner hits, at depths at least the smallest corner depth; one convex cell
/// (bounds ∩ square) holding the 4 corners holds them all. The colour is constant there (planar
/// face, constant normal and light side).
pub(crate) fn uniform_tile(
    prims: &[Prepared],
    list: &[u32],
    rect: &NormRect,
    ambient: f64,
) -> Option<(u32, [f32; 3])> {
    let &[k] = list else {
        return None;
    };
    let p = &prims[k as usize];
    let Shape::Plane {
        half_width_m,
        half_height_m,
    } = p.shape
    else {
        return None;
    };
    if !rect.iter().all(|c| c.is_finite()) {
        return None;
    }
    let o = p.origin_local.coords;
    let mut cell: Option<[i64; 2]> = None;
    let mut first = None;
    for (x, y) in [
        (rect[0], rect[2]),
        (rect[1], rect[2]),
        (rect[0], rect[3]),
        (rect[1], rect[3]),
    ] {
        let d = p.prim_from_cam_rot * Vector3::new(x, y, 1.0);
        if d.z == 0.0 {
            return None;
        }
        let t = -o.z / d.z;
        if !(t.is_finite() && t > MIN_DEPTH_M * (1.0 + 1e-9) + 1e-12) {
            return None;
        }
        let q = o + d * t;
        let inside = |h: Option<f64>, c: f64| h.is_none_or(|h| c.abs() <= h * (1.0 - 1e-9));
        if !(inside(half_width_m, q.x) && inside(half_height_m, q.y)) {
            return None;
        }
        if p.inv_square > 0.0 {
            let (a, b) = (q.x * p.inv_square, q.y * p.inv_square);
            let tol = 1e-9 * (1.0 + a.abs().max(b.abs()));
            let c = [floor_i64(a), floor_i64(b)];
            let safe = |z: f64, cz: i64| z - cz as f64 > tol && (cz + 1) as f64 - z > tol;
            if !(safe(a, c[0]) && safe(b, c[1])) || cell.is_some_and(|c0| c0 != c) {
                return None;
            }
            cell = Some(c);
        }
        if first.is_none() {
            first = Some((
                crate::intersect::Hit {
                    t,
                    point_local: Point3::from(q),
                    normal_local: Vector3::z(),
                    face: 0,
                },
                d,
            ));
        }
    }
    let (hit, d) = first?;
    Some(shade(prims, k as usize, &hit, &d, ambient))
}

/// Primitive lists per tile, flattened.
pub(crate) struct TileLists {
    tiles_x: u32,
    offsets: Vec<usize>,
    items: Vec<u32>,
}

impl TileLists {
    pub(crate) fn build(rays: &Rays, camera: &Camera, prims: &[Prepared]) -> TileLists {
        let (tiles_x, tiles_y) = tile_counts(camera);
        let mut offsets = Vec::with_capacity((tiles_x * tiles_y) as usize + 1);
        let mut items = Vec::new();
        offsets.push(0);
        for ty in 0..tiles_y {
            for tx in 0..tiles_x {
                let tr = rays.tile_rect(tx, ty);
                items.extend(
                    prims
                        .iter()
                        .enumerate()
                        .filter(|(_, p)| {
                            rect_overlaps(&p.rect, &tr)
                                && p.capsule.as_ref().is_none_or(|c| c.may_hit(&tr))
                        })
                        .map(|(i, _)| i as u32),
                );
                offsets.push(items.len());
            }
        }
        TileLists {
            tiles_x,
            offsets,
            items,
        }
    }

    pub(crate) fn list(&self, u: u32, v: u32) -> &[u32] {
        let t = ((v / TILE_PX) * self.tiles_x + u / TILE_PX) as usize;
        &self.items[self.offsets[t]..self.offsets[t + 1]]
    }
}

/// Round to nearest (halves up) and clamp to 8 bits, without a libm call.
#[inline]
pub(crate) fn to_u8(c: f32) -> u8 {
    (c.clamp(0.0, 255.0) + 0.5) as u8
}

/// `floor(x)` as an integer without a libm call (x is finite and well inside the i64 range).
#[inline]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    t - i64::from(x < t as f64)
}

/// Render `scene` seen by `camera` at `cam_from_world`, with the frames at `poses`.
///
/// Fails on an invalid camera, options, scene or non-finite pose, and with
/// [`DatasetsError::MissingFrame`] when a primitive's frame has no pose. See the module docs for
/// sampling, culling, shading (`rgb × (ambient + (1 - ambient) max(0, n·l))`, normals flipped
/// towards the viewer so discs and planes are double-sided; `Flat` ignores the light) and
/// post-processing.
///
/// Runs on [`default_render_threads`] threads (bands of tile rows, noise drawn beside the
/// tracing); the result does not depend on the thread count and is, bit for bit, the image and
/// the marker truths of [`render_reference`].
pub fn render(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
) -> Result<Rendered> {
    render_with_threads(
        scene,
        poses,
        camera,
        cam_from_world,
        opts,
        default_render_threads(),
    )
}

/// [`render`] on `threads` threads (clamped to `1..=64`; 1 = no thread is spawned).
pub fn render_with_threads(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
    threads: usize,
) -> Result<Rendered> {
    crate::render_fast::render_fast(scene, poses, camera, cam_from_world, opts, threads)
}

/// The thread count of [`render`]: what [`set_render_threads_of_this_thread`] set on the calling
/// thread, else the available parallelism, at most 4.
pub fn default_render_threads() -> usize {
    RENDER_THREADS
        .with(|c| c.get())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get().min(4)))
}

thread_local! {
    static RENDER_THREADS: std::cell::Cell<Option<usize>> = const { std::cell::Cell::new(None) };
}

/// Sets the thread count [`render`] uses when called from this thread (`None`: the default).
/// For callers that already run renders on several threads, e.g. Monte-Carlo workers: each
/// render spawning as many threads as there are cores oversubscribes them (the images do not
/// depend on the count).
pub fn set_render_threads_of_this_thread(threads: Option<usize>) {
    RENDER_THREADS.with(|c| c.set(threads.map(|n| n.clamp(1, 64))));
}

/// The reference algorithm of [`render`]: one thread, the passes over the whole image in raster
/// order, the noise drawn after the tracing. The baseline of the fast path's tests and bench.
pub fn render_reference(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
) -> Result<Rendered> {
    render_culled(scene, poses, camera, cam_from_world, opts, true)
}

/// [`render`]; `fast = false` turns off the capsule cull and the skipping of empty tiles (the
/// plain algorithm: the reference of the test that they change no pixel).
fn render_culled(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
    fast: bool,
) -> Result<Rendered> {
    check_inputs(scene, poses, camera, cam_from_world, opts)?;
    let prims = prepare(scene, poses, cam_from_world, fast)?;
    let rays = Rays::for_camera(camera);
    let tiles = TileLists::build(&rays, camera, &prims);
    let (w, h) = (camera.width_px, camera.height_px);
    let (wu, hu) = (w as usize, h as usize);
    let ambient = scene.ambient;
    let background = rgb_f(scene.background_rgb);

    // Pass 1: one sample per pixel centre. Every pixel of a tile with an empty primitive list
    // is background (id and colour), as the image starts; such tiles are skipped.
    let bg_u8 = background.map(to_u8);
    let mut ids = vec![BACKGROUND_ID; wu * hu];
    let mut pixels = vec![bg_u8[0]; 3 * wu * hu];
    if bg_u8[1..] != [bg_u8[0]; 2] {
        pixels
            .chunks_exact_mut(3)
            .for_each(|p| p.copy_from_slice(&bg_u8));
    }
    let (tiles_x, tiles_y) = tile_counts(camera);
    let (txu, tyu) = (tiles_x as usize, tiles_y as usize);
    let mut touched = vec![false; txu * tyu];
    for ty in 0..tiles_y {
        for tx in 0..tiles_x {
            let list = tiles.list(tx * TILE_PX, ty * TILE_PX);
            if list.is_empty() && fast {
                continue;
            }
            touched[ty as usize * txu + tx as usize] = true;
            let uniform = uniform_tile(&prims, list, &rays.tile_rect(tx, ty), ambient)
                .map(|(id, c)| (id, c.map(to_u8)))
                .or_else(|| list.is_empty().then_some((BACKGROUND_ID, bg_u8)));
            for v in ty * TILE_PX..((ty + 1) * TILE_PX).min(h) {
                for u in tx * TILE_PX..((tx + 1) * TILE_PX).min(w) {
                    let i = v as usize * wu + u as usize;
                    if let Some((id, c)) = uniform {
                        let (id, c) = match rays.centre(u, v) {
                            Some(_) => (id, c),
                            None => (BACKGROUND_ID, bg_u8),
                        };
                        ids[i] = id;
                        pixels[3 * i..3 * i + 3].copy_from_slice(&c);
                        continue;
                    }
                    let (id, c) = match rays.centre(u, v) {
                        Some(xy) => trace(&prims, list, xy, ambient, background),
                        None => (BACKGROUND_ID, background),
                    };
                    ids[i] = id;
                    pixels[3 * i..3 * i + 3].copy_from_slice(&c.map(to_u8));
                }
            }
        }
    }

    // Pass 2: mark pixels whose id differs from an 8-neighbour. Two background pixels never
    // differ, so only the pairs with a pixel in a touched tile are compared.
    let mut edge = vec![false; wu * hu];
    let tile_px = TILE_PX as usize;
    for ty in 0..tyu {
        for tx in 0..txu {
            if !touched[ty * txu + tx] {
                continue;
            }
            for v in ty * tile_px..((ty + 1) * tile_px).min(hu) {
                for u in tx * tile_px..((tx + 1) * tile_px).min(wu) {
                    let i = v * wu + u;
                    let id = ids[i];
                    for vv in v.saturating_sub(1)..(v + 2).min(hu) {
                        for uu in u.saturating_sub(1)..(u + 2).min(wu) {
                            let j = vv * wu + uu;
                            if ids[j] != id {
                                edge[i] = true;
                                edge[j] = true;
                            }
                        }
                    }
                }
            }
        }
    }
    // Tiles that may hold a non-background or edge pixel: the touched ones and their
    // neighbours (an edge pixel outside a touched tile is next to one).
    let active = active_tiles(&touched, txu, tyu);

    // Pass 3: supersample the marked pixels; accumulate marker coverage (pixels²).
    let n = opts.supersample;
    let inv_n2 = 1.0 / (n * n) as f64;
    let offsets = crate::ray_table::lattice_offsets(n);
    let mut visible_area = vec![0.0f64; prims.len()];
    let mut front_centres = vec![0usize; prims.len()];
    let mut counts = vec![0u32; prims.len()];
    // Raster order as before (the coverage sums keep their order); the pixels of inactive
    // tiles are background and not edges, so nothing happens there.
    let columns = |v: u32| {
        let row = (v / TILE_PX) as usize * txu;
        let active = &active;
        (0..tiles_x)
            .filter(move |&tx| active[row + tx as usize])
            .flat_map(move |tx| tx * TILE_PX..((tx + 1) * TILE_PX).min(w))
    };
    for v in 0..h {
        for u in columns(v) {
            let i = v as usize * wu + u as usize;
            if let Some(p) = prim_of_id(ids[i]) {
                front_centres[p] += 1;
            }
            if !edge[i] || n == 1 {
                if let Some(p) = prim_of_id(ids[i]) {
                    visible_area[p] += 1.0;
                }
                continue;
            }
            if let Some(c) = checker_pixel(&prims, &rays, &ids, u, v, w, h, ambient) {
                if let Some(p) = prim_of_id(ids[i]) {
                    visible_area[p] += 1.0;
                }
                pixels[3 * i..3 * i + 3].copy_from_slice(&c.map(to_u8));
                continue;
            }
            let list = tiles.list(u, v);
            let px_rays = rays.pixel(u, v);
            let mut acc = [0.0f32; 3];
            for &(du, dv) in &offsets {
                let (id, c) = match px_rays.sub(du, dv) {
                    Some(xy) => trace(&prims, list, xy, ambient, background),
                    None => (BACKGROUND_ID, background),
                };
                for k in 0..3 {
                    acc[k] += c[k];
                }
                if let Some(p) = prim_of_id(id) {
                    counts[p] += 1;
                }
            }
            for (p, c) in counts.iter_mut().enumerate() {
                if *c > 0 {
                    visible_area[p] += *c as f64 * inv_n2;
                    *c = 0;
                }
            }
            let s = inv_n2 as f32;
            pixels[3 * i..3 * i + 3].copy_from_slice(&acc.map(|a| to_u8(a * s)));
        }
    }

    let markers = marker_truths(
        scene,
        poses,
        camera,
        cam_from_world,
        &rays,
        &prims,
        &visible_area,
        &front_centres,
    )?;
    let pixels = post_process(pixels, wu, hu, opts);
    let image = RgbImage::from_raw(w, h, pixels).ok_or_else(|| DatasetsError::InvalidCamera {
        problem: format!("image size {w}x{h} overflows"),
    })?;
    Ok(Rendered { image, markers })
}

/// Check the camera, options, scene and poses (the errors of [`render`]).
pub(crate) fn check_inputs(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
) -> Result<()> {
    camera
        .validate()
        .map_err(|e| DatasetsError::InvalidCamera {
            problem: e.to_string(),
        })?;
    opts.validate()?;
    scene.validate()?;
    if !isometry_is_finite(cam_from_world) {
        return Err(DatasetsError::InvalidPose {
            name: "cam_from_world".into(),
        });
    }
    if let Some((name, _)) = poses.iter().find(|(_, p)| !isometry_is_finite(p)) {
        return Err(DatasetsError::InvalidPose { name: name.clone() });
    }
    Ok(())
}

/// The marker truths from the accumulated visible areas (pixels²) and front centre counts.
#[allow(clippy::too_many_arguments)]
pub(crate) fn marker_truths(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    rays: &Rays,
    prims: &[Prepared],
    visible_area: &[f64],
    front_centres: &[usize],
) -> Result<Vec<MarkerTruth>> {
    let mut markers = Vec::new();
    for (k, prim) in scene.primitives.iter().enumerate() {
        if !prim.is_marker {
            continue;
        }
        let world_from_prim = prim.world_from_primitive(poses)?;
        let geo = marker_geometry(
            &prim.name,
            &prim.shape,
            &(cam_from_world * world_from_prim),
            camera,
        );
        let mut truth = geo.truth;
        truth.visible_fraction = match geo.outline_area_px2 {
            Some(area) if area > 0.0 => (visible_area[k] / area).clamp(0.0, 1.0),
            Some(_) => 0.0,
            None => {
                let alone = unoccluded_centres(rays, camera, prims, k);
                if alone == 0 {
                    0.0
                } else {
                    (front_centres[k] as f64 / alone as f64).clamp(0.0, 1.0)
                }
            }
        };
        markers.push(truth);
    }

    Ok(markers)
}

/// Analytic anti-aliasing of an edge pixel whose 3×3 neighbourhood sees one planar checker face
/// of one primitive (only the checker squares differ): the hit points of the centre rays of the
/// pixel and its 4-neighbours give the affine map of the pixel square onto the face (central
/// differences, one-sided at the image border), and the pixel gets the exact area fractions of
/// the two square colours inside that parallelogram. `None` when the pixel does not qualify, or
/// its footprint crosses more than one square boundary along an axis (then it is supersampled).
#[allow(clippy::too_many_arguments)]
pub(crate) fn checker_pixel(
    prims: &[Prepared],
    rays: &Rays,
    ids: &[u32],
    u: u32,
    v: u32,
    w: u32,
    h: u32,
    ambient: f64,
) -> Option<[f32; 3]> {
    checker_pixel_with(prims, ids, u, v, w, h, ambient, |k, uu, vv, face| {
        face_hit(&prims[k], rays, uu, vv, face)
    })
}

/// Local hit point, normal and local ray direction of a face hit.
pub(crate) type FaceHit = (Vector3<f64>, Vector3<f64>, Vector3<f64>);

/// The hit of the centre ray of pixel (uu, vv) on primitive `p`, if it is on face `face`.
#[inline]
pub(crate) fn face_hit(p: &Prepared, rays: &Rays, uu: u32, vv: u32, face: u8) -> Option<FaceHit> {
    let xy = rays.centre(uu, vv)?;
    let d = p.prim_from_cam_rot * Vector3::new(xy[0], xy[1], 1.0);
    let hit = intersect(&p.shape, &p.origin_local, &d, MIN_DEPTH_M)?;
    (hit.face == face).then_some((hit.point_local.coords, hit.normal_local, d))
}

/// [`checker_pixel`] with the centre hits given by `local(primitive, uu, vv, face)`, which must
/// return [`face_hit`]'s value (the fast path looks them up in a cache).
#[allow(clippy::too_many_arguments)]
pub(crate) fn checker_pixel_with(
    prims: &[Prepared],
    ids: &[u32],
    u: u32,
    v: u32,
    w: u32,
    h: u32,
    ambient: f64,
    mut local_of: impl FnMut(usize, u32, u32, u8) -> Option<FaceHit>,
) -> Option<[f32; 3]> {
    let wu = w as usize;
    let id = ids[v as usize * wu + u as usize];
    let k = prim_of_id(id)?;
    let p = &prims[k];
    if p.inv_square == 0.0 {
        return None;
    }
    let face = ((id >> 1) & 7) as u8;
    let axis = planar_axis(&p.shape, face)?;
    for vv in v.saturating_sub(1)..(v + 2).min(h) {
        for uu in u.saturating_sub(1)..(u + 2).min(w) {
            if ids[vv as usize * wu + uu as usize] >> 1 != id >> 1 {
                return None;
            }
        }
    }
    let mut local = |uu: u32, vv: u32| local_of(k, uu, vv, face);
    let (p0, normal, d0) = local(u, v)?;
    let mut grad = |minus: Option<(u32, u32)>, plus: Option<(u32, u32)>| match (minus, plus) {
        (Some(a), Some(b)) => Some((local(b.0, b.1)?.0 - local(a.0, a.1)?.0) * 0.5),
        (Some(a), None) => Some(p0 - local(a.0, a.1)?.0),
        (None, Some(b)) => Some(local(b.0, b.1)?.0 - p0),
        (None, None) => None,
    };
    let gu = grad((u > 0).then(|| (u - 1, v)), (u + 1 < w).then(|| (u + 1, v)))?;
    let gv = grad((v > 0).then(|| (u, v - 1)), (v + 1 < h).then(|| (u, v + 1)))?;
    let (ka, kb) = match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let s = p.inv_square;
    let (cov, parity) = checker_coverage(
        [p0[ka] * s, p0[kb] * s],
        [gu[ka] * s, gu[kb] * s],
        [gv[ka] * s, gv[kb] * s],
    )?;
    let cols = checker_face_colours(p, &normal, &d0, ambient)?;
    let (a, b) = (cols[parity as usize], cols[1 - parity as usize]);
    let cov = cov as f32;
    Some([0, 1, 2].map(|k| cov * a[k] + (1.0 - cov) * b[k]))
}

/// Pixel centres where primitive `k` would be hit if it were alone in the scene.
fn unoccluded_centres(rays: &Rays, camera: &Camera, prims: &[Prepared], k: usize) -> usize {
    let list = [k as u32];
    let mut count = 0;
    for v in 0..camera.height_px {
        for u in 0..camera.width_px {
            if let Some(xy) = rays.centre(u, v) {
                let r = &prims[k].rect;
                if xy[0] >= r[0] && xy[0] <= r[1] && xy[1] >= r[2] && xy[1] <= r[3] {
                    count += usize::from(trace(prims, &list, xy, 0.0, [0.0; 3]).0 != BACKGROUND_ID);
                }
            }
        }
    }
    count
}

#[cfg(test)]
#[path = "render_tests.rs"]
mod tests;
