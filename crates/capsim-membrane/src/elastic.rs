//! In-plane elasticity: linear (constant-strain) triangle finite elements with the Skalak and
//! neo-Hookean strain-energy laws.
//!
//! # Formulation
//! Each triangle t is one constant-strain element (Charrier, Shrivastava & Wu 1989,
//! J. Strain Anal. 24:55; Shrivastava & Tang 1993; Krüger, Varnik & Raabe 2011,
//! Comput. Math. Appl. 61:3485, §2.3). With reference edge vectors E₁ = X₁ − X₀, E₂ = X₂ − X₀ and
//! current ones u₁ = x₁ − x₀, u₂ = x₂ − x₀, the reference and current metrics are
//! G_ab = E_a·E_b and g_ab = u_a·u_b. The right Cauchy–Green tensor in the element plane has
//!
//! ```text
//!   tr C  = G^{ab} g_ab            (G^{ab} = inverse of G_ab)
//!   det C = det g / det G
//!   I1 = λ1² + λ2² − 2 = tr C − 2,     I2 = λ1²λ2² − 1 = det C − 1
//! ```
//!
//! which is the covariant form of the in-plane-rotation + shape-function construction of
//! Charrier et al. and Krüger et al.: identical element, no explicit rotation needed.
//! The discrete energy is E = Σ_t A0_t · w(I1_t, I2_t) (A0_t = reference area) and the nodal
//! forces are its exact negative gradient:
//!
//! ```text
//!   P11 = A0 (w1 G^{11} + w2 g22/detG),   P22 = A0 (w1 G^{22} + w2 g11/detG),
//!   P12 = 2 A0 (w1 G^{12} − w2 g12/detG)            (P_ab = ∂E_t/∂g_ab, w_i = ∂w/∂I_i)
//!   f1 = −(2 P11 u1 + P12 u2),  f2 = −(2 P22 u2 + P12 u1),  f0 = −f1 − f2.
//! ```
//!
//! Units: positions in Δx, Gs in lattice units (force per length), forces in lattice force units.

use crate::error::MembraneError;
use crate::vec3::Vec3;
use serde::{Deserialize, Serialize};

/// Strain-energy law of the membrane (energy per unit reference area).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Law {
    /// Neo-Hookean: w = (Gs/2)(I1 − 1 + 1/(I2 + 1)) (Barthès-Biesel, Diaz & Dhenin 2002).
    NeoHookean,
    /// Skalak: w = (Gs/4)(I1² + 2I1 − 2I2 + C I2²) (Skalak et al. 1973); area modulus
    /// Ks = Gs(1 + 2C).
    Skalak {
        /// Dimensionless area-dilation coefficient C (≥ 0; the paper uses 100).
        c: f64,
    },
}

impl Law {
    /// Energy density and its invariant derivatives `(w, ∂w/∂I1, ∂w/∂I2)` for shear modulus `gs`.
    #[inline]
    pub fn evaluate(&self, gs: f64, i1: f64, i2: f64) -> (f64, f64, f64) {
        match *self {
            Law::NeoHookean => {
                let j2 = i2 + 1.0;
                let inv = 1.0 / j2;
                (0.5 * gs * (i1 - 1.0 + inv), 0.5 * gs, -0.5 * gs * inv * inv)
            }
            Law::Skalak { c } => (
                0.25 * gs * (i1 * i1 + 2.0 * i1 - 2.0 * i2 + c * i2 * i2),
                0.5 * gs * (i1 + 1.0),
                0.5 * gs * (c * i2 - 1.0),
            ),
        }
    }

    /// Principal tension T1 (force per current length) for principal stretches λ1, λ2:
    /// T1 = (1/λ2) ∂w/∂λ1 (Barthès-Biesel 2002). Closed form used by the verification.
    pub fn tension1(&self, gs: f64, l1: f64, l2: f64) -> f64 {
        match *self {
            Law::NeoHookean => (gs / l2) * (l1 - 1.0 / (l1 * l1 * l1 * l2 * l2)),
            Law::Skalak { c } => {
                (gs * l1 / l2) * (l1 * l1 - 1.0 + c * l2 * l2 * (l1 * l1 * l2 * l2 - 1.0))
            }
        }
    }

    /// Lateral stretch λ2 that makes T2 = 0 in uniaxial tension at stretch λ1:
    /// neo-Hookean λ2 = λ1^(−1/2); Skalak λ2² = (1 + Cλ1²)/(1 + Cλ1⁴).
    pub fn uniaxial_lateral_stretch(&self, l1: f64) -> f64 {
        match *self {
            Law::NeoHookean => 1.0 / l1.sqrt(),
            Law::Skalak { c } => ((1.0 + c * l1 * l1) / (1.0 + c * l1.powi(4))).sqrt(),
        }
    }
}

/// Parameters of the in-plane elasticity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ElasticParams {
    /// Surface shear modulus Gs, lattice units (mass/time²). Must be > 0 and finite.
    pub gs: f64,
    /// Constitutive law.
    pub law: Law,
}

impl ElasticParams {
    /// Checks Gs ∈ (0, ∞) and, for Skalak, C ∈ [0, ∞).
    pub fn validate(&self) -> Result<(), MembraneError> {
        if !(self.gs.is_finite() && self.gs > 0.0) {
            return Err(MembraneError::InvalidParameter {
                name: "gs",
                value: self.gs,
                range: "(0, inf)",
            });
        }
        if let Law::Skalak { c } = self.law {
            if !(c.is_finite() && c >= 0.0) {
                return Err(MembraneError::InvalidParameter {
                    name: "c",
                    value: c,
                    range: "[0, inf)",
                });
            }
        }
        Ok(())
    }
}

/// Reference data of one constant-strain element.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ElementReference {
    /// Reference area A0 (Δx²).
    pub area0: f64,
    /// Inverse reference metric `[G^{11}, G^{22}, G^{12}]` (1/Δx²).
    pub ginv: [f64; 3],
    /// 1/det G (1/Δx⁴).
    pub inv_det_g: f64,
}

/// Reference state of a triangulated membrane for the elastic law (closed or open patch).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ElasticReference {
    /// Triangles (node-index triples).
    pub triangles: Vec<[usize; 3]>,
    /// One reference record per triangle.
    pub elements: Vec<ElementReference>,
    /// Number of nodes the triangles index into.
    pub n_nodes: usize,
}

impl ElasticReference {
    /// Precomputes the reference metric of every triangle from the stress-free positions.
    ///
    /// Fails on an out-of-range index or a degenerate reference triangle
    /// (area ≤ 1e-12 × squared longest edge).
    pub fn new(reference: &[Vec3], triangles: &[[usize; 3]]) -> Result<Self, MembraneError> {
        let n = reference.len();
        let mut elements = Vec::with_capacity(triangles.len());
        for (t, tri) in triangles.iter().enumerate() {
            for &i in tri {
                if i >= n {
                    return Err(MembraneError::NodeIndexOutOfRange {
                        triangle: t,
                        node: i,
                        n_nodes: n,
                    });
                }
            }
            let e1 = reference[tri[1]] - reference[tri[0]];
            let e2 = reference[tri[2]] - reference[tri[0]];
            let (g11, g22, g12) = (e1.dot(e1), e2.dot(e2), e1.dot(e2));
            let det = g11 * g22 - g12 * g12;
            let area0 = 0.5 * det.max(0.0).sqrt();
            let scale = g11.max(g22);
            if det.is_nan() || det <= 1e-24 * scale * scale {
                return Err(MembraneError::DegenerateTriangle {
                    triangle: t,
                    area: area0,
                });
            }
            let inv_det_g = 1.0 / det;
            elements.push(ElementReference {
                area0,
                ginv: [g22 * inv_det_g, g11 * inv_det_g, -g12 * inv_det_g],
                inv_det_g,
            });
        }
        Ok(ElasticReference {
            triangles: triangles.to_vec(),
            elements,
            n_nodes: n,
        })
    }

    /// Total reference area Σ A0 (Δx²).
    pub fn area0(&self) -> f64 {
        self.elements.iter().map(|e| e.area0).sum()
    }

    fn check(&self, what: &'static str, len: usize) -> Result<(), MembraneError> {
        if len != self.n_nodes {
            return Err(MembraneError::LengthMismatch {
                what,
                expected: self.n_nodes,
                got: len,
            });
        }
        Ok(())
    }
}

/// Strain invariants (I1, I2) of one element at the current edge vectors u1, u2.
#[inline]
pub fn element_invariants(u1: Vec3, u2: Vec3, el: &ElementReference) -> (f64, f64) {
    let (g11, g22, g12) = (u1.dot(u1), u2.dot(u2), u1.dot(u2));
    let tr = el.ginv[0] * g11 + el.ginv[1] * g22 + 2.0 * el.ginv[2] * g12;
    let detc = (g11 * g22 - g12 * g12) * el.inv_det_g;
    (tr - 2.0, detc - 1.0)
}

#[inline(always)]
fn element_kernel<W: Fn(f64, f64) -> (f64, f64, f64)>(
    forces: &mut [Vec3],
    positions: &[Vec3],
    tri: [usize; 3],
    el: &ElementReference,
    w: &W,
) -> f64 {
    let x0 = positions[tri[0]];
    let u1 = positions[tri[1]] - x0;
    let u2 = positions[tri[2]] - x0;
    let (g11, g22, g12) = (u1.dot(u1), u2.dot(u2), u1.dot(u2));
    let i1 = el.ginv[0] * g11 + el.ginv[1] * g22 + 2.0 * el.ginv[2] * g12 - 2.0;
    let i2 = (g11 * g22 - g12 * g12) * el.inv_det_g - 1.0;
    let (wv, w1, w2) = w(i1, i2);
    let a = el.area0;
    let p11 = a * (w1 * el.ginv[0] + w2 * g22 * el.inv_det_g);
    let p22 = a * (w1 * el.ginv[1] + w2 * g11 * el.inv_det_g);
    let p12 = 2.0 * a * (w1 * el.ginv[2] - w2 * g12 * el.inv_det_g);
    let f1 = -(u1 * (2.0 * p11) + u2 * p12);
    let f2 = -(u2 * (2.0 * p22) + u1 * p12);
    forces[tri[1]] += f1;
    forces[tri[2]] += f2;
    forces[tri[0]] -= f1 + f2;
    a * wv
}

/// Adds the elastic nodal forces F = −∂E/∂x to `forces` and returns the elastic energy
/// E = Σ_t A0_t w(I1_t, I2_t) (lattice energy units). Allocation-free.
pub fn elastic_forces(
    forces: &mut [Vec3],
    positions: &[Vec3],
    reference: &ElasticReference,
    params: &ElasticParams,
) -> Result<f64, MembraneError> {
    elastic_forces_over(
        forces,
        positions,
        reference,
        params,
        0..reference.triangles.len(),
    )
}

/// [`elastic_forces`] over the triangles `elements` only (indices into
/// `reference.triangles`, increasing): a node all of whose triangles are listed receives the
/// same contributions in the same order, so its force is the full one bit for bit; the
/// others' are partial. Returns the listed triangles' energy. Indices out of range are an
/// error.
pub fn elastic_forces_over(
    forces: &mut [Vec3],
    positions: &[Vec3],
    reference: &ElasticReference,
    params: &ElasticParams,
    elements: impl Iterator<Item = usize> + Clone,
) -> Result<f64, MembraneError> {
    elastic_forces_lanes(forces, positions, reference, params, elements, true)
}

/// [`elastic_forces_over`]; with `lanes`, four elements at a time in AVX2 where the CPU has
/// it (the same forces and energy bit for bit, see `tri4`; test
/// `lane_forces_are_the_scalar_ones` in `membrane.rs`).
pub(crate) fn elastic_forces_lanes(
    forces: &mut [Vec3],
    positions: &[Vec3],
    reference: &ElasticReference,
    params: &ElasticParams,
    elements: impl Iterator<Item = usize> + Clone,
    lanes: bool,
) -> Result<f64, MembraneError> {
    reference.check("positions", positions.len())?;
    reference.check("forces", forces.len())?;
    let n = reference.triangles.len();
    if let Some(bad) = elements.clone().find(|&t| t >= n) {
        return Err(MembraneError::LengthMismatch {
            what: "triangle index + 1 (element subset)",
            expected: n,
            got: bad + 1,
        });
    }
    let gs = params.gs;
    // The law is matched once, outside the loop, so that each loop is monomorphised.
    let energy = match params.law {
        Law::NeoHookean => {
            let w = |i1: f64, i2: f64| Law::NeoHookean.evaluate(gs, i1, i2);
            element_loop(forces, positions, reference, elements, &w, params, lanes)
        }
        Law::Skalak { c } => {
            let w = |i1: f64, i2: f64| Law::Skalak { c }.evaluate(gs, i1, i2);
            element_loop(forces, positions, reference, elements, &w, params, lanes)
        }
    };
    Ok(energy)
}

/// The element loop of [`elastic_forces_lanes`] with the law's `w`: batches of four
/// elements in AVX2 lanes (with `lanes` and AVX2), then the rest one by one.
fn element_loop<W: Fn(f64, f64) -> (f64, f64, f64)>(
    forces: &mut [Vec3],
    positions: &[Vec3],
    reference: &ElasticReference,
    elements: impl Iterator<Item = usize>,
    w: &W,
    params: &ElasticParams,
    lanes: bool,
) -> f64 {
    let mut energy = 0.0;
    let rest = crate::batches_of_four(elements, crate::lanes_on(lanes), |batch| {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: the CPU has AVX2 (`lanes_on`).
            let e = unsafe {
                crate::tri4::elastic4(
                    forces,
                    positions,
                    batch.map(|t| reference.triangles[t]),
                    batch.map(|t| &reference.elements[t]),
                    params.law,
                    params.gs,
                )
            };
            for v in e {
                energy += v;
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (batch, params);
    });
    for t in rest {
        let (tri, el) = (reference.triangles[t], &reference.elements[t]);
        energy += element_kernel(forces, positions, tri, el, w);
    }
    energy
}

/// Elastic energy only, E = Σ_t A0_t w(I1_t, I2_t) (for finite-difference checks and diagnostics).
pub fn elastic_energy(
    positions: &[Vec3],
    reference: &ElasticReference,
    params: &ElasticParams,
) -> Result<f64, MembraneError> {
    reference.check("positions", positions.len())?;
    let mut e = 0.0;
    for (tri, el) in reference.triangles.iter().zip(&reference.elements) {
        let x0 = positions[tri[0]];
        let (i1, i2) = element_invariants(positions[tri[1]] - x0, positions[tri[2]] - x0, el);
        e += el.area0 * params.law.evaluate(params.gs, i1, i2).0;
    }
    Ok(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_tensions_match_notes() {
        // physics.md §4 lists 5 significant digits: agreement to 5e-6 absolute (half an ulp
        // of the last printed digit) checks the closed forms themselves.
        let cases = [
            (Law::NeoHookean, 1.5, 1.29279),
            (Law::Skalak { c: 1.0 }, 1.5, 2.78730),
            (Law::Skalak { c: 10.0 }, 1.5, 3.02410),
            (Law::NeoHookean, 1.2, 0.55381),
            (Law::Skalak { c: 1.0 }, 1.2, 0.74566),
            (Law::Skalak { c: 10.0 }, 1.2, 0.83175),
        ];
        for (law, l1, want) in cases {
            let l2 = law.uniaxial_lateral_stretch(l1);
            let t1 = law.tension1(1.0, l1, l2);
            let t2 = law.tension1(1.0, l2, l1);
            assert!(
                (t1 - want).abs() < 5e-6,
                "{law:?} λ1={l1}: T1={t1}, notes {want}"
            );
            // T2 = 0 by construction of λ2; round-off of O(1) terms: 1e-14.
            assert!(t2.abs() < 1e-14, "{law:?}: T2 = {t2}");
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        let p = ElasticParams {
            gs: -1.0,
            law: Law::NeoHookean,
        };
        assert_eq!(
            p.validate(),
            Err(MembraneError::InvalidParameter {
                name: "gs",
                value: -1.0,
                range: "(0, inf)"
            })
        );
        let p = ElasticParams {
            gs: 1.0,
            law: Law::Skalak { c: -0.5 },
        };
        assert!(matches!(
            p.validate(),
            Err(MembraneError::InvalidParameter { name: "c", .. })
        ));
    }
}
