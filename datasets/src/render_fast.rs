//! The fast path of [`crate::render::render`]: the same algorithm, per pixel the same arithmetic,
//! so the same image and marker truths bit for bit, on several threads.
//!
//! The image is cut into bands of [`BAND_TILE_ROWS`] tile rows. Pass 1 (one sample per pixel
//! centre) runs band by band on a pool of scoped threads; then, band by band again, the edge
//! marks (a pixel is an edge pixel when one of its 8 neighbours has another hit id — the set the
//! reference marks pair by pair) and pass 3 (checker footprints and supersampling) write the
//! pixels of their own band only, reading the hit ids of the whole image. Which thread renders
//! which band does not matter: every pixel is computed by the same function of the same inputs.
//!
//! Work the reference does that the fast path skips, each skip proven not to change a value:
//! uniform tiles are filled row by row without looking up each centre ray (when the ray table
//! says all are valid); a tile whose list is one primitive but that is not uniform (a checker
//! plane crossed by a square line) is split into quarters, each filled when `uniform_tile`
//! proves its centre rays' bounding rectangle uniform; row segments whose 3×3 neighbourhoods
//! hold one id have no edge pixel; a supersampled pixel traces its samples only against the
//! primitives whose rectangle and capsule reach the bounding rectangle of its sample rays (in
//! list order, so the nearest hit and its ties are the same). The sample rays of a distorted
//! camera are generated 16 at a time with their chord iterations in lockstep
//! (`PixelRays::sub_all`: per ray the same operations as `PixelRays::sub`, interleaved).
//!
//! The marker areas are floating-point sums whose rounding depends on their order (`c / n²` is
//! not a dyadic number for odd `n`), so for such `n` the bands record the sample counts of their
//! supersampled pixels and the sums are replayed afterwards on one thread in the reference's
//! raster order. For `n` a power of two every term and partial sum is exact (multiples of
//! `2⁻¹⁰` far below `2⁵³`), so the bands count in integers (pixel centres per primitive, samples
//! per primitive) and the sums are those counts, with no serial pass over the image.
//! The noise stream (one generator, raster order) is drawn and added in chunks on the threads
//! (four samples per generator word at once, `GaussianNoise::add_rounded`),
//! each chunk's generator started at the chunk's word of the stream (see [`noise_at`]).
//! Without blur the chunks are the bands: each band adds its noise right after its pass 3 (its
//! pixels are final then), while they are still in the cache and with no pool of its own, and
//! from integer steps per quantile (`RoundedSteps`: `to_u8(s + n) = clamp(s + k, 0, 255)` for
//! 8-bit `s`, proven away from rounding ties and exhaustively tested; the float sum near them).

use crate::error::Result;
use crate::noise::{GaussianNoise, RoundedSteps};
use crate::post::{blur, post_process};
use crate::ray_table::{tile_counts, Rays, TILE_PX};
use crate::render::{
    check_inputs, marker_truths, prepare, prim_of_id, rgb_f, to_u8, trace, uniform_tile, Prepared,
    RenderOptions, Rendered, TileLists, BACKGROUND_ID,
};
use crate::render::{checker_pixel_with, face_hit, rect_overlaps, FaceHit};
use crate::scene::{FramePoses, Scene};
use image::RgbImage;
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;
use vservo_calib::Camera;

/// Tile rows per band (the unit of work of a thread).
const BAND_TILE_ROWS: u32 = 2;

/// Slots of the checker centre-hit cache of a band.
const HIT_CACHE: usize = 4096;

/// Edge state of a pixel: not an edge, an edge, an edge that was supersampled.
const PLAIN: u8 = 0;
const EDGE: u8 = 1;
const SUPERSAMPLED: u8 = 2;

/// What every band reads.
struct Frame<'a> {
    prims: &'a [Prepared],
    rays: &'a Rays,
    tiles: &'a TileLists,
    w: u32,
    h: u32,
    tiles_x: u32,
    ambient: f64,
    background: [f32; 3],
    bg_u8: [u8; 3],
}

/// Run `work` on every job, on `threads` threads (the calling one included).
fn run_pool<J: Send, F: Fn(J) + Sync>(jobs: Vec<J>, threads: usize, work: F) {
    if threads <= 1 || jobs.len() <= 1 {
        jobs.into_iter().for_each(work);
        return;
    }
    let queue = Mutex::new(jobs);
    let next = || queue.lock().unwrap_or_else(|e| e.into_inner()).pop();
    let drain = || {
        while let Some(j) = next() {
            work(j);
        }
    };
    std::thread::scope(|s| {
        for _ in 1..threads {
            s.spawn(drain);
        }
        drain();
    });
}

/// Pass 1 on the tile rows `ty0..` of one band: `ids` and `pixels` are the band's rows, `touched`
/// its tiles (as the reference's pass 1).
fn pass1(f: &Frame, ty0: u32, ids: &mut [u32], pixels: &mut [u8], touched: &mut [bool]) {
    let wu = f.w as usize;
    let v0 = ty0 * TILE_PX;
    let band_tile_rows = touched.len() / f.tiles_x as usize;
    for ty in ty0..ty0 + band_tile_rows as u32 {
        for tx in 0..f.tiles_x {
            let list = f.tiles.list(tx * TILE_PX, ty * TILE_PX);
            if list.is_empty() {
                continue;
            }
            touched[(ty - ty0) as usize * f.tiles_x as usize + tx as usize] = true;
            let uniform = uniform_tile(f.prims, list, &f.rays.tile_rect(tx, ty), f.ambient)
                .map(|(id, c)| (id, c.map(to_u8)));
            let (u0, u1) = (tx * TILE_PX, ((tx + 1) * TILE_PX).min(f.w));
            if let (Some((id, c)), true) = (uniform, f.rays.tile_all_valid(tx, ty)) {
                // Every centre ray is valid: the whole tile gets the shared hit.
                for v in ty * TILE_PX..((ty + 1) * TILE_PX).min(f.h) {
                    let row = (v - v0) as usize * wu;
                    ids[row + u0 as usize..row + u1 as usize].fill(id);
                    for p in
                        pixels[3 * (row + u0 as usize)..3 * (row + u1 as usize)].chunks_exact_mut(3)
                    {
                        p.copy_from_slice(&c);
                    }
                }
                continue;
            }
            if uniform.is_none() && list.len() == 1 {
                // A lone primitive that is not uniform over the tile (a plane crossed by a
                // square line, or its border): each quarter of the tile whose centre rays'
                // bounding rectangle passes `uniform_tile` gets the shared hit, by the same
                // argument (the rectangle holds every centre ray of the quarter).
                let (v1, h2) = (((ty + 1) * TILE_PX).min(f.h), TILE_PX / 2);
                for (qu, qv) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (su0, sv0) = (u0 + qu * h2, ty * TILE_PX + qv * h2);
                    let (su1, sv1) = ((su0 + h2).min(u1), (sv0 + h2).min(v1));
                    quarter(f, list, (su0, su1, sv0, sv1), v0, ids, pixels);
                }
                continue;
            }
            for v in ty * TILE_PX..((ty + 1) * TILE_PX).min(f.h) {
                for u in tx * TILE_PX..((tx + 1) * TILE_PX).min(f.w) {
                    let i = (v - v0) as usize * wu + u as usize;
                    let (id, c) = match (uniform, f.rays.centre(u, v)) {
                        (Some(uc), Some(_)) => uc,
                        (None, Some(xy)) => {
                            let (id, c) = trace(f.prims, list, xy, f.ambient, f.background);
                            (id, c.map(to_u8))
                        }
                        (_, None) => (BACKGROUND_ID, f.bg_u8),
                    };
                    ids[i] = id;
                    pixels[3 * i..3 * i + 3].copy_from_slice(&c);
                }
            }
        }
    }
}

/// Pass 1 on the pixels `u0..u1 × v0..v1` (`r`) of a tile whose list is the one primitive
/// `list`: filled with the hit shared by the rectangle of their centre rays when
/// [`uniform_tile`] proves one, traced pixel by pixel otherwise. `band_v0`: the band's first row.
fn quarter(
    f: &Frame,
    list: &[u32],
    r: (u32, u32, u32, u32),
    band_v0: u32,
    ids: &mut [u32],
    pixels: &mut [u8],
) {
    let (u0, u1, v0, v1) = r;
    if u0 >= u1 || v0 >= v1 {
        return;
    }
    let wu = f.w as usize;
    let mut bb = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    let mut all_valid = true;
    for v in v0..v1 {
        for u in u0..u1 {
            match f.rays.centre(u, v) {
                Some(p) => {
                    bb = [
                        bb[0].min(p[0]),
                        bb[1].max(p[0]),
                        bb[2].min(p[1]),
                        bb[3].max(p[1]),
                    ];
                }
                None => all_valid = false,
            }
        }
    }
    let uniform = all_valid
        .then(|| uniform_tile(f.prims, list, &bb, f.ambient))
        .flatten()
        .map(|(id, c)| (id, c.map(to_u8)));
    for v in v0..v1 {
        for u in u0..u1 {
            let i = (v - band_v0) as usize * wu + u as usize;
            let (id, c) = match (uniform, f.rays.centre(u, v)) {
                (Some(uc), _) => uc,
                (None, Some(xy)) => {
                    let (id, c) = trace(f.prims, list, xy, f.ambient, f.background);
                    (id, c.map(to_u8))
                }
                (None, None) => (BACKGROUND_ID, f.bg_u8),
            };
            ids[i] = id;
            pixels[3 * i..3 * i + 3].copy_from_slice(&c);
        }
    }
}

/// Edge marks and pass 3 on the rows `v0..v0 + state.len() / w` of one band: `state` and
/// `pixels` are the band's rows, `ids` the whole image. Returns what the band adds to the marker
/// areas (see [`BandAreas`]; `events` only with `keep_events`).
#[allow(clippy::too_many_arguments)]
fn pass3(
    f: &Frame,
    n: u32,
    offsets: &[(f64, f64)],
    active: &[bool],
    ids: &[u32],
    v0: u32,
    state: &mut [u8],
    pixels: &mut [u8],
    keep_events: bool,
) -> BandAreas {
    let (wu, hu) = (f.w as usize, f.h as usize);
    let txu = f.tiles_x as usize;
    let rows = (state.len() / wu) as u32;
    let mut counts = vec![0u32; f.prims.len()];
    let mut areas = BandAreas::new(f.prims.len());
    let mut rays_buf: Vec<Option<[f64; 2]>> = Vec::with_capacity(offsets.len());
    let mut sub_list: Vec<u32> = Vec::new();
    // Centre hits of checker pixels, direct-mapped by pixel (neighbouring pixels share them).
    let mut hits: Vec<(u64, Option<FaceHit>)> = vec![(u64::MAX, None); HIT_CACHE];
    for v in v0..v0 + rows {
        let row = (v / TILE_PX) as usize * txu;
        let (vl, vh) = (v.saturating_sub(1) as usize, (v as usize + 2).min(hu));
        for tx in (0..f.tiles_x).filter(|&tx| active[row + tx as usize]) {
            let (u0, u1) = (tx * TILE_PX, ((tx + 1) * TILE_PX).min(f.w));
            // No pixel of this row segment is an edge when its rows v-1..=v+1, one pixel wider
            // on both sides, hold one id.
            let (sl, sh) = (u0.saturating_sub(1) as usize, (u1 as usize + 1).min(wu));
            let first = ids[v as usize * wu + u0 as usize];
            if (vl..vh).all(|vv| ids[vv * wu + sl..vv * wu + sh].iter().all(|&j| j == first)) {
                continue;
            }
            for u in u0..u1 {
                let (uu, vu) = (u as usize, v as usize);
                let i = vu * wu + uu;
                let li = (v - v0) as usize * wu + uu;
                let id = ids[i];
                let (ul, uh) = (uu.saturating_sub(1), (uu + 2).min(wu));
                let edge =
                    (vl..vh).any(|vv| ids[vv * wu + ul..vv * wu + uh].iter().any(|&j| j != id));
                if !edge {
                    continue;
                }
                state[li] = EDGE;
                if n == 1 {
                    continue;
                }
                let cached = |k: usize, uu: u32, vv: u32, face: u8| {
                    if k >= 1 << 13 {
                        // Outside the key's 13 primitive bits: no caching.
                        return face_hit(&f.prims[k], f.rays, uu, vv, face);
                    }
                    let key = ((vv as u64 * wu as u64 + uu as u64) << 16)
                        | (k as u64) << 3
                        | u64::from(face);
                    let slot = &mut hits[(key >> 16) as usize % HIT_CACHE];
                    if slot.0 != key {
                        *slot = (key, face_hit(&f.prims[k], f.rays, uu, vv, face));
                    }
                    slot.1
                };
                if let Some(c) = checker_pixel_with(f.prims, ids, u, v, f.w, f.h, f.ambient, cached)
                {
                    pixels[3 * li..3 * li + 3].copy_from_slice(&c.map(to_u8));
                    continue;
                }
                state[li] = SUPERSAMPLED;
                // The sample rays first, then the tile's list cut to the primitives whose
                // rectangle and capsule reach the samples' bounding rectangle (in list order:
                // every primitive a sample can hit is kept, so each sample's trace is the same).
                f.rays.pixel(u, v).sub_all(offsets, &mut rays_buf);
                let mut bb = [
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                ];
                for p in rays_buf.iter().flatten() {
                    bb = [
                        bb[0].min(p[0]),
                        bb[1].max(p[0]),
                        bb[2].min(p[1]),
                        bb[3].max(p[1]),
                    ];
                }
                sub_list.clear();
                sub_list.extend(f.tiles.list(u, v).iter().copied().filter(|&k| {
                    let p = &f.prims[k as usize];
                    rect_overlaps(&p.rect, &bb) && p.capsule.as_ref().is_none_or(|c| c.may_hit(&bb))
                }));
                let mut acc = [0.0f32; 3];
                for r in &rays_buf {
                    let (id, c) = match *r {
                        Some(xy) => trace(f.prims, &sub_list, xy, f.ambient, f.background),
                        None => (BACKGROUND_ID, f.background),
                    };
                    for k in 0..3 {
                        acc[k] += c[k];
                    }
                    if let Some(p) = prim_of_id(id) {
                        counts[p] += 1;
                    }
                }
                areas.supersampled[(id >> 4) as usize] += 1;
                for (p, c) in counts.iter_mut().enumerate() {
                    if *c > 0 {
                        if keep_events {
                            areas.events.push((i, p as u32, *c));
                        }
                        areas.samples[p] += u64::from(*c);
                        *c = 0;
                    }
                }
                let s = (1.0 / (n * n) as f64) as f32;
                pixels[3 * li..3 * li + 3].copy_from_slice(&acc.map(|a| to_u8(a * s)));
            }
        }
    }
    // Front centres: the pixels of the band's active tiles (the others are background), by
    // `id >> 4` (the primitive + 1; 0 for the background).
    for v in v0..v0 + rows {
        let row = (v / TILE_PX) as usize * txu;
        for tx in (0..f.tiles_x).filter(|&tx| active[row + tx as usize]) {
            let (u0, u1) = (
                (tx * TILE_PX) as usize,
                ((tx + 1) * TILE_PX).min(f.w) as usize,
            );
            for &id in &ids[v as usize * wu + u0..v as usize * wu + u1] {
                areas.front[(id >> 4) as usize] += 1;
            }
        }
    }
    areas
}

/// What the band of [`pass3`] adds to the marker areas. Indexed by `id >> 4` (primitive + 1, 0
/// the background): `front`, its pixel centres on each primitive; `supersampled`, those of its
/// supersampled pixels. Indexed by primitive: `samples`, the samples of its supersampled pixels
/// on each. `events`: (pixel, primitive, count) of its supersampled pixels, in raster and
/// primitive order, for the replay.
struct BandAreas {
    front: Vec<u64>,
    supersampled: Vec<u64>,
    samples: Vec<u64>,
    events: Vec<(usize, u32, u32)>,
}

impl BandAreas {
    fn new(prims: usize) -> BandAreas {
        BandAreas {
            front: vec![0; prims + 1],
            supersampled: vec![0; prims + 1],
            samples: vec![0; prims],
            events: Vec::new(),
        }
    }
}

/// [`crate::render::render`] on `threads` threads (see the module docs): the same result for
/// every thread count.
pub(crate) fn render_fast(
    scene: &Scene,
    poses: &FramePoses,
    camera: &Camera,
    cam_from_world: &Isometry3<f64>,
    opts: &RenderOptions,
    threads: usize,
) -> Result<Rendered> {
    check_inputs(scene, poses, camera, cam_from_world, opts)?;
    let threads = threads.clamp(1, 64);
    let (w, h) = (camera.width_px, camera.height_px);
    let (wu, hu) = (w as usize, h as usize);
    {
        let prims = prepare(scene, poses, cam_from_world, true)?;
        let rays = Rays::for_camera(camera);
        let tiles = TileLists::build(&rays, camera, &prims);
        let (tiles_x, tiles_y) = tile_counts(camera);
        let (txu, tyu) = (tiles_x as usize, tiles_y as usize);
        let background = rgb_f(scene.background_rgb);
        let f = Frame {
            prims: &prims,
            rays: &rays,
            tiles: &tiles,
            w,
            h,
            tiles_x,
            ambient: scene.ambient,
            background,
            bg_u8: background.map(to_u8),
        };
        let bg_u8 = f.bg_u8;

        // Pass 1, band by band.
        let mut ids = vec![BACKGROUND_ID; wu * hu];
        let mut pixels = vec![bg_u8[0]; 3 * wu * hu];
        if bg_u8[1..] != [bg_u8[0]; 2] {
            pixels
                .chunks_exact_mut(3)
                .for_each(|p| p.copy_from_slice(&bg_u8));
        }
        let mut touched = vec![false; txu * tyu];
        let band_rows = (BAND_TILE_ROWS * TILE_PX) as usize;
        {
            let jobs: Vec<_> = ids
                .chunks_mut(band_rows * wu)
                .zip(pixels.chunks_mut(3 * band_rows * wu))
                .zip(touched.chunks_mut(BAND_TILE_ROWS as usize * txu))
                .enumerate()
                .map(|(b, ((i, p), t))| (b as u32 * BAND_TILE_ROWS, i, p, t))
                .collect();
            run_pool(jobs, threads, |(ty0, i, p, t)| pass1(&f, ty0, i, p, t));
        }

        // Tiles that may hold a non-background or edge pixel (as the reference).
        let active = crate::render::active_tiles(&touched, txu, tyu);

        // Edge marks and pass 3, band by band.
        let n = opts.supersample;
        let inv_n2 = 1.0 / (n * n) as f64;
        let offsets = crate::ray_table::lattice_offsets(n);
        let mut state = vec![PLAIN; wu * hu];
        let bands = hu.div_ceil(band_rows);
        // With `n` a power of two every term of the reference's area sums (1 per pixel, c / n²
        // per supersampled pixel) is a multiple of 2^-10 or coarser (n <= 32) and every partial
        // sum is at most the pixel count, far below 2^43, so each addition is exact: the sums do
        // not depend on their order and equal `full + samples / n²` computed from integer
        // counts. Otherwise the counts are replayed in the reference's order.
        let exact_sums = n.is_power_of_two();
        let areas: Vec<Mutex<Option<BandAreas>>> = (0..bands).map(|_| Mutex::new(None)).collect();
        // Without blur a band's pixels are final after its pass 3: it adds their noise at once,
        // in place.
        let band_noise = opts.noise_sigma_grey > 0.0 && opts.blur_sigma_px == 0.0;
        {
            let jobs: Vec<_> = state
                .chunks_mut(band_rows * wu)
                .zip(pixels.chunks_mut(3 * band_rows * wu))
                .enumerate()
                .collect();
            let steps = band_noise.then(|| RoundedSteps::of(opts.noise_sigma_grey));
            let (ids, active, offsets, areas) = (&ids, &active, &offsets, &areas);
            run_pool(jobs, threads, |(b, (s, p))| {
                let v0 = (b * band_rows) as u32;
                let a = pass3(&f, n, offsets, active, ids, v0, s, p, !exact_sums);
                *areas[b].lock().unwrap_or_else(|e| e.into_inner()) = Some(a);
                if let Some(steps) = &steps {
                    // The band's first sample, 3 w · band_rows · b, is a multiple of 4.
                    noise_at(opts, 3 * band_rows * wu * b).add_rounded_u8(p, steps, to_u8);
                }
            });
        }
        let areas: Vec<BandAreas> = areas
            .into_iter()
            .filter_map(|m| m.into_inner().unwrap_or_else(|e| e.into_inner()))
            .collect();

        // Marker areas: integer counts (exact sums) or replayed in the reference's order.
        let mut visible_area = vec![0.0f64; prims.len()];
        let mut front_centres = vec![0usize; prims.len()];
        for (p, front) in front_centres.iter_mut().enumerate() {
            *front = areas.iter().map(|a| a.front[p + 1] as usize).sum();
        }
        if exact_sums {
            for (p, area) in visible_area.iter_mut().enumerate() {
                let (mut full, mut samples) = (0u64, 0u64);
                for a in &areas {
                    full += a.front[p + 1] - a.supersampled[p + 1];
                    samples += a.samples[p];
                }
                *area = full as f64 + samples as f64 * inv_n2;
            }
        }
        if !exact_sums {
            let mut all = areas.into_iter().flat_map(|a| a.events).peekable();
            for v in 0..h {
                let row = (v / TILE_PX) as usize * txu;
                for tx in (0..tiles_x).filter(|&tx| active[row + tx as usize]) {
                    for u in tx * TILE_PX..((tx + 1) * TILE_PX).min(w) {
                        let i = v as usize * wu + u as usize;
                        let prim = prim_of_id(ids[i]);
                        if state[i] == SUPERSAMPLED {
                            while let Some((_, p, c)) = all.next_if(|e| e.0 == i) {
                                visible_area[p as usize] += c as f64 * inv_n2;
                            }
                        } else if let Some(p) = prim {
                            visible_area[p] += 1.0;
                        }
                    }
                }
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
        let pixels = if band_noise {
            pixels
        } else if opts.noise_sigma_grey > 0.0 {
            // With blur (without, the bands added the noise).
            let mut out = vec![0u8; pixels.len()];
            let mut f: Vec<f32> = pixels.iter().map(|&p| p as f32).collect();
            blur(&mut f, wu, hu, opts.blur_sigma_px);
            add_noise(&f, &mut out, opts, threads);
            out
        } else {
            post_process(pixels, wu, hu, opts)
        };
        let image = RgbImage::from_raw(w, h, pixels).ok_or_else(|| {
            crate::error::DatasetsError::InvalidCamera {
                problem: format!("image size {w}x{h} overflows"),
            }
        })?;
        Ok(Rendered { image, markers })
    }
}

/// The reference's noise stream from its sample `first` (a multiple of 4: the generator starts
/// at its word `first / 4`, two 32-bit words of `set_word_pos` each).
fn noise_at(opts: &RenderOptions, first: usize) -> GaussianNoise<'static> {
    debug_assert!(first.is_multiple_of(4));
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    rng.set_word_pos((first / 4 * 2) as u128);
    GaussianNoise::new(rng, opts.noise_sigma_grey)
}

/// Samples per noise chunk (a multiple of 4: chunks start on a generator word).
const NOISE_CHUNK: usize = 1 << 16;

/// `out[k] = to_u8(src[k] + noise[k])` with the noise stream of the reference (one generator
/// from the seed, four samples per 64-bit word, raster order), in chunks on `threads` threads:
/// chunk `c` starts its own generator at the word of sample `c · NOISE_CHUNK` (`set_word_pos`
/// counts 32-bit words), which continues the stream exactly where the previous chunk stops.
fn add_noise<T: Copy + Into<f32> + Sync>(
    src: &[T],
    out: &mut [u8],
    opts: &RenderOptions,
    threads: usize,
) {
    let jobs: Vec<_> = src
        .chunks(NOISE_CHUNK)
        .zip(out.chunks_mut(NOISE_CHUNK))
        .enumerate()
        .collect();
    run_pool(jobs, threads, |(c, (s, o))| {
        noise_at(opts, c * NOISE_CHUNK).add_rounded(s, o, to_u8)
    });
}

#[cfg(test)]
mod tests {
    use crate::render::{render_reference, render_with_threads, RenderOptions};
    use crate::scene::{FramePoses, Material, Primitive, Scene, Shape};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use vservo_calib::{Camera, Distortion};

    fn random_shape(rng: &mut ChaCha8Rng) -> Shape {
        match rng.gen_range(0..6) {
            0 => Shape::Sphere {
                radius_m: rng.gen_range(0.02..0.3),
            },
            1 => Shape::Box {
                half_extents_m: [
                    rng.gen_range(0.002..0.3),
                    rng.gen_range(0.01..0.3),
                    rng.gen_range(0.01..0.6),
                ],
            },
            2 => Shape::Cylinder {
                radius_m: rng.gen_range(0.005..0.1),
                half_length_m: rng.gen_range(0.05..1.0),
            },
            3 => Shape::Disc {
                radius_m: rng.gen_range(0.005..0.3),
            },
            4 => Shape::Plane {
                half_width_m: Some(rng.gen_range(0.05..0.8)),
                half_height_m: Some(rng.gen_range(0.05..0.8)),
            },
            _ => Shape::Plane {
                half_width_m: None,
                half_height_m: rng.gen_bool(0.5).then(|| rng.gen_range(0.2..2.0)),
            },
        }
    }

    fn random_material(rng: &mut ChaCha8Rng) -> Material {
        match rng.gen_range(0..3) {
            0 => Material::Checker {
                rgb_a: [rng.gen(), rng.gen(), rng.gen()],
                rgb_b: [rng.gen(), rng.gen(), rng.gen()],
                square_m: rng.gen_range(0.01..0.2),
            },
            1 => Material::Flat {
                rgb: [rng.gen(), rng.gen(), rng.gen()],
            },
            _ => Material::Lambert {
                rgb: [rng.gen(), rng.gen(), rng.gen()],
            },
        }
    }

    /// A random scene: 1..12 primitives of every shape and material (markers among them), some
    /// close to or partly behind the camera, on a world frame and a moving frame.
    fn random_scene(rng: &mut ChaCha8Rng) -> (Scene, FramePoses) {
        let n = rng.gen_range(1..13);
        let primitives = (0..n)
            .map(|i| Primitive {
                name: format!("p{i}"),
                frame: if i % 3 == 1 { "tool" } else { "world" }.into(),
                frame_from_primitive: Isometry3::from_parts(
                    Translation3::new(
                        rng.gen_range(-0.6..0.6),
                        rng.gen_range(-0.5..0.5),
                        rng.gen_range(-0.2..2.5),
                    ),
                    UnitQuaternion::from_scaled_axis(Vector3::new(
                        rng.gen_range(-3.0..3.0),
                        rng.gen_range(-3.0..3.0),
                        rng.gen_range(-3.0..3.0),
                    )),
                ),
                shape: random_shape(rng),
                material: random_material(rng),
                is_marker: rng.gen_bool(0.4),
            })
            .collect();
        let mut poses = FramePoses::new();
        poses.insert(
            "tool".into(),
            Isometry3::new(
                Vector3::new(
                    rng.gen_range(-0.2..0.2),
                    rng.gen_range(-0.2..0.2),
                    rng.gen_range(0.0..0.8),
                ),
                Vector3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 0.0),
            ),
        );
        let scene = Scene {
            primitives,
            ambient: rng.gen_range(0.0..0.6),
            background_rgb: [rng.gen(), rng.gen(), rng.gen()],
            light_dir_world: [
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(0.2..1.0),
            ],
        };
        (scene, poses)
    }

    /// Exactness claim of the fast path: on 120 random scenes (random primitives of every shape
    /// and material, markers, random poses, distortion-free and distorted cameras of sizes that
    /// are and are not multiples of the tile and band heights, supersample 1..=5, noise and blur
    /// on and off) and on the pre-align bench scene, the image and the marker truths (`Rendered`,
    /// compared with `==`: every pixel and every f64 of the truths) equal the reference's bit for
    /// bit, on 1, 2, 3 and 5 threads.
    #[test]
    fn fast_path_equals_the_reference_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(1919);
        let mut supersampled = 0;
        for k in 0..120 {
            let (w, h) = [(160, 120), (97, 61), (203, 150), (64, 200)][k % 4];
            let mut camera = Camera::from_hfov(rng.gen_range(40.0..90.0), w, h).unwrap();
            if k % 3 == 1 {
                camera.distortion = Distortion {
                    k1: rng.gen_range(-0.3..0.1),
                    k2: rng.gen_range(-0.02..0.08),
                    p1: rng.gen_range(-0.002..0.002),
                    p2: rng.gen_range(-0.002..0.002),
                    k3: 0.0,
                };
            }
            let (scene, poses) = random_scene(&mut rng);
            let cam_from_world = Isometry3::from_parts(
                Translation3::new(
                    rng.gen_range(-0.1..0.1),
                    rng.gen_range(-0.1..0.1),
                    rng.gen_range(-0.1..0.3),
                ),
                UnitQuaternion::from_scaled_axis(Vector3::new(
                    rng.gen_range(-0.3..0.3),
                    rng.gen_range(-0.3..0.3),
                    rng.gen_range(-0.3..0.3),
                )),
            );
            let opts = RenderOptions {
                supersample: 1 + (k as u32 / 4) % 5,
                noise_sigma_grey: if k % 2 == 0 {
                    rng.gen_range(0.5..3.0)
                } else {
                    0.0
                },
                blur_sigma_px: if k % 5 == 3 {
                    rng.gen_range(0.3..1.5)
                } else {
                    0.0
                },
                seed: k as u64,
            };
            let want = render_reference(&scene, &poses, &camera, &cam_from_world, &opts).unwrap();
            supersampled += usize::from(opts.supersample > 1);
            for threads in [1, 2, 3, 5] {
                let got =
                    render_with_threads(&scene, &poses, &camera, &cam_from_world, &opts, threads)
                        .unwrap();
                assert!(
                    got == want,
                    "scene {k}, {threads} threads: {scene:?} {opts:?} {camera:?}"
                );
            }
        }
        assert!(supersampled >= 90);
        // The pre-align bench scene (VGA, distorted head camera, supersample 4, noise 1).
        #[derive(serde::Deserialize)]
        struct Cam {
            hfov_deg: f64,
            width_px: u32,
            height_px: u32,
            distortion: Distortion,
        }
        #[derive(serde::Deserialize)]
        struct Fixture {
            camera: Cam,
            cam_from_world: Isometry3<f64>,
            render: RenderOptions,
            scene: Scene,
            poses: FramePoses,
        }
        let f: Fixture =
            serde_json::from_str(include_str!("../benches/pre_align_scene.json")).unwrap();
        let cam = Camera::from_hfov(f.camera.hfov_deg, f.camera.width_px, f.camera.height_px)
            .unwrap()
            .with_distortion(f.camera.distortion);
        let want = render_reference(&f.scene, &f.poses, &cam, &f.cam_from_world, &f.render);
        for threads in [1, 2] {
            let got = render_with_threads(
                &f.scene,
                &f.poses,
                &cam,
                &f.cam_from_world,
                &f.render,
                threads,
            );
            assert!(
                got.unwrap() == *want.as_ref().unwrap(),
                "pre-align, {threads} threads"
            );
        }
        assert!(want.unwrap().markers.iter().all(|m| m.in_image));
    }
}
