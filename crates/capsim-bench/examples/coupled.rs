//! The coupled-step rows of `capsim bench` alone, for one capsule diameter:
//! `cargo run --release -p capsim-bench --example coupled -- [diameter] [steps] [rounds] [threads]`.
fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("numbers"))
        .collect();
    let d = a.first().copied().unwrap_or(32.0);
    let steps = a.get(1).copied().unwrap_or(60.0) as usize;
    let rounds = a.get(2).copied().unwrap_or(5.0) as usize;
    let threads = a.get(3).copied().unwrap_or(2.0) as usize;
    let r = capsim_bench::coupled::measure(d, threads, steps, rounds);
    println!("{}", serde_json::to_string(&r).expect("json"));
    // Where a split step's time goes, per step.
    let mut sim = capsim_capsule::CapsuleInTube::<f32>::new(capsim_capsule::CapsuleParams {
        resolution: d,
        r0_over_r: 0.45,
        threads,
        ..Default::default()
    })
    .expect("scene");
    for _ in 0..steps * rounds {
        sim.step().expect("step");
    }
    let p = sim.phase_times();
    let n = (p.overlapped_steps + p.held_first_steps).max(1) as f64;
    let ms = |x: f64| 1e3 * x / n;
    let s = p.split;
    println!(
        "split steps {} (held-first {}): held {:.2}, node evaluation {:.2}, concurrent {:.2} (rest sweep {:.2}, \
         coupling {:.2}) ms; coupling busy: interpolate+move {:.2}, volume {:.2}, membrane {:.2}, \
         spread {:.2}",
        p.overlapped_steps,
        p.held_first_steps,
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
