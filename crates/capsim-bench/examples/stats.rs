//! Time of one `Fluid::stats` call (the field statistics) and of one `Fluid::screen_healthy`
//! call (the divergence check's screen, `Fluid::check_divergence`), alternated, on the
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
    let force = [0.0, 0.0, sim.units().body_force];
    let (mut best, mut sum) = ([f64::INFINITY; 2], [0.0; 2]);
    let mut last = None;
    let mut healthy = true;
    for _ in 0..calls {
        let t = std::time::Instant::now();
        let s = sim.field_stats();
        let dt = 1e3 * t.elapsed().as_secs_f64();
        last = Some(s);
        let t = std::time::Instant::now();
        healthy &= sim.fluid().screen_healthy(force);
        let ds = 1e3 * t.elapsed().as_secs_f64();
        for (k, d) in [dt, ds].into_iter().enumerate() {
            best[k] = best[k].min(d);
            sum[k] += d;
        }
    }
    let n = calls as f64;
    println!(
        "{} fluid nodes, {threads} threads: stats best {:.2} ms, mean {:.2} ms; screen best \
         {:.2} ms, mean {:.2} ms (healthy: {healthy}); {:?}",
        sim.fluid_nodes(),
        best[0],
        sum[0] / n,
        best[1],
        sum[1] / n,
        last.expect("calls > 0")
    );
}
