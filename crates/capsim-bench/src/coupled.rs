//! The coupled step against the fluid step alone, in one run: the non-fluid share of a
//! capsule scene (issue 3's target: ≤ 15 % at capsule diameter 32).
//!
//! For each capsule diameter the default tube scene (r0/R = 0.45, f32, rk4-linear, steady
//! flow) is built once; then, in alternating blocks of the same number of steps:
//!
//! * `fluid`: a fluid of the same geometry, τ, wall rule and threads without a force field,
//!   stepped alone: the tube flow without the capsule (the axial-force kernel a fluid-only
//!   tube runs). The reference of the non-fluid share since session 17.
//! * `fluid_field`: the same with a per-node force field (zero) on every plane, the kernel
//!   variant the plain step runs everywhere. Until session 16 this was the share's
//!   reference; but the split step reads the field only in its held planes, so that
//!   reference charged the fluid with 13–29 % of force-field work the coupled step does not
//!   do (session 17, docs/performance.md) and understated the share by 7–21 points.
//! * `split_nop`: a fluid with a force field, stepped as the split step steps it (the
//!   capsule's held planes with the field, then the others without) with no coupling work:
//!   the cost of the split and of the held planes' force field alone.
//! * `plain`: the capsule scene with the plain step order (fluid step, then the coupling);
//! * `split`: the capsule scene with the split step (the coupling beside the sweep of the
//!   planes away from the capsule).
//!
//! Each variant's time per step is the median over the rounds. The non-fluid share is
//! 1 − fluid / coupled: the fraction of the coupled step that the tube flow alone would
//! not take. Both capsule variants give the same values bit for bit.
//!
//! The host only ever slows a block down, and on this shared VM a slow moment can fall on the
//! fluid's blocks and hide the coupling (session 14: 5.8 % in one run, 23 % in the run before).
//! So the split step is also compared best block against best block (`share_split_best`),
//! the statistic the roofline fraction uses since session 12, and round by round
//! (`share_split_paired`, session 16): the share 1 − fluid/split of the blocks of each round,
//! a fraction of a second apart (since session 17 with the split sweeps without coupling
//! between them, the five variants in the order fluid, split_nop, split, fluid_field,
//! plain), whose median and quartiles over the rounds follow
//! the host's slow phases only where they change within a round. At capsule diameter 32 the
//! rounds are 27 blocks of 20 steps (until session 15: 9 of 60, the same steps in all).
//!
//! [`measure_options`] (session 19) gives the split step's share at d0 = 32 for the coupling
//! options that trade accuracy for speed (Roma's 3-point kernel, explicit Euler, both), each
//! option's blocks alternated with the fluid alone's; their errors are docs/accuracy.md's.

use capsim_capsule::{CapsuleInTube, CapsuleParams};
use capsim_lattice::{Fluid, Overlap};
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// One capsule diameter.
#[derive(Debug, Clone, Serialize)]
pub struct CoupledResult {
    /// Nodes per capsule diameter.
    pub resolution: f64,
    /// Membrane markers.
    pub markers: usize,
    /// Fluid nodes the lattice updates.
    pub fluid_nodes: usize,
    /// The lattice domain: "half" (the scene's default `Symmetry::Auto` takes the mirrored
    /// half tube wherever the radius is an integer, as at every diameter here) or "whole".
    pub lattice: String,
    /// Threads of the fluid (and the coupling).
    pub threads: usize,
    /// Steps per block.
    pub steps_per_block: usize,
    /// Rounds (blocks per variant).
    pub rounds: usize,
    /// Fluid step alone, without a force field (the tube flow without the capsule), ms.
    pub fluid_ms: f64,
    /// Fluid step alone with a (zero) force field on every plane, ms: the share's reference
    /// until session 16.
    pub fluid_field_ms: f64,
    /// The split step's sweeps without coupling work (held planes with a force field, the
    /// others without), ms.
    pub split_nop_ms: f64,
    /// Coupled step, plain order, ms.
    pub plain_ms: f64,
    /// Coupled step, split, ms.
    pub split_ms: f64,
    /// 1 − fluid / plain.
    pub share_plain: f64,
    /// 1 − fluid / split.
    pub share_split: f64,
    /// Fastest block of the fluid alone, ms per step.
    pub fluid_best_ms: f64,
    /// Fastest block of the split step, ms per step.
    pub split_best_ms: f64,
    /// 1 − fluid_best / split_best.
    pub share_split_best: f64,
    /// Median over the rounds of 1 − fluid / split within the round.
    pub share_split_paired: f64,
    /// Lower and upper quartile of the same.
    pub share_split_paired_quartiles: [f64; 2],
    /// Median over the rounds of 1 − fluid_field / split: the share against the reference
    /// of sessions 12–16 (for comparison with their figures).
    pub share_split_paired_field_reference: f64,
    /// Median over the rounds of split_nop − fluid, ms: what the split and the held
    /// planes' force field cost the step without any coupling work.
    pub split_structure_ms: f64,
    /// Median over the rounds of split − split_nop, ms: what the coupling work (beside the
    /// sweep) costs the step.
    pub coupling_cost_ms: f64,
}

/// Untimed steps at the start of every block (see the measurement loop).
const WARM: usize = 3;

/// One block: [`WARM`] untimed calls of `step`, then `steps` timed ones; ms per step. The
/// block runs in one visit of the variant's thread pool with its other workers kept awake
/// ([`capsim_lattice::run_awake`]), as `capsim run` and the FMU step a capsule
/// (`CapsuleInTube::advance`) and a fluid: no variant pays a hand-off per step.
fn timed_block(
    steps: usize,
    pool: Option<Arc<rayon::ThreadPool>>,
    step: &mut (dyn FnMut() + Send),
) -> f64 {
    capsim_lattice::run_awake(pool.as_deref(), || {
        for _ in 0..WARM {
            step();
        }
        let t = Instant::now();
        for _ in 0..steps {
            step();
        }
        1e3 * t.elapsed().as_secs_f64() / steps as f64
    })
}

/// Work that does nothing: a split step's sweeps alone.
struct NoWork;

impl Overlap<f32> for NoWork {
    fn after_held(&mut self, _: &Fluid<f32>, _: Option<&[Vec<f32>; 3]>) {}
    fn concurrent(&mut self, _: &Fluid<f32>, _: Option<&mut [Vec<f32>; 3]>) {}
}

fn median(v: Vec<f64>) -> f64 {
    quantile(v, 0.5)
}

/// The value of rank ⌊q·(n − 1) + 1/2⌋ of `v` sorted (the median for q = 1/2 and odd n).
fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((q * (v.len() - 1) as f64) + 0.5) as usize]
}

/// Measures one capsule diameter with `threads` threads.
pub fn measure(resolution: f64, threads: usize, steps: usize, rounds: usize) -> CoupledResult {
    let mut sim = CapsuleInTube::<f32>::new(CapsuleParams {
        resolution,
        r0_over_r: 0.45,
        threads,
        ..Default::default()
    })
    .expect("the default scene builds");
    // Every variant at the detected level.
    sim.set_simd_trial(false);
    let new_fluid =
        || Fluid::<f32>::new(sim.fluid().geometry().clone(), *sim.fluid().config()).expect("fluid");
    let mut fluid = new_fluid();
    // The two fields are written once, so that their pages are the process's own: a zeroed
    // allocation that is never written reads the kernel's shared zero page, whose loads
    // cost almost nothing, while the capsule's field has been written by its spreading.
    let written_zero_field = |f: &mut Fluid<f32>| {
        for a in f.enable_force_field().iter_mut() {
            std::hint::black_box(&mut a[..]).fill(0.0);
        }
    };
    let mut fluid_field = new_fluid();
    written_zero_field(&mut fluid_field);
    let mut split_nop = new_fluid();
    written_zero_field(&mut split_nop);
    let force = [0.0, 0.0, sim.units().body_force];
    // The split step without coupling, over the planes the capsule's split step holds now
    // (taken once per block: the capsule moves a few planes during the run).
    let step_nop = |f: &mut Fluid<f32>, held: Option<capsim_lattice::PlaneSpan>| match held {
        Some(held) => {
            f.step_overlapped(force, held, &mut NoWork);
        }
        None => f.step(force),
    };
    // Warm-up: page faults, the cache box, the spreading plans.
    for _ in 0..10 {
        sim.step().expect("coupled step");
        fluid.step(force);
        fluid_field.step(force);
        step_nop(&mut split_nop, sim.held_planes());
    }
    let (mut tf, mut tff, mut tn, mut tp, mut ts) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    // Paired blocks lie next to each other: fluid, split_nop, split (the share and the two
    // parts of the extra time), then the old reference and the plain step. Each block
    // starts with WARM untimed steps: the block before it stepped another fluid, whose
    // populations push this one's out of the caches; a running scene never pays that (in
    // session 17 the share read 29–33 % with the split step alone right after the same
    // scene's plain step, and 37 % once every variant came after another one).
    let block = |pool, step: &mut (dyn FnMut() + Send)| timed_block(steps, pool, step);
    let pools = [&fluid, &split_nop, sim.fluid(), &fluid_field].map(Fluid::thread_pool);
    for _ in 0..rounds {
        tf.push(block(pools[0].clone(), &mut || fluid.step(force)));
        let held = sim.held_planes();
        tn.push(block(pools[1].clone(), &mut || {
            step_nop(&mut split_nop, held)
        }));
        sim.set_overlap(true);
        ts.push(block(pools[2].clone(), &mut || {
            sim.step().expect("coupled step")
        }));
        tff.push(block(pools[3].clone(), &mut || fluid_field.step(force)));
        sim.set_overlap(false);
        tp.push(block(pools[2].clone(), &mut || {
            sim.step().expect("coupled step")
        }));
    }
    let best = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let (fluid_best_ms, split_best_ms) = (best(&tf), best(&ts));
    let paired = |a: &[f64], b: &[f64], f: fn(f64, f64) -> f64| -> Vec<f64> {
        a.iter().zip(b).map(|(&x, &y)| f(x, y)).collect()
    };
    let share = |x: f64, y: f64| 1.0 - x / y;
    let diff = |x: f64, y: f64| y - x;
    let shares = paired(&tf, &ts, share);
    let share_split_paired_quartiles = [
        quantile(shares.clone(), 0.25),
        quantile(shares.clone(), 0.75),
    ];
    let share_split_paired = median(shares);
    let share_split_paired_field_reference = median(paired(&tff, &ts, share));
    let split_structure_ms = median(paired(&tf, &tn, diff));
    let coupling_cost_ms = median(paired(&tn, &ts, diff));
    let (fluid_ms, fluid_field_ms, split_nop_ms, plain_ms, split_ms) =
        (median(tf), median(tff), median(tn), median(tp), median(ts));
    CoupledResult {
        resolution,
        markers: sim.positions().len(),
        fluid_nodes: sim.fluid_nodes(),
        lattice: if sim.fluid().geometry().mirror_y.is_some() {
            "half".into()
        } else {
            "whole".into()
        },
        threads,
        steps_per_block: steps,
        rounds,
        fluid_ms,
        fluid_field_ms,
        split_nop_ms,
        plain_ms,
        split_ms,
        share_plain: 1.0 - fluid_ms / plain_ms,
        share_split: 1.0 - fluid_ms / split_ms,
        fluid_best_ms,
        split_best_ms,
        share_split_best: 1.0 - fluid_best_ms / split_best_ms,
        share_split_paired,
        share_split_paired_quartiles,
        share_split_paired_field_reference,
        split_structure_ms,
        coupling_cost_ms,
    }
}

/// The capsule diameters of the report (12, 16, 32; quick: 8) at the largest thread count.
pub fn measure_all(threads: &[usize], quick: bool) -> Vec<CoupledResult> {
    let t = threads.iter().copied().max().unwrap_or(1);
    if quick {
        return vec![measure(8.0, t, 20, 2)];
    }
    // (diameter, steps per block, rounds): about 0.2 s per block at d0 = 12 and 16; at
    // d0 = 32 more, shorter rounds (0.06 s blocks) for the paired statistic.
    [(12.0, 600, 9), (16.0, 300, 9), (32.0, 20, 27)]
        .iter()
        .map(|&(d, steps, rounds)| measure(d, t, steps, rounds))
        .collect()
}

/// One coupling option at one capsule diameter: the split step's time and its non-fluid
/// share against the fluid alone, paired round by round ([`measure_options`]).
#[derive(Debug, Clone, Serialize)]
pub struct OptionResult {
    /// What differs from the default scene.
    pub option: String,
    /// Nodes per capsule diameter.
    pub resolution: f64,
    /// Threads.
    pub threads: usize,
    /// Rounds (blocks per variant).
    pub rounds: usize,
    /// Split step, median over the rounds, ms.
    pub split_ms: f64,
    /// Median over the rounds of 1 − fluid / split within the round.
    pub share_split_paired: f64,
    /// Lower and upper quartile of the same.
    pub share_split_paired_quartiles: [f64; 2],
    /// Median over the rounds of split − split of the default options, ms (negative:
    /// faster than the default).
    pub against_default_ms: f64,
}

/// The coupling options a user can trade accuracy for speed with (speed here; their errors
/// are measured in docs/accuracy.md): the default (Peskin 4-point, rk4-linear), Roma's
/// 3-point kernel, explicit Euler, and both. At `resolution`, split step, blocks of all
/// variants and of the fluid alone alternated as in [`measure`].
pub fn measure_options(
    resolution: f64,
    threads: usize,
    steps: usize,
    rounds: usize,
) -> Vec<OptionResult> {
    use capsim_capsule::{Integrator, Kernel};
    let base = CapsuleParams {
        resolution,
        r0_over_r: 0.45,
        threads,
        ..Default::default()
    };
    let options = [
        ("default (Peskin 4-point kernel, rk4-linear)", base),
        (
            "Roma 3-point kernel",
            CapsuleParams {
                kernel: Kernel::Roma3,
                ..base
            },
        ),
        (
            "explicit Euler",
            CapsuleParams {
                integrator: Integrator::Euler,
                ..base
            },
        ),
        (
            "Roma 3-point kernel and explicit Euler",
            CapsuleParams {
                kernel: Kernel::Roma3,
                integrator: Integrator::Euler,
                ..base
            },
        ),
    ];
    let mut sims: Vec<CapsuleInTube<f32>> = options
        .iter()
        .map(|(_, p)| {
            let mut sim = CapsuleInTube::<f32>::new(*p).expect("the option's scene builds");
            sim.set_overlap(true);
            sim.set_simd_trial(false);
            sim
        })
        .collect();
    let mut fluid = Fluid::<f32>::new(
        sims[0].fluid().geometry().clone(),
        *sims[0].fluid().config(),
    )
    .expect("fluid");
    let force = [0.0, 0.0, sims[0].units().body_force];
    for _ in 0..10 {
        fluid.step(force);
        for sim in &mut sims {
            sim.step().expect("coupled step");
        }
    }
    let block = |pool, step: &mut (dyn FnMut() + Send)| timed_block(steps, pool, step);
    let mut tf = Vec::with_capacity(rounds);
    let mut ts = vec![Vec::with_capacity(rounds); sims.len()];
    for _ in 0..rounds {
        tf.push(block(fluid.thread_pool(), &mut || fluid.step(force)));
        for (sim, t) in sims.iter_mut().zip(ts.iter_mut()) {
            t.push(block(sim.fluid().thread_pool(), &mut || {
                sim.step().expect("coupled step")
            }));
        }
    }
    options
        .iter()
        .zip(&ts)
        .map(|((name, _), t)| {
            let shares: Vec<f64> = tf.iter().zip(t).map(|(f, s)| 1.0 - f / s).collect();
            OptionResult {
                option: (*name).into(),
                resolution,
                threads,
                rounds,
                split_ms: median(t.clone()),
                share_split_paired: median(shares.clone()),
                share_split_paired_quartiles: [
                    quantile(shares.clone(), 0.25),
                    quantile(shares, 0.75),
                ],
                against_default_ms: median(t.iter().zip(&ts[0]).map(|(a, b)| a - b).collect()),
            }
        })
        .collect()
}
