//! The fluid solver state and its time step.

use crate::collision::Collision;
use crate::d3q19::{mirror_y, opposite, C, Q, W};
use crate::geometry::{Geometry, RowSpan, WallRule};
use crate::kernel::{
    sweep_rows, wall_pass, AxialForce, BoxDims, CompactEntry, FieldForce, FieldForceVelocity,
    FieldRelax, ScreenFlag, Screened, SimdLevel, SyncPtr, UniformForce, UniformRelax, WallEntry,
    WallUpdate,
};
use crate::real::Real;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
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

impl FieldStats {
    /// The statistics of no node (the identity of the merge).
    pub const EMPTY: FieldStats = FieldStats {
        max_speed: 0.0,
        min_density: f64::INFINITY,
        max_density: f64::NEG_INFINITY,
        mass_deviation: 0.0,
        finite: true,
    };

    /// Adds one node of density `rho` and velocity `u`.
    #[inline]
    pub fn add_node(&mut self, rho: f64, u: [f64; 3]) {
        self.add_node_speed(rho, (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt());
    }

    /// Adds one node of density `rho` and speed `sp` = |u|.
    #[inline]
    pub fn add_node_speed(&mut self, rho: f64, sp: f64) {
        self.finite &= rho.is_finite() && sp.is_finite();
        self.max_speed = self.max_speed.max(sp);
        self.min_density = self.min_density.min(rho);
        self.max_density = self.max_density.max(rho);
        self.mass_deviation += rho - 1.0;
    }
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
    /// [0]: applied after an odd step; [1]: after an even step. Both tables are in node
    /// order (the links of a node in direction order), so the links of a range of planes
    /// are one contiguous range of a table.
    wall_tables: WallTables<T>,
    /// Per plane z: index of its first row in `geom.rows` (nz + 1 entries).
    plane_rows: Vec<usize>,
    /// Per plane z: index of its first link in the wall tables (nz + 1 entries).
    plane_links: Vec<usize>,
    /// Lag (in natural index) after which a link's inputs are all written: nx·ny + nx + 1.
    link_lag: usize,
    /// Plane ranges of the chunks of a plain step (a ring, see [`EdgeClaims`]).
    chunks: Vec<Range<usize>>,
    /// 0..chunks.len(): the plain step sweeps every chunk of its ring.
    chunk_order: Vec<usize>,
    /// Who applies the links of the chunks' edge planes in the sweep in progress.
    claims: EdgeClaims,
    /// Which chunks of the part in progress are claimed and done (the team sweeps of the
    /// plain and the split step, with a pool).
    team: TeamClaims,
    /// The split step's second team: the planes outside the held span.
    team_rest: TeamClaims,
    /// Work lists of a split step, rebuilt in place each split step (capacity reserved at
    /// construction, so no allocation in the time-step loop).
    split: SplitPlan,
    /// Whether the other members of a split step help the work's `after_held` before they
    /// sweep the other planes, and what decides it ([`SplitHelp`]).
    split_help: SplitHelp,
    config: FluidConfig,
    omega_plus: T,
    omega_minus: T,
    magic: T,
    relax_field: Option<Vec<T>>,
    force_field: Option<[Vec<T>; 3]>,
    /// The velocity of the last collision at the nodes swept with the force field, if
    /// enabled ([`Fluid::enable_collision_velocity`]).
    collision_velocity: Option<[Vec<T>; 3]>,
    /// Where the collision velocity is stored: half-open ranges of x and y.
    velocity_box: [(usize, usize); 2],
    /// The z-planes `(first, count)` (wrapping) whose collision velocity the current or last
    /// step stored; `None` before any step since it was enabled or a state was restored.
    velocity_planes: Option<(usize, usize)>,
    /// The instance's own worker pool; `None` with one thread (nothing is ever spawned).
    pool: Option<Arc<rayon::ThreadPool>>,
    simd: SimdLevel,
    steps: u64,
    timing: Option<StepTimings>,
    /// The divergence screen fused into the next step's sweep ([`Fluid::screen_next_step`]):
    /// requested, its verdict while the sweep runs, and the verdict of the last screened
    /// step until [`Fluid::take_screen`].
    screen_pending: bool,
    screen_flag: ScreenFlag,
    screen_result: Option<bool>,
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

/// Accumulated wall time of the phases of the fluid step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StepTimings {
    /// Steps timed.
    pub steps: u64,
    /// Stream–collide sweep with the wall links fused into it (since session 16 those of
    /// the chunks' edge planes too, see `EdgeClaims`), seconds.
    pub sweep_s: f64,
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
        let wall_tables = WallTables::new(
            build_wall_tables(
                &geom,
                config.wall,
                config.collision.magic(config.tau),
                config.tau - 0.5,
            ),
            std::env::var("CAPSIM_WIDE_WALLS").as_deref() == Ok("1"),
        );
        let (plane_rows, plane_links) = plane_index(&geom);
        // One thread: one chunk; more: eight chunks per thread (the links of a chunk's edge
        // planes wait for a neighbour, see `EdgeClaims`). Session 17, with rayon's parallel
        // loop, the paper-size half tube (d0 = 32, 160 planes) on two threads, 40 alternated
        // pairs of 20-step blocks in one process, five runs: 8 chunks against 4 took −0.074
        // to −0.145 ms of a 2.0–3.0 ms step; 10–20 chunks were no faster than 8. Session 18,
        // with the team's claims from both ends (the last chunks decide how long the first
        // thread done waits for the other): 16 chunks against 8 took −0.19 and −0.21 ms of a
        // 2.3–2.6 ms step (18 of 20 pairs, two runs in either order), 24 and 32 chunks were no
        // faster than 16; at d0 = 16 −0.02 ms.
        let parts = if config.threads == 1 {
            1
        } else {
            8 * config.threads
        };
        let mut chunks = Vec::new();
        split_planes(0..geom.nz, parts, &mut chunks);
        let chunk_order = (0..chunks.len()).collect();
        let split = SplitPlan::with_capacity(config.threads);
        let claims = EdgeClaims::new(split.ring.capacity().max(chunks.len()));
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
            collision_velocity: None,
            velocity_box: [(0, geom.nx), (0, geom.ny)],
            velocity_planes: None,
            pool,
            plane_rows,
            plane_links,
            chunks,
            chunk_order,
            claims,
            team: TeamClaims::default(),
            team_rest: TeamClaims::default(),
            split_help: SplitHelp::default(),
            screen_pending: false,
            screen_flag: ScreenFlag {
                healthy: AtomicBool::new(true),
            },
            screen_result: None,
            split,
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
            + self.collision_velocity.as_ref().map_or(0, |_| 3 * t)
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

    /// Switch on the output of the collision velocity: from now on every sweep with the
    /// force field (all planes of [`Fluid::step`], the held planes of
    /// [`Fluid::step_overlapped`]) stores at each of its fluid nodes the velocity its
    /// collision used, u = (Σ c_i f_i + F/2)/ρ (Guo et al. 2002; lattice units), with F the
    /// uniform force of the step plus the field. That is the fluid velocity at the time of
    /// the step's pre-collision populations, the one an immersed boundary moves its markers
    /// with in the standard IB–LBM step (forces at X^n, spread, collide with them, move the
    /// markers with the same u^n; Krüger et al. 2011). Reading it costs the coupling three
    /// loads per node instead of the 19 populations' moments; writing it costs the sweep
    /// 3 values per node of those planes and of the box of
    /// [`Fluid::set_collision_velocity_box`]. Requires the force field (enabled here if not).
    pub fn enable_collision_velocity(&mut self) {
        self.enable_force_field();
        let n = self.geom.box_nodes();
        self.collision_velocity
            .get_or_insert_with(|| [vec![T::ZERO; n], vec![T::ZERO; n], vec![T::ZERO; n]]);
        self.velocity_planes = None;
    }

    /// The velocity of the last step's collision `[ux, uy, uz][n]` (natural index n,
    /// lattice units), if enabled: valid at the fluid nodes of the planes
    /// [`Fluid::collision_velocity_planes`] inside the box [`Fluid::collision_velocity_box`],
    /// stale elsewhere.
    pub fn collision_velocity(&self) -> Option<[&[T]; 3]> {
        self.collision_velocity
            .as_ref()
            .map(|v| [&v[0][..], &v[1][..], &v[2][..]])
    }

    /// Store the collision velocity only in the chunks of [`crate::kernel::LANES`] nodes
    /// along x that reach the box `[x, y]` (each `(first, count)` of lattice coordinates, as
    /// `capsim_ibm::support_range` gives them; a range that wraps around the box is taken
    /// whole), or at every node (`None`, the default). An immersed boundary sets the box of
    /// its markers' support before each step, so that the sweep writes the velocity of
    /// about the nodes the interpolation reads, not of whole planes.
    pub fn set_collision_velocity_box(&mut self, b: Option<[(usize, usize); 2]>) {
        let sizes = [self.geom.nx, self.geom.ny];
        self.velocity_box = std::array::from_fn(|a| {
            let end = b.and_then(|r| r[a].0.checked_add(r[a].1));
            match (b, end) {
                (Some(r), Some(end)) if end <= sizes[a] => (r[a].0, end),
                _ => (0, sizes[a]),
            }
        });
    }

    /// The x and y ranges where the sweeps store the collision velocity, half-open `(lo, hi)`
    /// (not the `(first, count)` of [`Fluid::set_collision_velocity_box`]): nodes outside
    /// them hold stale values.
    pub fn collision_velocity_box(&self) -> [(usize, usize); 2] {
        self.velocity_box
    }

    /// The z-planes `(first, count)` (wrapping around z) whose collision velocity the step in
    /// progress or the last one stored: every plane after [`Fluid::step`], the held planes
    /// of [`Fluid::step_overlapped`]. `None` before the first step since the output was
    /// enabled or a state was restored: then nothing is valid.
    pub fn collision_velocity_planes(&self) -> Option<(usize, usize)> {
        self.velocity_planes
    }

    /// Raw pointers to the collision-velocity arrays for a sweep (taken from `&mut self`).
    /// `planes` is the span that sweep stores ([`Fluid::collision_velocity_planes`]).
    fn velocity_out(&mut self, planes: (usize, usize)) -> Option<[SyncPtr<T>; 3]> {
        if self.collision_velocity.is_some() {
            self.velocity_planes = Some(planes);
        }
        self.collision_velocity
            .as_mut()
            .map(|v| v.each_mut().map(|a| SyncPtr(a.as_mut_ptr())))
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

    /// [`Fluid::population_storage`] as a raw pointer and its length, for readers that run
    /// while other planes are being written ([`Overlap::concurrent`]): they may form slices
    /// of the locations nothing writes meanwhile, never of the whole storage.
    pub fn population_ptr(&self) -> (*const T, usize, bool) {
        (self.f.as_ptr(), self.f.len(), self.odd)
    }

    /// Advance one time step with the uniform body-force density `body_force`
    /// (lattice units) plus the per-node field if enabled.
    ///
    /// The sweep and the wall pass run inside one visit of the thread pool, as a team
    /// (`TeamClaims`: the last thread claims chunks from the back of the ring, the others
    /// from the front, so with two threads each sweeps a contiguous run); with one thread
    /// they run on the calling thread (no hand-off at all).
    pub fn step(&mut self, body_force: [f64; 3]) {
        let t0 = self.timing.is_some().then(std::time::Instant::now);
        // The populations are written through this pointer only (taken from &mut self).
        let vel = self.velocity_out((0, self.geom.nz));
        let ptr = SyncPtr(self.f.as_mut_ptr());
        let this = &*self;
        let timed = t0.is_some();
        this.claims.reset(this.chunks.len());
        let run = || {
            let field = this.field_slices();
            let ctx = this.step_ctx(ptr, vel, body_force, this.odd, &this.chunks, field);
            let a = timed.then(std::time::Instant::now);
            if this.pool.is_some() {
                let threads = this.config.threads;
                this.team.reset(this.chunk_order.len());
                let (order, team) = (&this.chunk_order, &this.team);
                run_team(threads, &|i| {
                    ctx.sweep_claimed(order, team, i == threads - 1);
                });
            } else {
                ctx.sweep(&this.chunk_order);
            }
            a.map_or(0.0, |a| a.elapsed().as_secs_f64())
        };
        let sweep_s = match &self.pool {
            None => run(),
            Some(pool) => pool.install(run),
        };
        if let (Some(t), Some(acc)) = (t0, self.timing.as_mut()) {
            acc.sweep_s += sweep_s;
            acc.total_s += t.elapsed().as_secs_f64();
            acc.steps += 1;
        }
        self.odd = !self.odd;
        self.steps += 1;
        self.finish_screen();
    }

    /// Screen the populations the next step reads (the fluid as it is now) inside that
    /// step's sweep, for [`Fluid::take_screen`]: the test of [`Fluid::screen_healthy`] on
    /// every fluid node, done on each chunk of nodes while its 19 populations are in
    /// registers for the collision, so it costs no pass over the populations of its own
    /// (a separate screen reads all of them: 1.6 ms at d0 = 32 on two threads, a coupled
    /// step's 2.5). The step's values are the same bit for bit.
    ///
    /// The verdict is about the fluid *before* that step: a field the screen accepts is
    /// one that [`Fluid::check`] accepts (the argument of [`Fluid::check_divergence`]), a
    /// field it rejects may still be healthy (within 0.1 % of the speed limit, or a
    /// density outside (0.5, 2)), so a rejection is for [`Fluid::check`] to decide.
    pub fn screen_next_step(&mut self) {
        self.screen_pending = true;
        self.screen_flag.healthy.store(true, Ordering::Relaxed);
    }

    /// The verdict of the last step if it was screened ([`Fluid::screen_next_step`]; true:
    /// every fluid node was plainly healthy before that step), once; `None` if the last step
    /// was not screened or the verdict was taken. A verdict never outlives its step, so a
    /// caller cannot read an older step's.
    pub fn take_screen(&mut self) -> Option<bool> {
        self.screen_result.take()
    }

    /// Record the step's verdict, or none for a step that was not screened (called once the
    /// step's sweeps are over).
    fn finish_screen(&mut self) {
        self.screen_result = std::mem::take(&mut self.screen_pending)
            .then(|| self.screen_flag.healthy.load(Ordering::Relaxed));
    }

    /// One time step split in two, with work in between and beside (the immersed
    /// boundary's coupling overlapped with the fluid sweep).
    ///
    /// 1. The planes of `held` are swept, with their wall links whose inputs all lie in
    ///    `held`. The moments (density, velocity) of every node of the planes
    ///    `held.start + 1 ..= held.start + held.len − 2` are now those of the new time:
    ///    a node's populations arrive from its neighbours at most one plane away (AA pattern,
    ///    module `kernel`) and its wall links read at most one plane away.
    /// 2. [`Overlap::after_held`] runs with the fluid at the new time (parity and step count
    ///    already advanced); it may read those nodes and the force field, nothing else.
    /// 3. [`Overlap::concurrent`] runs beside the sweep of all other planes (and the
    ///    remaining wall links), with the force field handed to it: that sweep runs the
    ///    uniform-force kernel and never reads the field, so the field must be zero outside
    ///    the interior of `held` (the caller's contract: an immersed boundary spreads only
    ///    inside its support, and `held` covers the support plus one plane). The thread that
    ///    ran the work then joins the sweep, claiming chunks from the far end of the list
    ///    (`TeamClaims`).
    ///
    /// With a pool the three phases are one team run (since session 19): the threads other
    /// than the work's go on to the other planes as soon as no held chunk is left to claim,
    /// instead of waiting for the held part's last chunk and a hand-off (at d0 = 32 the two
    /// threads ended their held chunks 45–280 µs apart, medians of 60-step timelines, and
    /// the hand-off took another 25–40 µs). The work's thread is the team's first member,
    /// the thread of its root `rayon::join`: it waits for the held part, applies its
    /// boundaries, runs the work, then claims chunks of the other planes from the back. A
    /// work thread chosen as the member that finished the held part last was a thief of
    /// that join as often as not, and then the other member, done with its planes, slept in
    /// the join and woke 40–50 µs after the work (d0 = 12, three pairs of processes: 0.49,
    /// 0.49 and 0.55 ms per step against 0.45, 0.42 and 0.51 for session 18's two phases).
    /// The boundaries between two held chunks belong to the held part's pass (the field's
    /// kernels), the others to whichever pass finds both chunks done. A panic in any part
    /// reaches the caller with the force field put back, but the fluid is then half a step
    /// on (parity and step count advanced, some planes swept): restore a saved state.
    ///
    /// With a pool, each part is swept by a team of the pool's threads that claim chunks
    /// from a shared list and wait for each other by spinning, not through rayon's
    /// scheduler: in session 18's timelines at d0 = 32 a thread that ran out of chunks in a
    /// rayon parallel loop fell asleep and woke 0.15–0.18 ms after the last chunk, and the
    /// loop's halves left up to one 15-plane chunk (0.26 ms) of imbalance at the end of the
    /// phase (docs/performance.md, session 18).
    ///
    /// Each population location is read and written by one node per step whatever the
    /// order of the nodes (AA pattern), every node takes the operations of [`Fluid::step`]
    /// and every node's wall links are applied together in the same order, so the result is
    /// the one of `step` bit for bit (up to the sign of zero forces outside `held`). With no
    /// pool (one thread) the phases run in sequence, the concurrent work after the other
    /// planes' sweep. Falls back to `step` followed by the two calls when `held` leaves fewer
    /// than two planes on either side of the split (then nothing overlaps). A span that
    /// would leave a single plane on one side of the periodic seam, inside it or outside, is
    /// held one plane wider there (`no_single_plane_pieces`). Allocation-free.
    pub fn step_overlapped(
        &mut self,
        body_force: [f64; 3],
        held: PlaneSpan,
        work: &mut dyn Overlap<T>,
    ) -> OverlapTimes {
        let t0 = std::time::Instant::now();
        let nz = self.geom.nz;
        let fits = held.start < nz && held.len >= 2 && held.len + 2 <= nz;
        let held = fits.then(|| no_single_plane_pieces(held, nz)).flatten();
        let (fits, held) = match held {
            Some(h) => (true, h),
            None => (false, PlaneSpan { start: 0, len: 0 }),
        };
        if fits && self.pool.is_none() {
            return self.step_held_first(body_force, held, work, t0);
        }
        if !fits {
            self.step(body_force);
            // The work runs on this instance's pool (if any), as it would inside a split step.
            let mut run = |this: &mut Self| {
                let t1 = std::time::Instant::now();
                let mut field = this.force_field.take();
                work.after_held(this, field.as_ref());
                let t2 = std::time::Instant::now();
                work.concurrent(this, field.as_mut());
                this.force_field = field;
                (t1, t2, std::time::Instant::now())
            };
            let (t1, t2, t3) = match self.pool.clone() {
                Some(pool) => pool.install(|| run(self)),
                None => run(self),
            };
            return OverlapTimes {
                held_s: (t1 - t0).as_secs_f64(),
                after_held_s: (t2 - t1).as_secs_f64(),
                concurrent_s: (t3 - t2).as_secs_f64(),
                rest_s: 0.0,
                work_s: (t3 - t2).as_secs_f64(),
                overlapped: false,
                sequential: false,
            };
        }
        let threads = self.config.threads;
        self.split.plan(held, nz, threads);
        self.claims.reset(self.split.ring.len());
        let pool = self.pool.clone().expect("checked above");
        let help = self.split_help.on;
        let odd = self.odd;
        let vel = self.velocity_out((held.start, held.len));
        let ptr = SyncPtr(self.f.as_mut_ptr());
        // The work sees the fluid at the new time (parity and step count advanced); it reads
        // only the held interior, and only once that is final (below). The sweeps keep the
        // old parity in their contexts.
        self.odd = !odd;
        self.steps += 1;
        // The field is moved out (no copy): the held sweep reads it through `held_field`,
        // the work gets it once every held chunk is done, and the fluid shows none meanwhile
        // (so the other planes' context takes the uniform-force kernels).
        let mut field = self.force_field.take();
        let field_at = SyncMut(&mut field as *mut Option<[Vec<T>; 3]>);
        // SAFETY: the slices point into `field`'s buffers, which nothing moves or frees before
        // the work gets `&mut field` (below), and they are dead by then: they are read by the
        // held chunks and the held part's boundary pass only, all of which happen before the
        // work starts (every held chunk's `finish_one`, sequentially consistent, precedes the
        // work thread's load that sees the part done, and the held boundary pass runs on the
        // work thread itself, before the work). The work may do anything with the field.
        let held_field = field.as_ref().map(|ff| {
            ff.each_ref()
                .map(|v| unsafe { std::slice::from_raw_parts(v.as_ptr(), v.len()) })
        });
        let work_at = SyncMut(work as *mut dyn Overlap<T>);
        let clock = SplitClock::new(t0);
        // A panic in any member reaches the caller after the field is put back.
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.install(|| {
                let this = &*self;
                let ctx_held =
                    this.step_ctx(ptr, vel, body_force, odd, &this.split.ring, held_field);
                let ctx_rest = this.step_ctx(ptr, None, body_force, odd, &this.split.ring, None);
                let (held_list, rest_list) = (&this.split.held, &this.split.rest);
                let plan = &this.split;
                let (team, team_rest) = (&this.team, &this.team_rest);
                team.reset(held_list.len());
                team_rest.reset(rest_list.len());
                let (ctx_held, ctx_rest, clock) = (&ctx_held, &ctx_rest, &clock);
                let (field_at, work_at) = (&field_at, &work_at);
                // The boundaries of the other planes' end pass: every one with a chunk of theirs
                // (those between two held chunks are the held part's, applied with the field).
                let rest_boundary = |b: usize| plan.boundary_touches(b, false);
                // The other planes' sweep ends when the last member that swept some of them is
                // through its boundary pass.
                let rest_done = |swept: usize| {
                    if swept > 0 {
                        clock.mark_latest(&clock.rest_done);
                    }
                };
                run_team(threads, &|i| {
                    // Part 1: the held planes, with the force field. Member 0 (the thread that
                    // runs the team's root join, so it never waits on a join for the others)
                    // does the work once they are done; the others go on to the other planes
                    // as soon as no held chunk is left.
                    let last = ctx_held.sweep_held_part(held_list, team);
                    if i != 0 {
                        if help {
                            // Run the pool's jobs (the work's parallel loops in
                            // `after_held`) until it is done, or a member panicked; between
                            // jobs the core goes to whoever needs it (an oversubscribed
                            // host may have descheduled the work's thread).
                            while clock.after_held_done.load(Ordering::Acquire) == 0
                                && !team.is_poisoned()
                            {
                                if rayon::yield_now() != Some(rayon::Yield::Executed) {
                                    std::thread::yield_now();
                                }
                            }
                        }
                        rest_done(ctx_rest.sweep_claimed_where(
                            rest_list,
                            team_rest,
                            false,
                            &rest_boundary,
                        ));
                        return;
                    }
                    if !last && !team.wait_finished(held_list.len()) {
                        return; // a member panicked in a held chunk
                    }
                    // The held chunks are done: their boundaries (each applied once: the rest
                    // part's end pass never takes one between two held chunks) make the held
                    // interior final. The boundaries between a held and another chunk go to
                    // whichever pass finds both done.
                    ctx_held.untaken_boundaries_where(&|b| plan.boundary_touches(b, true));
                    clock.mark(&clock.held_done);
                    team_rest.set_reserved(rayon::current_thread_index());
                    // SAFETY: one member gets here (member 0), once per step, after every held
                    // chunk is done; the work and the field are touched by no one else until the
                    // team is over (see `held_field`).
                    let (work, field) = unsafe { (&mut *work_at.0, &mut *field_at.0) };
                    {
                        // Marked on unwind too: a member waiting for it must not spin on.
                        let _done = MarkOnDrop(clock, &clock.after_held_done);
                        work.after_held(this, field.as_ref());
                    }
                    work.concurrent(this, field.as_mut());
                    clock.mark(&clock.work_done);
                    // Then chunks from the far end of the list, towards the others.
                    rest_done(ctx_rest.sweep_claimed_where(
                        rest_list,
                        team_rest,
                        true,
                        &rest_boundary,
                    ));
                });
            })
        }));
        self.force_field = field;
        if let Err(panic) = run {
            std::panic::resume_unwind(panic);
        }
        self.finish_screen();
        let t3 = std::time::Instant::now();
        let at = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::SeqCst) as f64 * 1e-9;
        let (held_s, after_s, work_end_s, rest_end_s) = (
            at(&clock.held_done),
            at(&clock.after_held_done),
            at(&clock.work_done),
            at(&clock.rest_done),
        );
        let total_s = (t3 - t0).as_secs_f64();
        // The other planes' sweep may start before the held part is done (a thread done with
        // its held chunks goes on at once) and ends with their last chunk.
        let times = OverlapTimes {
            held_s,
            after_held_s: after_s - held_s,
            concurrent_s: total_s - after_s,
            rest_s: (rest_end_s - after_s).max(0.0),
            work_s: work_end_s - after_s,
            overlapped: true,
            sequential: false,
        };
        self.split_help.update(work_end_s - rest_end_s, total_s);
        self.record_split_timing(&times, t0);
        times
    }

    /// [`Fluid::step_overlapped`] on one thread: the same three phases in sequence (held
    /// planes with the force field, `after_held`, the other planes with the uniform-force
    /// kernel, then `concurrent`). Nothing overlaps, but the planes outside `held` skip
    /// the force field's loads (the field is zero there, the caller's contract), and
    /// `after_held` reads planes the sweep has just written. Bit-identical to `step`
    /// followed by the two calls, as the split step is.
    fn step_held_first(
        &mut self,
        body_force: [f64; 3],
        held: PlaneSpan,
        work: &mut dyn Overlap<T>,
        t0: std::time::Instant,
    ) -> OverlapTimes {
        let nz = self.geom.nz;
        self.split.plan(held, nz, 1);
        self.claims.reset(self.split.ring.len());
        let odd = self.odd;
        let vel = self.velocity_out((held.start, held.len));
        let ptr = SyncPtr(self.f.as_mut_ptr());
        self.sweep_split_part(ptr, vel, body_force, odd, SplitPart::Held);
        let t1 = std::time::Instant::now();
        self.odd = !odd;
        self.steps += 1;
        let mut field = self.force_field.take();
        work.after_held(self, field.as_ref());
        let t2 = std::time::Instant::now();
        let ptr = SyncPtr(self.f.as_mut_ptr());
        self.sweep_split_part(ptr, None, body_force, odd, SplitPart::Rest);
        let t3 = std::time::Instant::now();
        work.concurrent(self, field.as_mut());
        self.force_field = field;
        self.finish_screen();
        let t4 = std::time::Instant::now();
        let times = OverlapTimes {
            held_s: (t1 - t0).as_secs_f64(),
            after_held_s: (t2 - t1).as_secs_f64(),
            concurrent_s: (t4 - t2).as_secs_f64(),
            rest_s: (t3 - t2).as_secs_f64(),
            work_s: (t4 - t3).as_secs_f64(),
            overlapped: false,
            sequential: true,
        };
        self.record_split_timing(&times, t0);
        times
    }

    /// One part of the current split plan, swept with parity `odd` through `ptr` (taken
    /// from this fluid's populations): its chunks with their wall links, the edge planes'
    /// as [`EdgeClaims`] decides across both parts (the plan resets the claims). The held
    /// part sees the force field; the rest part runs while the field is moved out.
    fn sweep_split_part(
        &self,
        ptr: SyncPtr<T>,
        vel: Option<[SyncPtr<T>; 3]>,
        body_force: [f64; 3],
        odd: bool,
        part: SplitPart,
    ) {
        let field = self.field_slices();
        let ctx = self.step_ctx(ptr, vel, body_force, odd, &self.split.ring, field);
        ctx.sweep(match part {
            SplitPart::Held => &self.split.held,
            SplitPart::Rest => &self.split.rest,
        });
    }

    /// Step timing of a split step that started at `t0` (if timing is on).
    fn record_split_timing(&mut self, times: &OverlapTimes, t0: std::time::Instant) {
        if let Some(acc) = self.timing.as_mut() {
            acc.sweep_s += times.held_s + times.rest_s;
            acc.total_s += t0.elapsed().as_secs_f64();
            acc.steps += 1;
        }
    }

    /// Whether the next split step's other members first help the work's `after_held` (its
    /// parallel loops) before they sweep the planes outside the held span. Measured at every
    /// split step: on once the work has ended more than 2 % of the step after the sweep (a
    /// moving mean), off below −5 %; `CAPSIM_SPLIT_HELP=on|off` fixes it. A work that has
    /// parallel work to do before the concurrent phase (the coupling's node evaluation)
    /// does it in `after_held` when this is true.
    pub fn split_help(&self) -> bool {
        self.split_help.on
    }

    /// Switch on step timing (two clock reads per phase and step).
    pub fn enable_timing(&mut self) {
        self.timing.get_or_insert_with(StepTimings::default);
    }

    /// Accumulated step timings, if enabled.
    pub fn timings(&self) -> Option<StepTimings> {
        self.timing
    }

    /// This fluid's force field as the sweep's context takes it.
    fn field_slices(&self) -> Option<[&[T]; 3]> {
        self.force_field
            .as_ref()
            .map(|ff| [&ff[0][..], &ff[1][..], &ff[2][..]])
    }

    /// The context of a sweep of parity `odd` (true: an odd step) over chunks of `ring`,
    /// with the force field `field` (the fluid's own: [`Fluid::field_slices`]) and the
    /// other fields this fluid has now; `vel` (from [`Fluid::velocity_out`]) receives the
    /// collision velocity of the nodes swept with the force field.
    fn step_ctx<'a>(
        &'a self,
        ptr: SyncPtr<T>,
        vel: Option<[SyncPtr<T>; 3]>,
        body_force: [f64; 3],
        odd: bool,
        ring: &'a [Range<usize>],
        field: Option<[&'a [T]; 3]>,
    ) -> StepCtx<'a, T> {
        StepCtx {
            ring,
            claims: &self.claims,
            ptr,
            vel,
            vel_box: self.velocity_box,
            dims: self.dims,
            odd,
            simd: self.simd,
            rows: &self.geom.rows,
            plane_rows: &self.plane_rows,
            plane_links: &self.plane_links,
            table: self.wall_tables.get(if odd { 0 } else { 1 }),
            conserve: self.config.conserve_mass,
            c_dot_force: std::array::from_fn(|i| {
                T::from_f64((0..3).map(|a| C[i][a] as f64 * body_force[a]).sum())
            }),
            uniform: body_force.map(T::from_f64),
            field,
            relax: self.relax_field.as_deref(),
            relax_u: UniformRelax {
                omega_plus: self.omega_plus,
                omega_minus: self.omega_minus,
            },
            magic: self.magic,
            lag: self.link_lag,
            // One thread: nothing else competes for the memory bandwidth.
            prefetch_inputs: self.config.threads == 1,
            screen: self.screen_pending.then_some(&self.screen_flag),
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
    ///
    /// Per node: ρ = 1 + Σ g_i and u = (Σ c_i g_i + F/2)/ρ as in [`Fluid::density_velocity`],
    /// swept row by row (see the comment inside).
    pub fn stats(&self, force: [f64; 3]) -> FieldStats {
        let geom = &self.geom;
        let id = FieldStats::EMPTY;
        let slot = geom.box_nodes();
        let (f, odd) = (&self.f, self.odd);
        // Per row, in chunks of up to STATS_CHUNK nodes: one pass per population over
        // consecutive addresses (after an odd step at the neighbours along −c_i, the same
        // shift for the whole run: x is never periodic and no fluid node lies on x = 0 or
        // nx − 1), then the nodes in x order. Each node gets the operations of
        // `density_velocity` in the same order, so the statistics are those of the
        // node-by-node pass bit for bit (test `stats_match_the_node_by_node_pass`), without
        // its 19 scattered loads per node.
        let simd = self.simd;
        let row_stats = |row: &RowSpan| {
            let mut s = id;
            let mut x0 = row.x0;
            while x0 < row.x1 {
                let len = (row.x1 - x0).min(STATS_CHUNK);
                let n0 = geom.index(x0, row.y, row.z);
                let mut sums = [[0.0f64; STATS_CHUNK]; 4];
                let bases: [usize; Q] = std::array::from_fn(|i| {
                    if odd {
                        opposite(i) * slot + geom.neighbor_xyz(x0, row.y, row.z, i, -1)
                    } else {
                        i * slot + n0
                    }
                });
                let field = self.force_field.as_ref().map(|ff| {
                    let [fx, fy, fz] = ff.each_ref().map(|v| &v[n0..n0 + len]);
                    [fx, fy, fz]
                });
                stats_chunk(simd, f, &bases, len, field, force, &mut sums);
                let [rho, speed, ..] = &sums;
                for k in 0..len {
                    s.add_node_speed(rho[k], speed[k]);
                }
                x0 += len;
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
        self.velocity_planes = None;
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

    /// [`Fluid::check`] without the statistics, for a time-step loop that only needs to know
    /// that the fluid is healthy: the same verdict and, on divergence, the same error.
    ///
    /// A screen runs first, in the lattice precision with the 19 sums of 16 nodes in
    /// registers (one pass over the populations, memory-bound). It accepts the field only
    /// when every fluid node is plainly healthy: every population deviation |g_i| ≤ 0.5,
    /// 0.5 < ρ < 2, and (j + F/2)² ≤ (0.999 · 0.3)² ρ². Inside that band the f32 round-off
    /// is bounded: ρ − 1 and each j_a are sums of at most 19 terms of size ≤ 0.5, so their
    /// errors are below 18 · 2⁻²⁴ · 9.5 ≈ 1e-5, and the speed |j + F/2|/ρ with ρ > 0.5 is off
    /// by less than 2e-5 (plus a few ulps for the squares), far inside the margin of
    /// 0.001 · 0.3 = 3e-4. So whatever it accepts [`Fluid::check`] accepts too (no false
    /// negative). Anything else goes to [`Fluid::check`], which decides and words the error:
    /// a healthy field within 0.1 % of the limit, a density outside the band, a NaN or an
    /// infinity (they fail the comparisons). Session 14, the d0 = 32 half tube on two threads
    /// (`examples/stats`): about a third of the time of the f64 statistics, whose sums in L1
    /// made them compute-bound.
    pub fn check_divergence(&self, force: [f64; 3]) -> Result<(), FluidError> {
        if self.screen_healthy(force) {
            return Ok(());
        }
        self.check(force).map(|_| ())
    }

    /// The screen of [`Fluid::check_divergence`]: true if every fluid node is clearly
    /// healthy.
    pub fn screen_healthy(&self, force: [f64; 3]) -> bool {
        let geom = &self.geom;
        let slot = geom.box_nodes();
        let (f, odd, simd) = (&self.f[..], self.odd, self.simd);
        let field = self
            .force_field
            .as_ref()
            .map(|ff| [&ff[0][..], &ff[1][..], &ff[2][..]]);
        let row_ok = |row: &RowSpan| {
            // After an odd step population i of node x sits at the neighbour along −c_i:
            // the same shift for the whole row (x is never periodic, as in `stats`).
            let bases: [usize; Q] = std::array::from_fn(|i| {
                if odd {
                    opposite(i) * slot + geom.neighbor_xyz(row.x0, row.y, row.z, i, -1)
                } else {
                    i * slot + geom.index(row.x0, row.y, row.z)
                }
            });
            let n0 = geom.index(row.x0, row.y, row.z);
            screen_row(
                simd,
                f,
                &bases,
                n0,
                row.x1 - row.x0,
                field,
                force,
                SCREEN_LIM2,
            )
        };
        match &self.pool {
            None => geom.rows.iter().all(row_ok),
            Some(pool) => pool.install(|| geom.rows.par_iter().all(row_ok)),
        }
    }
}

/// Relative margin below [`DIVERGENCE_SPEED`] under which [`Fluid::screen_healthy`] accepts a
/// node without the exact check.
const SCREEN_MARGIN: f64 = 1e-3;

/// The screen's squared speed limit, (0.999 · [`DIVERGENCE_SPEED`])².
pub(crate) const SCREEN_LIM2: f64 =
    DIVERGENCE_SPEED * (1.0 - SCREEN_MARGIN) * (DIVERGENCE_SPEED * (1.0 - SCREEN_MARGIN));

/// Nodes per block of the screen (one AVX-512 register of f32).
const SCREEN_BLOCK: usize = 16;

/// The screen of one row of `len` nodes (natural index `n0` of the first), population i of
/// node k at `f[bases[i] + k]`: every node has |g_i| ≤ 0.5, 0.5 < ρ = 1 + Σ g_i < 2 and
/// |Σ c_i g_i + F/2|² ≤ `lim2` ρ², in precision T (the band of [`Fluid::check_divergence`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn screen_row_impl<T: Real>(
    f: &[T],
    bases: &[usize; Q],
    n0: usize,
    len: usize,
    field: Option<[&[T]; 3]>,
    uniform: [f64; 3],
    lim2: f64,
) -> bool {
    const B: usize = SCREEN_BLOCK;
    let half = T::from_f64(0.5);
    let uniform_half = uniform.map(|u| T::from_f64(0.5 * u));
    let lim2 = T::from_f64(lim2);
    let (g_max, r_lo, r_hi) = (T::from_f64(0.5), T::from_f64(0.5), T::from_f64(2.0));
    let mut ok = true;
    let mut x = 0;
    while x < len {
        let lanes = (len - x).min(B);
        let mut rho = [T::ZERO; B];
        let mut j = [[T::ZERO; B]; 3];
        // Every |g_i| ≤ 0.5 (a NaN fails `<=` and makes the block fail).
        let mut small = [true; B];
        for i in 0..Q {
            let at = bases[i] + x;
            let g: [T; B] = if lanes == B {
                let g = &f[at..at + B];
                std::array::from_fn(|l| g[l])
            } else {
                let g = &f[at..at + lanes];
                std::array::from_fn(|l| if l < lanes { g[l] } else { T::ZERO })
            };
            for l in 0..B {
                rho[l] += g[l];
                small[l] &= (g[l] <= g_max) & (-g[l] <= g_max);
            }
            for (a, ja) in j.iter_mut().enumerate() {
                match C[i][a] {
                    1 => (0..B).for_each(|l| ja[l] += g[l]),
                    -1 => (0..B).for_each(|l| ja[l] = ja[l] - g[l]),
                    _ => {}
                }
            }
        }
        let mut p: [[T; B]; 3] = j;
        for (a, pa) in p.iter_mut().enumerate() {
            for l in 0..B {
                pa[l] += uniform_half[a];
            }
            if let Some(ff) = field {
                let fa = &ff[a][n0 + x..n0 + x + lanes];
                for l in 0..lanes {
                    pa[l] += half * fa[l];
                }
            }
        }
        for l in 0..B {
            let r = T::ONE + rho[l];
            let p2 = p[0][l] * p[0][l] + p[1][l] * p[1][l] + p[2][l] * p[2][l];
            // NaN fails every comparison.
            ok &= small[l] & (r > r_lo) & (r < r_hi) & (p2 <= lim2 * r * r);
        }
        x += lanes;
    }
    ok
}

/// One `#[target_feature]` copy of a generic kernel `$impl_` (its body `#[inline(always)]`)
/// per instruction set, and `$name(simd, ..)`, which calls the copy for `simd` (as the sweep's
/// `sweep_rows_for` does): each copy is vectorized for its features.
macro_rules! simd_dispatch {
    ($(#[$doc:meta])* fn $name:ident / $impl_:ident ($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)?) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        fn $name<T: Real>(simd: SimdLevel, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx512<T: Real>($($arg: $ty),*) $(-> $ret)? {
                    $impl_($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2<T: Real>($($arg: $ty),*) $(-> $ret)? {
                    $impl_($($arg),*)
                }
                // SAFETY: the lattice's SimdLevel is at most what the CPU supports (detected;
                // CAPSIM_SIMD can only lower it).
                match simd {
                    SimdLevel::Avx512 => return unsafe { avx512($($arg),*) },
                    SimdLevel::Avx2 => return unsafe { avx2($($arg),*) },
                    SimdLevel::Baseline => {}
                }
            }
            let _ = simd;
            $impl_($($arg),*)
        }
    };
}

simd_dispatch! {
    /// [`screen_row_impl`] compiled for `simd`.
    fn screen_row / screen_row_impl(
        f: &[T],
        bases: &[usize; Q],
        n0: usize,
        len: usize,
        field: Option<[&[T]; 3]>,
        uniform: [f64; 3],
        lim2: f64
    ) -> bool
}

/// The two wall tables (after odd, after even), in the compact form
/// ([`CompactEntry`], 28 B per link in f32 instead of 48, 40 instead of 72 in f64) when
/// every entry has one: the Bouzidi and halfway rules with walls at rest, on a box of fewer
/// than 2^27 nodes (a larger box keeps the wide form). The table is a stream the wall pass
/// reads once per step (10.8 MB at paper size in the wide form, against 122 MB of
/// population traffic). Same values (test
/// `compact_wall_tables_are_the_wide_ones_bit_for_bit`); alternated `examples/blocks` runs
/// at paper size, f32: about +4 % on one thread, within the host's swings on two
/// (session 12, docs/performance.md).
/// `CAPSIM_WIDE_WALLS=1` keeps the wide form, for such comparisons.
enum WallTables<T> {
    Wide([Vec<WallEntry<T>>; 2]),
    Compact([Vec<CompactEntry<T>>; 2]),
}

impl<T: Real> WallTables<T> {
    /// The compact form of `wide` if every entry has one and `keep_wide` is false.
    fn new(wide: [Vec<WallEntry<T>>; 2], keep_wide: bool) -> Self {
        if keep_wide {
            return WallTables::Wide(wide);
        }
        let compact: Option<Vec<Vec<CompactEntry<T>>>> = wide
            .iter()
            .map(|t| t.iter().map(CompactEntry::from_wide).collect())
            .collect();
        match compact {
            Some(c) => {
                let [odd, even]: [Vec<CompactEntry<T>>; 2] = c.try_into().expect("two tables");
                WallTables::Compact([odd, even])
            }
            _ => WallTables::Wide(wide),
        }
    }

    fn get(&self, k: usize) -> WallSlice<'_, T> {
        match self {
            WallTables::Wide(t) => WallSlice::Wide(&t[k]),
            WallTables::Compact(t) => WallSlice::Compact(&t[k]),
        }
    }
}

/// A range of one wall table.
enum WallSlice<'a, T> {
    Wide(&'a [WallEntry<T>]),
    Compact(&'a [CompactEntry<T>]),
}

impl<T> Clone for WallSlice<'_, T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for WallSlice<'_, T> {}

impl<'a, T: Real> WallSlice<'a, T> {
    fn len(&self) -> usize {
        match self {
            WallSlice::Wide(t) => t.len(),
            WallSlice::Compact(t) => t.len(),
        }
    }

    /// The node of entry `k`.
    fn node(&self, k: usize) -> usize {
        match self {
            WallSlice::Wide(t) => t[k].node() as usize,
            WallSlice::Compact(t) => t[k].node() as usize,
        }
    }

    fn range(&self, r: Range<usize>) -> WallSlice<'a, T> {
        match *self {
            WallSlice::Wide(t) => WallSlice::Wide(&t[r]),
            WallSlice::Compact(t) => WallSlice::Compact(&t[r]),
        }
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
) -> [Vec<WallEntry<T>>; 2] {
    let slot = geom.box_nodes();
    let at = |i: usize, n: usize| (i * slot + n) as u32;
    let mut after_odd = Vec::with_capacity(geom.links.len());
    let mut after_even = Vec::with_capacity(geom.links.len());
    let split = curvature_split(&geom.shape);
    // In node order (as the geometry lists them): the links of a range of planes are then
    // one contiguous range of each table.
    for l in &geom.links {
        let (m, i) = (l.node, l.dir);
        let o = opposite(i);
        let s = geom.neighbor(m, i, -1);
        let next = geom.neighbor(m, i, 1);
        if l.mirror {
            // A link across the mirror plane (`Geometry::mirrored_y`): f_i(m) = f*_i'(s')
            // with s' the mirror image of s and i' = mirror(i). After an odd step f*_i'(s')
            // sits at F[i'][s' + c_i'] = F[i'][m]; after an even step at F[ī'][s']. The
            // targets are those of a wall link. A pure copy: v − a = 0, so the mass
            // correction of `wall_pass` leaves it alone.
            let j = geom.mirror_y.expect("mirror links only in a half domain");
            let ip = mirror_y(i);
            let sp = geom.mirror_node(s, j);
            let (a_odd, a_even) = (at(ip, m), at(opposite(ip), sp));
            let e = |target, a| WallEntry {
                target,
                a,
                b: a,
                c: a,
                node: m as u32,
                dir: i as u32,
                cf: T::ZERO,
                cg: T::ZERO,
                ca: T::ONE,
                cb: T::ZERO,
                cc: T::ZERO,
                cd: T::ZERO,
            };
            after_odd.push(e(at(i, m), a_odd));
            after_even.push(e(at(o, s), a_even));
            continue;
        }
        // In a half domain, m + c_i may lie below the mirror plane: f*_ī(m + c_i) is then
        // f*_k(n') with n' its mirror image and k = mirror(ī), which sits at F[k][m] after
        // an odd step (n' + c_k = m) and at F[k̄][n'] after an even step.
        let below = geom
            .mirror_y
            .filter(|&j| geom.coords(next)[1] < j)
            .map(|j| (mirror_y(o), geom.mirror_node(next, j)));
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
            match below {
                Some((k, np)) => (at(k, m), at(opposite(k), np)),
                None => (at(o, m), at(i, next)),
            }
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

/// A cyclic range of z-planes: `start, start + 1, …, start + len − 1`, each mod nz.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlaneSpan {
    /// First plane, `0 ≤ start < nz`.
    pub start: usize,
    /// Number of planes.
    pub len: usize,
}

/// Work that a split step ([`Fluid::step_overlapped`]) runs once its held planes are swept,
/// beside the sweep of the other planes.
pub trait Overlap<T: Real>: Send {
    /// Runs when the held planes are at the new time (which nodes may be read:
    /// [`Fluid::step_overlapped`]). With a pool the other planes are being swept meanwhile,
    /// so the rule of [`Overlap::concurrent`] holds here too: populations only at those
    /// nodes and only through [`Fluid::population_ptr`].
    ///
    /// `force_field` is the fluid's per-node force field (if enabled): the fluid itself
    /// shows none while a split step runs (`fluid.force_field()` is `None`).
    fn after_held(&mut self, fluid: &Fluid<T>, force_field: Option<&[Vec<T>; 3]>);
    /// Runs beside the sweep of the other planes, with the per-node force field (if enabled),
    /// which that sweep does not read. `fluid` is the fluid being swept: its populations may
    /// be read only at the nodes [`Overlap::after_held`] may read, the interior of the held
    /// planes, which nothing writes during this phase, and only through
    /// [`Fluid::population_ptr`] (a slice of the whole storage would alias the sweep's
    /// writes); its own force field is `None` meanwhile (it is the `force_field` handed
    /// here). Geometry, configuration and SIMD level may be read freely.
    fn concurrent(&mut self, fluid: &Fluid<T>, force_field: Option<&mut [Vec<T>; 3]>);
}

/// Wall times of one [`Fluid::step_overlapped`], seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct OverlapTimes {
    /// The held planes and their wall links (the whole plain step when not overlapped).
    pub held_s: f64,
    /// [`Overlap::after_held`].
    pub after_held_s: f64,
    /// From the end of [`Overlap::after_held`] to the end of the step: the longer of the
    /// work (with its share of the other planes) and the other planes' sweep.
    pub concurrent_s: f64,
    /// From the end of [`Overlap::after_held`] to the end of the other planes' sweep (its
    /// last member through the boundary pass; with a pool that sweep starts as soon as a
    /// thread is done with the held chunks, so part of it may lie before); 0 when it ended
    /// earlier, and for the fallback, which sweeps everything in `held_s`.
    pub rest_s: f64,
    /// [`Overlap::concurrent`] (inside the concurrent phase when overlapped).
    pub work_s: f64,
    /// Whether the step was split with the work beside the sweep (false: one thread, or
    /// the fallback of `step_overlapped`).
    pub overlapped: bool,
    /// Whether the split phases ran in sequence on one thread (held planes first).
    pub sequential: bool,
}

impl OverlapTimes {
    /// Add the phase times of `t` to these (a sum over steps; the flags are or-ed).
    pub fn add(&mut self, t: &OverlapTimes) {
        self.held_s += t.held_s;
        self.after_held_s += t.after_held_s;
        self.concurrent_s += t.concurrent_s;
        self.rest_s += t.rest_s;
        self.work_s += t.work_s;
        self.overlapped |= t.overlapped;
        self.sequential |= t.sequential;
    }
}

/// Which planes of a [`SplitPlan`] a sweep takes.
#[derive(Clone, Copy)]
enum SplitPart {
    /// The held planes.
    Held,
    /// All other planes.
    Rest,
}

/// The chunks of one split step: the ring of all chunks in plane order (the links of a
/// chunk's edge planes are applied as [`EdgeClaims`] decides), and which of them each part
/// sweeps, in sweep order.
#[derive(Debug, Default)]
struct SplitPlan {
    /// Every chunk, sorted by first plane: chunk k + 1 (mod len) starts where chunk k ends
    /// (mod nz).
    ring: Vec<Range<usize>>,
    /// Ring indices of the held planes' chunks.
    held: Vec<usize>,
    /// Ring indices of the other chunks, from the plane after the held span on around the
    /// tube. The sweeping threads claim them from the front, the coupling's thread from
    /// the back once its work is done ([`TeamClaims`]): with two threads each then sweeps a
    /// contiguous run of chunks, finds each chunk's neighbour on its side done and takes
    /// that edge into its own stream (with more, the front claims interleave).
    rest: Vec<usize>,
    /// Per ring chunk: whether it is one of the held planes'.
    in_held: Vec<bool>,
}

impl SplitPlan {
    /// Empty lists with room for any plan of `threads` threads (no allocation later).
    fn with_capacity(threads: usize) -> Self {
        let n = 16 * threads + 8;
        Self {
            ring: Vec::with_capacity(n),
            held: Vec::with_capacity(n),
            rest: Vec::with_capacity(n),
            in_held: Vec::with_capacity(n),
        }
    }

    /// The plan for `held` (2 ≤ len ≤ nz − 2, leaving no single plane on either side of the
    /// periodic seam, inside or outside: [`no_single_plane_pieces`]): the held planes in
    /// `threads` chunks, the others in `8·threads` (one thread is busy with the concurrent
    /// work for part of the phase; smaller chunks keep the end of the phase balanced), split
    /// at the periodic seam. Session 19's timelines at d0 = 32 (122 other planes in 8 chunks
    /// of 15, about 0.3 ms each) had the two threads end that phase 0.18 ms apart (median
    /// of 60 steps); with the team leaving together ([`TeamClaims::leave_together`]), 16
    /// and 24 chunks took −0.16 to −0.24 ms of a 2.9–3.9 ms coupled step against 8 in two
    /// runs of 40 alternated rounds (28–30 of 40 faster), 32 chunks −0.12 ms.
    fn plan(&mut self, held: PlaneSpan, nz: usize, threads: usize) {
        self.ring.clear();
        self.held.clear();
        self.rest.clear();
        self.in_held.clear();
        let pieces = |start: usize, len: usize| -> [Range<usize>; 2] {
            if start + len <= nz {
                [start..start + len, 0..0]
            } else {
                [start..nz, 0..start + len - nz]
            }
        };
        let total = |p: &[Range<usize>; 2]| p[0].len() + p[1].len();
        let hp = pieces(held.start, held.len);
        let rp = pieces((held.start + held.len) % nz, nz - held.len);
        let (ht, rt) = (total(&hp), total(&rp));
        for p in hp.iter().filter(|p| !p.is_empty()) {
            split_planes(p.clone(), (threads * p.len()).div_ceil(ht), &mut self.ring);
        }
        // One thread: one chunk per piece.
        let rest_parts = if threads == 1 { 1 } else { 8 * threads };
        for p in rp.iter().filter(|p| !p.is_empty()) {
            split_planes(
                p.clone(),
                (rest_parts * p.len()).div_ceil(rt),
                &mut self.ring,
            );
        }
        debug_assert!(self.ring.iter().all(|c| c.len() >= 2), "{:?}", self.ring);
        // In plane order (an unstable sort of a slice allocates nothing).
        self.ring.sort_unstable_by_key(|c| c.start);
        let in_held = |z: usize| (z + nz - held.start) % nz < held.len;
        let after_held = (held.start + held.len) % nz;
        let first_rest = self
            .ring
            .iter()
            .position(|c| c.start == after_held)
            .unwrap_or(0);
        let n = self.ring.len();
        self.in_held.clear();
        self.in_held
            .extend(self.ring.iter().map(|c| in_held(c.start)));
        for i in 0..n {
            let k = (first_rest + i) % n;
            if in_held(self.ring[k].start) {
                self.held.push(k);
            } else {
                self.rest.push(k);
            }
        }
    }

    /// Whether boundary `b` of the ring (between chunks b and b + 1) has a chunk of the held
    /// planes (`held`) or of the others (`!held`) on at least one side.
    fn boundary_touches(&self, b: usize, held: bool) -> bool {
        let n = self.in_held.len();
        self.in_held[b] == held || self.in_held[(b + 1) % n] == held
    }
}

/// A raw pointer handed to the one team member that uses it (the split step's work and
/// force field; see [`Fluid::step_overlapped`]).
struct SyncMut<P: ?Sized>(*mut P);

// SAFETY: the split step dereferences the pointer on one member only (the work's thread,
// once the held part is done), so the pointee only needs to move between threads.
unsafe impl<P: ?Sized + Send> Send for SyncMut<P> {}
// SAFETY: as above: shared among the members, dereferenced by one.
unsafe impl<P: ?Sized + Send> Sync for SyncMut<P> {}

/// When the split step's work thread reached its phases, in ns since the step's start.
struct SplitClock {
    t0: std::time::Instant,
    held_done: std::sync::atomic::AtomicU64,
    after_held_done: std::sync::atomic::AtomicU64,
    work_done: std::sync::atomic::AtomicU64,
    rest_done: std::sync::atomic::AtomicU64,
}

impl SplitClock {
    fn new(t0: std::time::Instant) -> Self {
        Self {
            t0,
            held_done: Default::default(),
            after_held_done: Default::default(),
            work_done: Default::default(),
            rest_done: Default::default(),
        }
    }

    /// Stores the time since the step's start in `slot`, at least 1 ns (0 is "not yet" for
    /// a member waiting on `after_held_done`).
    fn mark(&self, slot: &std::sync::atomic::AtomicU64) {
        slot.store(
            (self.t0.elapsed().as_nanos() as u64).max(1),
            Ordering::SeqCst,
        );
    }

    /// Stores the time since the step's start in `slot` if it is later than what is there.
    fn mark_latest(&self, slot: &std::sync::atomic::AtomicU64) {
        slot.fetch_max(self.t0.elapsed().as_nanos() as u64, Ordering::SeqCst);
    }
}

/// `held` widened by a plane wherever it, or the planes outside it, would leave a single
/// plane on one side of the periodic seam (a chunk of one plane has both its edges in one
/// plane, which [`EdgeClaims`] does not allow); `None` if it then leaves fewer than two
/// planes outside. Holding more planes changes no value: the held sweep's contract only
/// grows.
fn no_single_plane_pieces(mut held: PlaneSpan, nz: usize) -> Option<PlaneSpan> {
    for _ in 0..4 {
        let end = held.start + held.len;
        if held.start == nz - 1 || held.start == 1 {
            // A held piece [nz − 1, nz), or an outer piece [0, 1): start a plane earlier.
            held.start -= 1;
            held.len += 1;
        } else if end == nz + 1 || end == nz - 1 {
            // A held piece [0, 1), or an outer piece [nz − 1, nz): end a plane later.
            held.len += 1;
        } else {
            return Some(held);
        }
        if held.len + 2 > nz {
            return None;
        }
    }
    // Not reached: each side widens at most once, so the loop returns within 3 rounds.
    None
}

/// Who applies the wall links of the chunks' edge planes (session 16). A link of plane z
/// reads the planes z − 1 … z + 1, so the links of a chunk's first and last plane need its
/// neighbours' sweeps. The two edge planes of the boundary between ring chunks k and k + 1
/// (the last plane of k, the first of k + 1) are applied once, by whoever takes the boundary
/// first ([`EdgeClaims::take_if_done`]):
///
/// * a chunk at its start, if the neighbour across the boundary is already done (one thread
///   sweeping the chunks in turn): the boundary's links join the chunk's own stream, one
///   plane plus one row behind its sweep front, while their inputs are in cache;
/// * else the pass after the part's chunks (`StepCtx::untaken_boundaries`), shared by the
///   team's threads, as every edge plane was until session 15.
///
/// A chunk marks itself done (sequentially consistent) after its own links. Until session 15
/// every edge plane waited for that pass, with its inputs out of cache: the plain step of the
/// d0 = 32 half tube had 8 such planes, the split step 20. Measured in one process, two
/// threads, 40 alternated pairs of blocks against that pass: the fluid step alone 0.023 ms
/// (d0 = 12) and 0.010 ms (d0 = 16) faster in 31 and 30 pairs of 40. A first version let a
/// chunk also take a boundary at its end when the neighbour was done by then: it applied
/// those planes on one thread while the other waited at the end of the part, and made the
/// split step 0.014–0.022 ms slower at d0 = 12 and 16. The order in which links are applied
/// does not matter (module `kernel`: no link reads a location a link writes), so the values
/// are the same.
#[derive(Debug)]
struct EdgeClaims {
    /// Per ring chunk: swept, with its own stream's links applied.
    done: Vec<AtomicBool>,
    /// Per boundary k (between ring chunks k and k + 1): taken by one of the two.
    taken: Vec<AtomicBool>,
}

impl EdgeClaims {
    /// Room for rings of up to `n` chunks.
    fn new(n: usize) -> Self {
        let flags = || (0..n).map(|_| AtomicBool::new(false)).collect();
        Self {
            done: flags(),
            taken: flags(),
        }
    }

    /// Clears the flags of the first `n` chunks and boundaries, before a sweep (the pool's
    /// hand-off orders these stores before the sweep's loads).
    fn reset(&self, n: usize) {
        assert!(n <= self.done.len(), "a ring of {n} chunks");
        for k in 0..n {
            self.done[k].store(false, Ordering::Relaxed);
            self.taken[k].store(false, Ordering::Relaxed);
        }
    }

    /// Whether the caller takes boundary `b`: chunk `other`, the caller's neighbour across
    /// it, is done, and nobody has taken it yet.
    fn take_if_done(&self, other: usize, b: usize) -> bool {
        self.done[other].load(Ordering::SeqCst) && !self.taken[b].swap(true, Ordering::SeqCst)
    }

    /// At the start of ring chunk `k` (of `ring`, over `nz` planes): the links it applies in
    /// its stream, with the boundaries whose neighbour is already done.
    fn start(&self, ring: &[Range<usize>], k: usize, nz: usize) -> OwnLinks {
        let n = ring.len();
        let planes = ring[k].clone();
        let (left, right) = ((k + n - 1) % n, (k + 1) % n);
        let left_now = n > 1 && self.take_if_done(left, left);
        let right_now = n > 1 && self.take_if_done(right, k);
        // A taken boundary's plane past the seam is not contiguous in the table.
        let (lo, seam_lo) = match (left_now, planes.start) {
            (false, s) => (s + 1, None),
            (true, 0) => (0, Some(nz - 1)),
            (true, s) => (s - 1, None),
        };
        let (hi, seam_hi) = match (right_now, planes.end) {
            (false, e) => (e.saturating_sub(1), None),
            (true, e) if e == nz => (nz, Some(0)),
            (true, e) => (e + 1, None),
        };
        OwnLinks {
            stream: lo..hi.max(lo),
            seam: [seam_lo, seam_hi],
        }
    }

    /// Ring chunk `k` is swept, with its own links (its writes happen before any load that
    /// sees this).
    fn finish(&self, k: usize) {
        self.done[k].store(true, Ordering::SeqCst);
    }

    /// In the pass after a part's chunks: whether the caller takes boundary `b` of a ring of
    /// `n` (both its chunks done, nobody has taken it).
    fn take_after(&self, n: usize, b: usize) -> bool {
        self.done[b].load(Ordering::SeqCst) && self.take_if_done((b + 1) % n, b)
    }
}

/// The wall links a chunk applies itself ([`EdgeClaims::start`]).
struct OwnLinks {
    /// Planes whose links follow the sweep front (contiguous in the table).
    stream: Range<usize>,
    /// Planes past the periodic seam of a boundary taken at the start, applied after the
    /// stream.
    seam: [Option<usize>; 2],
}

/// The edge planes of boundary `b` of `ring`: the last plane of chunk b and the first of
/// chunk b + 1 (one plane if the ring is one chunk of one plane).
fn boundary_planes(ring: &[Range<usize>], b: usize) -> [Option<usize>; 2] {
    let (last, first) = (ring[b].end - 1, ring[(b + 1) % ring.len()].start);
    [Some(last), (first != last).then_some(first)]
}

/// Appends `planes` split into at most `parts` chunks of about equal length, each of at least
/// two planes where `planes` has two (a chunk's edge planes wait for its neighbours,
/// [`EdgeClaims`]; its interior's links are fused into its sweep).
fn split_planes(planes: Range<usize>, parts: usize, out: &mut Vec<Range<usize>>) {
    let len = planes.len();
    if len == 0 {
        return;
    }
    let parts = parts.clamp(1, (len / 2).max(1));
    let mut start = planes.start;
    for k in 0..parts {
        let end = planes.start + len * (k + 1) / parts;
        out.push(start..end);
        start = end;
    }
}

/// Runs `f` inside `pool` with the pool's other workers kept stealing work until `f`
/// returns: a block of time steps in one visit of the pool, whose teams start without a
/// hand-off from outside and without waking a worker that fell asleep between two steps.
///
/// `f` runs on the calling thread, which becomes a worker of `pool` for the duration (as
/// with `pool.install`). Each other worker runs a loop (`keep_stealing`): it takes every job the
/// steps hand out (a team member's half of a `rayon::join`, a parallel loop's pieces) and,
/// when there is none, yields its core to the operating system instead of sleeping on
/// rayon's condition variable. Without it a worker idle for longer than rayon's few dozen
/// spin rounds sleeps, and the next step's team waits for its wake-up: at capsule diameter
/// 12 on two threads the second member joined the held sweep 13–53 µs after the first
/// (0.4 ms steps), against 0.7–1.9 µs kept stealing (session 21, docs/performance.md). The
/// values are those of the same calls without it: only who runs which job, and when,
/// changes. Without a pool, or already inside this pool (a block nested in a step's work),
/// `f` just runs. A panic in `f` stops the other workers' loops first, then resumes.
pub fn run_awake<R: Send>(pool: Option<&rayon::ThreadPool>, f: impl FnOnce() -> R + Send) -> R {
    let Some(pool) = pool.filter(|p| p.current_thread_index().is_none()) else {
        return f();
    };
    pool.install(|| {
        let done = AtomicBool::new(false);
        rayon::scope(|s| {
            for _ in 1..rayon::current_num_threads() {
                s.spawn(|_| keep_stealing(&done));
            }
            // Set on return and on unwind alike, so that the scope's end never waits for a
            // loop that nobody stops.
            let _stop = StopOnDrop(&done);
            f()
        })
    })
}

/// Sets its flag when dropped (on return or unwind): [`run_awake`]'s stop signal.
struct StopOnDrop<'a>(&'a AtomicBool);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// A worker's loop in [`run_awake`] until `done`: run one pending job of the pool if there
/// is one (`rayon::yield_now`), else yield the core (`sched_yield`: another thread that
/// needs the core gets it, as with rayon's own idle rounds, which end in sleep).
fn keep_stealing(done: &AtomicBool) {
    while !done.load(Ordering::Acquire) {
        if rayon::yield_now() != Some(rayon::Yield::Executed) {
            std::thread::yield_now();
        }
    }
}

/// Who does the first part of a split step's work: the work's thread alone, beside the
/// sweep of the other planes (off), or every member first, then the sweep (on).
///
/// When the work is the critical path (a small capsule in a long tube: at capsule
/// diameter 12 the coupling's thread ends 40–50 µs after the other member's last chunk of a
/// 0.35 ms step), the other members run its parallel loops in `after_held` first (the node
/// evaluation) and sweep afterwards; when the sweep is the critical path (diameter 16 and
/// up), they sweep at once (session 21, docs/performance.md). Decided from the steps
/// themselves: `lead`, a moving mean (weight 1/8) of how much later the work ended than
/// the other planes' sweep, as a fraction of the step; on above +2 %, off below −5 %, so
/// a balanced step does not flip at every step. Only which thread runs which job changes,
/// never a value. `CAPSIM_SPLIT_HELP=on|off` fixes it (comparisons).
#[derive(Debug, Clone, Copy, Default)]
struct SplitHelp {
    on: bool,
    lead: f64,
    /// A fixed choice instead of the measured one (tests; `CAPSIM_SPLIT_HELP`).
    fixed: Option<bool>,
}

impl SplitHelp {
    /// A choice fixed to `on` from the next step on (tests).
    #[cfg(test)]
    fn fixed_to(on: bool) -> Self {
        Self {
            on,
            lead: 0.0,
            fixed: Some(on),
        }
    }

    /// Takes one split step: its work ended `work_minus_rest_s` after the other planes'
    /// sweep (negative: before), in a step of `total_s`.
    fn update(&mut self, work_minus_rest_s: f64, total_s: f64) {
        if let Some(fixed) = self.fixed.or_else(split_help_fixed) {
            self.on = fixed;
            return;
        }
        if !(total_s > 0.0 && work_minus_rest_s.is_finite()) {
            return;
        }
        self.lead += (work_minus_rest_s / total_s - self.lead) / 8.0;
        if !self.on && self.lead > 0.02 {
            self.on = true;
        } else if self.on && self.lead < -0.05 {
            self.on = false;
        }
    }
}

/// `CAPSIM_SPLIT_HELP=on|off` (read once): a fixed [`SplitHelp`].
fn split_help_fixed() -> Option<bool> {
    static FIXED: std::sync::OnceLock<Option<bool>> = std::sync::OnceLock::new();
    *FIXED.get_or_init(|| match std::env::var("CAPSIM_SPLIT_HELP").as_deref() {
        Ok("on") => Some(true),
        Ok("off") => Some(false),
        _ => None,
    })
}

/// Marks its slot of the split clock when dropped (on return or unwind).
struct MarkOnDrop<'a>(&'a SplitClock, &'a std::sync::atomic::AtomicU64);

impl Drop for MarkOnDrop<'_> {
    fn drop(&mut self) {
        self.0.mark(self.1);
    }
}

/// Runs `f(0)` … `f(n − 1)` as one rayon task each (a tree of joins: no allocation), on the
/// current pool; the first on the calling thread.
fn run_team(n: usize, f: &(impl Fn(usize) + Sync)) {
    fn rec(lo: usize, hi: usize, f: &(impl Fn(usize) + Sync)) {
        match hi - lo {
            0 => {}
            1 => f(lo),
            len => {
                let mid = lo + len / 2;
                rayon::join(|| rec(lo, mid, f), || rec(mid, hi, f));
            }
        }
    }
    rec(0, n, f)
}

/// How long a team member spins before it yields its core while waiting for the others'
/// chunks ([`TeamClaims::wait_finished`]): a few of the d0 = 32 chunks' edges take this long.
const SPIN_BEFORE_YIELD: std::time::Duration = std::time::Duration::from_micros(50);

/// Poisons `TeamClaims` if dropped while its thread panics (a member that panics in a chunk
/// makes the others stop waiting for it).
struct PoisonOnUnwind<'a>(&'a TeamClaims);

impl Drop for PoisonOnUnwind<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.poisoned.store(true, Ordering::SeqCst);
        }
    }
}

/// The chunks of one part of a team sweep ([`StepCtx::sweep_claimed`]): the front and the
/// back of the part's list still unclaimed, packed in one word (front in the low half), and
/// how many chunks are done.
///
/// A thread claims the next chunk with one compare-and-swap, sweeps it, counts it done, and
/// when none is left waits (spinning, then yielding) until every chunk is done before the
/// boundaries nobody took. No thread ever waits for a chunk nobody claimed, so a team
/// member that never starts (its task not stolen: the calling thread then runs it after the
/// others, with nothing left to claim) cannot deadlock the sweep; the values are those of
/// any other order (module `kernel`: each population location is read and written by one
/// node per step, and wall links commute).
#[derive(Debug)]
struct TeamClaims {
    ends: std::sync::atomic::AtomicU64,
    done: std::sync::atomic::AtomicUsize,
    /// Members that claimed a chunk (each counts itself before its first claim), and how
    /// many of them are through the boundary pass ([`TeamClaims::leave_together`]).
    members: std::sync::atomic::AtomicUsize,
    left: std::sync::atomic::AtomicUsize,
    /// A member panicked: nobody waits for the chunks any more.
    poisoned: AtomicBool,
    /// The pool index (+ 1; 0: none) of the thread that claims only from the back (the
    /// split step's work thread).
    reserved: std::sync::atomic::AtomicUsize,
    /// Tests: the list index of the chunk at which a member panics.
    #[cfg(test)]
    panic_at: std::sync::atomic::AtomicUsize,
}

impl Default for TeamClaims {
    fn default() -> Self {
        Self {
            ends: Default::default(),
            done: Default::default(),
            members: Default::default(),
            left: Default::default(),
            poisoned: AtomicBool::new(false),
            reserved: Default::default(),
            #[cfg(test)]
            panic_at: std::sync::atomic::AtomicUsize::new(usize::MAX),
        }
    }
}

impl TeamClaims {
    /// A part of `len` chunks, none claimed (before the team starts: the pool's hand-off
    /// orders these stores before its loads).
    fn reset(&self, len: usize) {
        debug_assert!(len < 1 << 32, "a list of {len} chunks");
        self.ends.store((len as u64) << 32, Ordering::SeqCst);
        self.done.store(0, Ordering::SeqCst);
        self.members.store(0, Ordering::SeqCst);
        self.left.store(0, Ordering::SeqCst);
        self.poisoned.store(false, Ordering::SeqCst);
        self.reserved.store(0, Ordering::SeqCst);
    }

    /// Whether a member panicked in this part.
    fn is_poisoned(&self) -> bool {
        self.poisoned.load(Ordering::SeqCst)
    }

    /// Reserves pool thread `index` for claims from the back (until the next reset).
    fn set_reserved(&self, index: Option<usize>) {
        self.reserved
            .store(index.map_or(0, |i| i + 1), Ordering::SeqCst);
    }

    /// Whether pool thread `index` is reserved for claims from the back.
    fn is_reserved(&self, index: Option<usize>) -> bool {
        index.is_some_and(|i| self.reserved.load(Ordering::SeqCst) == i + 1)
    }

    /// [`TeamClaims::claim`] by a member that counts itself among the team's members
    /// first when `first` (its first claim: counted even if it gets nothing).
    fn claim_counted(&self, from_back: bool, first: bool) -> Option<usize> {
        if first {
            self.members.fetch_add(1, Ordering::SeqCst);
        }
        let got = self.claim(from_back);
        if first && got.is_none() {
            self.members.fetch_sub(1, Ordering::SeqCst);
        }
        got
    }

    /// The next unclaimed chunk from the front (or the back) of the list, if any.
    fn claim(&self, from_back: bool) -> Option<usize> {
        let mut cur = self.ends.load(Ordering::Relaxed);
        loop {
            let (front, back) = (cur & 0xffff_ffff, cur >> 32);
            if front >= back {
                return None;
            }
            let (next, got) = if from_back {
                (front | ((back - 1) << 32), back - 1)
            } else {
                ((front + 1) | (back << 32), front)
            };
            match self
                .ends
                .compare_exchange_weak(cur, next, Ordering::AcqRel, Ordering::Relaxed)
            {
                Ok(_) => return Some(got as usize),
                Err(now) => cur = now,
            }
        }
    }

    /// One more chunk of a list of `len` is done (its writes happen before any load that
    /// sees this): true for the one that completes the list.
    fn finish_one(&self, len: usize) -> bool {
        self.done.fetch_add(1, Ordering::SeqCst) + 1 == len
    }

    /// Waits (spinning, then yielding) until `len` chunks are done: true, or false if a
    /// member panicked meanwhile.
    ///
    /// The spinning lasts at most [`SPIN_BEFORE_YIELD`]: where the pool has more threads
    /// than the machine has free cores, the thread it waits for may need this one's core.
    fn wait_finished(&self, len: usize) -> bool {
        self.wait_until(|| self.done.load(Ordering::SeqCst) >= len)
    }

    /// A member that claimed chunks is through its boundary pass; waits (as
    /// [`TeamClaims::wait_finished`]) until every member that claimed is. The members then
    /// return within a microsecond of each other, so the thread that waits for the team's
    /// tasks in `rayon::join` never waits long: one that waited there while another member
    /// finished the boundaries (15–20 µs at d0 = 32) fell asleep and woke 50–55 µs after
    /// the last member returned (session 19's timelines). Call after
    /// `wait_finished(len)` returned true: every member that claimed a chunk has then
    /// counted itself. A member that comes later (the split step's work thread, after its
    /// work) counts itself, finds nothing to claim and uncounts itself without waiting.
    fn leave_together(&self) -> bool {
        self.left.fetch_add(1, Ordering::SeqCst);
        self.wait_until(|| self.left.load(Ordering::SeqCst) >= self.members.load(Ordering::SeqCst))
    }

    /// Spins (then yields, past [`SPIN_BEFORE_YIELD`]) until `ready()`: true, or false if a
    /// member panicked meanwhile.
    fn wait_until(&self, ready: impl Fn() -> bool) -> bool {
        // The clock is read every 64 spins, from the first of them on.
        let (mut spins, mut since, mut yielding) = (0u32, None, false);
        while !ready() {
            if self.poisoned.load(Ordering::SeqCst) {
                return false;
            }
            if yielding {
                std::thread::yield_now();
                continue;
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(64) {
                let start: std::time::Instant = *since.get_or_insert_with(std::time::Instant::now);
                yielding = start.elapsed() > SPIN_BEFORE_YIELD;
            }
            std::hint::spin_loop();
        }
        true
    }
}

/// Per plane z, the first row and the first wall link of the plane (nz + 1 entries each;
/// rows are in plane order, links in node order).
fn plane_index(geom: &Geometry) -> (Vec<usize>, Vec<usize>) {
    let plane = geom.nx * geom.ny;
    let rows = (0..=geom.nz)
        .map(|z| geom.rows.partition_point(|r| r.z < z))
        .collect();
    let links = (0..=geom.nz)
        .map(|z| geom.links.partition_point(|l| l.node < z * plane))
        .collect();
    (rows, links)
}

/// Nodes per chunk of a row in [`Fluid::stats`] (the partial sums live on the stack).
const STATS_CHUNK: usize = 64;

/// Density and speed of one chunk of `len` ≤ [`STATS_CHUNK`] consecutive nodes, population
/// i read from `f[bases[i]..bases[i] + len]`, the force field (if any) from `field[a][k]`:
/// on return `sums[0][k]` = ρ = 1 + Σ_i g_i and `sums[1][k]` = |u|, u = (Σ_i c_i g_i +
/// F/2)/ρ, in f64 with the sums over i = 0..19 in order.
///
/// One pass per population and per non-zero component, each a loop over the nodes that
/// vectorizes (structure of arrays), then ρ and |u| lane by lane. Session 13, the stats of
/// the d0 = 32 half tube (407 360 nodes, two threads, best of 40 calls, `examples/stats`):
/// 5.84–6.03 ms in the array-of-structures form, which multiplied by every c_ia, zeros
/// included, and divided node by node; 3.36–3.39 ms with these sums and ρ, |u| still node by
/// node; 3.24–3.25 ms with both here. The terms with c_ia = 0 are left out and c_ia = ±1 is
/// an add or a subtract: the same values as `collision::moments` and `density_velocity` bit
/// for bit for finite populations (0·g is an exact zero, which changes no sum that starts
/// at +0, and c·g = ±g exactly). A non-finite population makes ρ non-finite either way, so
/// `FieldStats::finite` is the same.
#[inline(always)]
fn stats_chunk_impl<T: Real>(
    f: &[T],
    bases: &[usize; Q],
    len: usize,
    field: Option<[&[T]; 3]>,
    uniform: [f64; 3],
    sums: &mut [[f64; STATS_CHUNK]; 4],
) {
    let [rho, jx, jy, jz] = sums;
    for i in 0..Q {
        let g = &f[bases[i]..bases[i] + len];
        for (s, &v) in rho[..len].iter_mut().zip(g) {
            *s += v.to_f64();
        }
        for (a, j) in [&mut *jx, &mut *jy, &mut *jz].into_iter().enumerate() {
            match C[i][a] {
                1 => {
                    for (s, &v) in j[..len].iter_mut().zip(g) {
                        *s += v.to_f64();
                    }
                }
                -1 => {
                    for (s, &v) in j[..len].iter_mut().zip(g) {
                        *s -= v.to_f64();
                    }
                }
                _ => {}
            }
        }
    }
    // ρ and |u| = |(j + F/2)/ρ| per node, as `density_velocity` and `FieldStats::add_node`
    // compute them (same operations, same order), into sums[0] and sums[1].
    for k in 0..len {
        let force = match field {
            None => uniform,
            Some(ff) => std::array::from_fn(|a| uniform[a] + ff[a][k].to_f64()),
        };
        let r = 1.0 + rho[k];
        let u = [
            (jx[k] + 0.5 * force[0]) / r,
            (jy[k] + 0.5 * force[1]) / r,
            (jz[k] + 0.5 * force[2]) / r,
        ];
        rho[k] = r;
        jx[k] = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    }
}

simd_dispatch! {
    /// [`stats_chunk_impl`] compiled for `simd`.
    fn stats_chunk / stats_chunk_impl(
        f: &[T],
        bases: &[usize; Q],
        len: usize,
        field: Option<[&[T]; 3]>,
        uniform: [f64; 3],
        sums: &mut [[f64; STATS_CHUNK]; 4]
    )
}

/// Wall entries requested ahead of the wall pass, about one row's links (a row of the
/// paper-size tube has ~17 cut links).
const PREFETCH_ENTRIES: usize = 24;

/// Ask for the cache lines of `entries` and, with `inputs`, of the populations they read (a
/// hint: it never changes a value).
///
/// The wall pass runs a plane behind the sweep, and perf sampling put most of its time (15 %
/// of the step, paper-size tube, f32) on the loads of its inputs, which are no longer in L1;
/// the table, a stream among the sweep's 19, presumably misses too (inferred: prefetching
/// it alone helps). Requested a row ahead, both arrive sooner. Measured with alternated
/// `examples/blocks` runs (session 12, docs/performance.md): the table alone +8 % in the
/// medians on two threads; the table and the inputs +7 to +15 % on one (and a little less
/// than the table alone on two).
#[inline]
fn prefetch_entries<T: Real, E: WallUpdate<T>>(f: SyncPtr<T>, entries: &[E], inputs: bool) {
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (f, entries, inputs);
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let p = entries.as_ptr() as *const u8;
        let bytes = std::mem::size_of_val(entries);
        let mut off = 0;
        while off < bytes {
            // SAFETY: `_mm_prefetch` never faults; the pointer is inside `entries`.
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(p.add(off) as *const i8);
            }
            off += 64;
        }
        if inputs {
            for e in entries {
                // SAFETY: `_mm_prefetch` never faults; the table's indices lie inside F.
                unsafe {
                    _mm_prefetch::<_MM_HINT_T0>(f.0.add(e.a()) as *const i8);
                    for k in e.others() {
                        _mm_prefetch::<_MM_HINT_T0>(f.0.add(k) as *const i8);
                    }
                }
            }
        }
    }
}

/// Everything one sweep of one step needs, shared by the threads of the sweep.
///
/// It lives on the stack of the thread that starts the sweep and every team member reads
/// it for every row, so it is aligned to 128 bytes (two cache lines, the pair the adjacent-
/// line prefetcher fetches together): no local that its owner writes meanwhile shares its
/// lines. Session 20, d0 = 32 half tube, two threads, one process per variant: the plain
/// step took 2.16–2.29 ms with the context where the compiler put it and 1.95–2.01 ms
/// aligned; an unaligned build whose only change was a reordering of `Fluid::step`'s
/// bindings (a different stack layout) was as fast as the aligned one (1.86–1.94 ms), and
/// the split step, whose contexts sat elsewhere, was fast in both (docs/performance.md,
/// session 20). The values are the same: only addresses change.
#[repr(align(128))]
struct StepCtx<'a, T: Real> {
    /// The chunks of the step, in plane order (see [`EdgeClaims`]).
    ring: &'a [Range<usize>],
    claims: &'a EdgeClaims,
    ptr: SyncPtr<T>,
    /// Where the sweeps with the force field store the collision velocity, if anywhere.
    vel: Option<[SyncPtr<T>; 3]>,
    /// In which x and y ranges (half-open).
    vel_box: [(usize, usize); 2],
    dims: BoxDims,
    odd: bool,
    simd: SimdLevel,
    rows: &'a [RowSpan],
    plane_rows: &'a [usize],
    plane_links: &'a [usize],
    table: WallSlice<'a, T>,
    conserve: bool,
    c_dot_force: [T; Q],
    uniform: [T; 3],
    field: Option<[&'a [T]; 3]>,
    relax: Option<&'a [T]>,
    relax_u: UniformRelax<T>,
    magic: T,
    lag: usize,
    /// Prefetch the inputs of the next row's wall links too (one thread; see
    /// `prefetch_entries`).
    prefetch_inputs: bool,
    /// Screen every node swept ([`Fluid::screen_next_step`]) into this verdict.
    screen: Option<&'a ScreenFlag>,
}

impl<T: Real> StepCtx<'_, T> {
    /// Apply wall entries (with the force field if this context has one).
    fn walls(&self, entries: WallSlice<'_, T>) {
        // SAFETY: the table's indices lie inside F; see `kernel::wall_pass`.
        unsafe {
            let (f, cdf, field) = (self.ptr, &self.c_dot_force, self.field);
            match (entries, self.conserve) {
                (WallSlice::Wide(e), true) => wall_pass::<T, true, _>(f, e, cdf, field),
                (WallSlice::Wide(e), false) => wall_pass::<T, false, _>(f, e, cdf, field),
                (WallSlice::Compact(e), true) => wall_pass::<T, true, _>(f, e, cdf, field),
                (WallSlice::Compact(e), false) => wall_pass::<T, false, _>(f, e, cdf, field),
            }
        }
    }

    /// Sweep ring chunk `k` and apply the links of its interior planes one plane plus one
    /// row behind the sweep front, while their inputs are in cache; the links of its edge
    /// planes need the neighbouring chunks, and [`EdgeClaims`] decides who applies them:
    /// this chunk in the same stream if a neighbour is done before it starts (a boundary
    /// past the periodic seam after the stream), else the pass after the part's chunks
    /// ([`StepCtx::untaken_boundaries`]).
    fn sweep_chunk(&self, k: usize) {
        let planes = self.ring[k].clone();
        let nz = self.plane_links.len() - 1;
        let own = self.claims.start(self.ring, k, nz);
        let rows = &self.rows[self.plane_rows[planes.start]..self.plane_rows[planes.end]];
        let links = if own.stream.start < own.stream.end {
            self.table
                .range(self.plane_links[own.stream.start]..self.plane_links[own.stream.end])
        } else {
            self.table.range(0..0)
        };
        let lag = self.lag;
        let mut next = 0;
        let mut on_row = |done: usize| {
            let mut end = next;
            while end < links.len() && links.node(end) + lag <= done {
                end += 1;
            }
            if end > next {
                self.walls(links.range(next..end));
                next = end;
            }
            // The next row's links: their table lines (and on one thread their inputs)
            // arrive while that row is swept (docs/performance.md, session 12).
            let ahead = links.range(next..(next + PREFETCH_ENTRIES).min(links.len()));
            match ahead {
                WallSlice::Wide(e) => prefetch_entries(self.ptr, e, self.prefetch_inputs),
                WallSlice::Compact(e) => prefetch_entries(self.ptr, e, self.prefetch_inputs),
            }
        };
        let (simd, ptr, dims, odd) = (self.simd, self.ptr, self.dims, self.odd);
        // One sweep with force `fs` and rates `rl`, screened if this step is
        // ([`Fluid::screen_next_step`]: a copy of each variant with the screen inside).
        macro_rules! sweep {
            ($fs:expr, $rl:expr) => {
                match self.screen {
                    None => sweep_rows(simd, ptr, dims, rows, odd, &$fs, &$rl, &mut on_row),
                    Some(flag) => {
                        let screened = Screened { inner: &$fs, flag };
                        sweep_rows(simd, ptr, dims, rows, odd, &screened, &$rl, &mut on_row)
                    }
                }
            };
        }
        // Seven monomorphized variants: a scene pays only for the fields it has.
        // SAFETY: rows of this box, concurrent calls belong to one step (module `kernel`).
        unsafe {
            match (self.field, self.relax, self.vel) {
                // A tube's pressure gradient: the axial variant (x and y force terms left out).
                (None, None, _) if self.uniform[0] == T::ZERO && self.uniform[1] == T::ZERO => {
                    let fs = AxialForce(self.uniform[2]);
                    sweep!(fs, self.relax_u)
                }
                (None, None, _) => {
                    let fs = UniformForce(self.uniform);
                    sweep!(fs, self.relax_u)
                }
                (Some(field), None, None) => {
                    let fs = FieldForce {
                        uniform: self.uniform,
                        field,
                    };
                    sweep!(fs, self.relax_u)
                }
                (Some(field), None, Some(out)) => {
                    let force = FieldForce {
                        uniform: self.uniform,
                        field,
                    };
                    let [x, y] = self.vel_box;
                    let fs = FieldForceVelocity { force, out, x, y };
                    sweep!(fs, self.relax_u)
                }
                (None, Some(rf), _) => {
                    let fs = UniformForce(self.uniform);
                    let rl = FieldRelax {
                        omega_plus: rf,
                        magic: self.magic,
                    };
                    sweep!(fs, rl)
                }
                (Some(field), Some(rf), None) => {
                    let fs = FieldForce {
                        uniform: self.uniform,
                        field,
                    };
                    let rl = FieldRelax {
                        omega_plus: rf,
                        magic: self.magic,
                    };
                    sweep!(fs, rl)
                }
                (Some(field), Some(rf), Some(out)) => {
                    let force = FieldForce {
                        uniform: self.uniform,
                        field,
                    };
                    let [x, y] = self.vel_box;
                    let fs = FieldForceVelocity { force, out, x, y };
                    let rl = FieldRelax {
                        omega_plus: rf,
                        magic: self.magic,
                    };
                    sweep!(fs, rl)
                }
            }
        }
        self.walls(links.range(next..links.len()));
        for z in own.seam.into_iter().flatten() {
            self.plane_walls(z);
        }
        self.claims.finish(k);
    }

    /// One thread's share of a team sweep of the ring chunks `order`: chunks claimed one at
    /// a time from the front of `order` (or from its back), until none is left; then, once
    /// every chunk is done, the boundaries no chunk took (see [`EdgeClaims`]), shared with
    /// the team.
    ///
    /// A thread that panics in a chunk poisons the team, so that the others stop waiting for
    /// that chunk and the join above hands the panic on (rather than every other thread
    /// spinning forever; test `a_panicking_team_member_does_not_hang_the_step`).
    /// Returns how many chunks this thread swept.
    fn sweep_claimed(&self, order: &[usize], team: &TeamClaims, from_back: bool) -> usize {
        self.sweep_claimed_where(order, team, from_back, &|_| true)
    }

    /// [`StepCtx::sweep_claimed`] whose pass after the chunks takes only the boundaries `b`
    /// with `boundary(b)` (the split step's other planes leave those between two held
    /// chunks to the held part).
    fn sweep_claimed_where(
        &self,
        order: &[usize],
        team: &TeamClaims,
        from_back: bool,
        boundary: &dyn Fn(usize) -> bool,
    ) -> usize {
        if !from_back && team.is_reserved(rayon::current_thread_index()) {
            return 0;
        }
        let _poison = PoisonOnUnwind(team);
        let (swept, _) = self.claim_and_sweep(order, team, from_back);
        // A member that claimed nothing has nothing to wait for: every chunk was claimed
        // by members that wait, and the last of them to see all done takes the edges.
        if swept > 0 && team.wait_finished(order.len()) {
            self.untaken_boundaries_where(boundary);
            team.leave_together();
        }
        swept
    }

    /// The held part of a split step as one member of its team: chunks claimed from the
    /// front and swept, no wait at the end. True for the member whose chunk completed the
    /// part (exactly one per step): every held chunk is then done. Only the work's thread
    /// waits for the part, and only if this is false for it.
    fn sweep_held_part(&self, order: &[usize], team: &TeamClaims) -> bool {
        let _poison = PoisonOnUnwind(team);
        self.claim_and_sweep(order, team, false).1
    }

    /// Claims and sweeps chunks of `order` until none is left: how many this member swept,
    /// and whether its last one completed the list.
    fn claim_and_sweep(
        &self,
        order: &[usize],
        team: &TeamClaims,
        from_back: bool,
    ) -> (usize, bool) {
        let (mut swept, mut completed) = (0, false);
        while let Some(i) = team.claim_counted(from_back, swept == 0) {
            #[cfg(test)]
            if team.panic_at.load(Ordering::SeqCst) == i {
                panic!("test: a team member panics in chunk {i}");
            }
            self.sweep_chunk(order[i]);
            completed = team.finish_one(order.len());
            swept += 1;
        }
        (swept, completed)
    }

    /// Sweep the ring chunks `order` on the calling thread, in this order, then the
    /// boundaries no chunk took (one thread; a pool sweeps with [`StepCtx::sweep_claimed`]).
    fn sweep(&self, order: &[usize]) {
        for &k in order {
            self.sweep_chunk(k);
        }
        self.untaken_boundaries();
    }

    /// The links of the boundaries whose two chunks are done and which nobody took yet (see
    /// [`EdgeClaims`]); the threads of a team share them.
    fn untaken_boundaries(&self) {
        self.untaken_boundaries_where(&|_| true)
    }

    /// [`StepCtx::untaken_boundaries`] among the boundaries `b` with `boundary(b)`.
    fn untaken_boundaries_where(&self, boundary: &dyn Fn(usize) -> bool) {
        let n = self.ring.len();
        for b in 0..n {
            if boundary(b) && self.claims.take_after(n, b) {
                for z in boundary_planes(self.ring, b).into_iter().flatten() {
                    self.plane_walls(z);
                }
            }
        }
    }

    /// The links of plane `z`.
    fn plane_walls(&self, z: usize) {
        self.walls(
            self.table
                .range(self.plane_links[z]..self.plane_links[z + 1]),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The compact wall tables give the populations of the wide ones bit for bit: Bouzidi
    /// and halfway, f32 and f64, a half tube (mirror links) and a whole one, with a force
    /// field, over both step parities; CLI keeps the wide form.
    #[test]
    fn compact_wall_tables_are_the_wide_ones_bit_for_bit() {
        fn run<T: Real>(geom: &Geometry, wall: WallRule, threads: usize, conserve_mass: bool) {
            let config = FluidConfig {
                tau: 3.2,
                wall,
                threads,
                conserve_mass,
                ..Default::default()
            };
            let make = || {
                let mut f = Fluid::<T>::new(geom.clone(), config).unwrap();
                local_force(&mut f, |z| (3..9).contains(&z));
                f
            };
            let (mut compact, mut wide) = (make(), make());
            let tables = || {
                build_wall_tables::<T>(
                    geom,
                    wall,
                    config.collision.magic(config.tau),
                    config.tau - 0.5,
                )
            };
            // Set here, whatever CAPSIM_WIDE_WALLS says.
            compact.wall_tables = WallTables::new(tables(), false);
            assert!(
                matches!(compact.wall_tables, WallTables::Compact(_)),
                "{wall:?}"
            );
            wide.wall_tables = WallTables::new(tables(), true);
            for _ in 0..7 {
                compact.step([0.0, 0.0, 2e-5]);
                wide.step([0.0, 0.0, 2e-5]);
            }
            let (a, b) = (compact.population_storage().0, wide.population_storage().0);
            assert!(
                a.iter()
                    .zip(b)
                    .all(|(x, y)| x.to_f64().to_bits() == y.to_f64().to_bits()),
                "{wall:?} {}",
                T::NAME
            );
        }
        let [whole, half] = whole_and_half_tube(12);
        for geom in [&whole, &half] {
            for wall in [WallRule::Bouzidi, WallRule::Halfway, WallRule::BouzidiPlain] {
                run::<f32>(geom, wall, 1, true);
                run::<f64>(geom, wall, 1, true);
            }
            // Several chunks (edge planes applied by `EdgeClaims`) and no mass correction.
            run::<f32>(geom, WallRule::Bouzidi, 2, true);
            run::<f32>(geom, WallRule::Bouzidi, 1, false);
        }
        // CLI keeps the wide form (its entries have three inputs).
        let cli = build_wall_tables::<f32>(&whole, WallRule::Cli, 3.0 / 16.0, 2.7);
        assert!(matches!(WallTables::new(cli, false), WallTables::Wide(_)));
    }

    /// A whole tube off the lattice's axes and a half tube by mirror symmetry (mirror links),
    /// `nz` planes long.
    fn whole_and_half_tube(nz: usize) -> [Geometry; 2] {
        let whole = Geometry::tube(7.3, [0.31, 0.27], nz).unwrap();
        let half = Geometry::tube(7.0, [0.0, 0.0], nz)
            .unwrap()
            .mirrored_y()
            .unwrap();
        [whole, half]
    }

    /// The plain step gives the same populations bit for bit on 1 thread (one chunk, its
    /// edge links after the sweep), 2 and 3 threads (8 and 12 chunks, edges taken into the
    /// chunks' streams or after them, whichever rayon's order allows), over both parities,
    /// a half tube (mirror links) and a whole one, with a force field and Bouzidi walls.
    #[test]
    fn plain_steps_are_bit_identical_across_chunkings() {
        // 24 planes: room for 8 and 12 chunks of at least two planes.
        for geom in &whole_and_half_tube(24) {
            let run = |threads: usize| {
                let config = FluidConfig {
                    tau: 0.8,
                    threads,
                    ..Default::default()
                };
                let mut f = Fluid::<f32>::new(geom.clone(), config).unwrap();
                f.set_equilibrium(|x, y, z| {
                    [1e-3 * (x as f64 - 7.0), 2e-4 * z as f64, 1e-3 * y as f64]
                });
                local_force(&mut f, |z| (2..9).contains(&z));
                for _ in 0..7 {
                    f.step([0.0, 0.0, 2e-5]);
                }
                f.population_storage()
                    .0
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            };
            let one = run(1);
            assert_eq!(one, run(2));
            assert_eq!(one, run(3));
        }
    }

    /// A force field that is non-zero only in the planes where `inside(z)` (a capsule's
    /// support).
    fn local_force<T: Real>(fluid: &mut Fluid<T>, inside: impl Fn(usize) -> bool) {
        let g = fluid.geometry().clone();
        let ff = fluid.enable_force_field();
        for n in 0..g.box_nodes() {
            let [x, y, z] = g.coords(n);
            if g.fluid[n] && inside(z) {
                let s = ((x * 7 + y * 3 + z) % 11) as f64 - 5.0;
                ff[0][n] = T::from_f64(1e-5 * s);
                ff[1][n] = T::from_f64(-2e-5 * s);
                ff[2][n] = T::from_f64(3e-5 + 1e-6 * s);
            }
        }
    }

    /// `Fluid::populations` of node `n` read through `Fluid::population_ptr`, element by
    /// element (no slice of the storage that the sweep of other planes is writing).
    fn populations_through_ptr<T: Real>(fluid: &Fluid<T>, n: usize) -> [f64; Q] {
        let (f, len, odd) = fluid.population_ptr();
        let geom = fluid.geometry();
        let slot = geom.box_nodes();
        let at = |k: usize| {
            assert!(k < len);
            // SAFETY: in bounds; the split step writes no population of the held interior
            // while its work runs.
            unsafe { f.add(k).read() }.to_f64()
        };
        if odd {
            let [x, y, z] = geom.coords(n);
            std::array::from_fn(|i| at(opposite(i) * slot + geom.neighbor_xyz(x, y, z, i, -1)))
        } else {
            std::array::from_fn(|i| at(i * slot + n))
        }
    }

    /// What the overlapped work saw: the velocities of the held interior after the first
    /// sweep, and whether it got the field.
    struct Probe {
        nodes: Vec<usize>,
        seen: Vec<[f64; 3]>,
        got_field: bool,
    }

    impl<T: Real> Overlap<T> for Probe {
        fn after_held(&mut self, fluid: &Fluid<T>, field: Option<&[Vec<T>; 3]>) {
            self.seen.clear();
            // The fluid shows no field during a split step: add the one handed here.
            assert!(fluid.force_field().is_none());
            for &n in &self.nodes {
                let mut f = fluid.total_force(n, [0.0, 0.0, 1e-5]);
                if let Some(ff) = field {
                    for (a, fa) in f.iter_mut().enumerate() {
                        *fa += ff[a][n].to_f64();
                    }
                }
                // `Fluid::density_velocity`'s operations, the populations read through
                // `population_ptr` (the other planes are being swept meanwhile).
                let (drho, j) = crate::collision::moments(&populations_through_ptr(fluid, n));
                let rho = 1.0 + drho;
                self.seen
                    .push(std::array::from_fn(|a| (j[a] + 0.5 * f[a]) / rho));
            }
        }
        fn concurrent(&mut self, _: &Fluid<T>, field: Option<&mut [Vec<T>; 3]>) {
            self.got_field = field.is_some();
        }
    }

    /// The node-by-node statistics of the original `Fluid::stats` (the reference).
    fn stats_node_by_node<T: Real>(fluid: &Fluid<T>, force: [f64; 3]) -> FieldStats {
        let geom = fluid.geometry();
        let mut s = FieldStats::EMPTY;
        for row in &geom.rows {
            for x in row.x0..row.x1 {
                let n = geom.index(x, row.y, row.z);
                let (rho, u) = fluid.density_velocity(n, fluid.total_force(n, force));
                s.add_node(rho, u);
            }
        }
        s
    }

    #[test]
    fn stats_match_the_node_by_node_pass() {
        // A tube wider than one stats chunk (R = 40: rows of up to 80 nodes), a force
        // field, both parities of the AA pattern, f32 and f64, one thread (the row order of
        // the serial fold is the reference's).
        fn check<T: Real>() {
            let geom = Geometry::tube(40.3, [0.31, 0.62], 3).unwrap();
            let mut fluid = Fluid::<T>::new(geom, FluidConfig::default()).unwrap();
            fluid.set_equilibrium(|x, y, z| {
                let (x, y, z) = (x as f64, y as f64, z as f64);
                [
                    1e-3 * (0.1 * y).sin(),
                    -2e-3 * (0.2 * z).cos(),
                    1e-2 * (1.0 + 0.01 * x),
                ]
            });
            local_force(&mut fluid, |z| z == 1);
            let body = [0.0, 0.0, 1e-5];
            for step in 0..3 {
                let (fast, slow) = (fluid.stats(body), stats_node_by_node(&fluid, body));
                assert_eq!(
                    fast.max_speed.to_bits(),
                    slow.max_speed.to_bits(),
                    "step {step}"
                );
                assert_eq!(fast.min_density.to_bits(), slow.min_density.to_bits());
                assert_eq!(fast.max_density.to_bits(), slow.max_density.to_bits());
                assert_eq!(fast.mass_deviation.to_bits(), slow.mass_deviation.to_bits());
                assert!(fast.finite && fast.max_speed > 1e-2, "{fast:?}");
                fluid.step(body);
            }
        }
        check::<f32>();
        check::<f64>();
    }

    /// The divergence screen accepts exactly what it can vouch for: healthy fields in both
    /// parities, f32 and f64, one and two threads; a speed above the limit, a NaN and an
    /// infinite population give `check`'s error; a speed between the screen's margin and the
    /// limit is passed to `check`, which accepts it.
    #[test]
    fn divergence_screen_agrees_with_check() {
        fn run<T: Real>(threads: usize) {
            let geom = Geometry::tube(20.3, [0.31, 0.62], 4).unwrap();
            let config = FluidConfig {
                threads,
                ..FluidConfig::default()
            };
            let body = [0.0, 0.0, 1e-5];
            // A fluid with one fast node at (x, y, z) = (20, 21, 2) of speed `peak`.
            let make = |peak: f64| {
                let mut fluid = Fluid::<T>::new(geom.clone(), config).unwrap();
                fluid.set_equilibrium(|x, y, z| {
                    if (x, y, z) == (20, 21, 2) {
                        [0.6 * peak, 0.0, 0.8 * peak]
                    } else {
                        [1e-3 * (0.1 * y as f64).sin(), 0.0, 2e-2]
                    }
                });
                local_force(&mut fluid, |z| z == 1);
                fluid
            };
            let mut fluid = make(0.02);
            for step in 0..2 {
                assert!(fluid.screen_healthy(body), "{} step {step}", T::NAME);
                assert!(fluid.check_divergence(body).is_ok());
                fluid.step(body);
            }
            let err = |f: &Fluid<T>| f.check(body).map(|_| ()).unwrap_err().to_string();
            let fast = make(0.31);
            assert!(!fast.screen_healthy(body));
            assert_eq!(
                fast.check_divergence(body).unwrap_err().to_string(),
                err(&fast)
            );
            let near = make(0.2999);
            assert!(!near.screen_healthy(body), "inside the margin");
            assert!(near.check(body).is_ok() && near.check_divergence(body).is_ok());
            let inside = make(0.299);
            assert!(inside.screen_healthy(body));
            // Outside the screen's band the exact check decides: a tiny density with a
            // small momentum (speed 10, refused), and huge populations that cancel (ρ and
            // u healthy, accepted).
            let n = geom.index(20, 21, 2);
            let slot = geom.box_nodes();
            let mut thin = make(0.02);
            let g0: Vec<f64> = (0..Q).map(|i| thin.f[i * slot + n].to_f64()).collect();
            let drho: f64 = g0.iter().sum();
            thin.f[n] = T::from_f64(g0[0] - drho - 1.0 + 1e-3);
            thin.f[slot + n] = T::from_f64(g0[1] + 1e-2);
            assert!(!thin.screen_healthy(body));
            assert!(thin.check(body).is_err() && thin.check_divergence(body).is_err());
            let mut cancel = make(0.02);
            cancel.f[n] = T::from_f64(cancel.f[n].to_f64() + 3.0);
            cancel.f[slot + n] = T::from_f64(cancel.f[slot + n].to_f64() - 1.5);
            cancel.f[2 * slot + n] = T::from_f64(cancel.f[2 * slot + n].to_f64() - 1.5);
            assert!(!cancel.screen_healthy(body), "|g| > 0.5");
            assert!(cancel.check(body).is_ok() && cancel.check_divergence(body).is_ok());
            for bad in [f64::NAN, f64::INFINITY] {
                let mut f = make(0.02);
                f.f[3 * geom.box_nodes() + n] = T::from_f64(bad);
                assert!(!f.screen_healthy(body), "{bad}");
                assert_eq!(f.check_divergence(body).unwrap_err().to_string(), err(&f));
            }
        }
        for threads in [1, 2] {
            run::<f32>(threads);
            run::<f64>(threads);
        }
    }

    /// The screen fused into a step (`screen_next_step`, `take_screen`) gives the verdict of
    /// the separate screen on the fluid the step starts from, in every case of
    /// `divergence_screen_agrees_with_check` (healthy, a speed above the limit, inside the
    /// screen's margin, just below it, a tiny density, huge populations that cancel, a NaN,
    /// an infinity), with the force field on some planes and without it, in the plain and the
    /// split step, one and two threads, f32 and f64; and the screened step's populations are
    /// the unscreened step's bit for bit. A step that was not asked to screen reports nothing.
    #[test]
    fn the_screen_inside_a_step_is_the_separate_screen() {
        struct NoWork;
        impl<T: Real> Overlap<T> for NoWork {
            fn after_held(&mut self, _: &Fluid<T>, _: Option<&[Vec<T>; 3]>) {}
            fn concurrent(&mut self, _: &Fluid<T>, _: Option<&mut [Vec<T>; 3]>) {}
        }
        fn run<T: Real>(threads: usize, field: bool, split: bool, z0: usize) {
            let geom = Geometry::tube(20.3, [0.31, 0.62], 12).unwrap();
            let config = FluidConfig {
                threads,
                ..FluidConfig::default()
            };
            let body = [0.0, 0.0, 1e-5];
            let (n, slot) = (geom.index(20, 21, z0), geom.box_nodes());
            // The fixtures of `divergence_screen_agrees_with_check`, at plane z0.
            let make = |peak: f64| {
                let mut fluid = Fluid::<T>::new(geom.clone(), config).unwrap();
                fluid.set_equilibrium(|x, y, z| {
                    if (x, y, z) == (20, 21, z0) {
                        [0.6 * peak, 0.0, 0.8 * peak]
                    } else {
                        [1e-3 * (0.1 * y as f64).sin(), 0.0, 2e-2]
                    }
                });
                if field {
                    local_force(&mut fluid, |z| (4..=6).contains(&z));
                }
                fluid
            };
            let mut cases = vec![
                ("healthy", make(0.02), true),
                ("fast", make(0.31), false),
                ("inside the margin", make(0.2999), false),
                ("below the margin", make(0.299), true),
            ];
            let mut thin = make(0.02);
            let g0: Vec<f64> = (0..Q).map(|i| thin.f[i * slot + n].to_f64()).collect();
            let drho: f64 = g0.iter().sum();
            thin.f[n] = T::from_f64(g0[0] - drho - 1.0 + 1e-3);
            thin.f[slot + n] = T::from_f64(g0[1] + 1e-2);
            cases.push(("thin", thin, false));
            let mut cancel = make(0.02);
            cancel.f[n] = T::from_f64(cancel.f[n].to_f64() + 3.0);
            cancel.f[slot + n] = T::from_f64(cancel.f[slot + n].to_f64() - 1.5);
            cancel.f[2 * slot + n] = T::from_f64(cancel.f[2 * slot + n].to_f64() - 1.5);
            cases.push(("cancel", cancel, false));
            for bad in [f64::NAN, f64::INFINITY] {
                let mut f = make(0.02);
                f.f[3 * slot + n] = T::from_f64(bad);
                cases.push(("non-finite", f, false));
            }
            let held = PlaneSpan { start: 3, len: 5 };
            for (name, mut fluid, healthy) in cases {
                let what = format!(
                    "{name}, {} threads {threads} field {field} split {split}",
                    T::NAME
                );
                // The second step starts from the other parity.
                for step in 0..2 {
                    let separate = fluid.screen_healthy(body);
                    assert_eq!(
                        separate,
                        healthy || step > 0 && separate,
                        "{what} step {step}"
                    );
                    let before = fluid.save_state();
                    let advance = |f: &mut Fluid<T>| {
                        if split {
                            f.step_overlapped(body, held, &mut NoWork);
                        } else {
                            f.step(body);
                        }
                    };
                    advance(&mut fluid);
                    assert_eq!(fluid.take_screen(), None, "{what}: not asked");
                    let plain = fluid.save_state();
                    fluid.restore_state(&before).unwrap();
                    fluid.screen_next_step();
                    advance(&mut fluid);
                    assert_eq!(fluid.take_screen(), Some(separate), "{what} step {step}");
                    assert_eq!(fluid.take_screen(), None, "{what}: reported once");
                    // A verdict not taken goes with the next step.
                    let after = fluid.save_state();
                    fluid.screen_next_step();
                    advance(&mut fluid);
                    advance(&mut fluid);
                    assert_eq!(
                        fluid.take_screen(),
                        None,
                        "{what}: the verdict of an older step"
                    );
                    fluid.restore_state(&after).unwrap();
                    let bits = |v: &[T]| v.iter().map(|x| x.to_f64().to_bits()).collect::<Vec<_>>();
                    assert!(bits(&fluid.f) == bits(&plain.f), "{what} step {step}");
                    if step == 0 && !healthy {
                        break;
                    }
                }
            }
        }
        for threads in [1, 2] {
            for (field, split) in [(false, false), (true, false), (true, true)] {
                // In the held planes of the split step and in the others.
                for z0 in [5, 10] {
                    run::<f32>(threads, field, split, z0);
                    run::<f64>(threads, field, split, z0);
                }
            }
        }
    }

    fn compare<T: Real>(
        threads: usize,
        wall: WallRule,
        spans: &[(usize, usize)],
        help: Option<bool>,
    ) {
        let nz = 24;
        let geom = Geometry::tube(5.3, [0.31, 0.62], nz).unwrap();
        let config = FluidConfig {
            tau: 0.9,
            wall,
            threads,
            ..FluidConfig::default()
        };
        let body = [0.0, 0.0, 1e-5];
        for &(start, len) in spans {
            let mut plain = Fluid::<T>::new(geom.clone(), config).unwrap();
            let mut split = Fluid::<T>::new(geom.clone(), config).unwrap();
            if let Some(on) = help {
                split.split_help = SplitHelp::fixed_to(on);
            }
            // The force lives in the interior of the held span (its first and last plane
            // excluded), as the contract asks.
            let inside = |z: usize| (1..len.saturating_sub(1)).contains(&((z + nz - start) % nz));
            for f in [&mut plain, &mut split] {
                f.set_equilibrium(|x, y, _| [1e-3 * (x as f64 - 5.0), 0.0, 1e-3 * y as f64]);
                local_force(f, inside);
            }
            let interior: Vec<usize> = (0..geom.box_nodes())
                .filter(|&n| geom.fluid[n] && inside(geom.coords(n)[2]))
                .collect();
            let mut probe = Probe {
                nodes: interior.clone(),
                seen: Vec::new(),
                got_field: false,
            };
            // Both parities, twice.
            for step in 0..4 {
                plain.step(body);
                let times = split.step_overlapped(body, PlaneSpan { start, len }, &mut probe);
                // Spans that leave a single plane beside the seam are widened; one that
                // then leaves fewer than two planes outside falls back to the plain step.
                let fits =
                    len + 2 <= nz && no_single_plane_pieces(PlaneSpan { start, len }, nz).is_some();
                assert_eq!(times.overlapped, threads > 1 && fits, "span {start}+{len}");
                // One thread: the phases run in sequence when the span fits.
                if threads == 1 {
                    assert_eq!(times.sequential, fits, "span {start}+{len}");
                }
                assert!(probe.got_field);
                if let Some(h) = help.filter(|_| times.overlapped) {
                    assert_eq!(split.split_help(), h, "the fixed choice holds");
                }
                for (k, &n) in interior.iter().enumerate() {
                    let f = plain.total_force(n, body);
                    assert_eq!(plain.density_velocity(n, f).1, probe.seen[k], "node {n}");
                }
                assert_eq!(plain.steps(), split.steps());
                let (a, oa) = plain.population_storage();
                let (b, ob) = split.population_storage();
                assert_eq!(oa, ob);
                let diff = a.iter().zip(b).position(|(x, y)| x != y);
                if let Some(k) = diff {
                    let slot = geom.box_nodes();
                    panic!(
                        "span {start}+{len}, step {step}, {wall:?}: slot {} node {} {:?} ({}) {} vs {}",
                        k / slot,
                        k % slot,
                        geom.coords(k % slot),
                        geom.fluid[k % slot],
                        a[k].to_f64(),
                        b[k].to_f64()
                    );
                }
            }
        }
    }

    /// The split step is the plain step, value for value (`==`, so ±0 are equal), for held
    /// spans in the middle, across the periodic seam and at the limits of the split, in both
    /// parities, for every wall rule's table layout, f64 and f32, 1 (the sequential form),
    /// 2 and 3 threads; and the work after the held part sees the new time inside the held
    /// span.
    #[test]
    fn split_step_equals_the_plain_step() {
        // (3, 23) leaves one plane: the fallback (plain step, then the work on the pool).
        let spans = [(5, 8), (20, 9), (0, 2), (1, 22), (23, 3), (3, 23)];
        for wall in [WallRule::Bouzidi, WallRule::Halfway, WallRule::Cli] {
            compare::<f64>(2, wall, &spans, None);
        }
        compare::<f32>(3, WallRule::Bouzidi, &spans, None);
        // The other members first help the work's `after_held`, then sweep (SplitHelp),
        // and the other order fixed: the same populations.
        for help in [true, false] {
            compare::<f64>(2, WallRule::Bouzidi, &spans, Some(help));
            compare::<f32>(3, WallRule::Halfway, &spans, Some(help));
        }
        // One thread: no pool, the same phases in sequence (held planes first), or the
        // fallback (plain step, then both calls) for the span that leaves one plane.
        for wall in [WallRule::Bouzidi, WallRule::Halfway, WallRule::Cli] {
            compare::<f64>(1, wall, &spans, None);
        }
        compare::<f32>(1, WallRule::Bouzidi, &spans, None);
    }

    /// The plain step's team sweep (session 18) gives the populations of the one-thread
    /// sweep bit for bit on 2, 3 and 5 threads (rings of 16, 24 and 32 chunks over 64
    /// planes, claimed from both ends), with a force field and each wall rule, f32 and f64,
    /// in both parities.
    #[test]
    fn team_sweep_is_the_one_thread_sweep() {
        fn run<T: Real>(wall: WallRule) {
            let geom = Geometry::tube(5.3, [0.31, 0.62], 64).unwrap();
            let make = |threads: usize| {
                let config = FluidConfig {
                    tau: 0.9,
                    wall,
                    threads,
                    ..FluidConfig::default()
                };
                let mut f = Fluid::<T>::new(geom.clone(), config).unwrap();
                f.set_equilibrium(|x, y, _| [1e-3 * (x as f64 - 5.0), 0.0, 1e-3 * y as f64]);
                local_force(&mut f, |z| z % 5 != 2);
                f
            };
            let body = [0.0, 0.0, 1e-5];
            let mut one = make(1);
            let mut teams: Vec<Fluid<T>> = [2, 3, 5].into_iter().map(make).collect();
            for step in 0..4 {
                one.step(body);
                for team in &mut teams {
                    team.step(body);
                    let threads = team.config().threads;
                    // Chunks of at least two planes.
                    assert_eq!(
                        team.chunks.len(),
                        (8 * threads).min(32),
                        "{threads} threads"
                    );
                    let same = one
                        .f
                        .iter()
                        .zip(&team.f)
                        .all(|(a, b)| a.to_f64().to_bits() == b.to_f64().to_bits());
                    assert!(same, "{} {wall:?}, {threads} threads, step {step}", T::NAME);
                }
            }
        }
        for wall in [WallRule::Bouzidi, WallRule::Halfway, WallRule::Cli] {
            run::<f64>(wall);
        }
        run::<f32>(WallRule::Bouzidi);
    }

    /// A team member that panics in a chunk makes the step panic on the caller's thread (the
    /// others stop waiting for its chunk), in the plain step and in both parts of the split
    /// step, instead of hanging; the fluid keeps its force field and its next step (after
    /// the panic is caught) runs.
    #[test]
    fn a_panicking_team_member_does_not_hang_the_step() {
        struct NoWork;
        impl Overlap<f64> for NoWork {
            fn after_held(&mut self, _: &Fluid<f64>, _: Option<&[Vec<f64>; 3]>) {}
            fn concurrent(&mut self, _: &Fluid<f64>, _: Option<&mut [Vec<f64>; 3]>) {}
        }
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let geom = Geometry::tube(5.3, [0.31, 0.62], 24).unwrap();
            let config = FluidConfig {
                tau: 0.9,
                threads: 2,
                ..FluidConfig::default()
            };
            let body = [0.0, 0.0, 1e-5];
            let held = PlaneSpan { start: 5, len: 8 };
            let mut outcomes = Vec::new();
            // The plain step (12 chunks), the held part (2), the other planes (7); each
            // index is a chunk of its list.
            // With the other members helping the work first (SplitHelp) and without.
            let cases = [(0, 3), (0, 11), (1, 0), (1, 1), (2, 0), (2, 6)];
            for (help, (case, at)) in [false, true]
                .into_iter()
                .flat_map(|h| cases.map(|c| (h, c)))
            {
                let mut f = Fluid::<f64>::new(geom.clone(), config).unwrap();
                f.split_help = SplitHelp::fixed_to(help);
                f.enable_force_field();
                let chunks = [f.chunks.len(), 2, 7][case];
                assert!(at < chunks, "case {case}: chunk {at} of {chunks}");
                // The plain step and the held part use the first team, the other planes
                // of a split step the second.
                fn team(f: &Fluid<f64>, case: usize) -> &TeamClaims {
                    if case == 2 {
                        &f.team_rest
                    } else {
                        &f.team
                    }
                }
                team(&f, case).panic_at.store(at, Ordering::SeqCst);
                let step = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    if case == 0 {
                        f.step(body);
                    } else {
                        f.step_overlapped(body, held, &mut NoWork);
                    }
                }));
                // The held part is the first team of a split step: a panic there (case 1)
                // and one in the other planes (case 2) both reach the caller.
                outcomes.push(step.is_err());
                // The split step puts the force field back before it hands the panic on.
                assert!(f.force_field().is_some(), "case {case}: the field is lost");
                if case > 0 {
                    assert_eq!((f.split.held.len(), f.split.rest.len()), (2, 7));
                }
                team(&f, case).panic_at.store(usize::MAX, Ordering::SeqCst);
                f.step(body);
            }
            tx.send(outcomes).unwrap();
        });
        let outcomes = rx
            .recv_timeout(std::time::Duration::from_secs(60))
            .expect("a panicking team member hung the step");
        assert_eq!(outcomes, vec![true; 12]);
    }

    /// Team claims hand every chunk out exactly once, the front claims in increasing and
    /// the back claims in decreasing order, with three threads claiming at once (two from
    /// the front, one from the back), over lists of 1 to 40 chunks; an empty list hands out
    /// nothing, and `wait_finished` returns once every chunk is counted.
    #[test]
    fn team_claims_hand_out_every_chunk_once() {
        let team = TeamClaims::default();
        team.reset(0);
        assert_eq!(team.claim(false), None);
        assert_eq!(team.claim(true), None);
        for len in 1..=40 {
            team.reset(len);
            let taken: Vec<Vec<usize>> = std::thread::scope(|s| {
                let handles: Vec<_> = [false, false, true]
                    .into_iter()
                    .map(|back| {
                        let team = &team;
                        s.spawn(move || {
                            let mut got = Vec::new();
                            while let Some(i) = team.claim(back) {
                                got.push(i);
                                team.finish_one(len);
                                std::hint::spin_loop();
                            }
                            assert!(team.wait_finished(len));
                            got
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap()).collect()
            });
            for (k, got) in taken.iter().enumerate() {
                let ordered = got
                    .windows(2)
                    .all(|w| if k == 2 { w[0] > w[1] } else { w[0] < w[1] });
                assert!(ordered, "len {len}, thread {k}: {got:?}");
            }
            let mut all: Vec<usize> = taken.concat();
            all.sort_unstable();
            assert_eq!(all, (0..len).collect::<Vec<_>>(), "len {len}");
        }
        // The reserved thread (the split step's work thread) until the next reset.
        team.set_reserved(Some(3));
        assert!(team.is_reserved(Some(3)));
        assert!(!team.is_reserved(Some(0)) && !team.is_reserved(None));
        team.set_reserved(Some(0));
        assert!(team.is_reserved(Some(0)) && !team.is_reserved(Some(3)));
        team.reset(4);
        assert!(!team.is_reserved(Some(0)));
    }

    /// The split step's boundary passes share the ring between them: every boundary belongs
    /// to the held part's pass, the other planes' or both (then the first to find both
    /// chunks done takes it), and one between two held chunks only to the held part's,
    /// which applies it with the force field before the work reads the held interior. Held
    /// spans in the middle, across the periodic seam and at the widest split, 2 and 3
    /// threads.
    #[test]
    fn split_boundaries_are_shared_between_the_passes() {
        let nz = 40;
        for threads in [2, 3] {
            let mut plan = SplitPlan::with_capacity(threads);
            for held in [(10, 12), (35, 9), (0, 20), (1, 37)] {
                let span = no_single_plane_pieces(
                    PlaneSpan {
                        start: held.0,
                        len: held.1,
                    },
                    nz,
                )
                .unwrap();
                plan.plan(span, nz, threads);
                let n = plan.ring.len();
                assert_eq!(plan.in_held.len(), n);
                let (mut both_held, mut mixed) = (0, 0);
                for b in 0..n {
                    let (h, r) = (
                        plan.boundary_touches(b, true),
                        plan.boundary_touches(b, false),
                    );
                    assert!(h || r, "{held:?}: boundary {b} belongs to no pass");
                    if plan.in_held[b] && plan.in_held[(b + 1) % n] {
                        assert!(h && !r, "{held:?}: held boundary {b} in the other pass");
                        both_held += 1;
                    } else if plan.in_held[b] != plan.in_held[(b + 1) % n] {
                        assert!(h && r, "{held:?}: mixed boundary {b}");
                        mixed += 1;
                    } else {
                        assert!(!h && r, "{held:?}: boundary {b} of the other planes");
                    }
                }
                // The held span has `threads` chunks (one pair of boundaries per piece across
                // the seam); two mixed boundaries, one at each end of the span.
                assert!(both_held >= threads - 1, "{held:?}: {both_held}");
                assert_eq!(mixed, 2, "{held:?}");
            }
        }
    }

    /// The members that claimed chunks leave together: none returns from
    /// `leave_together` before the slowest member (here one that sleeps 30 ms in its
    /// boundary pass) has entered it, and a thread that claimed nothing is not waited for.
    #[test]
    fn team_members_leave_together() {
        let team = TeamClaims::default();
        for len in [2, 3, 7] {
            team.reset(len);
            let sleeper_entered = AtomicBool::new(false);
            // Member 0 claims first, member 1 second; then both claim freely.
            let claimed = [AtomicBool::new(false), AtomicBool::new(false)];
            let left_early: Vec<bool> = std::thread::scope(|s| {
                let handles: Vec<_> = (0..3)
                    .map(|k| {
                        let (team, entered) = (&team, &sleeper_entered);
                        let claimed = &claimed;
                        s.spawn(move || {
                            if k == 2 {
                                // Starts after every chunk is claimed: claims nothing.
                                while team.done.load(Ordering::SeqCst) < len {
                                    std::hint::spin_loop();
                                }
                                assert_eq!(team.claim_counted(false, true), None);
                                return false;
                            }
                            let mut swept = 0;
                            if k == 1 {
                                while !claimed[0].load(Ordering::SeqCst) {
                                    std::hint::spin_loop();
                                }
                            }
                            while let Some(_i) = team.claim_counted(k == 1, swept == 0) {
                                swept += 1;
                                claimed[k].store(true, Ordering::SeqCst);
                                while k == 0 && !claimed[1].load(Ordering::SeqCst) {
                                    std::hint::spin_loop();
                                }
                                team.finish_one(len);
                            }
                            assert!(swept > 0, "member {k} got no chunk of {len}");
                            assert!(team.wait_finished(len));
                            if k == 1 {
                                std::thread::sleep(std::time::Duration::from_millis(30));
                                entered.store(true, Ordering::SeqCst);
                            }
                            assert!(team.leave_together());
                            !entered.load(Ordering::SeqCst)
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap()).collect()
            });
            assert_eq!(left_early, [false; 3], "len {len}");
            assert_eq!(team.members.load(Ordering::SeqCst), 2, "len {len}");
        }
    }

    /// `enable_collision_velocity`: after a step, every fluid node swept with the force field
    /// holds the velocity of its collision, (j + F/2)/ρ of the populations before the step
    /// with the step's force (uniform + field); plain steps (all planes) and split steps (the
    /// held planes), with and without a relaxation field, f64 and f32, both parities. The
    /// populations are those of a fluid without the output, bit for bit.
    #[test]
    fn collision_velocity_is_the_velocity_of_the_collision() {
        type Box2 = Option<[(usize, usize); 2]>;
        fn check<T: Real>(
            threads: usize,
            relax: bool,
            split: Option<(usize, usize)>,
            vbox: Box2,
            tol: f64,
        ) {
            let nz = 16;
            let geom = Geometry::tube(5.3, [0.31, 0.62], nz).unwrap();
            let config = FluidConfig {
                tau: 0.9,
                threads,
                ..FluidConfig::default()
            };
            let body = [0.0, 0.0, 1e-5];
            let (start, len) = split.unwrap_or((0, nz));
            let held = |z: usize| (z + nz - start) % nz < len;
            let inside = |z: usize| (1..len - 1).contains(&((z + nz - start) % nz));
            let mut with = Fluid::<T>::new(geom.clone(), config).unwrap();
            let mut without = Fluid::<T>::new(geom.clone(), config).unwrap();
            for f in [&mut with, &mut without] {
                f.set_equilibrium(|x, y, z| {
                    [1e-3 * (x as f64 - 5.0), 2e-4 * z as f64, 1e-3 * y as f64]
                });
                local_force(f, inside);
                if relax {
                    for (n, w) in f.enable_relaxation_field().iter_mut().enumerate() {
                        *w = T::from_f64(1.0 / (0.9 + 0.1 * (n % 7) as f64));
                    }
                }
            }
            with.enable_collision_velocity();
            // A scene that stores it pays 3 values per node, one that does not nothing.
            assert_eq!(
                with.bytes_per_node(),
                without.bytes_per_node() + 3 * std::mem::size_of::<T>()
            );
            with.set_collision_velocity_box(vbox);
            let [bx, by] = with.collision_velocity_box();
            let in_box = |n: usize| {
                let [x, y, _] = geom.coords(n);
                (bx.0..bx.1).contains(&x) && (by.0..by.1).contains(&y)
            };
            struct Nothing;
            impl<T: Real> Overlap<T> for Nothing {
                fn after_held(&mut self, _: &Fluid<T>, _: Option<&[Vec<T>; 3]>) {}
                fn concurrent(&mut self, _: &Fluid<T>, _: Option<&mut [Vec<T>; 3]>) {}
            }
            for step in 0..4 {
                let expected: Vec<(usize, [f64; 3])> = (0..geom.box_nodes())
                    .filter(|&n| geom.fluid[n] && held(geom.coords(n)[2]) && in_box(n))
                    .map(|n| (n, with.density_velocity(n, with.total_force(n, body)).1))
                    .collect();
                match split {
                    None => {
                        with.step(body);
                        without.step(body);
                    }
                    Some((start, len)) => {
                        let span = PlaneSpan { start, len };
                        with.step_overlapped(body, span, &mut Nothing);
                        without.step_overlapped(body, span, &mut Nothing);
                    }
                }
                assert_eq!(with.collision_velocity_planes(), Some((start, len)));
                let u = with.collision_velocity().unwrap();
                let mut worst = 0.0f64;
                for &(n, e) in &expected {
                    for a in 0..3 {
                        worst = worst.max((u[a][n].to_f64() - e[a]).abs());
                    }
                }
                assert!(
                    worst <= tol,
                    "{} threads {threads} relax {relax} split {split:?} box {vbox:?} step {step}: \
                     {worst:e}",
                    T::NAME
                );
                assert!(expected.len() > 20, "{} nodes", expected.len());
                assert_eq!(with.population_storage(), without.population_storage());
            }
        }
        // f64: the same sums in another order (velocities ~1e-3, so 1e-16 relative).
        // A box that cuts the rows (x 3..7 of 0..13) and skips rows (y 5..9), and one that
        // wraps in y (taken whole).
        let cut = Some([(3, 4), (5, 4)]);
        let wraps = Some([(2, 9), (10, 6)]);
        for (threads, relax, split, vbox) in [
            (1, false, None, None),
            (2, true, None, cut),
            (1, false, Some((3, 6)), cut),
            (2, false, Some((12, 7)), None),
            (2, true, Some((3, 6)), wraps),
        ] {
            check::<f64>(threads, relax, split, vbox, 1e-17);
            // f32: the sweep's sums in f32 against f64 sums of the same f32 deviations
            // (|u| up to 1e-2 here: 1e-8 is ~17 ulp; 1.4e-9 measured).
            check::<f32>(threads, relax, split, vbox, 1e-8);
        }
    }

    /// A flow symmetric about the plane y = j through the axis, on the whole tube and on
    /// its mirrored half (`Geometry::mirrored_y`): every population of every node y ≥ j
    /// agrees to round-off, for every wall rule, both parities, one and two threads, with a
    /// mirror-symmetric force field that varies in x, y and z (so that the links across the
    /// plane carry x, y and z momentum), and through split steps.
    #[test]
    fn mirrored_tube_flow_equals_the_whole_tube() {
        let whole = Geometry::tube(6.0, [0.3137, 0.0], 12).unwrap();
        let half = whole.mirrored_y().unwrap();
        let j = half.mirror_y.unwrap();
        assert!(half.fluid_count > whole.fluid_count / 2);
        assert!(half.fluid_count < whole.fluid_count * 6 / 10);
        assert!(half.links.iter().any(|l| l.mirror));
        // The mirror links are the missing upstream nodes of row j that lie in the tube.
        for l in half.links.iter().filter(|l| l.mirror) {
            assert_eq!(half.coords(l.node)[1], j);
            assert_eq!(C[l.dir][1], 1);
            assert!(whole.fluid[whole.neighbor(l.node, l.dir, -1)]);
        }
        let slot = whole.box_nodes();
        // F(x, 2j − y, z) = (Fx, −Fy, Fz)(x, y, z), in the interior planes 4..=7 of the
        // span that the split steps hold (planes 3..=8), as their contract asks.
        let force = |n: usize| -> [f64; 3] {
            let [x, y, z] = whole.coords(n);
            if !(4..=7).contains(&z) {
                return [0.0; 3];
            }
            let d = y as f64 - j as f64;
            let (xf, zf) = (x as f64, z as f64);
            [
                2e-6 * (0.3 * xf + zf).sin() * (1.0 + 0.1 * d * d),
                3e-6 * d * (0.5 * zf).cos(),
                1e-6 * (0.2 * xf - 0.4 * zf + 0.05 * d * d).cos(),
            ]
        };
        for wall in [WallRule::Bouzidi, WallRule::Halfway, WallRule::Cli] {
            for threads in [1, 2] {
                let config = FluidConfig {
                    tau: 0.9,
                    wall,
                    threads,
                    ..FluidConfig::default()
                };
                let mut a = Fluid::<f64>::new(whole.clone(), config).unwrap();
                let mut b = Fluid::<f64>::new(half.clone(), config).unwrap();
                for f in [&mut a, &mut b] {
                    let geom = f.geometry().clone();
                    let u0 = move |x: usize, y: usize, z: usize| {
                        let d = y as f64 - j as f64;
                        [
                            1e-3 * (0.4 * z as f64).sin(),
                            5e-4 * d * (0.3 * x as f64).cos(),
                            2e-3,
                        ]
                    };
                    f.set_equilibrium(u0);
                    let field = f.enable_force_field();
                    for n in 0..slot {
                        if geom.fluid[n] {
                            let v = force(n);
                            for k in 0..3 {
                                field[k][n] = v[k];
                            }
                        }
                    }
                }
                let body = [0.0, 0.0, 1e-5];
                let mut worst = 0.0f64;
                for step in 0..40 {
                    a.step(body);
                    if step % 3 == 1 {
                        let mut probe = Probe {
                            nodes: Vec::new(),
                            seen: Vec::new(),
                            got_field: false,
                        };
                        b.step_overlapped(body, PlaneSpan { start: 3, len: 6 }, &mut probe);
                    } else {
                        b.step(body);
                    }
                    for n in (0..slot).filter(|&n| half.fluid[n]) {
                        let (pa, pb) = (a.populations(n), b.populations(n));
                        for i in 0..Q {
                            worst = worst.max((pa[i] - pb[i]).abs());
                        }
                        let (_, ua) = a.density_velocity(n, a.total_force(n, body));
                        let (_, ub) = b.density_velocity(n, b.total_force(n, body));
                        for k in 0..3 {
                            worst = worst.max((ua[k] - ub[k]).abs());
                        }
                    }
                }
                // Populations and velocities are ~1e-3 (f − w_i deviations); round-off is
                // ~1e-19 per operation, so 40 steps stay far below 1e-14. A wrong link shows
                // at 1e-6 or more (2.3e-5 without the image of the second node, CLI).
                assert!(worst < 1e-14, "{wall:?}, {threads} threads: {worst:e}");
                // The whole tube stays symmetric: the half domain is not a different flow.
                let n = whole.index(whole.rows[3].x0 + 2, j + 2, 5);
                let m = whole.mirror_node(n, j);
                let (_, un) = a.density_velocity(n, a.total_force(n, body));
                let (_, um) = a.density_velocity(m, a.total_force(m, body));
                assert!(
                    (un[1] + um[1]).abs() < 1e-15 && un[1].abs() > 1e-6,
                    "{un:?} {um:?}"
                );
            }
        }
        // Not a tube on a lattice row: a clear error.
        let off = Geometry::tube(6.0, [0.0, 0.25], 4).unwrap();
        let e = off.mirrored_y().unwrap_err().to_string();
        assert!(e.contains("mirror symmetry") && e.contains("7.25"), "{e}");
    }

    /// Chunks cover the planes once, in order, with at least two planes each.
    #[test]
    fn plane_chunks_cover_every_plane_once() {
        for (len, parts) in [(24, 4), (5, 4), (3, 2), (2, 8), (1, 3), (160, 16)] {
            let mut out = Vec::new();
            split_planes(10..10 + len, parts, &mut out);
            assert_eq!(out.first().unwrap().start, 10);
            assert_eq!(out.last().unwrap().end, 10 + len);
            for w in out.windows(2) {
                assert_eq!(w[0].end, w[1].start);
            }
            assert!(out.iter().all(|c| c.len() >= 2.min(len)), "{out:?}");
        }
        let mut plan = SplitPlan::with_capacity(2);
        plan.plan(PlaneSpan { start: 20, len: 9 }, 24, 2);
        let mut seen = vec![0; 24];
        for &k in plan.held.iter().chain(&plan.rest) {
            plan.ring[k].clone().for_each(|z| seen[z] += 1);
        }
        assert!(seen.iter().all(|&k| k == 1), "{seen:?}");
        // The held chunks cover the held span, the rest starts after it.
        let held: Vec<usize> = plan
            .held
            .iter()
            .flat_map(|&k| plan.ring[k].clone())
            .collect();
        assert_eq!(held.len(), 9);
        assert!(held.iter().all(|&z| (z + 24 - 20) % 24 < 9), "{held:?}");
        assert_eq!(plan.ring[plan.rest[0]].start, 5);
    }

    /// Applies the links a chunk applies ([`EdgeClaims`]), counting them per plane, and
    /// checks that a plane's links run only once the chunks holding the planes beside it are
    /// done (or, for the chunk's own stream, are the chunk itself).
    fn sweep_claims(
        ring: &[Range<usize>],
        claims: &EdgeClaims,
        k: usize,
        nz: usize,
        counts: &[std::sync::atomic::AtomicUsize],
    ) {
        use std::sync::atomic::Ordering::SeqCst;
        let ready = |z: usize, own: Option<usize>| links_ready(ring, claims, nz, z, own);
        let own = claims.start(ring, k, nz);
        for z in own.stream.clone() {
            assert!(ready(z, Some(k)), "plane {z} in the stream of chunk {k}");
            counts[z].fetch_add(1, SeqCst);
        }
        for z in own.seam.into_iter().flatten() {
            assert!(ready(z, Some(k)), "plane {z} past the seam, chunk {k}");
            counts[z].fetch_add(1, SeqCst);
        }
        claims.finish(k);
    }

    /// Whether the links of plane `z` may run: the chunks holding planes z − 1, z, z + 1 are
    /// done, or are chunk `own` (whose stream runs behind its sweep front).
    fn links_ready(
        ring: &[Range<usize>],
        claims: &EdgeClaims,
        nz: usize,
        z: usize,
        own: Option<usize>,
    ) -> bool {
        let chunk_of = |z: usize| ring.iter().position(|c| c.contains(&z)).unwrap();
        [(z + nz - 1) % nz, z, (z + 1) % nz].iter().all(|&p| {
            let c = chunk_of(p);
            Some(c) == own || claims.done[c].load(std::sync::atomic::Ordering::SeqCst)
        })
    }

    /// The pass after a part's chunks ([`StepCtx::untaken_boundaries`]), as [`sweep_claims`]
    /// counts.
    fn sweep_claims_after(
        ring: &[Range<usize>],
        claims: &EdgeClaims,
        nz: usize,
        counts: &[std::sync::atomic::AtomicUsize],
    ) {
        use std::sync::atomic::Ordering::SeqCst;
        for b in 0..ring.len() {
            if claims.take_after(ring.len(), b) {
                for z in boundary_planes(ring, b).into_iter().flatten() {
                    assert!(
                        links_ready(ring, claims, nz, z, None),
                        "plane {z} of boundary {b}"
                    );
                    counts[z].fetch_add(1, SeqCst);
                }
            }
        }
    }

    /// Every plane's links are applied exactly once and only when their inputs are swept,
    /// whatever the order of the chunks and on two real threads: plain rings of 1 to 20
    /// chunks, and the split plans of every held span of a short tube (held part, then the
    /// rest; the held interior's links are all applied after the held part).
    #[test]
    fn edge_claims_apply_every_link_plane_once_when_ready() {
        use std::sync::atomic::{AtomicUsize, Ordering::SeqCst};
        let check = |ring: &[Range<usize>], nz: usize, phases: &[Vec<usize>], threads: usize| {
            let claims = EdgeClaims::new(ring.len());
            claims.reset(ring.len());
            let counts: Vec<AtomicUsize> = (0..nz).map(|_| AtomicUsize::new(0)).collect();
            for order in phases {
                let next = AtomicUsize::new(0);
                let work = || loop {
                    let i = next.fetch_add(1, SeqCst);
                    let Some(&k) = order.get(i) else { break };
                    sweep_claims(ring, &claims, k, nz, &counts);
                };
                std::thread::scope(|s| {
                    for _ in 1..threads {
                        s.spawn(work);
                    }
                    work();
                });
                sweep_claims_after(ring, &claims, nz, &counts);
            }
            let counts: Vec<usize> = counts.iter().map(|c| c.load(SeqCst)).collect();
            assert!(
                counts.iter().all(|&c| c == 1),
                "{ring:?} {phases:?}: {counts:?}"
            );
        };
        for nz in [1, 2, 3, 5, 24, 160] {
            for parts in [1, 2, 3, 4, 8, 20] {
                let mut ring = Vec::new();
                split_planes(0..nz, parts, &mut ring);
                let n = ring.len();
                let orders: Vec<Vec<usize>> = vec![
                    (0..n).collect(),
                    (0..n).rev().collect(),
                    (0..n).step_by(2).chain((1..n).step_by(2)).collect(),
                    (0..n).map(|i| (i + n / 2) % n).collect(),
                ];
                for order in &orders {
                    check(&ring, nz, std::slice::from_ref(order), 1);
                    for _ in 0..20 {
                        check(&ring, nz, std::slice::from_ref(order), 2);
                    }
                }
            }
        }
        let nz = 12;
        let mut plan = SplitPlan::with_capacity(2);
        for start in 0..nz {
            for len in 2..=nz - 2 {
                let Some(held) = no_single_plane_pieces(PlaneSpan { start, len }, nz) else {
                    continue;
                };
                // Widened only, by at most a plane on each side, and never past two planes
                // outside.
                assert!(held.len + 2 <= nz && held.len <= len + 2);
                assert!((0..len).all(|i| (start + i + nz - held.start) % nz < held.len));
                for threads in [1, 2] {
                    plan.plan(held, nz, threads);
                    assert!(plan.ring.iter().all(|c| c.len() >= 2), "{:?}", plan.ring);
                    let phases = [plan.held.clone(), plan.rest.clone()];
                    check(&plan.ring, nz, &phases, threads);
                    // After the held part alone, the held interior's links are applied.
                    let claims = EdgeClaims::new(plan.ring.len());
                    claims.reset(plan.ring.len());
                    let counts: Vec<AtomicUsize> = (0..nz).map(|_| AtomicUsize::new(0)).collect();
                    for &k in &plan.held {
                        sweep_claims(&plan.ring, &claims, k, nz, &counts);
                    }
                    sweep_claims_after(&plan.ring, &claims, nz, &counts);
                    for i in 1..held.len - 1 {
                        let z = (held.start + i) % nz;
                        assert_eq!(counts[z].load(SeqCst), 1, "{held:?}: plane {z}");
                    }
                }
            }
        }
    }

    /// `run_awake` returns what its block returns, runs the block on the calling thread as a
    /// worker of the pool, lets the other worker run the block's jobs, and steps a tube to the
    /// same populations as the plain steps, bit for bit.
    #[test]
    fn run_awake_runs_the_block_in_the_pool_with_the_same_values() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let (inside, other) = run_awake(Some(&pool), || {
            let me = rayon::current_thread_index();
            // The second half of a join runs on the other worker once that one steals it
            // (at once while it is kept stealing); wait for that, 10 s at most.
            let mut other = None;
            let start = std::time::Instant::now();
            while other.is_none() && start.elapsed().as_secs() < 10 {
                let (_, b) = rayon::join(
                    || std::thread::sleep(std::time::Duration::from_millis(1)),
                    rayon::current_thread_index,
                );
                other = b.filter(|&b| Some(b) != me);
            }
            (me, other)
        });
        assert!(inside.is_some(), "the block runs on a worker of the pool");
        assert!(other.is_some(), "the other worker ran a job of the block");
        // Nested: already inside the pool, the block just runs.
        let nested = pool.install(|| run_awake(Some(&pool), || 7));
        assert_eq!(nested, 7);
        assert_eq!(run_awake(None, || 8), 8);
        // The same steps inside and outside.
        let geom = Geometry::tube(4.5, [0.3137, 0.2718], 8).unwrap();
        let config = FluidConfig {
            tau: 0.8,
            threads: 2,
            ..Default::default()
        };
        let (mut a, mut b) = (
            Fluid::<f32>::new(geom.clone(), config).unwrap(),
            Fluid::<f32>::new(geom, config).unwrap(),
        );
        for _ in 0..6 {
            a.step([0.0, 0.0, 1e-5]);
        }
        let pool_b = b.thread_pool();
        run_awake(pool_b.as_deref(), || {
            for _ in 0..6 {
                b.step([0.0, 0.0, 1e-5]);
            }
        });
        assert_eq!(a.f, b.f, "populations after the same steps");
    }

    /// A panic in the block stops the other workers' loops and reaches the caller: the call
    /// neither hangs nor loses the panic (the check runs on its own thread with a deadline).
    #[test]
    fn run_awake_passes_a_panic_on_without_hanging() {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap();
            let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run_awake(Some(&pool), || -> u32 { panic!("in the block") })
            }));
            // Afterwards the pool still works (its workers left their loops).
            let after = run_awake(Some(&pool), || 5);
            tx.send((caught.is_err(), after)).unwrap();
        });
        let (panicked, after) = rx
            .recv_timeout(std::time::Duration::from_secs(30))
            .expect("run_awake returned within 30 s after a panic in its block");
        assert!(panicked, "the panic reaches the caller");
        assert_eq!(after, 5);
    }

    /// The help choice follows the measured lead with hysteresis: on once the work has
    /// ended more than 2 % of the step after the other planes' sweep in its moving mean,
    /// off once it ends more than 5 % before, never flipping for a balanced step; a fixed
    /// choice overrides it.
    #[test]
    fn split_help_follows_the_lead_with_hysteresis() {
        let mut h = SplitHelp::default();
        for _ in 0..100 {
            h.update(0.0, 1.0);
        }
        assert!(!h.on, "balanced: stays off");
        // The work 10 % later: the mean passes 2 % within a few steps.
        let mut steps = 0;
        while !h.on {
            h.update(0.1, 1.0);
            steps += 1;
            assert!(steps < 10, "switches on within a few steps");
        }
        assert!(
            steps >= 2,
            "one step alone does not switch it (mean weight 1/8)"
        );
        for _ in 0..100 {
            h.update(0.0, 1.0);
        }
        assert!(h.on, "balanced: stays on");
        for _ in 0..100 {
            h.update(-0.2, 1.0);
        }
        assert!(!h.on, "the sweep 20 % later: off");
        h.update(f64::NAN, 1.0);
        h.update(0.1, 0.0);
        assert!(
            !h.on && h.lead.is_finite(),
            "unmeasured steps change nothing"
        );
        h.fixed = Some(true);
        h.update(-1.0, 1.0);
        assert!(h.on, "fixed");
    }
}
