//! Velocity interpolation U(X) = Σ_x u(x) δ_h(x − X) Δx³ (Δx = 1), lattice units.
//!
//! Each node's velocity is evaluated at most once per call (one velocity costs 19 population
//! loads): the first marker that needs node n evaluates it and stores it in the cache of the
//! [`Scratch`]; later markers read it. [`crate::advect_markers`] keeps the cache across its
//! Runge–Kutta stages because the fluid field is frozen during them.
//!
//! # Near the wall
//! A support node that is solid (or outside the box) contributes according to
//! [`WallTreatment`]: by default it carries the wall velocity (0 in the tube, the wall speed of
//! a sliding channel wall) with its full kernel weight, the no-slip value; the alternative
//! renormalizes the weights over the fluid nodes. See `docs/coupling.md` for the measurement
//! that chose the default.

use capsim_lattice::{Fluid, Geometry, Real};
use capsim_membrane::Vec3;
use serde::{Deserialize, Serialize};

use crate::error::IbmError;
use crate::kernel::Kernel;
use crate::scratch::{check_len, check_positions, Scratch};

/// Source of the fluid velocity at a lattice node (lattice units, fluid nodes only).
pub trait VelocitySource {
    /// Velocity u at fluid node `n` (natural index) at the current time.
    fn velocity(&self, n: usize) -> [f64; 3];

    /// Velocities of the fluid nodes of `runs` (each a run of consecutive x in one lattice
    /// row) into the first three lanes of `out[run.at .. run.at + run.len]`; the fourth lane
    /// may be used as scratch. The default calls [`VelocitySource::velocity`] once per node;
    /// a source that can do better over many runs (the fluid: 8-node register blocks per
    /// run, module `moments`) overrides it with the same values.
    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        default_runs(|n| self.velocity(n), runs, out);
    }

    /// The same source as a thread-safe one, if it is: the distinct node velocities are
    /// then evaluated in parallel (rayon, one z-plane of the cache box per task). The default
    /// `None` keeps sources that are not `Sync` (counting tests with a `Cell`) working, with
    /// a serial evaluation; the results are identical either way.
    fn sync_source(&self) -> Option<&dyn SyncVelocity> {
        None
    }
}

/// A velocity source that may be read from several threads at once.
pub trait SyncVelocity: Sync {
    /// Velocity u at fluid node `n` (natural index), as [`VelocitySource::velocity`].
    fn velocity(&self, n: usize) -> [f64; 3];

    /// As [`VelocitySource::velocity_runs`].
    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        default_runs(|n| self.velocity(n), runs, out);
    }
}

/// A run of consecutive fluid nodes of one lattice row whose velocities a
/// [`VelocitySource::velocity_runs`] call evaluates.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeRun {
    /// Natural index of the first node.
    pub node: usize,
    /// Its lattice coordinates (x, y, z).
    pub coords: [usize; 3],
    /// Number of nodes.
    pub len: usize,
    /// Index of the first node's slot in the output.
    pub at: usize,
}

/// [`VelocitySource::velocity_runs`] one node at a time.
fn default_runs(velocity: impl Fn(usize) -> [f64; 3], runs: &[NodeRun], out: &mut [[f64; 4]]) {
    for r in runs {
        for (k, o) in out[r.at..r.at + r.len].iter_mut().enumerate() {
            o[..3].copy_from_slice(&velocity(r.node + k));
        }
    }
}

impl<T: Real> SyncVelocity for FluidVelocity<'_, T> {
    #[inline]
    fn velocity(&self, n: usize) -> [f64; 3] {
        VelocitySource::velocity(self, n)
    }

    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        VelocitySource::velocity_runs(self, runs, out)
    }
}

/// The velocity of a [`Fluid`]: u = (Σ c_i f_i + F/2)/ρ with F the total force density acting
/// now at the node (uniform body force + the force field), as in Guo's forcing.
pub struct FluidVelocity<'a, T: Real> {
    /// The fluid.
    pub fluid: &'a Fluid<T>,
    /// The uniform body-force density acting at this time (lattice units).
    pub uniform_force: [f64; 3],
    /// The per-node force field whose F/2 the velocity includes: the fluid's own
    /// ([`FluidVelocity::new`]), or the one lent out of it while the fluid sweeps its other
    /// planes (`capsim_lattice::Overlap::concurrent`). `None`: no field.
    pub force_field: Option<&'a [Vec<T>; 3]>,
}

impl<'a, T: Real> FluidVelocity<'a, T> {
    /// The velocity of `fluid` with its own force field and the uniform force `uniform_force`.
    pub fn new(fluid: &'a Fluid<T>, uniform_force: [f64; 3]) -> Self {
        Self {
            fluid,
            uniform_force,
            force_field: fluid.force_field(),
        }
    }

    /// The total force density at node `n`: the uniform force plus the field's value there.
    #[inline]
    pub(crate) fn total_force(&self, n: usize) -> [f64; 3] {
        let g = self.uniform_force;
        match self.force_field {
            None => g,
            Some(ff) => std::array::from_fn(|a| g[a] + ff[a][n].to_f64()),
        }
    }
}

impl<T: Real> VelocitySource for FluidVelocity<'_, T> {
    /// One node, from [`Fluid::populations`]: only where nothing writes the fluid meanwhile
    /// (the split step's concurrent phase takes [`VelocitySource::velocity_runs`]).
    #[inline]
    fn velocity(&self, n: usize) -> [f64; 3] {
        self.fluid.density_velocity(n, self.total_force(n)).1
    }

    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        crate::moments::velocity_runs(self, runs, out)
    }

    fn sync_source(&self) -> Option<&dyn SyncVelocity> {
        Some(self)
    }
}

/// The velocity that a [`Fluid`]'s last collision used at each node,
/// u = (Σ c_i f_i + F/2)/ρ of the populations before that step with its force F (Guo's
/// forcing), as the sweep stored it (`Fluid::enable_collision_velocity`): valid at the fluid
/// nodes of the planes the step stored (`Fluid::collision_velocity_planes`) inside the
/// fluid's velocity box (`Fluid::set_collision_velocity_box`). Reading a node costs three
/// loads, against the 19 populations of [`FluidVelocity`]; the values are those of the
/// lattice precision.
///
/// A read outside those planes or that box (or before any step) returns zero and is
/// remembered ([`CollisionVelocity::missed`]): the caller turns it into an error
/// ([`CollisionVelocity::check`]), never into a silently stale velocity.
pub struct CollisionVelocity<'a, T: Real> {
    u: [&'a [T]; 3],
    geom: &'a Geometry,
    bx: [(usize, usize); 2],
    /// `(first, count)` of the stored planes; `None`: nothing stored yet.
    planes: Option<(usize, usize)>,
    missed: std::sync::atomic::AtomicBool,
}

impl<'a, T: Real> CollisionVelocity<'a, T> {
    /// The collision velocity of `fluid`, or `None` if it does not store it.
    pub fn new(fluid: &'a Fluid<T>) -> Option<Self> {
        fluid.collision_velocity().map(|u| Self {
            u,
            geom: fluid.geometry(),
            bx: fluid.collision_velocity_box(),
            planes: fluid.collision_velocity_planes(),
            missed: false.into(),
        })
    }

    /// Whether a node outside the fluid's velocity box was read (its value was not stored
    /// in this step: the box did not cover the markers' support).
    pub fn missed(&self) -> bool {
        self.missed.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// `Err` ([`IbmError::OutsideVelocityBox`]) if a node outside the box was read.
    pub fn check(&self) -> Result<(), IbmError> {
        if self.missed() {
            return Err(IbmError::OutsideVelocityBox {
                x: self.bx[0],
                y: self.bx[1],
            });
        }
        Ok(())
    }

    /// Whether the run of `len` nodes from `(x, y, z)` lies inside the box and the stored
    /// planes (else remember it).
    #[inline]
    fn covered(&self, [x, y, z]: [usize; 3], len: usize) -> bool {
        let [bx, by] = self.bx;
        let nz = self.geom.nz;
        let ok = x >= bx.0
            && x + len <= bx.1
            && y >= by.0
            && y < by.1
            && self
                .planes
                .is_some_and(|(first, count)| (z + nz - first) % nz < count);
        if !ok {
            self.missed
                .store(true, std::sync::atomic::Ordering::Relaxed);
        }
        ok
    }
}

impl<T: Real> VelocitySource for CollisionVelocity<'_, T> {
    #[inline]
    fn velocity(&self, n: usize) -> [f64; 3] {
        if !self.covered(self.geom.coords(n), 1) {
            return [0.0; 3];
        }
        std::array::from_fn(|a| self.u[a][n].to_f64())
    }

    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        for r in runs {
            let dst = &mut out[r.at..r.at + r.len];
            if !self.covered(r.coords, r.len) {
                dst.fill([0.0; 4]);
                continue;
            }
            for a in 0..3 {
                for (o, v) in dst.iter_mut().zip(&self.u[a][r.node..r.node + r.len]) {
                    o[a] = v.to_f64();
                }
            }
        }
    }

    fn sync_source(&self) -> Option<&dyn SyncVelocity> {
        Some(self)
    }
}

impl<T: Real> SyncVelocity for CollisionVelocity<'_, T> {
    #[inline]
    fn velocity(&self, n: usize) -> [f64; 3] {
        VelocitySource::velocity(self, n)
    }

    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        VelocitySource::velocity_runs(self, runs, out)
    }
}

/// The velocity on the whole tube from a fluid that holds only its half y ≥ j
/// (`Geometry::mirrored_y`): at a node below the mirror row j it is the mirror image of the
/// velocity at (x, 2j − y, z), u = (ux, −uy, uz); above it is the inner source's. The
/// interpolation and the node cache work on the whole geometry, so markers on both sides of
/// the plane (the whole membrane) see the symmetric field. On a whole domain (`mirror_y`
/// `None`) it is the inner source unchanged.
pub struct MirrorVelocity<'g, S> {
    /// The source on the half domain.
    pub inner: S,
    /// The half domain's geometry (the whole domain's box; its `mirror_y` is the mirror
    /// row j, or `None` for a whole domain).
    pub geom: &'g Geometry,
}

impl<S> MirrorVelocity<'_, S> {
    /// The node a value is read from: `n` itself, or its mirror image; and whether uy flips.
    #[inline]
    fn source_node(&self, n: usize) -> (usize, bool) {
        match self.geom.mirror_y {
            Some(j) if self.geom.coords(n)[1] < j => (self.geom.mirror_node(n, j), true),
            _ => (n, false),
        }
    }

    fn runs_with(
        &self,
        runs: &[NodeRun],
        out: &mut [[f64; 4]],
        inner: impl Fn(&[NodeRun], &mut [[f64; 4]]),
    ) {
        let Some(j) = self.geom.mirror_y else {
            return inner(runs, out);
        };
        // Not zeroed (12 kB per call): every slot read is written just before.
        let mut mapped =
            [const { std::mem::MaybeUninit::<NodeRun>::uninit() }; crate::moments::RUN_BATCH];
        for batch in runs.chunks(crate::moments::RUN_BATCH) {
            for (m, r) in mapped.iter_mut().zip(batch) {
                let [x, y, z] = r.coords;
                m.write(if y < j {
                    NodeRun {
                        node: self.geom.mirror_node(r.node, j),
                        coords: [x, 2 * j - y, z],
                        ..*r
                    }
                } else {
                    *r
                });
            }
            inner(crate::cache::batch(&mapped, batch.len()), out);
            for r in batch.iter().filter(|r| r.coords[1] < j) {
                for o in &mut out[r.at..r.at + r.len] {
                    o[1] = -o[1];
                }
            }
        }
    }
}

impl<S: VelocitySource + SyncVelocity> VelocitySource for MirrorVelocity<'_, S> {
    fn velocity(&self, n: usize) -> [f64; 3] {
        let (m, flip) = self.source_node(n);
        let mut u = VelocitySource::velocity(&self.inner, m);
        if flip {
            u[1] = -u[1];
        }
        u
    }

    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        self.runs_with(runs, out, |r, o| {
            VelocitySource::velocity_runs(&self.inner, r, o)
        })
    }

    fn sync_source(&self) -> Option<&dyn SyncVelocity> {
        self.inner.sync_source().map(|_| self as &dyn SyncVelocity)
    }
}

impl<S: VelocitySource + SyncVelocity> SyncVelocity for MirrorVelocity<'_, S> {
    fn velocity(&self, n: usize) -> [f64; 3] {
        VelocitySource::velocity(self, n)
    }

    fn velocity_runs(&self, runs: &[NodeRun], out: &mut [[f64; 4]]) {
        VelocitySource::velocity_runs(self, runs, out)
    }
}

/// A velocity field given by a function of the node coordinates (tests, analytic fields).
pub struct FieldVelocity<'a, F: Fn([usize; 3]) -> [f64; 3]> {
    /// The geometry (to turn a node index into coordinates).
    pub geom: &'a Geometry,
    /// u(x, y, z) at integer node coordinates.
    pub field: F,
}

impl<F: Fn([usize; 3]) -> [f64; 3]> VelocitySource for FieldVelocity<'_, F> {
    fn velocity(&self, n: usize) -> [f64; 3] {
        (self.field)(self.geom.coords(n))
    }
}

/// How kernel support that reaches solid nodes is treated by the interpolation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WallTreatment {
    /// Solid nodes carry the wall velocity (no-slip value) with their full weight:
    /// U = Σ_fluid u δ_h + Σ_solid u_wall δ_h. The default.
    #[default]
    WallVelocity,
    /// Weights renormalized over fluid nodes: U = Σ_fluid u δ_h / Σ_fluid δ_h.
    Renormalize,
    /// Solid nodes carry the image velocity 2 u_wall − u(x′), with x′ the node's mirror
    /// point across the wall (bilinear in the plane normal to the axis from cached fluid
    /// nodes; the wall velocity where those are not all available). For a velocity field
    /// that is odd about the wall, the interpolated velocity then vanishes at the wall
    /// (relative to the wall), so a marker cannot be carried through it.
    Image,
}

/// Parameters of the coupling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IbmParams {
    /// Delta kernel (default Peskin 4-point).
    pub kernel: Kernel,
    /// Interpolation near walls (default: solid nodes carry the wall velocity).
    pub wall: WallTreatment,
}

/// What one interpolation did.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct InterpolationReport {
    /// Distinct node velocities evaluated (each at most once).
    pub nodes_evaluated: usize,
    /// Markers whose support reaches a solid node.
    pub markers_near_wall: usize,
    /// Markers whose support holds no fluid node at all (they take the wall velocity).
    pub markers_without_fluid: usize,
}

/// Interpolates the fluid velocity at every marker: `velocities[k] = U(positions[k])`.
///
/// Mutated state first (`velocities`, `scratch`), then the field and the geometry, then the
/// parameters. Invalidates the node cache first (the field may have changed since the last
/// call). Allocation-free.
pub fn interpolate<S: VelocitySource>(
    velocities: &mut [Vec3],
    scratch: &mut Scratch,
    source: &S,
    positions: &[Vec3],
    geom: &Geometry,
    params: &IbmParams,
) -> Result<InterpolationReport, IbmError> {
    check_call("velocities", velocities.len(), scratch, positions, geom)?;
    Ok(interpolate_cached(
        velocities, scratch, source, positions, geom, params,
    ))
}

/// [`interpolate`] plus the velocity gradient from the kernel derivatives:
/// `out[k]` = [U, ∂U/∂x, ∂U/∂y, ∂U/∂z] at marker k, the derivative of the interpolant
/// itself, so exact for linear fields away from walls. Used by
/// [`crate::Integrator::Rk4Linear`]. Allocation-free.
pub fn interpolate_with_gradient<S: VelocitySource>(
    out: &mut [[Vec3; 4]],
    scratch: &mut Scratch,
    source: &S,
    positions: &[Vec3],
    geom: &Geometry,
    params: &IbmParams,
) -> Result<InterpolationReport, IbmError> {
    check_call(
        "velocities and gradients",
        out.len(),
        scratch,
        positions,
        geom,
    )?;
    Ok(scratch
        .cache
        .interpolate_with_gradient(out, source, positions, geom, params))
}

/// The checks of a public interpolation call, then a new cache generation (the field may
/// have changed since the last call).
fn check_call(
    what: &'static str,
    len: usize,
    scratch: &mut Scratch,
    positions: &[Vec3],
    geom: &Geometry,
) -> Result<(), IbmError> {
    check_len(what, positions.len(), len)?;
    scratch.check(geom)?;
    check_positions(positions)?;
    scratch.new_generation();
    Ok(())
}

/// The interpolation with the current cache generation (no checks): see [`crate::cache`]
/// for the three passes (mark, evaluate, interpolate) and why they are bit-identical to the
/// plain per-marker sum for any number of threads.
pub(crate) fn interpolate_cached<S: VelocitySource>(
    velocities: &mut [Vec3],
    scratch: &mut Scratch,
    source: &S,
    positions: &[Vec3],
    geom: &Geometry,
    params: &IbmParams,
) -> InterpolationReport {
    scratch
        .cache
        .interpolate(velocities, source, positions, geom, params)
}

#[cfg(test)]
mod tests {
    use super::*;
    use capsim_lattice::FluidConfig;

    /// The collision velocity is read inside the fluid's velocity box; a read outside it
    /// returns zero and turns into an error that says what to change, never a stale value.
    #[test]
    fn collision_velocity_outside_its_box_is_an_error() {
        let geom = Geometry::tube(6.0, [0.0, 0.0], 8).unwrap();
        let mut fluid = Fluid::<f64>::new(
            geom.clone(),
            FluidConfig {
                tau: 0.8,
                ..Default::default()
            },
        )
        .unwrap();
        fluid.enable_collision_velocity();
        fluid.set_collision_velocity_box(Some([(4, 5), (5, 3)]));
        fluid.set_equilibrium(|_, _, _| [0.0, 0.0, 1e-3]);
        let inside = geom.index(6, 6, 3);
        let outside = geom.index(6, 9, 3);
        // Before any step nothing is stored: a read is a miss.
        let src = CollisionVelocity::new(&fluid).unwrap();
        assert_eq!(VelocitySource::velocity(&src, inside), [0.0; 3]);
        assert!(src.check().is_err());
        // A box whose end overflows is taken whole, never wrapped.
        fluid.set_collision_velocity_box(Some([(usize::MAX, 2), (5, 3)]));
        assert_eq!(fluid.collision_velocity_box()[0], (0, geom.nx));
        fluid.set_collision_velocity_box(Some([(4, 5), (5, 3)]));
        fluid.step([0.0, 0.0, 1e-6]);
        assert_eq!(fluid.collision_velocity_planes(), Some((0, geom.nz)));
        assert!(geom.fluid[inside] && geom.fluid[outside]);
        let src = CollisionVelocity::new(&fluid).unwrap();
        let u = VelocitySource::velocity(&src, inside);
        // The velocity set (1e-3) plus half the force (5e-7) and one step's relaxation near
        // the wall: 1 % of the value; a missing or zeroed store is off by 100 %.
        assert!((u[2] - 1e-3).abs() < 1e-5, "{u:?}");
        assert!(src.check().is_ok());
        // A run that leaves the box along x (4..9 holds x = 6, 7, 8 but not 9).
        let mut out = [[1.0; 4]; 4];
        let run = |x: usize, len: usize| NodeRun {
            node: geom.index(x, 6, 3),
            coords: [x, 6, 3],
            len,
            at: 0,
        };
        VelocitySource::velocity_runs(&src, &[run(6, 3)], &mut out);
        assert!(src.check().is_ok() && (out[2][2] - 1e-3).abs() < 1e-5);
        VelocitySource::velocity_runs(&src, &[run(6, 4)], &mut out);
        assert_eq!(out[0], [0.0; 4]);
        let e = src.check().unwrap_err().to_string();
        assert!(
            e.contains("collision velocity") && e.contains("post-stream"),
            "{e}"
        );
        // A single node outside in y.
        let src = CollisionVelocity::new(&fluid).unwrap();
        assert_eq!(VelocitySource::velocity(&src, outside), [0.0; 3]);
        assert!(src.missed());
        // A restored state has no stored velocity until its next step.
        let saved = fluid.save_state();
        fluid.restore_state(&saved).unwrap();
        let src = CollisionVelocity::new(&fluid).unwrap();
        assert_eq!(VelocitySource::velocity(&src, inside), [0.0; 3]);
        assert!(src.missed());
    }
}
