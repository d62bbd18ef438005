//! Node-velocity cache over the markers' bounding box (a [`Frame`]: support plus margin),
//! and the three passes of one interpolation: mark the support nodes, evaluate the distinct
//! ones in memory order, interpolate every marker from the cache.
//!
//! # Layout
//! * `entries`: one `[ux, uy, uz, χ]` per box node (32 bytes; 2 MB at d0 = 32, in L2). χ is 1
//!   at a fluid node and 0 at a solid one; a solid entry stays `[0; 4]` for the life of the
//!   box, a fluid entry's velocity is valid where its `have` bit is set in this generation.
//!   With the χ lane, one 4-lane multiply–add per support node gives the row sums of Σ w u
//!   and Σ_fluid w (separable: Σ_{k,j} φ_j φ_k Σ_i φ_i, see `sum_fast`) without a branch on
//!   the node type; adding the exact zeros of a solid node to a sum leaves it unchanged, so
//!   the result is bit-identical to the sum over fluid nodes alone (the plain sum of test
//!   `bit_identical_across_threads_and_to_the_plain_sum`).
//! * Per box row (fixed y, z; x contiguous in the lattice), three bit masks of
//!   ⌈extent_x/64⌉ words: `fluid` (built with the box), `need` (support of the current stage,
//!   rebuilt per stage) and `have` (velocity cached in the row's generation `have_gen`).
//!
//! # Why three passes
//! Marking sets 4 bits in each of the 16 rows of a marker's support (instead of 64 stores of
//! a per-node stamp). Evaluating then walks each row's `need & !have & fluid` bits as
//! contiguous runs of x, and the run is handed to [`VelocitySource::velocity_run`]: the fluid
//! computes the 19-population moments of 8 nodes at once from contiguous loads
//! (`FluidVelocity`), one z-plane of the box per parallel task, and a plain source is called
//! exactly once per needed node. The interpolation itself then only reads the cache, so
//! markers are independent and run in parallel. Each marker's sum is computed by one thread
//! in the same order as before and each node velocity by the same operations as
//! `Fluid::density_velocity`, so the result is bit-identical for any number of threads.
//!
//! # Visiting order
//! The markers of an icosphere are numbered by subdivision level, so consecutive indices lie
//! all over the capsule: a parallel task of [`MARKER_CHUNK`] markers in index order reads
//! supports anywhere in the 2 MB cache, and half of them were evaluated (written) by the other
//! core. The interpolation therefore visits the markers in the order of their support's box
//! z-plane, then y, then x (`order`, refreshed every [`ORDER_REFRESH`] interpolations, when
//! the box is rebuilt and when the marker count changes). Each task then reads a compact slab
//! of the box, the one its own thread evaluated. Only the visiting order changes: each
//! marker's sum is the same, bit for bit. Measured at d0 = 32 (2562 markers, 2 threads): the
//! busy time per thread of the interpolation pass fell from 0.78 to 0.50 ms per step
//! (docs/performance.md, session 5).

use capsim_lattice::{Geometry, Shape};
use capsim_membrane::Vec3;
use rayon::prelude::*;
use std::mem::MaybeUninit;

use crate::frame::{axes, first, Frame};
use crate::interpolate::{IbmParams, InterpolationReport, NodeRun, VelocitySource, WallTreatment};
use crate::kernel::Kernel;
use crate::stencil::{wall_velocity, Weights, OUTSIDE};

/// Markers per parallel task (a marker costs ~0.2-1 µs; below this rayon's overhead shows).
const MARKER_CHUNK: usize = 64;

/// Interpolations between two refreshes of the visiting order (it only affects speed; a
/// capsule moves ≪ 1 Δx per step).
const ORDER_REFRESH: u32 = 16;

/// One marker's interpolated value and gradient, in visiting order before the scatter.
type Interpolated = (Vec3, [Vec3; 3]);

/// Runs per call of [`VelocitySource::velocity_runs`] (a box plane at d0 = 32 has ~100; the
/// batch lives on the stack, 48 bytes a run).
use crate::moments::RUN_BATCH;

/// A source's [`VelocitySource::velocity_runs`] as the evaluation calls it.
type RunEval<'a> = &'a dyn Fn(&[NodeRun], &mut [[f64; 4]]);

/// The first `queued` runs of a batch, every one of them written.
#[inline(always)]
pub(crate) fn batch(runs: &[MaybeUninit<NodeRun>], queued: usize) -> &[NodeRun] {
    let init = &runs[..queued];
    // SAFETY: the caller wrote slots 0..queued (`MaybeUninit<NodeRun>` has the layout of
    // `NodeRun`).
    unsafe { std::slice::from_raw_parts(init.as_ptr().cast::<NodeRun>(), init.len()) }
}

/// The velocity cache of a [`crate::Scratch`].
#[derive(Debug, Default, Clone)]
pub(crate) struct NodeCache {
    frame: Frame,
    /// Mask words per box row.
    words: usize,
    /// `[ux, uy, uz, χ]` per box node (x fastest).
    entries: Vec<[f64; 4]>,
    /// Fluid nodes, per row.
    fluid: Vec<u64>,
    /// Support nodes of the markers of the current stage, per row.
    need: Vec<u64>,
    /// Nodes whose velocity is cached, per row, valid if `have_gen[row] == generation`.
    have: Vec<u64>,
    have_gen: Vec<u32>,
    /// Fluid generation (bumped whenever the field may have changed).
    pub(crate) generation: u32,
    /// Marker indices in visiting order (see the module docs), its sort keys, the box it
    /// was sorted in and the interpolations since.
    order: Vec<u32>,
    order_keys: Vec<u64>,
    order_frame: Frame,
    order_age: u32,
    /// The interpolated values in visiting order.
    ordered: Vec<Interpolated>,
    /// The positions, kernel and lattice size of the last [`NodeCache::prepare`] in this
    /// generation (valid while `prepared_valid`): preparing them again finds every node
    /// cached and changes nothing.
    prepared: Vec<Vec3>,
    prepared_key: (Kernel, [usize; 3]),
    prepared_valid: bool,
}

/// True when every solid node carries zero velocity (a tube, or a channel with walls at
/// rest): the solid entries of the cache are then the nodes' wall velocities.
fn walls_at_rest(geom: &Geometry) -> bool {
    match geom.shape {
        Shape::Tube { .. } => true,
        Shape::Channel {
            velocity_lo,
            velocity_hi,
            ..
        } => velocity_lo == [0.0; 3] && velocity_hi == [0.0; 3],
    }
}

impl NodeCache {
    /// Invalidates every cached velocity (the fluid may have changed).
    pub(crate) fn new_generation(&mut self) {
        self.prepared_valid = false;
        if self.generation == u32::MAX {
            self.have_gen.iter_mut().for_each(|g| *g = 0);
            self.generation = 0;
        }
        self.generation += 1;
    }

    /// Whether the velocity of box node `lx` of box row `row` is cached in this generation.
    #[inline]
    fn has(&self, row: usize, lx: usize) -> bool {
        self.have_gen[row] == self.generation
            && self.have[row * self.words + lx / 64] >> (lx % 64) & 1 == 1
    }

    /// Rebuilds the box around the support of `positions` (+ margin). Allocates only when
    /// the box grows beyond every earlier one.
    fn rebuild(&mut self, kernel: Kernel, geom: &Geometry, positions: &[Vec3]) {
        self.frame = Frame::fit(kernel, geom, positions);
        let [ex, ey, ez] = self.frame.extent;
        let (size, _) = axes(geom);
        self.words = ex.div_ceil(64);
        let rows = ey * ez;
        self.entries.clear();
        self.entries.resize(self.frame.len(), [0.0; 4]);
        self.fluid.clear();
        self.fluid.resize(rows * self.words, 0);
        for lz in 0..ez {
            let z = self.frame.lattice(2, lz, size[2]);
            for ly in 0..ey {
                let y = self.frame.lattice(1, ly, size[1]);
                let row = ly + ey * lz;
                let n0 = geom.index(self.frame.origin[0], y, z);
                for lx in 0..ex {
                    if geom.fluid[n0 + lx] {
                        self.entries[lx + ex * row][3] = 1.0;
                        self.fluid[row * self.words + lx / 64] |= 1 << (lx % 64);
                    }
                }
            }
        }
        self.need.clear();
        self.need.resize(rows * self.words, 0);
        self.have.clear();
        self.have.resize(rows * self.words, 0);
        self.have_gen.clear();
        self.have_gen.resize(rows, 0);
        // Row generations restart at 0; generations start at 1.
        if self.generation == 0 {
            self.generation = 1;
        }
    }

    /// Sets the `need` bits of the support of every marker (serial: 16 rows of a few bits
    /// per marker, cheaper than any hand-off); false if a support node is not in the box.
    fn mark(&mut self, kernel: Kernel, geom: &Geometry, positions: &[Vec3]) -> bool {
        self.mark_with(kernel, geom, positions, true)
    }

    /// [`NodeCache::mark`], with or without the fast path for supports wholly in the box
    /// (`fast`; false, the node-by-node coordinates of `Frame::support_general` for every
    /// marker, only in the test that compares the two).
    #[inline(always)]
    fn mark_with(
        &mut self,
        kernel: Kernel,
        geom: &Geometry,
        positions: &[Vec3],
        fast: bool,
    ) -> bool {
        let (ey, words) = (self.frame.extent[1], self.words);
        let width = kernel.support();
        let all = (1u64 << width) - 1;
        self.need.iter_mut().for_each(|w| *w = 0);
        for &p in positions {
            let f = first(kernel, p);
            // Almost every marker: the whole support in the box, rows of `width` bits from
            // the first box coordinates (the bits the loop below sets, test
            // `marking_fast_path_is_the_general_one`; session 16).
            if let Some([lx, ly, lz]) = self.frame.support_start(geom, f, width).filter(|_| fast) {
                let (word, shift) = (lx / 64, lx % 64);
                let low = all << shift;
                let first = (ly + ey * lz) * words + word;
                let need = &mut self.need[..];
                if shift + width <= 64 {
                    // The row's bits in one word: `width` rows of `width` planes (the
                    // kernels are 4, 3 and 2 nodes wide; the loop covers any other).
                    match width {
                        4 => or_rows::<4>(need, first, ey * words, words, low),
                        3 => or_rows::<3>(need, first, ey * words, words, low),
                        2 => or_rows::<2>(need, first, ey * words, words, low),
                        _ => {
                            for k in 0..width {
                                for j in 0..width {
                                    need[first + (ey * k + j) * words] |= low;
                                }
                            }
                        }
                    }
                } else {
                    let high = all >> (64 - shift);
                    for k in 0..width {
                        for j in 0..width {
                            let w = first + (ey * k + j) * words;
                            need[w] |= low;
                            need[w + 1] |= high;
                        }
                    }
                }
                continue;
            }
            // Without `fast`, the node-by-node coordinates too (the test's reference).
            let l = if fast {
                self.frame.support(geom, f, width)
            } else {
                self.frame.support_general(geom, f, width)
            };
            let Some(l) = l else {
                return false;
            };
            // The valid x of a support are consecutive (x is bounded, never periodic).
            let Some(i0) = (0..width).find(|&i| l[0][i] != OUTSIDE) else {
                continue;
            };
            let count = (i0..width).take_while(|&i| l[0][i] != OUTSIDE).count();
            let (lx, bits) = (l[0][i0], (1u64 << count) - 1);
            let (word, shift) = (lx / 64, lx % 64);
            // A row's bits, in its word and (rarely) the next one, the same for every row.
            let (low, high) = (
                bits << shift,
                (shift + count > 64).then(|| bits >> (64 - shift)),
            );
            for k in 0..width {
                let plane = ey * l[2][k];
                for j in 0..width {
                    if l[1][j] == OUTSIDE {
                        continue;
                    }
                    let w = (l[1][j] + plane) * words + word;
                    self.need[w] |= low;
                    if let Some(high) = high {
                        self.need[w + 1] |= high;
                    }
                }
            }
        }
        true
    }

    /// Evaluates the needed fluid nodes not yet cached in this generation, one z-plane of
    /// the box per task: the plane's runs of contiguous x go to
    /// [`VelocitySource::velocity_runs`] in batches of [`RUN_BATCH`]. Returns the number of
    /// velocities evaluated.
    fn evaluate<S: VelocitySource>(&mut self, geom: &Geometry, source: &S) -> usize {
        let [ex, ey, _] = self.frame.extent;
        let plane = ex * ey;
        if plane == 0 {
            return 0;
        }
        let (frame, words, generation) = (self.frame, self.words, self.generation);
        let (size, _) = axes(geom);
        let (need, fluid) = (&self.need, &self.fluid);
        let sweep = move |lz: usize,
                          entries: &mut [[f64; 4]],
                          have: &mut [u64],
                          have_gen: &mut [u32],
                          eval: RunEval<'_>| {
            let z = frame.lattice(2, lz, size[2]);
            let mut count = 0;
            // Not zeroed: a plane fills a few dozen of the 256 slots (12 kB zeroed per plane
            // and step was 0.5 M instructions of memset per step at d0 = 32), and only the
            // first `queued`, each written just before, are ever read (`batch`).
            let mut runs = [const { MaybeUninit::<NodeRun>::uninit() }; RUN_BATCH];
            let mut queued = 0;
            let flush = |runs: &[NodeRun], entries: &mut [[f64; 4]]| {
                eval(runs, entries);
                for r in runs {
                    entries[r.at..r.at + r.len]
                        .iter_mut()
                        .for_each(|e| e[3] = 1.0);
                }
            };
            for ly in 0..ey {
                let row = ly + ey * lz;
                let need = &need[row * words..(row + 1) * words];
                if need.iter().all(|&w| w == 0) {
                    continue;
                }
                let have = &mut have[ly * words..(ly + 1) * words];
                if have_gen[ly] != generation {
                    have_gen[ly] = generation;
                    have.iter_mut().for_each(|w| *w = 0);
                }
                let y = frame.lattice(1, ly, size[1]);
                for w in 0..words {
                    let todo = need[w] & !have[w];
                    have[w] |= todo;
                    let mut bits = todo & fluid[row * words + w];
                    count += bits.count_ones() as usize;
                    while bits != 0 {
                        let s = bits.trailing_zeros() as usize;
                        let len = (bits >> s).trailing_ones() as usize;
                        let lx = 64 * w + s;
                        let x = frame.origin[0] + lx;
                        runs[queued].write(NodeRun {
                            node: geom.index(x, y, z),
                            coords: [x, y, z],
                            len,
                            at: ly * ex + lx,
                        });
                        queued += 1;
                        if queued == RUN_BATCH {
                            flush(batch(&runs, queued), entries);
                            queued = 0;
                        }
                        bits &= if s + len == 64 { 0 } else { !0u64 << (s + len) };
                    }
                }
            }
            if queued > 0 {
                flush(batch(&runs, queued), entries);
            }
            count
        };
        let rows_have = ey * words;
        match source.sync_source().filter(|_| in_rayon_pool()) {
            Some(sync) => self
                .entries
                .par_chunks_mut(plane)
                .zip(self.have.par_chunks_mut(rows_have))
                .zip(self.have_gen.par_chunks_mut(ey))
                .enumerate()
                .map(|(lz, ((e, h), g))| {
                    sweep(lz, e, h, g, &|runs, out| sync.velocity_runs(runs, out))
                })
                .sum(),
            None => self
                .entries
                .chunks_mut(plane)
                .zip(self.have.chunks_mut(rows_have))
                .zip(self.have_gen.chunks_mut(ey))
                .enumerate()
                .map(|(lz, ((e, h), g))| {
                    sweep(lz, e, h, g, &|runs, out| source.velocity_runs(runs, out))
                })
                .sum(),
        }
    }

    /// U at one marker from the cache (every fluid node of its support is cached), and with
    /// `GRAD` its gradient ∂U/∂X_a (a = x, y, z) from the kernel derivatives:
    /// ∂U/∂X_a = Σ u(x) φ′(X_a − x_a) Π_{b≠a} φ(X_b − x_b). The value takes the same
    /// operations in the same order as the uncached sum: bit-identical to it, with or
    /// without `GRAD`. A support inside the lattice takes the branch-free 4-lane sum of
    /// [`NodeCache::sum_fast`] if it has no solid node, or if `fast` (the walls are at rest
    /// and the rule is not [`WallTreatment::Image`]: a solid node's value is then 0).
    #[inline(always)]
    fn interpolate_one<const GRAD: bool>(
        &self,
        geom: &Geometry,
        params: &IbmParams,
        fast: bool,
        p: Vec3,
        report: &mut InterpolationReport,
    ) -> (Vec3, [Vec3; 3]) {
        let (s, dw) = if GRAD {
            Weights::with_derivatives(params.kernel, p)
        } else {
            (
                Weights::new(params.kernel, p),
                [[0.0; crate::kernel::MAX_SUPPORT]; 3],
            )
        };
        let l = self
            .frame
            .support(geom, s.first, s.width)
            .expect("marked in this stage");
        let inside = (0..s.width).all(|i| l[0][i] != OUTSIDE && l[1][i] != OUTSIDE);
        let sum = match s.width {
            4 if inside => self.sum_fast::<GRAD, 4>(params, fast, &s, &l, &dw, report),
            3 if inside => self.sum_fast::<GRAD, 3>(params, fast, &s, &l, &dw, report),
            2 if inside => self.sum_fast::<GRAD, 2>(params, fast, &s, &l, &dw, report),
            _ => None,
        };
        sum.unwrap_or_else(|| self.sum_general::<GRAD>(geom, params, &s, &l, &dw, report))
    }

    /// The sum of [`NodeCache::interpolate_one`] when every support node is in the box, for
    /// a kernel of width `W`, with no branch on the node type. `None` if the support has a
    /// solid node and not `solid_ok` (a solid node then needs its wall or image velocity:
    /// [`NodeCache::sum_general`]). Every rule takes this sum away from walls, so they agree
    /// there bit for bit.
    ///
    /// * The value, separably: per support row (j, k) the row sum R = Σ_i φ_i [u, χ]_i, then
    ///   acc = Σ_{k,j} (φ_j φ_k) R in row order (the order of
    ///   [`NodeCache::sum_general`] and of the tests' plain sum). A solid node adds exact
    ///   zeros (+0 to a sum that started at +0), so U and Σ_fluid w are bit-identical to the
    ///   sums over fluid nodes of [`NodeCache::sum_general`], whose wall part is +0. One
    ///   multiply–add per node instead of two, and a dependency chain of W + W² additions
    ///   instead of W³ (measured in docs/performance.md, session 7).
    /// * The gradient, separably from the same row sums R and R′ = Σ_i φ′_i [u, χ]_i:
    ///   ∂x = Σ φ_j φ_k R′, ∂y = Σ φ′_j φ_k R, ∂z = Σ φ_j φ′_k R: 3 instead of 12
    ///   multiply–adds per node. The same sum in another order, so it differs from the
    ///   node-by-node one of [`NodeCache::sum_general`] by round-off only (≈1e-16 relative;
    ///   the tests for linear fields hold to 1e-13).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn sum_fast<const GRAD: bool, const W: usize>(
        &self,
        params: &IbmParams,
        solid_ok: bool,
        s: &Weights,
        l: &[[usize; crate::kernel::MAX_SUPPORT]; 3],
        dw: &[[f64; crate::kernel::MAX_SUPPORT]; 3],
        report: &mut InterpolationReport,
    ) -> Option<(Vec3, [Vec3; 3])> {
        let [ex, ey, _] = self.frame.extent;
        let mut acc = [0.0; 4];
        let mut dacc = [[0.0; 4]; 3];
        let mut near_wall = false;
        let mut solid = false;
        #[cfg(target_arch = "x86_64")]
        if GRAD && W == 4 && has_avx2() {
            let mut at = [0usize; 16];
            for k in 0..4 {
                for j in 0..4 {
                    at[4 * k + j] = ex * (l[1][j] + ey * l[2][k]) + l[0][0];
                }
            }
            assert!(
                at.iter().all(|&a| a + 4 <= self.entries.len()),
                "support in the box"
            );
            // SAFETY: the CPU has AVX2 (checked); every row's 4 entries are in bounds.
            (acc, dacc, solid, near_wall) =
                unsafe { rows4_grad_avx2(&self.entries, &at, &s.w, dw) };
        } else {
            self.rows_plain::<GRAD, W>(s, l, dw, &mut acc, &mut dacc, &mut solid, &mut near_wall);
        }
        #[cfg(not(target_arch = "x86_64"))]
        self.rows_plain::<GRAD, W>(s, l, dw, &mut acc, &mut dacc, &mut solid, &mut near_wall);
        if solid && !solid_ok {
            return None;
        }
        if near_wall {
            report.markers_near_wall += 1;
        }
        let fluid_w = acc[3];
        if fluid_w == 0.0 {
            report.markers_without_fluid += 1;
            return Some((Vec3::ZERO, [Vec3::ZERO; 3]));
        }
        let vec = |v: &[f64; 4]| Vec3::new(v[0], v[1], v[2]);
        Some(match params.wall {
            WallTreatment::WallVelocity | WallTreatment::Image => {
                (vec(&acc), dacc.each_ref().map(vec))
            }
            WallTreatment::Renormalize => {
                let v = [acc[0] / fluid_w, acc[1] / fluid_w, acc[2] / fluid_w];
                // Quotient rule: ∂(Σ u w / Σ w) = (Σ u ∂w − U Σ ∂w)/Σ w.
                let grad = std::array::from_fn(|a| {
                    Vec3::new(
                        (dacc[a][0] - v[0] * dacc[a][3]) / fluid_w,
                        (dacc[a][1] - v[1] * dacc[a][3]) / fluid_w,
                        (dacc[a][2] - v[2] * dacc[a][3]) / fluid_w,
                    )
                });
                (Vec3::new(v[0], v[1], v[2]), grad)
            }
        })
    }

    /// The row sums of [`NodeCache::sum_fast`] in plain Rust (any width, with or without the
    /// gradient): per support row R = Σ_i φ_i e_i (and R′ with φ′), accumulated as documented
    /// there; `solid` if a support node is solid, `near_wall` if one has a positive weight.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn rows_plain<const GRAD: bool, const W: usize>(
        &self,
        s: &Weights,
        l: &[[usize; crate::kernel::MAX_SUPPORT]; 3],
        dw: &[[f64; crate::kernel::MAX_SUPPORT]; 3],
        acc: &mut [f64; 4],
        dacc: &mut [[f64; 4]; 3],
        solid: &mut bool,
        near_wall: &mut bool,
    ) {
        let [ex, ey, _] = self.frame.extent;
        for k in 0..W {
            for j in 0..W {
                let wjk = s.w[1][j] * s.w[2][k];
                // The x of a support are consecutive: one slice per row.
                let at = ex * (l[1][j] + ey * l[2][k]) + l[0][0];
                let e: &[[f64; 4]; W] = self.entries[at..at + W].try_into().expect("W entries");
                let mut r = [0.0; 4];
                let mut rd = [0.0; 4];
                for i in 0..W {
                    for c in 0..4 {
                        r[c] += s.w[0][i] * e[i][c];
                    }
                    if GRAD {
                        for c in 0..4 {
                            rd[c] += dw[0][i] * e[i][c];
                        }
                    }
                    if e[i][3] == 0.0 {
                        *solid = true;
                        *near_wall |= s.w[0][i] * wjk > 0.0;
                    }
                }
                for c in 0..4 {
                    acc[c] += wjk * r[c];
                }
                if GRAD {
                    let (gy, gz) = (dw[1][j] * s.w[2][k], s.w[1][j] * dw[2][k]);
                    for c in 0..4 {
                        dacc[0][c] += wjk * rd[c];
                        dacc[1][c] += gy * r[c];
                        dacc[2][c] += gz * r[c];
                    }
                }
            }
        }
    }

    /// The sum of [`NodeCache::interpolate_one`] for any wall rule and support: fluid and
    /// wall parts apart, solid and out-of-lattice nodes with the wall (or image) velocity.
    fn sum_general<const GRAD: bool>(
        &self,
        geom: &Geometry,
        params: &IbmParams,
        s: &Weights,
        l: &[[usize; crate::kernel::MAX_SUPPORT]; 3],
        dw: &[[f64; crate::kernel::MAX_SUPPORT]; 3],
        report: &mut InterpolationReport,
    ) -> (Vec3, [Vec3; 3]) {
        let [ex, ey, _] = self.frame.extent;
        let mut u = [0.0; 3];
        let mut wall = [0.0; 3];
        let mut fluid_w = 0.0;
        // GRAD: Σ v ∂w/∂X_a over fluid nodes (du), the same for the wall part (dwall), and
        // Σ ∂w/∂X_a over fluid nodes (dfluid_w, for the renormalized treatment).
        let mut du = [[0.0; 3]; 3];
        let mut dwall = [[0.0; 3]; 3];
        let mut dfluid_w = [0.0; 3];
        let mut near_wall = false;
        for k in 0..s.width {
            for j in 0..s.width {
                let wjk = s.w[1][j] * s.w[2][k];
                let row = if l[1][j] == OUTSIDE {
                    OUTSIDE
                } else {
                    ex * (l[1][j] + ey * l[2][k])
                };
                // Row sums of the fluid part (the separable order of `sum_fast`).
                let mut ru = [0.0; 3];
                let mut rw = 0.0;
                for i in 0..s.width {
                    let w = s.w[0][i] * wjk;
                    let g = if GRAD {
                        [
                            dw[0][i] * wjk,
                            s.w[0][i] * dw[1][j] * s.w[2][k],
                            s.w[0][i] * s.w[1][j] * dw[2][k],
                        ]
                    } else {
                        [0.0; 3]
                    };
                    let e = if row == OUTSIDE || l[0][i] == OUTSIDE {
                        None
                    } else {
                        Some(&self.entries[row + l[0][i]])
                    };
                    match e {
                        Some(e) if e[3] != 0.0 => {
                            let v = [e[0], e[1], e[2]];
                            ru[0] += s.w[0][i] * v[0];
                            ru[1] += s.w[0][i] * v[1];
                            ru[2] += s.w[0][i] * v[2];
                            rw += s.w[0][i];
                            if GRAD {
                                for a in 0..3 {
                                    for c in 0..3 {
                                        du[a][c] += g[a] * v[c];
                                    }
                                    dfluid_w[a] += g[a];
                                }
                            }
                        }
                        _ if w > 0.0 || (GRAD && g.iter().any(|&x| x != 0.0)) => {
                            near_wall |= w > 0.0;
                            let node = [
                                s.first[0] + i as i64,
                                s.first[1] + j as i64,
                                s.first[2] + k as i64,
                            ];
                            let v = match params.wall {
                                WallTreatment::Image => self.image_velocity(geom, node),
                                _ => wall_velocity(geom, node[0]),
                            };
                            wall[0] += w * v[0];
                            wall[1] += w * v[1];
                            wall[2] += w * v[2];
                            if GRAD {
                                for a in 0..3 {
                                    for c in 0..3 {
                                        dwall[a][c] += g[a] * v[c];
                                    }
                                }
                            }
                        }
                        _ => {}
                    }
                }
                for c in 0..3 {
                    u[c] += wjk * ru[c];
                }
                fluid_w += wjk * rw;
            }
        }
        if near_wall {
            report.markers_near_wall += 1;
        }
        let vec = |v: [f64; 3]| Vec3::new(v[0], v[1], v[2]);
        if fluid_w == 0.0 {
            report.markers_without_fluid += 1;
            // Pure wall support: the weights sum to 1, so this is the wall velocity.
            return (vec(wall), dwall.map(vec));
        }
        match params.wall {
            WallTreatment::WallVelocity | WallTreatment::Image => (
                vec([u[0] + wall[0], u[1] + wall[1], u[2] + wall[2]]),
                std::array::from_fn(|a| vec(std::array::from_fn(|c| du[a][c] + dwall[a][c]))),
            ),
            WallTreatment::Renormalize => {
                let v = [u[0] / fluid_w, u[1] / fluid_w, u[2] / fluid_w];
                // Quotient rule: ∂(Σ u w / Σ w) = (Σ u ∂w − U Σ ∂w)/Σ w.
                let grad = std::array::from_fn(|a| {
                    vec(std::array::from_fn(|c| {
                        (du[a][c] - v[c] * dfluid_w[a]) / fluid_w
                    }))
                });
                (vec(v), grad)
            }
        }
    }

    /// Image velocity of the solid (or out-of-lattice) node at unwrapped lattice coordinates
    /// `node`: 2 u_wall − u(x′) with x′ the mirror point across the wall, u(x′) bilinear in
    /// the plane normal to the tube axis (x in a channel: linear) from cached fluid nodes of
    /// this generation. Falls back to the wall velocity when x′ is not surrounded by such
    /// nodes (deep inside the wall, or outside the cached box).
    fn image_velocity(&self, geom: &Geometry, node: [i64; 3]) -> [f64; 3] {
        let uw = wall_velocity(geom, node[0]);
        let (size, periodic) = axes(geom);
        let entry = |c: [i64; 3]| -> Option<[f64; 3]> {
            let mut l = [0usize; 3];
            for a in 0..3 {
                let n = size[a] as i64;
                let w = if periodic[a] {
                    c[a].rem_euclid(n)
                } else if (0..n).contains(&c[a]) {
                    c[a]
                } else {
                    return None;
                };
                l[a] = self.frame.local(a, w as usize, size[a])?;
            }
            let row = l[1] + self.frame.extent[1] * l[2];
            let e = &self.entries[l[0] + self.frame.extent[0] * row];
            (self.has(row, l[0]) && e[3] != 0.0).then_some([e[0], e[1], e[2]])
        };
        let mirror: Option<[f64; 3]> = match geom.shape {
            Shape::Tube { radius, axis } => {
                let (dx, dy) = (node[0] as f64 - axis[0], node[1] as f64 - axis[1]);
                let r = dx.hypot(dy);
                let rm = 2.0 * radius - r;
                if r <= radius || rm <= 0.0 {
                    None
                } else {
                    let (mx, my) = (axis[0] + dx * rm / r, axis[1] + dy * rm / r);
                    let (x0, y0) = (mx.floor(), my.floor());
                    let (fx, fy) = (mx - x0, my - y0);
                    // Bilinear over the available fluid neighbours, renormalized (near the
                    // wall one of the four is often solid).
                    let mut u = [0.0; 3];
                    let mut wsum = 0.0;
                    for (ox, oy, w) in [
                        (0, 0, (1.0 - fx) * (1.0 - fy)),
                        (1, 0, fx * (1.0 - fy)),
                        (0, 1, (1.0 - fx) * fy),
                        (1, 1, fx * fy),
                    ] {
                        if w == 0.0 {
                            continue;
                        }
                        if let Some(v) = entry([x0 as i64 + ox, y0 as i64 + oy, node[2]]) {
                            (0..3).for_each(|a| u[a] += w * v[a]);
                            wsum += w;
                        }
                    }
                    // Below a quarter of the bilinear weight only the far corners of the cell
                    // are fluid, and their average would misplace the image: use the wall
                    // velocity instead (the default rule's value for this node).
                    (wsum >= 0.25).then(|| u.map(|c| c / wsum))
                }
            }
            Shape::Channel { x_lo, x_hi, .. } => {
                let x = node[0] as f64;
                let xw = if x < 0.5 * (x_lo + x_hi) { x_lo } else { x_hi };
                let mx = 2.0 * xw - x;
                let x0 = mx.floor();
                let f = mx - x0;
                let a = entry([x0 as i64, node[1], node[2]]);
                let b = if f > 0.0 {
                    entry([x0 as i64 + 1, node[1], node[2]])
                } else {
                    Some([0.0; 3])
                };
                match (a, b) {
                    (Some(a), Some(b)) => {
                        Some(std::array::from_fn(|c| (1.0 - f) * a[c] + f * b[c]))
                    }
                    _ => None,
                }
            }
        };
        match mirror {
            Some(m) => std::array::from_fn(|c| 2.0 * uw[c] - m[c]),
            None => uw,
        }
    }

    /// Mark the support of `positions` (rebuilding the box if a support node falls outside
    /// it) and evaluate the marked nodes not yet cached. Returns the velocities evaluated.
    /// Called again in the same generation with the same positions (bit for bit), kernel and
    /// lattice, it returns 0 at once: the marks and the cached nodes would be the same.
    pub(crate) fn prepare<S: VelocitySource>(
        &mut self,
        source: &S,
        positions: &[Vec3],
        geom: &Geometry,
        params: &IbmParams,
    ) -> usize {
        // The split step prepares the positions before the sweep ends (`prepare_advection`),
        // then interpolates them (`advect_prepared`), which prepares them again: same
        // generation, same positions, so the marks and the cached nodes are the same, and
        // the second marking and scan are skipped (0.38 M instructions per step at d0 = 32).
        let same = |a: &Vec3, b: &Vec3| {
            a.x.to_bits() == b.x.to_bits()
                && a.y.to_bits() == b.y.to_bits()
                && a.z.to_bits() == b.z.to_bits()
        };
        let key = (params.kernel, [geom.nx, geom.ny, geom.nz]);
        if self.prepared_valid
            && self.prepared_key == key
            && self.prepared.len() == positions.len()
            && self.prepared.iter().zip(positions).all(|(a, b)| same(a, b))
        {
            return 0;
        }
        if self.frame.is_empty() || !self.mark(params.kernel, geom, positions) {
            self.rebuild(params.kernel, geom, positions);
            let ok = self.mark(params.kernel, geom, positions);
            debug_assert!(ok, "the rebuilt box holds every support node");
        }
        let evaluated = self.evaluate(geom, source);
        self.prepared.clear();
        self.prepared.extend_from_slice(positions);
        self.prepared_key = key;
        self.prepared_valid = true;
        evaluated
    }

    /// One interpolation with the current generation: mark, evaluate, interpolate in
    /// parallel.
    pub(crate) fn interpolate<S: VelocitySource>(
        &mut self,
        velocities: &mut [Vec3],
        source: &S,
        positions: &[Vec3],
        geom: &Geometry,
        params: &IbmParams,
    ) -> InterpolationReport {
        self.interpolate_into::<false, _, _>(
            velocities,
            |o, v, _| *o = v,
            source,
            positions,
            geom,
            params,
        )
    }

    /// [`NodeCache::interpolate`] plus the gradient: `out[k]` = [U, ∂U/∂x, ∂U/∂y, ∂U/∂z] at
    /// marker k.
    pub(crate) fn interpolate_with_gradient<S: VelocitySource>(
        &mut self,
        out: &mut [[Vec3; 4]],
        source: &S,
        positions: &[Vec3],
        geom: &Geometry,
        params: &IbmParams,
    ) -> InterpolationReport {
        self.interpolate_into::<true, _, _>(
            out,
            |o, v, g| *o = [v, g[0], g[1], g[2]],
            source,
            positions,
            geom,
            params,
        )
    }

    /// Mark, evaluate, then interpolate every marker (in parallel inside a pool) and hand
    /// its value (and with `GRAD` its gradient) to `put` for its output slot.
    fn interpolate_into<const GRAD: bool, O, S: VelocitySource>(
        &mut self,
        out: &mut [O],
        put: impl Fn(&mut O, Vec3, [Vec3; 3]),
        source: &S,
        positions: &[Vec3],
        geom: &Geometry,
        params: &IbmParams,
    ) -> InterpolationReport {
        let nodes_evaluated = self.prepare(source, positions, geom, params);
        self.refresh_order(params.kernel, geom, positions);
        let fast = walls_at_rest(geom) && params.wall != WallTreatment::Image;
        let mut ordered = std::mem::take(&mut self.ordered);
        ordered.resize(positions.len(), (Vec3::ZERO, [Vec3::ZERO; 3]));
        let this = &*self;
        let avx2 = has_avx2();
        let chunk = |(out, idx): (&mut [Interpolated], &[u32])| {
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: the CPU has AVX2 (checked at run time).
                return unsafe { this.chunk_avx2::<GRAD>(geom, params, fast, out, idx, positions) };
            }
            let _ = avx2;
            this.chunk::<GRAD>(geom, params, fast, out, idx, positions)
        };
        let mut report = if in_rayon_pool() {
            ordered
                .par_chunks_mut(MARKER_CHUNK)
                .zip(this.order.par_chunks(MARKER_CHUNK))
                .map(chunk)
                .reduce(InterpolationReport::default, add_reports)
        } else {
            ordered
                .chunks_mut(MARKER_CHUNK)
                .zip(this.order.chunks(MARKER_CHUNK))
                .map(chunk)
                .fold(InterpolationReport::default(), add_reports)
        };
        for (&(v, g), &k) in ordered.iter().zip(&self.order) {
            put(&mut out[k as usize], v, g);
        }
        self.ordered = ordered;
        report.nodes_evaluated = nodes_evaluated;
        report
    }

    /// Re-sorts the visiting order (module docs) when it is [`ORDER_REFRESH`] interpolations
    /// old, the box changed or the marker count changed. Allocation-free at a fixed marker
    /// count.
    fn refresh_order(&mut self, kernel: Kernel, geom: &Geometry, positions: &[Vec3]) {
        self.order_age += 1;
        if self.order.len() == positions.len()
            && self.order_frame == self.frame
            && self.order_age < ORDER_REFRESH
        {
            return;
        }
        self.order_age = 0;
        self.order_frame = self.frame;
        let (size, periodic) = axes(geom);
        let frame = self.frame;
        // Box coordinate of the first support node per axis, clamped into 10 bits (the key
        // only orders: a larger coordinate just sorts last, which costs speed, not values).
        let local = |a: usize, c: i64| -> u64 {
            let n = size[a] as i64;
            let c = if periodic[a] {
                c.rem_euclid(n) as usize
            } else {
                c.clamp(0, n - 1) as usize
            };
            frame.local(a, c, size[a]).unwrap_or(0).min(1023) as u64
        };
        self.order_keys.clear();
        self.order_keys
            .extend(positions.iter().enumerate().map(|(k, &p)| {
                let f = first(kernel, p);
                let key = (local(2, f[2]) << 20) | (local(1, f[1]) << 10) | local(0, f[0]);
                (key << 32) | k as u64
            }));
        self.order_keys.sort_unstable();
        self.order.clear();
        self.order
            .extend(self.order_keys.iter().map(|&k| (k & 0xffff_ffff) as u32));
    }

    /// Interpolates the markers `idx` (positions from `positions`) into `out`, in the order
    /// of `idx` (one parallel task).
    #[inline(always)]
    fn chunk<const GRAD: bool>(
        &self,
        geom: &Geometry,
        params: &IbmParams,
        fast: bool,
        out: &mut [Interpolated],
        idx: &[u32],
        positions: &[Vec3],
    ) -> InterpolationReport {
        let mut r = InterpolationReport::default();
        for (o, &k) in out.iter_mut().zip(idx) {
            *o = self.interpolate_one::<GRAD>(geom, params, fast, positions[k as usize], &mut r);
        }
        r
    }

    /// [`NodeCache::chunk`] compiled for AVX2: the 4-lane sums of [`NodeCache::sum_fast`]
    /// become single instructions (the default x86-64 target has 2-lane SSE2). The values
    /// are the same: IEEE operations, no contraction into FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn chunk_avx2<const GRAD: bool>(
        &self,
        geom: &Geometry,
        params: &IbmParams,
        fast: bool,
        out: &mut [Interpolated],
        idx: &[u32],
        positions: &[Vec3],
    ) -> InterpolationReport {
        self.chunk::<GRAD>(geom, params, fast, out, idx, positions)
    }

    /// Nodes of the current box (diagnostics).
    pub(crate) fn box_nodes(&self) -> usize {
        self.entries.len()
    }
}

/// ORs `bits` into word `first + k·plane + j·row` of `need` for k, j < W: the marking of a
/// support of width W wholly in the box whose row bits lie in one word.
#[inline(always)]
fn or_rows<const W: usize>(need: &mut [u64], first: usize, plane: usize, row: usize, bits: u64) {
    assert!(
        first + (W - 1) * (plane + row) < need.len(),
        "support in the box"
    );
    for k in 0..W {
        for j in 0..W {
            need[first + k * plane + j * row] |= bits;
        }
    }
}

/// Sum of two per-chunk reports (the node count is set once by the caller).
fn add_reports(a: InterpolationReport, b: InterpolationReport) -> InterpolationReport {
    InterpolationReport {
        nodes_evaluated: 0,
        markers_near_wall: a.markers_near_wall + b.markers_near_wall,
        markers_without_fluid: a.markers_without_fluid + b.markers_without_fluid,
    }
}

/// Whether the CPU has AVX2 (the detection is cached by the standard library).
#[inline]
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// True on a worker of a rayon pool (the caller's `pool.install`). Outside one, every loop
/// here runs serially on the calling thread: rayon's global pool is never started, so a
/// one-thread simulation (the FMU's default) spawns no thread at all.
pub(crate) fn in_rayon_pool() -> bool {
    rayon::current_thread_index().is_some()
}

/// The row sums of [`NodeCache::sum_fast`] for the 4-point kernel with the gradient, in AVX2
/// registers: per row (j, k), R = Σ_i φ_i e_i and R′ = Σ_i φ′_i e_i, 4 lanes [ux, uy, uz, χ],
/// each a multiply then an add in i order from +0 (no FMA), then acc += (φ_j φ_k) R,
/// dacc_x += (φ_j φ_k) R′, dacc_y += (φ′_j φ_k) R, dacc_z += (φ_j φ′_k) R in row order: the
/// operations of [`NodeCache::rows_plain`] lane for lane, so the same values bit for bit
/// (test `avx2_rows_are_the_plain_rows`). `at[4k + j]` is the first entry of row (j, k); `w`
/// and `dw` the stencil's weights and derivatives per axis. Returns (acc, dacc, solid,
/// near_wall) as `rows_plain` leaves them. Session 13: LLVM's own vectorization of the plain
/// loops mixed scalar, 2- and 4-lane operations with shuffles.
///
/// # Safety
/// The CPU must have AVX2, and `entries[at[r] .. at[r] + 4]` must be in bounds.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::type_complexity)]
unsafe fn rows4_grad_avx2(
    entries: &[[f64; 4]],
    at: &[usize; 16],
    w: &[[f64; crate::kernel::MAX_SUPPORT]; 3],
    dw: &[[f64; crate::kernel::MAX_SUPPORT]; 3],
) -> ([f64; 4], [[f64; 4]; 3], bool, bool) {
    use std::arch::x86_64::*;
    let wx = [0, 1, 2, 3].map(|i| _mm256_set1_pd(w[0][i]));
    let dwx = [0, 1, 2, 3].map(|i| _mm256_set1_pd(dw[0][i]));
    let mut acc = _mm256_setzero_pd();
    let mut dacc = [_mm256_setzero_pd(); 3];
    // The smallest entry per lane: its χ lane is 0 if a support node is solid (χ ∈ {0, 1}).
    // One vector minimum per node instead of a compare and branch; the rare support with a
    // solid node takes the scalar flags below.
    let mut lowest = _mm256_set1_pd(1.0);
    let p = entries.as_ptr() as *const f64;
    for k in 0..4 {
        for j in 0..4 {
            let wjk = w[1][j] * w[2][k];
            let row = p.add(4 * at[4 * k + j]);
            let mut r = _mm256_setzero_pd();
            let mut rd = _mm256_setzero_pd();
            for i in 0..4 {
                let e = _mm256_loadu_pd(row.add(4 * i));
                r = _mm256_add_pd(r, _mm256_mul_pd(wx[i], e));
                rd = _mm256_add_pd(rd, _mm256_mul_pd(dwx[i], e));
                lowest = _mm256_min_pd(lowest, e);
            }
            let (gy, gz) = (dw[1][j] * w[2][k], w[1][j] * dw[2][k]);
            acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_set1_pd(wjk), r));
            dacc[0] = _mm256_add_pd(dacc[0], _mm256_mul_pd(_mm256_set1_pd(wjk), rd));
            dacc[1] = _mm256_add_pd(dacc[1], _mm256_mul_pd(_mm256_set1_pd(gy), r));
            dacc[2] = _mm256_add_pd(dacc[2], _mm256_mul_pd(_mm256_set1_pd(gz), r));
        }
    }
    let out = |v: __m256d| {
        let mut a = [0.0; 4];
        _mm256_storeu_pd(a.as_mut_ptr(), v);
        a
    };
    let (mut solid, mut near_wall) = (false, false);
    // Exact because χ is only ever 0 or 1 (written at the box's rebuild and at each
    // evaluation), never NaN: `vminpd` returns its second operand when either is NaN, so a
    // NaN entry after a χ = 0 one could hide it.
    if out(lowest)[3] <= 0.0 {
        for k in 0..4 {
            for j in 0..4 {
                let wjk = w[1][j] * w[2][k];
                let row = p.add(4 * at[4 * k + j]);
                for i in 0..4 {
                    if *row.add(4 * i + 3) == 0.0 {
                        solid = true;
                        near_wall |= w[0][i] * wjk > 0.0;
                    }
                }
            }
        }
    }
    (out(acc), dacc.map(out), solid, near_wall)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::interpolate::FluidVelocity;
    use capsim_lattice::{Fluid, FluidConfig};

    /// The marking's fast path sets the bits of the node-by-node loop, for markers anywhere
    /// in a tube (against its wall, across the periodic seam, in a box that wraps it) and in
    /// a channel (periodic y).
    #[test]
    fn marking_fast_path_is_the_general_one() {
        let tube = Geometry::tube(9.0, [0.31, 0.27], 12).unwrap();
        let channel = Geometry::channel(10, 8, 12, [0.0; 3], [0.0; 3]).unwrap();
        // (lattice, centre, half-widths of the cloud): the tube's cloud reaches its wall and
        // beyond, the channel's its walls; both cross the periodic seam in z.
        for (geom, centre, half) in [
            (&tube, [9.5, 9.5, 6.0], [9.5, 9.5, 8.0]),
            (&channel, [5.5, 4.0, 6.0], [5.5, 6.0, 8.0]),
        ] {
            let mut state = 12345u64;
            let mut next = || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            };
            let (mut fast, mut general) = (0, 0);
            for round in 0..20 {
                // Every other round a small cloud, whose box does not span the period.
                let scale = if round % 2 == 0 { 1.0 } else { 0.3 };
                let positions: Vec<Vec3> = (0..200)
                    .map(|_| {
                        let c = |a: usize, r: f64| centre[a] + scale * half[a] * r;
                        Vec3::new(c(0, next()), c(1, next()), c(2, next()) + round as f64)
                    })
                    .collect();
                for kernel in [Kernel::Peskin4, Kernel::Roma3, Kernel::Hat2] {
                    let mut a = NodeCache::default();
                    a.rebuild(kernel, geom, &positions);
                    for &p in &positions {
                        match a
                            .frame
                            .support_start(geom, first(kernel, p), kernel.support())
                        {
                            Some(_) => fast += 1,
                            None => general += 1,
                        }
                    }
                    let mut b = a.clone();
                    assert_eq!(
                        a.mark_with(kernel, geom, &positions, true),
                        b.mark_with(kernel, geom, &positions, false)
                    );
                    assert_eq!(a.need, b.need, "round {round} {kernel:?}");
                    assert!(a.need.iter().any(|&w| w != 0));
                }
            }
            assert!(fast > 1000 && general > 1000, "{fast} {general}");
        }
    }

    /// The AVX2 row sums give the plain rows' acc, dacc, solid and near_wall bit for bit, for
    /// markers in the bulk and against the wall of a tube (solid support nodes), after a few
    /// steps of a sheared flow with a force field.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn avx2_rows_are_the_plain_rows() {
        if !has_avx2() {
            return;
        }
        let geom = Geometry::tube(9.0, [0.31, 0.27], 12).unwrap();
        let mut fluid = Fluid::<f32>::new(geom.clone(), FluidConfig::default()).unwrap();
        fluid.set_equilibrium(|x, y, z| {
            let (x, y, z) = (x as f64, y as f64, z as f64);
            [
                1e-3 * (0.3 * y).sin(),
                -2e-3 * (0.2 * z).cos(),
                1e-2 * (1.0 + 0.05 * x),
            ]
        });
        fluid.step([0.0, 0.0, 1e-5]);
        // Markers on a ring from the axis to the wall (r/R up to 0.99), along z.
        let positions: Vec<Vec3> = (0..200)
            .map(|k| {
                let t = k as f64 * 0.37;
                let r = 8.9 * (k % 20) as f64 / 19.0;
                Vec3::new(9.31 + r * t.cos(), 9.27 + r * t.sin(), 0.13 * k as f64)
            })
            .collect();
        let params = IbmParams::default();
        assert_eq!(params.kernel, Kernel::Peskin4);
        let mut scratch = crate::scratch::Scratch::new(&geom, positions.len(), params.kernel);
        let src = FluidVelocity::new(&fluid, [0.0, 0.0, 1e-5]);
        scratch.cache.prepare(&src, &positions, &geom, &params);
        let cache = &scratch.cache;
        let (mut solid_seen, mut checked) = (0, 0);
        for &p in &positions {
            let (s, dw) = Weights::with_derivatives(params.kernel, p);
            let l = cache.frame.support(&geom, s.first, s.width).unwrap();
            if !(0..4).all(|i| l[0][i] != OUTSIDE && l[1][i] != OUTSIDE) {
                continue;
            }
            let (mut acc, mut dacc, mut solid, mut near) = ([0.0; 4], [[0.0; 4]; 3], false, false);
            cache.rows_plain::<true, 4>(&s, &l, &dw, &mut acc, &mut dacc, &mut solid, &mut near);
            let [ex, ey, _] = cache.frame.extent;
            let at: [usize; 16] =
                std::array::from_fn(|r| ex * (l[1][r % 4] + ey * l[2][r / 4]) + l[0][0]);
            // SAFETY: AVX2 checked above; the rows are inside the box (support found).
            let (a2, d2, s2, n2) = unsafe { rows4_grad_avx2(&cache.entries, &at, &s.w, &dw) };
            let bits = |v: &[f64; 4]| v.map(f64::to_bits);
            assert_eq!(bits(&acc), bits(&a2), "{p:?}");
            for a in 0..3 {
                assert_eq!(bits(&dacc[a]), bits(&d2[a]), "{p:?} {a}");
            }
            assert_eq!((solid, near), (s2, n2), "{p:?}");
            solid_seen += solid as usize;
            checked += 1;
        }
        assert!(checked > 150 && solid_seen > 10, "{checked} {solid_seen}");
    }
}
