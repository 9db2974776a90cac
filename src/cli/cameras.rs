//! `vservo cameras`: the live cameras both backends find.

use anyhow::Result;
use clap::Args;

#[derive(Args)]
pub struct CamerasArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Run `vservo cameras`.
pub fn run(a: CamerasArgs) -> Result<()> {
    let list = vservo_datasets::live::list_cameras();
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&crate::tools::cameras::cameras_json(&list))?
        );
    } else {
        print!("{}", crate::tools::cameras::format_cameras(&list));
    }
    Ok(())
}
