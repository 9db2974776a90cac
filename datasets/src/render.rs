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
//! missed, as in any adaptive scheme.
//!
//! Culling: each primitive's local bounding box is projected to a rectangle on the normalised
//! plane (exact for the box hull when all 8 corners are in front of the camera; the whole image
//! otherwise, and for unbounded planes); each 16×16 tile keeps the primitives whose rectangle
//! overlaps its own.
//!
//! Post-processing, in this order on the 8-bit anti-aliased image: separable Gaussian blur
//! (borders replicated), then Gaussian noise per channel from `ChaCha8Rng::seed_from_u64(seed)`
//! in raster order (R, G, B), then rounding and clamping to 8 bits.

use crate::error::{DatasetsError, Result};
use crate::intersect::intersect;
use crate::marker_truth::{marker_geometry, MarkerTruth};
use crate::ray_table::{tile_counts, NormRect, Rays, TILE_PX};
use crate::scene::{isometry_is_finite, FramePoses, Material, Scene, Shape};
use image::RgbImage;
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, MIN_DEPTH_M};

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
struct Prepared {
    shape: Shape,
    /// `prim_from_cam` rotation (applied to camera-frame ray directions).
    prim_from_cam_rot: Matrix3<f64>,
    /// Camera centre in the primitive frame.
    origin_local: Point3<f64>,
    /// Unit direction to the light in the primitive frame.
    light_local: Vector3<f64>,
    material: Material,
    rect: NormRect,
}

/// Rectangle that contains every normalised point.
const FULL_RECT: NormRect = [
    f64::NEG_INFINITY,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::INFINITY,
];

/// Hit id of the background.
const BACKGROUND_ID: u32 = 0;

fn hit_id(prim: usize, face: u8, parity: u8) -> u32 {
    ((prim as u32 + 1) << 4) | (u32::from(face) << 1) | u32::from(parity)
}

fn prim_of_id(id: u32) -> Option<usize> {
    (id != BACKGROUND_ID).then(|| (id >> 4) as usize - 1)
}

fn rect_overlaps(a: &NormRect, b: &NormRect) -> bool {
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

fn prepare(
    scene: &Scene,
    poses: &FramePoses,
    cam_from_world: &Isometry3<f64>,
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
            })
        })
        .collect()
}

fn rgb_f(c: [u8; 3]) -> [f32; 3] {
    [c[0] as f32, c[1] as f32, c[2] as f32]
}

/// Trace the ray `(x, y, 1)` (camera frame) against the listed primitives: hit id and colour.
#[inline]
fn trace(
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
    let p = &prims[i];
    let mut n = hit.normal_local;
    if n.dot(&d) > 0.0 {
        n = -n;
    }
    let lambert = (ambient + (1.0 - ambient) * n.dot(&p.light_local).max(0.0)) as f32;
    let (colour, parity) = match p.material {
        Material::Lambert { rgb } => (rgb_f(rgb).map(|c| c * lambert), 0u8),
        Material::Flat { rgb } => (rgb_f(rgb), 0u8),
        Material::Checker {
            rgb_a,
            rgb_b,
            square_m,
        } => {
            // Drop the coordinate along the face normal of planar faces (it is constant there).
            let skip = match (&p.shape, hit.face) {
                (Shape::Disc { .. } | Shape::Plane { .. }, _) | (Shape::Cylinder { .. }, 1 | 2) => {
                    Some(2)
                }
                (Shape::Box { .. }, f) => Some((f / 2) as usize),
                _ => None,
            };
            let mut cell = 0i64;
            for k in 0..3 {
                if Some(k) != skip {
                    cell += floor_i64(hit.point_local[k] / square_m);
                }
            }
            let parity = cell.rem_euclid(2) as u8;
            let c = if parity == 0 { rgb_a } else { rgb_b };
            (rgb_f(c).map(|c| c * lambert), parity)
        }
    };
    (hit_id(i, hit.face, parity), colour)
}

/// Primitive lists per tile, flattened.
struct TileLists {
    tiles_x: u32,
    offsets: Vec<usize>,
    items: Vec<u32>,
}

impl TileLists {
    fn build(rays: &Rays, camera: &Camera, prims: &[Prepared]) -> TileLists {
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
                        .filter(|(_, p)| rect_overlaps(&p.rect, &tr))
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

    fn list(&self, u: u32, v: u32) -> &[u32] {
        let t = ((v / TILE_PX) * self.tiles_x + u / TILE_PX) as usize;
        &self.items[self.offsets[t]..self.offsets[t + 1]]
    }
}

/// Round to nearest (halves up) and clamp to 8 bits, without a libm call.
#[inline]
fn to_u8(c: f32) -> u8 {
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
pub fn render(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
) -> Result<Rendered> {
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
    let prims = prepare(scene, poses, cam_from_world)?;
    let rays = Rays::for_camera(camera);
    let tiles = TileLists::build(&rays, camera, &prims);
    let (w, h) = (camera.width_px, camera.height_px);
    let (wu, hu) = (w as usize, h as usize);
    let ambient = scene.ambient;
    let background = rgb_f(scene.background_rgb);

    // Pass 1: one sample per pixel centre.
    let mut ids = vec![BACKGROUND_ID; wu * hu];
    let mut pixels = vec![0u8; 3 * wu * hu];
    let (tiles_x, tiles_y) = tile_counts(camera);
    for ty in 0..tiles_y {
        for tx in 0..tiles_x {
            let list = tiles.list(tx * TILE_PX, ty * TILE_PX);
            for v in ty * TILE_PX..((ty + 1) * TILE_PX).min(h) {
                for u in tx * TILE_PX..((tx + 1) * TILE_PX).min(w) {
                    let i = v as usize * wu + u as usize;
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

    // Pass 2: mark pixels whose id differs from an 8-neighbour.
    let mut edge = vec![false; wu * hu];
    for v in 0..hu {
        for u in 0..wu {
            let i = v * wu + u;
            let id = ids[i];
            let mut check = |j: usize| {
                if ids[j] != id {
                    edge[i] = true;
                    edge[j] = true;
                }
            };
            if u + 1 < wu {
                check(i + 1);
            }
            if v + 1 < hu {
                check(i + wu);
                if u + 1 < wu {
                    check(i + wu + 1);
                }
                if u > 0 {
                    check(i + wu - 1);
                }
            }
        }
    }

    // Pass 3: supersample the marked pixels; accumulate marker coverage (pixels²).
    let n = opts.supersample;
    let inv_n2 = 1.0 / (n * n) as f64;
    let offsets: Vec<(f64, f64)> = (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| {
            let nn = (n * n) as f64;
            (
                ((i * n + j) as f64 + 0.5) / nn - 0.5,
                ((j * n + i) as f64 + 0.5) / nn - 0.5,
            )
        })
        .collect();
    let mut visible_area = vec![0.0f64; prims.len()];
    let mut front_centres = vec![0usize; prims.len()];
    let mut counts = vec![0u32; prims.len()];
    for v in 0..h {
        for u in 0..w {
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
            let list = tiles.list(u, v);
            let mut acc = [0.0f32; 3];
            for &(du, dv) in &offsets {
                let (id, c) = match rays.sub(u, v, du, dv) {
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

    // Marker truths.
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
                let alone = unoccluded_centres(&rays, camera, &prims, k);
                if alone == 0 {
                    0.0
                } else {
                    (front_centres[k] as f64 / alone as f64).clamp(0.0, 1.0)
                }
            }
        };
        markers.push(truth);
    }

    // Post-processing.
    if opts.blur_sigma_px > 0.0 || opts.noise_sigma_grey > 0.0 {
        let mut f: Vec<f32> = pixels.iter().map(|&p| p as f32).collect();
        if opts.blur_sigma_px > 0.0 {
            blur(&mut f, wu, hu, opts.blur_sigma_px);
        }
        if opts.noise_sigma_grey > 0.0 {
            let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
            let normal = Normal::new(0.0f64, opts.noise_sigma_grey).map_err(|e| {
                DatasetsError::InvalidOptions {
                    problem: format!("noise_sigma_grey: {e}"),
                }
            })?;
            for x in f.iter_mut() {
                *x += normal.sample(&mut rng) as f32;
            }
        }
        pixels = f.into_iter().map(to_u8).collect();
    }
    let image = RgbImage::from_raw(w, h, pixels).ok_or_else(|| DatasetsError::InvalidCamera {
        problem: format!("image size {w}x{h} overflows"),
    })?;
    Ok(Rendered { image, markers })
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

/// In-place separable Gaussian blur of an interleaved RGB f32 image, borders replicated.
fn blur(img: &mut [f32], w: usize, h: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-radius..=radius)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= sum);
    let mut tmp = vec![0.0f32; img.len()];
    let clampi = |x: isize, n: usize| x.clamp(0, n as isize - 1) as usize;
    for v in 0..h {
        for u in 0..w {
            let mut acc = [0.0f32; 3];
            for (t, &kt) in k.iter().enumerate() {
                let uu = clampi(u as isize + t as isize - radius, w);
                let j = 3 * (v * w + uu);
                for c in 0..3 {
                    acc[c] += kt * img[j + c];
                }
            }
            tmp[3 * (v * w + u)..3 * (v * w + u) + 3].copy_from_slice(&acc);
        }
    }
    for v in 0..h {
        for u in 0..w {
            let mut acc = [0.0f32; 3];
            for (t, &kt) in k.iter().enumerate() {
                let vv = clampi(v as isize + t as isize - radius, h);
                let j = 3 * (vv * w + u);
                for c in 0..3 {
                    acc[c] += kt * tmp[j + c];
                }
            }
            img[3 * (v * w + u)..3 * (v * w + u) + 3].copy_from_slice(&acc);
        }
    }
}
