//! The coupled scene of Takeishi & Rosti: one capsule in a periodic tube driven by
//! G(t) = G0 [1 + A sin φ(t)], φ' = 2π f* γ̇m.
//!
//! [`CapsuleInTube`] owns the fluid (`capsim-lattice`), the membrane (`capsim-membrane`)
//! and the immersed-boundary scratch (`capsim-ibm`) and advances them in the order written
//! in `capsim-ibm`'s docs:
//!
//! 1. fluid collide–stream with the uniform force G(t_n) and the membrane force spread at
//!    X^n;
//! 2. interpolate the velocity at the markers and move them X^n → X^{n+1} (Euler or RK4 on
//!    the frozen field): by default the velocity moment of the new populations
//!    ([`MarkerVelocity::PostStream`]); with [`MarkerVelocity::Collision`] the velocity the
//!    step's collision used, u^n = (j + F/2)/ρ, which the sweep stores in the box of the
//!    markers' kernel support;
//! 3. volume correction (Freund 2007 style, `Membrane::correct_volume_recentred_linear`),
//!    keeping |V − V0|/V0 within [`VOLUME_TOLERANCE`] (1e-9);
//! 4. membrane forces at X^{n+1} (elastic + bending);
//! 5. clear the previous spread, spread the new forces;
//! 6. only for λ ≠ 1: the inside/outside indicator and the local relaxation rate
//!    (every `indicator_interval` steps). A λ = 1 scene never enables the relaxation field.
//!
//! **Split step (two or more threads).** Phases 2–5 read the fluid only in the planes of the
//! kernel support of X^n and write the force field only there (X^{n+1} is within 0.1 Δx), so
//! [`CapsuleInTube::step`] sweeps those planes plus one on each side first, then evaluates
//! the node velocities of the support and runs the rest of phases 2–5 on one thread beside
//! the sweep of the other planes (`Fluid::step_overlapped`; the evaluation moved there from
//! between the two sweeps in session 13, and since session 19 the other threads start on
//! the other planes as soon as the held chunks are taken). The order of the arithmetic is
//! unchanged: the run is bit-identical to the plain order (tests in `tests/state.rs`). At
//! capsule diameter 32 the coupling's 1.0–1.2 thread-ms per step then cost the step about
//! half of that, the share of the sweep rate that the coupling's core does not deliver
//! meanwhile (docs/performance.md, sessions 6, 13, 14 and 19).
//!
//! Units: lattice units inside; [`Observation`] reports dimensionless γ̇m t, r/R, D12 and
//! relative errors. The migration time T* is the first time the centroid's distance to the
//! axis falls below `migration_threshold` (in units of R), linearly interpolated between the
//! two samples that bracket the crossing, so that T* is continuous in the parameters.
#![warn(missing_docs)]

use capsim_ibm::{
    advect_markers, advect_prepared, clear_spread, indicator::Indicator, markers_outside,
    prepare_advection, spread, support_planes, support_range, CollisionVelocity, FluidVelocity,
    IbmError, IbmParams, MirrorVelocity, NodeRun, Scratch, SyncVelocity, VelocitySource,
};
use capsim_lattice::{
    Fluid, FluidConfig, FluidError, Geometry, Overlap, PlaneSpan, PulsatileForcing, Real, Shape,
    SimdLevel,
};
use capsim_membrane::{
    suggest_level, BendingParams, ElasticParams, ElementSubset, Law, Membrane, MembraneError,
    MembraneParams, Vec3, Workspace,
};
use capsim_units::{TubeUnits, TubeUnitsInput, UnitsError};
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub mod shear;
pub mod study;

pub use capsim_ibm::{Integrator, Kernel, WallTreatment};
pub use capsim_lattice::{Collision, FluidState, WallRule};

/// The membrane-side state of a coupled run, borrowed for one step.
pub struct CoupledState<'a> {
    /// Marker positions (Δx).
    pub positions: &'a mut [Vec3],
    /// Marker forces (lattice force units).
    pub forces: &'a mut [Vec3],
    /// Membrane workspace (volume correction).
    pub workspace: &'a mut Workspace,
    /// Immersed-boundary scratch.
    pub scratch: &'a mut Scratch,
    /// On a half domain: the markers that read the fluid (see [`MirrorMarkers`]).
    pub mirror: Option<&'a mut MirrorMarkers>,
}

impl CoupledState<'_> {
    /// The markers that read the fluid, with their scratch: all of them, or on a half domain
    /// those on or above the mirror plane (copied from the whole mesh when `gather`).
    fn moving(&mut self, gather: bool) -> (&mut [Vec3], &mut Scratch) {
        match self.mirror.as_deref_mut() {
            Some(m) => {
                if gather {
                    m.gather(self.positions);
                }
                (&mut m.positions, &mut m.scratch)
            }
            None => (&mut *self.positions, &mut *self.scratch),
        }
    }

    /// After [`CoupledState::moving`]'s markers moved: on a half domain, write them back
    /// and set the others to their mirror images.
    fn moved(&mut self) {
        if let Some(m) = self.mirror.as_deref() {
            m.scatter(self.positions);
        }
    }
}

/// The markers of a capsule that is symmetric about the mirror plane y = `plane`
/// ([`Symmetry::MirrorY`]): only those on or above the plane are interpolated and moved;
/// each one below is then set to the mirror image of its partner, (x, 2·plane − y, z), and
/// those on the plane are kept on it. That halves the interpolation and the node-velocity
/// evaluation, and keeps the mesh exactly symmetric. The membrane forces and the spreading
/// still use the whole mesh.
#[derive(Debug, Clone)]
pub struct MirrorMarkers {
    plane: f64,
    /// Markers on or above the plane (index into the whole mesh).
    upper: Vec<u32>,
    /// Of those, the ones on the plane.
    on_plane: Vec<u32>,
    /// Where the markers on the plane sit in `upper`.
    on_plane_slots: Vec<u32>,
    /// (marker below the plane, its partner above).
    lower: Vec<(u32, u32)>,
    /// Positions of `upper`, in that order.
    positions: Vec<Vec3>,
    /// Their forces (halved on the plane), for the spreading.
    forces: Vec<Vec3>,
    /// The immersed-boundary scratch for `positions`.
    scratch: Scratch,
    /// The membrane elements that touch a moving marker ([`MirrorMarkers::use_membrane`]):
    /// the forces of the moving markers need only these.
    elements: Option<ElementSubset>,
}

impl MirrorMarkers {
    /// Pairs every marker below `plane` with its mirror image above it (within 1e-9 of the
    /// mesh size). Errors when a marker has none: the mesh is not symmetric.
    pub fn new(
        positions: &[Vec3],
        plane: f64,
        geom: &Geometry,
        kernel: capsim_ibm::Kernel,
    ) -> Result<Self, CapsuleError> {
        let scale = positions
            .iter()
            .map(|p| (p.y - plane).abs())
            .fold(0.0, f64::max)
            .max(1.0);
        let tol = 1e-9 * scale;
        let mut upper = Vec::new();
        let mut on_plane = Vec::new();
        let mut on_plane_slots = Vec::new();
        let mut lower = Vec::new();
        let mut position_of = std::collections::HashMap::new();
        let key = |p: Vec3| {
            let q = |v: f64| (v / tol).round() as i64;
            (q(p.x), q(p.y), q(p.z))
        };
        for (k, p) in positions.iter().enumerate() {
            if p.y >= plane - tol {
                if (p.y - plane).abs() <= tol {
                    on_plane.push(k as u32);
                    on_plane_slots.push(upper.len() as u32);
                }
                upper.push(k as u32);
                position_of.insert(key(*p), k as u32);
            }
        }
        for (k, p) in positions.iter().enumerate() {
            if p.y < plane - tol {
                let image = Vec3::new(p.x, 2.0 * plane - p.y, p.z);
                // Rounding to the tolerance grid can put the image one cell off.
                let found = (-1..=1)
                    .flat_map(|a| (-1..=1).flat_map(move |b| (-1..=1).map(move |c| (a, b, c))))
                    .find_map(|(a, b, c)| {
                        let (x, y, z) = key(image);
                        position_of.get(&(x + a, y + b, z + c)).copied()
                    });
                match found {
                    Some(partner) => lower.push((k as u32, partner)),
                    None => {
                        return Err(CapsuleError::OutOfRange {
                            name: "symmetry = mirror-y: membrane node without a mirror image",
                            value: k as f64,
                            allowed: "a mesh symmetric about the plane through the tube axis and the capsule \
                                      centre (set symmetry to none)",
                        })
                    }
                }
            }
        }
        let n = upper.len();
        Ok(Self {
            plane,
            positions: upper.iter().map(|&k| positions[k as usize]).collect(),
            forces: Vec::with_capacity(n),
            upper,
            on_plane,
            on_plane_slots,
            lower,
            scratch: Scratch::new(geom, n, kernel),
            elements: None,
        })
    }

    /// Lets the force evaluation skip the elements of `membrane` that touch no moving marker:
    /// the spreading reads only the moving markers' forces, and `Membrane::forces_on` gives
    /// them bit for bit (about 45 % of the elements are skipped).
    pub fn use_membrane(&mut self, membrane: &Membrane) -> Result<(), CapsuleError> {
        let mut wanted = vec![false; membrane.n_nodes()];
        for &k in &self.upper {
            wanted[k as usize] = true;
        }
        self.elements = Some(membrane.elements_touching(&wanted)?);
        Ok(())
    }

    /// Copies the markers that move from the whole mesh.
    fn gather(&mut self, whole: &[Vec3]) {
        for (p, &k) in self.positions.iter_mut().zip(&self.upper) {
            *p = whole[k as usize];
        }
    }

    /// Writes the moved markers back and sets the others to their mirror images.
    fn scatter(&self, whole: &mut [Vec3]) {
        for (p, &k) in self.positions.iter().zip(&self.upper) {
            whole[k as usize] = *p;
        }
        for &k in &self.on_plane {
            whole[k as usize].y = self.plane;
        }
        for &(k, partner) in &self.lower {
            let p = whole[partner as usize];
            whole[k as usize] = Vec3::new(p.x, 2.0 * self.plane - p.y, p.z);
        }
    }

    /// Spreads the whole mesh's forces into the half domain from the markers on or above
    /// the plane only.
    ///
    /// With M the reflection y → 2j − y (j = `plane`, a lattice row) and the markers below
    /// the plane the images M X_p of those above, with forces M F_p:
    ///
    /// ```text
    /// f(n) = Σ_all F_k δ(x_n − X_k) = g(n) + M g(M n),   g(n) = Σ_upper F'_k δ(x_n − X_k),
    /// ```
    ///
    /// because δ(x_n − M X_p) = δ(M x_n − X_p) (the kernel is even in y, and the near-wall
    /// renormalization is mirror-symmetric). F' is F, halved on the plane (such a marker is
    /// its own image; its F_y vanishes by symmetry). g is spread over the whole box; a
    /// marker at y ≥ j reaches the rows ≥ j − 1 (support half-width ≤ 2), so the fold adds
    /// M g of row j − 1 to row j + 1 and of row j to itself, and clears row j − 1 (the lattice
    /// never reads it). Every node the fold writes was written by the spread (a marker that
    /// reaches (x, j − 1, z) reaches (x, j + 1, z)), so [`clear_spread`] still zeroes it. The
    /// fold visits only the x and z ranges of the support (session 13: the whole x–z face,
    /// 13 000 columns at d0 = 32, cost about as much as the spreading itself).
    fn spread<T: Real>(
        &mut self,
        field: &mut [Vec<T>; 3],
        forces: &[Vec3],
        whole: &[Vec3],
        geom: &Geometry,
        ibm: &IbmParams,
    ) -> Result<(), CapsuleError> {
        // The volume correction moved every marker since the interpolation.
        self.gather(whole);
        self.forces.clear();
        self.forces
            .extend(self.upper.iter().map(|&k| forces[k as usize]));
        for &slot in &self.on_plane_slots {
            self.forces[slot as usize] = self.forces[slot as usize] * 0.5;
        }
        clear_spread(field, &mut self.scratch);
        spread(
            field,
            &mut self.scratch,
            &self.forces,
            &self.positions,
            geom,
            ibm,
        )?;
        let j = self.plane as usize;
        let [fx, fy, fz] = field;
        // Only where the spread wrote: the x and z ranges of the moving markers' support
        // (z may wrap around the period; the whole axis where the support spans it).
        let range = |axis: usize, n: usize| {
            support_range(ibm.kernel, geom, &self.positions, axis).unwrap_or((0, n))
        };
        // x is bounded: a support that wrapped below x = 0 (never in a tube, whose walls lie
        // inside the box) takes the whole axis.
        let (x0, xn) = match range(0, geom.nx) {
            (x0, xn) if x0 + xn <= geom.nx => (x0, xn),
            _ => (0, geom.nx),
        };
        let (z0, zn) = range(2, geom.nz);
        for z in (z0..z0 + zn).map(|z| z % geom.nz) {
            for x in x0..x0 + xn {
                let below = geom.index(x, j - 1, z);
                let on = geom.index(x, j, z);
                let above = geom.index(x, j + 1, z);
                fx[above] = fx[above] + fx[below];
                fy[above] = fy[above] - fy[below];
                fz[above] = fz[above] + fz[below];
                fx[on] = fx[on] + fx[on];
                fy[on] = T::ZERO;
                fz[on] = fz[on] + fz[on];
                for f in [&mut *fx, &mut *fy, &mut *fz] {
                    f[below] = T::ZERO;
                }
            }
        }
        Ok(())
    }
}

/// Short-range repulsion from a tube wall on membrane nodes:
/// F = −k ((d_c − d)/d_c)² n̂ for a node at distance d < d_c from the wall (n̂ outward).
///
/// The lattice cannot resolve the lubrication film between a capsule and the wall when the
/// gap is below a lattice spacing (the paper's start is 0.05 R from the wall: 0.75 Δx at
/// resolution 12), and the 4-point kernel lets a marker on the wall move with the fluid half
/// a spacing inside it (docs/coupling.md). The repulsion stands in for the unresolved film,
/// as in most capsule and red-cell codes. It is a force, so it is spread like the membrane
/// force and momentum stays balanced, and it acts on no node farther than d_c from the wall.
#[derive(Debug, Clone, Copy)]
pub struct WallRepulsion {
    /// Tube axis (x, y), Δx.
    pub axis: [f64; 2],
    /// Tube radius, Δx.
    pub radius: f64,
    /// Range d_c, Δx (0 = off).
    pub range: f64,
    /// Strength k, lattice force units.
    pub strength: f64,
}

impl WallRepulsion {
    fn add(&self, forces: &mut [Vec3], positions: &[Vec3]) {
        if self.range <= 0.0 {
            return;
        }
        // A node whose squared distance from the axis is clearly below (R − d_c)² cannot be
        // in range: it skips the exact `hypot` (most nodes; the result is the same).
        let inner = (self.radius - self.range).max(0.0);
        let clear = inner * inner * (1.0 - 1e-9);
        for (f, p) in forces.iter_mut().zip(positions) {
            let (dx, dy) = (p.x - self.axis[0], p.y - self.axis[1]);
            if dx * dx + dy * dy < clear {
                continue;
            }
            let rho = dx.hypot(dy);
            let d = self.radius - rho;
            if d < self.range && rho > 0.0 {
                let s = (self.range - d.max(0.0)) / self.range;
                let mag = self.strength * s * s;
                f.x -= mag * dx / rho;
                f.y -= mag * dy / rho;
            }
        }
    }
}

/// The SIMD level by measurement: the first [`SimdTrial::BLOCKS`] blocks of
/// [`SimdTrial::BLOCK_STEPS`] steps alternate the detected level (AVX-512) and AVX2 in the
/// order A B B A A B B A (a drift of the host's pace then weighs on both alike), and the run
/// goes on at the level with the smaller total, AVX2 only if it is at least
/// [`SimdTrial::MARGIN`] faster. The values are the same at every level (the sweep and the
/// node evaluation are the same IEEE operations in either width), so only the speed
/// depends on the choice. Session 20's VM: whole capsule runs at resolutions 8–16 were
/// 4–9 % faster with AVX2, the d0 = 32 coupled step 11 % faster with AVX-512, and session
/// 19's VM ranked AVX-512 first for the fluid (docs/performance.md, session 20). Only
/// where the detected level is AVX-512 and `CAPSIM_SIMD` does not set one.
#[derive(Debug, Clone)]
struct SimdTrial {
    /// [detected, AVX2].
    levels: [SimdLevel; 2],
    /// Steps done in the trial.
    steps: u64,
    /// Seconds spent per level.
    spent: [f64; 2],
}

impl SimdTrial {
    /// Blocks of the trial.
    const BLOCKS: u64 = 8;
    /// Steps per block.
    const BLOCK_STEPS: u64 = 64;
    /// AVX2 must be this much faster (relative) to be kept.
    const MARGIN: f64 = 0.02;

    /// A trial for a run detected at `detected`, if there is a choice to make.
    fn start(detected: SimdLevel) -> Option<Self> {
        (detected == SimdLevel::Avx512 && !SimdLevel::chosen_by_hand()).then_some(Self {
            levels: [SimdLevel::Avx512, SimdLevel::Avx2],
            steps: 0,
            spent: [0.0; 2],
        })
    }

    /// Which of `levels` block `b` runs.
    fn slot(b: u64) -> usize {
        [0, 1, 1, 0, 0, 1, 1, 0][(b % 8) as usize]
    }

    /// The level of the next step.
    fn level_now(&self) -> SimdLevel {
        self.levels[Self::slot(self.steps / Self::BLOCK_STEPS)]
    }

    /// Counts a step of `seconds` at [`SimdTrial::level_now`]; the chosen level once the
    /// trial is complete.
    fn stepped(&mut self, seconds: f64) -> Option<SimdLevel> {
        self.spent[Self::slot(self.steps / Self::BLOCK_STEPS)] += seconds;
        self.steps += 1;
        (self.steps == Self::BLOCKS * Self::BLOCK_STEPS).then(|| {
            if self.spent[1] < (1.0 - Self::MARGIN) * self.spent[0] {
                self.levels[1]
            } else {
                self.levels[0]
            }
        })
    }
}

/// Accumulated wall time of the phases of the coupled step, seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PhaseTimes {
    /// Fluid collide–stream (with wall links).
    pub fluid: f64,
    /// Velocity interpolation and marker update (all RK4 stages).
    pub interpolate_move: f64,
    /// Volume correction.
    pub volume: f64,
    /// Membrane (+ wall repulsion) forces.
    pub membrane: f64,
    /// Clearing and spreading the forces.
    pub spread: f64,
    /// Inside/outside indicator and relaxation field (λ ≠ 1 only).
    pub indicator: f64,
    /// The part of the coupling phases above that ran beside the fluid sweep (split steps,
    /// [`CapsuleInTube::step`]): not on the step's critical path. `fluid` counts the sweeps'
    /// own wall time, so [`PhaseTimes::total`] is the wall time of the steps.
    pub hidden: f64,
    /// Steps taken as split steps.
    pub overlapped_steps: u64,
    /// One-thread steps taken in the split order without overlap (held planes first, the
    /// others with the uniform-force kernel; [`CapsuleInTube::step`]).
    pub held_first_steps: u64,
    /// The split steps' own phases, summed (held sweep, `after_held`, the concurrent phase
    /// and inside it the rest sweep and the coupling work: `OverlapTimes`), over the
    /// overlapped and the held-first steps. The node evaluation is `after_held` on one
    /// thread (held-first steps); with a pool it is part of the coupling work.
    pub split: capsim_lattice::OverlapTimes,
}

impl PhaseTimes {
    /// Wall time of the steps: all phases, less the coupling time hidden beside the sweep.
    pub fn total(&self) -> f64 {
        self.fluid
            + self.interpolate_move
            + self.volume
            + self.membrane
            + self.spread
            + self.indicator
            - self.hidden
    }
}

/// Phases 2–5 of the step order (module docs), after the fluid step: interpolate and move
/// the markers, correct the volume, compute the membrane (+ wall) forces, spread them into
/// the fluid's force field for the next fluid step. `uniform_force` is the body force at the
/// new time (it enters the velocity moment). Returns the centroid of the markers after the
/// step, the one the volume correction's recentring restores (Δx; the centroid of the new
/// positions up to round-off, `Membrane::correct_volume_recentred`).
#[allow(clippy::too_many_arguments)]
pub fn couple_after_fluid_step<T: Real>(
    state: &mut CoupledState<'_>,
    fluid: &mut Fluid<T>,
    membrane: &Membrane,
    geom: &Geometry,
    ibm: &IbmParams,
    integrator: Integrator,
    uniform_force: [f64; 3],
    repulsion: Option<&WallRepulsion>,
    times: &mut PhaseTimes,
) -> Result<Vec3, CapsuleError> {
    // The interpolation runs in parallel only on a worker of the fluid's own pool; with one
    // thread the fluid has no pool and everything runs on the calling thread.
    let pool = fluid
        .thread_pool()
        .filter(|_| rayon::current_thread_index().is_none());
    let mut run = move || {
        couple_on_this_thread(
            state,
            fluid,
            membrane,
            geom,
            ibm,
            integrator,
            uniform_force,
            repulsion,
            times,
        )
    };
    match pool {
        Some(pool) => pool.install(run),
        None => run(),
    }
}

/// The fluid velocity as the coupling reads it, on the whole tube: the velocity of the
/// step's collision where the fluid stores it ([`MarkerVelocity::Collision`]), else the
/// moments of the new populations ([`MarkerVelocity::PostStream`]); on a half domain
/// (`Symmetry::MirrorY`) its mirror image below the plane.
///
/// `force_field` is the fluid's per-node force field, passed apart because a split step lends
/// it out of the fluid during its concurrent phase ([`Overlap::concurrent`]).
fn whole_tube_velocity<'a, T: Real>(
    fluid: &'a Fluid<T>,
    uniform_force: [f64; 3],
    force_field: Option<&'a [Vec<T>; 3]>,
) -> MirrorVelocity<'a, CouplingVelocity<'a, T>> {
    let inner = match CollisionVelocity::new(fluid) {
        Some(c) => CouplingVelocity::Collision(c),
        None => CouplingVelocity::PostStream(FluidVelocity {
            fluid,
            uniform_force,
            force_field,
        }),
    };
    MirrorVelocity {
        inner,
        geom: fluid.geometry(),
    }
}

/// The two fluid velocities of [`MarkerVelocity`] as one velocity source.
enum CouplingVelocity<'a, T: Real> {
    Collision(CollisionVelocity<'a, T>),
    PostStream(FluidVelocity<'a, T>),
}

impl<T: Real> CouplingVelocity<'_, T> {
    /// `Err` if the collision velocity was read where the step did not store it.
    fn check(&self) -> Result<(), IbmError> {
        match self {
            Self::Collision(c) => c.check(),
            Self::PostStream(_) => Ok(()),
        }
    }
}

/// Before a step: the box where the sweep stores the collision velocity, the kernel
/// support of the markers `positions` (the whole mesh, in the whole tube's coordinates)
/// plus one node on each side (the stages of RK4 move less than 0.1 Δx from X^n). The
/// support is what the interpolation reads; a read outside the box is an error
/// ([`CollisionVelocity::check`]), never a stale value. No-op for the post-stream velocity.
pub fn set_velocity_box<T: Real>(
    fluid: &mut Fluid<T>,
    kernel: capsim_ibm::Kernel,
    geom: &Geometry,
    positions: &[Vec3],
) {
    if fluid.collision_velocity().is_none() {
        return;
    }
    let sizes = [geom.nx, geom.ny];
    let b = [0, 1].map(|a| match support_range(kernel, geom, positions, a) {
        Some((first, count)) if first >= 1 && first + count < sizes[a] => (first - 1, count + 2),
        _ => (0, sizes[a]),
    });
    fluid.set_collision_velocity_box(Some(b));
}

impl<T: Real> VelocitySource for CouplingVelocity<'_, T> {
    fn velocity(&self, n: usize) -> [f64; 3] {
        match self {
            Self::Collision(c) => VelocitySource::velocity(c, n),
            Self::PostStream(p) => VelocitySource::velocity(p, n),
        }
    }

    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        match self {
            Self::Collision(c) => VelocitySource::velocity_runs(c, runs, out),
            Self::PostStream(p) => VelocitySource::velocity_runs(p, runs, out),
        }
    }

    fn sync_source(&self) -> Option<&dyn SyncVelocity> {
        Some(self)
    }
}

impl<T: Real> SyncVelocity for CouplingVelocity<'_, T> {
    fn velocity(&self, n: usize) -> [f64; 3] {
        VelocitySource::velocity(self, n)
    }

    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        VelocitySource::velocity_runs(self, runs, out)
    }
}

/// [`couple_after_fluid_step`] on the current thread (or the current rayon pool).
#[allow(clippy::too_many_arguments)]
fn couple_on_this_thread<T: Real>(
    state: &mut CoupledState<'_>,
    fluid: &mut Fluid<T>,
    membrane: &Membrane,
    geom: &Geometry,
    ibm: &IbmParams,
    integrator: Integrator,
    uniform_force: [f64; 3],
    repulsion: Option<&WallRepulsion>,
    times: &mut PhaseTimes,
) -> Result<Vec3, CapsuleError> {
    let t0 = std::time::Instant::now();
    let source = whole_tube_velocity(&*fluid, uniform_force, fluid.force_field());
    let (positions, scratch) = state.moving(true);
    advect_markers(positions, scratch, &source, geom, ibm, 1.0, integrator)?;
    source.inner.check()?;
    state.moved();
    times.interpolate_move += t0.elapsed().as_secs_f64();
    let field = fluid
        .force_field_mut()
        .expect("force field enabled by the scene");
    forces_and_spread(state, field, membrane, geom, ibm, repulsion, times)
}

/// The relative volume error the coupled step's volume correction leaves at most
/// (`Membrane::correct_volume_recentred_linear`: one linear step, the exact correction where
/// that misses). Issue 3 asks for 1e-5; the exact correction alone gives round-off (1e-14)
/// at one more pass over the triangles per step. Measured (session 22, docs/accuracy.md):
/// the default scene's volume error at most 9.3e-10 (3.6e-9 with the linear step alone),
/// T* 9.43873427 against 9.43873422, the volume phase at d0 = 32 0.06–0.07 ms against 0.10.
pub const VOLUME_TOLERANCE: f64 = 1e-9;

/// Phases 3–5 (volume correction, membrane forces, spreading) after the markers moved.
/// Returns the centroid the volume correction restores (see [`couple_after_fluid_step`]).
fn forces_and_spread<T: Real>(
    state: &mut CoupledState<'_>,
    field: &mut [Vec<T>; 3],
    membrane: &Membrane,
    geom: &Geometry,
    ibm: &IbmParams,
    repulsion: Option<&WallRepulsion>,
    times: &mut PhaseTimes,
) -> Result<Vec3, CapsuleError> {
    let t1 = std::time::Instant::now();
    let centroid = membrane.correct_volume_recentred_linear(
        state.positions,
        state.workspace,
        VOLUME_TOLERANCE,
    )?;
    let t2 = std::time::Instant::now();
    // A half domain spreads the moving markers' forces only: the elements touching them.
    match state.mirror.as_deref().and_then(|m| m.elements.as_ref()) {
        Some(subset) => membrane.forces_on(state.forces, state.positions, subset)?,
        None => membrane.forces(state.forces, state.positions)?,
    };
    if let Some(r) = repulsion {
        r.add(state.forces, state.positions);
    }
    let t3 = std::time::Instant::now();
    match state.mirror.as_deref_mut() {
        Some(m) => m.spread(field, state.forces, state.positions, geom, ibm)?,
        None => {
            clear_spread(field, state.scratch);
            spread(
                field,
                state.scratch,
                state.forces,
                state.positions,
                geom,
                ibm,
            )?;
        }
    }
    let t4 = std::time::Instant::now();
    times.volume += (t2 - t1).as_secs_f64();
    times.membrane += (t3 - t2).as_secs_f64();
    times.spread += (t4 - t3).as_secs_f64();
    Ok(centroid)
}

/// The coupling of one split step (`Fluid::step_overlapped`): the node velocities of the
/// capsule's support are evaluated ([`prepare_advection`]), the markers move, the membrane
/// forces are computed and spread ([`advect_prepared`], [`forces_and_spread`]) while the
/// other planes are swept. The same operations as [`couple_after_fluid_step`] on the same
/// values, so the run is bit-identical to the plain step.
///
/// Where the node evaluation runs (`evaluate_beside`): with a thread pool, in the concurrent
/// phase, on the coupling's thread (its planes are rayon tasks; the other threads sweep as
/// a team that claims chunks outside rayon's scheduler, so they take such tasks only before
/// or after their part of the sweep, and the coupling's thread joins the sweep once its
/// work is done; the values are the same either way). Where the coupling is the step's
/// critical path (`Fluid::split_help`, measured every step: a small capsule in a long tube),
/// it runs in `after_held` instead, where the other members run its plane tasks before they
/// sweep (session 21). Its nodes, the interior of the held
/// planes, are final after the held sweep and nothing writes them meanwhile. Until session
/// 18 the split step had a phase between the two sweeps in which both threads waited for
/// an evaluation there (0.33–0.35 ms of a 3.71–3.84 ms step at d0 = 32, session 12's code);
/// beside the sweep it costs the sweep only the bandwidth one thread leaves unused
/// (docs/performance.md, session 13). With one thread the phases run in sequence and the
/// evaluation stays right after the held sweep, whose planes are then still in cache
/// (session 8). `CAPSIM_NODE_EVAL=held` runs it in `after_held` on any thread count, for
/// comparisons: since session 19 the other threads already sweep the other planes then,
/// so it only moves the evaluation before the rest of the work.
struct SplitCoupling<'a, 'b> {
    state: CoupledState<'b>,
    membrane: &'a Membrane,
    geom: &'a Geometry,
    ibm: &'a IbmParams,
    integrator: Integrator,
    uniform_force: [f64; 3],
    repulsion: Option<&'a WallRepulsion>,
    times: PhaseTimes,
    /// The centroid after the step (see [`couple_after_fluid_step`]) once the work is done.
    result: Result<Vec3, CapsuleError>,
    evaluate_beside: bool,
    /// The evaluation ran in `after_held` this step.
    evaluated: bool,
    /// The positions before the markers move (the per-step speed check), copied in the
    /// concurrent phase.
    previous: &'a mut Vec<Vec3>,
    /// The step's bookkeeping, computed in the concurrent phase once the markers are final.
    track: Option<StepTrack>,
}

impl SplitCoupling<'_, '_> {
    /// Phase 2a: the node velocities of the support into the scratch's cache.
    fn evaluate<T: Real>(&mut self, fluid: &Fluid<T>, force_field: Option<&[Vec<T>; 3]>) {
        let t0 = std::time::Instant::now();
        let source = whole_tube_velocity(fluid, self.uniform_force, force_field);
        let (positions, scratch) = self.state.moving(true);
        let prepared = prepare_advection(positions, scratch, &source, self.geom, self.ibm);
        if let Err(e) = prepared.and_then(|_| source.inner.check()) {
            self.result = Err(e.into());
        }
        self.times.interpolate_move += t0.elapsed().as_secs_f64();
    }
}

impl<T: Real> Overlap<T> for SplitCoupling<'_, '_> {
    fn after_held(&mut self, fluid: &Fluid<T>, field: Option<&[Vec<T>; 3]>) {
        // Where the other members help first (the coupling is the critical path), the
        // evaluation's plane tasks run on every member before they sweep.
        self.evaluated = !self.evaluate_beside || fluid.split_help();
        if self.evaluated {
            self.evaluate(fluid, field);
        }
    }

    fn concurrent(&mut self, fluid: &Fluid<T>, field: Option<&mut [Vec<T>; 3]>) {
        if !self.evaluated && self.result.is_ok() {
            self.evaluate(fluid, field.as_deref());
        }
        if self.result.is_err() {
            return;
        }
        let t0 = std::time::Instant::now();
        self.previous.clear();
        self.previous.extend_from_slice(self.state.positions);
        // The moving markers as `evaluate` gathered them (nothing moved since).
        let (positions, scratch) = self.state.moving(false);
        let moved = advect_prepared(
            positions,
            scratch,
            self.geom,
            self.ibm,
            1.0,
            self.integrator,
        );
        self.state.moved();
        self.times.interpolate_move += t0.elapsed().as_secs_f64();
        self.result = match (moved, field) {
            (Err(e), _) => Err(e.into()),
            (Ok(_), None) => Err(CapsuleError::OutOfRange {
                name: "force field",
                value: 0.0,
                allowed: "enabled (a capsule scene always has one)",
            }),
            (Ok(_), Some(field)) => forces_and_spread(
                &mut self.state,
                field,
                self.membrane,
                self.geom,
                self.ibm,
                self.repulsion,
                &mut self.times,
            ),
        };
        if let Ok(centroid) = self.result {
            self.track = Some(StepTrack::of(
                self.previous,
                self.state.positions,
                centroid,
                Some((self.ibm.kernel, self.geom)),
            ));
        }
    }
}

/// The held planes of a split step for a kernel support `(first, count)` of `nz` planes:
/// the support plus one plane on each side (a node's populations come from at most one
/// plane away), wrapped into `0..nz`.
fn held_span((first, count): (usize, usize), nz: usize) -> PlaneSpan {
    PlaneSpan {
        start: (first + nz - 1) % nz,
        len: count + 2,
    }
}

/// What a step's bookkeeping needs from the final marker positions X^{n+1}: the largest
/// marker displacement over the step beyond the divergence limit (the speed check) and the
/// centroid (the migration tracking), and the next step's held planes. A split step computes
/// it on the coupling's thread beside the sweep, where it costs the step a fraction of its
/// time (0.35–0.55, docs/performance.md, session 14) instead of all of it; the values are the
/// same either way.
#[derive(Debug, Clone, Copy)]
struct StepTrack {
    /// Largest |X^{n+1} − X^n| above [`capsim_lattice::fluid::DIVERGENCE_SPEED`] (Δx; 0 if
    /// none, NaN if a displacement is not finite).
    worst_jump: f64,
    /// The centroid of X^{n+1} (Δx): the one the volume correction restores, which is
    /// [`Membrane::centroid`] of X^{n+1} up to round-off (session 17; until then a pass of
    /// its own over the triangles).
    centroid: Vec3,
    /// [`support_planes`] of X^{n+1}, the next step's held planes; `None` when not asked
    /// for (a step that does not split).
    support: Option<Option<(usize, usize)>>,
}

impl StepTrack {
    fn of(
        previous: &[Vec3],
        positions: &[Vec3],
        centroid: Vec3,
        support: Option<(capsim_ibm::Kernel, &Geometry)>,
    ) -> StepTrack {
        StepTrack {
            worst_jump: worst_marker_jump(positions, previous),
            centroid,
            support: support.map(|(kernel, geom)| support_planes(kernel, geom, positions)),
        }
    }
}

/// The largest marker displacement from `previous` to `positions` above the lattice
/// divergence speed (a node that jumps more than 0.3 Δx in one step is an explicit-coupling
/// blow-up): 0 if none, NaN if a displacement is not finite.
fn worst_marker_jump(positions: &[Vec3], previous: &[Vec3]) -> f64 {
    let limit = capsim_lattice::fluid::DIVERGENCE_SPEED;
    let mut worst = 0.0f64;
    for (p, q) in positions.iter().zip(previous) {
        let d = *p - *q;
        let d2 = d.x * d.x + d.y * d.y + d.z * d.z;
        if d2.is_nan() {
            return f64::NAN;
        }
        if d2 > limit * limit {
            worst = worst.max(d2.sqrt());
        }
    }
    worst
}

/// Whether a split step with a thread pool evaluates the node velocities beside the sweep
/// ([`SplitCoupling`]; default yes, `CAPSIM_NODE_EVAL=held` in `after_held`). Read once.
fn evaluate_beside_sweep() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("CAPSIM_NODE_EVAL").map_or(true, |v| v != "held"))
}

/// Whether capsule runs split the step to overlap the coupling with the fluid sweep
/// (default yes; `CAPSIM_OVERLAP=0` switches it off, for comparisons). Read once.
fn overlap_enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("CAPSIM_OVERLAP").map_or(true, |v| v != "0"))
}

/// Largest membrane stiffness number S = (1 + 2C) u a0 / (4 R Ca h) accepted for the
/// explicit coupling. Measured this session at resolution 12, RK4, Skalak C = 100, u = 0.02,
/// with the coarse tube scene: stable at S = 3.0 (Ca = 0.15), blow-up at S = 4.4 (Ca = 0.1)
/// and S = 8.9 (Ca = 0.05). The bound keeps a third below the last stable value.
pub const STIFFNESS_LIMIT: f64 = 2.0;

/// Largest membrane–lattice stiffness ratio M ([`lattice_stiffness_ratio`]) accepted with the
/// default marker velocity ([`MarkerVelocity::PostStream`]) at τ ≥ [`LATTICE_STIFFNESS_TAU`];
/// below that τ the limit is M ≤ 15 · 18.5/τ ([`MarkerVelocity::lattice_stiffness_limit`]).
/// Measured in session 11 in steady flow (C = 100, r0/R = 0.45, resolutions 12–32,
/// Ca 0.15–1.2, up to 8000 steps; `examples/stability`, docs/hard-cases.md, "The membrane
/// against the lattice fluid"): at τ ≥ 18.5 every run with M ≤ 15 was stable and every run
/// with M ≥ 20.4 blew up (within 26–654 steps, whatever the resolution); at τ = 9.5 and 12.5
/// runs with M = 26.7 and 20 were stable. The bound is the largest stable M, a quarter below
/// the first blow-up; it lets the default u = 0.02 run at every resolution (M = 13.3 from
/// resolution 38, where the mesh is refined once more). A pulsation is not in it: pulsatile
/// runs blew up at a forcing peak from M (1 + A) = 13 ([`PULSATILE_STIFFNESS_WARNING`]).
pub const LATTICE_STIFFNESS_LIMIT: f64 = 15.0;

/// The relaxation time from which [`LATTICE_STIFFNESS_LIMIT`] applies unscaled.
pub const LATTICE_STIFFNESS_TAU: f64 = 18.5;

/// The M limit of [`MarkerVelocity::Collision`], whose velocity is one step older: in the
/// same runs every one with M ≤ 3.8 was stable (and the full migrations of docs/accuracy.md
/// at M = 3.3); above that the results are mixed: blow-ups from M = 4.3 (after 2630 steps
/// at resolution 32, τ = 19.7) and at M = 6.7 and 7.5 already at τ = 12.5 and 9.5, stable
/// runs at 5.2 and 7.5 for the steps shown. No τ scaling.
pub const LATTICE_STIFFNESS_LIMIT_COLLISION: f64 = 3.5;

/// M (1 + A) above which a pulsatile run is warned at its start
/// ([`CapsuleInTube::stability_warning`]), and which the automatic lattice velocity keeps
/// to when A > 0. Measured in session 12 with the post-stream velocity (Ca = 1.2, C = 100,
/// r0/R = 0.45; `examples/stability -- pulsatile`, docs/hard-cases.md): at f* = 0.5 runs
/// blew up at the first or second forcing peak from M (1 + A) = 13.0 (A = 0.5 and 2, and
/// 15.0 at A = 1), and every run up to 11.3 ran, but so did 13.2 (resolution 12, A = 2),
/// 13.4 (resolution 32, A = 1) and one at 18.1 (A = 0.5); at f* = 0.05, resolution 12
/// blew up at 13.1 and resolution 16 ran at 18.2; at f* = 5 (the flow hardly follows the
/// forcing) 22.8 ran. No threshold separates the two, so this is a warning, not a refusal:
/// below 12 every pulsatile run of the two maps ran.
pub const PULSATILE_STIFFNESS_WARNING: f64 = 12.0;

/// [`PULSATILE_STIFFNESS_WARNING`] for [`MarkerVelocity::Collision`], whose velocity is a
/// step older. Measured in session 12 at f* = 0.5 (Ca = 1.2, u = 0.02; the same map): at
/// resolution 16 runs blew up at the first forcing peak at M (1 + A) = 7.5, 8.3, 10.0 and
/// 13.3 (A = 1.25 to 3), at resolution 12 at 10.0; 6.6 (resolution 16, A = 1, session 11)
/// and 8.3 (resolution 12, A = 1.5) ran. The level lies between the stable 6.6 and the
/// first blow-up: a collision run inside its steady limit M ≤ 3.5 at A ≤ 1 is not warned.
pub const PULSATILE_STIFFNESS_WARNING_COLLISION: f64 = 7.0;

/// Membrane–lattice stiffness ratio M = K_s/(ρ c_s² h) = (1 + 2C) Gs/(ρ c_s² h) in lattice
/// units, with K_s = (1 + 2C) Gs the Skalak membrane's area-dilation modulus, h the mean mesh
/// edge and ρ c_s² = 1/3 the lattice fluid's elastic modulus on time scales shorter than its
/// stress relaxation: the lattice Boltzmann fluid relaxes its stress over τ − 1/2 steps, so
/// faster than that it responds like a Maxwell fluid of modulus ρ c_s² (µ = ρ c_s² (τ − 1/2)).
/// The explicit coupling's fastest membrane modes are such: when M is large they are not
/// damped by the fluid and grow. In tube units
/// M = S (τ − 1/2) = (3/2) (1 + 2C) u² a0 / (Ca Re h): it grows as u², independent of
/// the confinement (S is [`stiffness_number`]).
pub fn lattice_stiffness_ratio(
    skalak_c: f64,
    capillary: f64,
    reynolds: f64,
    u: f64,
    a0: f64,
    h: f64,
) -> f64 {
    1.5 * (1.0 + 2.0 * skalak_c) * u * u * a0 / (capillary * reynolds * h)
}

impl MarkerVelocity {
    /// The largest [`lattice_stiffness_ratio`] accepted with this marker velocity at
    /// relaxation time `tau`: 15 · max(1, 18.5/τ) for the post-stream velocity (the lattice
    /// fluid damps the membrane's fast modes within fewer steps at small τ), 3.5 for the
    /// collision velocity.
    pub fn lattice_stiffness_limit(self, tau: f64) -> f64 {
        match self {
            MarkerVelocity::PostStream => {
                LATTICE_STIFFNESS_LIMIT * (LATTICE_STIFFNESS_TAU / tau).max(1.0)
            }
            MarkerVelocity::Collision => LATTICE_STIFFNESS_LIMIT_COLLISION,
        }
    }

    /// The M (1 + A) above which a pulsatile run with this marker velocity is warned, and
    /// which the automatic lattice velocity keeps to: [`PULSATILE_STIFFNESS_WARNING`] (12)
    /// or [`PULSATILE_STIFFNESS_WARNING_COLLISION`] (7).
    pub fn pulsatile_stiffness_warning(self) -> f64 {
        match self {
            MarkerVelocity::PostStream => PULSATILE_STIFFNESS_WARNING,
            MarkerVelocity::Collision => PULSATILE_STIFFNESS_WARNING_COLLISION,
        }
    }

    /// The steady limit in words, for the automatic choice and the refusal.
    fn lattice_stiffness_rule(self) -> &'static str {
        match self {
            MarkerVelocity::PostStream => "membrane–lattice stiffness M ≤ 15 max(1, 18.5/τ)",
            MarkerVelocity::Collision => "membrane–lattice stiffness M ≤ 3.5 (collision)",
        }
    }

    /// The pulsatile level in words, for the automatic choice.
    fn pulsatile_rule(self) -> &'static str {
        match self {
            MarkerVelocity::PostStream => "pulsation peak: M (1 + A) ≤ 12",
            MarkerVelocity::Collision => "pulsation peak: M (1 + A) ≤ 7 (collision)",
        }
    }

    /// Where the pulsatile maps' runs with this marker velocity began to blow up, and up to
    /// where they all ran (M (1 + A); docs/hard-cases.md), for the messages.
    fn pulsatile_evidence(self) -> &'static str {
        match self {
            MarkerVelocity::PostStream => "from M (1 + A) = 13, and every one up to 11.3 ran",
            MarkerVelocity::Collision => {
                "from M (1 + A) = 7.5 with the collision marker velocity, and one at 6.6 ran"
            }
        }
    }
}

/// Largest kinetic lag ωτ = 2π f τ accepted by the automatic choice (≈ 1 % amplitude error of
/// the pulsation, docs/fluid.md).
pub const KINETIC_LAG_LIMIT: f64 = 0.05;

/// Membrane stiffness number S = Ks/(ν h) per step = (1 + 2C) γ̇m a0 /(Ca h)
/// = (1 + 2C) u a0 / (4 R Ca h), with h the mean mesh edge (Δx). The explicit marker update
/// is unstable when S exceeds a constant of order a few ([`STIFFNESS_LIMIT`]).
pub fn stiffness_number(
    skalak_c: f64,
    capillary: f64,
    u: f64,
    a0: f64,
    radius: f64,
    h: f64,
) -> f64 {
    (1.0 + 2.0 * skalak_c) * u * a0 / (4.0 * radius * capillary * h)
}

/// The lattice velocity chosen for a scene, with every limit and the one that binds.
#[derive(Debug, Clone, Serialize)]
pub struct VelocityChoice {
    /// The chosen u (Δx/Δt).
    pub lattice_velocity: f64,
    /// Name of the binding limit.
    pub limited_by: &'static str,
    /// Each limit as the largest u it allows: (name, u_max).
    pub limits: Vec<(&'static str, f64)>,
}

/// Choose u from Mach (u (1 + A) ≤ 0.1), accuracy (u ≤ 0.02, the default),
/// kinetic lag (ωτ ≈ 3π f* u²/Re ≤ [`KINETIC_LAG_LIMIT`]), membrane stiffness
/// (S ≤ [`STIFFNESS_LIMIT`]), the membrane–lattice stiffness ratio
/// (M ≤ [`MarkerVelocity::lattice_stiffness_limit`]) and, for a pulsation,
/// M (1 + A) ≤ [`MarkerVelocity::pulsatile_stiffness_warning`].
pub fn choose_lattice_velocity(params: &CapsuleParams) -> Result<VelocityChoice, CapsuleError> {
    let a0 = params.resolution / 2.0;
    let radius = a0 / params.confinement;
    let level = if params.mesh_level == 0 {
        suggest_level(params.resolution)?
    } else {
        params.mesh_level
    };
    let mesh = capsim_membrane::Mesh::icosphere(level, a0)?;
    let h = mesh.edge_stats(&mesh.reference).mean;
    let mut limits = vec![
        ("accuracy (default u = 0.02)", 0.02),
        (
            "Mach: u (1 + A) ≤ 0.1",
            capsim_units::MACH_LIMIT_U / (1.0 + params.amplitude),
        ),
        (
            "membrane stiffness S ≤ 2",
            STIFFNESS_LIMIT
                / stiffness_number(params.skalak_c, params.capillary, 1.0, a0, radius, h),
        ),
        (
            params.marker_velocity.lattice_stiffness_rule(),
            lattice_stiffness_bound(params, a0, radius, h),
        ),
    ];
    if params.amplitude > 0.0 {
        // M grows as u²: the u at which M (1 + A) reaches the warning level.
        let m1 = lattice_stiffness_ratio(
            params.skalak_c,
            params.capillary,
            params.reynolds,
            1.0,
            a0,
            h,
        );
        limits.push((
            params.marker_velocity.pulsatile_rule(),
            (params.marker_velocity.pulsatile_stiffness_warning()
                / (m1 * (1.0 + params.amplitude)))
                .sqrt(),
        ));
    }
    if params.amplitude > 0.0 && params.frequency > 0.0 {
        let lag = (KINETIC_LAG_LIMIT * params.reynolds
            / (3.0 * std::f64::consts::PI * params.frequency))
            .sqrt();
        limits.push(("kinetic lag ωτ ≤ 0.05", lag));
    }
    let (limited_by, u) = limits
        .iter()
        .copied()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("limits");
    Ok(VelocityChoice {
        lattice_velocity: u,
        limited_by,
        limits,
    })
}

/// The largest u with M(u) ≤ the limit at τ(u) (M grows as u², the limit does not grow with
/// u): bisection over (0, 1], to 1e-12 relative.
fn lattice_stiffness_bound(params: &CapsuleParams, a0: f64, radius: f64, h: f64) -> f64 {
    // τ(u) is linear in u (the tube's ν = 2 u R / Re).
    let tau = |u: f64| {
        capsim_units::tau_from_nu(capsim_units::tube_viscosity(u, radius, params.reynolds))
    };
    let excess = |u: f64| {
        lattice_stiffness_ratio(params.skalak_c, params.capillary, params.reynolds, u, a0, h)
            - params.marker_velocity.lattice_stiffness_limit(tau(u))
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    if excess(hi) <= 0.0 {
        return hi;
    }
    // 1e-12 relative after about 40 halvings; the cap only guards degenerate inputs.
    for _ in 0..200 {
        if hi - lo <= 1e-12 * hi {
            break;
        }
        let mid = 0.5 * (lo + hi);
        if excess(mid) <= 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Everything that can stop a coupled run, with what happened and what to change.
#[derive(Debug, Error)]
pub enum CapsuleError {
    /// Bad unit-level settings.
    #[error(transparent)]
    Units(#[from] UnitsError),
    /// Fluid setup error or fluid divergence.
    #[error(transparent)]
    Fluid(#[from] FluidError),
    /// Membrane error (bad parameter, inverted triangle, non-finite positions).
    #[error("membrane: {0}")]
    Membrane(#[from] MembraneError),
    /// Immersed-boundary error.
    #[error("immersed boundary: {0}")]
    Ibm(#[from] IbmError),
    /// Geometry error.
    #[error(transparent)]
    Geometry(#[from] capsim_lattice::GeometryError),
    /// A parameter out of range.
    #[error("{name} = {value} is out of range: allowed {allowed}")]
    OutOfRange {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// Allowed range.
        allowed: &'static str,
    },
    /// A combination of parameters beyond a measured stability limit of the explicit
    /// coupling (refused before any step).
    #[error("{what}: {advice}")]
    StabilityLimit {
        /// The number, its value and its limit.
        what: String,
        /// What to change.
        advice: &'static str,
    },
    /// A saved state that does not belong to this scene.
    #[error("cannot restore the saved state: {what}")]
    StateMismatch {
        /// What differs.
        what: String,
    },
    /// The coupled solution diverged.
    #[error("capsule run diverged at step {step} (γ̇m t = {gamma_t:.4}): {what}. {advice}")]
    Diverged {
        /// Step.
        step: u64,
        /// Dimensionless time.
        gamma_t: f64,
        /// What was seen.
        what: String,
        /// What to change.
        advice: &'static str,
    },
}

/// Parameters of the capsule-in-tube scene (dimensionless unless stated). Defaults: the
/// paper's values (Takeishi & Rosti) at a coarse resolution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CapsuleParams {
    /// Lattice nodes per capsule diameter (paper: 32).
    pub resolution: f64,
    /// a0/R (paper 0.4).
    pub confinement: f64,
    /// Periodic length L/a0 (paper 10).
    pub length_over_a0: f64,
    /// Re = ρ D Vmax/µ0 (paper 0.2).
    pub reynolds: f64,
    /// Ca = µ0 γ̇m a0/Gs (paper 1.2).
    pub capillary: f64,
    /// Viscosity ratio λ = µ1/µ0 (paper 1).
    pub viscosity_ratio: f64,
    /// Skalak C (paper 100).
    pub skalak_c: f64,
    /// Bending modulus k_c/(a0² Gs) (paper 5e-19 J → 7.8e-3).
    pub bending: f64,
    /// Initial radial position r0/R (paper 0.55).
    pub r0_over_r: f64,
    /// Pulsation amplitude A = ∇p_amp/∇p0.
    pub amplitude: f64,
    /// Pulsation frequency f* = f/γ̇m.
    pub frequency: f64,
    /// Lattice velocity u = Vmax (Δx/Δt).
    pub lattice_velocity: f64,
    /// Icosphere level (0 = from the resolution: mean edge ≈ 1 Δx; 4 = 5120 faces).
    pub mesh_level: u32,
    /// Migration threshold on r/R (default 0.024 = 6 % of the capsule radius at a0/R = 0.4).
    pub migration_threshold: f64,
    /// Marker integrator.
    pub integrator: Integrator,
    /// Immersed-boundary delta kernel (default Peskin 4-point, the paper's).
    pub kernel: Kernel,
    /// Steps between indicator updates when λ ≠ 1 (default 10: at λ = 10, resolution 12,
    /// interval 10 changes r/R by at most 4.9e-4 and D12 by 1.2e-3 over γ̇m t = 1 against
    /// updating every step, and cuts the indicator's share of the step from 6.5 % to 0.8 %;
    /// interval 50 gives 2.5e-3 and 6.8e-3).
    pub indicator_interval: u32,
    /// Steps between divergence checks.
    pub check_interval: u32,
    /// Threads.
    pub threads: usize,
    /// Range d_c (Δx) of the wall repulsion on membrane nodes (0 = off).
    pub wall_repulsion_range: f64,
    /// Strength k_w of the wall repulsion, in units of Gs·Δx.
    pub wall_repulsion_strength: f64,
    /// Lattice collision operator (default TRT, Λ = 3/16). Λ moves T* at resolution 12 by
    /// as much as the resolution does (docs/accuracy.md, "The TRT magic parameter").
    pub collision: Collision,
    /// Wall rule of the tube (default: force-corrected linear interpolated bounce-back).
    pub wall: WallRule,
    /// How the interpolation treats kernel support beyond the wall (default: solid nodes
    /// carry the wall velocity; `Image`: the mirrored fluid velocity, which makes the
    /// interpolated velocity vanish at the wall: docs/coupling.md).
    pub wall_interpolation: WallTreatment,
    /// Solve the fluid on half the tube, using the scene's mirror symmetry ([`Symmetry`];
    /// default `Auto`: the half wherever the tube axis lies on a lattice row).
    pub symmetry: Symmetry,
    /// Which fluid velocity moves the markers ([`MarkerVelocity`]; default `PostStream`).
    pub marker_velocity: MarkerVelocity,
}

/// Which fluid velocity the markers move with (interpolated at X^n, lattice units).
///
/// Both are first-order consistent with the explicit IB–LBM step and differ by one
/// lattice step in the time the fluid velocity is taken at. docs/accuracy.md ("Which
/// velocity moves the markers") has the measured difference: none in the shear validation
/// (D12 equal to 6 digits), but T* in the tube 6.8 % shorter with `Collision` at
/// resolution 12, u = 0.02 and 2.1 % at resolution 16, u = 0.01, for a step 3–6 % faster.
/// The capsule translates with the flow through the lattice, so the field at a node
/// changes from step to step and the two velocities are a lattice step apart in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MarkerVelocity {
    /// The velocity the step's collision used, u^n = (Σ c_i f_i^n + F^n/2)/ρ^n with F^n the
    /// force spread from X^n (Guo's forcing): the standard IB–LBM step (Krüger et al. 2011,
    /// Comput. Math. Appl. 61, 3485), in which the markers move with the velocity that the
    /// force acted on. The sweep stores it (`Fluid::enable_collision_velocity`), so the
    /// coupling reads three values per node instead of the moments of 19 populations.
    Collision,
    /// The velocity moment of the populations after the step, u^{n+1} with the same force
    /// F^n: 19 populations per node. The default, with which every result in docs/ was
    /// computed.
    #[default]
    PostStream,
}

/// Which part of the tube the lattice solves.
///
/// The scene is symmetric about the plane through the tube axis and the capsule's centre
/// (y = axis y): the capsule starts on the x axis, the icosphere is symmetric under y → −y,
/// and the flow is along z. The capsule does not leave that plane (y/R < 1e-9 in every
/// whole-tube run, docs/performance.md). `MirrorY` solves the lattice on the half y ≥ axis
/// (`Geometry::mirrored_y`): about half the fluid nodes and wall links, the same values
/// up to round-off (test `mirror_symmetry_gives_the_whole_tube_run`). The membrane, the
/// interpolation and the spreading still see the whole capsule and the whole tube; the
/// markers below the plane read the mirror image of the fluid there. It needs an integer
/// tube radius in lattice units (R = 1.25 × resolution at a0/R = 0.4: resolutions that are
/// multiples of 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Symmetry {
    /// `MirrorY` where the tube axis lies on a lattice row (an integer radius), else `None`.
    #[default]
    Auto,
    /// The whole tube.
    None,
    /// The half tube y ≥ axis with a mirror plane (an error where the axis lies between
    /// lattice rows).
    MirrorY,
}

impl Symmetry {
    /// Whether the lattice solves the mirrored half for a tube of `radius` Δx.
    pub fn mirrored(self, radius: f64) -> bool {
        match self {
            Symmetry::Auto => (radius - radius.round()).abs() < 1e-9,
            Symmetry::None => false,
            Symmetry::MirrorY => true,
        }
    }
}

impl Default for CapsuleParams {
    fn default() -> Self {
        Self {
            resolution: 12.0,
            confinement: 0.4,
            length_over_a0: 10.0,
            reynolds: 0.2,
            capillary: 1.2,
            viscosity_ratio: 1.0,
            skalak_c: 100.0,
            bending: 7.8e-3,
            r0_over_r: 0.55,
            amplitude: 0.0,
            frequency: 0.01,
            lattice_velocity: 0.02,
            mesh_level: 0,
            migration_threshold: 0.024,
            integrator: Integrator::Rk4Linear,
            kernel: Kernel::Peskin4,
            indicator_interval: 10,
            check_interval: 50,
            threads: 1,
            wall_repulsion_range: 1.0,
            wall_repulsion_strength: 10.0,
            collision: Collision::Trt { magic: 3.0 / 16.0 },
            wall: WallRule::Bouzidi,
            wall_interpolation: WallTreatment::WallVelocity,
            symmetry: Symmetry::Auto,
            marker_velocity: MarkerVelocity::PostStream,
        }
    }
}

/// One sample of the capsule's state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Observation {
    /// Dimensionless time γ̇m t.
    pub gamma_t: f64,
    /// Radial position of the centroid r/R.
    pub r_over_r: f64,
    /// Taylor deformation D12 = (a1 − a3)/(a1 + a3) of the inertia-equivalent ellipsoid.
    pub d12: f64,
    /// Centroid (x, y, z) relative to the tube axis, in units of R (z unwrapped).
    pub centroid_over_r: [f64; 3],
    /// (V − V0)/V0.
    pub volume_error: f64,
    /// (A − A0)/A0.
    pub area_error: f64,
    /// Membrane energy (elastic + bending) over Gs a0²: bounded in a healthy run, it grows
    /// without bound in a numerically unstable one.
    pub membrane_energy: f64,
}

/// A snapshot of the fluid on the lattice box, for output (`CapsuleInTube::fluid_fields`).
#[derive(Debug, Clone, PartialEq)]
pub struct FluidFields {
    /// Box size (nx, ny, nz) in nodes; index x + nx (y + ny z).
    pub dims: [usize; 3],
    /// 1 on fluid nodes, 0 on solid ones.
    pub fluid: Vec<u8>,
    /// ρ/ρ0 (1 on solid nodes).
    pub density: Vec<f32>,
    /// u/Vmax, with the half-force correction of the Guo scheme (0 on solid nodes).
    pub velocity: Vec<[f32; 3]>,
    /// Local viscosity µ/µ0 = 1 + (λ − 1) α from the indicator α; `None` when λ = 1 (no
    /// indicator is kept).
    pub viscosity: Option<Vec<f32>>,
}

/// The coupled simulation.
pub struct CapsuleInTube<T: Real> {
    params: CapsuleParams,
    units: TubeUnits,
    geom: Geometry,
    fluid: Fluid<T>,
    membrane: Membrane,
    positions: Vec<Vec3>,
    forces: Vec<Vec3>,
    workspace: Workspace,
    scratch: Scratch,
    /// The moving markers of a half domain (`Symmetry::MirrorY`).
    mirror: Option<MirrorMarkers>,
    ibm: IbmParams,
    indicator: Option<Indicator>,
    forcing: PulsatileForcing,
    axis: [f64; 2],
    volume0: f64,
    /// The membrane–lattice stiffness ratio M of the scene ([`lattice_stiffness_ratio`]).
    lattice_stiffness: f64,
    area0: f64,
    steps: u64,
    /// (γ̇m t, r/R) after the last step: the migration crossing is interpolated between steps.
    last: (f64, f64),
    migration_time: Option<f64>,
    /// Marker positions at the last indicator update (λ ≠ 1; empty otherwise): what a
    /// restored state rebuilds the indicator from.
    indicator_positions: Vec<Vec3>,
    /// Marker positions before the current step (the per-step speed check).
    previous: Vec<Vec3>,
    /// (steps, [`support_planes`] of the positions after that many steps), from the last
    /// step's bookkeeping; cleared when the positions are set otherwise.
    next_support: Option<(u64, Option<(usize, usize)>)>,
    times: PhaseTimes,
    /// Split steps with more than one thread ([`CapsuleInTube::step`]).
    overlap: bool,
    /// The first steps' timing of the two SIMD levels, while it runs ([`SimdTrial`]).
    simd_trial: Option<SimdTrial>,
}

/// The dynamic state of a [`CapsuleInTube`]: with the parameters it holds, everything a
/// restart needs (the FMU state and checkpoints). Restoring it continues bit-identically,
/// whatever the thread count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CapsuleState<T: Real> {
    /// The scene parameters (with the lattice velocity resolved).
    pub params: CapsuleParams,
    /// Fluid populations and force field.
    #[serde(bound = "")]
    pub fluid: FluidState<T>,
    /// Membrane markers (lattice units).
    pub positions: Vec<Vec3>,
    /// Markers at the last indicator update (empty when λ = 1).
    pub indicator_positions: Vec<Vec3>,
    /// Forcing (phase, amplitude and frequency now).
    pub forcing: PulsatileForcing,
    /// Lattice steps taken.
    pub steps: u64,
    /// (γ̇m t, r/R) after the last step.
    pub last: (f64, f64),
    /// Migration time, once crossed.
    pub migration_time: Option<f64>,
}

impl<T: Real> CapsuleInTube<T> {
    /// Build the scene: tube, capsule at r0 (sphere, at rest), fluid in steady Poiseuille
    /// flow of the mean force, phase 0.
    pub fn new(params: CapsuleParams) -> Result<Self, CapsuleError> {
        Self::build(params, true)
    }

    /// [`CapsuleInTube::new`] without the explicit coupling's two stability limits (the
    /// stiffness number S ≤ [`STIFFNESS_LIMIT`] and the membrane–lattice stiffness ratio
    /// M ≤ [`MarkerVelocity::lattice_stiffness_limit`]), for the stability studies that
    /// measure them (`examples/stability`). Every other parameter check stays, and so do the
    /// run's divergence checks: a run beyond the limits stops with their message when it
    /// blows up. A state saved from such a run restores only into an instance made here
    /// ([`CapsuleInTube::restore_state`]), not through [`CapsuleInTube::from_state`].
    pub fn new_beyond_stability_limits(params: CapsuleParams) -> Result<Self, CapsuleError> {
        Self::build(params, false)
    }

    fn build(mut params: CapsuleParams, stability_limits: bool) -> Result<Self, CapsuleError> {
        if params.lattice_velocity == 0.0 {
            params.lattice_velocity = choose_lattice_velocity(&params)?.lattice_velocity;
        }
        let range = |name, v: f64, lo: f64, hi: f64, allowed| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(CapsuleError::OutOfRange {
                    name,
                    value: v,
                    allowed,
                })
            }
        };
        range("capillary", params.capillary, 1e-4, 1e3, "[1e-4, 1e3]")?;
        range(
            "viscosity_ratio",
            params.viscosity_ratio,
            1e-2,
            100.0,
            "[0.01, 100]",
        )?;
        range("skalak_c", params.skalak_c, 0.0, 1e4, "[0, 1e4]")?;
        range("bending", params.bending, 0.0, 10.0, "[0, 10]")?;
        range("amplitude", params.amplitude, 0.0, 10.0, "[0, 10]")?;
        range("frequency", params.frequency, 0.0, 100.0, "[0, 100]")?;
        range(
            "length_over_a0",
            params.length_over_a0,
            2.0,
            100.0,
            "[2, 100]",
        )?;
        range(
            "migration_threshold",
            params.migration_threshold,
            1e-4,
            0.5,
            "[1e-4, 0.5]",
        )?;
        let units = TubeUnits::new(TubeUnitsInput {
            nodes_per_diameter: params.resolution,
            confinement: params.confinement,
            reynolds: params.reynolds,
            lattice_velocity: params.lattice_velocity,
        })?;
        let (a0, radius) = (units.a0, units.radius);
        // The capsule must start inside the tube (the paper's gap is 0.05 R: 0.75 Δx at
        // resolution 12). Markers that later leave the fluid stop the run (`check`).
        let r0 = params.r0_over_r * radius;
        if !(params.r0_over_r.is_finite() && params.r0_over_r >= 0.0 && r0 + a0 < radius) {
            return Err(CapsuleError::OutOfRange {
                name: "r0_over_R",
                value: params.r0_over_r,
                allowed: "[0, 1 − a0/R): the capsule must start inside the tube",
            });
        }
        let peak = params.lattice_velocity * (1.0 + params.amplitude);
        if peak > capsim_units::MACH_LIMIT_U {
            return Err(CapsuleError::OutOfRange {
                name: "lattice_velocity·(1 + amplitude)",
                value: peak,
                allowed: "≤ 0.1 (Mach limit of the peak velocity)",
            });
        }
        let nz = (params.length_over_a0 * a0).round() as usize;
        let geom = Geometry::tube(radius, [0.0, 0.0], nz)?;
        let axis = match geom.shape {
            Shape::Tube { axis, .. } => axis,
            Shape::Channel { .. } => unreachable!("tube geometry"),
        };
        // The lattice solves the whole tube or its mirrored half; the coupling always works
        // on the whole tube (`geom`).
        let mirrored = params.symmetry.mirrored(radius);
        let lattice_geom = if mirrored {
            geom.mirrored_y()?
        } else {
            geom.clone()
        };
        let mut fluid = Fluid::<T>::new(
            lattice_geom,
            FluidConfig {
                tau: units.tau,
                threads: params.threads.max(1),
                collision: params.collision,
                wall: params.wall,
                ..Default::default()
            },
        )?;
        let g0 = units.body_force;
        let nu = units.nu;
        // Steady Poiseuille start (momentum u − F/2 so that the velocity moment reads u).
        fluid.set_equilibrium(|x, y, _| {
            let r2 = (x as f64 - axis[0]).powi(2) + (y as f64 - axis[1]).powi(2);
            let u = g0 * (radius * radius - r2).max(0.0) / (4.0 * nu);
            [0.0, 0.0, u - 0.5 * g0]
        });
        fluid.enable_force_field();
        if params.marker_velocity == MarkerVelocity::Collision {
            fluid.enable_collision_velocity();
        }
        let gs = units.shear_modulus(params.capillary)?;
        let level = if params.mesh_level == 0 {
            suggest_level(params.resolution)?
        } else {
            params.mesh_level
        };
        let membrane = Membrane::icosphere(
            level,
            a0,
            MembraneParams {
                elastic: ElasticParams {
                    gs,
                    law: Law::Skalak { c: params.skalak_c },
                },
                bending: if params.bending > 0.0 {
                    BendingParams::from_kc(params.bending * gs * a0 * a0)
                } else {
                    BendingParams::NONE
                },
                volume_penalty: 0.0,
            },
        )?;
        let h = membrane.mesh.edge_stats(&membrane.mesh.reference).mean;
        let stiffness = stiffness_number(
            params.skalak_c,
            params.capillary,
            params.lattice_velocity,
            a0,
            radius,
            h,
        );
        if stability_limits && stiffness > STIFFNESS_LIMIT {
            return Err(CapsuleError::OutOfRange {
                name: "membrane stiffness number S = (1+2C) u a0/(4 R Ca h)",
                value: stiffness,
                allowed: "≤ 2 for the explicit coupling: lower lattice_velocity in proportion \
                          (or set it to 0 for the automatic choice), or raise Ca",
            });
        }
        let ratio = lattice_stiffness_ratio(
            params.skalak_c,
            params.capillary,
            params.reynolds,
            params.lattice_velocity,
            a0,
            h,
        );
        let ratio_limit = params.marker_velocity.lattice_stiffness_limit(units.tau);
        if stability_limits && ratio > ratio_limit {
            return Err(CapsuleError::StabilityLimit {
                what: format!(
                    "membrane–lattice stiffness M = (1+2C) Gs/(ρ c_s² h) = S (τ − 1/2) = \
                     {ratio:.2} is above its limit {ratio_limit:.2} at τ = {:.2} with \
                     marker_velocity = {}: {}",
                    units.tau,
                    match params.marker_velocity {
                        MarkerVelocity::PostStream => "post-stream",
                        MarkerVelocity::Collision => "collision",
                    },
                    params.marker_velocity.lattice_stiffness_rule()
                ),
                advice: match params.marker_velocity {
                    MarkerVelocity::PostStream => {
                        "the largest M measured stable at τ ≥ 18.5 is 15, and every run from \
                         20.4 blew up (docs/hard-cases.md): M grows as u², so lower \
                         lattice_velocity (0 = the automatic choice), or raise Ca"
                    }
                    MarkerVelocity::Collision => {
                        "the collision velocity is a step older and blows up from M = 4.3 \
                         (docs/hard-cases.md): use the default marker_velocity \"post-stream\", \
                         or lower lattice_velocity (0 = the automatic choice)"
                    }
                },
            });
        }
        let positions =
            membrane.initial_positions(Vec3::new(axis[0] + r0, axis[1], 0.5 * nz as f64));
        let n = positions.len();
        let ibm = IbmParams {
            kernel: params.kernel,
            wall: params.wall_interpolation,
        };
        let scratch = Scratch::new(&geom, n, ibm.kernel);
        let mirror = if mirrored {
            let mut m = MirrorMarkers::new(&positions, axis[1], &geom, ibm.kernel)?;
            m.use_membrane(&membrane)?;
            Some(m)
        } else {
            None
        };
        let indicator = (params.viscosity_ratio != 1.0).then(|| Indicator::new(&geom));
        if indicator.is_some() {
            fluid.enable_relaxation_field();
        }
        let volume0 = membrane.moments(&positions).volume;
        let area0 = membrane.area(&positions);
        let workspace = membrane.workspace();
        let forcing = PulsatileForcing::new(
            g0,
            params.amplitude,
            units.frequency_lattice(params.frequency),
        );
        let mut sim = Self {
            params,
            units,
            geom,
            fluid,
            membrane,
            positions,
            forces: vec![Vec3::ZERO; n],
            workspace,
            scratch,
            mirror,
            ibm,
            indicator,
            forcing,
            axis,
            volume0,
            lattice_stiffness: ratio,
            area0,
            steps: 0,
            last: (0.0, 0.0),
            migration_time: None,
            indicator_positions: Vec::new(),
            previous: Vec::with_capacity(n),
            next_support: None,
            times: PhaseTimes::default(),
            overlap: overlap_enabled(),
            simd_trial: None,
        };
        sim.simd_trial = SimdTrial::start(sim.fluid.simd());
        sim.last = (0.0, sim.r_over_r());
        sim.update_indicator()?;
        Ok(sim)
    }

    /// The derived lattice parameters.
    pub fn units(&self) -> &TubeUnits {
        &self.units
    }

    /// The parameters.
    pub fn params(&self) -> &CapsuleParams {
        &self.params
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Dimensionless time γ̇m t.
    pub fn gamma_t(&self) -> f64 {
        self.units.steps_to_gamma_t(self.steps as f64)
    }

    /// Membrane markers (lattice units).
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    /// Accumulated wall time per phase of the step.
    pub fn phase_times(&self) -> PhaseTimes {
        self.times
    }

    /// Take split steps (default: yes, unless the environment sets `CAPSIM_OVERLAP=0`; with
    /// one thread the split phases run in sequence). Either way gives the same values bit for bit;
    /// this only changes the speed (benchmarks compare both in one run).
    pub fn set_overlap(&mut self, on: bool) {
        self.overlap = on;
    }

    /// The planes a split step from the current positions asks `Fluid::step_overlapped` to
    /// hold: the kernel support of the markers plus one plane on each side (`None` where the
    /// support spans the whole tube). The per-node force field is zero outside them. The
    /// fluid may widen the span by a plane (no single-plane pieces) or, where it leaves
    /// fewer than two planes outside, step without splitting; this says nothing about whether
    /// the scene's steps split (`set_overlap`). For comparisons such as `capsim bench`'s
    /// split step without coupling.
    pub fn held_planes(&self) -> Option<PlaneSpan> {
        support_planes(self.ibm.kernel, &self.geom, &self.positions)
            .map(|support| held_span(support, self.geom.nz))
    }

    /// The fluid (read-only: geometry, configuration, fields).
    pub fn fluid(&self) -> &Fluid<T> {
        &self.fluid
    }

    /// The membrane (mesh topology in `membrane().mesh.triangles`).
    pub fn membrane(&self) -> &Membrane {
        &self.membrane
    }

    /// Number of fluid nodes the lattice updates (for MLUPS): about half the tube's with
    /// [`Symmetry::MirrorY`].
    pub fn fluid_nodes(&self) -> usize {
        self.fluid.geometry().fluid_count
    }

    /// Migration time T* (γ̇m t) once the threshold has been crossed.
    pub fn migration_time(&self) -> Option<f64> {
        self.migration_time
    }

    /// Change the pulsation mid-run; the phase stays continuous.
    pub fn set_pulsation(&mut self, amplitude: f64, frequency: f64) -> Result<(), CapsuleError> {
        if !(amplitude.is_finite() && (0.0..=10.0).contains(&amplitude)) {
            return Err(CapsuleError::OutOfRange {
                name: "amplitude",
                value: amplitude,
                allowed: "[0, 10]",
            });
        }
        if !(frequency.is_finite() && (0.0..=100.0).contains(&frequency)) {
            return Err(CapsuleError::OutOfRange {
                name: "frequency",
                value: frequency,
                allowed: "[0, 100]",
            });
        }
        let peak = self.params.lattice_velocity * (1.0 + amplitude);
        if peak > capsim_units::MACH_LIMIT_U {
            return Err(CapsuleError::OutOfRange {
                name: "lattice_velocity·(1 + amplitude)",
                value: peak,
                allowed: "≤ 0.1 (Mach limit of the peak velocity): lower the amplitude, or \
                          start with a smaller lattice_velocity",
            });
        }
        self.forcing.amplitude = amplitude;
        self.forcing.frequency = self.units.frequency_lattice(frequency);
        Ok(())
    }

    fn update_indicator(&mut self) -> Result<(), CapsuleError> {
        if let Some(ind) = self.indicator.as_mut() {
            self.indicator_positions.clear();
            self.indicator_positions.extend_from_slice(&self.positions);
            capsim_ibm::indicator::update_indicator(
                ind,
                &self.indicator_positions,
                &self.membrane.mesh.triangles,
                &self.geom,
            )?;
            let omega = self
                .fluid
                .relaxation_field_mut()
                .expect("enabled with the indicator");
            capsim_ibm::indicator::write_relaxation(
                omega,
                ind,
                &self.geom,
                self.units.nu,
                self.params.viscosity_ratio,
            )?;
        }
        Ok(())
    }

    /// Advance `n` lattice steps: `n` calls of [`CapsuleInTube::step`], the same values bit
    /// for bit, stopping at the first error (the state is then the one that step left, as
    /// with the calls one by one). With a thread pool the steps run inside one visit of the
    /// pool instead of one per step: the calling thread is then a worker and each step's
    /// team starts without the hand-off from outside and the wake-up of a worker that fell
    /// asleep in between (session 20: 20 alternated rounds of blocks, two threads, per step
    /// −20 % at capsule diameter 8, −3.5 % at 12, −8 % at 16, −2 % at 32, faster in 15–20 of
    /// 20 rounds; docs/performance.md), and the pool's other workers stay awake until the
    /// block ends ([`capsim_lattice::run_awake`]; session 21: the default scene 9–10 % faster).
    /// Loops that observe or write between blocks of steps call this for each block.
    pub fn advance(&mut self, n: u64) -> Result<(), CapsuleError> {
        let run = |sim: &mut Self| -> Result<(), CapsuleError> {
            for _ in 0..n {
                sim.step()?;
            }
            Ok(())
        };
        // One visit of the pool with its other workers kept stealing (none inside this pool
        // already: a caller's own `advance`, or a step's work).
        let pool = self.fluid.thread_pool();
        capsim_lattice::run_awake(pool.as_deref(), || run(self))
    }

    /// The SIMD level the lattice sweep and the node evaluation run at now.
    pub fn simd_level(&self) -> SimdLevel {
        self.fluid.simd()
    }

    /// Whether the first steps time the two SIMD levels and keep the faster one (the SIMD
    /// trial: 8 blocks of 64 steps alternating AVX-512 and AVX2; on by default where the
    /// CPU has AVX-512 and `CAPSIM_SIMD` is unset; the values do not depend on the level).
    /// Off: the run stays at the level detected at its start (benchmarks that compare
    /// variants at one level turn it off).
    pub fn set_simd_trial(&mut self, on: bool) {
        if on {
            if self.simd_trial.is_none() {
                self.simd_trial = SimdTrial::start(self.fluid.simd());
            }
        } else if let Some(t) = self.simd_trial.take() {
            self.fluid.set_simd(t.levels[0]);
        }
    }

    /// Advance one lattice step (the six phases of the module docs).
    ///
    /// While the SIMD trial runs ([`CapsuleInTube::set_simd_trial`]), the step runs at the
    /// level of its block; the values do not depend on the level.
    ///
    /// With more than one thread, the step is split (`Fluid::step_overlapped`): the planes
    /// around the capsule's kernel support are swept first; the node velocities there are
    /// evaluated, the markers move, the membrane forces are computed and spread while the
    /// other planes are swept. With one thread the same phases run in
    /// sequence (the evaluation right after the held sweep), so the
    /// planes away from the capsule take the kernel without the force field (session 8).
    /// Same values as the plain order, bit for bit (test
    /// `split_steps_are_bit_identical_to_plain_steps`); `CAPSIM_OVERLAP=0`
    /// switches it off.
    pub fn step(&mut self) -> Result<(), CapsuleError> {
        let Some(trial) = self.simd_trial.as_mut() else {
            return self.step_at_this_level();
        };
        let level = trial.level_now();
        if self.fluid.simd() != level {
            self.fluid.set_simd(level);
        }
        let t0 = std::time::Instant::now();
        let result = self.step_at_this_level();
        let trial = self.simd_trial.as_mut().expect("running");
        if let Some(chosen) = trial.stepped(t0.elapsed().as_secs_f64()) {
            self.fluid.set_simd(chosen);
            self.simd_trial = None;
        }
        result
    }

    /// [`CapsuleInTube::step`] at the fluid's current SIMD level.
    fn step_at_this_level(&mut self) -> Result<(), CapsuleError> {
        let t0 = std::time::Instant::now();
        let force = self.forcing.force();
        // A checking step screens the fluid inside its sweep (`Fluid::screen_next_step`;
        // the check below reads the verdict instead of a pass of its own).
        if self.is_check_step(self.steps + 1) {
            self.fluid.screen_next_step();
        }
        // The held planes: the support of X^n (where the field is non-zero and the markers
        // read the fluid), plus one plane on each side (a node's populations come from at
        // most one plane away).
        // The support of X^n: computed at the end of the last step on the coupling's thread
        // (`StepTrack`), unless the positions were set since (a restored state).
        let cached = self.next_support.take();
        let held = self
            .splits_steps()
            .then(|| match cached {
                Some((at, support)) if at == self.steps => support,
                _ => support_planes(self.ibm.kernel, &self.geom, &self.positions),
            })
            .flatten()
            .map(|support| held_span(support, self.geom.nz));
        if held.is_some() {
            // The coupling of a split step runs at the new time.
            self.forcing.advance(1.0);
        }
        let (step, gamma_t) = (self.steps, self.gamma_t());
        let repulsion = WallRepulsion {
            axis: self.axis,
            radius: self.units.radius,
            range: self.params.wall_repulsion_range,
            strength: self.params.wall_repulsion_strength * self.membrane.params.elastic.gs,
        };
        set_velocity_box(
            &mut self.fluid,
            self.ibm.kernel,
            &self.geom,
            &self.positions,
        );
        if held.is_none() {
            self.previous.clear();
            self.previous.extend_from_slice(&self.positions);
        }
        let mut state = CoupledState {
            positions: &mut self.positions,
            forces: &mut self.forces,
            workspace: &mut self.workspace,
            scratch: &mut self.scratch,
            mirror: self.mirror.as_mut(),
        };
        let result = if let Some(held) = held {
            let mut work = SplitCoupling {
                state,
                membrane: &self.membrane,
                geom: &self.geom,
                ibm: &self.ibm,
                integrator: self.params.integrator,
                uniform_force: self.forcing.force(),
                repulsion: Some(&repulsion),
                times: PhaseTimes::default(),
                // Replaced by the coupling's own result (a step that fails says so).
                result: Ok(Vec3::ZERO),
                evaluate_beside: self.fluid.thread_pool().is_some() && evaluate_beside_sweep(),
                evaluated: false,
                previous: &mut self.previous,
                track: None,
            };
            let t = self.fluid.step_overlapped(force, held, &mut work);
            let w = work.times;
            let busy = w.interpolate_move + w.volume + w.membrane + w.spread;
            self.times.interpolate_move += w.interpolate_move;
            self.times.volume += w.volume;
            self.times.membrane += w.membrane;
            self.times.spread += w.spread;
            if t.overlapped {
                // Critical path: held sweep, `after_held` (the node evaluation only with
                // CAPSIM_NODE_EVAL=held, beside the other planes' sweep since session 19),
                // then the longer of the rest sweep and the coupling work
                // (docs/performance.md, sessions 6, 13 and 19). What no sweep hid: that
                // part and the time after the other planes' sweep ended.
                self.times.fluid += t.held_s + t.rest_s;
                let exposed = t.after_held_s + (t.concurrent_s - t.rest_s).max(0.0);
                self.times.hidden += (busy - exposed).max(0.0);
                self.times.overlapped_steps += 1;
                self.times.split.add(&t);
            } else {
                // One thread: the held and the rest sweep in sequence (rest_s is zero when
                // the step fell back to the plain order).
                self.times.fluid += t.held_s + t.rest_s;
                if t.sequential {
                    self.times.held_first_steps += 1;
                    self.times.split.add(&t);
                }
            }
            work.result.map(|_| work.track)
        } else {
            self.fluid.step(force);
            self.times.fluid += t0.elapsed().as_secs_f64();
            self.forcing.advance(1.0);
            couple_after_fluid_step(
                &mut state,
                &mut self.fluid,
                &self.membrane,
                &self.geom,
                &self.ibm,
                self.params.integrator,
                self.forcing.force(),
                Some(&repulsion),
                &mut self.times,
            )
            .map(|centroid| {
                Some(StepTrack::of(
                    &self.previous,
                    &self.positions,
                    centroid,
                    self.splits_steps().then_some((self.ibm.kernel, &self.geom)),
                ))
            })
        };
        let track = result.map_err(|e| match e {
            CapsuleError::Membrane(m) => CapsuleError::Diverged {
                step,
                gamma_t,
                what: format!("membrane failed: {m}"),
                advice: "the explicit membrane update is unstable: lower the lattice velocity u \
                         (smaller steps) or raise Ca; check the stiffness number",
            },
            other => other,
        })?;
        self.steps += 1;
        // A split step's work builds the track beside the sweep; a work that never ran (not
        // a path `step_overlapped` takes) would leave it to here.
        let track = track.unwrap_or_else(|| {
            StepTrack::of(
                &self.previous,
                &self.positions,
                self.membrane.centroid(&self.positions),
                self.splits_steps().then_some((self.ibm.kernel, &self.geom)),
            )
        });
        self.next_support = track.support.map(|support| (self.steps, support));
        self.check_marker_speed(track.worst_jump)?;
        self.track_migration(track.centroid);
        if self.indicator.is_some()
            && self
                .steps
                .is_multiple_of(self.params.indicator_interval.max(1) as u64)
        {
            let t = std::time::Instant::now();
            self.update_indicator()?;
            self.times.indicator += t.elapsed().as_secs_f64();
        }
        if self.is_check_step(self.steps) {
            let screened = self.fluid.take_screen() == Some(true);
            self.check_with(screened)?;
        }
        Ok(())
    }

    /// Whether step number `step` (counted from 1) ends with the divergence checks.
    fn is_check_step(&self, step: u64) -> bool {
        step.is_multiple_of(self.params.check_interval.max(1) as u64)
    }

    /// Whether steps are split (`Fluid::step_overlapped`): overlap on and an integrator that
    /// reads the fluid once per step.
    fn splits_steps(&self) -> bool {
        self.overlap && self.params.integrator.reads_fluid_once()
    }

    /// What to change when the membrane reached the wall. The interpolated bounce-back rules
    /// blow the wall-adjacent fluid up when a membrane node comes within about one lattice
    /// spacing of the wall (density ×2 at the wall node: docs/coupling.md, session 4);
    /// halfway bounce-back with u ≤ 0.01 runs the paper's start at resolution 12.
    fn near_wall_advice(&self) -> &'static str {
        if self.params.wall == WallRule::Halfway {
            "the capsule reached the wall: lower the lattice velocity u (0.01 or less), raise \
             the resolution (nodes per capsule diameter) or start the capsule further from the \
             wall (r0_over_R); docs/coupling.md"
        } else {
            "the capsule reached the wall: use the halfway wall (scene numerics.wall = \
             \"halfway\", FMU wall_rule = 2) with lattice velocity u <= 0.01, which runs the \
             paper's start r0/R = 0.55 at resolution 12; or start the capsule further from \
             the wall (r0_over_R); docs/coupling.md"
        }
    }

    /// Divergence checks: fluid (non-finite, lattice speed), markers outside the fluid,
    /// volume drift.
    pub fn check(&self) -> Result<(), CapsuleError> {
        self.check_with(false)
    }

    /// [`CapsuleInTube::check`]; with `fluid_screened` the fluid's own check is left out:
    /// the step's sweep screened the fluid it started from and found every node plainly
    /// healthy (`Fluid::take_screen`), one step before the state [`CapsuleInTube::check`]
    /// would test. A step whose screen failed (or did not run) gets the full check of the
    /// fluid as it is now, which decides and words the error.
    fn check_with(&self, fluid_screened: bool) -> Result<(), CapsuleError> {
        let (step, gamma_t) = (self.steps, self.gamma_t());
        let out = markers_outside(&self.positions, &self.geom);
        let fluid = if fluid_screened {
            Ok(())
        } else {
            self.fluid.check_divergence(self.forcing.force())
        };
        if let Err(e) = fluid {
            // A fluid blow-up next to a capsule that touches the wall is a contact problem,
            // not a Mach-number one: say which.
            if out.count > 0 || out.min_clearance < 1.0 {
                return Err(CapsuleError::Diverged {
                    step,
                    gamma_t,
                    what: format!(
                        "{e} — with the membrane {:.2} Δx from the wall",
                        out.min_clearance
                    ),
                    advice: self.near_wall_advice(),
                });
            }
            // Away from the wall, every fluid blow-up of a capsule run measured so far was the
            // explicit coupling's (docs/hard-cases.md): say so, with the scene's M.
            return Err(match e {
                FluidError::Diverged { what, .. } => CapsuleError::Diverged {
                    step,
                    gamma_t,
                    what: format!(
                        "fluid: {what}, with the membrane away from the wall: most likely the \
                         explicit membrane–fluid coupling ({})",
                        self.stiffness_note()
                    ),
                    advice: "lower the lattice velocity u (M grows as u², the Mach number as \
                             u; docs/hard-cases.md), or lower the forcing (amplitude)",
                },
                other => other.into(),
            });
        }
        if out.count > 0 {
            return Err(CapsuleError::Diverged {
                step,
                gamma_t,
                what: format!(
                    "{} membrane nodes left the fluid (deepest {:.2} Δx into the wall)",
                    out.count, out.max_depth
                ),
                advice: self.near_wall_advice(),
            });
        }
        let v = self.membrane.moments(&self.positions).volume;
        let dv = (v / self.volume0 - 1.0).abs();
        if dv.is_nan() || dv > 1e-3 {
            return Err(CapsuleError::Diverged {
                step,
                gamma_t,
                what: format!("capsule volume drifted by {dv:.2e} (relative)"),
                advice: "lower the lattice velocity u (smaller steps) or raise Ca",
            });
        }
        Ok(())
    }

    /// The scene's membrane–lattice stiffness ratio against its limit, for the messages of a
    /// blow-up.
    fn stiffness_note(&self) -> String {
        format!(
            "membrane–lattice stiffness M = {:.1}, accepted up to {:.1} at τ = {:.1}{}",
            self.lattice_stiffness,
            self.params
                .marker_velocity
                .lattice_stiffness_limit(self.units.tau),
            self.units.tau,
            if self.forcing.amplitude > 0.0 {
                format!(
                    "; that limit is for steady flow: here M (1 + A) = {:.1}, and pulsatile \
                     runs blew up at a forcing peak {} (docs/hard-cases.md)",
                    self.lattice_stiffness * (1.0 + self.forcing.amplitude),
                    self.params.marker_velocity.pulsatile_evidence()
                )
            } else {
                String::new()
            }
        )
    }

    /// A warning for a pulsatile run whose M (1 + A) is above its marker velocity's
    /// [`MarkerVelocity::pulsatile_stiffness_warning`] (at the present amplitude, so the FMU
    /// can ask again after a mid-run change): such runs may blow up at a forcing peak, where
    /// they stop with the per-step message. None for steady flow and below the level.
    pub fn stability_warning(&self) -> Option<String> {
        let amplitude = self.forcing.amplitude;
        let peak = self.lattice_stiffness * (1.0 + amplitude);
        let level = self.params.marker_velocity.pulsatile_stiffness_warning();
        // The automatic velocity meets the level to round-off: not a warning.
        if amplitude <= 0.0 || peak <= level * (1.0 + 1e-9) {
            return None;
        }
        // Rounded down to the four digits shown, so that following the advice clears it.
        let u_safe = (self.params.lattice_velocity * (level / peak).sqrt() * 1e4).floor() / 1e4;
        Some(format!(
            "pulsatile run with membrane–lattice stiffness M (1 + A) = {peak:.1} \
             (M = {:.1}, A = {amplitude}): in the measured maps pulsatile runs blew up at a \
             forcing peak {} (docs/hard-cases.md). If this run stops at a peak, lower \
             lattice_velocity to {u_safe:.4} or less (M (1 + A) ≤ {level}; 0 = the \
             automatic choice), or lower the amplitude",
            self.lattice_stiffness,
            self.params.marker_velocity.pulsatile_evidence()
        ))
    }

    /// Every step: no membrane node may move faster than the lattice divergence speed (a
    /// node that jumps more than 0.3 Δx in one step is an explicit-coupling blow-up; caught
    /// here, it is reported as such, before it wrecks the fluid).
    /// `worst`: [`worst_marker_jump`] of the step.
    fn check_marker_speed(&self, worst: f64) -> Result<(), CapsuleError> {
        let limit = capsim_lattice::fluid::DIVERGENCE_SPEED;
        if worst == 0.0 {
            return Ok(());
        }
        Err(CapsuleError::Diverged {
            step: self.steps,
            gamma_t: self.gamma_t(),
            what: format!(
                "a membrane node moved {worst:.3} Δx in one step (limit {limit}): the explicit \
                 membrane–fluid coupling blew up ({})",
                self.stiffness_note()
            ),
            advice: if self.params.wall == WallRule::Halfway {
                "lower the lattice velocity u (smaller steps), raise the resolution, or lower \
                 the forcing (amplitude); strong pulsation (A ≳ 4) at Ca ≈ 1 deforms the \
                 capsule beyond what the coarse explicit scheme resolves"
            } else {
                "lower the lattice velocity u (smaller steps) and use the halfway wall (scene \
                 numerics.wall = \"halfway\", FMU wall_rule = 2): together they run A = 4 and \
                 the paper's near-wall start at resolution 12 (docs/hard-cases.md); or raise \
                 the resolution, or lower the forcing (amplitude)"
            },
        })
    }

    /// The fluid fields now, on every node of the lattice box (natural order: x fastest,
    /// then y, then z; node (x, y, z) sits at (x, y, z) Δx, the frame of `positions`).
    /// Velocity is in units of the unperturbed centreline speed Vmax, density in units of
    /// ρ0; solid nodes carry 0 velocity and density 1. For output (it allocates): call it
    /// at snapshot intervals, never inside the step loop.
    pub fn fluid_fields(&self) -> FluidFields {
        let g = &self.geom;
        let n = g.box_nodes();
        let uniform = self.forcing.force();
        let vmax = self.units.input.lattice_velocity;
        let mut f = FluidFields {
            dims: [g.nx, g.ny, g.nz],
            fluid: g.fluid.iter().map(|&b| b as u8).collect(),
            density: vec![1.0; n],
            velocity: vec![[0.0; 3]; n],
            viscosity: None,
        };
        // On a half domain the nodes below the mirror row are the mirror images of those
        // above it (the whole tube is written, as for a whole-tube run).
        let mirror = self.fluid.geometry().mirror_y;
        for k in (0..n).filter(|&k| g.fluid[k]) {
            let (src, flip) = match mirror {
                Some(j) if g.coords(k)[1] < j => (g.mirror_node(k, j), true),
                _ => (k, false),
            };
            let (rho, mut u) = self
                .fluid
                .density_velocity(src, self.fluid.total_force(src, uniform));
            if flip {
                u[1] = -u[1];
            }
            f.density[k] = rho as f32;
            f.velocity[k] = u.map(|c| (c / vmax) as f32);
        }
        if let Some(ind) = &self.indicator {
            let lambda = self.params.viscosity_ratio;
            f.viscosity = Some(
                ind.alpha
                    .iter()
                    .map(|&a| (1.0 + (lambda - 1.0) * a) as f32)
                    .collect(),
            );
        }
        f
    }

    /// Largest fluid speed |u| over the lattice now (Δx/Δt; the run stops above 0.3). One
    /// pass over the field: call it at output intervals, not every step.
    pub fn max_lattice_speed(&self) -> f64 {
        self.field_stats().max_speed
    }

    /// Speed and density extremes of the fluid now (one pass over the field). The density
    /// deviation max |ρ/ρ0 − 1| measures compressibility: the capsule's internal (Laplace)
    /// pressure makes it a few per cent at u = 0.02, and it scales as u².
    pub fn field_stats(&self) -> capsim_lattice::FieldStats {
        self.fluid.stats(self.forcing.force())
    }

    /// Radial position r/R of the centroid now.
    pub fn r_over_r(&self) -> f64 {
        self.radial_position(self.membrane.centroid(&self.positions))
    }

    /// r/R of a centroid `c` (Δx).
    fn radial_position(&self, c: Vec3) -> f64 {
        (c.x - self.axis[0]).hypot(c.y - self.axis[1]) / self.units.radius
    }

    /// Migration detection after every step: the first downward crossing of the threshold,
    /// interpolated linearly between the two steps around it (so T* is continuous in the
    /// parameters, not quantized to output intervals).
    /// `centroid`: the centroid of the positions after the step, as the volume correction
    /// restores it ([`Membrane::centroid`] of them up to round-off).
    fn track_migration(&mut self, centroid: Vec3) {
        let (t1, r1) = (self.gamma_t(), self.radial_position(centroid));
        if self.migration_time.is_none() {
            let thr = self.params.migration_threshold;
            let (t0, r0) = self.last;
            if r0 > thr && r1 <= thr {
                let w = (r0 - thr) / (r0 - r1);
                self.migration_time = Some(t0 + w * (t1 - t0));
            }
        }
        self.last = (t1, r1);
    }

    /// The dynamic state (see [`CapsuleState`]).
    pub fn save_state(&self) -> CapsuleState<T> {
        CapsuleState {
            params: self.params,
            fluid: self.fluid.save_state(),
            positions: self.positions.clone(),
            indicator_positions: self.indicator_positions.clone(),
            forcing: self.forcing,
            steps: self.steps,
            last: self.last,
            migration_time: self.migration_time,
        }
    }

    /// Restore a state saved from a scene with the same parameters (the thread count, the
    /// pulsation and the check interval may differ: the pulsation is part of the state).
    pub fn restore_state(&mut self, state: &CapsuleState<T>) -> Result<(), CapsuleError> {
        let comparable = |p: &CapsuleParams| CapsuleParams {
            threads: 1,
            amplitude: 0.0,
            frequency: 0.0,
            check_interval: 1,
            ..*p
        };
        if comparable(&state.params) != comparable(&self.params) {
            return Err(CapsuleError::StateMismatch {
                what: "the saved state belongs to a scene with other parameters".into(),
            });
        }
        if state.positions.len() != self.positions.len()
            || !(state.indicator_positions.is_empty()
                || state.indicator_positions.len() == self.positions.len())
        {
            return Err(CapsuleError::StateMismatch {
                what: format!(
                    "{} markers saved, the scene has {}",
                    state.positions.len(),
                    self.positions.len()
                ),
            });
        }
        if state.positions.iter().any(|p| !p.is_finite()) {
            return Err(CapsuleError::StateMismatch {
                what: "non-finite marker positions".into(),
            });
        }
        self.fluid.restore_state(&state.fluid)?;
        // The next step clears the restored spread before spreading anew.
        if let Some(field) = self.fluid.force_field_mut() {
            let scratch = match self.mirror.as_mut() {
                Some(m) => &mut m.scratch,
                None => &mut self.scratch,
            };
            capsim_ibm::adopt_spread(field, scratch);
        }
        self.positions.copy_from_slice(&state.positions);
        self.next_support = None;
        self.forcing = state.forcing;
        self.steps = state.steps;
        self.last = state.last;
        self.migration_time = state.migration_time;
        if self.indicator.is_some() {
            let current = std::mem::take(&mut self.positions);
            self.positions = if state.indicator_positions.is_empty() {
                current.clone()
            } else {
                state.indicator_positions.clone()
            };
            self.update_indicator()?;
            self.positions = current;
        }
        Ok(())
    }

    /// Build the scene of a saved state and restore it, with `threads` worker threads.
    pub fn from_state(state: &CapsuleState<T>, threads: usize) -> Result<Self, CapsuleError> {
        let mut sim = Self::new(CapsuleParams {
            threads,
            ..state.params
        })?;
        sim.restore_state(state)?;
        Ok(sim)
    }

    /// Observe the capsule now (diagnostics of the inertia ellipsoid, volume and area).
    pub fn observe(&mut self) -> Result<Observation, CapsuleError> {
        let m = self.membrane.moments(&self.positions);
        let e = self.membrane.ellipsoid(&self.positions)?;
        let r = self.units.radius;
        let c = m.centroid;
        let (dx, dy) = (c.x - self.axis[0], c.y - self.axis[1]);
        let r_over_r = dx.hypot(dy) / r;
        let gamma_t = self.gamma_t();
        Ok(Observation {
            gamma_t,
            r_over_r,
            d12: e.d12_tube(),
            centroid_over_r: [dx / r, dy / r, c.z / r],
            volume_error: m.volume / self.volume0 - 1.0,
            area_error: self.membrane.area(&self.positions) / self.area0 - 1.0,
            membrane_energy: {
                let en = self.membrane.energies(&self.positions)?;
                let a0 = self.units.a0;
                (en.elastic + en.bending) / (self.membrane.params.elastic.gs * a0 * a0)
            },
        })
    }
}

/// Accuracy presets: the settings that trade speed for accuracy, chosen from the measured
/// speed-against-error study (`capsim study accuracy`, docs/accuracy.md, where each preset's
/// error and cost are given).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Resolution 8, explicit Euler: for scans and exploration.
    Fast,
    /// Resolution 12, RK4: the default.
    Balanced,
    /// Resolution 16, RK4 on the linearized field, u = 0.01: the most accurate migration
    /// time per cost measured (docs/accuracy.md, "Presets"). T*'s error grows as (u R)², so
    /// a finer lattice only pays with a smaller u: resolution 24 at u = 0.02 (this preset
    /// until session 7) gave T* = 10.69 at 3.5× the cost, against 12.94 here and 15.13 for
    /// resolution 24 extrapolated to u → 0.
    Fine,
}

/// What a [`Preset`] sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PresetSettings {
    /// Lattice nodes per capsule diameter.
    pub resolution: f64,
    /// Lattice velocity u.
    pub lattice_velocity: f64,
    /// Marker integrator.
    pub integrator: Integrator,
    /// f64 populations.
    pub double_precision: bool,
}

impl Preset {
    /// All presets, fastest first.
    pub const ALL: [Preset; 3] = [Preset::Fast, Preset::Balanced, Preset::Fine];

    /// The preset's name (as in scenes: `numerics.preset = "fast"`).
    pub fn name(self) -> &'static str {
        match self {
            Preset::Fast => "fast",
            Preset::Balanced => "balanced",
            Preset::Fine => "fine",
        }
    }

    /// The settings.
    pub fn settings(self) -> PresetSettings {
        let (resolution, lattice_velocity, integrator) = match self {
            Preset::Fast => (8.0, 0.02, Integrator::Euler),
            Preset::Balanced => (12.0, 0.02, Integrator::Rk4Linear),
            Preset::Fine => (16.0, 0.01, Integrator::Rk4Linear),
        };
        PresetSettings {
            resolution,
            lattice_velocity,
            integrator,
            double_precision: false,
        }
    }

    /// `params` with the preset's settings (the precision is the caller's: it is a type).
    pub fn apply(self, params: CapsuleParams) -> CapsuleParams {
        let s = self.settings();
        CapsuleParams {
            resolution: s.resolution,
            lattice_velocity: s.lattice_velocity,
            integrator: s.integrator,
            ..params
        }
    }
}

#[cfg(test)]
mod simd_trial_tests {
    use super::*;

    /// The trial alternates A B B A A B B A by blocks and keeps AVX2 only when it is more
    /// than the margin faster: 10 % faster is kept, 1 % faster is not, slower is not.
    #[test]
    fn the_trial_keeps_the_faster_level_beyond_its_margin() {
        let trial = || SimdTrial {
            levels: [SimdLevel::Avx512, SimdLevel::Avx2],
            steps: 0,
            spent: [0.0; 2],
        };
        let run = |avx2_step: f64| {
            let mut t = trial();
            let mut order = Vec::new();
            let total = SimdTrial::BLOCKS * SimdTrial::BLOCK_STEPS;
            for k in 0..total {
                let level = t.level_now();
                if k % SimdTrial::BLOCK_STEPS == 0 {
                    order.push(level);
                }
                let s = if level == SimdLevel::Avx2 {
                    avx2_step
                } else {
                    1.0
                };
                let chosen = t.stepped(s);
                assert_eq!(chosen.is_some(), k + 1 == total, "step {k}");
                if let Some(c) = chosen {
                    return (c, order);
                }
            }
            unreachable!("the trial ends at its last step")
        };
        let (a, b) = (SimdLevel::Avx512, SimdLevel::Avx2);
        let (chosen, order) = run(0.9);
        assert_eq!(order, [a, b, b, a, a, b, b, a]);
        assert_eq!(chosen, b);
        assert_eq!(run(0.99).0, a);
        assert_eq!(run(1.2).0, a);
    }
}
