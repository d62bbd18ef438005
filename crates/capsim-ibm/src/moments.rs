//! Node velocities of the fluid over many runs of consecutive x (one z-plane of the
//! interpolation's box): the interpolation's node evaluation.
//!
//! # Why one pass per population
//! `Fluid::density_velocity` evaluates one node: a division for its coordinates, 19
//! neighbour computations after an odd step of the AA pattern and 19 loads from 19 arrays
//! 3 MB apart (at d0 = 32), which the fluid sweep has long evicted from L2. Node by node, or
//! run by run, every node waits for up to 19 cache misses at once and the hardware
//! prefetcher sees no stream (measured: 70 % of the samples of a vectorized run-by-run
//! version sat on the population load). Here the runs of a plane are swept once per
//! population, so the loads of one pass go through one array in increasing address order
//! (rows of a plane are `nx` values apart), a pattern the L2 streamer prefetches; the
//! partial sums Σ g_i, Σ c_i g_i wait in the output slots (L1) between passes.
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
//! scalar path bit for bit, at every SIMD level.

use capsim_lattice::d3q19::{opposite, C, Q};
use capsim_lattice::{Real, SimdLevel};

use crate::interpolate::{FluidVelocity, NodeRun};

/// Most runs per call (the caller batches a plane's runs; the bases live on the stack).
pub(crate) const RUN_BATCH: usize = 256;

/// Hint that `f[k]` (of `len` values at `f`) will be read soon (no effect on the values;
/// out-of-range `k` is ignored).
#[inline(always)]
fn prefetch<T>(f: *const T, len: usize, k: usize) {
    #[cfg(target_arch = "x86_64")]
    if k < len {
        // SAFETY: `_mm_prefetch` never faults, and the pointer is inside the storage.
        unsafe {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            _mm_prefetch::<_MM_HINT_T0>(f.add(k) as *const i8);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (f, len, k);
}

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

/// The passes: zero the sums, one sweep per population, then the velocity per node.
#[inline(always)]
fn runs_impl<T: Real>(src: &FluidVelocity<'_, T>, runs: &[NodeRun], out: &mut [[f64; 4]]) {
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
                prefetch(f, f_len, next[k]);
                prefetch(f, f_len, next[k] + r.len - 1);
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

    /// Every node of many runs (lengths 1 to 19, one batch), after odd and even steps (the
    /// two layouts of the AA pattern), with and without a force field: the velocity of
    /// `Fluid::density_velocity`, bit for bit.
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
                // Runs of fluid nodes along x in every row of a few planes.
                let mut runs = Vec::new();
                let mut at = 0;
                for z in [0, 4, 9] {
                    for y in 0..geom.ny {
                        let row: Vec<usize> = (0..geom.nx)
                            .filter(|&x| geom.fluid[geom.index(x, y, z)])
                            .collect();
                        let Some(&x0) = row.first() else { continue };
                        let len = (row.len() % 19 + 1).min(row.len());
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
                let mut out = vec![[f64::NAN; 4]; at];
                velocity_runs(&src, &runs, &mut out);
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
