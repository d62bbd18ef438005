//! Node velocities of the fluid over many runs of consecutive x (one z-plane of the
//! interpolation's box): the interpolation's node evaluation.
//!
//! # Run by run, in registers (the default since session 13)
//! `Fluid::density_velocity` evaluates one node: a division for its coordinates, 19
//! neighbour computations after an odd step of the AA pattern and 19 loads from 19 arrays
//! 3 MB apart (at d0 = 32). [`runs_blocks`] takes one run (about 10 nodes at d0 = 32: 941
//! runs and 9 608 nodes per step) at a time in blocks of 8 nodes: for each population one
//! 8-lane load and conversion to f64, then adds into ρ − 1 and the non-zero components of
//! j, all in registers; the lines of the run two ahead are requested meanwhile (into L2: 0.30–0.31
//! against 0.35–0.36 ms without, one comparison). About 5× fewer
//! instructions than the passes below; on one thread at d0 = 32 the evaluation phase fell
//! from 0.47–0.49 to 0.30–0.31 ms (`examples/coupled`, alternated with
//! `CAPSIM_MOMENTS=passes`).
//!
//! # One pass per population (session 7, `CAPSIM_MOMENTS=passes`)
//! [`runs_passes`] sweeps the runs of a plane once per population, so the loads of one pass
//! go through one array in increasing address order (rows of a plane are `nx` values apart),
//! a pattern the L2 streamer prefetches; the partial sums Σ g_i, Σ c_i g_i wait in the
//! output slots (L1) between passes. It was chosen against a node-by-node version that
//! waited for up to 19 misses per node with no stream for the prefetcher; but it multiplies
//! every c_ia, zeros included, and pays a run's loop overhead 19 times (3.3 M instructions
//! per step at d0 = 32 under callgrind, about 340 per node).
//!
//! Over a run, population i of consecutive nodes lies at consecutive addresses in either
//! layout (after an odd step at the neighbour along −c_i: the same shift for the whole run,
//! since x is never periodic and fluid nodes never lie on the box faces x = 0, nx − 1).
//!
//! # Bit-identical
//! Each node receives the operations of `collision::moments` and `Fluid::density_velocity`
//! in the same order (ρ − 1 = Σ g_i and j = Σ c_i g_i in f64 over i = 0..19, with 1·g = g
//! exactly, then (j + F/2)/ρ with F the uniform force plus the node's force field); Rust
//! never contracts a multiply and an add into an FMA, so the values are those of the
//! scalar path bit for bit, at every SIMD level. [`runs_blocks`] leaves out the terms with
//! c_ia = 0 (an exact zero changes no sum: both forms start at +0) and adds or subtracts
//! where c_ia = ±1 (c·g = ±g exactly): the same values for finite populations. A
//! non-finite population gives a non-finite velocity in both (all NaN in the blocks), so a
//! blow-up still reaches the marker-speed check.

use capsim_lattice::d3q19::{opposite, C, Q};
use capsim_lattice::{Real, SimdLevel};

use crate::interpolate::{FluidVelocity, NodeRun};

/// Most runs per call (the caller batches a plane's runs; the bases live on the stack).
pub(crate) const RUN_BATCH: usize = 256;

/// Hint that `f[k]` (of `len` values at `f`) will be read soon, with the cache-level hint
/// `HINT` (`_MM_HINT_T0`: into L1; `_MM_HINT_T1`: into L2, for a run's 19 streams of lines,
/// which would overflow L1's fill buffers). No effect on the values; out-of-range `k` is
/// ignored.
#[inline(always)]
fn prefetch<const HINT: i32, T>(f: *const T, len: usize, k: usize) {
    #[cfg(target_arch = "x86_64")]
    if k < len {
        // SAFETY: `_mm_prefetch` never faults, and the pointer is inside the storage.
        unsafe { std::arch::x86_64::_mm_prefetch::<HINT>(f.add(k) as *const i8) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (f, len, k);
}

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::{_MM_HINT_T0 as L1, _MM_HINT_T1 as L2};
#[cfg(not(target_arch = "x86_64"))]
const L1: i32 = 0;
#[cfg(not(target_arch = "x86_64"))]
const L2: i32 = 0;

/// [`crate::VelocitySource::velocity_runs`] of the fluid (at most [`RUN_BATCH`] runs).
pub(crate) fn velocity_runs<T: Real>(
    src: &FluidVelocity<'_, T>,
    runs: &[NodeRun],
    out: &mut [[f64; 4]],
) {
    assert!(runs.len() <= RUN_BATCH, "at most RUN_BATCH runs per call");
    let simd = src.fluid.simd();
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: the lattice's SimdLevel is at most what the CPU supports (it is detected,
        // and CAPSIM_SIMD can only lower it).
        match simd {
            SimdLevel::Avx512 => return unsafe { runs_avx512(src, runs, out) },
            SimdLevel::Avx2 => return unsafe { runs_avx2(src, runs, out) },
            SimdLevel::Baseline => {}
        }
    }
    let _ = simd;
    runs_impl(src, runs, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw")]
unsafe fn runs_avx512<T: Real>(src: &FluidVelocity<'_, T>, runs: &[NodeRun], out: &mut [[f64; 4]]) {
    runs_impl(src, runs, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn runs_avx2<T: Real>(src: &FluidVelocity<'_, T>, runs: &[NodeRun], out: &mut [[f64; 4]]) {
    runs_impl(src, runs, out)
}

/// Lanes of one block of [`runs_blocks`]: one AVX-512 register of f64.
const BLOCK: usize = 8;

// The block's reads past a run rely on the storage's padding of `LANES` values.
const _: () = assert!(BLOCK <= capsim_lattice::kernel::LANES);

/// Runs ahead whose population lines [`runs_blocks`] requests.
const AHEAD: usize = 2;

/// Run by run, in blocks of [`BLOCK`] nodes: the 19 populations of a block are summed in
/// registers (ρ − 1 and the non-zero components of j, structure of arrays), then the block's
/// velocities are written. Each run's 19 start addresses are computed once and the lines of
/// the run [`AHEAD`] runs later are requested while this one is summed, so its loads do not
/// wait for memory one by one. A partial block reads past its run only where the reads stay
/// in their rows (they are then written before this phase, see the safety note inside);
/// near the end of a row it reads only the run's lanes and fills the others with zeros, since
/// past the row may lie a plane the sweep is writing meanwhile. The same sums in the same order as [`runs_passes`] (terms with
/// c_ia = 0 left out, c_ia = ±1 an add or a subtract), so the same velocities bit for bit
/// for finite populations; where ρ is not finite every component is NaN (the reference
/// gets a NaN through 0·∞ in at least one component).
#[inline(always)]
fn runs_blocks<T: Real>(src: &FluidVelocity<'_, T>, runs: &[NodeRun], out: &mut [[f64; 4]]) {
    let fluid = src.fluid;
    let geom = fluid.geometry();
    let slot = geom.box_nodes();
    let (f, f_len, odd) = fluid.population_ptr();
    let nx = geom.nx;
    // After an odd step population i of node n sits in slot ī of the neighbour n − c_i:
    // opposite(i)·slot + n − (c_ix + nx (c_iy + ny c_iz)) when neither y nor z wraps (y in
    // 1..ny − 1, z in 1..nz − 1; x never wraps), else `neighbor_xyz` resolves the wrap. The
    // same indices, with one add per population instead of a neighbour computation
    // (session 15).
    let plane = (nx * geom.ny) as isize;
    let shift: [isize; Q] = std::array::from_fn(|i| {
        let c = C[i];
        (opposite(i) * slot) as isize
            - (c[0] as isize + nx as isize * c[1] as isize + plane * c[2] as isize)
    });
    let bases = |r: &NodeRun| -> [usize; Q] {
        let [x, y, z] = r.coords;
        if !odd {
            std::array::from_fn(|i| i * slot + r.node)
        } else if (1..geom.ny - 1).contains(&y) && (1..geom.nz - 1).contains(&z) {
            std::array::from_fn(|i| (r.node as isize + shift[i]) as usize)
        } else {
            std::array::from_fn(|i| opposite(i) * slot + geom.neighbor_xyz(x, y, z, i, -1))
        }
    };
    let mut ring = [[0usize; Q]; AHEAD + 1];
    for (k, r) in runs.iter().take(AHEAD).enumerate() {
        ring[k] = bases(r);
    }
    let uniform = src.uniform_force;
    let field = src.force_field;
    for (k, r) in runs.iter().enumerate() {
        if let Some(ahead) = runs.get(k + AHEAD) {
            let b = bases(ahead);
            for &bi in &b {
                prefetch::<L2, T>(f, f_len, bi);
                prefetch::<L2, T>(f, f_len, bi + ahead.len - 1);
            }
            ring[(k + AHEAD) % (AHEAD + 1)] = b;
        }
        let b = ring[k % (AHEAD + 1)];
        let mut start = 0;
        while start < r.len {
            let lanes = (r.len - start).min(BLOCK);
            // Whether all 8 lanes may be read: the block's reads start at x − c_ix ≤ x + 1,
            // so with x + start + BLOCK < nx every population's 8 values lie in one row of
            // the plane it is read from (see the safety note below).
            let whole = lanes == BLOCK || r.coords[0] + start + BLOCK < nx;
            let mut rho = [0.0f64; BLOCK];
            let mut j = [[0.0f64; BLOCK]; 3];
            // One population: the direction is a constant in each expansion, so the tests
            // of c_ia fold away; `$load` reads the block's 8 values of that population.
            macro_rules! add {
                ($load:ident; $($i:literal)*) => {$({
                    const CI: [i32; 3] = C[$i];
                    let at = b[$i] + start;
                    assert!(at + BLOCK <= f_len, "population read out of the storage");
                    let g: [f64; BLOCK] = $load(at);
                    for l in 0..BLOCK {
                        rho[l] += g[l];
                    }
                    for (a, ja) in j.iter_mut().enumerate() {
                        match CI[a] {
                            1 => (0..BLOCK).for_each(|l| ja[l] += g[l]),
                            -1 => (0..BLOCK).for_each(|l| ja[l] -= g[l]),
                            _ => {}
                        }
                    }
                })*};
            }
            // SAFETY (both loaders): in bounds (checked above; the storage is padded by
            // LANES ≥ BLOCK values). The run's own nodes are not written meanwhile (the
            // caller's contract, `Overlap::concurrent`). With `whole` a partial block also
            // reads up to 7 values past the run, in the same row: each is population i of a
            // node q of the run's plane or population ī of q itself, which only q's or
            // q − c_i's sweep or q's wall link writes, all in the held planes and done
            // before this phase (the rest sweep's deferred links of the held edge planes
            // write their own nodes' locations). A read that could leave the row, and so
            // the plane, takes only the run's lanes; the others are zeros.
            let full = |at: usize| -> [f64; BLOCK] {
                let g = unsafe { std::slice::from_raw_parts(f.add(at), BLOCK) };
                std::array::from_fn(|l| g[l].to_f64())
            };
            let part = |at: usize| -> [f64; BLOCK] {
                let g = unsafe { std::slice::from_raw_parts(f.add(at), lanes) };
                std::array::from_fn(|l| if l < lanes { g[l].to_f64() } else { 0.0 })
            };
            if whole {
                add!(full; 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18);
            } else {
                add!(part; 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18);
            }
            for l in 0..lanes {
                let n = r.node + start + l;
                let force = match field {
                    None => uniform,
                    Some(ff) => std::array::from_fn(|a| uniform[a] + ff[a][n].to_f64()),
                };
                let rho = 1.0 + rho[l];
                // A non-finite population makes the reference's velocity non-finite through
                // 0·∞ = NaN in a component the blocks leave out; without this an infinite
                // rest population would give u = 0 here and hide a blow-up.
                out[r.at + start + l] = if rho.is_finite() {
                    [
                        (j[0][l] + 0.5 * force[0]) / rho,
                        (j[1][l] + 0.5 * force[1]) / rho,
                        (j[2][l] + 0.5 * force[2]) / rho,
                        0.0,
                    ]
                } else {
                    [f64::NAN, f64::NAN, f64::NAN, 0.0]
                };
            }
            start += lanes;
        }
    }
}

/// Which evaluation [`runs_impl`] takes (`CAPSIM_MOMENTS=passes` for the passes per
/// population, for comparisons). Read once.
fn use_blocks() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("CAPSIM_MOMENTS").map_or(true, |v| v != "passes"))
}

/// The node velocities of `runs`: [`runs_blocks`] or [`runs_passes`].
#[inline(always)]
fn runs_impl<T: Real>(src: &FluidVelocity<'_, T>, runs: &[NodeRun], out: &mut [[f64; 4]]) {
    if use_blocks() {
        runs_blocks(src, runs, out)
    } else {
        runs_passes(src, runs, out)
    }
}

/// The passes: zero the sums, one sweep per population, then the velocity per node.
#[inline(always)]
fn runs_passes<T: Real>(src: &FluidVelocity<'_, T>, runs: &[NodeRun], out: &mut [[f64; 4]]) {
    let fluid = src.fluid;
    let geom = fluid.geometry();
    let slot = geom.box_nodes();
    // Raw storage: this may run while the fluid sweeps its other planes (the concurrent
    // phase of a split step), so only the runs read here become slices.
    let (f, f_len, odd) = fluid.population_ptr();
    let load = |b: usize, len: usize| -> &[T] {
        assert!(b + len <= f_len, "population read out of the storage");
        // SAFETY: in bounds (checked), and these nodes are not written meanwhile (the
        // caller's contract: the interior of the held planes, `Overlap::concurrent`).
        unsafe { std::slice::from_raw_parts(f.add(b), len) }
    };
    for r in runs {
        out[r.at..r.at + r.len].fill([0.0; 4]);
    }
    // Where population i of each run starts (after an odd step: at the neighbours).
    let base = |i: usize, r: &NodeRun| {
        if odd {
            let [x, y, z] = r.coords;
            opposite(i) * slot + geom.neighbor_xyz(x, y, z, i, -1)
        } else {
            i * slot + r.node
        }
    };
    let mut cur = [0usize; RUN_BATCH];
    let mut next = [0usize; RUN_BATCH];
    for (b, r) in cur.iter_mut().zip(runs) {
        *b = base(0, r);
    }
    for i in 0..Q {
        if i + 1 < Q {
            for (b, r) in next.iter_mut().zip(runs) {
                *b = base(i + 1, r);
            }
        }
        // [ρ − 1, jx, jy, jz] += [1, c_ix, c_iy, c_iz] g_i.
        let c = [1.0, C[i][0] as f64, C[i][1] as f64, C[i][2] as f64];
        for (k, (&b, r)) in cur.iter().zip(runs).enumerate() {
            // Prefetch run k of the next pass while this one is summed, one run at a time
            // (a burst of all of them fills the line-fill buffers and stalls).
            if i + 1 < Q {
                prefetch::<L1, T>(f, f_len, next[k]);
                prefetch::<L1, T>(f, f_len, next[k] + r.len - 1);
            }
            let sums = &mut out[r.at..r.at + r.len];
            for (s, &g) in sums.iter_mut().zip(load(b, r.len)) {
                let g = g.to_f64();
                for a in 0..4 {
                    s[a] += c[a] * g;
                }
            }
        }
        std::mem::swap(&mut cur, &mut next);
    }
    let uniform = src.uniform_force;
    let field = src.force_field;
    for r in runs {
        for (k, s) in out[r.at..r.at + r.len].iter_mut().enumerate() {
            let n = r.node + k;
            let force = match field {
                None => uniform,
                Some(ff) => std::array::from_fn(|a| uniform[a] + ff[a][n].to_f64()),
            };
            let rho = 1.0 + s[0];
            *s = [
                (s[1] + 0.5 * force[0]) / rho,
                (s[2] + 0.5 * force[1]) / rho,
                (s[3] + 0.5 * force[2]) / rho,
                0.0,
            ];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use capsim_lattice::{Fluid, FluidConfig, Geometry};

    /// A blow-up is not hidden: an infinite population of a node (the rest one, which the
    /// blocks leave out of every j component, and a moving one) gives a velocity with no
    /// finite component from the blocks, and a non-finite one from the reference; the
    /// neighbours of the node stay finite and equal.
    #[test]
    fn an_infinite_population_gives_a_non_finite_velocity() {
        let geom = Geometry::tube(8.0, [0.31, 0.27], 6).unwrap();
        let mut fluid = Fluid::<f32>::new(geom.clone(), FluidConfig::default()).unwrap();
        fluid.set_equilibrium(|_, _, _| [0.0, 0.0, 1e-2]);
        let (x, y, z) = (8, 8, 3);
        let n = geom.index(x, y, z);
        assert!(geom.fluid[n]);
        let slot = geom.box_nodes();
        for i in [0usize, 5] {
            let mut state = fluid.save_state();
            // Even layout (set_equilibrium): population i of node n at i·slot + n.
            state.f[i * slot + n] = f32::INFINITY;
            let mut f2 = Fluid::<f32>::new(geom.clone(), FluidConfig::default()).unwrap();
            f2.restore_state(&state).unwrap();
            let src = FluidVelocity::new(&f2, [0.0; 3]);
            let runs = [NodeRun {
                node: n - 2,
                coords: [x - 2, y, z],
                len: 5,
                at: 0,
            }];
            let mut out = vec![[0.0; 4]; 5];
            runs_blocks(&src, &runs, &mut out);
            assert!(
                out[2][..3].iter().all(|v| v.is_nan()),
                "i = {i}: {:?}",
                out[2]
            );
            let want = f2.density_velocity(n, [0.0; 3]).1;
            assert!(want.iter().any(|v| !v.is_finite()), "i = {i}: {want:?}");
            for k in [0, 1, 3, 4] {
                let w = f2.density_velocity(n - 2 + k, [0.0; 3]).1;
                assert!(w.iter().all(|v| v.is_finite()));
                assert!(
                    (0..3).all(|c| out[k][c].to_bits() == w[c].to_bits()),
                    "k = {k}"
                );
            }
        }
    }

    /// Every node of many runs (lengths 1 to 19, one batch), after odd and even steps (the
    /// two layouts of the AA pattern), with and without a force field: the velocity of
    /// `Fluid::density_velocity`, bit for bit, from both evaluations.
    #[test]
    fn runs_are_the_node_velocities_bit_for_bit() {
        let geom = Geometry::tube(12.0, [0.31, 0.27], 10).unwrap();
        for with_field in [false, true] {
            let mut fluid = Fluid::<f32>::new(geom.clone(), FluidConfig::default()).unwrap();
            fluid.set_equilibrium(|x, y, z| {
                let (x, y, z) = (x as f64, y as f64, z as f64);
                [
                    1e-3 * (0.3 * y).sin(),
                    -2e-3 * (0.2 * z).cos(),
                    1e-2 * (1.0 + 0.1 * x),
                ]
            });
            if with_field {
                fluid.enable_force_field();
                let ff = fluid.force_field_mut().unwrap();
                for (a, f) in ff.iter_mut().enumerate() {
                    for (n, v) in f.iter_mut().enumerate() {
                        *v = 1e-6 * ((n * (a + 3)) % 17) as f32;
                    }
                }
            }
            let uniform = [0.0, 0.0, 1e-5];
            for step in 0..2 {
                fluid.step(uniform);
                let src = FluidVelocity::new(&fluid, uniform);
                // Runs of fluid nodes along x in every row of a few planes: z = 0 and 9 (the
                // periodic seam, where the odd-step bases take the neighbour computation) and
                // z = 4 (the offset table).
                let mut runs = Vec::new();
                let mut at = 0;
                for z in [0, 4, 9] {
                    for y in 0..geom.ny {
                        let row: Vec<usize> = (0..geom.nx)
                            .filter(|&x| geom.fluid[geom.index(x, y, z)])
                            .collect();
                        let Some(&first) = row.first() else { continue };
                        let len = (row.len() % 19 + 1).min(row.len());
                        // Odd rows end their run at the row's last fluid node, so that the
                        // blocks near the wall take the partial reads.
                        let x0 = if y % 2 == 1 {
                            row[row.len() - len]
                        } else {
                            first
                        };
                        runs.push(NodeRun {
                            node: geom.index(x0, y, z),
                            coords: [x0, y, z],
                            len,
                            at,
                        });
                        at += len;
                    }
                }
                assert!(runs.len() > 40 && runs.len() <= RUN_BATCH, "{}", runs.len());
                // Both evaluations, whatever CAPSIM_MOMENTS says.
                let mut out = vec![[f64::NAN; 4]; at];
                let mut passes = vec![[f64::NAN; 4]; at];
                let mut simd = vec![[f64::NAN; 4]; at];
                runs_blocks(&src, &runs, &mut out);
                runs_passes(&src, &runs, &mut passes);
                // The copy compiled for this CPU's SIMD level, as the coupling calls it.
                velocity_runs(&src, &runs, &mut simd);
                for r in &runs {
                    for k in r.at..r.at + r.len {
                        for b in [passes[k], simd[k]] {
                            let a = out[k];
                            assert!(
                                (0..3).all(|c| a[c].to_bits() == b[c].to_bits()),
                                "{a:?} {b:?}"
                            );
                        }
                    }
                }
                for r in &runs {
                    for k in 0..r.len {
                        let n = r.node + k;
                        let force = match fluid.force_field() {
                            None => uniform,
                            Some(ff) => std::array::from_fn(|a| uniform[a] + ff[a][n] as f64),
                        };
                        let want = fluid.density_velocity(n, force).1;
                        let got = out[r.at + k];
                        for a in 0..3 {
                            assert_eq!(
                                got[a].to_bits(),
                                want[a].to_bits(),
                                "step {step}, field {with_field}, node {n}, component {a}"
                            );
                        }
                    }
                }
            }
        }
    }
}
