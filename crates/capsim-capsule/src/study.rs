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
        if let Err(e) = sim.advance(every) {
            out.stopped = Some(e.to_string());
            break 'run;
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

/// Richardson extrapolation of a quantity computed at step sizes h, h/r, h/r², …
/// (`values[k]` at h/r^k; here h is the lattice velocity u, whose error law is T*(u) ≈
/// T*(0) + a u^p).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Richardson {
    /// The extrapolated value T(0) ≈ T_n + (T_n − T_{n−1})/(r^p − 1), from the two finest.
    pub extrapolated: f64,
    /// The order p used: observed from three or more values, else the assumed one.
    pub order: f64,
    /// Whether `order` was observed (three values or more) rather than assumed.
    pub order_observed: bool,
    /// |extrapolated − finest|: the error estimate of the finest run.
    pub error_of_finest: f64,
}

/// Richardson extrapolation from `values` at step sizes h/ratio^k (k = 0, 1, …; at least
/// two values, ratio > 1). With three values or more the order is observed from the three
/// finest, p = ln((T_{n−2} − T_{n−1})/(T_{n−1} − T_n))/ln r, and must lie in [0.5, 6] (else
/// the values are not in the asymptotic range and `None` is returned); with two it is
/// `assumed_order`.
pub fn richardson(values: &[f64], ratio: f64, assumed_order: f64) -> Option<Richardson> {
    let n = values.len();
    if n < 2 || !(ratio.is_finite() && ratio > 1.0) || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let (a, b) = (values[n - 2], values[n - 1]);
    let (order, observed) = if n >= 3 {
        let c = values[n - 3];
        let q = (c - a) / (a - b);
        if !(q.is_finite() && q > 0.0) {
            return None;
        }
        let p = q.ln() / ratio.ln();
        if !(0.5..=6.0).contains(&p) {
            return None;
        }
        (p, true)
    } else {
        (assumed_order, false)
    };
    let extrapolated = b + (b - a) / (ratio.powf(order) - 1.0);
    Some(Richardson {
        extrapolated,
        order,
        order_observed: observed,
        error_of_finest: (extrapolated - b).abs(),
    })
}

#[cfg(test)]
mod richardson_tests {
    use super::richardson;

    #[test]
    fn exact_for_a_power_law() {
        // T(h) = 11.3 − 30 h² at h = 0.02, 0.01, 0.005.
        let t = |h: f64| 11.3 - 30.0 * h * h;
        let v = [t(0.02), t(0.01), t(0.005)];
        let r = richardson(&v, 2.0, 1.0).unwrap();
        assert!(r.order_observed && (r.order - 2.0).abs() < 1e-9, "{r:?}");
        assert!((r.extrapolated - 11.3).abs() < 1e-12, "{r:?}");
        assert!((r.error_of_finest - 30.0 * 0.005f64.powi(2)).abs() < 1e-12);
        // Two values with the right assumed order: exact too; a wrong order is not.
        let r2 = richardson(&v[..2], 2.0, 2.0).unwrap();
        assert!((r2.extrapolated - 11.3).abs() < 1e-12 && !r2.order_observed);
        let r1 = richardson(&v[..2], 2.0, 1.0).unwrap();
        assert!((r1.extrapolated - 11.3).abs() > 1e-3);
    }

    #[test]
    fn refuses_non_asymptotic_or_bad_input() {
        // Non-monotone differences: no order.
        assert!(richardson(&[1.0, 2.0, 1.5], 2.0, 2.0).is_none());
        assert!(richardson(&[1.0], 2.0, 2.0).is_none());
        assert!(richardson(&[1.0, f64::NAN], 2.0, 2.0).is_none());
        assert!(richardson(&[1.0, 2.0], 1.0, 2.0).is_none());
    }
}
