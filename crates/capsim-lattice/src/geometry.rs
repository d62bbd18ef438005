//! Fluid domains on the lattice: the fluid mask, the fluid span of every lattice
//! row, and the wall links with their exact wall-distance fractions q.
//!
//! Nodes sit at integer coordinates (x, y, z), natural index
//! `n = x + nx·(y + ny·z)`. The x direction is always bounded by solid nodes
//! (at least one solid layer at x = 0 and x = nx − 1); y and z are periodic
//! (for a tube the y direction is also bounded, so its periodicity is never
//! used). Every lattice row (fixed y, z) holds one contiguous fluid span, which
//! is what the sweep kernel iterates over: solid nodes cost nothing.

use crate::d3q19::{opposite, C, Q};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Errors when building a domain.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum GeometryError {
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
    /// A lattice row has fluid in two pieces (the sweep needs convex rows).
    #[error("lattice row y = {y}, z = {z} has more than one fluid span; the domain must be convex along x")]
    NonConvexRow {
        /// Row y.
        y: usize,
        /// Row z.
        z: usize,
    },
}

/// The shape of the fluid region.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// Circular tube along z: fluid where (x − ax)² + (y − ay)² < R².
    Tube {
        /// Radius R in lattice units (any positive real, not necessarily a multiple of Δx).
        radius: f64,
        /// Axis position (ax, ay) in lattice coordinates.
        axis: [f64; 2],
    },
    /// Plane channel between walls normal to x at `x_lo` and `x_hi`, periodic in y and z.
    /// The walls may slide (simple shear): velocities in lattice units.
    Channel {
        /// Lower wall position.
        x_lo: f64,
        /// Upper wall position.
        x_hi: f64,
        /// Velocity of the wall at `x_lo`.
        velocity_lo: [f64; 3],
        /// Velocity of the wall at `x_hi`.
        velocity_hi: [f64; 3],
    },
}

/// How links that cross the wall are treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WallRule {
    /// Linear interpolated bounce-back (Bouzidi, Firdaouss & Lallemand 2001,
    /// Phys. Fluids 13, 3452) with the exact wall distance q of each link, plus the
    /// force correction that removes its τ-dependence under TRT (see `kernel` docs).
    #[default]
    Bouzidi,
    /// The original linear interpolated bounce-back without the force correction:
    /// its error grows with τ (kept for comparison).
    BouzidiPlain,
    /// Halfway bounce-back: the wall is taken half-way along every cut link.
    Halfway,
    /// Central linear interpolation (CLI) of Ginzburg, Verhaeghe & d'Humières (2008,
    /// Commun. Comput. Phys. 3, 427) plus its parabolic correction: the wall residual of
    /// CLI (which depends on Λ only) is removed with the local Guo source and, for the
    /// curvature along the link, the force balance of the undisturbed flow (see `kernel`
    /// docs and `docs/fluid.md`). Exact for force-driven Poiseuille flow at any τ. Links
    /// whose second fluid node m + c_i is solid fall back to the `Bouzidi` rule. Not the
    /// default: two near-wall coupled capsule tests diverge with it (docs/fluid.md).
    Cli,
    /// CLI without the parabolic correction (kept for comparison): its wall residual depends
    /// on Λ only, not on τ, but is second order in 1/R.
    CliPlain,
}

/// One lattice link from a fluid node into the wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallLink {
    /// Natural index of the fluid node m.
    pub node: usize,
    /// Direction i of the *incoming* population at m (c_i points from the wall into the fluid):
    /// the node m − c_i is solid.
    pub dir: usize,
    /// Fraction q ∈ (0, 1] of the link m → m − c_i that lies in the fluid.
    pub q: f64,
    /// Whether m + c_i (the next node away from the wall) is fluid.
    pub next_is_fluid: bool,
    /// Velocity of the wall where the link cuts it (lattice units).
    pub wall_velocity: [f64; 3],
    /// A link across the mirror plane of a half domain ([`Geometry::mirrored_y`]), not
    /// into a wall: its incoming population is the mirror image of one that a fluid node
    /// sends, and `q`, `wall_velocity` are unused.
    pub mirror: bool,
}

/// The fluid span [x0, x1) of one lattice row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowSpan {
    /// Row y.
    pub y: usize,
    /// Row z.
    pub z: usize,
    /// First fluid x.
    pub x0: usize,
    /// One past the last fluid x.
    pub x1: usize,
}

/// A fluid domain discretized on the lattice.
#[derive(Debug, Clone)]
pub struct Geometry {
    /// Box size along x.
    pub nx: usize,
    /// Box size along y.
    pub ny: usize,
    /// Box size along z (periodic).
    pub nz: usize,
    /// The continuous shape.
    pub shape: Shape,
    /// Fluid mask in natural index order.
    pub fluid: Vec<bool>,
    /// Fluid span of every row that has fluid, ordered by (z, y).
    pub rows: Vec<RowSpan>,
    /// Links that cross the wall.
    pub links: Vec<WallLink>,
    /// Number of fluid nodes.
    pub fluid_count: usize,
    /// The mirror row of a half domain ([`Geometry::mirrored_y`]): the domain is the part
    /// y ≥ j of a shape symmetric about the lattice row y = j; `None` for a whole domain.
    pub mirror_y: Option<usize>,
}

impl Geometry {
    /// A tube of radius `radius` along z, `nz` nodes long (periodic), with its axis
    /// offset by `axis_offset` ∈ [0, 1)² from a lattice node so that links cut the wall
    /// at generic distances.
    pub fn tube(radius: f64, axis_offset: [f64; 2], nz: usize) -> Result<Self, GeometryError> {
        if !(radius.is_finite() && (1.0..=4096.0).contains(&radius)) {
            return Err(GeometryError::OutOfRange {
                name: "radius",
                value: radius,
                allowed: "[1, 4096] lattice units",
            });
        }
        for &o in &axis_offset {
            if !(0.0..1.0).contains(&o) {
                return Err(GeometryError::OutOfRange {
                    name: "axis_offset",
                    value: o,
                    allowed: "[0, 1)",
                });
            }
        }
        check_nz(nz)?;
        let ax = radius + 1.0 + axis_offset[0];
        let ay = radius + 1.0 + axis_offset[1];
        let nx = (ax + radius).ceil() as usize + 2;
        let ny = (ay + radius).ceil() as usize + 2;
        Self::build(
            nx,
            ny,
            nz,
            Shape::Tube {
                radius,
                axis: [ax, ay],
            },
        )
    }

    /// A plane channel of `width` fluid nodes between two walls normal to x placed
    /// half-way between the last fluid and the first solid node, `ny` × `nz` periodic.
    pub fn channel(
        width: usize,
        ny: usize,
        nz: usize,
        velocity_lo: [f64; 3],
        velocity_hi: [f64; 3],
    ) -> Result<Self, GeometryError> {
        if !(2..=4096).contains(&width) {
            return Err(GeometryError::OutOfRange {
                name: "width",
                value: width as f64,
                allowed: "[2, 4096] nodes",
            });
        }
        check_nz(ny)?;
        check_nz(nz)?;
        let nx = width + 2;
        Self::build(
            nx,
            ny,
            nz,
            Shape::Channel {
                x_lo: 0.5,
                x_hi: width as f64 + 0.5,
                velocity_lo,
                velocity_hi,
            },
        )
    }

    /// Natural index of node (x, y, z).
    #[inline(always)]
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x + self.nx * (y + self.ny * z)
    }

    /// Number of nodes in the box (fluid and solid).
    pub fn box_nodes(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// Coordinates of the node n.
    pub fn coords(&self, n: usize) -> [usize; 3] {
        let x = n % self.nx;
        let y = (n / self.nx) % self.ny;
        let z = n / (self.nx * self.ny);
        [x, y, z]
    }

    /// Neighbour of `n` along `c_dir · sign` (periodic in y, z; x must stay in the box).
    #[inline]
    pub fn neighbor(&self, n: usize, dir: usize, sign: i32) -> usize {
        let [x, y, z] = self.coords(n);
        self.neighbor_xyz(x, y, z, dir, sign)
    }

    /// Neighbour of node (x, y, z) along `c_dir · sign`, without division.
    #[inline]
    pub fn neighbor_xyz(&self, x: usize, y: usize, z: usize, dir: usize, sign: i32) -> usize {
        let c = C[dir];
        let step = |v: usize, d: i32, n: usize| -> usize {
            match d * sign {
                0 => v,
                1 => {
                    if v + 1 == n {
                        0
                    } else {
                        v + 1
                    }
                }
                _ => {
                    if v == 0 {
                        n - 1
                    } else {
                        v - 1
                    }
                }
            }
        };
        let xx = (x as i64 + (sign * c[0]) as i64) as usize;
        debug_assert!(xx < self.nx);
        self.index(xx, step(y, c[1], self.ny), step(z, c[2], self.nz))
    }

    /// Whether the continuous point (x, y) is inside the fluid (the shape is z-invariant).
    pub fn inside(&self, x: f64, y: f64) -> bool {
        match self.shape {
            Shape::Tube { radius, axis } => {
                let dx = x - axis[0];
                let dy = y - axis[1];
                dx * dx + dy * dy < radius * radius
            }
            Shape::Channel { x_lo, x_hi, .. } => x > x_lo && x < x_hi,
        }
    }

    /// The half y ≥ j of this tube, with a mirror (specular) plane on the lattice row
    /// y = j through the axis: "model only what a scene needs" for a scene that is
    /// symmetric about that plane (a capsule whose centre and mesh lie symmetric to it, in a
    /// flow along z). The nodes of row j are fluid nodes of the half domain (they are their
    /// own mirror image); the rows y < j become solid.
    ///
    /// Mirror symmetry u(x, 2j − y, z) = (ux, −uy, uz)(x, y, z) means the population that
    /// streams into a node m of row j along c_i (c_iy = +1) from the missing node
    /// s = m − c_i is the mirror image of the one the fluid node s' = (s_x, 2j − s_y, s_z)
    /// sends along c_i' (c_i' = c_i with c_y flipped): f_i(m, t+1) = f*_i'(s', t), one copy
    /// per link, no interpolation. These links are listed with `mirror: true` (in node
    /// order with the wall links). Wall links of nodes y ≥ j are kept as they are, and where
    /// their second node m + c_i lies below the plane it keeps `next_is_fluid` (the lattice
    /// reads its mirror image).
    ///
    /// The whole domain is recovered by reflection, so every value of the half domain is
    /// that of the whole one up to round-off (test `mirrored_tube_flow_equals_the_whole_tube`
    /// in `fluid`). Errors unless the shape is a tube whose axis lies on a lattice row.
    pub fn mirrored_y(&self) -> Result<Geometry, GeometryError> {
        let ay = match self.shape {
            Shape::Tube { axis, .. } => axis[1],
            Shape::Channel { .. } => {
                return Err(GeometryError::OutOfRange {
                    name: "mirror symmetry of a channel",
                    value: 0.0,
                    allowed: "tube geometries only",
                })
            }
        };
        let j = ay.round();
        if self.mirror_y.is_some() || (ay - j).abs() > 1e-9 || j < 1.0 {
            return Err(GeometryError::OutOfRange {
                name: "tube axis y for mirror symmetry",
                value: ay,
                allowed: "an integer lattice row (the axis on a row of nodes: an integer radius with a zero axis offset)",
            });
        }
        let j = j as usize;
        let mut g = self.clone();
        g.mirror_y = Some(j);
        for n in 0..g.fluid.len() {
            if g.coords(n)[1] < j {
                g.fluid[n] = false;
            }
        }
        g.fluid_count = g.fluid.iter().filter(|&&b| b).count();
        g.rows.retain(|r| r.y >= j);
        g.links.retain(|l| self.coords(l.node)[1] >= j);
        for r in g.rows.iter().filter(|r| r.y == j) {
            for x in r.x0..r.x1 {
                let m = g.index(x, j, r.z);
                for dir in (1..Q).filter(|&d| C[d][1] == 1) {
                    let s = g.neighbor_xyz(x, j, r.z, dir, -1);
                    if self.fluid[s] {
                        g.links.push(WallLink {
                            node: m,
                            dir,
                            q: 0.5,
                            next_is_fluid: true,
                            wall_velocity: [0.0; 3],
                            mirror: true,
                        });
                    }
                }
            }
        }
        g.links.sort_by_key(|l| (l.node, l.dir));
        Ok(g)
    }

    /// The mirror image across the row `j` of node `n` (whose y must be ≤ 2j).
    #[inline]
    pub fn mirror_node(&self, n: usize, j: usize) -> usize {
        let [x, y, z] = self.coords(n);
        self.index(x, 2 * j - y, z)
    }

    fn build(nx: usize, ny: usize, nz: usize, shape: Shape) -> Result<Self, GeometryError> {
        let mut g = Geometry {
            nx,
            ny,
            nz,
            shape,
            fluid: vec![false; nx * ny * nz],
            rows: Vec::new(),
            links: Vec::new(),
            fluid_count: 0,
            mirror_y: None,
        };
        // The shape is z-invariant: compute one cross-section.
        let mut section = vec![false; nx * ny];
        for y in 0..ny {
            for x in 0..nx {
                section[x + nx * y] = g.inside(x as f64, y as f64);
            }
        }
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    g.fluid[x + nx * (y + ny * z)] = section[x + nx * y];
                }
            }
        }
        g.fluid_count = g.fluid.iter().filter(|&&b| b).count();
        for z in 0..nz {
            for y in 0..ny {
                let row = &section[nx * y..nx * (y + 1)];
                let Some(x0) = row.iter().position(|&b| b) else {
                    continue;
                };
                let x1 = x0 + row[x0..].iter().take_while(|&&b| b).count();
                if row[x1..].iter().any(|&b| b) {
                    return Err(GeometryError::NonConvexRow { y, z });
                }
                debug_assert!(x0 >= 1 && x1 < nx, "solid margin along x is required");
                g.rows.push(RowSpan { y, z, x0, x1 });
            }
        }
        for n in 0..g.fluid.len() {
            if !g.fluid[n] {
                continue;
            }
            let [x, y, z] = g.coords(n);
            for dir in 1..Q {
                let s = g.neighbor_xyz(x, y, z, dir, -1);
                if g.fluid[s] {
                    continue;
                }
                let next = g.neighbor_xyz(x, y, z, dir, 1);
                let (q, wall_velocity) = g.wall_fraction(n, opposite(dir));
                g.links.push(WallLink {
                    node: n,
                    dir,
                    q,
                    next_is_fluid: g.fluid[next],
                    wall_velocity,
                    mirror: false,
                });
            }
        }
        Ok(g)
    }

    /// Fraction q of the link from fluid node `n` along c_`toward` that lies in the fluid,
    /// and the wall velocity there.
    fn wall_fraction(&self, n: usize, toward: usize) -> (f64, [f64; 3]) {
        let [x, y, _] = self.coords(n);
        let (px, py) = (x as f64, y as f64);
        let d = C[toward];
        let (dx, dy) = (d[0] as f64, d[1] as f64);
        match self.shape {
            Shape::Tube { radius, axis } => {
                // |p + t d − a|² = R², the root with t > 0 (p is inside, p + d outside).
                let (ex, ey) = (px - axis[0], py - axis[1]);
                let a = dx * dx + dy * dy;
                let b = 2.0 * (ex * dx + ey * dy);
                let c = ex * ex + ey * ey - radius * radius;
                let t = (-b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
                (t.clamp(f64::MIN_POSITIVE, 1.0), [0.0; 3])
            }
            Shape::Channel {
                x_lo,
                x_hi,
                velocity_lo,
                velocity_hi,
            } => {
                if dx < 0.0 {
                    ((px - x_lo) / -dx, velocity_lo)
                } else {
                    ((x_hi - px) / dx, velocity_hi)
                }
            }
        }
    }
}

fn check_nz(n: usize) -> Result<(), GeometryError> {
    if (1..=1 << 16).contains(&n) {
        Ok(())
    } else {
        Err(GeometryError::OutOfRange {
            name: "periodic length",
            value: n as f64,
            allowed: "[1, 65536] nodes",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tube_area_and_wall_distances_are_exact() {
        let r = 16.5;
        let g = Geometry::tube(r, [0.3137, 0.2718], 2).unwrap();
        // Fluid nodes per cross-section approximate πR² (lattice-point count, Gauss circle error ~R).
        let per_section = g.fluid_count as f64 / 2.0;
        let area = std::f64::consts::PI * r * r;
        assert!(
            (per_section - area).abs() < 2.0 * r,
            "{per_section} vs {area}"
        );
        let Shape::Tube { axis, .. } = g.shape else {
            unreachable!()
        };
        for l in &g.links {
            assert!(l.q > 0.0 && l.q <= 1.0);
            // The wall point lies on the circle.
            let [x, y, _] = g.coords(l.node);
            let d = C[opposite(l.dir)];
            let wx = x as f64 + l.q * d[0] as f64 - axis[0];
            let wy = y as f64 + l.q * d[1] as f64 - axis[1];
            assert!(((wx * wx + wy * wy).sqrt() - r).abs() < 1e-12);
            // Links never run along the axis.
            assert!(d[0] != 0 || d[1] != 0);
        }
        // Every row has a contiguous span with a solid margin.
        for row in &g.rows {
            assert!(row.x0 >= 1 && row.x1 < g.nx);
        }
    }

    #[test]
    fn channel_links_sit_half_way() {
        let g = Geometry::channel(6, 3, 2, [0.0; 3], [0.0; 3]).unwrap();
        assert_eq!(g.fluid_count, 6 * 3 * 2);
        for l in &g.links {
            assert!((l.q - 0.5).abs() < 1e-15);
        }
        // 5 links per wall node per wall: 2 walls × 3 × 2 nodes × 5.
        assert_eq!(g.links.len(), 2 * 3 * 2 * 5);
    }

    #[test]
    fn bad_sizes_are_rejected_by_name() {
        let e = Geometry::tube(0.5, [0.0, 0.0], 4).unwrap_err();
        assert!(e.to_string().contains("radius = 0.5"));
        assert!(Geometry::tube(8.0, [1.2, 0.0], 4).is_err());
        assert!(Geometry::tube(8.0, [0.0, 0.0], 0).is_err());
    }
}
