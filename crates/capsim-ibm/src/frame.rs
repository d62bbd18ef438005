//! A box of lattice nodes around the markers' kernel support: the frame of the interpolation's
//! velocity cache and of the spreading's accumulation buffer.
//!
//! # Why a box
//! The capsule's support fits in a box of (d0 + 4 + 2·[`MARGIN`])³ nodes (64 000 at d0 = 32)
//! while the lattice has 1.4 million box nodes: per-node data of the box stays in L2, and a
//! row of the box is a contiguous run of the lattice (x is never periodic). The box is kept
//! across steps while the support stays inside it (a capsule moves ≪ 1 Δx per step) and
//! rebuilt around the current markers otherwise.
//!
//! # Periodic axes
//! Box coordinates are offsets from a wrapped origin, `l = (c − o) mod n`; on a periodic axis
//! the box covers at most the whole period (so two unwrapped coordinates never occupy two
//! entries for one node), on a bounded axis it is clamped to `0..n`.

use capsim_lattice::{Geometry, Shape};
use capsim_membrane::Vec3;

use crate::kernel::{Kernel, MAX_SUPPORT};
use crate::stencil::{periodic_run, OUTSIDE};

/// Extra nodes on each side of the support box, so that the box survives a few steps of
/// capsule motion and the sub-Δx moves of the Runge–Kutta stages.
pub(crate) const MARGIN: i64 = 2;

/// Lattice size and periodicity per axis.
#[inline]
pub(crate) fn axes(geom: &Geometry) -> ([usize; 3], [bool; 3]) {
    let y_periodic = matches!(geom.shape, Shape::Channel { .. });
    ([geom.nx, geom.ny, geom.nz], [false, y_periodic, true])
}

/// First support index per axis of a marker at `p` (as [`Kernel::weights`]). The `+ 1`
/// saturates, so an infinite coordinate (a blow-up, refused later by the position checks)
/// gives `i64::MAX` instead of overflowing.
#[inline]
pub(crate) fn first(kernel: Kernel, p: Vec3) -> [i64; 3] {
    let h = kernel.half_width();
    [p.x, p.y, p.z].map(|c| crate::kernel::floor_i64(c - h).saturating_add(1))
}

/// The z-planes that the kernel support of `positions` touches: `(first, count)`, the first
/// plane wrapped into `0..nz`. `None` without markers or when the support spans the whole
/// period. Interpolation reads and spreading writes the fluid only in these planes.
pub fn support_planes(
    kernel: Kernel,
    geom: &Geometry,
    positions: &[Vec3],
) -> Option<(usize, usize)> {
    support_range(kernel, geom, positions, 2)
}

/// The lattice coordinates along `axis` (0 = x, 1 = y, 2 = z) that the kernel support of
/// `positions` touches: `(first, count)`, the first wrapped into `0..n` (n the box size along
/// that axis), so the range may wrap around a periodic axis. `None` without markers or when
/// the support spans the whole box along that axis. [`support_planes`] is `axis` 2.
pub fn support_range(
    kernel: Kernel,
    geom: &Geometry,
    positions: &[Vec3],
    axis: usize,
) -> Option<(usize, usize)> {
    // The first support index ⌊c − h⌋ + 1 is non-decreasing in c (the rounded difference and
    // the floor both are), so its extremes are those of the extreme coordinates: one
    // comparison per marker instead of a floor (session 15: 0.36 M instructions per step at
    // d0 = 32 before). Non-finite coordinates take the marker-by-marker loop, whose
    // saturated and NaN floors are part of the range.
    let (mut cmin, mut cmax, mut finite) = (f64::INFINITY, f64::NEG_INFINITY, true);
    for p in positions {
        let c = p[axis];
        finite &= c.is_finite();
        cmin = cmin.min(c);
        cmax = cmax.max(c);
    }
    let (lo, hi) = if finite {
        let at = |c: f64| first(kernel, Vec3::new(c, c, c))[axis];
        if positions.is_empty() {
            (i64::MAX, i64::MIN)
        } else {
            (at(cmin), at(cmax))
        }
    } else {
        positions
            .iter()
            .map(|&p| first(kernel, p)[axis])
            .fold((i64::MAX, i64::MIN), |(lo, hi), c| (lo.min(c), hi.max(c)))
    };
    let n = [geom.nx, geom.ny, geom.nz][axis] as i64;
    let count = hi.checked_sub(lo)? + kernel.support() as i64;
    (count < n).then(|| (lo.rem_euclid(n) as usize, count as usize))
}

/// Origin and extent of a box of lattice nodes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Frame {
    /// Wrapped origin per axis.
    pub origin: [usize; 3],
    /// Nodes per axis (all 0 before the first fit).
    pub extent: [usize; 3],
}

impl Frame {
    /// The box around the support of `positions` plus [`MARGIN`] (empty without markers).
    pub fn fit(kernel: Kernel, geom: &Geometry, positions: &[Vec3]) -> Frame {
        let mut frame = Frame::default();
        if positions.is_empty() {
            return frame;
        }
        let (size, periodic) = axes(geom);
        let w = kernel.support() as i64;
        let mut lo = [i64::MAX; 3];
        let mut hi = [i64::MIN; 3];
        for &p in positions {
            let f = first(kernel, p);
            for a in 0..3 {
                lo[a] = lo[a].min(f[a]);
                hi[a] = hi[a].max(f[a] + w - 1);
            }
        }
        for a in 0..3 {
            let n = size[a] as i64;
            let (l, h) = (lo[a] - MARGIN, hi[a] + MARGIN);
            if periodic[a] {
                if h - l + 1 >= n {
                    frame.origin[a] = 0;
                    frame.extent[a] = size[a];
                } else {
                    frame.origin[a] = l.rem_euclid(n) as usize;
                    frame.extent[a] = (h - l + 1) as usize;
                }
            } else {
                let (l, h) = (l.max(0), h.min(n - 1));
                frame.origin[a] = l as usize;
                frame.extent[a] = if h >= l { (h - l + 1) as usize } else { 0 };
            }
        }
        frame
    }

    /// Number of nodes in the box.
    #[inline]
    pub fn len(&self) -> usize {
        self.extent.iter().product()
    }

    /// True before the first fit (or without markers).
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Box coordinate of lattice coordinate `c` on `axis` (lattice size `n`), or `None`
    /// outside the box.
    #[inline]
    pub fn local(&self, axis: usize, c: usize, n: usize) -> Option<usize> {
        let o = self.origin[axis];
        let l = if c >= o { c - o } else { c + n - o };
        (l < self.extent[axis]).then_some(l)
    }

    /// Lattice coordinate of box coordinate `l` on `axis` (lattice size `n`).
    #[inline]
    pub fn lattice(&self, axis: usize, l: usize, n: usize) -> usize {
        let c = self.origin[axis] + l;
        if c >= n {
            c - n
        } else {
            c
        }
    }

    /// Box coordinates of the support of a marker whose first support node is `f`
    /// (unwrapped lattice coordinates) with `width` nodes per axis: [`OUTSIDE`] for a
    /// bounded coordinate outside the lattice, `None` when a lattice node of the support is
    /// not in the box.
    ///
    /// Every axis whose support lies inside the lattice and inside the box without a wrap of
    /// either (almost every marker) takes l = l0 + i directly; the others the general loop
    /// ([`Frame::support_general`]), with the same result (test
    /// `support_fast_path_is_the_general_loop`). Session 13: it is computed three times per
    /// marker and step (marking, interpolation, spreading).
    #[inline(always)]
    pub fn support(
        &self,
        geom: &Geometry,
        f: [i64; 3],
        width: usize,
    ) -> Option<[[usize; MAX_SUPPORT]; 3]> {
        let Some(l0) = self.support_start(geom, f, width) else {
            return self.support_general(geom, f, width);
        };
        let mut l = [[OUTSIDE; MAX_SUPPORT]; 3];
        for a in 0..3 {
            for (i, li) in l[a].iter_mut().take(width).enumerate() {
                *li = l0[a] + i;
            }
        }
        Some(l)
    }

    /// The first box coordinate per axis of the support of [`Frame::support`] when every
    /// axis takes its fast path (the support's box coordinates are then `l0 + i`, all of
    /// them in the lattice and in the box, i < `width`); `None` when an axis needs the
    /// general loop.
    #[inline(always)]
    pub fn support_start(&self, geom: &Geometry, f: [i64; 3], width: usize) -> Option<[usize; 3]> {
        let (size, periodic) = axes(geom);
        let mut l = [0usize; 3];
        for a in 0..3 {
            let n = size[a] as i64;
            // The first lattice coordinate (wrapped on a periodic axis, without a division
            // in the common case), then its box coordinate.
            let c0 = if (0..n).contains(&f[a]) {
                f[a]
            } else if periodic[a] {
                f[a].rem_euclid(n)
            } else {
                return None;
            };
            let (o, e) = (self.origin[a] as i64, self.extent[a] as i64);
            let w = width as i64;
            let l0 = if c0 >= o {
                c0 - o
            } else if c0 + w <= o {
                c0 + n - o
            } else {
                return None;
            };
            if c0 + w > n || l0 + w > e {
                return None;
            }
            l[a] = l0 as usize;
        }
        Some(l)
    }

    /// [`Frame::support`] node by node, for any support (bounded coordinates outside the
    /// lattice, wraps of the lattice or the box).
    pub(crate) fn support_general(
        &self,
        geom: &Geometry,
        f: [i64; 3],
        width: usize,
    ) -> Option<[[usize; MAX_SUPPORT]; 3]> {
        let (size, periodic) = axes(geom);
        let mut l = [[OUTSIDE; MAX_SUPPORT]; 3];
        for a in 0..3 {
            let n = size[a] as i64;
            let wrapped = if periodic[a] {
                periodic_run(f[a], size[a], width)
            } else {
                [0; MAX_SUPPORT]
            };
            for i in 0..width {
                let c = if periodic[a] {
                    wrapped[i]
                } else if (0..n).contains(&(f[a] + i as i64)) {
                    (f[a] + i as i64) as usize
                } else {
                    continue;
                };
                l[a][i] = self.local(a, c, size[a])?;
            }
        }
        Some(l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `support_range` from the extreme coordinates is the marker-by-marker range: markers
    /// on and beside the kernel's half-integer edges, negative and wrapped coordinates, every
    /// kernel and axis, and non-finite coordinates (the per-marker loop's saturated floors).
    #[test]
    fn support_range_from_extremes_is_the_marker_loop() {
        let geom = Geometry::tube(9.0, [0.0; 2], 40).unwrap();
        let by_marker = |kernel: Kernel, positions: &[Vec3], axis: usize| {
            let (mut lo, mut hi) = (i64::MAX, i64::MIN);
            for &p in positions {
                lo = lo.min(first(kernel, p)[axis]);
                hi = hi.max(first(kernel, p)[axis]);
            }
            let n = [geom.nx, geom.ny, geom.nz][axis] as i64;
            let count = hi.checked_sub(lo)? + kernel.support() as i64;
            (count < n).then(|| (lo.rem_euclid(n) as usize, count as usize))
        };
        let mut seed = 12345_u64;
        let mut rand = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut checked = 0;
        for kernel in [Kernel::Peskin4, Kernel::Roma3, Kernel::Hat2] {
            for case in 0..40 {
                let mut pts: Vec<Vec3> = (0..1 + case % 7)
                    .map(|_| {
                        let mut c = |scale: f64| (rand() - 0.3) * scale;
                        Vec3::new(c(20.0), c(20.0), c(70.0))
                    })
                    .collect();
                if case % 5 == 0 {
                    // On the edges: c − h an integer, and just below.
                    let h = kernel.half_width();
                    pts.push(Vec3::new(4.0 + h, 3.0 + h, -2.0 + h));
                    pts.push(Vec3::new(f64::from_bits((4.0 + h).to_bits() - 1), 3.0, 1.0));
                }
                if case == 7 {
                    pts.push(Vec3::new(f64::NAN, f64::INFINITY, 3.0));
                }
                for axis in 0..3 {
                    assert_eq!(
                        support_range(kernel, &geom, &pts, axis),
                        by_marker(kernel, &pts, axis),
                        "{kernel:?} case {case} axis {axis}"
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(support_range(Kernel::Peskin4, &geom, &[], 2), None);
        assert_eq!(checked, 360);
    }

    /// The fast path of `Frame::support` gives the general loop's result for every first
    /// index around the box and the lattice (inside, across the box's edges and origin,
    /// across the periodic seam, outside the bounded axes), several boxes, widths 2–4, in a
    /// tube (z periodic) and a channel (y and z periodic).
    #[test]
    fn support_fast_path_is_the_general_loop() {
        let tube = Geometry::tube(6.0, [0.3, 0.2], 10).unwrap();
        let channel = Geometry::channel(9, 8, 10, [0.0; 3], [0.0; 3]).unwrap();
        let mut checked = 0;
        for geom in [&tube, &channel] {
            let (size, _) = axes(geom);
            for (origin, extent) in [
                ([2, 1, 0], [7, 9, 10]),
                ([0, 0, 7], [size[0], size[1], 6]),
                ([3, 5, 8], [6, 4, 5]),
            ] {
                let frame = Frame { origin, extent };
                for width in 2..=4 {
                    for fx in -3..size[0] as i64 + 2 {
                        for fy in -3..size[1] as i64 + 2 {
                            for fz in -13..size[2] as i64 + 13 {
                                let f = [fx, fy, fz];
                                assert_eq!(
                                    frame.support(geom, f, width),
                                    frame.support_general(geom, f, width),
                                    "{origin:?} {extent:?} {f:?} {width}"
                                );
                                checked += 1;
                            }
                        }
                    }
                }
            }
        }
        assert!(checked > 10_000);
    }
}
