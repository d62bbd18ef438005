//! The coupled-step rows of `capsim bench` alone, for one capsule diameter:
//! `cargo run --release -p capsim-bench --example coupled -- [diameter] [steps] [rounds] [threads]`.
fn main() {
    let a = capsim_bench::ab::numeric_args();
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
    println!("{}", capsim_bench::ab::split_phases(&sim.phase_times()));
}
