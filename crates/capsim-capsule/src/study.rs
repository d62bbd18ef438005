//! One coupled run summarized for the speed-against-error study (`capsim study accuracy`):
//! the r/R and D12 history, T*, peak D12, volume error, wall time and MLUPS, and the
//! distance between two histories.

use crate::{CapsuleError, CapsuleInTube, CapsuleParams};
use capsim_lattice::Real;
use serde::{Deserialize, Serialize};

/// What a run measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// (γ̇m t, r/R, D12) every sample interval.
    pub trace: Vec<[f64; 3]>,
    /// Migration time T* (γ̇m t), if the threshold was crossed.
    pub migration_time: Option<f64>,
    /// Largest D12.
    pub peak_d12: f64,
    /// Largest |V − V0|/V0 seen at the samples.
    pub max_volume_error: f64,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Million fluid-lattice-node updates per second (fluid nodes × steps / wall).
    pub mlups: f64,
    /// Lattice steps.
    pub steps: u64,
    /// None when finished; the error that stopped the run otherwise.
    pub stopped: Option<String>,
}

/// Run `params` in precision `T` until the capsule has migrated (plus `after` γ̇m t, so the
/// history covers the crossing) or `end_time`, sampling every `sample` γ̇m t.
pub fn run_until_migrated<T: Real>(
    params: CapsuleParams,
    end_time: f64,
    after: f64,
    sample: f64,
) -> Result<RunSummary, CapsuleError> {
    let mut sim = CapsuleInTube::<T>::new(params)?;
    let every = (sample / sim.units().shear_rate).round().max(1.0) as u64;
    let t0 = std::time::Instant::now();
    let mut out = RunSummary {
        trace: Vec::new(),
        migration_time: None,
        peak_d12: 0.0,
        max_volume_error: 0.0,
        wall_s: 0.0,
        mlups: 0.0,
        steps: 0,
        stopped: None,
    };
    let record = |sim: &mut CapsuleInTube<T>, out: &mut RunSummary| -> Result<(), CapsuleError> {
        let o = sim.observe()?;
        out.trace.push([o.gamma_t, o.r_over_r, o.d12]);
        out.peak_d12 = out.peak_d12.max(o.d12);
        out.max_volume_error = out.max_volume_error.max(o.volume_error.abs());
        Ok(())
    };
    record(&mut sim, &mut out)?;
    let mut stop_at = end_time;
    'run: while sim.gamma_t() < stop_at {
        for _ in 0..every {
            if let Err(e) = sim.step() {
                out.stopped = Some(e.to_string());
                break 'run;
            }
        }
        record(&mut sim, &mut out)?;
        if let Some(t) = sim.migration_time() {
            stop_at = stop_at.min(t + after);
        }
    }
    out.migration_time = sim.migration_time();
    out.wall_s = t0.elapsed().as_secs_f64();
    out.steps = sim.steps();
    out.mlups = sim.fluid_nodes() as f64 * sim.steps() as f64 / out.wall_s.max(1e-9) / 1e6;
    Ok(out)
}

/// max |r_a(t) − r_b(t)| over the samples of `a` inside the time range of `b` (b linearly
/// interpolated), and the same for D12.
pub fn max_trace_difference(a: &[[f64; 3]], b: &[[f64; 3]]) -> (f64, f64) {
    let (mut dr, mut dd) = (0.0f64, 0.0f64);
    if b.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let mut j = 0;
    for p in a {
        let t = p[0];
        if t < b[0][0] || t > b[b.len() - 1][0] {
            continue;
        }
        while j + 2 < b.len() && b[j + 1][0] < t {
            j += 1;
        }
        let (q0, q1) = (b[j], b[j + 1]);
        let w = if q1[0] > q0[0] {
            ((t - q0[0]) / (q1[0] - q0[0])).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let r = q0[1] + w * (q1[1] - q0[1]);
        let d = q0[2] + w * (q1[2] - q0[2]);
        dr = dr.max((p[1] - r).abs());
        dd = dd.max((p[2] - d).abs());
    }
    (dr, dd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trace_difference_interpolates_the_reference() {
        let b = [[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]];
        let a = [[0.5, 0.5, 0.5], [0.25, 0.8, 0.25], [2.0, 9.0, 9.0]];
        let (dr, dd) = max_trace_difference(&a, &b);
        assert!((dr - 0.05).abs() < 1e-15, "{dr}");
        assert!(dd.abs() < 1e-15, "{dd}");
    }
}
