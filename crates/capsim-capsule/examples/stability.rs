//! The explicit coupling's stability against the membrane–lattice stiffness ratio M
//! (docs/hard-cases.md, "The membrane against the lattice fluid"):
//! `cargo run --release -p capsim-capsule --example stability [-- JOBS]`, or one case:
//! `... --example stability -- RESOLUTION U post-stream|collision CA STEPS [AMPLITUDE]`
//! (pulsatile at f* = 0.5 when AMPLITUDE > 0).
//!
//! Runs each case of the map (steady tube, and ten pulsatile cases at A = 1, f* = 0.5;
//! r0/R = 0.45, C = 100, the paper's bending, one thread per run, JOBS runs at a time,
//! default 2) with `new_beyond_stability_limits`, and
//! prints one markdown row per case: τ, S, M, whether `CapsuleInTube::new` accepts it, and
//! the step at which it blew up (with the first words of the message) or "stable".
use capsim_capsule::{
    lattice_stiffness_ratio, stiffness_number, CapsuleInTube, CapsuleParams, MarkerVelocity,
};
use std::sync::Mutex;

/// (resolution, lattice velocity u, marker velocity, Ca, steps, amplitude A at f* = 0.5).
type Case = (f64, f64, MarkerVelocity, f64, u64, f64);

fn cases() -> Vec<Case> {
    use MarkerVelocity::{Collision as C, PostStream as P};
    vec![
        (12.0, 0.04, P, 1.2, 6000, 0.0),
        (12.0, 0.06, P, 1.2, 6000, 0.0),
        (16.0, 0.04, P, 1.2, 5000, 0.0),
        (16.0, 0.05, P, 1.2, 5000, 0.0),
        (16.0, 0.06, P, 1.2, 5000, 0.0),
        (16.0, 0.04, P, 0.6, 5000, 0.0),
        (24.0, 0.04, P, 1.2, 4000, 0.0),
        (32.0, 0.03, P, 1.2, 4000, 0.0),
        (32.0, 0.035, P, 1.2, 3000, 0.0),
        (12.0, 0.02, P, 0.15, 6000, 0.0),
        (12.0, 0.02, P, 0.2, 6000, 0.0),
        (12.0, 0.02, P, 0.3, 6000, 0.0),
        (16.0, 0.02, P, 0.2, 5000, 0.0),
        (16.0, 0.02, P, 0.3, 5000, 0.0),
        (16.0, 0.03, P, 0.6, 5000, 0.0),
        (12.0, 0.02, C, 1.2, 8000, 0.0),
        (12.0, 0.03, C, 1.2, 8000, 0.0),
        (16.0, 0.02, C, 1.2, 6000, 0.0),
        (16.0, 0.025, C, 1.2, 6000, 0.0),
        (16.0, 0.03, C, 1.2, 6000, 0.0),
        (16.0, 0.015, C, 0.6, 6000, 0.0),
        (16.0, 0.02, C, 0.6, 6000, 0.0),
        (16.0, 0.01, C, 0.3, 6000, 0.0),
        (16.0, 0.015, C, 0.3, 6000, 0.0),
        (24.0, 0.015, C, 1.2, 6000, 0.0),
        (24.0, 0.02, C, 1.2, 5000, 0.0),
        (32.0, 0.012, C, 1.2, 5000, 0.0),
        (32.0, 0.016, C, 1.2, 4000, 0.0),
        (32.0, 0.02, C, 1.2, 3000, 0.0),
        // Pulsatile, A = 1, f* = 0.5: past the first forcing peak (a quarter period, 1200
        // to 4000 steps from resolution 12 to 32).
        (12.0, 0.025, P, 1.2, 3000, 1.0),
        (12.0, 0.028, P, 1.2, 3000, 1.0),
        (12.0, 0.033, P, 1.2, 4000, 1.0),
        (16.0, 0.025, P, 1.2, 3500, 1.0),
        (16.0, 0.03, P, 1.2, 3000, 1.0),
        (16.0, 0.037, P, 1.2, 5000, 1.0),
        (24.0, 0.026, P, 1.2, 6000, 1.0),
        (32.0, 0.02, P, 1.2, 6000, 1.0),
        (32.0, 0.026, P, 1.2, 5000, 1.0),
        (16.0, 0.02, C, 1.2, 5000, 1.0),
    ]
}

fn run(&(d, u, mv, ca, steps, amplitude): &Case) -> String {
    let params = CapsuleParams {
        amplitude,
        frequency: 0.5,
        resolution: d,
        lattice_velocity: u,
        marker_velocity: mv,
        capillary: ca,
        r0_over_r: 0.45,
        threads: 1,
        check_interval: 10,
        ..Default::default()
    };
    let accepted = CapsuleInTube::<f32>::new(params).is_ok();
    let mut sim = match CapsuleInTube::<f32>::new_beyond_stability_limits(params) {
        Ok(s) => s,
        Err(e) => {
            return format!("| {d} | {u} | {mv:?} | {ca} | | | | refused | setup error: {e} |")
        }
    };
    let units = *sim.units();
    let m = sim.membrane();
    let h = m.mesh.edge_stats(&m.mesh.reference).mean;
    let s = stiffness_number(params.skalak_c, ca, u, units.a0, units.radius, h);
    let ratio = lattice_stiffness_ratio(params.skalak_c, ca, params.reynolds, u, units.a0, h);
    let mut result = format!("stable for {steps} steps");
    for _ in 0..steps {
        if let Err(e) = sim.step() {
            let msg = e.to_string();
            let what = msg.split_once("): ").map_or(msg.as_str(), |(_, w)| w);
            let what: String = what.chars().take(56).collect();
            result = format!("**blew up** at step {} ({what}…)", sim.steps());
            break;
        }
    }
    format!(
        "| {d} | {u}{} | {} | {ca} | {:.1} | {s:.3} | {ratio:.1} | {} | {result} |",
        if amplitude > 0.0 {
            format!(", A = {amplitude}")
        } else {
            String::new()
        },
        match mv {
            MarkerVelocity::PostStream => "post-stream",
            MarkerVelocity::Collision => "collision",
        },
        units.tau,
        if accepted { "yes" } else { "refused" },
    )
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize| -> f64 { args[i].parse().expect("a number") };
    let (jobs, cases) = if args.len() == 5 || args.len() == 6 {
        let mv = match args[2].as_str() {
            "collision" => MarkerVelocity::Collision,
            _ => MarkerVelocity::PostStream,
        };
        let amplitude = if args.len() == 6 { num(5) } else { 0.0 };
        (
            1,
            vec![(num(0), num(1), mv, num(3), num(4) as u64, amplitude)],
        )
    } else {
        (args.first().map_or(2, |_| num(0) as usize), cases())
    };
    let next = Mutex::new(0usize);
    let rows = Mutex::new(vec![String::new(); cases.len()]);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| loop {
                let k = {
                    let mut n = next.lock().expect("lock");
                    *n += 1;
                    *n - 1
                };
                let Some(case) = cases.get(k) else { break };
                let row = run(case);
                eprintln!("{row}");
                rows.lock().expect("lock")[k] = row;
            });
        }
    });
    println!("| resolution | u | marker velocity | Ca | τ | S | M | accepted | result |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for r in rows.into_inner().expect("rows") {
        println!("{r}");
    }
}
