//! The whole tube against its mirrored half (`Symmetry::MirrorY`), same scene, alternated
//! blocks: `cargo run --release -p capsim-bench --example symmetry -- [diameter] [steps]
//! [rounds] [threads] [u]`. Prints the best and median ms per step of each, and the largest
//! r/R difference after all the blocks.
use capsim_bench::ab::{alternated_blocks, SceneArgs};
use capsim_capsule::{CapsuleInTube, CapsuleParams, Symmetry};

fn main() {
    let SceneArgs {
        diameter: d,
        steps,
        rounds,
        threads,
        u,
    } = SceneArgs::parse(SceneArgs {
        diameter: 16.0,
        steps: 200,
        rounds: 3,
        threads: 1,
        u: 0.01,
    });
    let make = |symmetry| {
        CapsuleInTube::<f32>::new(CapsuleParams {
            resolution: d,
            r0_over_r: 0.45,
            threads,
            lattice_velocity: u,
            amplitude: 1.0,
            frequency: 0.05,
            symmetry,
            ..Default::default()
        })
        .expect("scene")
    };
    let mut sims = [make(Symmetry::None), make(Symmetry::MirrorY)];
    let times = alternated_blocks(&mut sims, steps, rounds, |s| s.step().expect("step"));
    for (name, (sim, t)) in ["whole", "mirror"].iter().zip(sims.iter().zip(&times)) {
        println!(
            "{name}: d0 {d}, {threads} thread(s), {} fluid nodes: best {:.3} median {:.3} ms/step",
            sim.fluid_nodes(),
            t[0],
            t[t.len() / 2]
        );
    }
    println!(
        "|Δ r/R| after {} steps: {:e} (r/R {:.6})",
        steps * rounds,
        (sims[0].r_over_r() - sims[1].r_over_r()).abs(),
        sims[0].r_over_r()
    );
}
