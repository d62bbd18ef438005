//! The explicit coupling's stability against the membrane–lattice stiffness ratio M
//! (docs/hard-cases.md, "The membrane against the lattice fluid"):
//! `cargo run --release -p capsim-capsule --example stability [-- JOBS]`, the pulsatile map
//! of session 12 with `-- pulsatile [JOBS]`, or one case:
//! `... --example stability -- RESOLUTION U post-stream|collision CA STEPS [AMPLITUDE [F*]]`
//! (pulsatile when AMPLITUDE > 0, at f* = 0.5 unless F* is given). `WALL=halfway` runs with
//! the halfway bounce-back wall, `FULL=1` prints each blow-up's whole message.
//!
//! Runs each case of the map (steady tube, and ten pulsatile cases at A = 1, f* = 0.5;
//! r0/R = 0.45, C = 100, the paper's bending, one thread per run, JOBS runs at a time,
//! default 2) with `new_beyond_stability_limits`, and
//! prints one markdown row per case: τ, S, M, M (1 + A), whether `CapsuleInTube::new`
//! accepts it, and the step at which it blew up (with the first words of the message) or
//! "stable". The pulsatile map runs each case for a time in γ̇m t instead of a number of
//! steps: 3 (two forcing peaks at f* = 0.5, fifteen at f* = 5), or 7 at f* = 0.05 (past
//! the first peak, at 5).
use capsim_capsule::{
    lattice_stiffness_ratio, stiffness_number, CapsuleInTube, CapsuleParams, MarkerVelocity,
};
use std::sync::Mutex;

/// (resolution, lattice velocity u, marker velocity, Ca, steps, amplitude A, f*, end time
/// in γ̇m t; the run stops at whichever of the steps and the end time comes first, 0 = none).
type Case = (f64, f64, MarkerVelocity, f64, u64, f64, f64, f64);

/// A case of the session-11 map: steps only, f* = 0.5.
fn old(d: f64, u: f64, mv: MarkerVelocity, ca: f64, steps: u64, amplitude: f64) -> Case {
    (d, u, mv, ca, steps, amplitude, 0.5, 0.0)
}

/// The pulsatile map of session 12 (Ca = 1.2): how the stable M depends on the amplitude and
/// the frequency, with the post-stream velocity and then the collision velocity.
fn pulsatile_cases() -> Vec<Case> {
    use MarkerVelocity::{Collision as C, PostStream as P};
    let t = |f: f64| if f < 0.1 { 7.0 } else { 3.0 };
    let case = |d: f64, u: f64, a: f64, f: f64| (d, u, P, 1.2, 0, a, f, t(f));
    vec![
        // f* = 0.05, A = 1 (the optimizer's range): the first peak at γ̇m t = 5.
        case(12.0, 0.025, 1.0, 0.05),
        case(12.0, 0.028, 1.0, 0.05),
        case(12.0, 0.033, 1.0, 0.05),
        case(16.0, 0.025, 1.0, 0.05),
        case(16.0, 0.03, 1.0, 0.05),
        case(16.0, 0.033, 1.0, 0.05),
        // f* = 0.5, A = 2 and A = 0.5, M (1 + A) from 5.6 to 18.
        case(12.0, 0.023, 2.0, 0.5),
        case(12.0, 0.025, 2.0, 0.5),
        case(16.0, 0.015, 2.0, 0.5),
        case(16.0, 0.018, 2.0, 0.5),
        case(16.0, 0.0228, 2.0, 0.5),
        case(16.0, 0.0269, 2.0, 0.5),
        case(16.0, 0.03, 0.5, 0.5),
        case(16.0, 0.0323, 0.5, 0.5),
        case(16.0, 0.035, 0.5, 0.5),
        case(16.0, 0.038, 0.5, 0.5),
        // f* = 5 (the flow hardly follows the forcing), A = 1.
        case(16.0, 0.03, 1.0, 5.0),
        case(16.0, 0.037, 1.0, 5.0),
        // The collision velocity at u = 0.02 (M = 3.3, inside its steady limit 3.5).
        (16.0, 0.02, C, 1.2, 0, 1.25, 0.5, 3.0),
        (16.0, 0.02, C, 1.2, 0, 1.5, 0.5, 3.0),
        (16.0, 0.02, C, 1.2, 0, 2.0, 0.5, 3.0),
        (16.0, 0.02, C, 1.2, 0, 3.0, 0.5, 3.0),
        (12.0, 0.02, C, 1.2, 0, 1.5, 0.5, 3.0),
        (12.0, 0.02, C, 1.2, 0, 2.0, 0.5, 3.0),
    ]
}

fn cases() -> Vec<Case> {
    use MarkerVelocity::{Collision as C, PostStream as P};
    [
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
    .into_iter()
    .map(|(d, u, mv, ca, steps, a)| old(d, u, mv, ca, steps, a))
    .collect()
}

fn run(&(d, u, mv, ca, steps, amplitude, frequency, end_time): &Case) -> String {
    let params = CapsuleParams {
        amplitude,
        frequency,
        resolution: d,
        lattice_velocity: u,
        marker_velocity: mv,
        capillary: ca,
        r0_over_r: 0.45,
        threads: 1,
        check_interval: 10,
        // WALL=halfway: the halfway bounce-back instead of the default Bouzidi wall.
        wall: if std::env::var("WALL").is_ok_and(|w| w == "halfway") {
            capsim_capsule::WallRule::Halfway
        } else {
            capsim_capsule::WallRule::default()
        },
        ..Default::default()
    };
    let accepted = CapsuleInTube::<f32>::new(params).is_ok();
    let mut sim = match CapsuleInTube::<f32>::new_beyond_stability_limits(params) {
        Ok(s) => s,
        Err(e) => {
            return format!("| {d} | {u} | {mv:?} | {ca} | | | | | refused | setup error: {e} |")
        }
    };
    let units = *sim.units();
    let m = sim.membrane();
    let h = m.mesh.edge_stats(&m.mesh.reference).mean;
    let s = stiffness_number(params.skalak_c, ca, u, units.a0, units.radius, h);
    let ratio = lattice_stiffness_ratio(params.skalak_c, ca, params.reynolds, u, units.a0, h);
    let limit = if steps > 0 { steps } else { u64::MAX };
    let mut result = String::new();
    while sim.steps() < limit && (end_time == 0.0 || sim.gamma_t() < end_time) {
        if let Err(e) = sim.step() {
            let msg = e.to_string();
            if std::env::var("FULL").is_ok() {
                eprintln!("{msg}");
            }
            let what = msg.split_once("): ").map_or(msg.as_str(), |(_, w)| w);
            let what: String = what.chars().take(56).collect();
            result = format!(
                "**blew up** at step {} (γ̇m t = {:.2}; {what}…)",
                sim.steps(),
                sim.gamma_t()
            );
            break;
        }
    }
    if result.is_empty() {
        result = format!(
            "stable for {} steps (γ̇m t = {:.2})",
            sim.steps(),
            sim.gamma_t()
        );
    }
    format!(
        "| {d} | {u}{} | {} | {ca} | {:.1} | {s:.3} | {ratio:.1} | {:.1} | {} | {result} |",
        if amplitude > 0.0 {
            format!(", A = {amplitude}, f* = {frequency}")
        } else {
            String::new()
        },
        match mv {
            MarkerVelocity::PostStream => "post-stream",
            MarkerVelocity::Collision => "collision",
        },
        units.tau,
        ratio * (1.0 + amplitude),
        if accepted { "yes" } else { "refused" },
    )
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize| -> f64 { args[i].parse().expect("a number") };
    let (jobs, cases) = if (5..=7).contains(&args.len()) {
        let mv = match args[2].as_str() {
            "collision" => MarkerVelocity::Collision,
            _ => MarkerVelocity::PostStream,
        };
        let amplitude = if args.len() >= 6 { num(5) } else { 0.0 };
        let frequency = if args.len() == 7 { num(6) } else { 0.5 };
        assert!(num(4) >= 1.0, "STEPS must be at least 1");
        let case = (
            num(0),
            num(1),
            mv,
            num(3),
            num(4) as u64,
            amplitude,
            frequency,
            0.0,
        );
        (1, vec![case])
    } else if args.first().is_some_and(|a| a == "pulsatile") {
        let jobs = args.get(1).map_or(2, |j| j.parse().expect("a number"));
        (jobs, pulsatile_cases())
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
    println!(
        "| resolution | u | marker velocity | Ca | τ | S | M | M (1 + A) | accepted | result |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in rows.into_inner().expect("rows") {
        println!("{r}");
    }
}
