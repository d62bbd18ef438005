//! Force spreading f(x) = Σ_k F_k δ_h(x − X_k) (Δx = 1: a force F in lattice force units
//! becomes a force density in force/Δx³), accumulated into the fluid's force field.
//!
//! # Near the wall
//! The weights of each marker are renormalized over the fluid nodes of its support,
//! f(x) = Σ_k F_k δ_h(x − X_k) / W_k with W_k = Σ_{fluid x} δ_h(x − X_k), so that no momentum
//! is put into solid nodes (where the fluid solver would ignore it) and Σ_x f = Σ_k F_k
//! exactly (to round-off). Away from walls W_k = 1 and this is the plain Peskin spreading.
//! A marker whose support holds no fluid node cannot spread; its force is reported in
//! [`SpreadReport::lost`] (a marker in that state has left the fluid, see
//! [`crate::markers_outside`]).
//!
//! # Plane-local accumulation
//! The spread works z-plane by z-plane of the box of the markers' support plus a margin
//! (kept while the markers stay inside it). Each task owns a contiguous range of box planes
//! and one dense buffer of three component planes (fx of every node of a box plane, then fy,
//! then fz, in the field's precision, about 19 kB at d0 = 32): it adds the contributions of
//! the plane's markers into the buffer, adds the buffer's written rows to the force field
//! once and zeroes them, then goes on to its next plane with the same buffer. Only fluid
//! nodes ever receive a contribution, so a row is added whole: a solid node adds +0 (the
//! field at a solid node is +0 whenever this crate wrote it: cleared to +0, never given a
//! contribution; a caller's −0 there would become +0). The buffer therefore stays in
//! L1/L2, whereas the scattered read–modify–writes on three lattice-sized arrays (and a
//! touched-node stamp each) of the former spread, or a box-sized buffer, miss the cache at
//! every step: the fluid sweep streams the whole lattice through it in between. The rows
//! written are remembered as an x-span per box row, which is what [`clear_spread`] zeroes.
//! The fluid weight W_k is summed over a bit mask of the box's fluid nodes (built with the
//! box) rather than the lattice's mask, for the same reason.
//!
//! Every fluid node receives the contributions T(F_k/W_k · w) of its markers in marker order
//! starting from +0, and the field (zero after [`clear_spread`]) receives the sum once:
//! bit-identical to adding the contributions into the field one by one (test
//! `spreading_is_bit_identical_across_threads_and_to_the_serial_sum`). Spreading twice without
//! a clear adds the second sum to the first (the same up to round-off).

use std::any::Any;

use capsim_lattice::{Geometry, Real};
use capsim_membrane::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::cache::in_rayon_pool;
use crate::error::IbmError;
use crate::frame::{axes, Frame};
use crate::interpolate::IbmParams;
use crate::kernel::MAX_SUPPORT;
use crate::scratch::{check_len, check_positions, Scratch};
use crate::stencil::{Weights, OUTSIDE};

/// What one spreading did (lattice force units).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SpreadReport {
    /// Σ_k F_k over all markers.
    pub marker_force: [f64; 3],
    /// Force of markers without any fluid node in their support (not spread).
    pub lost: [f64; 3],
    /// Markers whose weights were renormalized (support reaching solid nodes).
    pub renormalized: usize,
    /// Smallest fluid weight W_k among the markers that spread (1 away from walls).
    pub min_fluid_weight: f64,
}

/// One task of a spread: its index, its three component planes and the row spans of its
/// box planes.
type TaskSlices<'a, T> = (usize, (&'a mut [T], &'a mut [(u32, u32)]));

/// Flag in a span's `lo`: the row is written by the spread in progress.
const FRESH: u32 = 1 << 31;

/// Empty x-span of a box row (lo > hi, without the [`FRESH`] bit).
const NO_SPAN: (u32, u32) = (FRESH - 1, 0);

/// The spreading's part of a [`Scratch`]: the box and its fluid mask, the plane buffers (one
/// per task; one vector per field precision, only the one in use is ever sized), the written
/// span of every box row, and runs of natural indices written outside the current box (a
/// box rebuilt between a spread and its clear, or a force field adopted from a checkpoint).
#[derive(Debug, Clone, Default)]
pub(crate) struct SpreadBox {
    frame: Frame,
    /// Fluid nodes of each box row (y fastest, then z), one bit per x.
    fluid: Vec<u64>,
    words: usize,
    /// Per box row: [lo, hi) of its fluid nodes when they are contiguous (every row of a
    /// tube or a channel), else an empty range (the row's bits are then tested one by one).
    fluid_runs: Vec<(u32, u32)>,
    /// Per task, one box plane per force component (`fx` of every node of the plane, then
    /// `fy`, then `fz`; x fastest), in the field's precision.
    buf_f32: Vec<f32>,
    buf_f64: Vec<f64>,
    /// Per box row: x-span [lo, hi) written since the last clear.
    spans: Vec<(u32, u32)>,
    /// (first node, length) written since the last clear outside the spans.
    runs: Vec<(usize, usize)>,
    /// Fluid nodes in the runs (the spans' are counted when asked: [`SpreadBox::touched`]).
    run_nodes: usize,
    /// Markers whose support reaches each z-plane of the box, in marker order.
    plane_markers: Vec<Vec<u32>>,
}

impl SpreadBox {
    /// Fluid nodes in the spans and runs written since the last clear (a diagnostic: counted
    /// here, not in the spreading's inner loop).
    pub(crate) fn touched(&self) -> usize {
        let spans: usize = self
            .spans
            .iter()
            .enumerate()
            .filter(|(_, s)| (s.0 & !FRESH) < s.1)
            .map(|(r, s)| {
                count_bits(
                    &self.fluid[r * self.words..][..self.words],
                    s.0 & !FRESH,
                    s.1,
                )
            })
            .sum();
        spans + self.run_nodes
    }

    /// Moves the spans of the current box to `runs` (before the box changes).
    fn spans_to_runs(&mut self, geom: &Geometry) {
        let ey = self.frame.extent[1];
        let (size, _) = axes(geom);
        for (r, span) in self.spans.iter_mut().enumerate() {
            if span.0 < span.1 {
                self.run_nodes +=
                    count_bits(&self.fluid[r * self.words..][..self.words], span.0, span.1);
                let y = self.frame.lattice(1, r % ey, size[1]);
                let z = self.frame.lattice(2, r / ey, size[2]);
                let n = geom.index(self.frame.origin[0] + span.0 as usize, y, z);
                self.runs.push((n, (span.1 - span.0) as usize));
            }
            *span = NO_SPAN;
        }
    }

    /// A box around the support of `positions`, its fluid mask and `tasks` zeroed plane
    /// buffers; what the old box wrote becomes runs.
    fn rebuild<T: Real>(
        &mut self,
        geom: &Geometry,
        params: &IbmParams,
        positions: &[Vec3],
        tasks: usize,
    ) {
        self.spans_to_runs(geom);
        self.frame = Frame::fit(params.kernel, geom, positions);
        let [ex, ey, ez] = self.frame.extent;
        let (size, _) = axes(geom);
        self.words = ex.div_ceil(64);
        self.fluid.clear();
        self.fluid.resize(ey * ez * self.words, 0);
        for lz in 0..ez {
            let z = self.frame.lattice(2, lz, size[2]);
            for ly in 0..ey {
                let y = self.frame.lattice(1, ly, size[1]);
                let n0 = geom.index(self.frame.origin[0], y, z);
                let row = (ly + ey * lz) * self.words;
                for lx in 0..ex {
                    if geom.fluid[n0 + lx] {
                        self.fluid[row + lx / 64] |= 1 << (lx % 64);
                    }
                }
            }
        }
        self.fluid_runs.clear();
        self.fluid_runs.extend(
            self.fluid
                .chunks(self.words.max(1))
                .take(ey * ez)
                .map(|row| contiguous_run(row, ex)),
        );
        let buf = typed::<T>(&mut self.buf_f32, &mut self.buf_f64);
        buf.clear();
        buf.resize(tasks * 3 * ex * ey, T::ZERO);
        self.spans.clear();
        self.spans.resize(ey * ez, NO_SPAN);
    }

    /// Forgets what was written (the caller adopts another field).
    fn forget(&mut self) {
        self.spans.iter_mut().for_each(|s| *s = NO_SPAN);
        self.runs.clear();
        self.run_nodes = 0;
    }

    /// Σ_fluid δ_h over the support with box coordinates `l`, in the separable order of
    /// [`crate::Stencil::fluid_weight`] (bit for bit; a node outside the lattice is not fluid). A
    /// support row whose nodes are all fluid (every row away from walls) takes the full row
    /// sum Σ_i φ_i, computed once, instead of testing its bits. Also says whether every
    /// support node is fluid.
    #[inline]
    fn fluid_weight(&self, st: &Weights, l: &[[usize; MAX_SUPPORT]; 3]) -> (f64, bool) {
        let ey = self.frame.extent[1];
        let width = st.width;
        let full_row: f64 = st.w[0][..width].iter().fold(0.0, |a, &w| a + w);
        // The valid x of a support are consecutive (x is bounded, never periodic): all are
        // inside when the first and the last are.
        let all_x = l[0][0] != OUTSIDE && l[0][width - 1] != OUTSIDE;
        let mut s = 0.0;
        let mut all_fluid = true;
        for k in 0..width {
            for j in 0..width {
                if l[1][j] == OUTSIDE {
                    all_fluid = false;
                    continue;
                }
                let r_index = l[1][j] + ey * l[2][k];
                let row = r_index * self.words;
                // All `width` nodes fluid: inside the row's contiguous fluid run (a row
                // without one tests its bits below, which gives the same sum).
                let full = all_x && {
                    let (lo, hi) = self.fluid_runs[r_index];
                    lo as usize <= l[0][0] && l[0][0] + width <= hi as usize
                };
                all_fluid &= full;
                let r = if full {
                    full_row
                } else {
                    let mut r = 0.0;
                    for i in 0..width {
                        let lx = l[0][i];
                        if lx != OUTSIDE && self.fluid[row + lx / 64] >> (lx % 64) & 1 == 1 {
                            r += st.w[0][i];
                        }
                    }
                    r
                };
                s += st.w[1][j] * st.w[2][k] * r;
            }
        }
        (s, all_fluid)
    }
}

/// The one of two buffers whose element type is `T` (f32 or f64). The vectors
/// themselves, not slices: the caller resizes them.
#[allow(clippy::ptr_arg)]
fn typed<'a, T: Real>(b32: &'a mut Vec<f32>, b64: &'a mut Vec<f64>) -> &'a mut Vec<T> {
    let any: &mut dyn Any = if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() {
        b32
    } else {
        b64
    };
    any.downcast_mut()
        .expect("the lattice precision is f32 or f64")
}

/// A field component shared by the plane tasks, each of which writes only the lattice
/// planes of its own box planes (distinct: a box covers at most the period along z).
#[derive(Clone, Copy)]
struct SharedField<T>(*mut T, usize);
// SAFETY: the tasks write disjoint planes (see above); T is Send.
unsafe impl<T: Send> Sync for SharedField<T> {}
unsafe impl<T: Send> Send for SharedField<T> {}

impl<T> SharedField<T> {
    /// Lattice plane `z` (`plane` nodes).
    ///
    /// # Safety
    /// No other live reference to this plane.
    unsafe fn plane<'a>(self, z: usize, plane: usize) -> &'a mut [T] {
        assert!((z + 1) * plane <= self.1, "plane inside the field");
        std::slice::from_raw_parts_mut(self.0.add(z * plane), plane)
    }
}

/// Adds the spread marker forces to `force_field` (the fluid's per-node force density
/// arrays, natural index; see `Fluid::enable_force_field`). The rows written are remembered
/// in `scratch` so that [`clear_spread`] can zero them before the next step. Allocation-free
/// unless the markers' box grows beyond every earlier one.
pub fn spread<T: Real>(
    force_field: &mut [Vec<T>; 3],
    scratch: &mut Scratch,
    forces: &[Vec3],
    positions: &[Vec3],
    geom: &Geometry,
    params: &IbmParams,
) -> Result<SpreadReport, IbmError> {
    check_len("forces", positions.len(), forces.len())?;
    scratch.check(geom)?;
    for f in force_field.iter() {
        check_len("force field", geom.box_nodes(), f.len())?;
    }
    check_positions(positions)?;
    scratch.ensure_markers(positions.len());
    let mut plans = std::mem::take(&mut scratch.spread_plans);
    let sb = &mut scratch.spread;
    let pool = in_rayon_pool();
    let tasks = if pool {
        rayon::current_num_threads()
    } else {
        1
    };
    let [ex, ey, _] = sb.frame.extent;
    let sized = typed::<T>(&mut sb.buf_f32, &mut sb.buf_f64).len() == tasks * 3 * ex * ey;
    // Pass 1 (parallel over markers): stencil and box coordinates of the support, fluid
    // weight W and F/W; `None` for W if the support is not in the box.
    let avx2 = crate::cache::has_avx2();
    let run_plans = |sb: &SpreadBox, plans: &mut [SpreadPlan]| {
        let chunk = |(pl, (f, p)): (&mut [SpreadPlan], (&[Vec3], &[Vec3]))| {
            if avx2 {
                // SAFETY: the CPU has AVX2 (checked at run time).
                unsafe { plan_markers_avx2(sb, pl, f, p, geom, params.kernel) }
            } else {
                plan_markers(sb, pl, f, p, geom, params.kernel)
            }
        };
        if pool {
            plans
                .par_chunks_mut(PLAN_CHUNK)
                .zip(
                    forces
                        .par_chunks(PLAN_CHUNK)
                        .zip(positions.par_chunks(PLAN_CHUNK)),
                )
                .for_each(chunk);
        } else {
            chunk((plans, (forces, positions)));
        }
    };
    if sb.frame.is_empty() || !sized {
        sb.rebuild::<T>(geom, params, positions, tasks);
    }
    run_plans(sb, &mut plans);
    if plans.iter().any(|pl| !pl.inside) {
        sb.rebuild::<T>(geom, params, positions, tasks);
        run_plans(sb, &mut plans);
        debug_assert!(
            plans.iter().all(|pl| pl.inside),
            "the rebuilt box holds them"
        );
    }
    // The report, serially in marker order (the same sums as a serial spread).
    let mut report = SpreadReport {
        min_fluid_weight: f64::INFINITY,
        ..SpreadReport::default()
    };
    for (pl, &force) in plans.iter().zip(forces) {
        for a in 0..3 {
            report.marker_force[a] += force[a];
        }
        if pl.wsum <= 0.0 {
            for a in 0..3 {
                report.lost[a] += force[a];
            }
            continue;
        }
        // 1 − W beyond round-off (W is a sum of ≤ 64 products): renormalized.
        if pl.wsum < 1.0 - 1e-12 {
            report.renormalized += 1;
        }
        report.min_fluid_weight = report.min_fluid_weight.min(pl.wsum);
    }
    if report.min_fluid_weight == f64::INFINITY {
        report.min_fluid_weight = 0.0;
    }
    // No marker's support reaches the lattice on a bounded axis (markers thrown out of the
    // tube by a blow-up): the box is empty, every force is already reported as lost and
    // there is nothing to write.
    if sb.frame.is_empty() {
        scratch.spread_plans = plans;
        return Ok(report);
    }
    // Pass 2 (parallel over ranges of z-planes of the box): every marker is listed, in
    // marker order, under each box plane its support reaches; a plane adds the
    // contributions of its list into the task's plane buffer, then its rows into the field.
    // Every node therefore receives its additions in the same order as in a serial spread,
    // whatever the scheduling: bit-identical for any thread count.
    let frame = sb.frame;
    let [ex, ey, ez] = frame.extent;
    sb.plane_markers.resize_with(ez, Vec::new);
    for list in &mut sb.plane_markers {
        list.clear();
    }
    for (m, pl) in plans.iter().enumerate() {
        if pl.wsum > 0.0 {
            for k in 0..pl.st.width {
                // On a lattice shorter than the support a plane repeats: list it once.
                let list = &mut sb.plane_markers[pl.l[2][k]];
                if list.last() != Some(&(m as u32)) {
                    list.push(m as u32);
                }
            }
        }
    }
    let (size, _) = axes(geom);
    let ctx = PlaneTasks {
        plans: &plans,
        lists: &sb.plane_markers,
        fluid_mask: &sb.fluid,
        words: sb.words,
        frame,
        size,
        geom,
        per_task: ez.div_ceil(tasks).max(1),
        field: force_field
            .each_mut()
            .map(|f| SharedField(f.as_mut_ptr(), f.len())),
    };
    let per_task = ctx.per_task;
    let buf = typed::<T>(&mut sb.buf_f32, &mut sb.buf_f64);
    let spans = &mut sb.spans;
    let task = |(t, (buf, spans)): TaskSlices<'_, T>| {
        if avx2 {
            // SAFETY: the CPU has AVX2 (checked at run time).
            unsafe { ctx.run_avx2(t, buf, spans) }
        } else {
            ctx.run(t, buf, spans)
        }
    };
    if pool {
        buf.par_chunks_mut(3 * ex * ey)
            .zip(spans.par_chunks_mut(per_task * ey))
            .enumerate()
            .for_each(task);
    } else {
        buf.chunks_mut(3 * ex * ey)
            .zip(spans.chunks_mut(per_task * ey))
            .enumerate()
            .for_each(task);
    }
    scratch.spread_plans = plans;
    Ok(report)
}

/// Markers per parallel task of the spreading's first pass.
const PLAN_CHUNK: usize = 64;

/// Pass 1 of [`spread`] for markers `positions` with `forces`, into `plans`: the weights and
/// box coordinates of each support, its fluid weight W and F/W (`inside` false for a
/// support outside the box). Field by field into the plan (a whole new plan was a 300-byte
/// copy per marker). `inline(always)`: compiled into [`plan_markers_avx2`] with AVX2, where
/// the 4-lane weight arithmetic is single instructions (the same IEEE operations).
#[inline(always)]
fn plan_markers(
    sb: &SpreadBox,
    plans: &mut [SpreadPlan],
    forces: &[Vec3],
    positions: &[Vec3],
    geom: &Geometry,
    kernel: crate::Kernel,
) {
    for (pl, (&force, &p)) in plans.iter_mut().zip(forces.iter().zip(positions)) {
        pl.st = Weights::new(kernel, p);
        pl.g = [0.0; 3];
        pl.wsum = 0.0;
        pl.inside = false;
        if let Some(l) = sb.frame.support(geom, pl.st.first, pl.st.width) {
            let (wsum, all_fluid) = sb.fluid_weight(&pl.st, &l);
            let scale = if wsum > 0.0 { 1.0 / wsum } else { 0.0 };
            pl.wsum = wsum;
            pl.g = [force.x * scale, force.y * scale, force.z * scale];
            pl.all_fluid = all_fluid;
            pl.l = l;
            pl.inside = true;
        }
    }
}

/// [`plan_markers`] compiled with AVX2.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
unsafe fn plan_markers_avx2(
    sb: &SpreadBox,
    plans: &mut [SpreadPlan],
    forces: &[Vec3],
    positions: &[Vec3],
    geom: &Geometry,
    kernel: crate::Kernel,
) {
    plan_markers(sb, plans, forces, positions, geom, kernel)
}

/// The plane tasks of one spread (pass 2 of [`spread`]): what every task reads, and the
/// force field that each writes in its own lattice planes only.
struct PlaneTasks<'a, T> {
    plans: &'a [SpreadPlan],
    /// Markers whose support reaches each box plane, in marker order.
    lists: &'a [Vec<u32>],
    /// Fluid bits of the box rows, `words` per row.
    fluid_mask: &'a [u64],
    words: usize,
    frame: Frame,
    size: [usize; 3],
    geom: &'a Geometry,
    /// Box planes per task.
    per_task: usize,
    field: [SharedField<T>; 3],
}

impl<T: Real> PlaneTasks<'_, T> {
    /// Task `t`: box planes `t · per_task ..` (as many as `spans` holds, `ey` rows each) with
    /// one plane buffer `buf` (three component planes). Adds the contributions of each
    /// plane's markers into the buffer, then the rows written into the field.
    ///
    /// `inline(always)`: it is compiled into [`PlaneTasks::run_avx2`] with AVX2, where the
    /// 4-lane f64 products and conversions of [`add_marker`] are single instructions. Until
    /// session 15 the task was a closure defined in [`spread`] and called from an AVX2
    /// wrapper: a closure is compiled with the target features of the function that defines
    /// it, not of its caller, so it ran with SSE2's 2-lane halves. The values are the same
    /// IEEE operations.
    #[inline(always)]
    fn run(&self, t: usize, buf: &mut [T], spans: &mut [(u32, u32)]) {
        let [ex, ey, _] = self.frame.extent;
        let (frame, size, words) = (self.frame, self.size, self.words);
        let plane = self.geom.nx * self.geom.ny;
        let pb = ex * ey;
        for (q, spans) in spans.chunks_mut(ey).enumerate() {
            let lz = t * self.per_task + q;
            let list = &self.lists[lz];
            if list.is_empty() {
                continue;
            }
            let mask = &self.fluid_mask[ey * lz * words..][..ey * words];
            for &m in list {
                let pl = &self.plans[m as usize];
                match pl.st.width {
                    4 if pl.all_fluid => add_marker::<T, 4>(pl, lz, ex, buf, spans),
                    3 if pl.all_fluid => add_marker::<T, 3>(pl, lz, ex, buf, spans),
                    2 if pl.all_fluid => add_marker::<T, 2>(pl, lz, ex, buf, spans),
                    _ => add_marker_general(pl, lz, ex, buf, spans, mask, words),
                }
            }
            // Write-back of the rows written by this spread; the buffer rows return to zero.
            // Only fluid nodes ever receive a contribution (add_marker takes only supports
            // that are all fluid, add_marker_general tests each node), so a solid node's
            // entry is +0 and adding it leaves the field's +0 there unchanged: the field is
            // the one of a write-back of the fluid nodes alone, bit for bit, and the rows add
            // as contiguous vectors.
            let z = frame.lattice(2, lz, size[2]);
            // SAFETY: lattice plane z belongs to box plane lz of this task only.
            let mut fields = self.field.map(|f| unsafe { f.plane(z, plane) });
            for (ly, span) in spans.iter_mut().enumerate() {
                if span.0 & FRESH == 0 {
                    continue;
                }
                span.0 &= !FRESH;
                let (lo, hi) = (span.0 as usize, span.1 as usize);
                let n = self
                    .geom
                    .index(frame.origin[0] + lo, frame.lattice(1, ly, size[1]), 0);
                for (c, f) in fields.iter_mut().enumerate() {
                    let row = &mut buf[c * pb + ly * ex + lo..c * pb + ly * ex + hi];
                    for (d, e) in f[n..n + row.len()].iter_mut().zip(row.iter_mut()) {
                        *d += *e;
                        *e = T::ZERO;
                    }
                }
            }
        }
    }

    /// [`PlaneTasks::run`] compiled with AVX2.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    unsafe fn run_avx2(&self, t: usize, buf: &mut [T], spans: &mut [(u32, u32)]) {
        self.run(t, buf, spans)
    }
}

/// Adds the contributions of marker `pl` to box plane `lz` (the task's plane buffers `buf`,
/// one per component) and widens the spans of its rows. `W`: the kernel width, for a support
/// whose nodes are all fluid (`pl.all_fluid`): each row is `W` consecutive entries of each
/// component, w_i = φ_i φ_j φ_k as a `W`-lane product, then per component one multiply,
/// conversion and add of `W` lanes. Per entry the operations of the former node-by-node
/// form, T(g_c · (φ_i · φ_jφ_k)) added in marker order, so the same values bit for bit.
#[inline(always)]
fn add_marker<T: Real, const W: usize>(
    pl: &SpreadPlan,
    lz: usize,
    ex: usize,
    buf: &mut [T],
    spans: &mut [(u32, u32)],
) {
    let s = &pl.st;
    let pb = buf.len() / 3;
    let lx0 = pl.l[0][0];
    for k in (0..W).filter(|&k| pl.l[2][k] == lz) {
        for j in 0..W {
            let ly = pl.l[1][j];
            let wjk = s.w[1][j] * s.w[2][k];
            let w: [f64; W] = std::array::from_fn(|i| s.w[0][i] * wjk);
            for c in 0..3 {
                let at = c * pb + ly * ex + lx0;
                let row: &mut [T; W] = (&mut buf[at..at + W]).try_into().expect("W entries");
                let g = pl.g[c];
                for i in 0..W {
                    row[i] += T::from_f64(g * w[i]);
                }
            }
            widen(&mut spans[ly], lx0 as u32, (lx0 + W) as u32);
        }
    }
}

/// [`add_marker`] for any support: coordinates outside the lattice and solid nodes (bit
/// clear in `mask`, the fluid bits of the box plane's rows, `words` per row) are skipped.
fn add_marker_general<T: Real>(
    pl: &SpreadPlan,
    lz: usize,
    ex: usize,
    buf: &mut [T],
    spans: &mut [(u32, u32)],
    mask: &[u64],
    words: usize,
) {
    let s = &pl.st;
    let pb = buf.len() / 3;
    for k in (0..s.width).filter(|&k| pl.l[2][k] == lz) {
        for j in 0..s.width {
            let ly = pl.l[1][j];
            if ly == OUTSIDE {
                continue;
            }
            let wjk = s.w[1][j] * s.w[2][k];
            let fluid = &mask[ly * words..][..words];
            let (mut lo, mut hi) = (FRESH - 1, 0);
            for i in 0..s.width {
                let lx = pl.l[0][i];
                if lx == OUTSIDE {
                    continue;
                }
                lo = lo.min(lx as u32);
                hi = hi.max(lx as u32 + 1);
                if fluid[lx / 64] >> (lx % 64) & 1 == 0 {
                    continue;
                }
                let w = s.w[0][i] * wjk;
                for c in 0..3 {
                    let e = &mut buf[c * pb + ly * ex + lx];
                    *e += T::from_f64(pl.g[c] * w);
                }
            }
            if lo < hi {
                widen(&mut spans[ly], lo, hi);
            }
        }
    }
}

/// Widens `span` to cover [lo, hi) and flags it [`FRESH`].
#[inline(always)]
fn widen(span: &mut (u32, u32), lo: u32, hi: u32) {
    let (slo, shi) = (span.0 & !FRESH, span.1);
    *span = (lo.min(slo) | FRESH, hi.max(shi));
}

/// [lo, hi) of the set bits of a row of `n` bits if they are contiguous, else (1, 0).
fn contiguous_run(row: &[u64], n: usize) -> (u32, u32) {
    let bit = |x: usize| row[x / 64] >> (x % 64) & 1 == 1;
    let Some(lo) = (0..n).find(|&x| bit(x)) else {
        return (1, 0);
    };
    let hi = (lo..n).find(|&x| !bit(x)).unwrap_or(n);
    if (hi..n).any(bit) {
        return (1, 0);
    }
    (lo as u32, hi as u32)
}

/// Set bits of `mask` in [lo, hi) (0 for an empty span).
#[inline]
fn count_bits(mask: &[u64], lo: u32, hi: u32) -> usize {
    (lo..hi)
        .filter(|&x| mask[x as usize / 64] >> (x % 64) & 1 == 1)
        .count()
}

/// One marker's spreading: its weights, its fluid weight W, F/W and its support's box
/// coordinates.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SpreadPlan {
    st: Weights,
    wsum: f64,
    g: [f64; 3],
    l: [[usize; MAX_SUPPORT]; 3],
    inside: bool,
    /// Every support node is fluid (so inside the lattice).
    all_fluid: bool,
}

impl Default for SpreadPlan {
    fn default() -> Self {
        SpreadPlan {
            st: Weights::default(),
            wsum: 0.0,
            g: [0.0; 3],
            l: [[OUTSIDE; MAX_SUPPORT]; 3],
            inside: false,
            all_fluid: false,
        }
    }
}

/// Zeroes the nodes of `force_field` written by [`spread`] since the last clear (cheaper than
/// zeroing the whole field: only the capsule's neighbourhood, as contiguous rows).
pub fn clear_spread<T: Real>(force_field: &mut [Vec<T>; 3], scratch: &mut Scratch) {
    let [nx, ny, nz] = scratch.dims;
    let sb = &mut scratch.spread;
    let frame = sb.frame;
    let ey = frame.extent[1];
    for (r, span) in sb.spans.iter_mut().enumerate() {
        if span.0 < span.1 {
            let y = frame.lattice(1, r % ey, ny);
            let z = frame.lattice(2, r / ey, nz);
            let n = frame.origin[0] + span.0 as usize + nx * (y + ny * z);
            let len = (span.1 - span.0) as usize;
            for f in force_field.iter_mut() {
                f[n..n + len].iter_mut().for_each(|v| *v = T::ZERO);
            }
        }
        *span = NO_SPAN;
    }
    for &(n, len) in &sb.runs {
        for f in force_field.iter_mut() {
            f[n..n + len].iter_mut().for_each(|v| *v = T::ZERO);
        }
    }
    sb.runs.clear();
    sb.run_nodes = 0;
}

/// Records every node where `force_field` is non-zero as written by the last spread, so that
/// the next [`clear_spread`] zeroes it: what a restored force field (a checkpoint) needs
/// with a fresh `scratch`.
pub fn adopt_spread<T: Real>(force_field: &[Vec<T>; 3], scratch: &mut Scratch) {
    let sb = &mut scratch.spread;
    sb.forget();
    let n = force_field[0].len().min(scratch.box_nodes);
    let nonzero = |i: usize| force_field.iter().any(|f| f[i] != T::ZERO);
    let mut i = 0;
    while i < n {
        if nonzero(i) {
            let start = i;
            while i < n && nonzero(i) {
                i += 1;
            }
            sb.runs.push((start, i - start));
            sb.run_nodes += i - start;
        } else {
            i += 1;
        }
    }
}

/// Σ_x f(x) over the whole force field, lattice force units (diagnostics and tests).
pub fn field_total<T: Real>(force_field: &[Vec<T>; 3]) -> [f64; 3] {
    std::array::from_fn(|a| force_field[a].iter().map(|v| v.to_f64()).sum())
}
