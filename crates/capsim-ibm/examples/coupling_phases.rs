//! Per-step times of the coupling calls at capsule diameter d (default 32): tube a0/R = 0.4,
//! L = 10 a0, capsule at r0/R = 0.45, f32 fluid on 2 threads; after each fluid step (which
//! evicts the caches, as in a run) `advect_markers` (RK4 on the linearized field) and
//! `clear_spread` + `spread` on a pool of `threads` (default 1: the work per step, least
//! disturbed by other jobs). Prints min and median (ms) over the steps, and a checksum of the
//! positions (equal checksums: the same trajectory).
//! `cargo run --release -p capsim-ibm --example coupling_phases -- [d] [steps] [threads]`
use capsim_ibm::*;
use capsim_lattice::{Fluid, FluidConfig, Geometry, Shape};
use capsim_membrane::{suggest_level, Mesh, Vec3};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let d: f64 = args.get(1).map_or(32.0, |a| a.parse().unwrap());
    let steps: usize = args.get(2).map_or(200, |a| a.parse().unwrap());
    let a0 = 0.5 * d;
    let r = a0 / 0.4;
    let g = Geometry::tube(r, [0.31, 0.27], (10.0 * a0) as usize).unwrap();
    let Shape::Tube { axis, .. } = g.shape else {
        unreachable!()
    };
    let mesh = Mesh::icosphere(suggest_level(d).unwrap(), a0).unwrap();
    let c = Vec3::new(axis[0] + 0.45 * r, axis[1], 5.0 * a0);
    let mut pos: Vec<Vec3> = mesh.reference.iter().map(|&p| p + c).collect();
    let nm = pos.len();
    let cfg = FluidConfig {
        tau: 0.8,
        threads: 2,
        ..FluidConfig::default()
    };
    let mut fluid: Fluid<f32> = Fluid::new(g.clone(), cfg).unwrap();
    let (ax, ay) = (axis[0], axis[1]);
    fluid.set_equilibrium(move |x, y, _| {
        let rr = ((x as f64 - ax).powi(2) + (y as f64 - ay).powi(2)) / (r * r);
        [0.0, 0.0, 0.02 * (1.0 - rr).max(0.0)]
    });
    fluid.enable_force_field();
    let params = IbmParams::default();
    let mut s = Scratch::new(&g, nm, params.kernel);
    let forces: Vec<Vec3> = pos.iter().map(|p| (*p - c) * -1e-5).collect();
    let ct: usize = args.get(3).map_or(1, |a| a.parse().unwrap());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(ct)
        .build()
        .unwrap();
    let body = [0.0, 0.0, 1e-6];
    let (mut ti, mut ts) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        fluid.step(body);
        pool.install(|| {
            let t0 = Instant::now();
            let src = FluidVelocity::new(&fluid, body);
            advect_markers(
                &mut pos,
                &mut s,
                &src,
                &g,
                &params,
                1.0,
                Integrator::Rk4Linear,
            )
            .unwrap();
            let t1 = Instant::now();
            ti.push((t1 - t0).as_secs_f64() * 1e3);
        });
        let field = fluid.force_field_mut().unwrap();
        pool.install(|| {
            let t1 = Instant::now();
            clear_spread(field, &mut s);
            spread(field, &mut s, &forces, &pos, &g, &params).unwrap();
            ts.push(t1.elapsed().as_secs_f64() * 1e3);
        });
    }
    let stat = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        (v[0], v[v.len() / 2])
    };
    let (imin, imed) = stat(&mut ti);
    let (smin, smed) = stat(&mut ts);
    let sum: f64 = pos.iter().map(|p| p.x + p.y + p.z).sum();
    println!("d {d} markers {nm}: interp+move min {imin:.3} med {imed:.3} | clear+spread min {smin:.3} med {smed:.3} ms  (check {sum:.12e})");
}
