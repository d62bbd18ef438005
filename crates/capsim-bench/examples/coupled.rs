//! The coupled-step rows of `capsim bench` alone, for one capsule diameter:
//! `cargo run --release -p capsim-bench --example coupled -- [diameter] [steps] [rounds] [threads]`.
fn main() {
    let capsim_bench::ab::SceneArgs {
        diameter: d,
        steps,
        rounds,
        threads,
        ..
    } = capsim_bench::ab::SceneArgs::parse(capsim_bench::ab::SceneArgs {
        diameter: 32.0,
        steps: 60,
        rounds: 5,
        threads: 2,
        u: 0.02,
    });
    // PHASES_ONLY=1: only the phase split below (for profilers).
    if std::env::var_os("PHASES_ONLY").is_none() {
        let r = capsim_bench::coupled::measure(d, threads, steps, rounds);
        println!("{}", serde_json::to_string(&r).expect("json"));
    }
    // Where a split step's time goes, per step.
    let mut sim = capsim_capsule::CapsuleInTube::<f32>::new(capsim_capsule::CapsuleParams {
        resolution: d,
        r0_over_r: 0.45,
        threads,
        check_interval: std::env::var("CHECK").map_or(50, |v| v.parse().expect("CHECK")),
        ..Default::default()
    })
    .expect("scene");
    let t = std::time::Instant::now();
    for _ in 0..steps * rounds {
        sim.step().expect("step");
    }
    let wall_ms = 1e3 * t.elapsed().as_secs_f64() / (steps * rounds) as f64;
    println!(
        "{}; whole step {wall_ms:.2} ms",
        capsim_bench::ab::split_phases(&sim.phase_times())
    );
}
