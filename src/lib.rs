//! # vservo
//!
//! Perception-first visual servoing: cameras see the parts a robot holds, and the robot is
//! steered by what the images show. This root package wires the crates together:
//! frame sources ([`vservo_datasets`]) → feature extraction ([`vservo_vision`]) → control laws
//! and robots ([`vservo_control`]), all on the camera models of [`vservo_calib`]. It owns the
//! scenario files, the closed loops, the run folders (CSV, JSON, plots) and the CLI.

pub mod cell;
pub mod cli;
pub mod runtime;
pub mod servo;
pub mod tasks;
pub mod tools;
