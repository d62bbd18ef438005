//! Helpers of the A/B examples (`examples/symmetry`, `examples/marker_velocity`): numeric
//! command-line arguments, and blocks of steps alternated between variants of one scene so
//! that the shared machine's slow and fast phases hit every variant alike.

use std::time::Instant;

/// The numeric command-line arguments after the program name, in order.
///
/// # Panics
/// On an argument that is not a number (these are developer examples).
pub fn numeric_args() -> Vec<f64> {
    std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("numeric arguments"))
        .collect()
}

/// The arguments the capsule A/B examples share: `[diameter] [steps] [rounds] [threads] [u]`.
#[derive(Debug, Clone, Copy)]
pub struct SceneArgs {
    /// Lattice nodes per capsule diameter.
    pub diameter: f64,
    /// Steps per block.
    pub steps: usize,
    /// Rounds of alternated blocks.
    pub rounds: usize,
    /// Threads per simulation.
    pub threads: usize,
    /// Lattice velocity u.
    pub u: f64,
}

impl SceneArgs {
    /// [`numeric_args`] in that order, each missing one taken from `defaults`.
    pub fn parse(defaults: SceneArgs) -> SceneArgs {
        let a = numeric_args();
        let get = |k: usize, d: f64| a.get(k).copied().unwrap_or(d);
        SceneArgs {
            diameter: get(0, defaults.diameter),
            steps: get(1, defaults.steps as f64) as usize,
            rounds: get(2, defaults.rounds as f64) as usize,
            threads: get(3, defaults.threads as f64) as usize,
            u: get(4, defaults.u),
        }
    }
}

/// Runs `rounds` rounds of one block of `steps` calls of `step` per variant, the variants
/// in turn, and returns each variant's ms per step per block, sorted (best first).
pub fn alternated_blocks<S>(
    variants: &mut [S],
    steps: usize,
    rounds: usize,
    mut step: impl FnMut(&mut S),
) -> Vec<Vec<f64>> {
    let mut times = vec![Vec::with_capacity(rounds); variants.len()];
    for _ in 0..rounds {
        for (v, t) in variants.iter_mut().zip(times.iter_mut()) {
            let t0 = Instant::now();
            for _ in 0..steps {
                step(v);
            }
            t.push(1e3 * t0.elapsed().as_secs_f64() / steps.max(1) as f64);
        }
    }
    for t in &mut times {
        t.sort_by(|a, b| a.total_cmp(b));
    }
    times
}

/// Where a capsule run's split steps went, per step in ms: the held sweep, the work between
/// the sweeps (the node evaluation on one thread; with a pool it runs in the coupling since
/// session 13), the concurrent phase (the rest sweep beside the coupling) and the coupling's
/// own phases (`CapsuleInTube::phase_times`; interpolate+move includes the evaluation).
pub fn split_phases(p: &capsim_capsule::PhaseTimes) -> String {
    let n = (p.overlapped_steps + p.held_first_steps).max(1) as f64;
    let ms = |x: f64| 1e3 * x / n;
    let s = p.split;
    format!(
        "split steps {} (held-first {}): held {:.2}, after the held part {:.2}, concurrent {:.2} \
         (rest sweep {:.2}, coupling {:.2}) ms; coupling busy: interpolate+move {:.2}, \
         volume {:.2}, membrane {:.2}, spread {:.2}",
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
    )
}
