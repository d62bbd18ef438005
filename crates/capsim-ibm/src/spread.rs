//! Force spreading f(x) = Σ_k F_k δ_h(x − X_k) (Δx = 1: a force F in lattice force units
//! becomes a force density in force/Δx³), accumulated into the fluid's force field.
//!
//! # Near the wall
//! The weights of each marker are renormalized over the fluid nodes of its support,
//! f(x) = Σ_k F_k δ_h(x − X_k) / W_k with W_k = Σ_{fluid x} δ_h(x − X_k), so that no momentum
//! is put into solid nodes (where the fluid solver would ignore it) and Σ_x f = Σ_k F_k
//! exactly (to round-off). Away from walls W_k = 1 and this is the plain Peskin spreading.
//! A marker whose support holds no fluid node cannot spread; its force is reported in
//! [`SpreadReport::lost`] (a marker in that state has left the fluid, see
//! [`crate::markers_outside`]).

use capsim_lattice::{Geometry, Real};
use capsim_membrane::Vec3;
use serde::Serialize;

use crate::error::IbmError;
use crate::interpolate::IbmParams;
use crate::scratch::{check_len, check_positions, Scratch};
use crate::stencil::{Stencil, OUTSIDE};

/// What one spreading did (lattice force units).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SpreadReport {
    /// Σ_k F_k over all markers.
    pub marker_force: [f64; 3],
    /// Force of markers without any fluid node in their support (not spread).
    pub lost: [f64; 3],
    /// Markers whose weights were renormalized (support reaching solid nodes).
    pub renormalized: usize,
    /// Smallest fluid weight W_k among the markers that spread (1 away from walls).
    pub min_fluid_weight: f64,
}

/// Adds the spread marker forces to `force_field` (the fluid's per-node force density
/// arrays, natural index; see `Fluid::enable_force_field`). Nodes written are remembered in
/// `scratch` so that [`clear_spread`] can zero them before the next step. Allocation-free
/// unless more nodes are touched than the scratch was sized for.
pub fn spread<T: Real>(
    force_field: &mut [Vec<T>; 3],
    scratch: &mut Scratch,
    forces: &[Vec3],
    positions: &[Vec3],
    geom: &Geometry,
    params: &IbmParams,
) -> Result<SpreadReport, IbmError> {
    check_len("forces", positions.len(), forces.len())?;
    scratch.check(geom)?;
    for f in force_field.iter() {
        check_len("force field", geom.box_nodes(), f.len())?;
    }
    check_positions(positions)?;
    let mut report = SpreadReport {
        min_fluid_weight: f64::INFINITY,
        ..SpreadReport::default()
    };
    let [fx, fy, fz] = force_field;
    for (&force, &p) in forces.iter().zip(positions) {
        for a in 0..3 {
            report.marker_force[a] += force[a];
        }
        let s = Stencil::new(params.kernel, geom, p);
        let wsum = s.fluid_weight(geom);
        if wsum <= 0.0 {
            for a in 0..3 {
                report.lost[a] += force[a];
            }
            continue;
        }
        // 1 − W beyond round-off (W is a sum of ≤ 64 products): renormalized.
        if wsum < 1.0 - 1e-12 {
            report.renormalized += 1;
        }
        report.min_fluid_weight = report.min_fluid_weight.min(wsum);
        let scale = 1.0 / wsum;
        let g = [force.x * scale, force.y * scale, force.z * scale];
        for k in 0..s.width {
            for j in 0..s.width {
                let wjk = s.w[1][j] * s.w[2][k];
                for i in 0..s.width {
                    let n = s.index(geom, i, j, k);
                    if n == OUTSIDE || !geom.fluid[n] {
                        continue;
                    }
                    let w = s.w[0][i] * wjk;
                    fx[n] += T::from_f64(g[0] * w);
                    fy[n] += T::from_f64(g[1] * w);
                    fz[n] += T::from_f64(g[2] * w);
                    scratch.touch(n);
                }
            }
        }
    }
    if report.min_fluid_weight == f64::INFINITY {
        report.min_fluid_weight = 0.0;
    }
    Ok(report)
}

/// Zeroes the nodes of `force_field` written by [`spread`] since the last clear (cheaper than
/// zeroing the whole field: only the capsule's neighbourhood).
pub fn clear_spread<T: Real>(force_field: &mut [Vec<T>; 3], scratch: &mut Scratch) {
    for &n in &scratch.touched {
        for f in force_field.iter_mut() {
            f[n] = T::ZERO;
        }
    }
    scratch.clear_touched();
}

/// Records every node where `force_field` is non-zero as written by the last spread, so that
/// the next [`clear_spread`] zeroes it: what a restored force field (a checkpoint) needs
/// with a fresh `scratch`.
pub fn adopt_spread<T: Real>(force_field: &[Vec<T>; 3], scratch: &mut Scratch) {
    scratch.clear_touched();
    let n = force_field[0].len().min(scratch.touched_stamp.len());
    for i in 0..n {
        if force_field.iter().any(|f| f[i] != T::ZERO) {
            scratch.touch(i);
        }
    }
}

/// Σ_x f(x) over the whole force field, lattice force units (diagnostics and tests).
pub fn field_total<T: Real>(force_field: &[Vec<T>; 3]) -> [f64; 3] {
    std::array::from_fn(|a| force_field[a].iter().map(|v| v.to_f64()).sum())
}
