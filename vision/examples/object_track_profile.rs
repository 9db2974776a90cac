//! Tracks the two objects of `benches/objects.rs` through its moving sequence `reps` times
//! (after one full measurement), for profilers: `valgrind --tool=callgrind` counts instructions
//! repeatably on a busy machine.
//!
//! `cargo run --release -p vservo-vision --example object_track_profile -- [width height] [reps]`

use vservo_calib::Camera;
use vservo_vision::{ObjectParams, ObjectTrackMode, ObjectTracker, ObjectTrackerParams};

#[path = "../benches/common/objects_scene.rs"]
mod objects_scene;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: u32| args.get(i).map_or(Ok(d), |s| s.parse::<u32>());
    let (w, h, reps) = (arg(1, 640)?, arg(2, 480)?, arg(3, 100)? as usize);
    let camera = Camera::from_hfov(60.0, w, h)?;
    let seq: Vec<_> = (0..8)
        .map(|k| objects_scene::scene_moved(w, h, k).0)
        .collect();
    let order: Vec<usize> = (0..8).chain((1..7).rev()).collect();
    let mut trackers = [ObjectParams::plug(), ObjectParams::socket()]
        .map(|p| ObjectTracker::new(p, ObjectTrackerParams::default()));
    for t in trackers.iter_mut() {
        let t = t.as_mut().map_err(|e| e.to_string())?;
        t.track(&seq[0], &camera)?;
    }
    let mut tracked = 0;
    for step in 1..=reps {
        let f = &seq[order[step % order.len()]];
        for t in trackers.iter_mut() {
            let t = t.as_mut().map_err(|e| e.to_string())?;
            tracked += usize::from(t.track(f, &camera)?.mode == ObjectTrackMode::Tracked);
        }
    }
    println!("{tracked} of {} tracked", 2 * reps);
    Ok(())
}
