//! The error type of the control crate.

use nalgebra::DVector;

/// Everything that can go wrong in `vservo-control`.
///
/// Every variant names the input it is about (`what` or `joint`) and prints as one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// A vector or matrix has the wrong size.
    #[error("{what}: expected size {expected}, found {found}")]
    DimensionMismatch {
        /// The input whose size is wrong (e.g. "joint positions q").
        what: String,
        /// The size that was needed.
        expected: usize,
        /// The size that was given.
        found: usize,
    },
    /// An input or a computed result holds a NaN or an infinity.
    #[error("{what}: not finite")]
    NonFinite {
        /// The input or result that is not finite.
        what: String,
    },
    /// A joint position lies outside its limits.
    #[error("joint {joint}: {value_rad} rad is outside its limits [{lower_rad}, {upper_rad}] rad")]
    OutsideLimits {
        /// Name of the joint.
        joint: String,
        /// The offending position, radians.
        value_rad: f64,
        /// Lower limit, radians.
        lower_rad: f64,
        /// Upper limit, radians.
        upper_rad: f64,
    },
    /// A matrix decomposition failed or a quantity is singular.
    #[error("{what}: singular: {problem}")]
    Singular {
        /// The matrix or quantity.
        what: String,
        /// What went wrong.
        problem: String,
    },
    /// An input has a value that is not allowed (e.g. a negative depth or gain).
    #[error("{what}: {problem}")]
    InvalidInput {
        /// The input.
        what: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A URDF robot description is malformed or has no usable chain ([`crate::urdf`]).
    #[error("{what}: {problem}")]
    Urdf {
        /// The description (e.g. `URDF file "control/urdf/kr210l150.urdf"`).
        what: String,
        /// What is wrong, naming the element (joint, link, attribute) it is about.
        problem: String,
    },
    /// A socket or thread operation of a robot driver failed.
    #[error("{what}: {problem}")]
    Io {
        /// The operation (e.g. "RSI: bind 0.0.0.0:49152").
        what: String,
        /// The operating system's message.
        problem: String,
    },
    /// A message from a controller does not follow its protocol.
    #[error("{what}: malformed: {problem}")]
    Protocol {
        /// The message (e.g. "RSI telegram", "simple_message frame").
        what: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The controller stopped sending (RSI telegrams, MotoROS feedback) or answering.
    #[error("{what}: controller silent for {silent_s:.3} s")]
    ControllerSilent {
        /// The link (e.g. "RSI 127.0.0.1:49152").
        what: String,
        /// How long nothing arrived, seconds.
        silent_s: f64,
    },
    /// The safety layer or the controller stopped the robot; it stays stopped.
    #[error("{what}: stopped: {reason}")]
    Stopped {
        /// The robot or link.
        what: String,
        /// Why it stopped.
        reason: String,
    },
}

/// Result alias of the control crate.
pub type Result<T> = std::result::Result<T, ControlError>;

/// Checks that `v` has `expected` elements, all finite.
pub(crate) fn check_vector(what: &str, v: &DVector<f64>, expected: usize) -> Result<()> {
    if v.len() != expected {
        return Err(ControlError::DimensionMismatch {
            what: what.to_string(),
            expected,
            found: v.len(),
        });
    }
    check_finite(what, v.iter())
}

/// Checks that every value is finite.
pub(crate) fn check_finite<'a>(
    what: &str,
    mut values: impl Iterator<Item = &'a f64>,
) -> Result<()> {
    if values.all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ControlError::NonFinite {
            what: what.to_string(),
        })
    }
}

/// Checks that a scalar is finite and strictly positive.
pub(crate) fn check_positive(what: &str, x: f64) -> Result<()> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(ControlError::InvalidInput {
            what: what.to_string(),
            problem: format!("{x} must be finite and > 0"),
        })
    }
}
