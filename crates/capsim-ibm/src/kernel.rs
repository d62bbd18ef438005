//! One-dimensional discrete delta kernels φ(r) (r in lattice spacings) and the 3-D stencil of a
//! marker, δ_h(x − X) = φ(x − X) φ(y − Y) φ(z − Z) (Δx = 1).
//!
//! | kernel | support | φ(r), r = \|x\| | reference |
//! |---|---|---|---|
//! | [`Kernel::Peskin4`] (default) | 4 nodes, \|r\| < 2 | (3 − 2r + √(1 + 4r − 4r²))/8 for r ≤ 1; (5 − 2r − √(−7 + 12r − 4r²))/8 for 1 ≤ r ≤ 2 | Peskin 2002, Acta Numerica 11, 479, eq. (6.27) |
//! | [`Kernel::Roma3`] | 3 nodes, \|r\| < 3/2 | (1 + √(1 − 3r²))/3 for r ≤ 1/2; (5 − 3r − √(−2 + 6r − 3r²))/6 for 1/2 ≤ r ≤ 3/2 | Roma, Peskin & Berger 1999, J. Comput. Phys. 153, 509 |
//! | [`Kernel::Hat2`] | 2 nodes, \|r\| < 1 | 1 − r | linear interpolation |
//!
//! All three satisfy the discrete partition of unity Σ_j φ(x − j) = 1 and the first-moment
//! condition Σ_j (x − j) φ(x − j) = 0 for every real x, which make interpolation exact for
//! linear fields and spreading conserve force and torque exactly (away from walls). The
//! 4-point kernel also satisfies Σ_j φ(x − j)² = 3/8 (the 3-point one: 1/2) for every x, which
//! makes the spread of one marker's force translation-invariant in magnitude.

use serde::{Deserialize, Serialize};

/// Largest support (nodes per direction) of any kernel: the size of the weight arrays.
pub const MAX_SUPPORT: usize = 4;

/// ⌊x⌋ as an integer, the first support index's floor. `f64::floor` is a call into libm on
/// the baseline x86-64 target (no SSE4.1 rounding instruction), and the coupling takes it
/// several times per marker and step (session 13: about a million instructions per step at
/// d0 = 32, under callgrind). The same integer as `x.floor() as i64` for every x, including
/// the saturated ±∞ and NaN (0).
#[inline(always)]
pub fn floor_i64(x: f64) -> i64 {
    // `as` truncates toward zero (saturating); one less where that rounded up.
    let t = x as i64;
    t.saturating_sub(((t as f64) > x) as i64)
}

/// The discrete delta kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kernel {
    /// Peskin's 4-point kernel φ4 (the default; the paper cites Peskin 2002).
    #[default]
    Peskin4,
    /// Roma–Peskin–Berger 3-point kernel.
    Roma3,
    /// 2-point linear hat (trilinear interpolation).
    Hat2,
}

impl Kernel {
    /// Number of nodes per direction that can carry a non-zero weight.
    pub fn support(self) -> usize {
        match self {
            Kernel::Peskin4 => 4,
            Kernel::Roma3 => 3,
            Kernel::Hat2 => 2,
        }
    }

    /// Half-width of the support (φ(r) = 0 for |r| ≥ this), lattice spacings.
    pub fn half_width(self) -> f64 {
        0.5 * self.support() as f64
    }

    /// φ(r), dimensionless (weights of the 1-D stencil; the 3-D δ_h has unit Δx⁻³ = 1).
    #[inline]
    pub fn phi(self, r: f64) -> f64 {
        let r = r.abs();
        match self {
            Kernel::Peskin4 => {
                if r < 1.0 {
                    (3.0 - 2.0 * r + (1.0 + 4.0 * r - 4.0 * r * r).sqrt()) * 0.125
                } else if r < 2.0 {
                    (5.0 - 2.0 * r - (-7.0 + 12.0 * r - 4.0 * r * r).max(0.0).sqrt()) * 0.125
                } else {
                    0.0
                }
            }
            Kernel::Roma3 => {
                if r < 0.5 {
                    (1.0 + (1.0 - 3.0 * r * r).sqrt()) / 3.0
                } else if r < 1.5 {
                    (5.0 - 3.0 * r - (-2.0 + 6.0 * r - 3.0 * r * r).max(0.0).sqrt()) / 6.0
                } else {
                    0.0
                }
            }
            Kernel::Hat2 => (1.0 - r).max(0.0),
        }
    }

    /// Derivative φ′(r) of the 1-D kernel (odd in r). Peskin 4-point, r ∈ [0, 1):
    /// (−2 + (2 − 4r)/√(1 + 4r − 4r²))/8; r ∈ [1, 2): (−2 − (6 − 4r)/√(−7 + 12r − 4r²))/8.
    /// Roma 3-point, r < ½: −r/√(1 − 3r²); r ∈ [½, 3/2): (−3 − (3 − 3r)/√(−2 + 6r − 3r²))/6.
    /// Hat: −sign(r) inside |r| < 1 (the hat is only C⁰: its derivative jumps at the nodes).
    #[inline]
    pub fn dphi(self, r: f64) -> f64 {
        let (a, sign) = (r.abs(), if r < 0.0 { -1.0 } else { 1.0 });
        let d = match self {
            Kernel::Peskin4 => {
                if a < 1.0 {
                    (-2.0 + (2.0 - 4.0 * a) / (1.0 + 4.0 * a - 4.0 * a * a).sqrt()) * 0.125
                } else if a < 2.0 {
                    (-2.0 - (6.0 - 4.0 * a) / (-7.0 + 12.0 * a - 4.0 * a * a).max(1e-300).sqrt())
                        * 0.125
                } else {
                    0.0
                }
            }
            Kernel::Roma3 => {
                if a < 0.5 {
                    -a / (1.0 - 3.0 * a * a).sqrt()
                } else if a < 1.5 {
                    (-3.0 - (3.0 - 3.0 * a) / (-2.0 + 6.0 * a - 3.0 * a * a).max(1e-300).sqrt())
                        / 6.0
                } else {
                    0.0
                }
            }
            Kernel::Hat2 => {
                if a < 1.0 {
                    -1.0
                } else {
                    0.0
                }
            }
        };
        sign * d
    }

    /// Derivatives with respect to the marker coordinate x of the weights of
    /// [`Kernel::weights`], at the same support: dw_j = φ′(x − (first + j)). Differentiating
    /// the partition of unity and the first moment gives Σ_j dw_j = 0 and
    /// Σ_j (first + j) dw_j = 1 for every x (tested).
    #[inline]
    pub fn weight_derivatives(self, x: f64) -> [f64; MAX_SUPPORT] {
        let first = floor_i64(x - self.half_width()) + 1;
        if self == Kernel::Peskin4 {
            return peskin4_row(x - (first + 1) as f64).1;
        }
        let mut w = [0.0; MAX_SUPPORT];
        for (j, wj) in w.iter_mut().take(self.support()).enumerate() {
            *wj = self.dphi(x - (first + j as i64) as f64);
        }
        w
    }

    /// [`Kernel::weights`] and [`Kernel::weight_derivatives`] at once, bit for bit (for the
    /// Peskin kernel one square root and one division for the whole row: `peskin4_row`).
    #[inline(always)]
    pub fn weights_and_derivatives(self, x: f64) -> (i64, [f64; MAX_SUPPORT], [f64; MAX_SUPPORT]) {
        let first = floor_i64(x - self.half_width()) + 1;
        if self == Kernel::Peskin4 {
            let (w, dw) = peskin4_row(x - (first + 1) as f64);
            return (first, w, dw);
        }
        let mut w = [0.0; MAX_SUPPORT];
        let mut dw = [0.0; MAX_SUPPORT];
        for j in 0..self.support() {
            let r = x - (first + j as i64) as f64;
            (w[j], dw[j]) = (self.phi(r), self.dphi(r));
        }
        (first, w, dw)
    }

    /// First lattice index of the support of a marker at coordinate `x` and the weights
    /// φ(x − (first + j)) for j < [`Kernel::support`] (unused entries are 0).
    ///
    /// The first index is ⌊x − h⌋ + 1 with h the half-width, so that every node with
    /// |x − j| < h is included.
    #[inline(always)]
    pub fn weights(self, x: f64) -> (i64, [f64; MAX_SUPPORT]) {
        let first = floor_i64(x - self.half_width()) + 1;
        if self == Kernel::Peskin4 {
            return (first, peskin4_weights(x - (first + 1) as f64));
        }
        let mut w = [0.0; MAX_SUPPORT];
        for (j, wj) in w.iter_mut().take(self.support()).enumerate() {
            *wj = self.phi(x - (first + j as i64) as f64);
        }
        (first, w)
    }
}

/// The four Peskin weights of a row, φ4(x − (first + j)) for j = 0..4, from
/// t = x − (first + 1) ∈ [0, 1). The four offsets are 1 + t, t, t − 1 and t − 2, and the
/// radicands of both branches of φ4 reduce to the same S² = 1 + 4t − 4t² ∈ [1, 2]:
///
/// w = [(3 − 2t − S), (3 − 2t + S), (1 + 2t + S), (1 + 2t − S)]/8.
///
/// One square root per row instead of four; the same values as [`Kernel::phi`] up to
/// round-off (test `row_form_matches_the_scalar_kernel`).
#[inline]
fn peskin4_weights(t: f64) -> [f64; MAX_SUPPORT] {
    let s = (1.0 + 4.0 * t - 4.0 * t * t).sqrt();
    let (a, b) = (3.0 - 2.0 * t, 1.0 + 2.0 * t);
    [
        (a - s) * 0.125,
        (a + s) * 0.125,
        (b + s) * 0.125,
        (b - s) * 0.125,
    ]
}

/// [`peskin4_weights`] and the derivatives dw_j = φ4′(x − (first + j)) with respect to x:
/// with D = (2 − 4t)/S, dw = [(−2 − D), (−2 + D), (2 + D), (2 − D)]/8 (one division per
/// row). Σ dw = 0 and Σ j dw_j = 1 hold term by term.
#[inline]
fn peskin4_row(t: f64) -> ([f64; MAX_SUPPORT], [f64; MAX_SUPPORT]) {
    let s = (1.0 + 4.0 * t - 4.0 * t * t).sqrt();
    let (a, b) = (3.0 - 2.0 * t, 1.0 + 2.0 * t);
    let d = (2.0 - 4.0 * t) / s;
    (
        [
            (a - s) * 0.125,
            (a + s) * 0.125,
            (b + s) * 0.125,
            (b - s) * 0.125,
        ],
        [
            (-2.0 - d) * 0.125,
            (-2.0 + d) * 0.125,
            (2.0 + d) * 0.125,
            (2.0 - d) * 0.125,
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [Kernel; 3] = [Kernel::Peskin4, Kernel::Roma3, Kernel::Hat2];

    /// The inline floor is `f64::floor` as an integer: integers and their neighbours on both
    /// sides of zero, halves, signed zeros, values near 2^53 and 2^63, ±∞ and NaN.
    #[test]
    fn floor_i64_is_the_floor() {
        let mut xs = vec![0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN];
        for k in -70i64..=70 {
            let x = k as f64 * 0.5;
            xs.extend([x, x.next_up(), x.next_down()]);
        }
        for big in [
            2f64.powi(52),
            2f64.powi(53),
            2f64.powi(62),
            2f64.powi(63),
            1e300,
        ] {
            for x in [big, -big] {
                xs.extend([x, x.next_up(), x.next_down()]);
            }
        }
        for x in xs {
            assert_eq!(floor_i64(x), x.floor() as i64, "x = {x:e}");
        }
    }

    /// Deterministic pseudo-random reals in [−50, 50) (splitmix64).
    fn samples(n: usize) -> impl Iterator<Item = f64> {
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        (0..n).map(move |_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64 * 100.0 - 50.0
        })
    }

    #[test]
    fn partition_of_unity_and_first_moment() {
        // Both identities hold exactly in real arithmetic; the sums of ≤ 4 terms of size ≤ 1
        // carry a few ulp of round-off (the square roots): 1e-14 is ~50 ulp.
        let extra = [0.0, 0.5, 1.0, 1.5, 2.0, -0.5, 1e-17];
        for k in ALL {
            for x in samples(2000).chain(extra) {
                let (first, w) = k.weights(x);
                let s: f64 = w.iter().sum();
                let m: f64 = (0..k.support())
                    .map(|j| (x - (first + j as i64) as f64) * w[j])
                    .sum();
                assert!((s - 1.0).abs() < 1e-14, "{k:?} x={x}: Σφ = {s}");
                assert!(m.abs() < 1e-13, "{k:?} x={x}: Σ(x−j)φ = {m}");
            }
        }
    }

    #[test]
    fn derivatives_match_finite_differences_and_the_moment_identities() {
        for k in ALL {
            for x in samples(2000) {
                let first = k.weights(x).0;
                let dw = k.weight_derivatives(x);
                let s: f64 = dw.iter().sum();
                let m: f64 = (0..k.support())
                    .map(|j| (first + j as i64) as f64 * dw[j])
                    .sum();
                assert!(s.abs() < 1e-12, "{k:?} x={x}: Σφ′ = {s}");
                assert!((m - 1.0).abs() < 1e-10, "{k:?} x={x}: Σ x_j φ′ = {m}");
                // Central differences of φ away from the hat's kinks (|r| = 0, 1): the
                // error is O(h²) for the smooth pieces.
                let h = 1e-6;
                for j in 0..k.support() {
                    let r = x - (first + j as i64) as f64;
                    let near_kink = [0.0, 1.0, 2.0, 0.5, 1.5]
                        .iter()
                        .any(|c| (r.abs() - c).abs() < 1e-4);
                    if near_kink {
                        continue;
                    }
                    let fd = (k.phi(r + h) - k.phi(r - h)) / (2.0 * h);
                    assert!((fd - dw[j]).abs() < 1e-6, "{k:?} r={r}: {fd} vs {}", dw[j]);
                }
            }
        }
    }

    /// Marker coordinates on and next to the branch points of the kernels (nodes, half
    /// nodes, a denormal-scale offset, just below an integer, a large coordinate).
    const EDGES: [f64; 11] = [
        0.0,
        0.5,
        1.0,
        1.5,
        2.0,
        -0.5,
        -1.0,
        -2.0,
        1e-17,
        3.0 - 1e-16,
        37.999_999_999,
    ];

    #[test]
    fn weights_and_derivatives_are_the_separate_calls_bit_for_bit() {
        for k in ALL {
            for x in samples(5000).chain(EDGES) {
                let (first, w) = k.weights(x);
                let dw = k.weight_derivatives(x);
                let (f2, w2, dw2) = k.weights_and_derivatives(x);
                assert_eq!(first, f2);
                assert_eq!(w.map(f64::to_bits), w2.map(f64::to_bits), "{k:?} x={x}");
                assert_eq!(dw.map(f64::to_bits), dw2.map(f64::to_bits), "{k:?} x={x}");
            }
        }
    }

    #[test]
    fn row_form_matches_the_scalar_kernel() {
        // The row form reduces both radicands of φ4 to 1 + 4t − 4t² ∈ [1, 2]: the same real
        // numbers, so the weights agree with φ to a few ulp (1e-15) and the derivatives with
        // φ′ to 1e-14 (a quotient by S ≥ 1).
        let k = Kernel::Peskin4;
        for x in samples(5000).chain(EDGES) {
            let (first, w) = k.weights(x);
            let dw = k.weight_derivatives(x);
            for j in 0..4 {
                let r = x - (first + j as i64) as f64;
                assert!(
                    (w[j] - k.phi(r)).abs() < 1e-15,
                    "x={x} j={j}: {} vs {}",
                    w[j],
                    k.phi(r)
                );
                assert!(
                    (dw[j] - k.dphi(r)).abs() < 1e-14,
                    "x={x} j={j}: {} vs {}",
                    dw[j],
                    k.dphi(r)
                );
            }
        }
    }

    #[test]
    fn second_moment_identity() {
        // Peskin 2002 eq. (6.25): Σφ4² = 3/8; Roma et al. 1999: Σφ3² = 1/2 (round-off 1e-14).
        for (k, target) in [(Kernel::Peskin4, 0.375), (Kernel::Roma3, 0.5)] {
            for x in samples(2000) {
                let (_, w) = k.weights(x);
                let s2: f64 = w.iter().map(|v| v * v).sum();
                assert!((s2 - target).abs() < 1e-14, "{k:?} x={x}: Σφ² = {s2}");
            }
        }
    }

    #[test]
    fn support_widths_and_values() {
        for k in ALL {
            let h = k.half_width();
            // Zero at and beyond the half-width, positive just inside it.
            assert_eq!(k.phi(h), 0.0);
            assert_eq!(k.phi(-h - 0.3), 0.0);
            assert!(k.phi(h - 1e-3) > 0.0, "{k:?}");
            // Even function.
            assert_eq!(k.phi(0.37), k.phi(-0.37));
            // Every weight of the stencil is non-negative and all nodes with a non-zero
            // weight are in it: the weights just outside the stencil vanish.
            for x in samples(500) {
                let (first, w) = k.weights(x);
                assert!(w.iter().all(|&v| v >= 0.0));
                assert_eq!(k.phi(x - (first - 1) as f64), 0.0);
                assert_eq!(k.phi(x - (first + k.support() as i64) as f64), 0.0);
            }
        }
        // Peskin φ4 at the nodes: φ(0) = 1/2, φ(1) = 1/4 (exact in binary).
        assert_eq!(Kernel::Peskin4.phi(0.0), 0.5);
        assert_eq!(Kernel::Peskin4.phi(1.0), 0.25);
        assert_eq!(Kernel::Roma3.phi(0.0), 2.0 / 3.0);
        assert_eq!(Kernel::Peskin4.support(), 4);
        assert_eq!(Kernel::Roma3.support(), 3);
        assert_eq!(Kernel::Hat2.support(), 2);
    }
}
