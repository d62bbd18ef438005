//! D3Q19 lattice Boltzmann fluid for capsim.
//!
//! * [`d3q19`]: the velocity set and weights.
//! * [`geometry`]: fluid mask, per-row fluid spans, wall links with exact q.
//! * [`collision`]: TRT (BGK as a special case) with Guo forcing.
//! * [`kernel`]: the fused stream–collide sweep (AA pattern, in place) and wall passes.
//! * [`fluid`]: the solver state, time step, field statistics and divergence check.
//! * [`forcing`]: the pulsatile body force with an integrated phase.
//!
//! Everything is in lattice units (Δx = Δt = 1, ρ0 = 1); conversions live in
//! `capsim-units`.
#![warn(missing_docs)]
// Kernels index lanes and directions explicitly: the loop shape is what the compiler
// vectorizes (across lanes, never across directions).
#![allow(clippy::needless_range_loop)]

pub mod collision;
pub mod d3q19;
pub mod fluid;
pub mod forcing;
pub mod geometry;
pub mod kernel;
pub mod real;

pub use collision::Collision;
pub use fluid::{
    run_awake, FieldStats, Fluid, FluidConfig, FluidError, FluidState, Overlap, OverlapTimes,
    PlaneSpan, StepTimings,
};
pub use forcing::PulsatileForcing;
pub use geometry::{Geometry, GeometryError, Shape, WallRule};
pub use kernel::SimdLevel;
pub use real::Real;
