//! The outcome of a measurement in one frame: found, or lost with a reason.

use serde::{Deserialize, Serialize};
use std::fmt;

use crate::blob::PixelRect;

/// What a detector or tracker reports for one feature in one frame.
///
/// A lost feature is reported as [`Tracked::Lost`] with the reason, never as a guess.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Tracked<T> {
    /// The feature was measured in this frame.
    Tracked(T),
    /// The feature could not be measured in this frame.
    Lost {
        /// Why it was not measured.
        reason: LostReason,
    },
}

/// The vocabulary name of the design (`Measurement`): same type as [`Tracked`].
pub type Measurement<T> = Tracked<T>;

impl<T> Tracked<T> {
    /// The measured value, if tracked.
    pub fn tracked(&self) -> Option<&T> {
        match self {
            Tracked::Tracked(t) => Some(t),
            Tracked::Lost { .. } => None,
        }
    }
    /// True when the feature was measured.
    pub fn is_tracked(&self) -> bool {
        matches!(self, Tracked::Tracked(_))
    }
    /// The reason, if lost.
    pub fn lost_reason(&self) -> Option<&LostReason> {
        match self {
            Tracked::Tracked(_) => None,
            Tracked::Lost { reason } => Some(reason),
        }
    }
    /// A lost value with `reason`.
    pub fn lost(reason: LostReason) -> Self {
        Tracked::Lost { reason }
    }
}

/// Why a feature was not measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LostReason {
    /// No candidate at all in the search window (pixels, full-image coordinates).
    NotFound {
        /// The window that was searched.
        window: PixelRect,
    },
    /// The candidate touches the image border, so its centroid would be biased.
    OutOfImage,
    /// The candidate's area is outside the accepted range.
    AreaOutOfRange {
        /// Area of the candidate, pixels.
        area_px: f64,
        /// Smallest accepted area, pixels.
        min: f64,
        /// Largest accepted area, pixels.
        max: f64,
    },
    /// The candidate's bounding box is larger than `max_bbox_px` on one side.
    BboxTooLarge {
        /// Larger side of the bounding box, pixels.
        side_px: u32,
        /// Largest accepted side, pixels.
        max: u32,
    },
    /// The candidate is too elongated (axis ratio from the second moments).
    NotCircular {
        /// Measured circularity in [0, 1].
        circularity: f64,
        /// Smallest accepted circularity.
        min: f64,
    },
    /// The candidate is farther from the prediction than `max_jump_px`.
    TooFar {
        /// Distance to the prediction, pixels.
        jump_px: f64,
        /// Largest accepted distance, pixels.
        max: f64,
    },
    /// The candidate's area changed too much since the last frame.
    AreaChanged {
        /// New area divided by the previous area.
        ratio: f64,
        /// Largest accepted ratio (and smallest: its inverse).
        max_ratio: f64,
    },
    /// Two features collapsed onto the same blob (or two blobs are equally likely).
    Ambiguous {
        /// Index of the other feature involved.
        other: usize,
    },
    /// The soft-membership centroid could not be computed (no contrast against the background).
    NoContrast,
    /// The feature was lost in an earlier frame and has not been re-initialised.
    PreviouslyLost,
    /// Too few moving-edge sites support the line.
    TooFewSites {
        /// Sites that passed.
        found: usize,
        /// The minimum (`MeParams::min_sites`).
        min: usize,
    },
    /// The number of blobs found differs from the number expected.
    CountMismatch {
        /// How many blobs were found.
        found: usize,
        /// How many were expected.
        expected: usize,
    },
    /// The blobs could not be matched to the expected layout unambiguously.
    AmbiguousOrder,
}

impl fmt::Display for LostReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LostReason::NotFound { window } => write!(
                f,
                "no blob in the search window x={} y={} w={} h={} px",
                window.x, window.y, window.w, window.h
            ),
            LostReason::OutOfImage => write!(f, "blob touches the image border"),
            // An unbounded maximum (`f64::MAX`, infinity) is not printed digit by digit.
            LostReason::AreaOutOfRange { area_px, min, max } if *max >= f64::MAX => {
                write!(
                    f,
                    "blob area {area_px} px below the smallest accepted {min} px"
                )
            }
            LostReason::AreaOutOfRange { area_px, min, max } => {
                write!(f, "blob area {area_px} px outside [{min}, {max}] px")
            }
            LostReason::BboxTooLarge { side_px, max } => {
                write!(
                    f,
                    "blob bounding box side {side_px} px larger than {max} px"
                )
            }
            LostReason::NotCircular { circularity, min } => {
                write!(f, "blob circularity {circularity:.3} below {min:.3}")
            }
            LostReason::TooFar { jump_px, max } => {
                write!(
                    f,
                    "nearest blob {jump_px:.2} px from the prediction, more than {max} px"
                )
            }
            LostReason::AreaChanged { ratio, max_ratio } => {
                write!(
                    f,
                    "blob area changed by a factor {ratio:.3}, limit {max_ratio}"
                )
            }
            LostReason::Ambiguous { other } => {
                write!(f, "ambiguous: same blob as feature {other}")
            }
            LostReason::NoContrast => write!(f, "no contrast between blob and background"),
            LostReason::PreviouslyLost => write!(f, "lost earlier and not re-initialised"),
            LostReason::TooFewSites { found, min } => {
                write!(f, "only {found} edge sites support the line, {min} needed")
            }
            LostReason::CountMismatch { found, expected } => {
                write!(f, "found {found} blobs, expected {expected}")
            }
            LostReason::AmbiguousOrder => write!(f, "blob order against the layout is ambiguous"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_is_one_line_and_names_values() {
        let r = LostReason::AreaOutOfRange {
            area_px: 3.0,
            min: 10.0,
            max: 100.0,
        };
        let s = r.to_string();
        assert!(s.contains('3') && s.contains("10") && !s.contains('\n'));
        let unbounded = LostReason::AreaOutOfRange {
            area_px: 132.0,
            min: 150.0,
            max: f64::MAX,
        }
        .to_string();
        assert_eq!(
            unbounded,
            "blob area 132 px below the smallest accepted 150 px"
        );
        let t: Tracked<u8> = Tracked::lost(LostReason::OutOfImage);
        assert!(!t.is_tracked());
        assert_eq!(t.lost_reason(), Some(&LostReason::OutOfImage));
        assert_eq!(Tracked::Tracked(4u8).tracked(), Some(&4));
    }
}
