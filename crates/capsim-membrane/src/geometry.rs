//! Exact integral geometry of a closed oriented triangle mesh: enclosed volume, surface area,
//! centroid and second moments of the enclosed solid (unit density), by signed tetrahedra.
//!
//! With the tetrahedron (o, x_a, x_b, x_c) for every outward triangle, a local origin o, and
//! r = x − o (physics.md §4; Eberly 2002, "Polyhedral mass properties"):
//!
//! ```text
//!   v_t  = r_a·(r_b × r_c)/6,                     V  = Σ v_t
//!   x̄    = o + Σ v_t (r_a + r_b + r_c)/4 / V
//!   M_ij = Σ v_t/20 [r_a,i r_a,j + r_b,i r_b,j + r_c,i r_c,j + s_i s_j],  s = r_a + r_b + r_c
//!   M'   = M − V (x̄ − o)(x̄ − o)ᵀ                  (second moment about the centroid)
//!   I    = tr(M') 𝟙 − M'                           (inertia tensor, unit density)
//! ```
//! These are exact for the polyhedron. The local origin o (the first node) keeps round-off
//! independent of where the capsule sits in the domain.

use crate::vec3::Vec3;
use serde::Serialize;

/// Volume, centroid and central second moment of the solid bounded by a closed mesh.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Moments {
    /// Enclosed volume V (Δx³); positive for outward orientation.
    pub volume: f64,
    /// Centroid of the enclosed solid (Δx).
    pub centroid: Vec3,
    /// Second moment about the centroid M'_ij = ∫ (x − x̄)_i (x − x̄)_j dV (Δx⁵).
    pub second_moment: [[f64; 3]; 3],
}

impl Moments {
    /// Inertia tensor of the solid at unit density about its centroid, I = tr(M')𝟙 − M' (Δx⁵).
    pub fn inertia_tensor(&self) -> [[f64; 3]; 3] {
        let m = &self.second_moment;
        let tr = m[0][0] + m[1][1] + m[2][2];
        let mut i = [[0.0; 3]; 3];
        for (r, row) in i.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = if r == c { tr } else { 0.0 } - m[r][c];
            }
        }
        i
    }
}

/// Enclosed volume V = Σ_t r_a·(r_b × r_c)/6 (Δx³). Allocation-free, one pass.
pub fn volume(positions: &[Vec3], triangles: &[[usize; 3]]) -> f64 {
    let o = positions.first().copied().unwrap_or(Vec3::ZERO);
    let mut v = 0.0;
    for t in triangles {
        let (a, b, c) = corners(positions, t, o);
        v += a.dot(b.cross(c));
    }
    v / 6.0
}

/// The corners of triangle `t` relative to `o` (the first node, which keeps the products of
/// the volume sums small): the shared first step of the triangle sums here and in the
/// volume module.
#[inline(always)]
pub(crate) fn corners(positions: &[Vec3], t: &[usize; 3], o: Vec3) -> (Vec3, Vec3, Vec3) {
    (
        positions[t[0]] - o,
        positions[t[1]] - o,
        positions[t[2]] - o,
    )
}

/// Enclosed volume and centroid only (cheaper than [`moments`]): `(V, x̄)`.
pub fn volume_centroid(positions: &[Vec3], triangles: &[[usize; 3]]) -> (f64, Vec3) {
    volume_centroid_with(positions, triangles, true)
}

/// [`volume_centroid`]; with `lanes`, four triangles at a time in AVX2 where the CPU has it
/// (the same values bit for bit, see `tri4`).
pub(crate) fn volume_centroid_with(
    positions: &[Vec3],
    triangles: &[[usize; 3]],
    lanes: bool,
) -> (f64, Vec3) {
    let o = positions.first().copied().unwrap_or(Vec3::ZERO);
    let mut v6 = 0.0;
    let mut first = Vec3::ZERO;
    let done = tri4_lanes!(
        lanes,
        crate::tri4::volume_first_moment(positions, triangles, o, &mut v6, &mut first)
    );
    for t in &triangles[done..] {
        let (a, b, c) = corners(positions, t, o);
        let w = a.dot(b.cross(c));
        v6 += w;
        first += (a + b + c) * w;
    }
    // Σ v_t (a+b+c)/4 / V with v_t = w/6 and V = v6/6 → Σ w (a+b+c) / (4 v6).
    (v6 / 6.0, o + first / (4.0 * v6))
}

/// Surface area Σ_t |(x_b − x_a) × (x_c − x_a)|/2 (Δx²).
pub fn area(positions: &[Vec3], triangles: &[[usize; 3]]) -> f64 {
    let mut s = 0.0;
    for t in triangles {
        let (a, b, c) = (positions[t[0]], positions[t[1]], positions[t[2]]);
        s += (b - a).cross(c - a).norm();
    }
    0.5 * s
}

/// The centroid of [`moments`] alone, bit for bit (the same operations in the same order),
/// without the second moment: a third of the work, for the migration tracking of every step.
pub fn centroid(positions: &[Vec3], triangles: &[[usize; 3]]) -> Vec3 {
    centroid_with(positions, triangles, true)
}

/// [`centroid`]; with `lanes`, four triangles at a time in AVX2 where the CPU has it (the
/// same value bit for bit, see `tri4`).
pub(crate) fn centroid_with(positions: &[Vec3], triangles: &[[usize; 3]], lanes: bool) -> Vec3 {
    let o = positions.first().copied().unwrap_or(Vec3::ZERO);
    let mut v = 0.0;
    let mut first = Vec3::ZERO;
    let done = tri4_lanes!(
        lanes,
        crate::tri4::centroid_moment(positions, triangles, o, &mut v, &mut first)
    );
    for t in &triangles[done..] {
        let (a, b, c) = corners(positions, t, o);
        let vt = a.dot(b.cross(c)) / 6.0;
        v += vt;
        first += (a + b + c) * (vt / 4.0);
    }
    o + first / v
}

/// Volume, centroid and central second moment (exact for the polyhedron).
pub fn moments(positions: &[Vec3], triangles: &[[usize; 3]]) -> Moments {
    let o = positions.first().copied().unwrap_or(Vec3::ZERO);
    let mut v = 0.0;
    let mut first = Vec3::ZERO;
    let mut m = [[0.0; 3]; 3];
    for t in triangles {
        let (a, b, c) = corners(positions, t, o);
        let vt = a.dot(b.cross(c)) / 6.0;
        let s = a + b + c;
        v += vt;
        first += s * (vt / 4.0);
        for i in 0..3 {
            for j in i..3 {
                m[i][j] += vt / 20.0 * (a[i] * a[j] + b[i] * b[j] + c[i] * c[j] + s[i] * s[j]);
            }
        }
    }
    let rc = first / v;
    for i in 0..3 {
        for j in i..3 {
            m[i][j] -= v * rc[i] * rc[j];
            m[j][i] = m[i][j];
        }
    }
    Moments {
        volume: v,
        centroid: o + rc,
        second_moment: m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `centroid` is the centroid of `moments` bit for bit, on a perturbed sphere away from
    /// the origin.
    #[test]
    fn centroid_is_the_centroid_of_moments() {
        let m = crate::mesh::Mesh::icosphere(3, 9.0).unwrap();
        let mut x: Vec<Vec3> = m
            .reference
            .iter()
            .map(|&p| p + Vec3::new(31.3, -7.1, 12.9))
            .collect();
        crate::rng::perturb(&mut x, 0.3, 11);
        let (a, b) = (
            centroid(&x, &m.triangles),
            moments(&x, &m.triangles).centroid,
        );
        for k in 0..3 {
            assert_eq!(a[k].to_bits(), b[k].to_bits(), "component {k}");
        }
    }

    /// Unit cube [0,1]³ as 12 outward triangles.
    pub(crate) fn cube() -> (Vec<Vec3>, Vec<[usize; 3]>) {
        let p: Vec<Vec3> = (0..8)
            .map(|i| Vec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let mut t = Vec::new();
        for q in quads {
            t.push([q[0], q[1], q[2]]);
            t.push([q[0], q[2], q[3]]);
        }
        (p, t)
    }

    #[test]
    fn cube_moments_are_exact() {
        let (mut p, t) = cube();
        for x in p.iter_mut() {
            *x += Vec3::new(10.0, -3.0, 7.0);
        }
        let m = moments(&p, &t);
        // Integers and simple fractions: round-off only (1e-14).
        assert!((m.volume - 1.0).abs() < 1e-14, "V = {}", m.volume);
        assert!((area(&p, &t) - 6.0).abs() < 1e-14);
        assert!((m.centroid - Vec3::new(10.5, -2.5, 7.5)).max_abs() < 1e-13);
        let inertia = m.inertia_tensor();
        for (i, row) in inertia.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                // Unit cube about its centre: I = (1/6) 𝟙.
                let want = if i == j { 1.0 / 6.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-13, "I[{i}][{j}] = {v}");
            }
        }
    }
}
