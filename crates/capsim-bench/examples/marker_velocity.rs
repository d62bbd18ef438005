//! The two marker velocities (`MarkerVelocity::PostStream`, the default, against
//! `Collision`), same scene, alternated blocks: `cargo run --release -p capsim-bench
//! --example marker_velocity -- [diameter] [steps] [rounds] [threads] [u]`. Prints the best
//! and median ms per step of each, the phases of a split step (per step, over all blocks),
//! and the r/R and D12 difference after all the blocks.
use capsim_bench::ab::{alternated_blocks, SceneArgs};
use capsim_capsule::{CapsuleInTube, CapsuleParams, MarkerVelocity};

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
        u: 0.02,
    });
    // Timing only: beyond the stability limits too (at d0 = 32, u = 0.02 the collision
    // velocity's M = 6.7 is above its 3.5, and the run blows up at step 300; both modes do
    // the same work per step until then).
    let make = |marker_velocity| {
        CapsuleInTube::<f32>::new_beyond_stability_limits(CapsuleParams {
            resolution: d,
            r0_over_r: 0.45,
            threads,
            lattice_velocity: u,
            marker_velocity,
            ..Default::default()
        })
        .expect("scene")
    };
    let mut sims = [
        make(MarkerVelocity::PostStream),
        make(MarkerVelocity::Collision),
    ];
    let times = alternated_blocks(&mut sims, steps, rounds, |s| s.step().expect("step"));
    for (name, (sim, t)) in ["post-stream", "collision"]
        .iter()
        .zip(sims.iter().zip(&times))
    {
        println!(
            "{name}: d0 {d}, {threads} thread(s): best {:.3} median {:.3} ms/step; {}",
            t[0],
            t[t.len() / 2],
            capsim_bench::ab::split_phases(&sim.phase_times())
        );
    }
    let o0 = sims[0].observe().expect("observe");
    let o1 = sims[1].observe().expect("observe");
    println!(
        "after {} steps (γ̇m t = {:.4}): r/R {:.7} vs {:.7} (Δ {:.2e}), D12 {:.6} vs {:.6} (Δ {:.2e})",
        steps * rounds,
        o0.gamma_t,
        o0.r_over_r,
        o1.r_over_r,
        o1.r_over_r - o0.r_over_r,
        o0.d12,
        o1.d12,
        o1.d12 - o0.d12
    );
}
