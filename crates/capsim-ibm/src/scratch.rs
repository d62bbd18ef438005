//! Caller-owned scratch of the coupling: the per-step node-velocity cache, the list of nodes
//! that received force, and the Runge–Kutta stage buffers. Built once; the per-step calls
//! never allocate (the touched-node list only grows if more markers are spread than the
//! capacity it was built for).

use capsim_lattice::Geometry;
use capsim_membrane::Vec3;

use crate::cache::NodeCache;
use crate::error::IbmError;
use crate::kernel::Kernel;
use crate::spread::{SpreadBox, SpreadPlan};

/// Scratch buffers for [`crate::interpolate()`], [`crate::spread()`] and
/// [`crate::advect_markers`]. Memory: about 33 bytes per node of the velocity cache's box
/// (the markers' support plus a margin: 64 000 nodes at d0 = 32), 8 bytes per row of the
/// spreading's box, 12 (f32) or 24 (f64) bytes per node of one box z-plane per thread,
/// 12 vectors and one spreading plan (about 270 bytes) per marker; nothing per lattice node.
#[derive(Debug, Clone)]
pub struct Scratch {
    pub(crate) box_nodes: usize,
    /// Lattice size (nx, ny, nz).
    pub(crate) dims: [usize; 3],
    /// Node-velocity cache over the markers' bounding box (see [`crate::cache`]).
    pub(crate) cache: NodeCache,
    /// The spreading's box, buffer and written rows (see [`crate::spread`]).
    pub(crate) spread: SpreadBox,
    /// RK4 stages and the probe positions X + c·dt·k.
    pub(crate) stages: [Vec<Vec3>; 4],
    pub(crate) probe: Vec<Vec3>,
    /// [U, ∂U/∂x, ∂U/∂y, ∂U/∂z] per marker (`Integrator::Rk4Linear`).
    pub(crate) gradients: Vec<[Vec3; 4]>,
    /// Per-marker spreading plans (stencil, fluid weight, F/W, box coordinates).
    pub(crate) spread_plans: Vec<SpreadPlan>,
}

impl Scratch {
    /// Scratch for `n_markers` markers on `geom` with `kernel`.
    pub fn new(geom: &Geometry, n_markers: usize, kernel: Kernel) -> Scratch {
        // Every kernel has the same box margin: the kernel only sizes the boxes, which are
        // built at the first call.
        let _ = kernel;
        Scratch {
            box_nodes: geom.box_nodes(),
            dims: [geom.nx, geom.ny, geom.nz],
            cache: NodeCache::default(),
            spread: SpreadBox::default(),
            stages: std::array::from_fn(|_| vec![Vec3::ZERO; n_markers]),
            probe: vec![Vec3::ZERO; n_markers],
            gradients: vec![[Vec3::ZERO; 4]; n_markers],
            spread_plans: vec![SpreadPlan::default(); n_markers],
        }
    }

    /// Number of fluid nodes in the rows written by [`crate::spread()`] since the last
    /// [`crate::clear_spread`] (each row's span from its first to its last node written, so
    /// at least the nodes that received force; a node of a row left by a rebuilt box can
    /// count twice).
    pub fn touched_nodes(&self) -> usize {
        self.spread.touched()
    }

    pub(crate) fn check(&self, geom: &Geometry) -> Result<(), IbmError> {
        if self.box_nodes != geom.box_nodes() {
            return Err(IbmError::ScratchMismatch {
                expected: self.box_nodes,
                got: geom.box_nodes(),
            });
        }
        Ok(())
    }

    /// Invalidates the node-velocity cache (the fluid has changed).
    pub(crate) fn new_generation(&mut self) {
        self.cache.new_generation();
    }

    /// Nodes of the velocity cache's box (the markers' support + margin; 0 before the first
    /// interpolation). Memory: 36 bytes per node.
    pub fn cache_box_nodes(&self) -> usize {
        self.cache.box_nodes()
    }

    pub(crate) fn ensure_markers(&mut self, n_markers: usize) {
        if self.probe.len() != n_markers || self.spread_plans.len() != n_markers {
            self.probe.resize(n_markers, Vec3::ZERO);
            self.spread_plans.resize(n_markers, SpreadPlan::default());
            self.gradients.resize(n_markers, [Vec3::ZERO; 4]);
            for s in &mut self.stages {
                s.resize(n_markers, Vec3::ZERO);
            }
        }
    }
}

/// Fails with the index of the first marker whose position is not finite.
pub(crate) fn check_positions(positions: &[Vec3]) -> Result<(), IbmError> {
    match positions.iter().position(|p| !p.is_finite()) {
        None => Ok(()),
        Some(k) => {
            let p = positions[k];
            Err(IbmError::NonFinitePosition {
                marker: k,
                x: p.x,
                y: p.y,
                z: p.z,
            })
        }
    }
}

/// Fails when `got != expected`.
pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), IbmError> {
    if got == expected {
        Ok(())
    } else {
        Err(IbmError::LengthMismatch {
            what,
            expected,
            got,
        })
    }
}
