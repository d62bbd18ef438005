//! Typed errors of the coupling: every variant names the bad value and its allowed range.

use thiserror::Error;

/// Errors of the immersed-boundary coupling.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IbmError {
    /// A buffer has the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    LengthMismatch {
        /// Which buffer.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A marker position is not finite.
    #[error("marker {marker} has a non-finite position ({x}, {y}, {z})")]
    NonFinitePosition {
        /// Marker index.
        marker: usize,
        /// x (Δx).
        x: f64,
        /// y (Δx).
        y: f64,
        /// z (Δx).
        z: f64,
    },
    /// A scalar parameter out of range.
    #[error("{name} = {value} is out of range: allowed {range}")]
    OutOfRange {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// Allowed range in words.
        range: &'static str,
    },
    /// The scratch was built for another lattice or kernel.
    #[error("scratch was built for {expected} box nodes, the geometry has {got}")]
    ScratchMismatch {
        /// Box nodes the scratch was built for.
        expected: usize,
        /// Box nodes of the geometry passed in.
        got: usize,
    },
    /// The interpolation read the collision velocity at a node where the last step did not
    /// store it (outside `Fluid::set_collision_velocity_box` or the planes of
    /// `Fluid::collision_velocity_planes`, or before any step).
    #[error(
        "the markers' kernel support reached nodes outside the box where the fluid stored \
         the collision velocity this step (box x {x:?}, y {y:?}, and the planes the step \
         swept with the force field): a marker moved more than one lattice spacing in one \
         step, which means the run is unstable; lower the lattice velocity or use \
         marker_velocity = \"post-stream\""
    )]
    OutsideVelocityBox {
        /// The box's x range (half-open, lattice nodes).
        x: (usize, usize),
        /// Its y range.
        y: (usize, usize),
    },
    /// A step from a prepared cache that cannot run from it.
    #[error("cannot move the markers from the prepared cache: {what}")]
    NotPrepared {
        /// Why.
        what: &'static str,
    },
}
