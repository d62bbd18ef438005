//! Volume conservation: an exact correction step (default) and a penalty energy.
//!
//! # Correction (Freund 2007 style)
//! Every node moves along the volume gradient g_n = ∂V/∂x_n = Σ_{t∋n} (r_b × r_c)/6 (one third
//! of the vertex area vector, i.e. along the area-weighted vertex normal) by a common factor α:
//! x_n ← x_n + α g_n. V(x + αg) is a cubic in α whose four coefficients are accumulated in one
//! pass over the triangles; α is its root nearest zero (Newton from α = 0). The enclosed volume
//! is thus restored to round-off in one step. The normal displacement of an almost symmetric
//! capsule hardly moves its centroid; with `recentre = true` the tiny residual shift is removed
//! by a rigid translation (which does not change V), so the centroid is kept to round-off.
//! Freund, J. B. 2007, Phys. Fluids 19:023301 (volume correction of a deformable cell).
//!
//! # Penalty
//! E_V = k_V (V − V0)²/(2 V0),  F_n = −k_V (V/V0 − 1) ∂V/∂x_n  (physics.md §4).

use crate::error::MembraneError;
use crate::geometry::{corners, volume, volume_centroid_with};
use crate::vec3::Vec3;
use serde::Serialize;

/// Newton iterations allowed for the correction's cubic (it converges in 2–4 from α = 0).
const MAX_NEWTON: usize = 50;

/// Adds the volume-gradient g_n = ∂V/∂x_n to `gradient` (which must be zeroed by the caller
/// for a fresh gradient). Local origin: first node.
pub fn volume_gradient(gradient: &mut [Vec3], positions: &[Vec3], triangles: &[[usize; 3]]) {
    let o = positions.first().copied().unwrap_or(Vec3::ZERO);
    for t in triangles {
        let (a, b, c) = corners(positions, t, o);
        gradient[t[0]] += b.cross(c) / 6.0;
        gradient[t[1]] += c.cross(a) / 6.0;
        gradient[t[2]] += a.cross(b) / 6.0;
    }
}

/// Adds the penalty forces F_n = −k_V (V/V0 − 1) ∂V/∂x_n and returns
/// E_V = k_V (V − V0)²/(2V0). Two passes over the triangles, allocation-free.
/// `kv == 0` returns 0 immediately.
pub fn volume_penalty_forces(
    forces: &mut [Vec3],
    positions: &[Vec3],
    triangles: &[[usize; 3]],
    v0: f64,
    kv: f64,
) -> f64 {
    volume_penalty_forces_over(forces, positions, triangles, 0..triangles.len(), v0, kv)
}

/// [`volume_penalty_forces`] with the forces of the triangles `elements` only (the volume is
/// the whole mesh's); see `Membrane::forces_on`. Indices must be below `triangles.len()`.
pub fn volume_penalty_forces_over(
    forces: &mut [Vec3],
    positions: &[Vec3],
    triangles: &[[usize; 3]],
    elements: impl Iterator<Item = usize>,
    v0: f64,
    kv: f64,
) -> f64 {
    if kv == 0.0 {
        return 0.0;
    }
    let v = volume(positions, triangles);
    let k = -kv * (v / v0 - 1.0);
    let o = positions.first().copied().unwrap_or(Vec3::ZERO);
    let s = k / 6.0;
    for t in elements.map(|e| &triangles[e]) {
        let (a, b, c) = corners(positions, t, o);
        forces[t[0]] += b.cross(c) * s;
        forces[t[1]] += c.cross(a) * s;
        forces[t[2]] += a.cross(b) * s;
    }
    0.5 * kv * (v - v0) * (v - v0) / v0
}

/// Penalty energy only, E_V = k_V (V − V0)²/(2V0).
pub fn volume_penalty_energy(
    positions: &[Vec3],
    triangles: &[[usize; 3]],
    v0: f64,
    kv: f64,
) -> f64 {
    let v = volume(positions, triangles);
    0.5 * kv * (v - v0) * (v - v0) / v0
}

/// What one volume correction did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VolumeCorrection {
    /// (V − V0)/V0 before the correction.
    pub relative_error_before: f64,
    /// (V − V0)/V0 after the correction (measured again from the corrected positions).
    pub relative_error_after: f64,
    /// Common step factor α (1/Δx): node displacement = α ∂V/∂x_n, with ∂V/∂x_n in Δx².
    pub alpha: f64,
    /// Largest nodal displacement of the normal step (Δx).
    pub max_displacement: f64,
    /// Centroid displacement caused by the normal step, before any recentring (Δx).
    pub centroid_shift_normal_step: f64,
    /// Centroid displacement left after the whole correction (Δx); round-off with `recentre`.
    pub centroid_shift: f64,
}

/// [`volume_centroid`] and [`volume_gradient`] (into a zeroed `gradient`) in one pass over
/// the triangles, each sum with the operations and order of its own function, so the values
/// are theirs bit for bit (test `fused_pass_is_the_two_passes`).
fn volume_centroid_gradient(
    gradient: &mut [Vec3],
    positions: &[Vec3],
    triangles: &[[usize; 3]],
    lanes: bool,
) -> (f64, Vec3) {
    gradient.iter_mut().for_each(|g| *g = Vec3::ZERO);
    let o = positions.first().copied().unwrap_or(Vec3::ZERO);
    let mut v6 = 0.0;
    let mut first = Vec3::ZERO;
    let done = tri4_lanes!(
        lanes && gradient.len() == positions.len(),
        crate::tri4::volume_gradient_moment(gradient, positions, triangles, o, &mut v6, &mut first)
    );
    for t in &triangles[done..] {
        let (a, b, c) = corners(positions, t, o);
        let bc = b.cross(c);
        let w = a.dot(bc);
        v6 += w;
        first += (a + b + c) * w;
        gradient[t[0]] += bc / 6.0;
        gradient[t[1]] += c.cross(a) / 6.0;
        gradient[t[2]] += a.cross(b) / 6.0;
    }
    (v6 / 6.0, o + first / (4.0 * v6))
}

/// The coefficients of the correction's cubic 6V(x + α g) = c0 + c1 α + c2 α² + c3 α³, with
/// the local origin o = the first node, moved with it (`g` = `gradient`, one entry per
/// node). With `lanes`, four triangles at a time in AVX2 where the CPU has it (the same sums
/// bit for bit, see `tri4`).
fn cubic_coefficients(
    positions: &[Vec3],
    gradient: &[Vec3],
    triangles: &[[usize; 3]],
    lanes: bool,
) -> [f64; 4] {
    let o = positions[0];
    let go = gradient[0];
    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_mut))]
    let mut sums = [0.0; 4];
    let done = tri4_lanes!(
        lanes,
        crate::tri4::cubic(positions, gradient, triangles, o, go, &mut sums)
    );
    let [mut c0, mut c1, mut c2, mut c3] = sums;
    for t in &triangles[done..] {
        let (a, b, c) = corners(positions, t, o);
        let (ga, gb, gc) = (
            gradient[t[0]] - go,
            gradient[t[1]] - go,
            gradient[t[2]] - go,
        );
        c0 += a.dot(b.cross(c));
        c1 += ga.dot(b.cross(c)) + a.dot(gb.cross(c)) + a.dot(b.cross(gc));
        c2 += a.dot(gb.cross(gc)) + ga.dot(b.cross(gc)) + ga.dot(gb.cross(c));
        c3 += ga.dot(gb.cross(gc));
    }
    [c0, c1, c2, c3]
}

/// Restores the enclosed volume to `v0` by one normal step x_n ← x_n + α ∂V/∂x_n (see the
/// module doc); with `recentre`, a rigid translation then puts the centroid back where it was.
///
/// `gradient` is caller-owned scratch with one entry per node (no allocation here).
/// Fails if V ≤ 0, if `v0` ≤ 0, on length mismatch, or if Newton cannot bring the cubic's
/// residual below 1e-12·V0 (never seen for |V/V0 − 1| well below 1).
pub fn correct_volume(
    positions: &mut [Vec3],
    gradient: &mut [Vec3],
    triangles: &[[usize; 3]],
    v0: f64,
    recentre: bool,
) -> Result<VolumeCorrection, MembraneError> {
    correct(positions, gradient, triangles, v0, recentre, true, true)
        .map(|(r, _)| r.expect("reported when asked"))
}

/// [`correct_volume`] without its report: the same positions bit for bit, without the pass
/// over the triangles that only measures the result (volume and centroid after the
/// translation) and the displacement norms. For a time-step loop that discards the report
/// (the coupled step: 3 passes over the triangles instead of 4, session 14).
pub fn correct_volume_unreported(
    positions: &mut [Vec3],
    gradient: &mut [Vec3],
    triangles: &[[usize; 3]],
    v0: f64,
    recentre: bool,
) -> Result<(), MembraneError> {
    correct(positions, gradient, triangles, v0, recentre, false, true).map(|_| ())
}

/// [`correct_volume_unreported`] with the recentring, returning the centroid it restores: the
/// centroid x̄ of the positions before the correction, which the rigid translation puts the
/// corrected positions' centroid back to. It differs from [`crate::geometry::centroid`] of
/// the corrected positions only by round-off (the translation is computed from a centroid
/// with its own round-off; test `recentred_centroid_is_the_centroid_after`), and saves a
/// time-step loop that needs the centroid after the correction (the coupled step's migration
/// tracking, session 17) its own pass over the triangles.
pub fn correct_volume_recentred(
    positions: &mut [Vec3],
    gradient: &mut [Vec3],
    triangles: &[[usize; 3]],
    v0: f64,
) -> Result<Vec3, MembraneError> {
    correct(positions, gradient, triangles, v0, true, false, true).map(|(_, c)| c)
}

/// [`correct_volume_recentred`] by one linear step when that is enough: α = (V0 − V)/Σ|g_n|²
/// (the cubic's root to first order: dV/dα = Σ g_n · ∂V/∂x_n = Σ |g_n|² at α = 0), which
/// saves the pass over the triangles that sums the cubic's coefficients. The recentring's
/// own pass measures the volume after the step; if it is off V0 by more than `tolerance`
/// (relative), the exact correction follows from there, so the result is always within
/// `tolerance` of V0 (or within 1e-12 where the fallback ran). The centroid is restored to
/// the one before, as by [`correct_volume_recentred`], and returned.
///
/// The linear step's error is the cubic's α² term: for a drift δ = V/V0 − 1 it is about
/// δ · (the displacement α|g| over the capsule's radius) ≈ δ²/3 relative, so a capsule step
/// with δ ≈ 1e-5 leaves ≈ 3e-11, which the next step starts from (it does not accumulate).
pub fn correct_volume_recentred_linear(
    positions: &mut [Vec3],
    gradient: &mut [Vec3],
    triangles: &[[usize; 3]],
    v0: f64,
    tolerance: f64,
) -> Result<Vec3, MembraneError> {
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(MembraneError::InvalidParameter {
            name: "tolerance",
            value: tolerance,
            range: "(0, inf)",
        });
    }
    let lanes = true;
    let (v_before, c_before) = first_pass(positions, gradient, triangles, v0, lanes)?;
    let gg: f64 = gradient.iter().map(|g| g.dot(*g)).sum();
    let alpha = (v0 - v_before) / gg;
    if alpha.is_finite() {
        for (x, g) in positions.iter_mut().zip(gradient.iter()) {
            *x += *g * alpha;
        }
    }
    let (v_mid, c_mid) = volume_centroid_with(positions, triangles, lanes);
    let mut shift = c_before - c_mid;
    if !(alpha.is_finite() && (v_mid / v0 - 1.0).abs() <= tolerance) {
        // The exact correction from here; its recentring restores c_mid, the shift then
        // c_before.
        let c_exact = correct(positions, gradient, triangles, v0, true, false, lanes)?.1;
        shift = c_before - c_exact;
    }
    positions.iter_mut().for_each(|x| *x += shift);
    Ok(c_before)
}

/// The checks and the first pass of every correction: the scratch's length, V0 > 0, then
/// the volume, centroid and gradient ([`volume_centroid_gradient`]) of `positions`, which
/// must enclose a positive volume.
fn first_pass(
    positions: &[Vec3],
    gradient: &mut [Vec3],
    triangles: &[[usize; 3]],
    v0: f64,
    lanes: bool,
) -> Result<(f64, Vec3), MembraneError> {
    if gradient.len() != positions.len() {
        return Err(MembraneError::LengthMismatch {
            what: "gradient scratch",
            expected: positions.len(),
            got: gradient.len(),
        });
    }
    if !(v0.is_finite() && v0 > 0.0) {
        return Err(MembraneError::InvalidParameter {
            name: "v0",
            value: v0,
            range: "(0, inf)",
        });
    }
    let (v, c) = volume_centroid_gradient(gradient, positions, triangles, lanes);
    if v.is_nan() || v <= 0.0 {
        return Err(MembraneError::NonPositiveVolume { volume: v });
    }
    Ok((v, c))
}

/// The correction of [`correct_volume`]; the report (`Some`) only with `report`, and the
/// centroid before the correction (the one the recentring restores). With `lanes`, the
/// triangle passes run four triangles at a time in AVX2 where the CPU has it (the same
/// positions bit for bit, see `tri4`; test `lane_passes_are_the_scalar_ones`).
fn correct(
    positions: &mut [Vec3],
    gradient: &mut [Vec3],
    triangles: &[[usize; 3]],
    v0: f64,
    recentre: bool,
    report: bool,
    lanes: bool,
) -> Result<(Option<VolumeCorrection>, Vec3), MembraneError> {
    let (v_before, c_before) = first_pass(positions, gradient, triangles, v0, lanes)?;
    let [c0, c1, c2, c3] = cubic_coefficients(positions, gradient, triangles, lanes);
    let target = 6.0 * v0;
    // Newton on the cubic. Stop when the polynomial residual is at round-off of the volume
    // (|f| ≤ 1e-14·6V0) or the step no longer changes α; a relative-step test alone would never
    // be met for tiny corrections, where round-off in f dominates α.
    let cubic = |al: f64| c0 + al * (c1 + al * (c2 + al * c3)) - target;
    let mut alpha = 0.0;
    let mut iterations = 0;
    while iterations < MAX_NEWTON {
        let f = cubic(alpha);
        if f.abs() <= 1e-14 * target {
            break;
        }
        let df = c1 + alpha * (2.0 * c2 + 3.0 * alpha * c3);
        let step = f / df;
        if !step.is_finite() {
            break;
        }
        alpha -= step;
        iterations += 1;
        if step.abs() <= 1e-15 * alpha.abs() {
            break;
        }
    }
    let rel_before = v_before / v0 - 1.0;
    let residual = (cubic(alpha) / target).abs();
    if !(alpha.is_finite() && residual <= 1e-12) {
        return Err(MembraneError::VolumeCorrectionFailed {
            residual,
            iterations,
            target: 1e-12,
        });
    }
    let mut max_disp = 0.0_f64;
    for (x, g) in positions.iter_mut().zip(gradient.iter()) {
        let d = *g * alpha;
        if report {
            max_disp = max_disp.max(d.norm());
        }
        *x += d;
    }
    if !report && !recentre {
        return Ok((None, c_before));
    }
    let (v_mid, c_mid) = volume_centroid_with(positions, triangles, lanes);
    let shift_normal = (c_mid - c_before).norm();
    let (mut v_after, mut c_after) = (v_mid, c_mid);
    if recentre {
        let d = c_before - c_mid;
        positions.iter_mut().for_each(|x| *x += d);
        if !report {
            return Ok((None, c_before));
        }
        // A rigid translation leaves V unchanged and moves x̄ by exactly d.
        (v_after, c_after) = volume_centroid_with(positions, triangles, lanes);
    }
    let report = VolumeCorrection {
        relative_error_before: rel_before,
        relative_error_after: v_after / v0 - 1.0,
        alpha,
        max_displacement: max_disp,
        centroid_shift_normal_step: shift_normal,
        centroid_shift: (c_after - c_before).norm(),
    };
    Ok((Some(report), c_before))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;

    /// The fused pass of `correct_volume` gives the two separate passes bit for bit.
    #[test]
    fn fused_pass_is_the_two_passes() {
        let m = Mesh::icosphere(3, 11.0).unwrap();
        let mut x: Vec<Vec3> = m
            .reference
            .iter()
            .map(|&p| p + Vec3::new(20.0, 3.5, -8.0))
            .collect();
        crate::rng::perturb(&mut x, 0.2, 3);
        let mut g1 = vec![Vec3::new(1.0, 2.0, 3.0); x.len()];
        let (v1, c1) = volume_centroid_gradient(&mut g1, &x, &m.triangles, false);
        let (v2, c2) = crate::geometry::volume_centroid(&x, &m.triangles);
        let mut g2 = vec![Vec3::ZERO; x.len()];
        volume_gradient(&mut g2, &x, &m.triangles);
        assert_eq!(v1.to_bits(), v2.to_bits());
        for k in 0..3 {
            assert_eq!(c1[k].to_bits(), c2[k].to_bits());
        }
        for (a, b) in g1.iter().zip(&g2) {
            for k in 0..3 {
                assert_eq!(a[k].to_bits(), b[k].to_bits());
            }
        }
    }

    /// The recentred correction moves the nodes as the unreported one bit for bit, and the
    /// centroid it returns is the centroid of the corrected positions to round-off: within
    /// 1e-13 Δx (about 14 ulp of a coordinate near 40 Δx, 7 near 100) on a perturbed, offset capsule whose
    /// normal step moves the centroid by far more (checked).
    #[test]
    fn recentred_centroid_is_the_centroid_after() {
        let m = Mesh::icosphere(4, 16.0).unwrap();
        let v0 = volume(&m.reference, &m.triangles);
        let mut x: Vec<Vec3> = m
            .reference
            .iter()
            .map(|&p| Vec3::new(1.3 * p.x, p.y / 1.3, p.z) + Vec3::new(18.0, 40.0, 81.7))
            .collect();
        crate::rng::perturb(&mut x, 0.3, 7);
        let before = crate::geometry::centroid(&x, &m.triangles);
        let mut g = vec![Vec3::ZERO; x.len()];
        // Without the recentring the correction moves the centroid (what the translation
        // undoes), so the test below sees a real translation.
        let mut free = x.clone();
        correct_volume_unreported(&mut free, &mut g, &m.triangles, v0, false).unwrap();
        let moved = (crate::geometry::centroid(&free, &m.triangles) - before).norm();
        assert!(moved > 1e-9, "{moved}");
        let mut a = x.clone();
        correct_volume_unreported(&mut a, &mut g, &m.triangles, v0, true).unwrap();
        let mut b = x;
        let c = correct_volume_recentred(&mut b, &mut g, &m.triangles, v0).unwrap();
        for (p, q) in a.iter().zip(&b) {
            for k in 0..3 {
                assert_eq!(p[k].to_bits(), q[k].to_bits());
            }
        }
        // The centroid before, as the correction's fused pass sums it.
        assert!((c - before).norm() < 1e-13, "{:e}", (c - before).norm());
        let after = crate::geometry::centroid(&b, &m.triangles);
        assert!((after - c).norm() < 1e-13, "{:e}", (after - c).norm());
    }

    /// The linear correction: a small drift (δ = 1e-5, a capsule step's size) is corrected in
    /// one linear step to the predicted δ²-sized residual, far inside the tolerance, with the
    /// centroid kept; the positions are the exact correction's to O(δ²) of the radius. A large
    /// drift (δ = 1e-2), whose linear step misses the tolerance, falls back to the exact
    /// correction: V0 to round-off and the centroid kept. A bad tolerance is refused by name.
    #[test]
    fn linear_correction_meets_its_tolerance_and_keeps_the_centroid() {
        let m = Mesh::icosphere(4, 16.0).unwrap();
        let v0 = volume(&m.reference, &m.triangles);
        let shape = |delta: f64| -> Vec<Vec3> {
            // An ellipsoid of the volume (1 + δ) V0, off the origin, with a rough surface.
            let s = (1.0 + delta).cbrt();
            let mut x: Vec<Vec3> = m
                .reference
                .iter()
                .map(|&p| {
                    Vec3::new(1.3 * s * p.x, s * p.y / 1.3, s * p.z) + Vec3::new(18.0, 40.0, 81.7)
                })
                .collect();
            crate::rng::perturb(&mut x, 0.3, 7);
            let v = volume(&x, &m.triangles);
            // Scale about the centroid to the drift asked for exactly.
            let c = crate::geometry::centroid(&x, &m.triangles);
            let k = ((1.0 + delta) * v0 / v).cbrt();
            x.iter().map(|&p| c + (p - c) * k).collect()
        };
        let mut g = vec![Vec3::ZERO; m.reference.len()];
        for (delta, tol) in [(1e-5, 1e-9), (-1e-5, 1e-9), (1e-2, 1e-9)] {
            let x = shape(delta);
            let before = crate::geometry::centroid(&x, &m.triangles);
            let mut exact = x.clone();
            correct_volume_recentred(&mut exact, &mut g, &m.triangles, v0).unwrap();
            let mut lin = x.clone();
            let c =
                correct_volume_recentred_linear(&mut lin, &mut g, &m.triangles, v0, tol).unwrap();
            let err = (volume(&lin, &m.triangles) / v0 - 1.0).abs();
            let after = crate::geometry::centroid(&lin, &m.triangles);
            assert!(
                (c - before).norm() < 1e-12 && (after - before).norm() < 1e-12,
                "{delta}"
            );
            let apart = lin
                .iter()
                .zip(&exact)
                .map(|(p, q)| (*p - *q).norm())
                .fold(0.0, f64::max);
            if delta.abs() < 1e-4 {
                // The cubic's α² term: about δ²/3 of V0, and as much of the radius.
                assert!(err < delta * delta && err > 1e-14, "δ = {delta}: {err:e}");
                assert!(apart < 16.0 * delta * delta, "δ = {delta}: {apart:e}");
            } else {
                // Two normal steps (the linear one, then the exact one) instead of one: the
                // same volume, the nodes apart by the first step's α² term.
                assert!(err < 1e-12, "δ = {delta}, the fallback: {err:e}");
                assert!(apart < 16.0 * delta * delta, "δ = {delta}: {apart:e}");
            }
        }
        let e = correct_volume_recentred_linear(&mut shape(0.0), &mut g, &m.triangles, v0, 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("tolerance"), "{e}");
    }

    /// The unreported correction moves the nodes as the reported one, bit for bit, with and
    /// without the recentring.
    #[test]
    fn unreported_correction_is_the_reported_one() {
        let m = Mesh::icosphere(3, 9.0).unwrap();
        let v0 = volume(&m.reference, &m.triangles);
        let mut g = vec![Vec3::ZERO; m.n_nodes()];
        for recentre in [false, true] {
            let mut x: Vec<Vec3> = m
                .reference
                .iter()
                .map(|&p| p * 1.003 + Vec3::new(30.0, 4.0, -2.0))
                .collect();
            crate::rng::perturb(&mut x, 0.05, 7);
            let mut y = x.clone();
            let r = correct_volume(&mut x, &mut g, &m.triangles, v0, recentre).unwrap();
            assert!(
                r.alpha != 0.0 && r.relative_error_after.abs() < 1e-13,
                "{r:?}"
            );
            correct_volume_unreported(&mut y, &mut g, &m.triangles, v0, recentre).unwrap();
            for (a, b) in x.iter().zip(&y) {
                for k in 0..3 {
                    assert_eq!(a[k].to_bits(), b[k].to_bits(), "recentre {recentre}");
                }
            }
        }
    }

    /// The AVX2 lanes of `tri4` give the scalar passes bit for bit: the volume, centroid
    /// and gradient pass, the volume–centroid and centroid passes (on the whole mesh and on
    /// triangle lists of every remainder mod 4, which the scalar tail finishes), and the
    /// corrected positions with and without the report and the recentring.
    #[test]
    fn lane_passes_are_the_scalar_ones() {
        use crate::geometry::{centroid_with, volume_centroid_with};
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            assert!(
                crate::tri4::available(),
                "CAPSIM_MEMBRANE_LANES=off: this test would compare the scalar path with itself"
            );
        }
        let bits = |v: Vec3| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
        let m = Mesh::icosphere(3, 10.0).unwrap();
        let mut x: Vec<Vec3> = m
            .reference
            .iter()
            .map(|&p| p * 1.002 + Vec3::new(25.0, -3.0, 7.5))
            .collect();
        crate::rng::perturb(&mut x, 0.1, 11);
        for cut in 0..4 {
            let tris = &m.triangles[..m.triangles.len() - cut];
            let mut g1 = vec![Vec3::ZERO; x.len()];
            let mut g2 = vec![Vec3::ZERO; x.len()];
            let (v1, c1) = volume_centroid_gradient(&mut g1, &x, tris, true);
            let (v2, c2) = volume_centroid_gradient(&mut g2, &x, tris, false);
            assert_eq!(v1.to_bits(), v2.to_bits(), "cut {cut}");
            assert_eq!(bits(c1), bits(c2), "cut {cut}");
            assert!(g1.iter().zip(&g2).all(|(a, b)| bits(*a) == bits(*b)));
            // The cubic's four sums themselves (the corrected positions below hardly see
            // the last bits of c2 and c3).
            let (k1, k2) = (
                cubic_coefficients(&x, &g1, tris, true),
                cubic_coefficients(&x, &g1, tris, false),
            );
            assert_eq!(k1.map(f64::to_bits), k2.map(f64::to_bits), "cut {cut}");
            assert!(k2.iter().all(|k| k.abs() > 0.0), "{k2:?}");
            let (v1, c1) = volume_centroid_with(&x, tris, true);
            let (v2, c2) = volume_centroid_with(&x, tris, false);
            assert_eq!((v1.to_bits(), bits(c1)), (v2.to_bits(), bits(c2)));
            assert_eq!(
                bits(centroid_with(&x, tris, true)),
                bits(centroid_with(&x, tris, false))
            );
        }
        let v0 = volume(&m.reference, &m.triangles);
        let mut g = vec![Vec3::ZERO; x.len()];
        for (recentre, report) in [(false, false), (true, false), (false, true), (true, true)] {
            let (mut a, mut b) = (x.clone(), x.clone());
            let ra = correct(&mut a, &mut g, &m.triangles, v0, recentre, report, true).unwrap();
            let rb = correct(&mut b, &mut g, &m.triangles, v0, recentre, report, false).unwrap();
            assert_eq!(ra, rb);
            assert!(a.iter().zip(&b).all(|(p, q)| bits(*p) == bits(*q)));
            // The correction did something: the positions moved off the perturbed ones.
            assert!(a.iter().zip(&x).any(|(p, q)| p != q));
        }
    }

    #[test]
    fn tiny_and_zero_corrections_converge() {
        let m = Mesh::icosphere(3, 16.0).unwrap();
        let v0 = volume(&m.reference, &m.triangles);
        let mut g = vec![Vec3::ZERO; m.n_nodes()];
        for rel in [0.0_f64, 1e-12, 1e-9, -1e-7, 3e-3] {
            let s = (1.0 + rel).cbrt();
            let mut x: Vec<Vec3> = m
                .reference
                .iter()
                .map(|&p| p * s + Vec3::new(50.0, 7.0, 9.0))
                .collect();
            crate::rng::perturb(&mut x, 1e-3, 5);
            let r = correct_volume(&mut x, &mut g, &m.triangles, v0, true).unwrap();
            // Residual at round-off of a volume ~1.7e4 Δx³ evaluated at |x| ~ 66: 1e-13.
            assert!(r.relative_error_after.abs() < 1e-13, "rel {rel}: {r:?}");
        }
    }
}
