//! # capsim-membrane
//!
//! Mechanics of the elastic capsule membrane of capsim (Takeishi & Rosti, "Enhanced axial
//! migration of a deformable capsule in pulsatile channel flows"): an icosphere mesh
//! ([`mesh`]), linear-triangle finite elements with the Skalak and neo-Hookean laws
//! ([`elastic`]), the dihedral bending model of Li et al. 2005 ([`bending`]), volume
//! conservation ([`volume`]), exact polyhedral geometry ([`geometry`]) and shape diagnostics
//! ([`diagnostics`]). [`Membrane`] assembles them; [`verify::verify_all`] runs every
//! verification case and [`bench::bench_force_eval`] times one force evaluation.
//!
//! Everything is in lattice units (Δx = Δt = ρ = 1): positions in Δx, Gs in force/length,
//! bending moduli in energy, forces in lattice force units. Unit conversion lives elsewhere.
//! The crate does not depend on the fluid solver.
#![warn(missing_docs)]

/// The number of leading triangles that the AVX2 pass `$call` of [`tri4`] handled: 0 when
/// `$lanes` is false, without AVX2, or off x86_64 (the caller's scalar loop then takes them
/// all).
macro_rules! tri4_lanes {
    ($lanes:expr, $call:expr) => {{
        #[cfg(target_arch = "x86_64")]
        let done = if crate::lanes_on($lanes) {
            // SAFETY: the CPU has AVX2 (checked by `lanes_on`).
            unsafe { $call }
        } else {
            0
        };
        #[cfg(not(target_arch = "x86_64"))]
        let done = {
            let _ = crate::lanes_on($lanes);
            0
        };
        done
    }};
}

/// Whether the AVX2 lanes of [`tri4`] are used (asked for with `lanes`, on x86_64, with
/// AVX2 and not switched off).
#[inline]
pub(crate) fn lanes_on(lanes: bool) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        lanes && tri4::available()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = lanes;
        false
    }
}

/// Hands the items of `it` to `full` in whole batches of four when `lanes` (in order), and
/// returns the items left for the caller's scalar loop: fewer than four at the end, or all of
/// them without `lanes`.
pub(crate) fn batches_of_four<I: Iterator<Item = usize>>(
    mut it: I,
    lanes: bool,
    mut full: impl FnMut([usize; 4]),
) -> std::iter::Chain<std::iter::Take<std::array::IntoIter<usize, 4>>, I> {
    if lanes {
        loop {
            let mut batch = [0; 4];
            let mut got = 0;
            while got < 4 {
                match it.next() {
                    Some(v) => {
                        batch[got] = v;
                        got += 1;
                    }
                    None => break,
                }
            }
            if got < 4 {
                return batch.into_iter().take(got).chain(it);
            }
            full(batch);
        }
    }
    [0; 4].into_iter().take(0).chain(it)
}

pub mod bench;
pub mod bending;
pub mod diagnostics;
pub mod elastic;
pub mod error;
pub mod geometry;
pub mod membrane;
pub mod mesh;
pub mod rng;
#[cfg(target_arch = "x86_64")]
mod tri4;
pub mod vec3;
pub mod verify;
pub mod volume;

pub use bench::bench_force_eval;
pub use bending::{BendingMapping, BendingParams};
pub use diagnostics::{EquivalentEllipsoid, ShearDeformation};
pub use elastic::{ElasticParams, Law};
pub use error::MembraneError;
pub use membrane::{ElementSubset, Energies, Membrane, MembraneParams, Workspace};
pub use mesh::{suggest_level, EdgeStats, Mesh};
pub use vec3::Vec3;
pub use verify::{verify_all, MembraneVerifyReport};
pub use volume::VolumeCorrection;
