//! The immersed-boundary capsule's hydrodynamic mobility against the resolution: a capsule
//! on the axis of the default scene's tube (a0/R = 0.4, L = 10 a0, periodic), fluid at rest,
//! pushed along the axis by a uniform force F spread over its markers (no body force on the
//! fluid). Once steady, its speed U gives the mobility factor M = 6πµ a0 U / F (1 for a
//! sphere of radius a0 alone in unbounded fluid; the tube walls lower it, the periodic
//! images' mean flow raises it). The same physical problem at every resolution: a
//! resolution-independent M means the capsule's hydrodynamic size is resolved; a drift in M
//! is the size error of the smeared boundary, as an equivalent radius a_h = a0 M∞ / M
//! (d ln M / d ln a ≈ −1 near a0).
//!
//! `cargo run --release -p capsim-capsule --example mobility -- [resolution] [mesh level (0 =
//! automatic)] [threads]`, f64, τ = 1, stiff Skalak membrane (C = 100, S = 0.5), strain of
//! order 1e-3. Prints M every viscous time R²/ν and at the end. Documented in
//! docs/accuracy.md (session 6).
use capsim_ibm::{
    advect_markers, clear_spread, spread, FluidVelocity, IbmParams, Integrator, Scratch,
};
use capsim_lattice::{Fluid, FluidConfig, Geometry};
use capsim_membrane::{
    suggest_level, BendingParams, ElasticParams, Law, Membrane, MembraneParams, Mesh, Vec3,
};

fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("numbers"))
        .collect();
    let res = a.first().copied().unwrap_or(12.0);
    let level_arg = a.get(1).copied().unwrap_or(0.0) as u32;
    let threads = a.get(2).copied().unwrap_or(2.0) as usize;
    let a0 = 0.5 * res;
    let radius = a0 / 0.4;
    let nz = (10.0 * a0).round() as usize;
    let geom = Geometry::tube(radius, [0.0, 0.0], nz).expect("tube");
    let axis = match geom.shape {
        capsim_lattice::Shape::Tube { axis, .. } => axis,
        _ => unreachable!(),
    };
    let tau = 1.0;
    let nu = (tau - 0.5) / 3.0;
    let mut fluid = Fluid::<f64>::new(
        geom.clone(),
        FluidConfig {
            tau,
            threads,
            ..Default::default()
        },
    )
    .expect("fluid");
    fluid.set_equilibrium(|_, _, _| [0.0; 3]);
    fluid.enable_force_field();
    let level = if level_arg == 0 {
        suggest_level(res).expect("level")
    } else {
        level_arg
    };
    // Stiffness number S = Gs (1 + 2C) / (ν h) = 0.5 with h ≈ the mean edge.
    let c = 100.0;
    let mesh = Mesh::icosphere(level, a0).expect("mesh");
    let h = mesh.edge_stats(&mesh.reference).mean;
    let gs = 0.5 * nu * h / (1.0 + 2.0 * c);
    let membrane = Membrane::new(
        mesh,
        MembraneParams {
            elastic: ElasticParams {
                gs,
                law: Law::Skalak { c },
            },
            bending: BendingParams::NONE,
            volume_penalty: 0.0,
        },
    )
    .expect("membrane");
    let mut x = membrane.initial_positions(Vec3::new(axis[0], axis[1], 0.5 * nz as f64));
    let n = x.len();
    // Total force: drag stress F/(4π a0²) times a0 is 1e-3 of Gs.
    let force = 4.0 * std::f64::consts::PI * a0 * gs * 1e-3;
    let ibm = IbmParams::default();
    let mut scratch = Scratch::new(&geom, n, ibm.kernel);
    let mut forces = vec![Vec3::ZERO; n];
    let mut ws = membrane.workspace();
    let t_visc = radius * radius / nu;
    let stokes = 6.0 * std::f64::consts::PI * nu * a0;
    println!(
        "resolution {res}: a0 {a0}, R {radius}, L {nz}, level {level} ({n} markers, edge {h:.2}), \
         tau {tau}, Gs {gs:.3e}, F {force:.3e}, viscous time {t_visc:.0} steps, {} fluid nodes",
        geom.fluid_count
    );
    let centroid = |x: &[Vec3]| membrane.moments(x).centroid.z;
    let mut z_prev = centroid(&x);
    let mut last_m = f64::NAN;
    let every = t_visc.round() as usize;
    let t0 = std::time::Instant::now();
    for k in 1..=8 {
        for _ in 0..every {
            fluid.step([0.0; 3]);
            let src = FluidVelocity::new(&fluid, [0.0; 3]);
            advect_markers(
                &mut x,
                &mut scratch,
                &src,
                &geom,
                &ibm,
                1.0,
                Integrator::Rk4Linear,
            )
            .expect("advect");
            membrane
                .correct_volume(&mut x, &mut ws, true)
                .expect("volume");
            membrane.forces(&mut forces, &x).expect("forces");
            for f in forces.iter_mut() {
                f.z += force / n as f64;
            }
            let field = fluid.force_field_mut().expect("field");
            clear_spread(field, &mut scratch);
            spread(field, &mut scratch, &forces, &x, &geom, &ibm).expect("spread");
        }
        let z = centroid(&x);
        let u = (z - z_prev) / every as f64;
        z_prev = z;
        let m = stokes * u / force;
        let c = membrane.moments(&x).centroid;
        let off = (c.x - axis[0]).hypot(c.y - axis[1]) / radius;
        let area = membrane.area(&x) / (4.0 * std::f64::consts::PI * a0 * a0) - 1.0;
        println!(
            "t = {k} R²/ν: U = {u:.6e}, M = {m:.6}, change {:+.2e}, r/R {off:.2e}, area {area:+.2e}, \
             wall {:.0} s",
            m / last_m - 1.0,
            t0.elapsed().as_secs_f64()
        );
        if (m / last_m - 1.0).abs() < 2e-4 {
            break;
        }
        last_m = m;
    }
}
