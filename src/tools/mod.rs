//! The offline and live tools that are not closed loops: camera listing and capture, MCAP
//! information, tracking of recordings, live cameras and image sequences.

pub mod cameras;
pub mod capture;
pub mod mcap_info;
pub mod sequence_csv;
pub mod track_blobs;
pub mod track_line;
pub mod track_live;
pub mod track_mcap;
