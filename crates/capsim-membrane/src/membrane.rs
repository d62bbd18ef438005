//! The assembled capsule membrane: mesh + reference state + validated parameters, with one call
//! for all nodal forces (elastic + bending + volume penalty) and one for the volume correction.
//!
//! The model is immutable during a run. Node positions are caller-owned state (lattice units,
//! one per mesh node); forces are written into a caller-owned buffer; scratch for the volume
//! correction lives in a [`Workspace`]. Nothing here allocates per call.

use crate::bending::{bending_energy, bending_forces_lanes, BendingParams, BendingReference};
use crate::diagnostics::EquivalentEllipsoid;
use crate::elastic::{elastic_energy, elastic_forces_lanes, ElasticParams, ElasticReference};
use crate::error::MembraneError;
use crate::geometry::{area, centroid, moments, Moments};
use crate::mesh::Mesh;
use crate::vec3::Vec3;
use crate::volume::{
    correct_volume, correct_volume_recentred, correct_volume_recentred_linear,
    volume_penalty_energy, volume_penalty_forces_over, VolumeCorrection,
};
use serde::{Deserialize, Serialize};

/// All membrane parameters, lattice units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MembraneParams {
    /// In-plane law and shear modulus Gs.
    pub elastic: ElasticParams,
    /// Bending modulus and its mapping (modulus 0 = no bending, skipped).
    pub bending: BendingParams,
    /// Volume penalty stiffness k_V (lattice pressure units, force/Δx²); 0 disables the
    /// penalty (the default: the volume is kept by [`Membrane::correct_volume`] instead).
    pub volume_penalty: f64,
}

impl MembraneParams {
    /// Validates every field; the error names the first bad value and its range.
    pub fn validate(&self) -> Result<(), MembraneError> {
        self.elastic.validate()?;
        self.bending.validate()?;
        if !(self.volume_penalty.is_finite() && self.volume_penalty >= 0.0) {
            return Err(MembraneError::InvalidParameter {
                name: "volume_penalty",
                value: self.volume_penalty,
                range: "[0, inf)",
            });
        }
        Ok(())
    }
}

/// Energies of one evaluation (lattice energy units).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Energies {
    /// In-plane elastic energy Σ A0 w.
    pub elastic: f64,
    /// Bending energy k_b Σ[1 − cos(θ − θ0)].
    pub bending: f64,
    /// Volume penalty energy k_V (V − V0)²/(2V0).
    pub volume: f64,
}

impl Energies {
    /// Sum of all terms.
    pub fn total(&self) -> f64 {
        self.elastic + self.bending + self.volume
    }
}

/// Caller-owned scratch for [`Membrane::correct_volume`].
#[derive(Clone, Debug)]
pub struct Workspace {
    gradient: Vec<Vec3>,
}

/// A subset of a membrane's elements ([`Membrane::elements_touching`]), in increasing order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ElementSubset {
    /// Triangle indices.
    pub triangles: Vec<u32>,
    /// Bending hinge indices.
    pub hinges: Vec<u32>,
}

/// A capsule membrane model: topology, reference state and parameters.
#[derive(Clone, Debug)]
pub struct Membrane {
    /// Mesh topology and reference positions.
    pub mesh: Mesh,
    /// Elastic reference state.
    pub elastic: ElasticReference,
    /// Bending hinges and rest angles.
    pub bending: BendingReference,
    /// Validated parameters.
    pub params: MembraneParams,
    /// Dihedral constant k_b obtained from `params.bending` (lattice energy units).
    pub kb: f64,
    /// Reference (target) enclosed volume V0 of the reference mesh (Δx³).
    pub v0: f64,
}

impl Membrane {
    /// Builds the model; the reference state is `mesh.reference`.
    pub fn new(mesh: Mesh, params: MembraneParams) -> Result<Self, MembraneError> {
        params.validate()?;
        let elastic = ElasticReference::new(&mesh.reference, &mesh.triangles)?;
        let bending = BendingReference::new(&mesh);
        let v0 = crate::geometry::volume(&mesh.reference, &mesh.triangles);
        if v0.is_nan() || v0 <= 0.0 {
            return Err(MembraneError::NonPositiveVolume { volume: v0 });
        }
        let kb = params.bending.kb(&bending);
        Ok(Membrane {
            mesh,
            elastic,
            bending,
            params,
            kb,
            v0,
        })
    }

    /// Icosphere capsule of radius `radius` (Δx) at subdivision `level`, centred at the origin.
    pub fn icosphere(
        level: u32,
        radius: f64,
        params: MembraneParams,
    ) -> Result<Self, MembraneError> {
        Membrane::new(Mesh::icosphere(level, radius)?, params)
    }

    /// Number of nodes (the length of every position/force buffer).
    pub fn n_nodes(&self) -> usize {
        self.mesh.n_nodes()
    }

    /// Reference positions translated by `offset` (initial state of a capsule placed at `offset`).
    pub fn initial_positions(&self, offset: Vec3) -> Vec<Vec3> {
        self.mesh.reference.iter().map(|&p| p + offset).collect()
    }

    /// Scratch for the volume correction.
    pub fn workspace(&self) -> Workspace {
        Workspace {
            gradient: vec![Vec3::ZERO; self.n_nodes()],
        }
    }

    /// Overwrites `forces` with the total membrane force on every node,
    /// F = −∂(E_elastic + E_bending + E_volume)/∂x (lattice force units), and returns the
    /// energies. Bending is skipped when k_b = 0, the penalty when k_V = 0. Allocation-free.
    pub fn forces(
        &self,
        forces: &mut [Vec3],
        positions: &[Vec3],
    ) -> Result<Energies, MembraneError> {
        self.forces_over(
            forces,
            positions,
            0..self.mesh.triangles.len(),
            0..self.bending.hinges.len(),
            true,
        )
    }

    /// The elements (triangles and bending hinges) that touch at least one node with
    /// `wanted[node]`: [`Membrane::forces_on`] over them gives those nodes their full force.
    pub fn elements_touching(&self, wanted: &[bool]) -> Result<ElementSubset, MembraneError> {
        self.mesh.check_len("node flags", wanted.len())?;
        let any = |nodes: &[usize]| nodes.iter().any(|&n| wanted[n]);
        Ok(ElementSubset {
            triangles: (0..self.mesh.triangles.len() as u32)
                .filter(|&t| any(&self.mesh.triangles[t as usize]))
                .collect(),
            hinges: (0..self.bending.hinges.len() as u32)
                .filter(|&h| any(&self.bending.hinges[h as usize]))
                .collect(),
        })
    }

    /// [`Membrane::forces`] over the elements of `subset` only: every node that
    /// [`Membrane::elements_touching`] was asked for gets its force bit for bit (the same
    /// contributions in the same order); the other nodes' forces are partial and must not be
    /// used. The volume penalty's volume is the whole mesh's. Returns the elastic and bending
    /// energies of the listed elements and the whole mesh's volume-penalty energy.
    /// Allocation-free.
    pub fn forces_on(
        &self,
        forces: &mut [Vec3],
        positions: &[Vec3],
        subset: &ElementSubset,
    ) -> Result<Energies, MembraneError> {
        self.forces_over(
            forces,
            positions,
            subset.triangles.iter().map(|&t| t as usize),
            subset.hinges.iter().map(|&h| h as usize),
            true,
        )
    }

    /// The forces of the triangles `tris` and hinges `hinges` (increasing indices), zeroed
    /// first: elastic, bending, then the volume penalty (with the whole mesh's volume). With
    /// `lanes`, the elements and hinges go four at a time in AVX2 where the CPU has it (the
    /// same values bit for bit, see `tri4`).
    fn forces_over(
        &self,
        forces: &mut [Vec3],
        positions: &[Vec3],
        tris: impl Iterator<Item = usize> + Clone,
        hinges: impl Iterator<Item = usize> + Clone,
        lanes: bool,
    ) -> Result<Energies, MembraneError> {
        self.mesh.check_len("positions", positions.len())?;
        self.mesh.check_len("forces", forces.len())?;
        forces.iter_mut().for_each(|f| *f = Vec3::ZERO);
        let elastic = elastic_forces_lanes(
            forces,
            positions,
            &self.elastic,
            &self.params.elastic,
            tris.clone(),
            lanes,
        )?;
        let bending =
            bending_forces_lanes(forces, positions, &self.bending, self.kb, hinges, lanes)?;
        let volume = volume_penalty_forces_over(
            forces,
            positions,
            &self.mesh.triangles,
            tris,
            self.v0,
            self.params.volume_penalty,
        );
        Ok(Energies {
            elastic,
            bending,
            volume,
        })
    }

    /// Energies only (same terms as [`Membrane::forces`]).
    pub fn energies(&self, positions: &[Vec3]) -> Result<Energies, MembraneError> {
        self.mesh.check_len("positions", positions.len())?;
        Ok(Energies {
            elastic: elastic_energy(positions, &self.elastic, &self.params.elastic)?,
            bending: if self.kb == 0.0 {
                0.0
            } else {
                bending_energy(positions, &self.bending, self.kb)?
            },
            volume: volume_penalty_energy(
                positions,
                &self.mesh.triangles,
                self.v0,
                self.params.volume_penalty,
            ),
        })
    }

    /// Restores the enclosed volume to V0 (see [`crate::volume::correct_volume`]).
    pub fn correct_volume(
        &self,
        positions: &mut [Vec3],
        workspace: &mut Workspace,
        recentre: bool,
    ) -> Result<VolumeCorrection, MembraneError> {
        self.mesh.check_len("positions", positions.len())?;
        correct_volume(
            positions,
            &mut workspace.gradient,
            &self.mesh.triangles,
            self.v0,
            recentre,
        )
    }

    /// [`Membrane::correct_volume`] with the recentring and without the report (one pass
    /// over the triangles fewer), returning the centroid it restores (see
    /// [`crate::volume::correct_volume_recentred`]).
    pub fn correct_volume_recentred(
        &self,
        positions: &mut [Vec3],
        workspace: &mut Workspace,
    ) -> Result<Vec3, MembraneError> {
        self.mesh.check_len("positions", positions.len())?;
        correct_volume_recentred(
            positions,
            &mut workspace.gradient,
            &self.mesh.triangles,
            self.v0,
        )
    }

    /// [`Membrane::correct_volume_recentred`] by one linear step where that leaves the volume
    /// within `tolerance` of V0 (relative), see
    /// [`crate::volume::correct_volume_recentred_linear`].
    pub fn correct_volume_recentred_linear(
        &self,
        positions: &mut [Vec3],
        workspace: &mut Workspace,
        tolerance: f64,
    ) -> Result<Vec3, MembraneError> {
        self.mesh.check_len("positions", positions.len())?;
        correct_volume_recentred_linear(
            positions,
            &mut workspace.gradient,
            &self.mesh.triangles,
            self.v0,
            tolerance,
        )
    }

    /// Volume, centroid and second moments at `positions`.
    pub fn moments(&self, positions: &[Vec3]) -> Moments {
        moments(positions, &self.mesh.triangles)
    }

    /// The centroid of [`Membrane::moments`] at `positions`, bit for bit, without the second
    /// moments.
    pub fn centroid(&self, positions: &[Vec3]) -> Vec3 {
        centroid(positions, &self.mesh.triangles)
    }

    /// Surface area at `positions` (Δx²).
    pub fn area(&self, positions: &[Vec3]) -> f64 {
        area(positions, &self.mesh.triangles)
    }

    /// Equivalent ellipsoid (semi-axes, D12, inclination) at `positions`.
    pub fn ellipsoid(&self, positions: &[Vec3]) -> Result<EquivalentEllipsoid, MembraneError> {
        EquivalentEllipsoid::of(positions, &self.mesh.triangles)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bending::BendingMapping;
    use crate::elastic::elastic_forces;
    use crate::elastic::Law;

    fn params(kc: f64) -> MembraneParams {
        MembraneParams {
            elastic: ElasticParams {
                gs: 1.0,
                law: Law::NeoHookean,
            },
            bending: BendingParams::from_kc(kc),
            volume_penalty: 0.0,
        }
    }

    /// The AVX2 lanes of `tri4` give the scalar element and hinge loops bit for bit: forces
    /// and energies, for both laws, with bending, on the whole mesh and on element subsets
    /// of every remainder mod 4 (which the scalar tail finishes).
    #[test]
    fn lane_forces_are_the_scalar_ones() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            assert!(
                crate::tri4::available(),
                "CAPSIM_MEMBRANE_LANES=off: this test would compare the scalar path with itself"
            );
        }
        let bits = |v: &Vec3| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
        for law in [Law::NeoHookean, Law::Skalak { c: 10.0 }] {
            let mut p = params(0.05);
            p.elastic.law = law;
            let m = Membrane::icosphere(3, 6.0, p).unwrap();
            assert!(m.kb > 0.0);
            let mut x = m.initial_positions(Vec3::new(3.0, -2.0, 40.0));
            crate::rng::perturb(&mut x, 0.15, 9);
            let nt = m.mesh.triangles.len();
            let nh = m.bending.hinges.len();
            for cut in 0..4 {
                let (tris, hinges) = (0..nt - cut, 0..nh - (3 - cut));
                let mut f1 = vec![Vec3::ZERO; m.n_nodes()];
                let mut f2 = vec![Vec3::ZERO; m.n_nodes()];
                let e1 = m
                    .forces_over(&mut f1, &x, tris.clone(), hinges.clone(), true)
                    .unwrap();
                let e2 = m.forces_over(&mut f2, &x, tris, hinges, false).unwrap();
                assert_eq!(e1.elastic.to_bits(), e2.elastic.to_bits(), "{law:?} {cut}");
                assert_eq!(e1.bending.to_bits(), e2.bending.to_bits(), "{law:?} {cut}");
                assert!(f1.iter().zip(&f2).all(|(a, b)| bits(a) == bits(b)));
                assert!(
                    f1.iter().any(|f| f.norm() > 1e-6),
                    "forces are not all zero"
                );
            }
        }
    }

    #[test]
    fn zero_bending_is_skipped_and_matches_elastic_only() {
        let m = Membrane::icosphere(2, 4.0, params(0.0)).unwrap();
        assert_eq!(m.kb, 0.0);
        let mut x = m.initial_positions(Vec3::ZERO);
        crate::rng::perturb(&mut x, 0.1, 1);
        let mut f = vec![Vec3::ZERO; m.n_nodes()];
        let e = m.forces(&mut f, &x).unwrap();
        let mut g = vec![Vec3::ZERO; m.n_nodes()];
        let ee = elastic_forces(&mut g, &x, &m.elastic, &m.params.elastic).unwrap();
        // Identical operations in identical order: bitwise equal (tolerance 0).
        assert_eq!(e.bending, 0.0);
        assert_eq!(e.elastic, ee);
        assert_eq!(f, g);
    }

    /// `forces_on` over the elements touching a set of nodes gives those nodes the force of
    /// `forces` bit for bit (elastic Skalak, bending and the volume penalty), with about
    /// half the elements for half the nodes.
    #[test]
    fn forces_on_a_subset_are_the_full_forces_of_its_nodes() {
        let mut p = params(0.5);
        p.elastic.law = Law::Skalak { c: 10.0 };
        p.volume_penalty = 3.0;
        let m = Membrane::icosphere(3, 6.0, p).unwrap();
        let mut x = m.initial_positions(Vec3::ZERO);
        crate::rng::perturb(&mut x, 0.2, 7);
        let wanted: Vec<bool> = x.iter().map(|q| q.y >= 0.0).collect();
        let subset = m.elements_touching(&wanted).unwrap();
        let share = subset.triangles.len() as f64 / m.mesh.triangles.len() as f64;
        assert!((0.5..0.62).contains(&share), "{share}");
        let mut full = vec![Vec3::ZERO; m.n_nodes()];
        m.forces(&mut full, &x).unwrap();
        let mut part = vec![Vec3::new(1.0, 1.0, 1.0); m.n_nodes()];
        m.forces_on(&mut part, &x, &subset).unwrap();
        for (k, &w) in wanted.iter().enumerate() {
            if w {
                assert_eq!(part[k], full[k], "node {k}");
            }
        }
        // The other nodes are not all complete: the subset is a real cut.
        assert!((0..m.n_nodes()).any(|k| !wanted[k] && part[k] != full[k]));
        // An index beyond the mesh is refused.
        let bad = ElementSubset {
            triangles: vec![u32::MAX],
            hinges: Vec::new(),
        };
        assert!(m.forces_on(&mut part, &x, &bad).is_err());
    }

    #[test]
    fn mapping_constants() {
        let m = Membrane::icosphere(2, 4.0, params(3.0)).unwrap();
        // Rigidity mapping k_b = 2k_c/√3 (round-off: 1e-15 relative).
        assert!((m.kb - 2.0 * 3.0 / 3.0_f64.sqrt()).abs() < 1e-14);
        let mut p = params(3.0);
        p.bending.mapping = BendingMapping::Direct;
        assert_eq!(Membrane::icosphere(2, 4.0, p).unwrap().kb, 3.0);
    }

    #[test]
    fn typed_errors_name_the_bad_value() {
        let mut p = params(0.0);
        p.volume_penalty = -2.0;
        assert_eq!(
            Membrane::icosphere(2, 4.0, p).unwrap_err(),
            MembraneError::InvalidParameter {
                name: "volume_penalty",
                value: -2.0,
                range: "[0, inf)"
            }
        );
        let m = Membrane::icosphere(2, 4.0, params(0.0)).unwrap();
        let x = vec![Vec3::ZERO; 5];
        let mut f = vec![Vec3::ZERO; m.n_nodes()];
        assert_eq!(
            m.forces(&mut f, &x).unwrap_err(),
            MembraneError::LengthMismatch {
                what: "positions",
                expected: 162,
                got: 5
            }
        );
        let msg = MembraneError::InvalidLevel {
            level: 9,
            min: 2,
            max: 5,
        }
        .to_string();
        assert_eq!(
            msg,
            "icosphere level 9 is outside the supported range 2..=5"
        );
    }
}
