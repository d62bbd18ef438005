//! Validation scene: one capsule in simple shear between two walls sliding in opposite
//! directions (walls normal to x at x = 1/2 and H + 1/2, velocities ∓U along z, periodic in
//! y and z), γ̇ = 2U/H. Neo-Hookean membrane, λ = 1, no bending.
//!
//! Reference: the steady deformation of Ramanujan & Pozrikidis (1998, J. Fluid Mech. 361,
//! 117), digitized in notes §5, with Ca = µ γ̇ a / Gs: Ca 0.075 → D12 0.150, 0.15 → 0.261,
//! 0.6 → 0.500; small-deformation theory D12 = (25/12) Ca for neo-Hookean
//! (Barthès-Biesel & Rallison 1981). IB codes land 0–7 % high (the kernel inflates the
//! capsule); the excess must shrink with resolution.

use crate::{couple_after_fluid_step, CapsuleError, CoupledState};
use capsim_ibm::{IbmParams, Integrator, Scratch};
use capsim_lattice::{Fluid, FluidConfig, Geometry};
use capsim_membrane::{
    suggest_level, BendingParams, ElasticParams, Law, Membrane, MembraneParams, Vec3,
};
use serde::Serialize;

/// One shear run.
#[derive(Debug, Clone, Copy)]
pub struct ShearRun {
    /// Capsule radius a (Δx).
    pub radius: f64,
    /// Channel width H in units of a (fluid nodes H·a).
    pub width_over_a: f64,
    /// Periodic box length in y and z, in units of a.
    pub length_over_a: f64,
    /// Capillary number µ γ̇ a / Gs.
    pub capillary: f64,
    /// Wall speed U (lattice units); γ̇ = 2U/H.
    pub wall_speed: f64,
    /// Relaxation time τ.
    pub tau: f64,
    /// Run length γ̇ t.
    pub end_strain: f64,
    /// The steady D12 is the mean over the last `average_strain` of γ̇ t.
    pub average_strain: f64,
    /// Threads.
    pub threads: usize,
    /// Membrane law (the reference data are for neo-Hookean).
    pub law: Law,
    /// Lattice collision operator (default TRT, Λ = 3/16). Λ moves the steady D12 at a = 8
    /// by several per cent (docs/accuracy.md, "The TRT magic parameter").
    pub collision: capsim_lattice::Collision,
    /// Which fluid velocity moves the markers (default: the new populations').
    pub marker_velocity: crate::MarkerVelocity,
}

impl ShearRun {
    /// The validation setting at capsule radius `radius`: H = 14a (the walls add to D12: at
    /// Ca = 0.15, a = 8, H = 6a gives 0.2896 and 10a 0.2768; at a = 12, 10a gives 0.2753 and
    /// 14a 0.2726, against 0.261 unbounded), periodic 6a, U = 0.03,
    /// τ = 2 (particle Re = γ̇a²/ν ≈ 0.1), γ̇t = 6 averaged over the last 1.
    pub fn validation(radius: f64, capillary: f64) -> Self {
        Self {
            radius,
            width_over_a: 14.0,
            length_over_a: 6.0,
            capillary,
            wall_speed: 0.03,
            tau: 2.0,
            end_strain: 6.0,
            average_strain: 1.0,
            threads: 2,
            law: Law::NeoHookean,
            collision: capsim_lattice::Collision::Trt { magic: 3.0 / 16.0 },
            marker_velocity: crate::MarkerVelocity::PostStream,
        }
    }
}

/// Result of a shear run.
#[derive(Debug, Clone, Serialize)]
pub struct ShearResult {
    /// (γ̇ t, D12, inclination in degrees) every 0.05 of strain (and at the end).
    pub history: Vec<[f64; 3]>,
    /// Steady D12 in the shear plane (mean over the averaging window).
    pub d12: f64,
    /// Inclination of the long axis from the flow direction, degrees.
    pub inclination_deg: f64,
    /// Largest |ΔV|/V0.
    pub max_volume_error: f64,
    /// Particle Reynolds number γ̇ a²/ν.
    pub reynolds: f64,
    /// Steps.
    pub steps: u64,
    /// Membrane nodes.
    pub nodes: usize,
}

/// Run the capsule in shear and measure its steady deformation.
pub fn run_shear(p: &ShearRun) -> Result<ShearResult, CapsuleError> {
    let a = p.radius;
    let width = (p.width_over_a * a).round() as usize;
    let len = (p.length_over_a * a).round() as usize;
    let u = p.wall_speed;
    let geom = Geometry::channel(width, len, len, [0.0, 0.0, -u], [0.0, 0.0, u])?;
    let nu = capsim_units::nu_from_tau(p.tau);
    let h = width as f64;
    let shear_rate = 2.0 * u / h;
    let (x_lo, x_mid) = (0.5, 0.5 + 0.5 * h);
    let mut fluid = Fluid::<f32>::new(
        geom.clone(),
        FluidConfig {
            tau: p.tau,
            threads: p.threads,
            collision: p.collision,
            ..Default::default()
        },
    )?;
    // Start from the linear shear profile u_z = γ̇ (x − x_mid).
    fluid.set_equilibrium(|x, _, _| [0.0, 0.0, shear_rate * (x as f64 - x_mid)]);
    fluid.enable_force_field();
    if p.marker_velocity == crate::MarkerVelocity::Collision {
        fluid.enable_collision_velocity();
    }
    let gs = nu * shear_rate * a / p.capillary;
    let membrane = Membrane::icosphere(
        suggest_level(2.0 * a)?,
        a,
        MembraneParams {
            elastic: ElasticParams { gs, law: p.law },
            bending: BendingParams::NONE,
            volume_penalty: 0.0,
        },
    )?;
    let centre = Vec3::new(x_lo + 0.5 * h, 0.5 * len as f64, 0.5 * len as f64);
    let mut positions = membrane.initial_positions(centre);
    let n = positions.len();
    let mut forces = vec![Vec3::ZERO; n];
    let mut workspace = membrane.workspace();
    let ibm = IbmParams::default();
    let mut scratch = Scratch::new(&geom, n, ibm.kernel);
    let v0 = membrane.moments(&positions).volume;
    let steps = (p.end_strain / shear_rate).round() as u64;
    let avg_from = ((p.end_strain - p.average_strain) / shear_rate).round() as u64;
    let (mut sum_d, mut sum_a, mut count, mut dv_max) = (0.0, 0.0, 0u64, 0.0f64);
    let zero = [0.0; 3];
    let mut times = crate::PhaseTimes::default();
    let mut history = Vec::new();
    let every = ((0.05 / shear_rate).round() as u64).max(1);
    for step in 1..=steps {
        crate::set_velocity_box(&mut fluid, ibm.kernel, &geom, &positions);
        fluid.step(zero);
        let mut state = CoupledState {
            positions: &mut positions,
            forces: &mut forces,
            workspace: &mut workspace,
            scratch: &mut scratch,
            mirror: None,
        };
        couple_after_fluid_step(
            &mut state,
            &mut fluid,
            &membrane,
            &geom,
            &ibm,
            Integrator::Rk4Linear,
            zero,
            None,
            &mut times,
        )?;
        if step.is_multiple_of(every) || step == steps {
            let e = membrane.ellipsoid(&positions)?;
            let s = e.shear(Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 0.0));
            history.push([step as f64 * shear_rate, s.d12, s.inclination.to_degrees()]);
        }
        if step.is_multiple_of(20) || step == steps {
            fluid.check_divergence(zero)?;
            let m = membrane.moments(&positions);
            dv_max = dv_max.max((m.volume / v0 - 1.0).abs());
            if step >= avg_from {
                let e = membrane.ellipsoid(&positions)?;
                // Flow along z, gradient along x.
                let s = e.shear(Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 0.0));
                sum_d += s.d12;
                sum_a += s.inclination.to_degrees();
                count += 1;
            }
        }
    }
    Ok(ShearResult {
        history,
        d12: sum_d / count.max(1) as f64,
        inclination_deg: sum_a / count.max(1) as f64,
        max_volume_error: dv_max,
        reynolds: shear_rate * a * a / nu,
        steps,
        nodes: n,
    })
}
