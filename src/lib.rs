//! # vservo
//!
//! Perception-first visual servoing: cameras see the parts a robot holds, and the robot is
//! steered by what the images show. This root package wires the crates together:
//! frame sources ([`vservo_datasets`]) → feature extraction ([`vservo_vision`]) → control laws
//! and robots ([`vservo_control`]), all on the camera models of [`vservo_calib`]. It owns the
//! scenario files, the closed loops, the run folders (CSV, JSON, plots) and the CLI.

pub mod calib_cli;
pub mod cameras;
pub mod capture;
pub mod demo;
pub mod detect_tags;
pub mod full_task;
pub mod full_task_trials;
pub mod mcap_info;
pub mod peg_in_hole;
pub mod plots;
pub mod pre_align;
pub mod record;
pub mod replay;
pub mod run;
pub mod run_folder;
pub mod scenario;
pub mod sequence_csv;
pub mod track_blobs;
pub mod track_line;
pub mod track_live;
pub mod track_mcap;
