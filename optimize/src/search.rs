//! The frequency search: the steady baseline, a coarse log-spaced scan run in parallel,
//! then Brent's method (argmin's [`BrentOpt`]) inside the best bracket.
//!
//! The objective is the ratio T*(A, f*)/T*_steady, evaluated over x = log10 f*. A run that
//! fails (a model error, a discarded step, divergence) or does not cross the threshold
//! before t_max gets a finite penalty (by default 2·t_max/T*_steady, above every ratio a
//! run can reach), is recorded with its reason, and never stops the search.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::brent::BrentOpt;
use serde::Serialize;

use crate::cache::{cache_key, Cache, CacheEntry, CacheError};
use crate::objective::{SimFailure, SimRequest, SimResult, Simulator};

/// Which part of the search an evaluation belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// The steady run (A = 0) that normalizes T*.
    Baseline,
    /// The coarse log-spaced scan.
    Scan,
    /// Brent's method inside the best bracket.
    Refine,
    /// A point of `capsim-opt sweep`.
    Sweep,
}

impl Phase {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Baseline => "baseline",
            Phase::Scan => "scan",
            Phase::Refine => "refine",
            Phase::Sweep => "sweep",
        }
    }
}

/// How an evaluation ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EvalStatus {
    /// Crossed the threshold: T* is known.
    Ok,
    /// No crossing before t_max: penalized.
    NoCrossing,
    /// The run failed: penalized.
    Failed,
}

impl EvalStatus {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            EvalStatus::Ok => "ok",
            EvalStatus::NoCrossing => "no_crossing",
            EvalStatus::Failed => "failed",
        }
    }
}

/// One evaluation of the objective, as reported (table, CSV, JSON).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Evaluation {
    /// Part of the search.
    pub phase: Phase,
    /// A.
    pub amplitude: f64,
    /// f*.
    pub frequency: f64,
    /// The parameters set on the model (the user's; the rest are model defaults).
    pub params: BTreeMap<String, f64>,
    /// End of the run if no crossing (γ̇m t).
    pub t_max: f64,
    /// T* (γ̇m t), when it crossed.
    pub migration_time: Option<f64>,
    /// T*_steady of the same parameters (γ̇m t); `None` for the baseline itself.
    pub t_steady: Option<f64>,
    /// T*/T*_steady, or the penalty.
    pub ratio: f64,
    /// How it ended.
    pub status: EvalStatus,
    /// Why it was penalized.
    pub reason: Option<String>,
    /// Radial path length L*/R until T*, if the model exposes the centroid.
    pub path_length: Option<f64>,
    /// Largest D12 until T* (or the end), if the model has a `D12` output.
    pub peak_d12: Option<f64>,
    /// Migration speed V* = L*/(T* Vmax) = L*/(4 T*) (γ̇m = Vmax/(4R)).
    pub v_star: Option<f64>,
    /// Wall time of the simulation (s; the original run's when cached).
    pub wall_s: f64,
    /// Taken from the cache.
    pub cached: bool,
}

/// Errors that stop a search (individual failed runs never do).
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    /// The steady baseline did not give T*_steady.
    #[error("the steady baseline (A = 0, {params}) gave no migration time: {reason}; the ratio T*/T*_steady cannot be formed (raise --t-max, or check the parameters)")]
    Baseline {
        /// The parameters, formatted.
        params: String,
        /// Why.
        reason: String,
    },
    /// Every scan point was penalized.
    #[error("every scan evaluation was penalized, so there is no bracket to refine:\n  {}\n(widen --t-max, or change --f-min/--f-max)", reasons.join("\n  "))]
    AllFailed {
        /// f* and reason of each.
        reasons: Vec<String>,
    },
    /// A setting is out of range.
    #[error("invalid setting: {0}")]
    Config(String),
    /// The cache file failed.
    #[error(transparent)]
    Cache(#[from] CacheError),
    /// argmin failed.
    #[error("Brent refinement failed: {0}")]
    Solver(String),
}

/// Runs simulations through the cache, counts them and records every evaluation.
pub struct Evaluator<'a> {
    sim: &'a dyn Simulator,
    cache: &'a Cache,
    step: f64,
    records: Mutex<Vec<Evaluation>>,
    simulations: AtomicUsize,
    cache_warned: AtomicBool,
    observer: Option<&'a (dyn Fn(&Evaluation) + Sync)>,
    serial_threads: Option<usize>,
    /// Cache keys of the runs [`Evaluator::prefetch`] made: an evaluation that finds one is
    /// not reported as coming from the cache (it ran in this search).
    prefetched: Mutex<std::collections::HashSet<String>>,
}

impl<'a> Evaluator<'a> {
    /// Evaluate through `sim`, reusing and filling `cache`, with communication step `step`.
    pub fn new(sim: &'a dyn Simulator, cache: &'a Cache, step: f64) -> Self {
        Self {
            sim,
            cache,
            step,
            records: Mutex::new(Vec::new()),
            simulations: AtomicUsize::new(0),
            cache_warned: AtomicBool::new(false),
            observer: None,
            serial_threads: None,
            prefetched: Mutex::new(std::collections::HashSet::new()),
        }
    }

    /// Ask for `threads` solver threads in the phases that run one simulation at a time
    /// (baselines, Brent); see [`SimRequest::threads`].
    pub fn with_serial_threads(mut self, threads: Option<usize>) -> Self {
        self.serial_threads = threads;
        self
    }

    /// Call `f` after each evaluation (from the evaluating thread).
    pub fn with_observer(mut self, f: &'a (dyn Fn(&Evaluation) + Sync)) -> Self {
        self.observer = Some(f);
        self
    }

    /// Simulations actually run (cache misses) so far.
    pub fn simulations(&self) -> usize {
        self.simulations.load(Ordering::SeqCst)
    }

    /// Every evaluation so far, in completion order.
    pub fn evaluations(&self) -> Vec<Evaluation> {
        self.records
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// The cache key of a run with these inputs.
    pub fn key(&self, amplitude: f64, frequency: f64, params: &BTreeMap<String, f64>) -> String {
        cache_key(
            &self.sim.identity(),
            amplitude,
            frequency,
            &self.sim.effective_params(params),
            self.step,
        )
    }

    /// One simulation through the cache: (result or failure reason, wall time, cached).
    fn run(
        &self,
        amplitude: f64,
        frequency: f64,
        params: &BTreeMap<String, f64>,
        t_max: f64,
        threads: Option<usize>,
    ) -> (Result<SimResult, String>, f64, bool) {
        let key = self.key(amplitude, frequency, params);
        if let Some(e) = self.cache.lookup(&key, t_max) {
            let r = match (e.result, e.failure) {
                (Some(r), _) => Ok(r),
                (None, f) => Err(f.unwrap_or_else(|| "failed (no reason recorded)".into())),
            };
            return (r, e.wall_s, true);
        }
        let req = SimRequest {
            amplitude,
            frequency,
            params: params.clone(),
            t_max,
            step: self.step,
            threads,
        };
        self.simulations.fetch_add(1, Ordering::SeqCst);
        let start = Instant::now();
        let out =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.sim.simulate(&req)))
                .unwrap_or_else(|p| {
                    let msg = p
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_else(|| "unknown panic".into());
                    Err(SimFailure(format!("the simulator panicked: {msg}")))
                });
        let wall_s = start.elapsed().as_secs_f64();
        let entry = CacheEntry {
            key,
            model: self.sim.identity(),
            amplitude,
            frequency,
            params: self.sim.effective_params(params),
            step: self.step,
            t_max,
            result: out.as_ref().ok().cloned(),
            failure: out.as_ref().err().map(|f| f.0.clone()),
            wall_s,
        };
        if let Err(e) = self.cache.insert(entry) {
            if !self.cache_warned.swap(true, Ordering::SeqCst) {
                eprintln!("warning: {e} (the search goes on without saving)");
            }
        }
        (out.map_err(|f| f.0), wall_s, false)
    }

    fn record(&self, e: Evaluation) -> Evaluation {
        if let Some(f) = self.observer {
            f(&e);
        }
        self.records
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(e.clone());
        e
    }

    /// The steady baseline T*_steady (A = 0; f* is irrelevant then and set to
    /// `frequency`, a value the model accepts), run with the serial phases' threads.
    pub fn baseline(
        &self,
        params: &BTreeMap<String, f64>,
        frequency: f64,
        t_max: f64,
    ) -> Result<f64, SearchError> {
        self.baseline_with_threads(params, frequency, t_max, self.serial_threads)
    }

    /// [`Evaluator::baseline`] with `threads` solver threads (`None`: the model's default, as
    /// in the parallel scan).
    pub fn baseline_with_threads(
        &self,
        params: &BTreeMap<String, f64>,
        frequency: f64,
        t_max: f64,
        threads: Option<usize>,
    ) -> Result<f64, SearchError> {
        let (out, wall_s, cached) = self.run(0.0, frequency, params, t_max, threads);
        let (migration_time, status, reason, path_length) = match &out {
            Ok(r) => match r.migration_time {
                Some(t) if t.is_finite() && t > 0.0 => {
                    (Some(t), EvalStatus::Ok, None, r.path_length)
                }
                Some(t) => (
                    None,
                    EvalStatus::Failed,
                    Some(format!("migration time {t} is not positive")),
                    None,
                ),
                None => (
                    None,
                    EvalStatus::NoCrossing,
                    Some(format!("no crossing before t_max = {t_max}")),
                    None,
                ),
            },
            Err(reason) => (None, EvalStatus::Failed, Some(reason.clone()), None),
        };
        self.record(Evaluation {
            phase: Phase::Baseline,
            amplitude: 0.0,
            frequency,
            params: params.clone(),
            t_max,
            migration_time,
            t_steady: None,
            ratio: if migration_time.is_some() {
                1.0
            } else {
                f64::NAN
            },
            status,
            reason: reason.clone(),
            path_length,
            peak_d12: out.as_ref().ok().and_then(|r| r.peak_d12),
            v_star: v_star(path_length, migration_time),
            wall_s,
            cached,
        });
        migration_time.ok_or_else(|| SearchError::Baseline {
            params: format_params(params),
            reason: reason.unwrap_or_default(),
        })
    }

    /// Runs (A, f*) with `params` into the cache, up to `t_max`, without recording an
    /// evaluation: a later [`Evaluator::evaluate`] of the same point with any t_max the
    /// run answers finds it there (a crossing at T* answers every t_max ≥ T*).
    pub fn prefetch(
        &self,
        amplitude: f64,
        frequency: f64,
        params: &BTreeMap<String, f64>,
        t_max: f64,
    ) {
        let (_, _, cached) = self.run(amplitude, frequency, params, t_max, None);
        if !cached {
            self.prefetched
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .insert(self.key(amplitude, frequency, params));
        }
    }

    /// One evaluation of the ratio at (A, f*) for a fidelity.
    pub fn evaluate(
        &self,
        phase: Phase,
        amplitude: f64,
        frequency: f64,
        fid: &Fidelity,
    ) -> Evaluation {
        let threads = match phase {
            Phase::Baseline | Phase::Refine => self.serial_threads,
            Phase::Scan | Phase::Sweep => None,
        };
        let (out, wall_s, cached) = self.run(amplitude, frequency, &fid.params, fid.t_max, threads);
        // A run prefetched in this search is this search's work, not the cache's.
        let cached = cached
            && !self
                .prefetched
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .contains(&self.key(amplitude, frequency, &fid.params));
        let (migration_time, ratio, status, reason, path_length) = match &out {
            Ok(r) => match r.migration_time {
                Some(t) if t.is_finite() && t >= 0.0 => (
                    Some(t),
                    t / fid.t_steady,
                    EvalStatus::Ok,
                    None,
                    r.path_length,
                ),
                Some(t) => (
                    None,
                    fid.penalty,
                    EvalStatus::Failed,
                    Some(format!("the model reported migration time {t}")),
                    None,
                ),
                None => (
                    None,
                    fid.penalty,
                    EvalStatus::NoCrossing,
                    Some(format!("no crossing before t_max = {:.4}", fid.t_max)),
                    r.path_length,
                ),
            },
            Err(reason) => (
                None,
                fid.penalty,
                EvalStatus::Failed,
                Some(reason.clone()),
                None,
            ),
        };
        self.record(Evaluation {
            phase,
            amplitude,
            frequency,
            params: fid.params.clone(),
            t_max: fid.t_max,
            migration_time,
            t_steady: Some(fid.t_steady),
            ratio,
            status,
            reason,
            path_length,
            peak_d12: out.as_ref().ok().and_then(|r| r.peak_d12),
            v_star: v_star(path_length, migration_time),
            wall_s,
            cached,
        })
    }
}

fn v_star(l: Option<f64>, t: Option<f64>) -> Option<f64> {
    match (l, t) {
        (Some(l), Some(t)) if t > 0.0 => Some(l / (4.0 * t)),
        _ => None,
    }
}

/// `a=1, b=2` (or "model defaults").
pub fn format_params(p: &BTreeMap<String, f64>) -> String {
    if p.is_empty() {
        "model defaults".into()
    } else {
        p.iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// One set of model parameters with its baseline, run length and penalty.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Fidelity {
    /// Parameters set on the model.
    pub params: BTreeMap<String, f64>,
    /// T*_steady (γ̇m t).
    pub t_steady: f64,
    /// t_max of the evaluations (γ̇m t).
    pub t_max: f64,
    /// Ratio given to a penalized evaluation.
    pub penalty: f64,
}

/// Settings shared by the search and the sweep: how long runs are and what failures cost.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSettings {
    /// Fixed t_max for every run (γ̇m t); `None`: the baseline runs to `t_max_cap` and the
    /// evaluations to `min(t_max_factor · T*_steady, t_max_cap)`.
    pub t_max: Option<f64>,
    /// See `t_max` (default 3).
    pub t_max_factor: f64,
    /// See `t_max` (default 100).
    pub t_max_cap: f64,
    /// Penalty ratio for failed runs; `None`: 2 · t_max/T*_steady.
    pub penalty: Option<f64>,
    /// f* passed to the model in the steady baseline (irrelevant at A = 0; use a value the
    /// model accepts, e.g. its start value).
    pub baseline_frequency: f64,
    /// Parallel simulations.
    pub jobs: usize,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            t_max: None,
            t_max_factor: 3.0,
            t_max_cap: 100.0,
            penalty: None,
            baseline_frequency: 0.01,
            jobs: 1,
        }
    }
}

impl RunSettings {
    fn check(&self) -> Result<(), SearchError> {
        let bad = |m: String| Err(SearchError::Config(m));
        if let Some(t) = self.t_max {
            if !(t.is_finite() && t > 0.0) {
                return bad(format!("--t-max {t} must be a positive number"));
            }
        }
        if !(self.t_max_factor.is_finite() && self.t_max_factor > 1.0) {
            return bad(format!("t_max factor {} must be > 1", self.t_max_factor));
        }
        if !(self.t_max_cap.is_finite() && self.t_max_cap > 0.0) {
            return bad(format!("t_max cap {} must be positive", self.t_max_cap));
        }
        if let Some(p) = self.penalty {
            if !p.is_finite() {
                return bad(format!("--penalty {p} must be finite"));
            }
        }
        Ok(())
    }

    /// Run the baseline for `params` and derive t_max and the penalty.
    pub fn fidelity(
        &self,
        eval: &Evaluator<'_>,
        params: &BTreeMap<String, f64>,
    ) -> Result<Fidelity, SearchError> {
        self.fidelity_with_threads(eval, params, eval.serial_threads)
    }

    /// [`RunSettings::fidelity`] with the baseline run on `threads` solver threads.
    pub fn fidelity_with_threads(
        &self,
        eval: &Evaluator<'_>,
        params: &BTreeMap<String, f64>,
        threads: Option<usize>,
    ) -> Result<Fidelity, SearchError> {
        let t_base = self.t_max.unwrap_or(self.t_max_cap);
        let t_steady =
            eval.baseline_with_threads(params, self.baseline_frequency, t_base, threads)?;
        let t_max = self
            .t_max
            .unwrap_or((self.t_max_factor * t_steady).min(self.t_max_cap));
        Ok(Fidelity {
            params: params.clone(),
            t_steady,
            t_max,
            penalty: self.penalty.unwrap_or(2.0 * t_max / t_steady),
        })
    }
}

/// The search's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchConfig {
    /// A (default 1).
    pub amplitude: f64,
    /// Lower end of the f* range (default 1e-3).
    pub f_min: f64,
    /// Upper end of the f* range (default 5).
    pub f_max: f64,
    /// Points of the log-spaced scan, ends included (default 12).
    pub scan_points: usize,
    /// Brent's tolerance in log10 f* (default 0.02): the answer is within it of the true
    /// minimizer when the objective is unimodal in the bracket.
    pub tolerance_log10: f64,
    /// Most objective evaluations in the refinement (default 40).
    pub max_refine_iters: u64,
    /// Parameters of the refinement (and of the scan unless `scan_params` is set).
    pub params: BTreeMap<String, f64>,
    /// Parameters of the scan, for a cheaper scan (multi-fidelity), if different.
    pub scan_params: Option<BTreeMap<String, f64>>,
    /// Run lengths, penalty, parallelism.
    pub run: RunSettings,
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            amplitude: 1.0,
            f_min: 1e-3,
            f_max: 5.0,
            scan_points: 12,
            tolerance_log10: 0.02,
            max_refine_iters: 40,
            params: BTreeMap::new(),
            scan_params: None,
            run: RunSettings::default(),
        }
    }
}

/// What the search found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SearchResult {
    /// The optimal frequency f*.
    pub f_opt: f64,
    /// log10 of it.
    pub log10_f_opt: f64,
    /// T*/T*_steady there.
    pub ratio_at_opt: f64,
    /// T* there (γ̇m t).
    pub t_star_at_opt: Option<f64>,
    /// The optimum lies within the tolerance of f_min or f_max: the true minimum may be
    /// outside the range (widen it).
    pub at_range_edge: bool,
    /// Multi-fidelity only: the answer lies within the tolerance of an end of the scan's
    /// bracket (not of the range), so the refinement's minimum may lie outside it (the scan's
    /// fidelity placed it elsewhere): rerun with a closer scan fidelity.
    pub at_bracket_edge: bool,
    /// The optimum is a scan point (at the range's edge, which Brent does not evaluate),
    /// not a Brent iterate.
    pub from_scan: bool,
    /// A.
    pub amplitude: f64,
    /// Simulations actually run (cache misses), baselines included.
    pub simulations: usize,
    /// Evaluations including cache hits and baselines.
    pub evaluations: usize,
    /// Evaluations taken from the cache.
    pub cached_evaluations: usize,
    /// Penalized evaluations.
    pub penalized_evaluations: usize,
    /// Total wall time of the search (s).
    pub wall_time_s: f64,
    /// The refinement's fidelity (parameters, T*_steady, t_max, penalty).
    pub refine: Fidelity,
    /// The scan's fidelity.
    pub scan: Fidelity,
    /// The f* bracket Brent searched.
    pub bracket: [f64; 2],
    /// f* of the scan points.
    pub scan_frequencies: Vec<f64>,
    /// Best scan point (f*, ratio).
    pub scan_best: [f64; 2],
    /// Tolerance in log10 f*.
    pub tolerance_log10: f64,
    /// Brent iterations.
    pub refine_iterations: u64,
    /// Why Brent stopped.
    pub termination: String,
}

/// The first two points at which argmin's `BrentOpt` on [lo, hi] evaluates the objective,
/// whatever its values: u1 = lo + c (hi − lo) (`init`), then, because its step memory e
/// starts at 0, a golden-section step u2 = u1 + c (hi − u1) (u1 lies below the midpoint),
/// with c = (3 − √5)/2, written with the same floating-point operations (argmin 0.11,
/// `solver/brent/brentopt.rs`). Test `brent_opening_is_where_brent_starts` checks it
/// against the solver.
pub fn brent_opening(lo: f64, hi: f64) -> [f64; 2] {
    let c = (3f64 - 5f64.sqrt()) / 2f64;
    let u1 = lo + c * (hi - lo);
    let u2 = u1 + c * (hi - u1);
    [u1, u2]
}

/// Evaluate `f` at every item with up to `jobs` threads; results in input order.
pub fn parallel_map<T, R, F>(jobs: usize, items: &[T], f: F) -> Vec<R>
where
    T: Sync,
    R: Send,
    F: Fn(&T) -> R + Sync,
{
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    let workers = jobs.clamp(1, items.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= items.len() {
                    break;
                }
                let r = f(&items[i]);
                out.lock().unwrap_or_else(|p| p.into_inner())[i] = Some(r);
            });
        }
    });
    out.into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .map(|r| r.expect("every item evaluated"))
        .collect()
}

/// `n` points from `a` to `b` inclusive, evenly spaced.
pub fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    match n {
        0 => vec![],
        1 => vec![0.5 * (a + b)],
        _ => (0..n)
            .map(|i| a + (b - a) * i as f64 / (n - 1) as f64)
            .collect(),
    }
}

/// The bracket [x_{i-1}, x_{i+1}] around the smallest value (clipped at the ends).
pub fn best_bracket(xs: &[f64], ys: &[f64]) -> (usize, f64, f64) {
    let mut best = 0;
    for i in 1..ys.len() {
        if ys[i] < ys[best] {
            best = i;
        }
    }
    let lo = xs[best.saturating_sub(1)];
    let hi = xs[(best + 1).min(xs.len() - 1)];
    (best, lo, hi)
}

struct LogRatio<'e, 'a> {
    eval: &'e Evaluator<'a>,
    fid: &'e Fidelity,
    amplitude: f64,
}

impl CostFunction for LogRatio<'_, '_> {
    type Param = f64;
    type Output = f64;

    fn cost(&self, x: &f64) -> Result<f64, argmin::core::Error> {
        Ok(self
            .eval
            .evaluate(Phase::Refine, self.amplitude, 10f64.powf(*x), self.fid)
            .ratio)
    }
}

impl SearchConfig {
    fn check(&self) -> Result<(), SearchError> {
        let bad = |m: String| Err(SearchError::Config(m));
        if !(self.f_min > 0.0 && self.f_max > self.f_min && self.f_max.is_finite()) {
            return bad(format!(
                "the frequency range [{}, {}] must have 0 < f_min < f_max",
                self.f_min, self.f_max
            ));
        }
        if !(self.amplitude.is_finite() && self.amplitude >= 0.0) {
            return bad(format!("amplitude {} must be a number ≥ 0", self.amplitude));
        }
        if self.scan_points < 2 {
            return bad(format!(
                "the scan needs at least 2 points (got {})",
                self.scan_points
            ));
        }
        if !(self.tolerance_log10.is_finite() && self.tolerance_log10 > 0.0) {
            return bad(format!(
                "tolerance {} must be positive",
                self.tolerance_log10
            ));
        }
        self.run.check()
    }
}

/// Run the whole search: baseline(s), scan in parallel, Brent in the best bracket.
///
/// With a separate scan fidelity and more than one job, the refinement's baseline runs
/// beside the scan on one job (it is not needed before Brent starts), and Brent's first two
/// points run on the other jobs as soon as the scan has given the bracket.
pub fn search(eval: &Evaluator<'_>, cfg: &SearchConfig) -> Result<SearchResult, SearchError> {
    cfg.check()?;
    let start = Instant::now();
    let sims_before = eval.simulations();
    let evals_before = eval.evaluations().len();

    let xs = linspace(cfg.f_min.log10(), cfg.f_max.log10(), cfg.scan_points);
    let (refine, scan, scanned) = match &cfg.scan_params {
        Some(p) if *p != cfg.params && cfg.run.jobs > 1 => {
            // Multi-fidelity with parallel jobs: the refinement's baseline (the longest
            // run of the search) does not need the scan, so it runs beside it on one job,
            // with the scan's threads per job, while the other jobs run the scan. The
            // scan's own baseline runs first: its points need its T*_steady. Once the scan
            // is done, Brent's first two points follow from the bracket alone (see
            // `brent_opening`), so the free jobs run them while the baseline is still
            // going; Brent then finds them in the cache.
            let scan = cfg.run.fidelity(eval, p)?;
            // The refinement's t_max is not known before its baseline: run the opening to
            // twice the scan's (a crossing answers any t_max above it; a run that does not
            // cross by then is run again by Brent if its t_max is longer).
            let t_opening = cfg
                .run
                .t_max
                .unwrap_or((2.0 * scan.t_max).min(cfg.run.t_max_cap));
            std::thread::scope(|s| {
                let baseline = s.spawn(|| cfg.run.fidelity_with_threads(eval, &cfg.params, None));
                let scanned = parallel_map(cfg.run.jobs - 1, &xs, |&x| {
                    eval.evaluate(Phase::Scan, cfg.amplitude, 10f64.powf(x), &scan)
                });
                if scanned.iter().any(|e| e.status == EvalStatus::Ok) {
                    let ys: Vec<f64> = scanned.iter().map(|e| e.ratio).collect();
                    let (_, lo, hi) = best_bracket(&xs, &ys);
                    let opening = brent_opening(lo, hi);
                    parallel_map(cfg.run.jobs - 1, &opening, |&x| {
                        eval.prefetch(cfg.amplitude, 10f64.powf(x), &cfg.params, t_opening)
                    });
                }
                let refine = baseline
                    .join()
                    .unwrap_or_else(|p| std::panic::resume_unwind(p))?;
                Ok::<_, SearchError>((refine, scan, scanned))
            })?
        }
        _ => {
            let refine = cfg.run.fidelity(eval, &cfg.params)?;
            let scan = match &cfg.scan_params {
                Some(p) if *p != cfg.params => cfg.run.fidelity(eval, p)?,
                _ => refine.clone(),
            };
            let scanned = parallel_map(cfg.run.jobs, &xs, |&x| {
                eval.evaluate(Phase::Scan, cfg.amplitude, 10f64.powf(x), &scan)
            });
            (refine, scan, scanned)
        }
    };
    if scanned.iter().all(|e| e.status != EvalStatus::Ok) {
        return Err(SearchError::AllFailed {
            reasons: scanned
                .iter()
                .map(|e| {
                    format!(
                        "f* = {:.4e}: {}",
                        e.frequency,
                        e.reason.as_deref().unwrap_or("?")
                    )
                })
                .collect(),
        });
    }
    let ys: Vec<f64> = scanned.iter().map(|e| e.ratio).collect();
    let (best, lo, hi) = best_bracket(&xs, &ys);

    let solver =
        BrentOpt::new(lo, hi).set_tolerance(f64::EPSILON.sqrt(), 0.5 * cfg.tolerance_log10);
    let problem = LogRatio {
        eval,
        fid: &refine,
        amplitude: cfg.amplitude,
    };
    let res = Executor::new(problem, solver)
        .configure(|s| s.max_iters(cfg.max_refine_iters))
        .run()
        .map_err(|e| SearchError::Solver(e.to_string()))?;
    let state = res.state();
    let x_opt = *state
        .get_best_param()
        .ok_or_else(|| SearchError::Solver("no best point".into()))?;
    let ratio_at_opt = state.get_best_cost();
    let termination = state
        .get_termination_reason()
        .map(|r| r.to_string())
        .unwrap_or_else(|| "unknown".into());
    let refine_iterations = state.get_iter();

    // Brent never evaluates the bracket's ends: when the best scan point is at the edge
    // of the range (and was run at the same fidelity), it can beat Brent's answer.
    let (mut x_opt, mut ratio_at_opt, mut from_scan) = (x_opt, ratio_at_opt, false);
    if scan == refine && scanned[best].status == EvalStatus::Ok && ys[best] < ratio_at_opt {
        (x_opt, ratio_at_opt, from_scan) = (xs[best], ys[best], true);
    }
    let (x_lo, x_hi) = (cfg.f_min.log10(), cfg.f_max.log10());
    let at_range_edge = x_opt - x_lo <= cfg.tolerance_log10 || x_hi - x_opt <= cfg.tolerance_log10;
    // A refinement at another fidelity than the scan relies on the scan's bracket: an
    // answer at one of its ends (not the range's) says the refinement's minimum may lie
    // outside it.
    let at_bracket_edge = scan != refine
        && !at_range_edge
        && (x_opt - lo <= cfg.tolerance_log10 || hi - x_opt <= cfg.tolerance_log10);

    let all = eval.evaluations();
    let mine = &all[evals_before..];
    let f_opt = 10f64.powf(x_opt);
    let wanted = if from_scan {
        Phase::Scan
    } else {
        Phase::Refine
    };
    let t_star_at_opt = mine
        .iter()
        .filter(|e| e.phase == wanted && e.frequency == f_opt)
        .find_map(|e| e.migration_time);
    Ok(SearchResult {
        f_opt,
        log10_f_opt: x_opt,
        ratio_at_opt,
        at_range_edge,
        at_bracket_edge,
        from_scan,
        t_star_at_opt,
        amplitude: cfg.amplitude,
        simulations: eval.simulations() - sims_before,
        evaluations: mine.len(),
        cached_evaluations: mine.iter().filter(|e| e.cached).count(),
        penalized_evaluations: mine
            .iter()
            .filter(|e| e.phase != Phase::Baseline && e.status != EvalStatus::Ok)
            .count(),
        wall_time_s: start.elapsed().as_secs_f64(),
        refine,
        scan,
        bracket: [10f64.powf(lo), 10f64.powf(hi)],
        scan_frequencies: xs.iter().map(|x| 10f64.powf(*x)).collect(),
        scan_best: [10f64.powf(xs[best]), ys[best]],
        tolerance_log10: cfg.tolerance_log10,
        refine_iterations,
        termination,
    })
}

/// Settings of `capsim-opt sweep`.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepConfig {
    /// Amplitudes A.
    pub amplitudes: Vec<f64>,
    /// Frequencies f*.
    pub frequencies: Vec<f64>,
    /// Parameters set on the model.
    pub params: BTreeMap<String, f64>,
    /// Run lengths, penalty, parallelism.
    pub run: RunSettings,
}

/// What the sweep measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepResult {
    /// Baseline, t_max, penalty.
    pub fidelity: Fidelity,
    /// One evaluation per (A, f*), amplitudes outer, in the order given.
    pub points: Vec<Evaluation>,
    /// Simulations actually run.
    pub simulations: usize,
    /// Total wall time (s).
    pub wall_time_s: f64,
}

/// Evaluate every (A, f*) pair in parallel (the paper's Fig. 4a curves).
pub fn sweep(eval: &Evaluator<'_>, cfg: &SweepConfig) -> Result<SweepResult, SearchError> {
    cfg.run.check()?;
    if cfg.amplitudes.is_empty() || cfg.frequencies.is_empty() {
        return Err(SearchError::Config(
            "the sweep needs at least one amplitude and one frequency".into(),
        ));
    }
    if let Some(f) = cfg
        .frequencies
        .iter()
        .find(|f| !(f.is_finite() && **f > 0.0))
    {
        return Err(SearchError::Config(format!(
            "frequency {f} must be positive"
        )));
    }
    let start = Instant::now();
    let before = eval.simulations();
    let fidelity = cfg.run.fidelity(eval, &cfg.params)?;
    let pairs: Vec<(f64, f64)> = cfg
        .amplitudes
        .iter()
        .flat_map(|&a| cfg.frequencies.iter().map(move |&f| (a, f)))
        .collect();
    let points = parallel_map(cfg.run.jobs, &pairs, |&(a, f)| {
        eval.evaluate(Phase::Sweep, a, f, &fidelity)
    });
    Ok(SweepResult {
        fidelity,
        points,
        simulations: eval.simulations() - before,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}
