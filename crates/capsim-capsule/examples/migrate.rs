//! Coupled run printing r/R and D12: `cargo run --release -p capsim-capsule --example migrate -- [gamma_t] [resolution] [amplitude] [frequency] [Ca]`
use capsim_capsule::{CapsuleInTube, CapsuleParams};
fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let end = a.first().copied().unwrap_or(2.0);
    let p = CapsuleParams {
        resolution: a.get(1).copied().unwrap_or(12.0),
        amplitude: a.get(2).copied().unwrap_or(0.0),
        frequency: a.get(3).copied().unwrap_or(0.01),
        capillary: a.get(4).copied().unwrap_or(1.2),
        r0_over_r: a.get(5).copied().unwrap_or(0.55),
        lattice_velocity: a.get(6).copied().unwrap_or(0.02),
        threads: std::env::var("THREADS")
            .ok()
            .and_then(|t| t.parse().ok())
            .unwrap_or(2),
        ..Default::default()
    };
    if p.lattice_velocity == 0.0 {
        println!("{:?}", capsim_capsule::choose_lattice_velocity(&p).unwrap());
    }
    let mut sim = match CapsuleInTube::<f32>::new(p) {
        Ok(s) => s,
        Err(e) => {
            println!("ERROR: {e}");
            return;
        }
    };
    let u = sim.units();
    println!(
        "R = {} tau = {:.2} nu = {:.3} steps/gamma_t = {:.0} markers = {}",
        u.radius,
        u.tau,
        u.nu,
        1.0 / u.shear_rate,
        sim.positions().len()
    );
    let every = (0.1 / sim.units().shear_rate).round() as u64;
    let t = std::time::Instant::now();
    let o = sim.observe().unwrap();
    println!(
        "{:8.3} r/R {:.4} D12 {:.4} dV {:+.1e} dA {:+.1e}",
        o.gamma_t, o.r_over_r, o.d12, o.volume_error, o.area_error
    );
    while sim.gamma_t() < end {
        for _ in 0..every {
            if let Err(e) = sim.step() {
                println!("ERROR: {e}");
                return;
            }
        }
        let o = sim.observe().unwrap();
        println!(
            "{:8.3} r/R {:.4} D12 {:.4} dV {:+.1e} dA {:+.1e}",
            o.gamma_t, o.r_over_r, o.d12, o.volume_error, o.area_error
        );
    }
    let secs = t.elapsed().as_secs_f64();
    println!(
        "wall {:.1} s, {:.1} MLUPS (fluid nodes), T* = {:?}",
        secs,
        sim.fluid_nodes() as f64 * sim.steps() as f64 / secs / 1e6,
        sim.migration_time()
    );
    let p = sim.phase_times();
    let per = |x: f64| 1e3 * x / sim.steps() as f64;
    println!(
        "per step (ms): fluid {:.3}, interpolate+move {:.3}, volume {:.3}, membrane {:.3}, spread {:.3}, indicator {:.3}; total {:.3}",
        per(p.fluid), per(p.interpolate_move), per(p.volume), per(p.membrane), per(p.spread),
        per(p.indicator), per(secs)
    );
}
