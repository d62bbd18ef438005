//! The fluid solver state and its time step.

use crate::collision::Collision;
use crate::d3q19::{opposite, C, Q, W};
use crate::geometry::{Geometry, RowSpan, WallRule};
use crate::kernel::{
    sweep_rows, wall_pass, BoxDims, FieldForce, FieldRelax, SimdLevel, SyncPtr, UniformForce,
    UniformRelax, WallEntry,
};
use crate::real::Real;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::sync::Arc;
use thiserror::Error;

/// Errors from building or running the fluid solver.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FluidError {
    /// A parameter out of range.
    #[error("{name} = {value} is out of range: allowed {allowed}")]
    OutOfRange {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// Allowed range in words.
        allowed: &'static str,
    },
    /// A saved state does not fit this fluid.
    #[error("saved fluid state does not fit: {what} has length {got}, expected {expected} (a state of another scene or resolution)")]
    StateMismatch {
        /// What differs.
        what: &'static str,
        /// Length here.
        expected: usize,
        /// Length in the state.
        got: usize,
    },
    /// The thread pool could not be created.
    #[error("could not create a pool of {threads} threads: {reason}")]
    Threads {
        /// Requested threads.
        threads: usize,
        /// Reason given by the OS.
        reason: String,
    },
    /// The lattice is too large for 32-bit wall-table indices.
    #[error("lattice of {nodes} nodes is too large (at most {max} box nodes)")]
    TooLarge {
        /// Box nodes.
        nodes: usize,
        /// Limit.
        max: usize,
    },
    /// The solution diverged.
    #[error("fluid diverged at step {step}: {what}. {advice}")]
    Diverged {
        /// Step at which it was detected.
        step: u64,
        /// What was seen.
        what: String,
        /// What to change.
        advice: &'static str,
    },
}

/// Numerical settings of the fluid solver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FluidConfig {
    /// Symmetric relaxation time τ (ν = (τ − 1/2)/3), lattice units.
    pub tau: f64,
    /// Collision operator.
    pub collision: Collision,
    /// Wall rule for cut links.
    pub wall: WallRule,
    /// Worker threads (≥ 1).
    pub threads: usize,
    /// Conserve mass at interpolated walls (default true): interpolated bounce-back
    /// does not conserve mass, and without this a Poiseuille tube at R = 8.5 loses
    /// 1e-8 of its density per step (1 % over a paper-length run). The loss of each
    /// link is put back into the rest population of the same wall node in the wall pass.
    pub conserve_mass: bool,
}

impl Default for FluidConfig {
    fn default() -> Self {
        Self {
            tau: 1.0,
            collision: Collision::default(),
            wall: WallRule::default(),
            threads: 1,
            conserve_mass: true,
        }
    }
}

/// Field statistics used for divergence detection and reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FieldStats {
    /// Largest |u| over the fluid nodes (lattice units).
    pub max_speed: f64,
    /// Smallest density.
    pub min_density: f64,
    /// Largest density.
    pub max_density: f64,
    /// Σ (ρ − 1) over fluid nodes.
    pub mass_deviation: f64,
    /// Whether every population is finite.
    pub finite: bool,
}

/// Lattice speed above which the solver stops: |u| = 0.3 is Mach 0.52, far outside the
/// weakly compressible regime; a healthy run at the accepted u ≤ 0.1 never gets there.
pub const DIVERGENCE_SPEED: f64 = 0.3;

/// D3Q19 fluid on a [`Geometry`], populations stored as f − w in precision `T`.
pub struct Fluid<T: Real> {
    geom: Geometry,
    dims: BoxDims,
    f: Vec<T>,
    /// false: natural layout (next step is even); true: after an even step.
    odd: bool,
    /// [0]: applied after an odd step; [1]: after an even step. Each table is ordered as
    /// the local links of every row chunk (by node) followed by the deferred links.
    wall_tables: [Vec<WallEntry<T>>; 2],
    /// Per row chunk: its local links in the tables (same for both parities).
    local_links: Vec<Range<usize>>,
    /// Node-aligned chunks of the deferred links.
    deferred_links: Vec<Range<usize>>,
    /// Lag (in natural index) after which a link's inputs are all written: nx·ny + nx + 1.
    link_lag: usize,
    config: FluidConfig,
    omega_plus: T,
    omega_minus: T,
    magic: T,
    relax_field: Option<Vec<T>>,
    force_field: Option<[Vec<T>; 3]>,
    /// The instance's own worker pool; `None` with one thread (nothing is ever spawned).
    pool: Option<Arc<rayon::ThreadPool>>,
    row_chunks: Vec<Range<usize>>,
    simd: SimdLevel,
    steps: u64,
    timing: Option<StepTimings>,
}

/// The dynamic state of a [`Fluid`]: everything that a restart needs beyond the geometry
/// and the configuration (which the owner rebuilds). Restoring it continues bit-identically.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FluidState<T: Real> {
    /// Populations (stored layout, f − w for every slot).
    #[serde(bound = "")]
    pub f: Vec<T>,
    /// AA-pattern parity (true after an even step).
    pub odd: bool,
    /// Steps taken.
    pub steps: u64,
    /// The per-node force field, if enabled (the force of the next step).
    #[serde(bound = "")]
    pub force_field: Option<[Vec<T>; 3]>,
}

/// A sweep over rows that reports each finished row (see `kernel::sweep_rows`).
type RowSweep<'a> = dyn Fn(&[RowSpan], &mut dyn FnMut(usize)) + Sync + 'a;

/// Accumulated wall time of the phases of the fluid step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StepTimings {
    /// Steps timed.
    pub steps: u64,
    /// Stream–collide sweep with the wall links fused into it, seconds.
    pub sweep_s: f64,
    /// Deferred wall links (those at the borders of the threads' row chunks), seconds.
    pub walls_s: f64,
    /// Whole steps, seconds.
    pub total_s: f64,
}

impl<T: Real> Fluid<T> {
    /// A fluid at rest (ρ = 1, u = 0) on `geom`.
    pub fn new(geom: Geometry, config: FluidConfig) -> Result<Self, FluidError> {
        if !(config.tau.is_finite() && config.tau > 0.5 && config.tau <= 1.0e3) {
            return Err(FluidError::OutOfRange {
                name: "tau",
                value: config.tau,
                allowed: "(0.5, 1000]",
            });
        }
        if let Collision::Trt { magic } = config.collision {
            if !(magic.is_finite() && magic > 0.0 && magic <= 100.0) {
                return Err(FluidError::OutOfRange {
                    name: "magic",
                    value: magic,
                    allowed: "(0, 100]",
                });
            }
        }
        if !(1..=256).contains(&config.threads) {
            return Err(FluidError::OutOfRange {
                name: "threads",
                value: config.threads as f64,
                allowed: "[1, 256]",
            });
        }
        let slot = geom.box_nodes();
        if slot * Q >= u32::MAX as usize {
            return Err(FluidError::TooLarge {
                nodes: slot,
                max: u32::MAX as usize / Q,
            });
        }
        let pool = if config.threads == 1 {
            None
        } else {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(config.threads)
                .build()
                .map_err(|e| FluidError::Threads {
                    threads: config.threads,
                    reason: e.to_string(),
                })?;
            Some(Arc::new(pool))
        };
        let (wp, wm) = config.collision.rates(config.tau);
        let dims = BoxDims {
            nx: geom.nx,
            ny: geom.ny,
            nz: geom.nz,
        };
        let row_chunks = balanced_chunks(&geom.rows, config.threads);
        let (order, local_links, deferred_links) = order_links(&geom, &row_chunks, config.threads);
        let wall_tables = build_wall_tables(
            &geom,
            config.wall,
            config.collision.magic(config.tau),
            config.tau - 0.5,
            &order,
        );
        let link_lag = geom.nx * geom.ny + geom.nx + 1;
        // Padded by one chunk: the sweep's tail loads may read past the last row.
        let f = vec![T::ZERO; slot * Q + crate::kernel::LANES];
        advise_huge_pages(&f);
        Ok(Self {
            dims,
            f,
            odd: false,
            wall_tables,
            omega_plus: T::from_f64(wp),
            omega_minus: T::from_f64(wm),
            magic: T::from_f64(config.collision.magic(config.tau)),
            config,
            relax_field: None,
            force_field: None,
            pool,
            row_chunks,
            local_links,
            deferred_links,
            link_lag,
            simd: SimdLevel::detect(),
            steps: 0,
            timing: None,
            geom,
        })
    }

    /// The geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geom
    }

    /// The configuration.
    pub fn config(&self) -> &FluidConfig {
        &self.config
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The instruction set in use.
    pub fn simd(&self) -> SimdLevel {
        self.simd
    }

    /// Use a lower instruction set (for benchmarks); ignored if unsupported.
    pub fn set_simd(&mut self, simd: SimdLevel) {
        let best = SimdLevel::detect();
        let rank = |s: SimdLevel| match s {
            SimdLevel::Baseline => 0,
            SimdLevel::Avx2 => 1,
            SimdLevel::Avx512 => 2,
        };
        if rank(simd) <= rank(best) {
            self.simd = simd;
        }
    }

    /// Memory held by the populations and the per-node fields, in bytes per box node.
    pub fn bytes_per_node(&self) -> usize {
        let t = std::mem::size_of::<T>();
        Q * t
            + self.relax_field.as_ref().map_or(0, |_| t)
            + self.force_field.as_ref().map_or(0, |_| 3 * t)
    }

    /// Switch on a per-node relaxation field (viscosity contrast), initialised to the
    /// uniform τ. Scenes without contrast never call this and never pay for it.
    pub fn enable_relaxation_field(&mut self) -> &mut [T] {
        let n = self.geom.box_nodes();
        let wp = self.omega_plus;
        self.relax_field.get_or_insert_with(|| vec![wp; n])
    }

    /// The per-node ω+ = 1/τ(x), if enabled.
    pub fn relaxation_field_mut(&mut self) -> Option<&mut [T]> {
        self.relax_field.as_deref_mut()
    }

    /// Switch on a per-node force field (added to the uniform body force), zeroed.
    pub fn enable_force_field(&mut self) -> &mut [Vec<T>; 3] {
        let n = self.geom.box_nodes();
        self.force_field
            .get_or_insert_with(|| [vec![T::ZERO; n], vec![T::ZERO; n], vec![T::ZERO; n]])
    }

    /// The per-node force field, if enabled.
    pub fn force_field_mut(&mut self) -> Option<&mut [Vec<T>; 3]> {
        self.force_field.as_mut()
    }

    /// The per-node force field, if enabled (read-only).
    pub fn force_field(&self) -> Option<&[Vec<T>; 3]> {
        self.force_field.as_ref()
    }

    /// The raw population storage and its layout, for readers that evaluate moments over
    /// contiguous runs of nodes (the immersed boundary's node velocities), which
    /// [`Fluid::populations`] would do one node at a time. With `odd == false` the
    /// deviation g_i of node n at the current time is `f[i · slot + n]`; with `odd == true`
    /// (after an odd step of the AA pattern) it is `f[opposite(i) · slot + m]`, m the
    /// neighbour of n along −c_i (periodic wrap in y and z). `slot` is
    /// [`Geometry::box_nodes`]; the slice may be longer than `Q · slot` (padding).
    pub fn population_storage(&self) -> (&[T], bool) {
        (&self.f, self.odd)
    }

    /// Advance one time step with the uniform body-force density `body_force`
    /// (lattice units) plus the per-node field if enabled.
    ///
    /// The sweep and the wall pass run inside one visit of the thread pool; with one
    /// thread they run on the calling thread (no hand-off at all).
    pub fn step(&mut self, body_force: [f64; 3]) {
        let t0 = self.timing.is_some().then(std::time::Instant::now);
        // The populations are written through this pointer only (taken from &mut self).
        let ptr = SyncPtr(self.f.as_mut_ptr());
        let this = &*self;
        let mut split = [0.0f64; 2];
        match &self.pool {
            None => split = this.step_inner(ptr, body_force, t0.is_some()),
            Some(pool) => pool.install(|| split = this.step_inner(ptr, body_force, t0.is_some())),
        }
        if let (Some(t), Some(acc)) = (t0, self.timing.as_mut()) {
            acc.sweep_s += split[0];
            acc.walls_s += split[1];
            acc.total_s += t.elapsed().as_secs_f64();
            acc.steps += 1;
        }
        self.odd = !self.odd;
        self.steps += 1;
    }

    /// Switch on step timing (two clock reads per phase and step).
    pub fn enable_timing(&mut self) {
        self.timing.get_or_insert_with(StepTimings::default);
    }

    /// Accumulated step timings, if enabled.
    pub fn timings(&self) -> Option<StepTimings> {
        self.timing
    }

    /// Sweep + wall pass; returns their wall times when `timed`.
    fn step_inner(&self, ptr: SyncPtr<T>, body_force: [f64; 3], timed: bool) -> [f64; 2] {
        let t0 = timed.then(std::time::Instant::now);
        let uniform = body_force.map(T::from_f64);
        let dims = self.dims;
        let odd = self.odd;
        let simd = self.simd;
        let rows = &self.geom.rows;
        let chunks = &self.row_chunks;
        let relax_u = UniformRelax {
            omega_plus: self.omega_plus,
            omega_minus: self.omega_minus,
        };
        let table = &self.wall_tables[if odd { 0 } else { 1 }];
        let conserve = self.config.conserve_mass;
        let c_dot_force: [T; Q] = std::array::from_fn(|i| {
            T::from_f64((0..3).map(|a| C[i][a] as f64 * body_force[a]).sum())
        });
        let field = self
            .force_field
            .as_ref()
            .map(|ff| [&ff[0][..], &ff[1][..], &ff[2][..]]);
        let walls = |entries: &[WallEntry<T>]| unsafe {
            if conserve {
                wall_pass::<T, true>(ptr, entries, &c_dot_force, field)
            } else {
                wall_pass::<T, false>(ptr, entries, &c_dot_force, field)
            }
        };
        let lag = self.link_lag;
        let local = &self.local_links;
        // One thread: plain loops on the calling thread (rayon's global pool is never used).
        let serial = self.config.threads == 1;
        // Sweep each row chunk and apply its local wall links one plane behind the front.
        let sweep = |fs: &RowSweep| {
            for_each_index(serial, chunks.len(), |c| {
                let links = &table[local[c].clone()];
                let mut next = 0;
                let mut on_row = |done: usize| {
                    let mut end = next;
                    while end < links.len() && links[end].node as usize + lag <= done {
                        end += 1;
                    }
                    if end > next {
                        walls(&links[next..end]);
                        next = end;
                    }
                };
                fs(&rows[chunks[c].clone()], &mut on_row);
                walls(&links[next..]);
            });
        };
        // Four monomorphized variants: a scene pays only for the fields it has.
        match (&self.force_field, &self.relax_field) {
            (None, None) => {
                let fs = UniformForce(uniform);
                sweep(&|rs, cb| unsafe { sweep_rows(simd, ptr, dims, rs, odd, &fs, &relax_u, cb) })
            }
            (Some(ff), None) => {
                let fs = FieldForce {
                    uniform,
                    field: [&ff[0], &ff[1], &ff[2]],
                };
                sweep(&|rs, cb| unsafe { sweep_rows(simd, ptr, dims, rs, odd, &fs, &relax_u, cb) })
            }
            (None, Some(rf)) => {
                let fs = UniformForce(uniform);
                let rl = FieldRelax {
                    omega_plus: rf,
                    magic: self.magic,
                };
                sweep(&|rs, cb| unsafe { sweep_rows(simd, ptr, dims, rs, odd, &fs, &rl, cb) })
            }
            (Some(ff), Some(rf)) => {
                let fs = FieldForce {
                    uniform,
                    field: [&ff[0], &ff[1], &ff[2]],
                };
                let rl = FieldRelax {
                    omega_plus: rf,
                    magic: self.magic,
                };
                sweep(&|rs, cb| unsafe { sweep_rows(simd, ptr, dims, rs, odd, &fs, &rl, cb) })
            }
        }
        let t1 = timed.then(std::time::Instant::now);
        let deferred = &self.deferred_links;
        for_each_index(serial, deferred.len(), |k| {
            walls(&table[deferred[k].clone()])
        });
        match (t0, t1) {
            (Some(a), Some(b)) => [b.duration_since(a).as_secs_f64(), b.elapsed().as_secs_f64()],
            _ => [0.0; 2],
        }
    }

    /// Pre-collision population deviations g_i = f_i − w_i at node `n` at the current time.
    pub fn populations(&self, n: usize) -> [f64; Q] {
        let slot = self.geom.box_nodes();
        if self.odd {
            // One division for the coordinates, then the 19 neighbours without any (this is
            // the immersed boundary's per-node velocity evaluation).
            let [x, y, z] = self.geom.coords(n);
            std::array::from_fn(|i| {
                let src = self.geom.neighbor_xyz(x, y, z, i, -1);
                self.f[opposite(i) * slot + src].to_f64()
            })
        } else {
            std::array::from_fn(|i| self.f[i * slot + n].to_f64())
        }
    }

    /// Density and velocity at node `n`: ρ = 1 + Σ g_i, u = (Σ c_i g_i + F/2)/ρ with the
    /// force density F acting at this time.
    pub fn density_velocity(&self, n: usize, force: [f64; 3]) -> (f64, [f64; 3]) {
        let g = self.populations(n);
        let (drho, j) = crate::collision::moments(&g);
        let rho = 1.0 + drho;
        (rho, std::array::from_fn(|a| (j[a] + 0.5 * force[a]) / rho))
    }

    /// The force density acting at node `n` given the uniform part.
    pub fn total_force(&self, n: usize, uniform: [f64; 3]) -> [f64; 3] {
        match &self.force_field {
            None => uniform,
            Some(ff) => std::array::from_fn(|a| uniform[a] + ff[a][n].to_f64()),
        }
    }

    /// Set the state to the equilibrium of density 1 and velocity `u(x, y, z)`.
    /// Resets the layout to natural order.
    pub fn set_equilibrium(&mut self, u: impl Fn(usize, usize, usize) -> [f64; 3] + Sync) {
        let slot = self.geom.box_nodes();
        self.odd = false;
        for n in 0..slot {
            let [x, y, z] = self.geom.coords(n);
            let v = if self.geom.fluid[n] {
                u(x, y, z)
            } else {
                [0.0; 3]
            };
            let usq = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            for i in 0..Q {
                let cu = C[i][0] as f64 * v[0] + C[i][1] as f64 * v[1] + C[i][2] as f64 * v[2];
                self.f[i * slot + n] = T::from_f64(W[i] * (3.0 * cu + 4.5 * cu * cu - 1.5 * usq));
            }
        }
    }

    /// Statistics over all fluid nodes (parallel). `force` is the uniform force now.
    pub fn stats(&self, force: [f64; 3]) -> FieldStats {
        let geom = &self.geom;
        let id = FieldStats {
            max_speed: 0.0,
            min_density: f64::INFINITY,
            max_density: f64::NEG_INFINITY,
            mass_deviation: 0.0,
            finite: true,
        };
        let row_stats = |row: &RowSpan| {
            let mut s = id;
            for x in row.x0..row.x1 {
                let n = geom.index(x, row.y, row.z);
                let (rho, u) = self.density_velocity(n, self.total_force(n, force));
                let sp = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
                s.finite &= rho.is_finite() && sp.is_finite();
                s.max_speed = s.max_speed.max(sp);
                s.min_density = s.min_density.min(rho);
                s.max_density = s.max_density.max(rho);
                s.mass_deviation += rho - 1.0;
            }
            s
        };
        let merge = |a: FieldStats, b: FieldStats| FieldStats {
            max_speed: a.max_speed.max(b.max_speed),
            min_density: a.min_density.min(b.min_density),
            max_density: a.max_density.max(b.max_density),
            mass_deviation: a.mass_deviation + b.mass_deviation,
            finite: a.finite && b.finite,
        };
        match &self.pool {
            None => geom.rows.iter().map(row_stats).fold(id, merge),
            Some(pool) => pool.install(|| geom.rows.par_iter().map(row_stats).reduce(|| id, merge)),
        }
    }

    /// Copy the dynamic state (populations, parity, step count, force field) into `out`,
    /// reusing its buffers.
    pub fn save_state_into(&self, out: &mut FluidState<T>) {
        out.f.clear();
        out.f.extend_from_slice(&self.f);
        out.odd = self.odd;
        out.steps = self.steps;
        match (&self.force_field, &mut out.force_field) {
            (None, o) => *o = None,
            (Some(src), Some(dst)) => {
                for (d, s) in dst.iter_mut().zip(src) {
                    d.clear();
                    d.extend_from_slice(s);
                }
            }
            (Some(src), o) => *o = Some(src.clone()),
        }
    }

    /// The dynamic state (see [`FluidState`]).
    pub fn save_state(&self) -> FluidState<T> {
        let mut s = FluidState {
            f: Vec::new(),
            odd: false,
            steps: 0,
            force_field: None,
        };
        self.save_state_into(&mut s);
        s
    }

    /// Restore a state saved from a fluid on the same geometry; the relaxation field (if
    /// any) is the owner's to rewrite. Lengths are checked: a state of another geometry is
    /// refused, never read out of bounds.
    pub fn restore_state(&mut self, state: &FluidState<T>) -> Result<(), FluidError> {
        let mismatch =
            |what: &'static str, expected: usize, got: usize| FluidError::StateMismatch {
                what,
                expected,
                got,
            };
        if state.f.len() != self.f.len() {
            return Err(mismatch("populations", self.f.len(), state.f.len()));
        }
        match (&mut self.force_field, &state.force_field) {
            (None, None) => {}
            (Some(dst), Some(src)) => {
                for (d, s) in dst.iter().zip(src) {
                    if d.len() != s.len() {
                        return Err(mismatch("force field", d.len(), s.len()));
                    }
                }
                for (d, s) in dst.iter_mut().zip(src) {
                    d.copy_from_slice(s);
                }
            }
            (dst, src) => {
                return Err(mismatch(
                    "force fields (0 = absent, 1 = present)",
                    dst.is_some() as usize,
                    src.is_some() as usize,
                ))
            }
        }
        self.f.copy_from_slice(&state.f);
        self.odd = state.odd;
        self.steps = state.steps;
        Ok(())
    }

    /// The instance's worker pool (`None` with one thread). Run coupled work inside
    /// `pool.install` so that it uses this instance's threads, never rayon's global pool.
    pub fn thread_pool(&self) -> Option<Arc<rayon::ThreadPool>> {
        self.pool.clone()
    }

    /// Check for divergence: non-finite values or a lattice speed above
    /// [`DIVERGENCE_SPEED`]. Returns the statistics when healthy.
    pub fn check(&self, force: [f64; 3]) -> Result<FieldStats, FluidError> {
        let s = self.stats(force);
        if !s.finite {
            return Err(FluidError::Diverged {
                step: self.steps,
                what: "non-finite density or velocity".into(),
                advice: "lower the lattice velocity u or raise the resolution",
            });
        }
        if s.max_speed > DIVERGENCE_SPEED {
            return Err(FluidError::Diverged {
                step: self.steps,
                what: format!(
                    "lattice speed {:.3} exceeds the limit {DIVERGENCE_SPEED}",
                    s.max_speed
                ),
                advice: "lower the lattice velocity u (fewer Mach-number errors) or the forcing",
            });
        }
        Ok(s)
    }
}

/// Run `f(0..n)` serially, or in parallel on the current rayon pool.
fn for_each_index(serial: bool, n: usize, f: impl Fn(usize) + Sync + Send) {
    if serial {
        (0..n).for_each(f);
    } else {
        (0..n).into_par_iter().for_each(f);
    }
}

/// The two wall tables (after odd, after even) for all links of `geom`.
///
/// `magic` is Λ = Λ+Λ− and `lambda_plus` is Λ+ = τ − 1/2 of the uniform relaxation
/// (the CLI correction depends on both; see `cli_coefficients`).
fn build_wall_tables<T: Real>(
    geom: &Geometry,
    rule: WallRule,
    magic: f64,
    lambda_plus: f64,
    order: &[usize],
) -> [Vec<WallEntry<T>>; 2] {
    let slot = geom.box_nodes();
    let at = |i: usize, n: usize| (i * slot + n) as u32;
    let mut after_odd = Vec::with_capacity(geom.links.len());
    let mut after_even = Vec::with_capacity(geom.links.len());
    let split = curvature_split(&geom.shape);
    for &k in order {
        let l = &geom.links[k];
        let (m, i) = (l.node, l.dir);
        let o = opposite(i);
        let s = geom.neighbor(m, i, -1);
        let next = geom.neighbor(m, i, 1);
        let cu = (0..3)
            .map(|a| C[i][a] as f64 * l.wall_velocity[a])
            .sum::<f64>();
        let cli = matches!(rule, WallRule::Cli | WallRule::CliPlain) && l.next_is_fluid;
        // (ca, cb, cc, cd, cf, cg): coefficients of f*_ī(m), f*_ī(m + c_i), f*_i(m), the
        // constant, c_i·F (total force) and c_i·G (uniform force).
        let (ca, cb, cc, cd, cf, cg) = if cli {
            let corrected = rule == WallRule::Cli;
            cli_coefficients(l.q, W[i], cu, split, magic, lambda_plus, corrected)
        } else {
            // CLI falls back to the force-corrected Bouzidi rule where m + c_i is solid.
            let q = match rule {
                WallRule::Halfway => 0.5,
                _ => l.q,
            };
            let split = if rule == WallRule::BouzidiPlain {
                0.0
            } else {
                split
            };
            let (ca, cb, cc, cd, cf) = bouzidi_coefficients(q, W[i], cu, split, l.next_is_fluid);
            (ca, cb, cc, cd, cf, 0.0)
        };
        // After an odd step: f*_ī(m) sits at F[ī][s], f*_ī(m+c_i) at F[ī][m],
        // f*_i(m) at F[i][m + c_i]; the target is F[i][m].
        // After an even step: f*_ī(m) at F[i][m], f*_ī(m+c_i) at F[i][m + c_i],
        // f*_i(m) at F[ī][m]; the target is the solid slot F[ī][s].
        // An unused input points at `a` (no extra cache line).
        let (a_odd, a_even) = (at(o, s), at(i, m));
        let (b_odd, b_even) = if cb != 0.0 {
            (at(o, m), at(i, next))
        } else {
            (a_odd, a_even)
        };
        let (c_odd, c_even) = if cc != 0.0 {
            (at(i, next), at(o, m))
        } else {
            (a_odd, a_even)
        };
        let e = |target, a, b, c| WallEntry {
            target,
            a,
            b,
            c,
            node: m as u32,
            dir: i as u32,
            cf: T::from_f64(cf),
            cg: T::from_f64(cg),
            ca: T::from_f64(ca),
            cb: T::from_f64(cb),
            cc: T::from_f64(cc),
            cd: T::from_f64(cd),
        };
        after_odd.push(e(at(i, m), a_odd, b_odd, c_odd));
        after_even.push(e(at(o, s), a_even, b_even, c_even));
    }
    [after_odd, after_even]
}

/// Ask for transparent huge pages on the population array (`madvise`, Linux; this VM
/// grants them only on request, `enabled = madvise`). The sweep streams 38 locations
/// 4.5 MB apart at paper size and the wall pass reads and writes scattered ones: with
/// 4 KiB pages every stream crosses a page each 1024 values and the wall links touch
/// hundreds of pages per plane. Measured at paper size, f32, A/B alternated on the shared
/// VM: +9 to +23 % (one thread), +6 to +34 % (two threads); docs/performance.md,
/// session 4. It never changes results; where the system does not grant huge pages it
/// does nothing. `CAPSIM_HUGE_PAGES=0` switches it off (for such comparisons).
fn advise_huge_pages<T>(f: &[T]) {
    #[cfg(target_os = "linux")]
    {
        const PAGE: usize = 4096;
        let p = f.as_ptr() as usize;
        let start = p.next_multiple_of(PAGE);
        let end = (p + std::mem::size_of_val(f)) / PAGE * PAGE;
        if end > start && std::env::var("CAPSIM_HUGE_PAGES").as_deref() != Ok("0") {
            // SAFETY: the range lies inside the allocation of `f` and is page-aligned;
            // MADV_HUGEPAGE only changes how the kernel backs these pages, never their
            // contents, so no Rust reference is affected. A failure is ignored (a hint).
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
}

/// Share of ∇²u = −F/ν carried by the curvature along one cut link in the undisturbed
/// force-driven flow: 1 in a plane channel (∂xx only), 1/2 in a tube (∂xx = ∂yy).
fn curvature_split(shape: &crate::geometry::Shape) -> f64 {
    match shape {
        crate::geometry::Shape::Tube { .. } => 0.5,
        crate::geometry::Shape::Channel { .. } => 1.0,
    }
}

/// Linear interpolated bounce-back (Bouzidi et al. 2001) with wall fraction `q`, weight `w`,
/// c_i·u_wall = `cu`, and the force correction −3κ·3w·`split` (κ = 1 − 2q or (2q − 1)/(2q);
/// `split` = 0 switches it off). Returns (ca, cb, cc, cd, cf) as in `build_wall_tables`.
fn bouzidi_coefficients(
    q: f64,
    w: f64,
    cu: f64,
    split: f64,
    next_is_fluid: bool,
) -> (f64, f64, f64, f64, f64) {
    let moving = 6.0 * w * cu;
    if q < 0.5 {
        if next_is_fluid {
            let k = 3.0 * (1.0 - 2.0 * q) * 3.0 * w;
            (2.0 * q, 1.0 - 2.0 * q, 0.0, moving, -split * k)
        } else {
            (1.0, 0.0, 0.0, moving, 0.0)
        }
    } else {
        let k = 3.0 * (2.0 * q - 1.0) / (2.0 * q) * 3.0 * w;
        (
            1.0 / (2.0 * q),
            0.0,
            (2.0 * q - 1.0) / (2.0 * q),
            moving / (2.0 * q),
            -split * k,
        )
    }
}

/// Central linear interpolation (Ginzburg, Verhaeghe & d'Humières 2008):
///
/// ```text
/// f_i(m) = f*_ī(m) + κ0 [f*_ī(m + c_i) − f*_i(m)],   κ0 = (1 − 2q)/(1 + 2q),
/// ```
///
/// plus 12 w (c_i·u_w)/(1 + 2q) for a moving wall. Its steady wall residual under TRT
/// (docs/fluid.md) is R = 2/(1 + 2q) [(q² − 2Λ) ∂²ε − 2Λ− s] with s = 3w (c_i·F): no Λ+
/// alone. With `corrected` the residual is subtracted: the source part exactly with the
/// local total force, the curvature part with the force balance of the flow driven by the
/// uniform force G, Λ+ ∂²ε = −3·split·3w (c_i·G). Returns (ca, cb, cc, cd, cf, cg), cf and
/// cg the coefficients of c_i·F and c_i·G:
///
/// ```text
/// cf = 12 w Λ− / (1 + 2q),   cg = 18 w · split · (q² − 2Λ) / (Λ+ (1 + 2q)).
/// ```
fn cli_coefficients(
    q: f64,
    w: f64,
    cu: f64,
    split: f64,
    magic: f64,
    lambda_plus: f64,
    corrected: bool,
) -> (f64, f64, f64, f64, f64, f64) {
    let k0 = (1.0 - 2.0 * q) / (1.0 + 2.0 * q);
    let cd = 12.0 * w * cu / (1.0 + 2.0 * q);
    let (cf, cg) = if corrected {
        let lambda_minus = magic / lambda_plus;
        (
            12.0 * w * lambda_minus / (1.0 + 2.0 * q),
            18.0 * w * split * (q * q - 2.0 * magic) / (lambda_plus * (1.0 + 2.0 * q)),
        )
    } else {
        (0.0, 0.0)
    };
    (1.0, k0, -k0, cd, cf, cg)
}

/// Split rows into contiguous chunks with about equal fluid-node counts.
fn balanced_chunks(rows: &[RowSpan], threads: usize) -> Vec<Range<usize>> {
    let total: usize = rows.iter().map(|r| r.x1 - r.x0).sum();
    // Two chunks per thread: enough for balance, few chunk borders (links at a border
    // are deferred to the second wall pass).
    let parts = (2 * threads).min(rows.len().max(1));
    let target = total.div_ceil(parts).max(1);
    let mut out = Vec::with_capacity(parts);
    let (mut start, mut acc) = (0, 0);
    for (k, r) in rows.iter().enumerate() {
        acc += r.x1 - r.x0;
        if acc >= target {
            out.push(start..k + 1);
            start = k + 1;
            acc = 0;
        }
    }
    if start < rows.len() {
        out.push(start..rows.len());
    }
    out
}

/// Order the links for the fused wall pass: for every row chunk the links whose node and
/// neighbour m + c_i both lie in the chunk's rows (by node), then all others (deferred),
/// split into node-aligned chunks. Returns (order, local ranges, deferred ranges).
#[allow(clippy::type_complexity)]
fn order_links(
    geom: &Geometry,
    row_chunks: &[Range<usize>],
    threads: usize,
) -> (Vec<usize>, Vec<Range<usize>>, Vec<Range<usize>>) {
    let index = |r: &RowSpan| geom.index(r.x0, r.y, r.z);
    // Natural-index span [lo, hi) of each chunk: from its first row's start to the start
    // of the next chunk's first row (the end of the box for the last one).
    let spans: Vec<(usize, usize)> = row_chunks
        .iter()
        .enumerate()
        .map(|(c, r)| {
            let lo = if c == 0 {
                0
            } else {
                index(&geom.rows[r.start])
            };
            let hi = row_chunks
                .get(c + 1)
                .map_or(geom.box_nodes(), |n| index(&geom.rows[n.start]));
            (lo, hi)
        })
        .collect();
    let chunk_of = |n: usize| spans.partition_point(|&(_, hi)| hi <= n);
    let mut local: Vec<Vec<usize>> = vec![Vec::new(); row_chunks.len()];
    let mut deferred = Vec::new();
    // A node's links are all local or all deferred: the mass-conserving wall pass adds each
    // link's loss to the node's rest population, and the same order of additions whatever
    // the chunking keeps a run bit-identical across thread counts (restarts included).
    let needs_defer = |l: &crate::geometry::WallLink| {
        let next = geom.neighbor(l.node, l.dir, 1);
        l.next_is_fluid && chunk_of(next) != chunk_of(l.node)
    };
    let links = &geom.links;
    let mut k = 0;
    while k < links.len() {
        let node = links[k].node;
        let mut end = k;
        while end < links.len() && links[end].node == node {
            end += 1;
        }
        if links[k..end].iter().any(needs_defer) {
            deferred.extend(k..end);
        } else {
            local[chunk_of(node)].extend(k..end);
        }
        k = end;
    }
    let mut order = Vec::with_capacity(geom.links.len());
    let mut ranges = Vec::with_capacity(local.len());
    for v in &local {
        let s = order.len();
        order.extend_from_slice(v);
        ranges.push(s..order.len());
    }
    let base = order.len();
    let deferred_links: Vec<crate::geometry::WallLink> =
        deferred.iter().map(|&k| geom.links[k]).collect();
    order.extend_from_slice(&deferred);
    let deferred_ranges = node_aligned_chunks(&deferred_links, 4 * threads)
        .into_iter()
        .map(|r| base + r.start..base + r.end)
        .collect();
    (order, ranges, deferred_ranges)
}

/// Split the links (ordered by node) into about `parts` chunks that never split the
/// links of one node (the mass-conserving wall pass updates that node's rest population).
fn node_aligned_chunks(links: &[crate::geometry::WallLink], parts: usize) -> Vec<Range<usize>> {
    let size = links.len().div_ceil(parts.max(1)).max(1);
    let mut out = Vec::new();
    let mut start = 0;
    while start < links.len() {
        let mut end = (start + size).min(links.len());
        while end < links.len() && links[end].node == links[end - 1].node {
            end += 1;
        }
        out.push(start..end);
        start = end;
    }
    out
}
