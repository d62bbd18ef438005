//! The triangle sums of the volume correction and the centroid, and the forces of the
//! elastic elements and bending hinges, four at a time in AVX2 lanes (session 15).
//!
//! No closure is handed to a library function in the lane code (`std::array::from_fn`,
//! `map`): the closure then runs inside that function, which is not compiled with AVX2, so
//! the intrinsics called in it are not inlined (callgrind showed `core::array::try_from_fn`
//! and `_mm256_i64gather_pd` as calls). Closures called directly here are fine.
//!
//! Each lane computes one triangle's terms with the operations of the scalar code in
//! [`crate::geometry`] and [`crate::volume`], in the same order (no fused multiply–add:
//! Rust never contracts `a * b + c`), so every term is the scalar term bit for bit. The terms
//! are then added to the sums lane by lane, in triangle order, as the scalar loop adds them:
//! the sums, the gradient and the centroid are the scalar ones bit for bit (tests in
//! `volume.rs` and `geometry.rs`). What the lanes save is the per-triangle arithmetic (the
//! cross and dot products and the divisions by 6, about 60–110 scalar operations per triangle
//! and pass); the additions into the sums stay serial. A remainder of fewer than four
//! triangles takes the scalar code.
//!
//! Node coordinates are loaded from the `repr(C)` [`Vec3`] array one node at a time and
//! transposed into lanes, after each node index was checked against the array length (an
//! index out of range panics, as the scalar indexing does).

use crate::vec3::Vec3;
use std::arch::x86_64::*;

/// Whether the lanes are used: the CPU has AVX2, and `CAPSIM_MEMBRANE_LANES=off` (a switch
/// for comparisons, read once) does not turn them off.
#[inline]
pub(crate) fn available() -> bool {
    static USE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *USE.get_or_init(|| {
        std::arch::is_x86_feature_detected!("avx2")
            && std::env::var("CAPSIM_MEMBRANE_LANES").as_deref() != Ok("off")
    })
}

/// Four 3-vectors, one per lane.
#[derive(Clone, Copy)]
struct V3 {
    x: __m256d,
    y: __m256d,
    z: __m256d,
}

#[inline(always)]
unsafe fn sub(a: V3, b: V3) -> V3 {
    V3 {
        x: _mm256_sub_pd(a.x, b.x),
        y: _mm256_sub_pd(a.y, b.y),
        z: _mm256_sub_pd(a.z, b.z),
    }
}

#[inline(always)]
unsafe fn add(a: V3, b: V3) -> V3 {
    V3 {
        x: _mm256_add_pd(a.x, b.x),
        y: _mm256_add_pd(a.y, b.y),
        z: _mm256_add_pd(a.z, b.z),
    }
}

/// `a * s` per lane ([`Vec3`]'s `Mul<f64>`).
#[inline(always)]
unsafe fn scale(a: V3, s: __m256d) -> V3 {
    V3 {
        x: _mm256_mul_pd(a.x, s),
        y: _mm256_mul_pd(a.y, s),
        z: _mm256_mul_pd(a.z, s),
    }
}

/// `a / s` per lane ([`Vec3`]'s `Div<f64>`).
#[inline(always)]
unsafe fn div(a: V3, s: __m256d) -> V3 {
    V3 {
        x: _mm256_div_pd(a.x, s),
        y: _mm256_div_pd(a.y, s),
        z: _mm256_div_pd(a.z, s),
    }
}

/// [`Vec3::cross`] per lane, the same products and differences.
#[inline(always)]
unsafe fn cross(a: V3, o: V3) -> V3 {
    V3 {
        x: _mm256_sub_pd(_mm256_mul_pd(a.y, o.z), _mm256_mul_pd(a.z, o.y)),
        y: _mm256_sub_pd(_mm256_mul_pd(a.z, o.x), _mm256_mul_pd(a.x, o.z)),
        z: _mm256_sub_pd(_mm256_mul_pd(a.x, o.y), _mm256_mul_pd(a.y, o.x)),
    }
}

/// [`Vec3::dot`] per lane: (x x' + y y') + z z'.
#[inline(always)]
unsafe fn dot(a: V3, o: V3) -> __m256d {
    _mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(a.x, o.x), _mm256_mul_pd(a.y, o.y)),
        _mm256_mul_pd(a.z, o.z),
    )
}

#[inline(always)]
unsafe fn splat(v: Vec3) -> V3 {
    V3 {
        x: _mm256_set1_pd(v.x),
        y: _mm256_set1_pd(v.y),
        z: _mm256_set1_pd(v.z),
    }
}

#[inline(always)]
unsafe fn lanes(v: __m256d) -> [f64; 4] {
    let mut out = [0.0; 4];
    _mm256_storeu_pd(out.as_mut_ptr(), v);
    out
}

#[inline(always)]
unsafe fn lanes3(v: V3) -> [[f64; 4]; 3] {
    [lanes(v.x), lanes(v.y), lanes(v.z)]
}

/// The node indices of corner `c` of triangles `t .. t + 4`, checked against `n` (panics as
/// the scalar indexing would).
#[inline(always)]
fn corner_nodes(triangles: &[[usize; 3]], t: usize, c: usize, n: usize) -> [usize; 4] {
    checked(
        [
            triangles[t][c],
            triangles[t + 1][c],
            triangles[t + 2][c],
            triangles[t + 3][c],
        ],
        n,
    )
}

/// Four node indices, each checked against `n` (panics as the scalar indexing would).
#[inline(always)]
fn checked(i: [usize; 4], n: usize) -> [usize; 4] {
    for &k in &i {
        assert!(k < n, "node index {k} out of range for {n} nodes");
    }
    i
}

/// The vectors `nodes[i]` of four nodes (indices from [`corner_nodes`] or [`checked`]):
/// one masked 4-lane load per node (x, y, z and a zero; the mask keeps the load inside the
/// array at its last node), then a 4×4 transpose into x, y and z lanes. Session 15: three
/// `vgatherqpd` per corner cost more than their instruction count.
#[inline(always)]
unsafe fn load(nodes: &[Vec3], i: [usize; 4]) -> V3 {
    let mask = _mm256_set_epi64x(0, -1, -1, -1);
    let at = |k: usize| _mm256_maskload_pd(nodes.as_ptr().add(i[k]) as *const f64, mask);
    let (p0, p1, p2, p3) = (at(0), at(1), at(2), at(3));
    // [x0 x1 z0 z1], [y0 y1 0 0], [x2 x3 z2 z3], [y2 y3 0 0].
    let (t0, t1) = (_mm256_unpacklo_pd(p0, p1), _mm256_unpackhi_pd(p0, p1));
    let (t2, t3) = (_mm256_unpacklo_pd(p2, p3), _mm256_unpackhi_pd(p2, p3));
    V3 {
        x: _mm256_permute2f128_pd::<0x20>(t0, t2),
        y: _mm256_permute2f128_pd::<0x20>(t1, t3),
        z: _mm256_permute2f128_pd::<0x31>(t0, t2),
    }
}

/// The vectors `nodes[index] − o` of four nodes.
#[inline(always)]
unsafe fn gather(nodes: &[Vec3], i: [usize; 4], o: V3) -> V3 {
    sub(load(nodes, i), o)
}

/// The three corners of triangles `t .. t + 4` relative to `o` (`geometry::corners`).
#[inline(always)]
unsafe fn corners4(positions: &[Vec3], triangles: &[[usize; 3]], t: usize, o: V3) -> [V3; 3] {
    let n = positions.len();
    [
        gather(positions, corner_nodes(triangles, t, 0, n), o),
        gather(positions, corner_nodes(triangles, t, 1, n), o),
        gather(positions, corner_nodes(triangles, t, 2, n), o),
    ]
}

/// Adds four triangles' volume terms `w` to `v` and first-moment terms `s` to `first`,
/// lane by lane in triangle order (the scalar loop's order; the two sums are independent,
/// so adding all of `w` before `s` changes nothing).
#[inline(always)]
unsafe fn add_moments(v: &mut f64, first: &mut Vec3, w: __m256d, s: V3) {
    let (w, s) = (lanes(w), lanes3(s));
    for l in 0..4 {
        *v += w[l];
        *first += Vec3::new(s[0][l], s[1][l], s[2][l]);
    }
}

/// Triangles handled in lanes: the largest multiple of 4.
#[inline(always)]
fn whole(triangles: &[[usize; 3]]) -> usize {
    triangles.len() / 4 * 4
}

/// The sums of `geometry::volume_centroid` over the first [`whole`] triangles, continued
/// from `v6` and `first`; returns the count handled.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn volume_first_moment(
    positions: &[Vec3],
    triangles: &[[usize; 3]],
    o: Vec3,
    v6: &mut f64,
    first: &mut Vec3,
) -> usize {
    let ov = splat(o);
    for t in (0..whole(triangles)).step_by(4) {
        let [a, b, c] = corners4(positions, triangles, t, ov);
        let w = dot(a, cross(b, c));
        add_moments(v6, first, w, scale(add(add(a, b), c), w));
    }
    whole(triangles)
}

/// The sums of `geometry::centroid` (v += a·(b×c)/6, first += (a+b+c)(vt/4)) over the first
/// [`whole`] triangles, continued from `v` and `first`; returns the count handled.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn centroid_moment(
    positions: &[Vec3],
    triangles: &[[usize; 3]],
    o: Vec3,
    v: &mut f64,
    first: &mut Vec3,
) -> usize {
    let ov = splat(o);
    let (six, four) = (_mm256_set1_pd(6.0), _mm256_set1_pd(4.0));
    for t in (0..whole(triangles)).step_by(4) {
        let [a, b, c] = corners4(positions, triangles, t, ov);
        let vt = _mm256_div_pd(dot(a, cross(b, c)), six);
        add_moments(
            v,
            first,
            vt,
            scale(add(add(a, b), c), _mm256_div_pd(vt, four)),
        );
    }
    whole(triangles)
}

/// The pass of `volume::volume_centroid_gradient` over the first [`whole`] triangles:
/// the volume and first-moment sums continued from `v6` and `first`, and the gradient terms
/// (b×c)/6, (c×a)/6, (a×b)/6 added to `gradient` in triangle order; returns the count
/// handled. `gradient` must have one entry per node.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn volume_gradient_moment(
    gradient: &mut [Vec3],
    positions: &[Vec3],
    triangles: &[[usize; 3]],
    o: Vec3,
    v6: &mut f64,
    first: &mut Vec3,
) -> usize {
    let ov = splat(o);
    let six = _mm256_set1_pd(6.0);
    for t in (0..whole(triangles)).step_by(4) {
        let [a, b, c] = corners4(positions, triangles, t, ov);
        let bc = cross(b, c);
        let w = dot(a, bc);
        let s = scale(add(add(a, b), c), w);
        let g0 = lanes3(div(bc, six));
        let g1 = lanes3(div(cross(c, a), six));
        let g2 = lanes3(div(cross(a, b), six));
        add_moments(v6, first, w, s);
        for l in 0..4 {
            let tri = triangles[t + l];
            gradient[tri[0]] += Vec3::new(g0[0][l], g0[1][l], g0[2][l]);
            gradient[tri[1]] += Vec3::new(g1[0][l], g1[1][l], g1[2][l]);
            gradient[tri[2]] += Vec3::new(g2[0][l], g2[1][l], g2[2][l]);
        }
    }
    whole(triangles)
}

/// The sums of the correction's cubic 6V(α) = c0 + c1 α + c2 α² + c3 α³
/// (`volume::correct`) over the first [`whole`] triangles, continued from `c`; returns the
/// count handled. Corners relative to `o`, gradients relative to `go`; `gradient` must have
/// one entry per node.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn cubic(
    positions: &[Vec3],
    gradient: &[Vec3],
    triangles: &[[usize; 3]],
    o: Vec3,
    go: Vec3,
    c: &mut [f64; 4],
) -> usize {
    let (ov, gov) = (splat(o), splat(go));
    let n = positions.len().min(gradient.len());
    for t in (0..whole(triangles)).step_by(4) {
        let off = [
            corner_nodes(triangles, t, 0, n),
            corner_nodes(triangles, t, 1, n),
            corner_nodes(triangles, t, 2, n),
        ];
        let (a, b, cc) = (
            gather(positions, off[0], ov),
            gather(positions, off[1], ov),
            gather(positions, off[2], ov),
        );
        let (ga, gb, gc) = (
            gather(gradient, off[0], gov),
            gather(gradient, off[1], gov),
            gather(gradient, off[2], gov),
        );
        let bc = cross(b, cc);
        let t0 = dot(a, bc);
        let t1 = _mm256_add_pd(
            _mm256_add_pd(dot(ga, bc), dot(a, cross(gb, cc))),
            dot(a, cross(b, gc)),
        );
        let gbgc = cross(gb, gc);
        let t2 = _mm256_add_pd(
            _mm256_add_pd(dot(a, gbgc), dot(ga, cross(b, gc))),
            dot(ga, cross(gb, cc)),
        );
        let t3 = dot(ga, gbgc);
        let terms = [lanes(t0), lanes(t1), lanes(t2), lanes(t3)];
        for l in 0..4 {
            for (ck, tk) in c.iter_mut().zip(&terms) {
                *ck += tk[l];
            }
        }
    }
    whole(triangles)
}

/// `-a` per lane ([`Vec3`]'s `Neg`: the sign flipped, as `0 − x` would not do for +0).
#[inline(always)]
unsafe fn neg(a: V3) -> V3 {
    let m = _mm256_set1_pd(-0.0);
    V3 {
        x: _mm256_xor_pd(a.x, m),
        y: _mm256_xor_pd(a.y, m),
        z: _mm256_xor_pd(a.z, m),
    }
}

/// One f64 of each of four lanes.
#[inline(always)]
unsafe fn set4(v: [f64; 4]) -> __m256d {
    _mm256_set_pd(v[3], v[2], v[1], v[0])
}

/// The forces of four elements of `elastic::element_kernel`, added to `forces` element by
/// element in the given order (node 1 += f1, node 2 += f2, node 0 −= f1 + f2, as the scalar
/// kernel does); returns their energies A0·w. `refs` are the elements' reference data,
/// `law` the strain-energy law and `gs` its modulus.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn elastic4(
    forces: &mut [Vec3],
    positions: &[Vec3],
    tris: [[usize; 3]; 4],
    refs: [&crate::elastic::ElementReference; 4],
    law: crate::elastic::Law,
    gs: f64,
) -> [f64; 4] {
    let n = positions.len();
    let corner = |c: usize| [tris[0][c], tris[1][c], tris[2][c], tris[3][c]];
    let x0 = load(positions, checked(corner(0), n));
    let u1 = sub(load(positions, checked(corner(1), n)), x0);
    let u2 = sub(load(positions, checked(corner(2), n)), x0);
    let [r0, r1, r2, r3] = refs;
    let gi0 = set4([r0.ginv[0], r1.ginv[0], r2.ginv[0], r3.ginv[0]]);
    let gi1 = set4([r0.ginv[1], r1.ginv[1], r2.ginv[1], r3.ginv[1]]);
    let gi2 = set4([r0.ginv[2], r1.ginv[2], r2.ginv[2], r3.ginv[2]]);
    let idg = set4([r0.inv_det_g, r1.inv_det_g, r2.inv_det_g, r3.inv_det_g]);
    let a = set4([r0.area0, r1.area0, r2.area0, r3.area0]);
    let (g11, g22, g12) = (dot(u1, u1), dot(u2, u2), dot(u1, u2));
    let two = _mm256_set1_pd(2.0);
    let one = _mm256_set1_pd(1.0);
    // i1 = G^11 g11 + G^22 g22 + 2 G^12 g12 − 2;  i2 = (g11 g22 − g12²)/det G − 1.
    let i1 = _mm256_sub_pd(
        _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(gi0, g11), _mm256_mul_pd(gi1, g22)),
            _mm256_mul_pd(_mm256_mul_pd(two, gi2), g12),
        ),
        two,
    );
    let i2 = _mm256_sub_pd(
        _mm256_mul_pd(
            _mm256_sub_pd(_mm256_mul_pd(g11, g22), _mm256_mul_pd(g12, g12)),
            idg,
        ),
        one,
    );
    let half_gs = _mm256_set1_pd(0.5 * gs);
    // `Law::evaluate`, term by term.
    let (wv, w1, w2) = match law {
        crate::elastic::Law::NeoHookean => {
            let inv = _mm256_div_pd(one, _mm256_add_pd(i2, one));
            (
                _mm256_mul_pd(half_gs, _mm256_add_pd(_mm256_sub_pd(i1, one), inv)),
                half_gs,
                _mm256_mul_pd(_mm256_mul_pd(_mm256_set1_pd(-0.5 * gs), inv), inv),
            )
        }
        crate::elastic::Law::Skalak { c } => {
            let c = _mm256_set1_pd(c);
            let quad = _mm256_add_pd(
                _mm256_sub_pd(
                    _mm256_add_pd(_mm256_mul_pd(i1, i1), _mm256_mul_pd(two, i1)),
                    _mm256_mul_pd(two, i2),
                ),
                _mm256_mul_pd(_mm256_mul_pd(c, i2), i2),
            );
            (
                _mm256_mul_pd(_mm256_set1_pd(0.25 * gs), quad),
                _mm256_mul_pd(half_gs, _mm256_add_pd(i1, one)),
                _mm256_mul_pd(half_gs, _mm256_sub_pd(_mm256_mul_pd(c, i2), one)),
            )
        }
    };
    let p11 = _mm256_mul_pd(
        a,
        _mm256_add_pd(
            _mm256_mul_pd(w1, gi0),
            _mm256_mul_pd(_mm256_mul_pd(w2, g22), idg),
        ),
    );
    let p22 = _mm256_mul_pd(
        a,
        _mm256_add_pd(
            _mm256_mul_pd(w1, gi1),
            _mm256_mul_pd(_mm256_mul_pd(w2, g11), idg),
        ),
    );
    let p12 = _mm256_mul_pd(
        _mm256_mul_pd(two, a),
        _mm256_sub_pd(
            _mm256_mul_pd(w1, gi2),
            _mm256_mul_pd(_mm256_mul_pd(w2, g12), idg),
        ),
    );
    let f1 = neg(add(scale(u1, _mm256_mul_pd(two, p11)), scale(u2, p12)));
    let f2 = neg(add(scale(u2, _mm256_mul_pd(two, p22)), scale(u1, p12)));
    let f12 = lanes3(add(f1, f2));
    let (f1, f2) = (lanes3(f1), lanes3(f2));
    for l in 0..4 {
        let t = tris[l];
        forces[t[1]] += Vec3::new(f1[0][l], f1[1][l], f1[2][l]);
        forces[t[2]] += Vec3::new(f2[0][l], f2[1][l], f2[2][l]);
        forces[t[0]] -= Vec3::new(f12[0][l], f12[1][l], f12[2][l]);
    }
    lanes(_mm256_mul_pd(a, wv))
}

/// The forces of four hinges of `bending::bending_forces_over` (rest angles `rest`,
/// `[cos θ0, sin θ0]`), added to `forces` hinge by hinge in the given order (nodes a, b, c,
/// d); returns the energy terms 1 − cos(θ − θ0).
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn bending4(
    forces: &mut [Vec3],
    positions: &[Vec3],
    hinges: [[usize; 4]; 4],
    rest: [[f64; 2]; 4],
    kb: f64,
) -> [f64; 4] {
    let n = positions.len();
    let node = |c: usize| [hinges[0][c], hinges[1][c], hinges[2][c], hinges[3][c]];
    let a = load(positions, checked(node(0), n));
    let b = load(positions, checked(node(1), n));
    let c = load(positions, checked(node(2), n));
    let d = load(positions, checked(node(3), n));
    let one = _mm256_set1_pd(1.0);
    // `bending::hinge_geometry`.
    let e = sub(b, a);
    let ca = sub(c, a);
    let da = sub(d, a);
    let n0 = cross(e, ca);
    let n1 = cross(da, e);
    let nn0 = dot(n0, n0);
    let nn1 = dot(n1, n1);
    let e2 = dot(e, e);
    let le = _mm256_sqrt_pd(e2);
    let inv = _mm256_div_pd(one, _mm256_sqrt_pd(_mm256_mul_pd(nn0, nn1)));
    let cos = _mm256_mul_pd(dot(n0, n1), inv);
    let sin = _mm256_div_pd(_mm256_mul_pd(dot(cross(n0, n1), e), inv), le);
    // The gradient of `bending_forces_over`.
    let c0 = set4([rest[0][0], rest[1][0], rest[2][0], rest[3][0]]);
    let s0 = set4([rest[0][1], rest[1][1], rest[2][1], rest[3][1]]);
    let cd = _mm256_add_pd(_mm256_mul_pd(cos, c0), _mm256_mul_pd(sin, s0));
    let sd = _mm256_sub_pd(_mm256_mul_pd(sin, c0), _mm256_mul_pd(cos, s0));
    let inv_e2 = _mm256_div_pd(one, e2);
    let mle = _mm256_xor_pd(le, _mm256_set1_pd(-0.0));
    let gc = scale(n0, _mm256_div_pd(mle, nn0));
    let gd = scale(n1, _mm256_div_pd(mle, nn1));
    let sc = _mm256_mul_pd(dot(ca, e), inv_e2);
    let sdd = _mm256_mul_pd(dot(da, e), inv_e2);
    let neg_m = _mm256_set1_pd(-0.0);
    let ga = sub(
        scale(gc, _mm256_xor_pd(_mm256_sub_pd(one, sc), neg_m)),
        scale(gd, _mm256_sub_pd(one, sdd)),
    );
    let gb = sub(scale(gc, _mm256_xor_pd(sc, neg_m)), scale(gd, sdd));
    let k = _mm256_mul_pd(_mm256_set1_pd(-kb), sd);
    let parts = [
        lanes3(scale(ga, k)),
        lanes3(scale(gb, k)),
        lanes3(scale(gc, k)),
        lanes3(scale(gd, k)),
    ];
    for l in 0..4 {
        for (node, part) in hinges[l].iter().zip(&parts) {
            forces[*node] += Vec3::new(part[0][l], part[1][l], part[2][l]);
        }
    }
    lanes(_mm256_sub_pd(one, cd))
}
