//! What every closed loop shares and no task owns: the one run summary, the seeded trials
//! runner, the run folder, the MCAP recorder core, generic plots, statistics. It imports no
//! task module (a test checks the `use` lines).

pub mod episode;
pub mod live;
pub mod plots;
pub mod pose_row;
pub mod recorder;
pub mod run_folder;
pub mod sampling;
pub mod seam;
pub mod stats;
pub mod summary;
pub mod trials;

/// The name of a scenario in the papers' printed forms (`paper_exact` of each task): `name`
/// with the suffix `-paper`, added once.
pub fn paper_name(name: &mut String) {
    if !name.ends_with("-paper") {
        name.push_str("-paper");
    }
}
