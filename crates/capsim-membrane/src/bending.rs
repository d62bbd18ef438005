//! Bending resistance after Li, Dao, Lim & Suresh 2005 (Biophys. J. 88:3707), the model the
//! paper uses: an energy on the dihedral angle θ_e between the two triangles of every edge,
//!
//! ```text
//!   E_b = k_b Σ_e [1 − cos(θ_e − θ_e0)]
//! ```
//!
//! with θ_e0 the angles of the initial (stress-free) sphere, so the reference sphere carries no
//! bending stress. θ_e is the angle between the outward normals n0, n1 of the two triangles,
//! positive where the surface is convex.
//!
//! # Mapping to the continuum modulus k_c (measured, see docs/membrane.md)
//! Two calibrations of k_b against Helfrich's (k_c/2)∮(2H)² dA are measured by
//! `verify::case_bending_undulation`, `verify::case_bending_cylinder` and
//! `verify::case_bending_sphere`:
//! * **Rigidity** (default, [`BendingMapping::Rigidity`]): a small undulation
//!   z = ε sin(q·x) of a flat equilateral lattice (wave vector along or across an edge family)
//!   and a triangulated cylinder both give k_c,eff = (√3/2) k_b as h → 0, i.e.
//!   **k_b = 2 k_c/√3**, the value quoted with the model (Li et al. 2005; Fedosov, Caswell &
//!   Karniadakis 2010). This is the stiffness against shape changes, which is what the
//!   mechanics of a closed capsule feels.
//! * **Sphere energy** ([`BendingMapping::SphereEnergy`]): the dihedral energy of the sphere
//!   measured from the flat state, S = Σ_e [1 − cos θ_e] ≈ 7.5 on icospheres (Σθ² ≈ 15.0), is
//!   set equal to 8π k_c: k_b = 8π k_c / S ≈ 3.35 k_c. The two differ because the discrete model
//!   carries a Gaussian-curvature term: with k_b = 2k_c/√3 the reference sphere has
//!   E = 0.345 · 8π k_c, i.e. an implied Gaussian modulus k̄ ≈ −1.31 k_c. For a closed surface
//!   ∮K dA = 4π is a constant, so that term exerts no force; matching the absolute sphere
//!   energy instead makes the capsule ≈ 2.9× too stiff in bending.
//!
//! # Forces
//! Exact gradient of θ for the hinge a–b with wings c (triangle a→b→c) and d (triangle b→a→d)
//! (Bridson, Marino & Fedkiw 2003; Tamstorf & Grinspun 2013):
//!
//! ```text
//!   ∂θ/∂c = −|e| n0/|n0|²,  ∂θ/∂d = −|e| n1/|n1|²,   e = b − a,
//!   ∂θ/∂a = −(1 − s_c) ∂θ/∂c − (1 − s_d) ∂θ/∂d,  ∂θ/∂b = −s_c ∂θ/∂c − s_d ∂θ/∂d,
//!   s_c = (c − a)·e/|e|²,  s_d = (d − a)·e/|e|²,
//!   F_i = −k_b sin(θ − θ0) ∂θ/∂x_i.
//! ```
//! Units: k_b and k_c in lattice energy units; forces in lattice force units.

use crate::error::MembraneError;
use crate::mesh::Mesh;
use crate::vec3::Vec3;
use serde::{Deserialize, Serialize};

/// How the dihedral constant k_b is obtained from the continuum bending modulus k_c.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum BendingMapping {
    /// k_b = 2 k_c/√3 (Li et al. 2005; Fedosov et al. 2010): the bending rigidity against
    /// shape changes equals k_c (measured by undulation and cylinder calibrations). Default.
    Rigidity,
    /// k_b = 8π k_c / Σ_e[1 − cos θ_e,sphere]: the reference sphere's energy relative to the
    /// flat state equals Helfrich's 8π k_c exactly on this mesh (k_b ≈ 3.35 k_c; ≈ 2.9× stiffer
    /// against shape changes than `Rigidity`).
    SphereEnergy,
    /// The given number is k_b itself (no mapping).
    Direct,
}

/// Parameters of the bending term.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BendingParams {
    /// Bending modulus in lattice energy units: k_c for the mapped variants, k_b for
    /// [`BendingMapping::Direct`]. Zero disables bending (its evaluation is skipped). ≥ 0.
    pub modulus: f64,
    /// Mapping from `modulus` to the dihedral constant k_b.
    pub mapping: BendingMapping,
}

impl BendingParams {
    /// Continuum modulus k_c with the default [`BendingMapping::Rigidity`] mapping.
    pub fn from_kc(kc: f64) -> BendingParams {
        BendingParams {
            modulus: kc,
            mapping: BendingMapping::Rigidity,
        }
    }

    /// No bending resistance.
    pub const NONE: BendingParams = BendingParams {
        modulus: 0.0,
        mapping: BendingMapping::Direct,
    };

    /// Checks modulus ∈ [0, ∞).
    pub fn validate(&self) -> Result<(), MembraneError> {
        if !(self.modulus.is_finite() && self.modulus >= 0.0) {
            return Err(MembraneError::InvalidParameter {
                name: "bending.modulus",
                value: self.modulus,
                range: "[0, inf)",
            });
        }
        Ok(())
    }

    /// The dihedral constant k_b for this mesh reference.
    pub fn kb(&self, reference: &BendingReference) -> f64 {
        match self.mapping {
            BendingMapping::SphereEnergy => {
                8.0 * std::f64::consts::PI * self.modulus / reference.flat_energy_sum
            }
            BendingMapping::Rigidity => 2.0 * self.modulus / 3.0_f64.sqrt(),
            BendingMapping::Direct => self.modulus,
        }
    }
}

/// Reference state of the bending model: one hinge per edge and its rest angle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BendingReference {
    /// Hinges `[a, b, c, d]`: edge a–b, wing c in triangle a→b→c, wing d in triangle b→a→d.
    pub hinges: Vec<[usize; 4]>,
    /// `[cos θ0, sin θ0]` per hinge.
    pub rest: Vec<[f64; 2]>,
    /// S = Σ_e [1 − cos θ_e0]: the reference shape's energy per unit k_b relative to the flat
    /// state (used by [`BendingMapping::SphereEnergy`]).
    pub flat_energy_sum: f64,
    /// Σ_e θ_e0² of the reference shape (reported; ≈ 15.0 on icospheres).
    pub sum_theta0_sq: f64,
    n_nodes: usize,
}

/// Signed dihedral angle data of one hinge: `(cos θ, sin θ)` and the geometric pieces reused
/// by the gradient.
#[inline(always)]
fn hinge_geometry(p: &[Vec3], h: [usize; 4]) -> (f64, f64, Vec3, Vec3, Vec3, f64, f64) {
    let (a, b, c, d) = (p[h[0]], p[h[1]], p[h[2]], p[h[3]]);
    let e = b - a;
    let n0 = e.cross(c - a);
    let n1 = (d - a).cross(e); // = (a − b) × (d − b), outward for triangle b→a→d
    let nn0 = n0.norm2();
    let nn1 = n1.norm2();
    let le = e.norm();
    let inv = 1.0 / (nn0 * nn1).sqrt();
    let cos = n0.dot(n1) * inv;
    let sin = n0.cross(n1).dot(e) * inv / le;
    (cos, sin, e, n0, n1, nn0, nn1)
}

/// Signed dihedral angle θ (radians) of hinge `h` at `positions`; positive where convex.
pub fn dihedral_angle(positions: &[Vec3], h: [usize; 4]) -> f64 {
    let (cos, sin, ..) = hinge_geometry(positions, h);
    sin.atan2(cos)
}

impl BendingReference {
    /// Hinges and rest angles from the mesh's reference positions.
    pub fn new(mesh: &Mesh) -> Self {
        let hinges: Vec<[usize; 4]> = mesh
            .edges
            .iter()
            .map(|e| [e.nodes[0], e.nodes[1], e.opposite[0], e.opposite[1]])
            .collect();
        let mut rest = Vec::with_capacity(hinges.len());
        let mut s = 0.0;
        let mut s2 = 0.0;
        for &h in &hinges {
            let (c, si, ..) = hinge_geometry(&mesh.reference, h);
            let th = si.atan2(c);
            rest.push([th.cos(), th.sin()]);
            s += 1.0 - th.cos();
            s2 += th * th;
        }
        BendingReference {
            hinges,
            rest,
            flat_energy_sum: s,
            sum_theta0_sq: s2,
            n_nodes: mesh.n_nodes(),
        }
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

/// Adds the bending forces F = −∂E_b/∂x to `forces`; returns E_b = k_b Σ[1 − cos(θ − θ0)].
/// `kb == 0` returns 0 without touching the mesh. Allocation-free.
pub fn bending_forces(
    forces: &mut [Vec3],
    positions: &[Vec3],
    reference: &BendingReference,
    kb: f64,
) -> Result<f64, MembraneError> {
    bending_forces_over(forces, positions, reference, kb, 0..reference.hinges.len())
}

/// [`bending_forces`] over the hinges `hinges` only (indices into `reference.hinges`,
/// increasing): a node all of whose hinges are listed receives its full force bit for bit
/// (as [`crate::elastic::elastic_forces_over`]). Indices out of range are an error.
pub fn bending_forces_over(
    forces: &mut [Vec3],
    positions: &[Vec3],
    reference: &BendingReference,
    kb: f64,
    hinges: impl Iterator<Item = usize> + Clone,
) -> Result<f64, MembraneError> {
    bending_forces_lanes(forces, positions, reference, kb, hinges, true)
}

/// [`bending_forces_over`]; with `lanes`, four hinges at a time in AVX2 where the CPU has it
/// (the same forces and energy bit for bit, see `tri4`; test
/// `lane_forces_are_the_scalar_ones` in `membrane.rs`).
pub(crate) fn bending_forces_lanes(
    forces: &mut [Vec3],
    positions: &[Vec3],
    reference: &BendingReference,
    kb: f64,
    hinges: impl Iterator<Item = usize> + Clone,
    lanes: bool,
) -> Result<f64, MembraneError> {
    reference.check("positions", positions.len())?;
    reference.check("forces", forces.len())?;
    let n = reference.hinges.len();
    if let Some(bad) = hinges.clone().find(|&k| k >= n) {
        return Err(MembraneError::LengthMismatch {
            what: "hinge index + 1 (element subset)",
            expected: n,
            got: bad + 1,
        });
    }
    if kb == 0.0 {
        return Ok(0.0);
    }
    let mut energy = 0.0;
    let rest = crate::batches_of_four(hinges, crate::lanes_on(lanes), |batch| {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: the CPU has AVX2 (`lanes_on`).
            let e = unsafe {
                crate::tri4::bending4(
                    forces,
                    positions,
                    batch.map(|k| reference.hinges[k]),
                    batch.map(|k| reference.rest[k]),
                    kb,
                )
            };
            for v in e {
                energy += v;
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = batch;
    });
    for k in rest {
        energy += hinge_forces(forces, positions, reference, kb, k);
    }
    Ok(kb * energy)
}

/// Adds the forces of hinge `k` to `forces` and returns its energy term 1 − cos(θ − θ0).
#[inline(always)]
fn hinge_forces(
    forces: &mut [Vec3],
    positions: &[Vec3],
    reference: &BendingReference,
    kb: f64,
    k: usize,
) -> f64 {
    {
        let (h, [c0, s0]) = (reference.hinges[k], reference.rest[k]);
        let (cos, sin, e, n0, n1, nn0, nn1) = hinge_geometry(positions, h);
        // cos(θ−θ0) and sin(θ−θ0) without trigonometric calls.
        let cd = cos * c0 + sin * s0;
        let sd = sin * c0 - cos * s0;
        let inv_e2 = 1.0 / e.norm2();
        let le = (e.norm2()).sqrt();
        let gc = n0 * (-le / nn0);
        let gd = n1 * (-le / nn1);
        let a = positions[h[0]];
        let sc = (positions[h[2]] - a).dot(e) * inv_e2;
        let sdd = (positions[h[3]] - a).dot(e) * inv_e2;
        let ga = gc * (-(1.0 - sc)) - gd * (1.0 - sdd);
        let gb = gc * (-sc) - gd * sdd;
        let k = -kb * sd;
        forces[h[0]] += ga * k;
        forces[h[1]] += gb * k;
        forces[h[2]] += gc * k;
        forces[h[3]] += gd * k;
        1.0 - cd
    }
}

/// Bending energy only, E_b = k_b Σ[1 − cos(θ − θ0)].
pub fn bending_energy(
    positions: &[Vec3],
    reference: &BendingReference,
    kb: f64,
) -> Result<f64, MembraneError> {
    reference.check("positions", positions.len())?;
    let mut energy = 0.0;
    for (&h, &[c0, s0]) in reference.hinges.iter().zip(&reference.rest) {
        let (cos, sin, ..) = hinge_geometry(positions, h);
        energy += 1.0 - (cos * c0 + sin * s0);
    }
    Ok(kb * energy)
}

/// Bending energy of `positions` measured from the flat state (θ0 = 0 on every hinge):
/// k_b Σ[1 − cos θ]. For the reference sphere this is k_b · S, compared with 8π k_c.
pub fn bending_energy_from_flat(positions: &[Vec3], reference: &BendingReference, kb: f64) -> f64 {
    reference
        .hinges
        .iter()
        .map(|&h| 1.0 - hinge_geometry(positions, h).0)
        .sum::<f64>()
        * kb
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn convex_roof_has_positive_angle() {
        // Roof with its ridge along x, wings dropping by s = 0.25 over a unit half-width:
        // θ = 2·atan(0.25) exactly (each normal tilts by atan(s)).
        let p = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.5, 1.0, -0.25),
            Vec3::new(0.5, -1.0, -0.25),
        ];
        let th = dihedral_angle(&p, [0, 1, 2, 3]);
        assert!((th - 2.0 * 0.25_f64.atan()).abs() < 1e-15, "θ = {th}");
    }
}
