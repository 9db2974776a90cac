//! `vservo info`: the topics of an MCAP recording.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct InfoArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Run `vservo info`.
pub fn run(a: InfoArgs) -> Result<()> {
    let i = crate::tools::mcap_info::info(&a.file)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&crate::tools::mcap_info::info_json(&i))?
        );
    } else {
        print!("{}", crate::tools::mcap_info::format_info(&a.file, &i));
    }
    Ok(())
}
