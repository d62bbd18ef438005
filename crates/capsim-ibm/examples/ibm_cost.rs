//! Cost of the coupling per step at capsule diameters 16 and 32 (tube a0/R = 0.4,
//! L = 10 a0, capsule at r0/R = 0.55, mesh level from `suggest_level`), f32 fluid.
//!
//! `cargo run --release -p capsim-ibm --example ibm_cost [threads...]` (default: 1 2): the
//! coupling runs on a rayon pool of each size in turn; the fluid step always uses 1 thread.

use capsim_ibm::indicator::{update_indicator, write_relaxation, Indicator};
use capsim_ibm::*;
use capsim_lattice::{Fluid, FluidConfig, Geometry, Shape};
use capsim_membrane::{suggest_level, Mesh, Vec3};
use std::time::Instant;

fn main() {
    let threads: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("thread counts"))
        .collect();
    let threads = if threads.is_empty() {
        vec![1, 2]
    } else {
        threads
    };
    for t in threads {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .expect("rayon pool");
        println!("\ncoupling threads: {t}");
        pool.install(table);
    }
}

fn table() {
    println!("| d0 | markers | interpolate µs | per marker ns | Euler µs | RK4 µs | spread+clear µs | per marker ns | indicator µs | relaxation µs | fluid step ms |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for d in [16.0, 32.0] {
        let a0 = 0.5 * d;
        let r = a0 / 0.4;
        let g = Geometry::tube(r, [0.31, 0.27], (10.0 * a0) as usize).unwrap();
        let Shape::Tube { axis, .. } = g.shape else {
            unreachable!()
        };
        let mesh = Mesh::icosphere(suggest_level(d).unwrap(), a0).unwrap();
        let c = Vec3::new(axis[0] + 0.55 * r, axis[1], 5.0 * a0);
        let pos: Vec<Vec3> = mesh.reference.iter().map(|&p| p + c).collect();
        let nm = pos.len();
        let cfg = FluidConfig {
            tau: 1.0,
            threads: 1,
            ..FluidConfig::default()
        };
        let mut fluid: Fluid<f32> = Fluid::new(g.clone(), cfg).unwrap();
        fluid.set_equilibrium(|x, _, _| [0.0, 0.0, 1e-3 * x as f64]);
        fluid.enable_force_field();
        let params = IbmParams::default();
        let mut s = Scratch::new(&g, nm, params.kernel);
        let mut u = vec![Vec3::ZERO; nm];
        let forces = vec![Vec3::new(1e-5, 0.0, 0.0); nm];
        let reps = 50;
        let time = |f: &mut dyn FnMut()| {
            f();
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_secs_f64() / reps as f64 * 1e6
        };
        let t_int = time(&mut || {
            let src = FluidVelocity::new(&fluid, [0.0; 3]);
            interpolate(&mut u, &mut s, &src, &pos, &g, &params).unwrap();
        });
        let mut t_adv = [0.0; 2];
        for (t, integ) in t_adv.iter_mut().zip([Integrator::Euler, Integrator::Rk4]) {
            *t = time(&mut || {
                let src = FluidVelocity::new(&fluid, [0.0; 3]);
                let mut x = pos.clone();
                advect_markers(&mut x, &mut s, &src, &g, &params, 1.0, integ).unwrap();
            });
        }
        let t_spread = time(&mut || {
            let ff = fluid.force_field_mut().unwrap();
            clear_spread(ff, &mut s);
            spread(ff, &mut s, &forces, &pos, &g, &params).unwrap();
        });
        let mut ind = Indicator::new(&g);
        let t_ind = time(&mut || {
            update_indicator(&mut ind, &pos, &mesh.triangles, &g).unwrap();
        });
        fluid.enable_relaxation_field();
        let t_relax = time(&mut || {
            let om = fluid.relaxation_field_mut().unwrap();
            write_relaxation(om, &mut ind, &g, 1.0 / 6.0, 5.0).unwrap();
        });
        let t0 = Instant::now();
        for _ in 0..5 {
            fluid.step([0.0; 3]);
        }
        let t_fluid = t0.elapsed().as_secs_f64() / 5.0 * 1e3;
        println!(
            "| {d} | {nm} | {t_int:.0} | {:.0} | {:.0} | {:.0} | {t_spread:.0} | {:.0} | {t_ind:.0} | {t_relax:.0} | {t_fluid:.1} |",
            t_int * 1e3 / nm as f64,
            t_adv[0],
            t_adv[1],
            t_spread * 1e3 / nm as f64,
        );
    }
}
