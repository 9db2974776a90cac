//! `vservo replay`: a recorded run fed back through the same vision and control.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct ReplayArgs {
    /// A run recording (run.mcap of `vservo demo pre-align`).
    pub file: PathBuf,
    #[command(flatten)]
    pub live: super::common::LiveArgs,
}

/// Run `vservo replay`.
pub fn run(a: ReplayArgs) -> Result<()> {
    let live = a.live.start()?;
    let r = crate::tasks::pre_align::replay::replay_live(&a.file, true, live.as_ref())?;
    super::common::finish_live(live)?;
    if !r.setup_frames_identical {
        println!(
            "note: the frames rendered at set-up differ from the recorded ones (lossy frames?)"
        );
    }
    match &r.first_difference {
        None => {
            println!(
                "identical: {} steps, {} joint velocities compared bit for bit",
                r.steps, r.values_compared
            );
            Ok(())
        }
        Some(d) => {
            println!("first difference: {d}");
            std::process::exit(2);
        }
    }
}
