//! The 3-D support of one marker on the lattice: node indices (with the periodic wrap) and the
//! tensor-product weights δ_h(x − X) = φ(x − X) φ(y − Y) φ(z − Z).
//!
//! Boundaries (see [`capsim_lattice::Geometry`]): x is always bounded (nodes outside
//! `0..nx` do not exist and count as solid); z is periodic; y is periodic for a channel and
//! bounded for a tube. Marker positions are never wrapped (the caller may keep the capsule
//! unwrapped along z so that its centroid is continuous); only the stencil's node indices are.

use crate::kernel::{Kernel, MAX_SUPPORT};
use capsim_lattice::{Geometry, Shape};
use capsim_membrane::Vec3;

/// Marker for "this coordinate is outside the box" in [`Stencil::index`].
pub const OUTSIDE: usize = usize::MAX;

/// Support of one marker: per-axis node coordinates and weights.
#[derive(Debug, Clone, Copy)]
pub struct Stencil {
    /// Nodes per direction (the kernel support).
    pub width: usize,
    /// Lattice x of each support column, or [`OUTSIDE`].
    pub xs: [usize; MAX_SUPPORT],
    /// Lattice y (wrapped where periodic), or [`OUTSIDE`].
    pub ys: [usize; MAX_SUPPORT],
    /// Lattice z (wrapped).
    pub zs: [usize; MAX_SUPPORT],
    /// Unwrapped coordinates of the first support node (for moments and torques).
    pub first: [i64; 3],
    /// 1-D weights per axis.
    pub w: [[f64; MAX_SUPPORT]; 3],
}

impl Default for Stencil {
    /// An empty stencil (width 0: no support node).
    fn default() -> Self {
        Stencil {
            width: 0,
            xs: [OUTSIDE; MAX_SUPPORT],
            ys: [OUTSIDE; MAX_SUPPORT],
            zs: [0; MAX_SUPPORT],
            first: [0; 3],
            w: [[0.0; MAX_SUPPORT]; 3],
        }
    }
}

impl Stencil {
    /// The support of a marker at `p` (lattice units) with `kernel` on `geom`.
    #[inline]
    pub fn new(kernel: Kernel, geom: &Geometry, p: Vec3) -> Stencil {
        Stencil::with_indices(geom, Weights::new(kernel, p))
    }

    /// [`Stencil::new`] and the derivatives of its weights with respect to the marker
    /// coordinates (as [`Kernel::weight_derivatives`], bit for bit; for the Peskin kernel one
    /// square root and one division per axis).
    #[inline]
    pub fn with_derivatives(
        kernel: Kernel,
        geom: &Geometry,
        p: Vec3,
    ) -> (Stencil, [[f64; MAX_SUPPORT]; 3]) {
        let (w, dw) = Weights::with_derivatives(kernel, p);
        (Stencil::with_indices(geom, w), dw)
    }

    /// The stencil of the weights `ws`: their first node and width, and the lattice indices
    /// of the support (bounded along x, and along y in a tube; wrapped along z, and along y
    /// in a channel).
    #[inline]
    fn with_indices(geom: &Geometry, ws: Weights) -> Stencil {
        let (f, width) = (ws.first, ws.width);
        let y_periodic = matches!(geom.shape, Shape::Channel { .. });
        let mut s = Stencil {
            width,
            xs: [OUTSIDE; MAX_SUPPORT],
            ys: [OUTSIDE; MAX_SUPPORT],
            zs: periodic_run(f[2], geom.nz, width),
            first: f,
            w: ws.w,
        };
        let bounded = |v: i64, n: usize| {
            if v >= 0 && (v as usize) < n {
                v as usize
            } else {
                OUTSIDE
            }
        };
        let ys = periodic_run(f[1], geom.ny, width);
        for j in 0..width {
            let o = j as i64;
            s.xs[j] = bounded(f[0] + o, geom.nx);
            s.ys[j] = if y_periodic {
                ys[j]
            } else {
                bounded(f[1] + o, geom.ny)
            };
        }
        s
    }

    /// Natural node index of support node (i, j, k), or [`OUTSIDE`].
    #[inline]
    pub fn index(&self, geom: &Geometry, i: usize, j: usize, k: usize) -> usize {
        let (x, y) = (self.xs[i], self.ys[j]);
        if x == OUTSIDE || y == OUTSIDE {
            OUTSIDE
        } else {
            geom.index(x, y, self.zs[k])
        }
    }

    /// Weight δ_h of support node (i, j, k).
    #[inline]
    pub fn weight(&self, i: usize, j: usize, k: usize) -> f64 {
        self.w[0][i] * self.w[1][j] * self.w[2][k]
    }

    /// Sum of the weights over the fluid nodes of the support (1 when the support lies
    /// entirely in the fluid, up to round-off), separably: per support row (j, k) the row
    /// sum r = Σ_{fluid i} φ_i in order of i, then Σ_{k,j} (φ_j φ_k) r in row order.
    pub fn fluid_weight(&self, geom: &Geometry) -> f64 {
        let mut s = 0.0;
        for k in 0..self.width {
            for j in 0..self.width {
                let mut r = 0.0;
                for i in 0..self.width {
                    let n = self.index(geom, i, j, k);
                    if n != OUTSIDE && geom.fluid[n] {
                        r += self.w[0][i];
                    }
                }
                s += self.w[1][j] * self.w[2][k] * r;
            }
        }
        s
    }
}

/// The per-axis weights of a marker's support without its lattice indices: what the box
/// passes (interpolation from the node cache, spreading into the plane buffers) need, since
/// they take the support's box coordinates from their [`crate::frame::Frame`]. A [`Stencil`]
/// is these weights plus the wrapped and bounded index runs, which cost the two passes about
/// 0.6 M instructions per step at d0 = 32 when they built whole stencils (session 14).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Weights {
    /// Nodes per direction (the kernel support).
    pub width: usize,
    /// Unwrapped coordinates of the first support node.
    pub first: [i64; 3],
    /// 1-D weights per axis.
    pub w: [[f64; MAX_SUPPORT]; 3],
}

impl Default for Weights {
    fn default() -> Self {
        Weights {
            width: 0,
            first: [0; 3],
            w: [[0.0; MAX_SUPPORT]; 3],
        }
    }
}

impl Weights {
    /// The first node (⌊x − h⌋ + 1 per axis, h the kernel's half-width) and the weights of
    /// the support of a marker at `p`.
    #[inline(always)]
    pub fn new(kernel: Kernel, p: Vec3) -> Weights {
        let mut s = Weights {
            width: kernel.support(),
            ..Weights::default()
        };
        for (a, c) in [p.x, p.y, p.z].into_iter().enumerate() {
            (s.first[a], s.w[a]) = kernel.weights(c);
        }
        s
    }

    /// [`Weights::new`] and the derivatives of the weights with respect to the marker
    /// coordinates (as [`Kernel::weight_derivatives`], bit for bit).
    #[inline(always)]
    pub fn with_derivatives(kernel: Kernel, p: Vec3) -> (Weights, [[f64; MAX_SUPPORT]; 3]) {
        let mut s = Weights {
            width: kernel.support(),
            ..Weights::default()
        };
        let mut dw = [[0.0; MAX_SUPPORT]; 3];
        for (a, c) in [p.x, p.y, p.z].into_iter().enumerate() {
            (s.first[a], s.w[a], dw[a]) = kernel.weights_and_derivatives(c);
        }
        (s, dw)
    }
}

/// `(first + j) mod n` for j < `width`, with at most one division (a 64-bit division costs
/// tens of cycles, several per marker otherwise).
#[inline]
pub(crate) fn periodic_run(first: i64, n: usize, width: usize) -> [usize; MAX_SUPPORT] {
    let mut out = [0; MAX_SUPPORT];
    let mut c = if first >= 0 && (first as usize) < n {
        first as usize
    } else {
        first.rem_euclid(n as i64) as usize
    };
    for o in out.iter_mut().take(width) {
        *o = c;
        c += 1;
        if c == n {
            c = 0;
        }
    }
    out
}

/// Velocity of the wall that a solid node at lattice x (unwrapped, may lie outside the box)
/// belongs to, lattice units: 0 in a tube, the velocity of the nearer wall in a channel (the
/// no-slip value carried by solid nodes).
#[inline]
pub fn wall_velocity(geom: &Geometry, x: i64) -> [f64; 3] {
    match geom.shape {
        Shape::Tube { .. } => [0.0; 3],
        Shape::Channel {
            x_lo,
            x_hi,
            velocity_lo,
            velocity_hi,
        } => {
            if (x as f64) < 0.5 * (x_lo + x_hi) {
                velocity_lo
            } else {
                velocity_hi
            }
        }
    }
}
