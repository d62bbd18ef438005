//! The two marker velocities (`MarkerVelocity::PostStream`, the default, against
//! `Collision`), same scene, alternated blocks: `cargo run --release -p capsim-bench
//! --example marker_velocity -- [diameter] [steps] [rounds] [threads] [u]`. Prints the best
//! and median ms per step of each, the phases of a split step (per step, over all blocks),
//! and the r/R and D12 difference after all the blocks.
use capsim_capsule::{CapsuleInTube, CapsuleParams, MarkerVelocity};
use std::time::Instant;

fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("numbers"))
        .collect();
    let d = a.first().copied().unwrap_or(16.0);
    let steps = a.get(1).copied().unwrap_or(200.0) as usize;
    let rounds = a.get(2).copied().unwrap_or(3.0) as usize;
    let threads = a.get(3).copied().unwrap_or(1.0) as usize;
    let u = a.get(4).copied().unwrap_or(0.02);
    let make = |marker_velocity| {
        CapsuleInTube::<f32>::new(CapsuleParams {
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
    let mut times = [Vec::new(), Vec::new()];
    for _ in 0..rounds {
        for (sim, t) in sims.iter_mut().zip(times.iter_mut()) {
            let t0 = Instant::now();
            for _ in 0..steps {
                sim.step().expect("step");
            }
            t.push(1e3 * t0.elapsed().as_secs_f64() / steps as f64);
        }
    }
    for (name, (sim, t)) in ["post-stream", "collision"]
        .iter()
        .zip(sims.iter().zip(times.iter_mut()))
    {
        t.sort_by(|a, b| a.total_cmp(b));
        let p = sim.phase_times();
        let n = (p.overlapped_steps + p.held_first_steps).max(1) as f64;
        let ms = |x: f64| 1e3 * x / n;
        let s = p.split;
        println!(
            "{name}: d0 {d}, {threads} thread(s): best {:.3} median {:.3} ms/step; held {:.2}, \
             node evaluation {:.2}, concurrent {:.2} (rest sweep {:.2}, coupling {:.2}); \
             interpolate+move {:.2}, volume {:.2}, membrane {:.2}, spread {:.2}",
            t[0],
            t[t.len() / 2],
            ms(s.held_s),
            ms(s.after_held_s),
            ms(s.concurrent_s),
            ms(s.rest_s),
            ms(s.work_s),
            ms(p.interpolate_move),
            ms(p.volume),
            ms(p.membrane),
            ms(p.spread)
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
