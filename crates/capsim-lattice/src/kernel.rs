//! The fused stream–collide sweep (AA pattern, in place) and the wall passes.
//!
//! # AA pattern (Bailey et al. 2009; Wittmann et al. 2013)
//! One population array F\[i\]\[n\] (structure of arrays, slot stride = box nodes).
//!
//! * **Even step**, node n: read g_i = F\[i\]\[n\], collide, write g*_i to F\[ī\]\[n\]
//!   (purely local).
//! * **Odd step**, node n: read g_i = F[ī][n − c_i] (the post-collision value that the
//!   neighbour left there), collide, write g*_i to F[i][n + c_i].
//!
//! After an odd step F is back in natural order. Every memory location is read and
//! written by exactly one node in a step, so the sweep is race-free and needs no
//! second lattice: 2·19 values move per node update (152 B in f32, 304 B in f64).
//!
//! # Walls
//! A link (m, i) whose upstream node s = m − c_i is solid needs the wall value
//! f_i(m, t+1). Interpolated bounce-back (Bouzidi et al. 2001) with q the fluid fraction
//! of the link:
//!
//! ```text
//! q < 1/2:  f_i(m) = 2q f*_ī(m) + (1 − 2q) f*_ī(m + c_i)
//! q ≥ 1/2:  f_i(m) = f*_ī(m)/(2q) + (2q − 1)/(2q) f*_i(m)
//! ```
//!
//! plus 6 w_i (c_i·u_w) (scaled by 1/(2q) for q ≥ 1/2) for a moving wall.
//!
//! **Force correction.** With TRT the plain interpolation is not τ-independent: solving
//! the steady link-wise TRT recurrence for a unidirectional flow (derivation in
//! `docs/fluid.md`) gives the wall residual of the interpolation as a Λ-only part plus
//! −(1 − 2q) Λ+ ∂²_c e−_i (q < 1/2) or (1/2 − q) Λ+ ∂²_c e−_i / q (q ≥ 1/2), with
//! Λ+ = τ − 1/2. Where viscous stress balances the body force, Λ+ ∂²_c e−_i = −3 s_i with
//! s_i = 3 w_i (c_i·F), so the τ-dependent part is removed by subtracting
//! 3 (1 − 2q) s_i (q < 1/2) or 3 (2q − 1) s_i / (2q) (q ≥ 1/2). This makes force-driven
//! Poiseuille flow τ-independent (TRT at fixed Λ); the part of the viscous stress that
//! balances inertia or pressure is not corrected (measured in the Womersley case). All inputs are
//! post-collision values of the step just taken, so a separate pass over the wall links
//! runs after every sweep (never inside the bulk loop): after an odd step it writes
//! F\[i\]\[m\]; after an even step it writes the value into the solid node's slot F\[ī\]\[s\],
//! which is exactly where the next odd step of m reads it. Neither pass reads a location
//! it writes, so both run in parallel in any order.
//!
//! **Fusion.** A link at node m needs only values written by the sweep at m and at
//! m + c_i, at most one plane away. The sweep works in chunks of whole z-planes; the tables
//! are in node order, so a chunk's links are one contiguous range. A chunk applies the links
//! of its interior planes one plane plus one row behind its sweep front, while those values
//! are still in cache; the links of its two edge planes read the neighbouring chunks. A
//! chunk whose neighbour is done when it starts takes their shared edge planes into its own
//! stream; the others wait for a short pass after the sweep (`fluid::EdgeClaims`; until
//! session 16 every edge plane did). Nothing the sweep reads is written by a wall update
//! (the targets are the natural slot of m, read only by the solid node m − c_i, or a solid
//! node's slot). Because chunks are plane ranges, a step can also be split by planes
//! (`Fluid::step_overlapped`): the planes around a capsule first, the others beside the
//! coupling.

use crate::collision::{collide_chunk_moments, collide_chunk_velocity, omega_minus};
use crate::d3q19::{opposite, C, Q};
use crate::geometry::RowSpan;
use crate::real::Real;

/// Lanes per chunk: 8 values = one 256-bit register in f32, one AVX-512 register in f64.
///
/// Session 8 measured 8 against 16 (one AVX-512 register in f32), same binary otherwise,
/// alternated runs of `examples/blocks` on one thread: +15–20 % MLUPS in the R = 20 tube,
/// +7–10 % at R = 15, 0–10 % at R = 40, +19 % in f64 at R = 20; two threads no worse. A
/// tube's rows are short: at R = 15 / 20 / 40 the chunks are 78 / 78 / 91 % full on average
/// with 16 lanes and 85 / 91 / 95 % with 8; and narrower chunks keep the 19 populations of
/// a chunk in registers with room to spare. The values do not depend on the width
/// (lane-wise arithmetic, no FMA contraction).
pub const LANES: usize = 8;

/// Raw pointer that may be shared between threads of one sweep (every thread touches
/// disjoint locations; see the module docs).
#[derive(Clone, Copy)]
pub(crate) struct SyncPtr<T>(pub *mut T);
unsafe impl<T> Send for SyncPtr<T> {}
unsafe impl<T> Sync for SyncPtr<T> {}

/// The box shape as the sweep needs it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BoxDims {
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
}

impl BoxDims {
    #[inline(always)]
    fn slot(&self) -> usize {
        self.nx * self.ny * self.nz
    }
}

/// Per-lane body force.
pub(crate) trait LaneForce<T: Real>: Sync {
    /// True when the force is the same at every node (filled once per sweep).
    const UNIFORM: bool;
    /// True when the sweep hands the collision velocity of every node to [`Self::store_u`].
    const STORES_U: bool = false;
    /// True when the force is uniform and along z only (F = (0, 0, Fz): a tube's pressure
    /// gradient): the collision then skips the terms of Fx and Fy.
    const AXIAL: bool = false;
    fn fill(&self, node0: usize, lanes: usize, out: &mut [[T; LANES]; 3]);
    /// Store the collision velocity `u[a][l]` of the nodes `node0 .. node0 + lanes`, the
    /// chunk at offset `x` of `row`.
    ///
    /// # Safety
    /// Only called when [`Self::STORES_U`]; the nodes belong to the caller's rows.
    #[inline(always)]
    unsafe fn store_u(
        &self,
        _row: &RowSpan,
        _x: usize,
        _node0: usize,
        _lanes: usize,
        _u: &[[T; LANES]; 3],
    ) {
    }
    /// True when the sweep hands every chunk's screen values to [`Self::screen`]
    /// ([`Screened`]).
    const SCREENS: bool = false;
    /// Screen the first `lanes` nodes of a chunk: `g_max` the largest |g_i| of each node's
    /// pre-collision population deviations, `rho` and `u` the density and velocity of its
    /// collision. Only called when [`Self::SCREENS`].
    #[inline(always)]
    fn screen(&self, _g_max: &[T; LANES], _rho: &[T; LANES], _u: &[[T; LANES]; 3], _lanes: usize) {}
}

/// The divergence screen's verdict for one sweep: true until a screened node fails.
pub(crate) struct ScreenFlag {
    /// Cleared by a failing chunk (relaxed: only ever set false during a sweep, read after
    /// the sweep's threads have joined).
    pub healthy: std::sync::atomic::AtomicBool,
}

/// A force `inner` whose sweep also screens every node it collides (`Fluid::screen_next_step`:
/// the divergence screen fused into the sweep, no pass of its own over the populations).
/// Everything else is forwarded, so the sweep's values are `inner`'s bit for bit.
///
/// A node passes when |g_i| ≤ 1/2 for every population, 1/2 < ρ < 2 and
/// |u|² ≤ (0.999 · `DIVERGENCE_SPEED`)², with ρ and u = (j + F/2)/ρ those of its collision
/// in the lattice precision: the band of `Fluid::screen_healthy`, whose round-off argument
/// holds for the collision's sums as well (sums of at most 19 terms of size ≤ 1/2, a
/// division by ρ > 1/2). A NaN fails the density comparisons.
pub(crate) struct Screened<'a, FS> {
    pub inner: &'a FS,
    pub flag: &'a ScreenFlag,
}
impl<T: Real, FS: LaneForce<T>> LaneForce<T> for Screened<'_, FS> {
    const UNIFORM: bool = FS::UNIFORM;
    const STORES_U: bool = FS::STORES_U;
    const AXIAL: bool = FS::AXIAL;
    const SCREENS: bool = true;
    #[inline(always)]
    fn fill(&self, node0: usize, lanes: usize, out: &mut [[T; LANES]; 3]) {
        self.inner.fill(node0, lanes, out)
    }
    #[inline(always)]
    unsafe fn store_u(
        &self,
        row: &RowSpan,
        x: usize,
        node0: usize,
        lanes: usize,
        u: &[[T; LANES]; 3],
    ) {
        self.inner.store_u(row, x, node0, lanes, u)
    }
    #[inline(always)]
    fn screen(&self, g_max: &[T; LANES], rho: &[T; LANES], u: &[[T; LANES]; 3], lanes: usize) {
        let c = |x: f64| T::from_f64(x);
        let (half, two, lim2) = (c(0.5), c(2.0), c(crate::fluid::SCREEN_LIM2));
        let mut ok = true;
        for l in 0..LANES {
            let usq = u[0][l] * u[0][l] + u[1][l] * u[1][l] + u[2][l] * u[2][l];
            let inside = (g_max[l] <= half) & (rho[l] > half) & (rho[l] < two) & (usq <= lim2);
            ok &= inside | (l >= lanes);
        }
        if !ok {
            self.flag
                .healthy
                .store(false, std::sync::atomic::Ordering::Relaxed);
        }
    }
}

/// The collision of one chunk (its velocity returned), and with [`LaneForce::SCREENS`] the
/// screen of its first `lanes` nodes from the loads and the collision's density and velocity.
#[inline(always)]
fn collide_screened<T: Real, FS: LaneForce<T>>(
    fs: &FS,
    g: &mut [[T; LANES]; Q],
    force: &[[T; LANES]; 3],
    wp: &[T; LANES],
    wm: &[T; LANES],
    lanes: usize,
) -> [[T; LANES]; 3] {
    if FS::SCREENS {
        let g_max = lane_max_abs(g);
        let mut rho = [T::ZERO; LANES];
        let u = collide_chunk_moments(g, force, wp, wm, FS::AXIAL, &mut rho);
        fs.screen(&g_max, &rho, &u, lanes);
        u
    } else {
        collide_chunk_velocity(g, force, wp, wm, FS::AXIAL)
    }
}

/// The largest |g_i| of each lane, as max(max g_i, −min g_i) (a NaN is passed over: it makes
/// the density NaN, which the screen rejects).
#[inline(always)]
fn lane_max_abs<T: Real>(g: &[[T; LANES]; Q]) -> [T; LANES] {
    let (mut hi, mut lo) = ([T::ZERO; LANES], [T::ZERO; LANES]);
    for gi in g {
        for l in 0..LANES {
            hi[l] = if gi[l] > hi[l] { gi[l] } else { hi[l] };
            lo[l] = if gi[l] < lo[l] { gi[l] } else { lo[l] };
        }
    }
    std::array::from_fn(|l| {
        let m = T::ZERO - lo[l];
        if m > hi[l] {
            m
        } else {
            hi[l]
        }
    })
}

/// Per-lane relaxation rates.
pub(crate) trait LaneRelax<T: Real>: Sync {
    /// True when τ is the same at every node.
    const UNIFORM: bool;
    fn fill(&self, node0: usize, lanes: usize, wp: &mut [T; LANES], wm: &mut [T; LANES]);
}

/// A uniform body force.
pub(crate) struct UniformForce<T>(pub [T; 3]);
impl<T: Real> LaneForce<T> for UniformForce<T> {
    const UNIFORM: bool = true;
    #[inline(always)]
    fn fill(&self, _: usize, _: usize, out: &mut [[T; LANES]; 3]) {
        for a in 0..3 {
            out[a] = [self.0[a]; LANES];
        }
    }
}

/// A uniform body force along z, (0, 0, Fz): [`UniformForce`] with the x and y terms of the
/// collision left out (the same values, up to the sign of an exact zero).
pub(crate) struct AxialForce<T>(pub T);
impl<T: Real> LaneForce<T> for AxialForce<T> {
    const UNIFORM: bool = true;
    const AXIAL: bool = true;
    #[inline(always)]
    fn fill(&self, _: usize, _: usize, out: &mut [[T; LANES]; 3]) {
        *out = [[T::ZERO; LANES], [T::ZERO; LANES], [self.0; LANES]];
    }
}

/// A uniform body force plus a per-node field (immersed-boundary forces).
pub(crate) struct FieldForce<'a, T> {
    pub uniform: [T; 3],
    pub field: [&'a [T]; 3],
}
impl<T: Real> LaneForce<T> for FieldForce<'_, T> {
    const UNIFORM: bool = false;
    #[inline(always)]
    fn fill(&self, node0: usize, lanes: usize, out: &mut [[T; LANES]; 3]) {
        for a in 0..3 {
            let src = &self.field[a][node0..node0 + lanes];
            for l in 0..lanes {
                out[a][l] = self.uniform[a] + src[l];
            }
        }
    }
}

/// [`FieldForce`] that also stores the velocity of each node's collision,
/// u = (j + F/2)/ρ, into three box-sized arrays (`Fluid::enable_collision_velocity`), in
/// the chunks that reach the box `x` × `y` (half-open ranges of lattice coordinates).
pub(crate) struct FieldForceVelocity<'a, T> {
    pub force: FieldForce<'a, T>,
    /// ux, uy, uz, natural index; every thread writes the nodes of its own rows only.
    pub out: [SyncPtr<T>; 3],
    pub x: (usize, usize),
    pub y: (usize, usize),
}
impl<T: Real> LaneForce<T> for FieldForceVelocity<'_, T> {
    const UNIFORM: bool = false;
    const STORES_U: bool = true;
    #[inline(always)]
    fn fill(&self, node0: usize, lanes: usize, out: &mut [[T; LANES]; 3]) {
        self.force.fill(node0, lanes, out)
    }
    #[inline(always)]
    unsafe fn store_u(
        &self,
        row: &RowSpan,
        x: usize,
        node0: usize,
        lanes: usize,
        u: &[[T; LANES]; 3],
    ) {
        let x0 = row.x0 + x;
        if row.y < self.y.0 || row.y >= self.y.1 || x0 + lanes <= self.x.0 || x0 >= self.x.1 {
            return;
        }
        for a in 0..3 {
            let p = self.out[a].0.add(node0);
            if lanes == LANES {
                std::ptr::copy_nonoverlapping(u[a].as_ptr(), p, LANES);
            } else {
                store_partial(p, &u[a], lanes);
            }
        }
    }
}

/// Uniform relaxation rates.
pub(crate) struct UniformRelax<T> {
    pub omega_plus: T,
    pub omega_minus: T,
}
impl<T: Real> LaneRelax<T> for UniformRelax<T> {
    const UNIFORM: bool = true;
    #[inline(always)]
    fn fill(&self, _: usize, _: usize, wp: &mut [T; LANES], wm: &mut [T; LANES]) {
        *wp = [self.omega_plus; LANES];
        *wm = [self.omega_minus; LANES];
    }
}

/// Per-node ω+ (viscosity contrast) at fixed magic parameter Λ.
pub(crate) struct FieldRelax<'a, T> {
    pub omega_plus: &'a [T],
    pub magic: T,
}
impl<T: Real> LaneRelax<T> for FieldRelax<'_, T> {
    const UNIFORM: bool = false;
    #[inline(always)]
    fn fill(&self, node0: usize, lanes: usize, wp: &mut [T; LANES], wm: &mut [T; LANES]) {
        let src = &self.omega_plus[node0..node0 + lanes];
        for l in 0..lanes {
            wp[l] = src[l];
            wm[l] = omega_minus(src[l], self.magic);
        }
    }
}

/// Which instruction set the sweep is compiled for (chosen once at run time).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimdLevel {
    /// Baseline x86-64 (SSE2) or the target's default.
    Baseline,
    /// AVX2 + FMA.
    Avx2,
    /// AVX-512 (F, VL, DQ, BW).
    Avx512,
}

impl SimdLevel {
    /// The best level this CPU supports; `CAPSIM_SIMD=baseline|avx2|avx512` lowers it.
    pub fn detect() -> Self {
        let best = Self::best_supported();
        match std::env::var(Self::ENV).as_deref() {
            Ok("baseline") => SimdLevel::Baseline,
            Ok("avx2") if best != SimdLevel::Baseline => SimdLevel::Avx2,
            _ => best,
        }
    }

    /// The environment variable that sets the level by hand ([`SimdLevel::detect`]).
    pub const ENV: &'static str = "CAPSIM_SIMD";

    /// Whether [`SimdLevel::ENV`] sets the level by hand (any value).
    pub fn chosen_by_hand() -> bool {
        std::env::var_os(Self::ENV).is_some()
    }

    fn best_supported() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512vl")
                && is_x86_feature_detected!("avx512dq")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("fma")
            {
                return SimdLevel::Avx512;
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                return SimdLevel::Avx2;
            }
        }
        SimdLevel::Baseline
    }
}

/// Offsets (into F) of the 19 read and 19 write locations of the first node of `row`.
/// The periodic wrap of y ± 1 and z ± 1 is resolved once per row, without division.
#[inline(always)]
fn row_offsets(dims: BoxDims, row: &RowSpan, odd: bool) -> ([usize; Q], [usize; Q]) {
    let slot = dims.slot();
    let wrap = |v: usize, n: usize| -> [usize; 3] {
        [
            if v == 0 { n - 1 } else { v - 1 },
            v,
            if v + 1 == n { 0 } else { v + 1 },
        ]
    };
    let ys = wrap(row.y, dims.ny);
    let zs = wrap(row.z, dims.nz);
    // Index of (x0 + dx, y + dy, z + dz) for d ∈ {−1, 0, 1}.
    let at = |dx: i32, dy: i32, dz: i32| -> usize {
        (row.x0 as i64 + dx as i64) as usize
            + dims.nx * (ys[(dy + 1) as usize] + dims.ny * zs[(dz + 1) as usize])
    };
    let mut ins = [0usize; Q];
    let mut outs = [0usize; Q];
    let n = at(0, 0, 0);
    for i in 0..Q {
        let o = opposite(i);
        let c = C[i];
        if odd {
            ins[i] = o * slot + at(-c[0], -c[1], -c[2]);
            outs[i] = i * slot + at(c[0], c[1], c[2]);
        } else {
            ins[i] = i * slot + n;
            outs[i] = o * slot + n;
        }
    }
    (ins, outs)
}

/// Store the first `lanes` (< LANES) values of `v` at `p` in blocks of 8, 4, 2, 1 (as many
/// as fit).
#[inline(always)]
unsafe fn store_partial<T: Real>(p: *mut T, v: &[T; LANES], lanes: usize) {
    let mut k = 0;
    for block in [8usize, 4, 2, 1] {
        if lanes - k >= block {
            std::ptr::copy_nonoverlapping(v.as_ptr().add(k), p.add(k), block);
            k += block;
        }
    }
    debug_assert_eq!(k, lanes);
}

/// Sweep the given rows. Safety: `f` points to 19·slot values; rows of one step may be
/// processed concurrently by several threads (disjoint locations, module docs).
#[inline(always)]
unsafe fn sweep_rows_body<T: Real, FS: LaneForce<T>, RS: LaneRelax<T>>(
    f: SyncPtr<T>,
    dims: BoxDims,
    rows: &[RowSpan],
    odd: bool,
    fs: &FS,
    rs: &RS,
    on_row_done: &mut dyn FnMut(usize),
) {
    let f = f.0;
    let mut g = [[T::ZERO; LANES]; Q];
    let mut force = [[T::ZERO; LANES]; 3];
    let mut wp = [T::ONE; LANES];
    let mut wm = [T::ONE; LANES];
    if FS::UNIFORM {
        fs.fill(0, LANES, &mut force);
    }
    if RS::UNIFORM {
        rs.fill(0, LANES, &mut wp, &mut wm);
    }
    for row in rows {
        let (ins, outs) = row_offsets(dims, row, odd);
        let n0 = row.x0 + dims.nx * (row.y + dims.ny * row.z);
        let len = row.x1 - row.x0;
        let mut x = 0;
        while x + LANES <= len {
            for i in 0..Q {
                let p = f.add(ins[i] + x);
                for l in 0..LANES {
                    g[i][l] = *p.add(l);
                }
            }
            if !FS::UNIFORM {
                fs.fill(n0 + x, LANES, &mut force);
            }
            if !RS::UNIFORM {
                rs.fill(n0 + x, LANES, &mut wp, &mut wm);
            }
            let u = collide_screened(fs, &mut g, &force, &wp, &wm, LANES);
            if FS::STORES_U {
                fs.store_u(row, x, n0 + x, LANES, &u);
            }
            for i in 0..Q {
                let p = f.add(outs[i] + x);
                for l in 0..LANES {
                    *p.add(l) = g[i][l];
                }
            }
            x += LANES;
        }
        if x < len {
            // Tail: load a full chunk (the array is padded by LANES values, so reading
            // past the row is in bounds), zero the unused lanes, store only the used ones.
            let lanes = len - x;
            for i in 0..Q {
                let p = f.add(ins[i] + x);
                for l in 0..LANES {
                    let v = *p.add(l);
                    g[i][l] = if l < lanes { v } else { T::ZERO };
                }
            }
            if !FS::UNIFORM {
                force = [[T::ZERO; LANES]; 3];
                fs.fill(n0 + x, lanes, &mut force);
            }
            if !RS::UNIFORM {
                wp = [T::ONE; LANES];
                wm = [T::ONE; LANES];
                rs.fill(n0 + x, lanes, &mut wp, &mut wm);
            }
            let u = collide_screened(fs, &mut g, &force, &wp, &wm, lanes);
            if FS::STORES_U {
                fs.store_u(row, x, n0 + x, lanes, &u);
            }
            for i in 0..Q {
                store_partial(f.add(outs[i] + x), &g[i], lanes);
            }
        }
        // Every node with a natural index below this one (in these rows) is done.
        on_row_done(n0 + len);
    }
}

/// One `#[target_feature]` copy of [`sweep_rows_body`] per instruction set: the body is
/// `#[inline(always)]`, so each copy is compiled (and vectorized) for its features.
macro_rules! sweep_rows_for {
    ($name:ident, $features:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        unsafe fn $name<T: Real, FS: LaneForce<T>, RS: LaneRelax<T>>(
            f: SyncPtr<T>,
            dims: BoxDims,
            rows: &[RowSpan],
            odd: bool,
            fs: &FS,
            rs: &RS,
            on_row_done: &mut dyn FnMut(usize),
        ) {
            sweep_rows_body(f, dims, rows, odd, fs, rs, on_row_done)
        }
    };
}
sweep_rows_for!(
    sweep_rows_avx512,
    "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma"
);
sweep_rows_for!(sweep_rows_avx2, "avx2,fma");

/// Sweep `rows` with the instruction set `simd`, calling `on_row_done(n)` after each row
/// with the natural index one past the row's last node.
///
/// # Safety
/// `f` must point to 19·(nx·ny·nz) values, the rows must be fluid rows of that box with
/// a solid margin along x, and concurrent calls must belong to the same step.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn sweep_rows<T: Real, FS: LaneForce<T>, RS: LaneRelax<T>>(
    simd: SimdLevel,
    f: SyncPtr<T>,
    dims: BoxDims,
    rows: &[RowSpan],
    odd: bool,
    fs: &FS,
    rs: &RS,
    on_row_done: &mut dyn FnMut(usize),
) {
    match simd {
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx512 => sweep_rows_avx512(f, dims, rows, odd, fs, rs, on_row_done),
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx2 => sweep_rows_avx2(f, dims, rows, odd, fs, rs, on_row_done),
        _ => sweep_rows_body(f, dims, rows, odd, fs, rs, on_row_done),
    }
}

/// One precomputed wall update:
/// F[target] = ca·F[a] + cb·F[b] + cc·F[c] + cd + cf·(c_i·F) + cg·(c_i·G),
/// with F the total force density at m (uniform plus per-node field) and G its uniform part.
///
/// `a` is f*_ī(m), `b` is f*_ī(m + c_i) and `c` is f*_i(m). Bouzidi and halfway entries use
/// at most two of them (an unused coefficient is zero and its index points at `a`, no
/// extra cache line); CLI uses all three (48 bytes per entry in f32).
#[derive(Debug, Clone, Copy)]
pub(crate) struct WallEntry<T> {
    pub target: u32,
    pub a: u32,
    pub b: u32,
    pub c: u32,
    /// Natural index of the fluid node m (its rest population F[0][m]).
    pub node: u32,
    /// Direction i of the incoming population.
    pub dir: u32,
    /// Coefficient of c_i·F(m), the total force (force correction of the rule).
    pub cf: T,
    /// Coefficient of c_i·G, the uniform body force only (the force-balance curvature
    /// estimate of the `Cli` rule, which holds for the driving force, not for local forces).
    pub cg: T,
    pub ca: T,
    pub cb: T,
    pub cc: T,
    /// Moving-wall term (zero for the tube).
    pub cd: T,
}

/// A wall update with two inputs, no moving-wall term and no uniform-force term:
/// F[target] = ca·F[a] + cx·F[x] + cf·(c_i·F): the Bouzidi and halfway rules (and mirror
/// copies) in a tube or a channel at rest, 28 bytes in f32 instead of [`WallEntry`]'s 48.
/// The same values as the [`WallEntry`] it comes from ([`CompactEntry::from_wide`]): the
/// terms left out are exact zeros, which change a sum only when it is itself an exact zero
/// (and then only its sign).
#[derive(Debug, Clone, Copy)]
pub(crate) struct CompactEntry<T> {
    pub target: u32,
    pub a: u32,
    /// The second input (`b` or `c` of the wide entry, or `a` when there is none).
    pub x: u32,
    /// Natural index of the fluid node m (low 27 bits) and direction i (high 5 bits).
    pub node_dir: u32,
    pub ca: T,
    pub cx: T,
    pub cf: T,
}

/// Bits of [`CompactEntry::node_dir`] that hold the node.
const NODE_BITS: u32 = 27;

impl<T: Real> CompactEntry<T> {
    /// The compact form of `e`, if it has one (at most two inputs, no cd or cg term) and its
    /// node fits in [`NODE_BITS`] bits.
    pub(crate) fn from_wide(e: &WallEntry<T>) -> Option<Self> {
        if e.cd != T::ZERO || e.cg != T::ZERO || e.node >= 1 << NODE_BITS {
            return None;
        }
        let (x, cx) = match (e.cb != T::ZERO, e.cc != T::ZERO) {
            (true, true) => return None,
            (true, false) => (e.b, e.cb),
            (false, true) => (e.c, e.cc),
            (false, false) => (e.a, T::ZERO),
        };
        Some(Self {
            target: e.target,
            a: e.a,
            x,
            node_dir: e.node | (e.dir << NODE_BITS),
            ca: e.ca,
            cx,
            cf: e.cf,
        })
    }
}

/// What [`wall_pass`] needs of an entry.
pub(crate) trait WallUpdate<T: Real>: Copy {
    /// Natural index of the fluid node m.
    fn node(&self) -> u32;
    /// Direction i of the incoming population.
    fn dir(&self) -> usize;
    /// Index of the outgoing f*_ī(m).
    fn a(&self) -> usize;
    /// Index of the updated population.
    fn target(&self) -> usize;
    /// The indices of the other inputs (repeated, or `a`, where there are fewer).
    fn others(&self) -> [usize; 2];
    /// The new value from `a` = F[a], the total c_i·F and the uniform c_i·G.
    ///
    /// Safety: the entry's indices lie inside F.
    unsafe fn value(&self, f: *const T, a: T, cf: T, cg: T) -> T;
}

impl<T: Real> WallUpdate<T> for WallEntry<T> {
    #[inline(always)]
    fn node(&self) -> u32 {
        self.node
    }
    #[inline(always)]
    fn dir(&self) -> usize {
        self.dir as usize
    }
    #[inline(always)]
    fn a(&self) -> usize {
        self.a as usize
    }
    #[inline(always)]
    fn target(&self) -> usize {
        self.target as usize
    }
    #[inline(always)]
    fn others(&self) -> [usize; 2] {
        [self.b as usize, self.c as usize]
    }
    #[inline(always)]
    unsafe fn value(&self, f: *const T, a: T, cf: T, cg: T) -> T {
        self.ca * a
            + self.cb * *f.add(self.b as usize)
            + self.cc * *f.add(self.c as usize)
            + self.cd
            + self.cf * cf
            + self.cg * cg
    }
}

impl<T: Real> WallUpdate<T> for CompactEntry<T> {
    #[inline(always)]
    fn node(&self) -> u32 {
        self.node_dir & ((1 << NODE_BITS) - 1)
    }
    #[inline(always)]
    fn dir(&self) -> usize {
        (self.node_dir >> NODE_BITS) as usize
    }
    #[inline(always)]
    fn a(&self) -> usize {
        self.a as usize
    }
    #[inline(always)]
    fn target(&self) -> usize {
        self.target as usize
    }
    #[inline(always)]
    fn others(&self) -> [usize; 2] {
        [self.x as usize; 2]
    }
    #[inline(always)]
    unsafe fn value(&self, f: *const T, a: T, cf: T, _cg: T) -> T {
        self.ca * a + self.cx * *f.add(self.x as usize) + self.cf * cf
    }
}

/// Apply wall entries.
///
/// Streaming across a cut link removes the outgoing f*_ī(m) (the `a` input) and brings in
/// the wall value v, so the fluid mass changes by exactly v − a: zero for halfway
/// bounce-back, small but systematic for interpolated bounce-back (a Poiseuille tube at
/// R = 8.5 loses 1e-8 of its density per step). With `CONSERVE` the difference is taken
/// back from the rest population of the same node m in the same pass, so mass is
/// conserved exactly and locally at no extra memory traffic; momentum is untouched
/// (c_0 = 0). The rest population lives in slot 0 at m in both AA parities and no entry
/// reads slot 0.
///
/// Safety: indices within F; entries of one table never read a location another entry
/// writes; all entries of one node m are in the same call.
#[inline]
pub(crate) unsafe fn wall_pass<T: Real, const CONSERVE: bool, E: WallUpdate<T>>(
    f: SyncPtr<T>,
    entries: &[E],
    c_dot_force: &[T; Q],
    field: Option<[&[T]; 3]>,
) {
    let f = f.0;
    // Links are ordered by node: the rest-population change of a node is accumulated and
    // stored once (no load–store chain through memory).
    let mut node = u32::MAX;
    let mut gained = T::ZERO;
    for e in entries {
        let a = *f.add(e.a());
        let cg = c_dot_force[e.dir()];
        let mut cf = cg;
        let m = e.node();
        if let Some(ff) = field {
            let c = C[e.dir()];
            let n = m as usize;
            for k in 0..3 {
                if c[k] != 0 {
                    let v = ff[k][n];
                    cf += if c[k] > 0 { v } else { -v };
                }
            }
        }
        let v = e.value(f, a, cf, cg);
        *f.add(e.target()) = v;
        if CONSERVE {
            if m != node {
                if node != u32::MAX {
                    *f.add(node as usize) = *f.add(node as usize) - gained;
                }
                node = m;
                gained = T::ZERO;
            }
            gained += v - a;
        }
    }
    if CONSERVE && node != u32::MAX {
        *f.add(node as usize) = *f.add(node as usize) - gained;
    }
}
