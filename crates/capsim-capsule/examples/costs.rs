//! What each piece of a scene costs per lattice step (docs/performance.md, "model only what a
//! scene needs"): `cargo run --release -p capsim-capsule --example costs -- [resolution] [steps]`.
//! One thread, one configuration after the other, the same tube.
use capsim_capsule::{CapsuleInTube, CapsuleParams};
use capsim_lattice::{Fluid, FluidConfig, Geometry};

fn time_capsule(label: &str, p: CapsuleParams, steps: usize) -> f64 {
    let mut sim = CapsuleInTube::<f32>::new(p).unwrap();
    for _ in 0..20 {
        sim.step().unwrap();
    }
    let t = std::time::Instant::now();
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let ms = 1e3 * t.elapsed().as_secs_f64() / steps as f64;
    let ph = sim.phase_times();
    let per = |x: f64| 1e3 * x / sim.steps() as f64;
    println!(
        "{label:<44} {ms:7.3} ms/step  (fluid {:.3}, interpolate+move {:.3}, membrane {:.3}, spread {:.3}, indicator {:.3})",
        per(ph.fluid),
        per(ph.interpolate_move),
        per(ph.membrane + ph.volume),
        per(ph.spread),
        per(ph.indicator)
    );
    ms
}

fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let res = a.first().copied().unwrap_or(12.0);
    let steps = a.get(1).copied().unwrap_or(1000.0) as usize;
    let p = CapsuleParams {
        resolution: res,
        r0_over_r: 0.45,
        threads: 1,
        ..Default::default()
    };
    let units = capsim_units::TubeUnits::new(capsim_units::TubeUnitsInput {
        nodes_per_diameter: res,
        confinement: p.confinement,
        reynolds: p.reynolds,
        lattice_velocity: p.lattice_velocity,
    })
    .unwrap();
    let nz = (p.length_over_a0 * units.a0).round() as usize;
    let geom = Geometry::tube(units.radius, [0.0, 0.0], nz).unwrap();
    println!(
        "resolution {res}: {} fluid nodes, {steps} steps per configuration, 1 thread",
        geom.fluid_count
    );
    let cfg = FluidConfig {
        tau: units.tau,
        threads: 1,
        ..Default::default()
    };
    let g = [0.0, 0.0, units.body_force];
    let time_fluid = |label: &str, force_field: bool, relax: bool| {
        let mut f = Fluid::<f32>::new(geom.clone(), cfg).unwrap();
        if force_field {
            f.enable_force_field();
        }
        if relax {
            let tau = units.tau as f32;
            f.enable_relaxation_field()
                .iter_mut()
                .for_each(|w| *w = 1.0 / tau);
        }
        for _ in 0..20 {
            f.step(g);
        }
        let t = std::time::Instant::now();
        for _ in 0..steps {
            f.step(g);
        }
        let ms = 1e3 * t.elapsed().as_secs_f64() / steps as f64;
        println!(
            "{label:<44} {ms:7.3} ms/step  ({:.1} MLUPS)",
            geom.fluid_count as f64 / ms / 1e3
        );
        ms
    };
    // Three rounds over all configurations, the minimum of each: the machine is shared, so
    // a single pass mixes configuration differences with load changes.
    let mut best = [f64::INFINITY; 9];
    let labels = [
        "fluid only (uniform force)",
        "fluid + per-node force field",
        "fluid + force field + relaxation field",
        "capsule, steady, lambda = 1 (default)",
        "capsule, pulsatile A = 1, f* = 0.01",
        "capsule, no bending (kb = 0)",
        "capsule, lambda = 5 (indicator every 10 steps)",
        "capsule, lambda = 5 (indicator every step)",
        "capsule, explicit Euler",
    ];
    for round in 0..3 {
        println!("-- round {}", round + 1);
        let ms = [
            time_fluid(labels[0], false, false),
            time_fluid(labels[1], true, false),
            time_fluid(labels[2], true, true),
            time_capsule(labels[3], p, steps),
            time_capsule(
                labels[4],
                CapsuleParams {
                    amplitude: 1.0,
                    ..p
                },
                steps,
            ),
            time_capsule(labels[5], CapsuleParams { bending: 0.0, ..p }, steps),
            time_capsule(
                labels[6],
                CapsuleParams {
                    viscosity_ratio: 5.0,
                    ..p
                },
                steps,
            ),
            time_capsule(
                labels[7],
                CapsuleParams {
                    viscosity_ratio: 5.0,
                    indicator_interval: 1,
                    ..p
                },
                steps,
            ),
            time_capsule(
                labels[8],
                CapsuleParams {
                    integrator: capsim_capsule::Integrator::Euler,
                    ..p
                },
                steps,
            ),
        ];
        for (b, m) in best.iter_mut().zip(ms) {
            *b = b.min(m);
        }
    }
    println!("-- minimum of 3 rounds (ms per step)");
    for (l, b) in labels.iter().zip(best) {
        println!("{l:<48} {b:7.3}  ({:.2}× the default capsule)", b / best[3]);
    }
}
