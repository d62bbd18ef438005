//! What one evaluation asks of a simulator, and what it gets back.
//!
//! The search never talks to an FMU directly: it calls a [`Simulator`], so tests can use a
//! closure ([`FnSimulator`]) and the program uses [`crate::fmu_sim::FmuSimulator`].

use std::collections::BTreeMap;

/// One simulation: run the model at amplitude A and frequency f* with these parameters,
/// with communication step `step`, until the capsule crosses the migration threshold or
/// `t_max` (all times dimensionless, γ̇m t).
#[derive(Clone, Debug, PartialEq)]
pub struct SimRequest {
    /// Pulsation amplitude A = ∇p_amp/∇p0 (0 = steady flow).
    pub amplitude: f64,
    /// Pulsation frequency f* = f/γ̇m.
    pub frequency: f64,
    /// Model parameters set by name before initialization (only those the user chose; the
    /// rest keep the model's defaults).
    pub params: BTreeMap<String, f64>,
    /// End of the run if the threshold is not crossed (γ̇m t).
    pub t_max: f64,
    /// Communication step (γ̇m t).
    pub step: f64,
    /// Solver threads for this run, when the model has a `threads` parameter and `params`
    /// does not set it (the search asks for all cores while it runs one simulation at a
    /// time). Not part of the cache key: the capsim FMU's results are bit-identical for any
    /// thread count.
    pub threads: Option<usize>,
}

/// What a finished simulation measured.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimResult {
    /// Migration time T* (γ̇m t): the first crossing of r/R below the threshold,
    /// interpolated between communication points (or the model's own `migration_time`).
    /// `None`: no crossing before `t_max`.
    pub migration_time: Option<f64>,
    /// Radial path length L*/R of the centroid until T* (or the end), if the model exposes
    /// the centroid position.
    pub path_length: Option<f64>,
    /// Largest `D12` seen at the communication points until T* (or the end), if the model
    /// has a `D12` output.
    #[serde(default)]
    pub peak_d12: Option<f64>,
}

/// Why a simulation produced no result (an FMU error, a discarded step, divergence).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct SimFailure(pub String);

/// Something that runs one simulation. `Sync`: the scan calls it from several threads at
/// once; each call must use its own model instance.
pub trait Simulator: Sync {
    /// Run one simulation.
    fn simulate(&self, req: &SimRequest) -> Result<SimResult, SimFailure>;

    /// What identifies the model in the cache (e.g. modelIdentifier and GUID).
    fn identity(&self) -> String;

    /// Every parameter value the run will use: the model's defaults overlaid with
    /// `params`. The cache key is built from this, so a changed default is a new key.
    fn effective_params(&self, params: &BTreeMap<String, f64>) -> BTreeMap<String, f64> {
        params.clone()
    }

    /// How many threads one simulation uses (to size the parallel scan).
    fn threads_per_run(&self, _params: &BTreeMap<String, f64>) -> usize {
        1
    }
}

/// A [`Simulator`] made of a closure, for tests and analytic objectives.
pub struct FnSimulator<F> {
    f: F,
    identity: String,
}

impl<F> FnSimulator<F>
where
    F: Fn(&SimRequest) -> Result<SimResult, SimFailure> + Sync,
{
    /// Wrap `f`; `identity` names it in the cache.
    pub fn new(identity: impl Into<String>, f: F) -> Self {
        Self {
            f,
            identity: identity.into(),
        }
    }
}

impl<F> Simulator for FnSimulator<F>
where
    F: Fn(&SimRequest) -> Result<SimResult, SimFailure> + Sync,
{
    fn simulate(&self, req: &SimRequest) -> Result<SimResult, SimFailure> {
        (self.f)(req)
    }

    fn identity(&self) -> String {
        self.identity.clone()
    }
}

/// The first time a sampled r(t) drops below `threshold`, linearly interpolated between
/// the samples (t0, r0) and (t1, r1) that bracket it. `None` if r1 ≥ threshold.
///
/// Interpolating makes T* continuous in the inputs, which Brent's method needs.
pub fn interpolate_crossing(t0: f64, r0: f64, t1: f64, r1: f64, threshold: f64) -> Option<f64> {
    if r1 >= threshold {
        return None;
    }
    if r0 <= threshold || r0 == r1 {
        return Some(t0);
    }
    let s = (r0 - threshold) / (r0 - r1);
    Some(t0 + s.clamp(0.0, 1.0) * (t1 - t0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_is_interpolated() {
        assert_eq!(interpolate_crossing(1.0, 0.1, 2.0, 0.05, 0.02), None);
        let t = interpolate_crossing(1.0, 0.04, 2.0, 0.0, 0.02).unwrap();
        assert!((t - 1.5).abs() < 1e-12);
        // Already below at the first sample: the first sample's time.
        assert_eq!(interpolate_crossing(1.0, 0.01, 2.0, 0.0, 0.02), Some(1.0));
    }
}
