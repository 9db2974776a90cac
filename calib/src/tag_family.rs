//! The AprilTag families (names and code counts of the AprilTag 3 library), without the library:
//! a [`crate::Pattern`] names its family, detection and bit images are behind feature `opencv`.

use crate::error::{CalibError, Result};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The tag families of the AprilTag library.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TagFamily {
    /// tag16h5 (30 codes).
    Tag16h5,
    /// tag25h9 (35 codes).
    Tag25h9,
    /// tag36h11 (587 codes), the usual choice.
    Tag36h11,
    /// tagCircle21h7 (38 codes).
    TagCircle21h7,
    /// tagCircle49h12 (65535 codes).
    TagCircle49h12,
    /// tagCustom48h12 (42211 codes).
    TagCustom48h12,
    /// tagStandard41h12 (2115 codes).
    TagStandard41h12,
    /// tagStandard52h13 (48714 codes).
    TagStandard52h13,
}

impl TagFamily {
    /// Every family.
    pub const ALL: [TagFamily; 8] = [
        TagFamily::Tag16h5,
        TagFamily::Tag25h9,
        TagFamily::Tag36h11,
        TagFamily::TagCircle21h7,
        TagFamily::TagCircle49h12,
        TagFamily::TagCustom48h12,
        TagFamily::TagStandard41h12,
        TagFamily::TagStandard52h13,
    ];

    /// The library's name (`tag36h11`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            TagFamily::Tag16h5 => "tag16h5",
            TagFamily::Tag25h9 => "tag25h9",
            TagFamily::Tag36h11 => "tag36h11",
            TagFamily::TagCircle21h7 => "tagCircle21h7",
            TagFamily::TagCircle49h12 => "tagCircle49h12",
            TagFamily::TagCustom48h12 => "tagCustom48h12",
            TagFamily::TagStandard41h12 => "tagStandard41h12",
            TagFamily::TagStandard52h13 => "tagStandard52h13",
        }
    }

    /// Number of codes (valid ids are `0..code_count`).
    pub fn code_count(&self) -> u32 {
        match self {
            TagFamily::Tag16h5 => 30,
            TagFamily::Tag25h9 => 35,
            TagFamily::Tag36h11 => 587,
            TagFamily::TagCircle21h7 => 38,
            TagFamily::TagCircle49h12 => 65535,
            TagFamily::TagCustom48h12 => 42211,
            TagFamily::TagStandard41h12 => 2115,
            TagFamily::TagStandard52h13 => 48714,
        }
    }
}

impl fmt::Display for TagFamily {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TagFamily {
    type Err = CalibError;

    /// The library's names, e.g. `tag36h11`, `tagStandard41h12`.
    fn from_str(s: &str) -> Result<Self> {
        TagFamily::ALL
            .iter()
            .find(|f| f.name() == s)
            .copied()
            .ok_or_else(|| CalibError::InvalidInput {
                what: format!("tag family `{s}`"),
                problem: format!(
                    "unknown (one of {})",
                    TagFamily::ALL.map(|f| f.name()).join(", ")
                ),
            })
    }
}
