//! Diagnostics of step 1 (pre-alignment) of the plug-socket Monte-Carlo trials: runs only the
//! pre-alignment loop of trial `seed` (as `full_task_trials::run_trial` builds it), prints the
//! waypoint progress every `every` steps and saves head-camera frames to `png_dir` at the listed
//! steps.
//!
//! `cargo run --release --example step1_diag -- <seed> [every] [png_dir] [steps,...]`

use anyhow::Result;
use vservo::tasks::full_task::trials::{trial_scenario, RobustnessSpec};
use vservo::tasks::full_task::FullTaskScenario;
use vservo::tasks::pre_align::PreAlignLoop;
use vservo_control::Robot;
use vservo_vision::FrameImage;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).map_or(Ok(1), |s| s.parse())?;
    let every: usize = args.get(2).map_or(Ok(100), |s| s.parse())?;
    let png_dir = args.get(3).cloned();
    let shots: Vec<usize> = args
        .get(4)
        .map(|s| s.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_default();
    let sc = trial_scenario(&FullTaskScenario::plug_socket(), &RobustnessSpec::default());
    let s1 = sc.step1.clone();
    let mut lp = PreAlignLoop::new(s1.clone(), seed)?;
    for (i, a) in lp.ctl.arms.iter().enumerate() {
        let (p, r) = lp.world.pose_error(i)?;
        println!(
            "start {}: pos {p:.1?} mm rot {r:.1?} deg stopped {:?}",
            a.side.name(),
            a.stopped
        );
    }
    let save = |lp: &PreAlignLoop, step: usize| -> Result<()> {
        if let Some(d) = &png_dir {
            let f = lp.world.render_at(&lp.joint_positions()?, step as u64)?;
            if let FrameImage::Rgb(img) = &f.image {
                img.save(format!("{d}/seed{seed}_step{step:05}.png"))?;
            }
        }
        Ok(())
    };
    save(&lp, 0)?;
    loop {
        let frame = lp.next_frame()?;
        let step = lp.step_count();
        let rec = lp.step_on_frame(frame.as_ref())?;
        if shots.contains(&step) {
            save(&lp, step)?;
        }
        if step % every == 0 || lp.converged() || lp.ctl.arms.iter().any(|a| a.stopped.is_some()) {
            let wp = rec.waypoint.unwrap_or(0);
            let mut line = format!("t {:6.2} step {step:5} wp {wp:2}", rec.t_s);
            for (a, r) in lp.ctl.arms.iter().zip(&rec.arms) {
                let qd = r.qdot_rad_s.iter().map(|x| x * x).sum::<f64>().sqrt();
                line += &format!(
                    " | {} tgt {:7.2} fin {:7.2} lim {:5.2} |qd| {:6.3} brd {:5.1}",
                    a.side.name(),
                    r.target_max_error_px,
                    r.max_error_px,
                    r.limit_margin_rad,
                    qd,
                    r.border_margin_px
                );
            }
            println!("{line}");
            for (a, robot) in lp.ctl.arms.iter().zip(&lp.world.robots) {
                let q = robot.joint_positions()?;
                let ch = robot.chain();
                let worst = (0..7)
                    .map(|j| {
                        (
                            j,
                            (q[j] - ch.joints[j].lower_rad).min(ch.joints[j].upper_rad - q[j]),
                        )
                    })
                    .fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
                if worst.1 < 0.05 {
                    let j = worst.0;
                    println!(
                        "   {} joint {j} q {:.3} in [{:.3}, {:.3}] taught {:.3} q {:.2?}",
                        a.side.name(),
                        q[j],
                        ch.joints[j].lower_rad,
                        ch.joints[j].upper_rad,
                        a.taught_q[j],
                        q.as_slice()
                    );
                }
            }
        }
        if lp.converged() {
            println!("converged at step {}", lp.step_count());
            break;
        }
        if let Some(a) = lp.ctl.arms.iter().find(|a| a.stopped.is_some()) {
            println!("stopped: {:?}", a.stopped);
            save(&lp, step)?;
            break;
        }
        if lp.step_count() >= s1.control.max_steps {
            println!("budget exhausted");
            save(&lp, step)?;
            break;
        }
    }
    for (i, a) in lp.ctl.arms.iter().enumerate() {
        let (p, r) = lp.world.pose_error(i)?;
        println!("end {}: pos {p:.1?} mm rot {r:.1?} deg", a.side.name());
    }
    Ok(())
}
