//! The [`Simulator`] that drives an FMI 2.0 co-simulation FMU through `fmi2-host`.
//!
//! The FMU must expose the inputs `amplitude` and `frequency` (Real) and the output
//! `r_over_R` (Real). When present, the outputs `migration_time` (Real, −1 before the
//! crossing), `x_over_R` and `y_over_R` (centroid, for the path length L*) and the
//! parameter `migration_threshold` are used.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

use fmi2_host::{Causality, Fmu, InstanceOptions, StepOutcome, VarType};

use crate::objective::{interpolate_crossing, SimFailure, SimRequest, SimResult, Simulator};

/// Errors while preparing the FMU for the optimizer.
#[derive(Debug, thiserror::Error)]
pub enum FmuSimError {
    /// The host failed (open, missing variable, …).
    #[error(transparent)]
    Host(#[from] fmi2_host::Error),
    /// A variable cannot be used as the optimizer needs.
    #[error("{0}")]
    Unusable(String),
}

/// Runs one fresh FMU instance per simulation (so parallel runs never share one).
pub struct FmuSimulator {
    fmu: Fmu,
    threshold: Option<f64>,
    defaults: BTreeMap<String, f64>,
    has_migration_time: bool,
    has_xy: bool,
    has_threads: bool,
    fmu_log: bool,
    counter: AtomicUsize,
}

impl FmuSimulator {
    /// Check that the FMU has what the optimizer needs and that every name in `params`
    /// is a settable numeric parameter or input. `threshold` overrides the FMU's
    /// `migration_threshold` for the host-side crossing detection. With `fmu_log`, the
    /// FMU's debug logging is on and its messages are printed.
    pub fn new(
        fmu: Fmu,
        params: &BTreeMap<String, f64>,
        threshold: Option<f64>,
        fmu_log: bool,
    ) -> Result<Self, FmuSimError> {
        let md = fmu.model_description();
        for name in ["amplitude", "frequency"] {
            let v = md.require(name)?;
            if v.var_type != VarType::Real || v.causality != Causality::Input {
                return Err(FmuSimError::Unusable(format!(
                    "variable \"{name}\" must be a Real input (it is a {} {:?}); this FMU cannot be driven by capsim-opt",
                    v.var_type, v.causality
                )));
            }
        }
        let r = md.require("r_over_R")?;
        if r.var_type != VarType::Real {
            return Err(FmuSimError::Unusable(
                "output \"r_over_R\" must be Real".into(),
            ));
        }
        for name in params.keys() {
            let v = md.require(name)?;
            let settable = matches!(v.causality, Causality::Parameter | Causality::Input)
                && v.var_type != VarType::String;
            if !settable {
                return Err(FmuSimError::Unusable(format!(
                    "--set {name}: \"{name}\" is a {} {:?} variable; only numeric parameters and inputs can be set",
                    v.var_type, v.causality
                )));
            }
        }
        let threshold = threshold.or_else(|| {
            params.get("migration_threshold").copied().or_else(|| {
                md.variable("migration_threshold")
                    .and_then(|v| v.start_f64())
            })
        });
        if threshold.is_none() && md.variable("migration_time").is_none() {
            return Err(FmuSimError::Unusable(
                "the FMU has neither a migration_threshold parameter nor a migration_time output; pass --threshold".into(),
            ));
        }
        let defaults = md
            .variables
            .iter()
            .filter(|v| matches!(v.causality, Causality::Parameter))
            .filter_map(|v| v.start_f64().map(|s| (v.name.clone(), s)))
            .collect();
        let has_migration_time = md
            .variable("migration_time")
            .is_some_and(|v| v.var_type == VarType::Real);
        let has_xy = md.variable("x_over_R").is_some() && md.variable("y_over_R").is_some();
        let has_threads = md
            .variable("threads")
            .is_some_and(|v| v.var_type == VarType::Integer && v.causality == Causality::Parameter);
        Ok(Self {
            fmu,
            threshold,
            defaults,
            has_migration_time,
            has_xy,
            has_threads,
            fmu_log,
            counter: AtomicUsize::new(0),
        })
    }

    /// Does the FMU have an Integer `threads` parameter?
    pub fn has_threads(&self) -> bool {
        self.has_threads
    }

    /// The FMU.
    pub fn fmu(&self) -> &Fmu {
        &self.fmu
    }

    /// The start value of `frequency` (used for the steady baseline).
    pub fn start_frequency(&self) -> Option<f64> {
        self.fmu
            .model_description()
            .variable("frequency")
            .and_then(|v| v.start_f64())
    }

    fn run(&self, req: &SimRequest) -> Result<SimResult, SimFailure> {
        let n = self.counter.fetch_add(1, Ordering::SeqCst);
        let name = format!("capsim-opt-{n}");
        let mut inst = self.fmu.instantiate_with(
            &name,
            &InstanceOptions {
                logging_on: self.fmu_log,
                echo_log: self.fmu_log,
                ..InstanceOptions::default()
            },
        )?;
        for (k, v) in &req.params {
            inst.set_number(k, *v)?;
        }
        if let (Some(n), true) = (req.threads, self.has_threads) {
            if !req.params.contains_key("threads") {
                inst.set_integer("threads", n.clamp(1, i32::MAX as usize) as i32)?;
            }
        }
        inst.set_real("amplitude", req.amplitude)?;
        inst.set_real("frequency", req.frequency)?;
        inst.initialize(0.0, Some(req.t_max))?;
        let threshold = self
            .threshold
            .or_else(|| req.params.get("migration_threshold").copied());
        let mut r_prev = inst.get_real("r_over_R")?;
        let read_xy =
            |inst: &mut fmi2_host::Instance| -> Result<Option<(f64, f64)>, fmi2_host::Error> {
                if self.has_xy {
                    Ok(Some((
                        inst.get_real("x_over_R")?,
                        inst.get_real("y_over_R")?,
                    )))
                } else {
                    Ok(None)
                }
            };
        let has_d12 = inst.variable("D12").is_ok();
        let mut peak_d12: Option<f64> = None;
        let mut xy_prev = read_xy(&mut inst)?;
        let mut path = xy_prev.map(|_| 0.0);
        let steps = (req.t_max / req.step - 1e-9).ceil().max(1.0) as u64;
        let mut t_prev = 0.0;
        let mut crossing = None;
        for k in 1..=steps {
            let t = if k == steps {
                req.t_max
            } else {
                k as f64 * req.step
            };
            let h = t - t_prev;
            match inst.do_step(t_prev, h)? {
                StepOutcome::Completed => {}
                StepOutcome::Discarded {
                    terminated,
                    last_successful_time,
                } => {
                    return Err(SimFailure(format!(
                        "the FMU discarded the step from t = {t_prev:.4} (h = {h:.4}; terminated = {terminated}, last successful time = {}){}",
                        last_successful_time.map_or("?".into(), |t| format!("{t:.4}")),
                        log_suffix(&inst)
                    )));
                }
            }
            let r = inst.get_real("r_over_R")?;
            if !r.is_finite() {
                return Err(SimFailure(format!(
                    "diverged: r_over_R = {r} at t = {t:.4}{}",
                    log_suffix(&inst)
                )));
            }
            let xy = read_xy(&mut inst)?;
            if has_d12 {
                let d = inst.get_real("D12")?;
                peak_d12 = Some(peak_d12.map_or(d, |p: f64| p.max(d)));
            }
            let own = threshold.and_then(|thr| interpolate_crossing(t_prev, r_prev, t, r, thr));
            let fmu_time = if self.has_migration_time {
                Some(inst.get_real("migration_time")?).filter(|m| *m >= 0.0)
            } else {
                None
            };
            let found = fmu_time.or(own);
            if let (Some(p), Some((x0, y0)), Some((x1, y1))) = (path.as_mut(), xy_prev, xy) {
                // Up to the crossing only: the last segment is cut at T*.
                let s = match found {
                    Some(tc) if h > 0.0 => ((tc - t_prev) / h).clamp(0.0, 1.0),
                    _ => 1.0,
                };
                *p += s * ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
            }
            if found.is_some() {
                crossing = found;
                break;
            }
            r_prev = r;
            xy_prev = xy;
            t_prev = t;
        }
        let _ = inst.terminate();
        Ok(SimResult {
            migration_time: crossing,
            path_length: path,
            peak_d12,
        })
    }
}

impl From<fmi2_host::Error> for SimFailure {
    fn from(e: fmi2_host::Error) -> Self {
        SimFailure(e.to_string())
    }
}

fn log_suffix(inst: &fmi2_host::Instance) -> String {
    let lines = inst.last_log_lines(8);
    if lines.is_empty() {
        String::new()
    } else {
        format!("; the FMU's last messages:\n  {}", lines.join("\n  "))
    }
}

impl Simulator for FmuSimulator {
    fn simulate(&self, req: &SimRequest) -> Result<SimResult, SimFailure> {
        self.run(req)
    }

    fn identity(&self) -> String {
        let md = self.fmu.model_description();
        format!("{} {}", md.co_simulation.model_identifier, md.guid)
    }

    fn effective_params(&self, params: &BTreeMap<String, f64>) -> BTreeMap<String, f64> {
        let mut all = self.defaults.clone();
        all.extend(params.iter().map(|(k, v)| (k.clone(), *v)));
        // Results are bit-identical for any thread count (docs/fmu.md): a rerun with
        // other --threads/--jobs reuses the cache.
        if self.has_threads {
            all.remove("threads");
        }
        if let Some(t) = self.threshold {
            all.insert("host.threshold".into(), t);
        }
        all
    }

    fn threads_per_run(&self, params: &BTreeMap<String, f64>) -> usize {
        let t = params
            .get("threads")
            .copied()
            .or_else(|| self.defaults.get("threads").copied())
            .unwrap_or(1.0);
        if t >= 1.0 {
            t as usize
        } else {
            // 0 = automatic: the FMU takes every core.
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }
}
