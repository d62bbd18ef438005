//! Marker update dX/dt = U(X) (no-slip: the membrane moves with the interpolated fluid
//! velocity), lattice units (Δt = 1, so `dt` is normally 1).
//!
//! The fluid field is *frozen* during one marker update: every integrator integrates the
//! autonomous ODE dX/dt = U(X) on the velocity field of the current fluid state, from t to
//! t + dt. RK4 (the paper's choice) then resolves the curvature of the streamlines within
//! one step (error O(dt⁵ |∇u|⁴ |u|) per step) but not the change of the field in time, which
//! the lattice provides only once per step; explicit Euler is first order in both. Because
//! the field is frozen, the four RK4 stages reuse the node-velocity cache: RK4 evaluates at
//! most the nodes of the four stage stencils once (about the same as Euler, since the stages
//! stay within |U|·dt ≪ Δx of each other) and costs ~4× Euler in kernel arithmetic only.
//! [`Integrator::Rk4Linear`] runs the same four stages on the field linearized about each
//! marker, with U and ∇U from a single interpolation: on a curved frozen field it stays
//! within 2e-4 of the Euler–RK4 gap of RK4 (test `rk4_linear_follows_rk4_on_a_curved_frozen_field`)
//! at about the cost of Euler.

use capsim_lattice::Geometry;
use capsim_membrane::Vec3;
use serde::{Deserialize, Serialize};
use std::cell::Cell;

use crate::error::IbmError;
use crate::interpolate::{interpolate_cached, IbmParams, InterpolationReport, VelocitySource};
use crate::scratch::{check_positions, Scratch};

/// Time integrator of the marker positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// X ← X + dt·U(X).
    Euler,
    /// Classical 4th-order Runge–Kutta on the frozen field (the paper's).
    #[default]
    Rk4,
    /// Classical RK4 on the frozen field linearized about each marker,
    /// U(X0 + δ) ≈ U(X0) + (δ·∇)U(X0), with U and ∇U from one interpolation (kernel
    /// derivatives): k1 = U, k2 = U + J k1 dt/2, k3 = U + J k2 dt/2, k4 = U + J k3 dt.
    /// The stages of [`Integrator::Rk4`] lie within |U| dt ≈ 0.01–0.05 Δx of X0, so the
    /// linearization changes a step by O(|U|² dt³ |∇²U|), far below RK4's own difference
    /// from Euler; it costs one interpolation instead of four (docs/coupling.md).
    Rk4Linear,
}

impl Integrator {
    /// Whether one step reads the fluid only at the start positions (Euler, RK4 on the
    /// linearized field), so that [`prepare_advection`] can evaluate everything it needs
    /// before the markers move. [`Integrator::Rk4`] reads it at every stage.
    pub fn reads_fluid_once(self) -> bool {
        !matches!(self, Integrator::Rk4)
    }
}

/// Moves every marker by one step of `dt` with `integrator`, interpolating U from `source`
/// with the kernel and wall treatment of `params`. Returns the report of the interpolation at
/// the start position (stage 1) with `nodes_evaluated` summed over all stages.
/// Allocation-free once `scratch` has been built for this number of markers.
pub fn advect_markers<S: VelocitySource>(
    positions: &mut [Vec3],
    scratch: &mut Scratch,
    source: &S,
    geom: &Geometry,
    params: &IbmParams,
    dt: f64,
    integrator: Integrator,
) -> Result<InterpolationReport, IbmError> {
    check_dt(dt)?;
    start_step(positions, scratch, geom)?;
    Ok(integrate(
        positions, scratch, source, geom, params, dt, integrator,
    ))
}

/// The first half of [`advect_markers`] for an integrator that
/// [reads the fluid once](Integrator::reads_fluid_once): evaluates the fluid velocity of every
/// node of the markers' support into the scratch's cache. [`advect_prepared`] then moves the
/// markers without reading the fluid, so the fluid may be changing meanwhile (the split
/// step of the coupling, which sweeps the planes away from the capsule at the same time).
/// Returns the number of node velocities evaluated.
pub fn prepare_advection<S: VelocitySource>(
    positions: &[Vec3],
    scratch: &mut Scratch,
    source: &S,
    geom: &Geometry,
    params: &IbmParams,
) -> Result<usize, IbmError> {
    start_step(positions, scratch, geom)?;
    Ok(scratch.cache.prepare(source, positions, geom, params))
}

/// The second half: moves the markers (the same `positions` that [`prepare_advection`] was
/// given) from the cache alone, with the same values as [`advect_markers`] on the fluid that
/// was prepared. Errors if the integrator reads the fluid at every stage, or if a support node
/// is missing from the cache (the positions changed in between).
pub fn advect_prepared(
    positions: &mut [Vec3],
    scratch: &mut Scratch,
    geom: &Geometry,
    params: &IbmParams,
    dt: f64,
    integrator: Integrator,
) -> Result<InterpolationReport, IbmError> {
    check_dt(dt)?;
    if !integrator.reads_fluid_once() {
        return Err(IbmError::NotPrepared {
            what: "the rk4 integrator reads the fluid at every stage; use euler or rk4-linear, \
                   or advect_markers",
        });
    }
    check_positions(positions)?;
    let source = CachedOnly {
        asked: Cell::new(false),
    };
    let report = integrate(positions, scratch, &source, geom, params, dt, integrator);
    if source.asked.get() {
        return Err(IbmError::NotPrepared {
            what: "a support node was not in the prepared cache: the positions changed \
                   between prepare_advection and advect_prepared",
        });
    }
    Ok(report)
}

/// A source for a cache that holds every node asked for: it is never read; if it is, it
/// remembers that (and returns zero velocities, which the caller then discards).
struct CachedOnly {
    asked: Cell<bool>,
}

impl VelocitySource for CachedOnly {
    fn velocity(&self, _: usize) -> [f64; 3] {
        self.asked.set(true);
        [0.0; 3]
    }
}

fn check_dt(dt: f64) -> Result<(), IbmError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(IbmError::OutOfRange {
            name: "dt",
            value: dt,
            range: "(0, inf) lattice time steps",
        });
    }
    Ok(())
}

/// Checks, buffers for this marker count, and a new cache generation (the fluid moved on).
fn start_step(positions: &[Vec3], scratch: &mut Scratch, geom: &Geometry) -> Result<(), IbmError> {
    scratch.check(geom)?;
    check_positions(positions)?;
    scratch.ensure_markers(positions.len());
    scratch.new_generation();
    Ok(())
}

/// One step of `integrator` from the cache of this generation, reading `source` for the
/// nodes not yet in it.
fn integrate<S: VelocitySource>(
    positions: &mut [Vec3],
    scratch: &mut Scratch,
    source: &S,
    geom: &Geometry,
    params: &IbmParams,
    dt: f64,
    integrator: Integrator,
) -> InterpolationReport {
    let mut stages = std::mem::take(&mut scratch.stages);
    let mut probe = std::mem::take(&mut scratch.probe);
    let report = match integrator {
        Integrator::Euler => {
            let report =
                interpolate_cached(&mut stages[0], scratch, source, positions, geom, params);
            for (x, u) in positions.iter_mut().zip(&stages[0]) {
                *x += *u * dt;
            }
            report
        }
        Integrator::Rk4 => {
            let mut report =
                interpolate_cached(&mut stages[0], scratch, source, positions, geom, params);
            for (s, c) in [(1usize, 0.5), (2, 0.5), (3, 1.0)] {
                for ((q, &x), &k) in probe.iter_mut().zip(positions.iter()).zip(&stages[s - 1]) {
                    *q = x + k * (c * dt);
                }
                let r = interpolate_cached(&mut stages[s], scratch, source, &probe, geom, params);
                report.nodes_evaluated += r.nodes_evaluated;
            }
            let h = dt / 6.0;
            for (k, x) in positions.iter_mut().enumerate() {
                let inc = stages[0][k] + (stages[1][k] + stages[2][k]) * 2.0 + stages[3][k];
                *x += inc * h;
            }
            report
        }
        Integrator::Rk4Linear => {
            let mut grads = std::mem::take(&mut scratch.gradients);
            let report = scratch
                .cache
                .interpolate_with_gradient(&mut grads, source, positions, geom, params);
            let h = dt / 6.0;
            for (x, &[u0, gx, gy, gz]) in positions.iter_mut().zip(&grads) {
                // J δ = (δ·∇)U = δx ∂U/∂x + δy ∂U/∂y + δz ∂U/∂z.
                let jac = |d: Vec3| gx * d.x + gy * d.y + gz * d.z;
                let k1 = u0;
                let k2 = u0 + jac(k1 * (0.5 * dt));
                let k3 = u0 + jac(k2 * (0.5 * dt));
                let k4 = u0 + jac(k3 * dt);
                *x += (k1 + (k2 + k3) * 2.0 + k4) * h;
            }
            scratch.gradients = grads;
            report
        }
    };
    scratch.stages = stages;
    scratch.probe = probe;
    report
}
