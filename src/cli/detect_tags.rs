//! `vservo detect-tags`: AprilTags in image files, one CSV row per tag
//! (`image,id,u0,v0,u1,v1,u2,v2,u3,v3`, corners in the AprilTag library's order —
//! counter-clockwise from the printed tag's bottom-left corner — pixel centres at integer
//! coordinates as everywhere in vservo), detection time per image on stderr. ViSP reports the
//! library's raw corners (pixel centres at +½): subtract ½ from theirs (e.g. ViSP-images'
//! `AprilTag/ground_truth_detection.txt`) before comparing.

use crate::cli::calib::expand_glob;
use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;
use std::time::Instant;
use vservo_calib::opencv::{GrayView, TagDetector, TagFamily};

/// Counts of a `detect-tags` run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DetectTagsStats {
    /// Images read.
    pub images: usize,
    /// Tags found in all of them.
    pub tags: usize,
}

/// Detect the tags of `family` in every image of the glob and write the CSV.
pub fn detect_tags(
    images_glob: &str,
    family: &str,
    decimate: f32,
    min_margin: f32,
    out: &Path,
) -> Result<DetectTagsStats> {
    let family: TagFamily = family.parse()?;
    let files = expand_glob(images_glob)?;
    let mut det = TagDetector::new(family)?;
    det.set_decimate(decimate)?;
    det.set_min_decision_margin(min_margin)?;
    let file =
        std::fs::File::create(out).with_context(|| format!("cannot write {}", out.display()))?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "image,id,u0,v0,u1,v1,u2,v2,u3,v3")?;
    let mut tags = 0;
    for f in &files {
        let img = image::open(f)
            .with_context(|| format!("image {}", f.display()))?
            .to_luma8();
        let view = GrayView::new(img.width(), img.height(), img.as_raw())?;
        let t0 = Instant::now();
        let found = det.detect(&view)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        eprintln!(
            "{}: {} {family} tags in {ms:.1} ms ({}x{}, decimate {decimate})",
            f.display(),
            found.len(),
            img.width(),
            img.height()
        );
        for t in &found {
            let name = f.display().to_string();
            let name = if name.contains([',', '"']) {
                format!("\"{}\"", name.replace('"', "\"\""))
            } else {
                name
            };
            write!(w, "{name},{}", t.id)?;
            for c in &t.corners {
                write!(w, ",{:.4},{:.4}", c.u_px, c.v_px)?;
            }
            writeln!(w)?;
        }
        tags += found.len();
    }
    w.flush()?;
    Ok(DetectTagsStats {
        images: files.len(),
        tags,
    })
}

/// `vservo detect-tags` arguments.
#[derive(clap::Args, Debug)]
pub struct DetectTagsArgs {
    /// Images, a glob (quote it).
    #[arg(long)]
    pub images: String,
    /// tag16h5, tag25h9, tag36h11, tagCircle21h7, tagCircle49h12, tagCustom48h12,
    /// tagStandard41h12 or tagStandard52h13.
    #[arg(long, default_value = "tag36h11")]
    pub family: String,
    /// Quad decimation (1 = full resolution; 2 is faster on big images).
    #[arg(long, default_value_t = 1.0)]
    pub decimate: f32,
    /// Smallest decision margin of a reported tag (0 = everything the library returns).
    #[arg(long, default_value_t = vservo_calib::opencv::apriltag::DEFAULT_MIN_DECISION_MARGIN)]
    pub min_margin: f32,
    /// CSV to write.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// Run `vservo detect-tags`.
pub fn run_cli(a: DetectTagsArgs) -> Result<()> {
    let s = detect_tags(&a.images, &a.family, a.decimate, a.min_margin, &a.out)
        .context("detect-tags")?;
    println!(
        "{} images, {} tags -> {}",
        s.images,
        s.tags,
        a.out.display()
    );
    Ok(())
}
