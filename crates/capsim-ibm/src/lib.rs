//! # capsim-ibm
//!
//! Immersed-boundary coupling of the capsule membrane ([`capsim_membrane`]) with the D3Q19
//! fluid ([`capsim_lattice`]) for capsim (Takeishi & Rosti; Peskin 2002, Acta Numerica 11,
//! 479). Everything is in lattice units (Δx = Δt = ρ0 = 1): positions in Δx, velocities in
//! Δx/Δt, marker forces in lattice force units, force densities in force/Δx³.
//!
//! * [`kernel`]: the discrete delta kernels (Peskin 4-point, Roma 3-point, linear hat).
//! * [`interpolate()`]: U(X_k) = Σ_x u(x) δ_h(x − X_k), each node velocity evaluated once.
//! * [`spread()`]: f(x) = Σ_k F_k δ_h(x − X_k) into the fluid's force field, renormalized over
//!   fluid nodes near walls so that Σ_x f = Σ_k F_k exactly.
//! * [`advect_markers`]: X ← X + ∫U dt with explicit Euler or RK4 on the frozen field;
//!   [`prepare_advection`] + [`advect_prepared`] split it into "read the fluid" and "move
//!   from the cache" for a driver that overlaps the second half with the fluid sweep
//!   (`capsim-capsule`'s split step; [`support_planes`] says which planes the first reads).
//! * [`markers_outside`]: markers that left the fluid (divergence detection).
//! * [`indicator`]: the inside/outside field α of the closed membrane and the local
//!   relaxation rate of a viscosity contrast λ ≠ 1.
//!
//! # Step order (one lattice time step n → n + 1)
//! A driver composes the functions of this crate in this order:
//!
//! 1. **Fluid**: `fluid.step(g(t_n))` — collide and stream with the uniform body force and the
//!    force field holding the membrane force spread at the end of the previous step
//!    (computed at X^n). The Guo forcing uses the same force in the velocity moment.
//! 2. **Interpolate** and 3. **move**: [`advect_markers`] interpolates U at the markers X^n
//!    and moves them X^n → X^{n+1} (Euler, or RK4 on the frozen field). The fluid velocity
//!    is either the velocity moment of the new populations with the same force field
//!    ([`FluidVelocity`], 19 loads per node; the default of `capsim-capsule`) or the one the
//!    step's collision used, u^n = (Σ c_i f_i^n + F^n/2)/ρ^n, which the sweep stores for the
//!    capsule's box ([`CollisionVelocity`], three loads per node). [`interpolate()`] is the
//!    bare interpolation.
//! 4. **Membrane force**: `membrane.forces(&mut F, &X^{n+1})` (elastic + bending + volume).
//!    Optionally `membrane.correct_volume`.
//! 5. **Spread**: [`clear_spread`] zeroes the nodes written at the previous step, then
//!    [`spread()`] adds f = Σ F_k δ_h(x − X_k^{n+1}) into the fluid's force field, which the next
//!    fluid step (1) uses. Because the uniform body force is separate, nothing else is lost.
//! 6. **Indicator** (only when λ ≠ 1): [`indicator::update_indicator`] from X^{n+1} and
//!    [`indicator::write_relaxation`] into the fluid's relaxation field (every step or every
//!    few steps). A λ = 1 scene skips this step and never enables the relaxation field.
//!
//! The velocity used to move the markers at step n is thus the fluid velocity at t_n (the
//! collision's) or t_{n+1} (the new populations'), computed with the force of X^n: the
//! standard explicit IB–LBM coupling (Krüger et al. 2011, Comput. Math. Appl. 61, 3485),
//! first order in the coupling whatever the marker integrator; the two differ by one
//! lattice step in time (docs/accuracy.md, "Which velocity moves the markers").
//!
//! # Near walls
//! See `docs/coupling.md` (with measurements): interpolation lets solid nodes carry the wall
//! velocity (default, [`WallTreatment::WallVelocity`]) or renormalizes; spreading always
//! renormalizes over the fluid nodes, so no momentum goes into the wall.
#![warn(missing_docs)]
// Stencil loops index three weight arrays by the same counters.
#![allow(clippy::needless_range_loop)]

pub mod advect;
mod cache;
pub mod error;
mod frame;
pub mod indicator;
pub mod interpolate;
pub mod kernel;
mod moments;
pub mod scratch;
pub mod spread;
pub mod stencil;
pub mod wall;

pub use advect::{advect_markers, advect_prepared, prepare_advection, Integrator};
pub use error::IbmError;
pub use frame::{support_planes, support_range};
pub use interpolate::{
    interpolate, interpolate_with_gradient, CollisionVelocity, FieldVelocity, FluidVelocity,
    IbmParams, InterpolationReport, MirrorVelocity, NodeRun, SyncVelocity, VelocitySource,
    WallTreatment,
};
pub use kernel::Kernel;
pub use scratch::Scratch;
pub use spread::{adopt_spread, clear_spread, field_total, spread, SpreadReport};
pub use stencil::Stencil;
pub use wall::{markers_outside, wall_distance, OutsideReport};
