//! Time of one `Fluid::stats` call (the divergence check's field statistics) on the
//! paper-size half tube of the d0 = 32 capsule scene:
//! `cargo run --release -p capsim-bench --example stats -- [threads] [calls]`.
fn main() {
    let a = capsim_bench::ab::numeric_args();
    let threads = a.first().copied().unwrap_or(2.0) as usize;
    let calls = a.get(1).copied().unwrap_or(40.0) as usize;
    let mut sim = capsim_capsule::CapsuleInTube::<f32>::new(capsim_capsule::CapsuleParams {
        resolution: 32.0,
        r0_over_r: 0.45,
        threads,
        ..Default::default()
    })
    .expect("scene");
    for _ in 0..20 {
        sim.step().expect("step");
    }
    let mut best = f64::INFINITY;
    let mut sum = 0.0;
    let mut last = None;
    for _ in 0..calls {
        let t = std::time::Instant::now();
        let s = sim.field_stats();
        let dt = 1e3 * t.elapsed().as_secs_f64();
        best = best.min(dt);
        sum += dt;
        last = Some(s);
    }
    println!(
        "stats over {} fluid nodes, {threads} threads: best {best:.2} ms, mean {:.2} ms; {:?}",
        sim.fluid_nodes(),
        sum / calls as f64,
        last.expect("calls > 0")
    );
}
