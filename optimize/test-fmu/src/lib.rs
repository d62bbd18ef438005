//! A tiny analytic FMU with capsim's interface and a known optimum (modelIdentifier
//! `capsim_test`), for testing `capsim-opt` and FMI hosts without the physics.
//!
//! Model: r(t) = r0 exp(−k t) with k(A, f*) = 1 + 0.8 A exp(−((log10 f* + 2)/0.5)²), so
//! the migration time is T*(A, f*) = ln(r0/threshold)/k, smallest at f* = 0.01 exactly,
//! where T*/T*_steady = 1/(1 + 0.8 A). `D12` = 0.1 A sin²(2π f* t). A step with
//! frequency > `fail_above_frequency` fails (fmi2Discard + terminated), to test penalties.
#![warn(missing_docs)]

use fmi2_export::{
    Causality::{Input, Output, Parameter},
    DefaultExperiment, Fmi2Model, Log, ModelInfo, Unit, Values,
    Variability::{Continuous, Discrete, Fixed},
    Variable,
};
use serde::{Deserialize, Serialize};

/// GUID (fixed: the model never changes behind it without a version bump).
pub const GUID: &str = "{5e0f1a2b-7c3d-4e5f-8a9b-0c1d2e3f4a5b}";

/// The variable table.
pub static VARIABLES: [Variable; 10] = [
    Variable::real(
        "amplitude",
        0,
        Input,
        Continuous,
        1.0,
        "Pulsation amplitude A",
    )
    .unit("1")
    .range(0.0, 10.0),
    Variable::real(
        "frequency",
        1,
        Input,
        Continuous,
        0.01,
        "Pulsation frequency f*",
    )
    .unit("1")
    .range(0.0, 100.0),
    Variable::real("r_over_R", 2, Output, Continuous, 0.45, "r/R").unit("1"),
    Variable::real("D12", 3, Output, Continuous, 0.0, "Taylor deformation").unit("1"),
    Variable::real(
        "migration_time",
        4,
        Output,
        Discrete,
        -1.0,
        "T* (−1 before)",
    )
    .unit("gamma_m_t"),
    Variable::real("r0_over_R", 10, Parameter, Fixed, 0.45, "r0/R")
        .unit("1")
        .range(1e-3, 0.95),
    Variable::real(
        "migration_threshold",
        11,
        Parameter,
        Fixed,
        0.024,
        "threshold on r/R",
    )
    .unit("1")
    .range(1e-4, 0.5),
    Variable::real(
        "fail_above_frequency",
        12,
        Parameter,
        Fixed,
        1e9,
        "a step with a larger frequency fails (Discard)",
    )
    .unit("1"),
    Variable::integer(
        "resolution",
        0,
        Parameter,
        Fixed,
        12,
        "ignored (interface only)",
    )
    .range(1.0, 1000.0),
    Variable::boolean(
        "migrated",
        0,
        Output,
        Discrete,
        false,
        "r/R fell to the threshold",
    ),
];

static UNITS: [Unit; 2] = [
    Unit {
        name: "1",
        description: "dimensionless",
    },
    Unit {
        name: "gamma_m_t",
        description: "dimensionless time",
    },
];

/// The model description.
pub static INFO: ModelInfo = ModelInfo {
    model_name: "capsim_test",
    model_identifier: "capsim_test",
    guid: GUID,
    description: "Analytic stand-in for capsim with a known optimal frequency (f* = 0.01)",
    version: env!("CARGO_PKG_VERSION"),
    generation_tool: "capsim fmi2-export",
    units: &UNITS,
    log_categories: &fmi2_export::STANDARD_LOG_CATEGORIES,
    default_experiment: DefaultExperiment {
        start_time: 0.0,
        stop_time: 10.0,
        step_size: 0.05,
    },
    variables: &VARIABLES,
};

/// modelDescription.xml.
pub fn model_description(generation_date: &str) -> String {
    fmi2_export::vars::model_description(&INFO, generation_date)
}

/// Migration rate k(A, f*).
pub fn rate(amplitude: f64, frequency: f64) -> f64 {
    let bump = if frequency > 0.0 {
        (-((frequency.log10() + 2.0) / 0.5).powi(2)).exp()
    } else {
        0.0
    };
    1.0 + 0.8 * amplitude * bump
}

/// The analytic model: ln r integrated exactly for piecewise-constant inputs.
#[derive(Clone, Serialize, Deserialize)]
pub struct TestModel {
    ln_r: f64,
    t: f64,
    migration_time: Option<f64>,
}

impl Fmi2Model for TestModel {
    type State = TestModel;

    fn info() -> &'static ModelInfo {
        &INFO
    }

    fn new(values: &mut Values, _log: &Log) -> Result<Self, String> {
        let r0 = values.real(10);
        if r0 <= values.real(11) {
            return Err(format!(
                "r0_over_R = {r0} is already below migration_threshold = {}",
                values.real(11)
            ));
        }
        values.set_real(2, r0);
        Ok(Self {
            ln_r: r0.ln(),
            t: 0.0,
            migration_time: None,
        })
    }

    fn do_step(&mut self, values: &mut Values, t: f64, h: f64, _log: &Log) -> Result<(), String> {
        let (a, f) = (values.real(0), values.real(1));
        if f > values.real(12) {
            return Err(format!(
                "frequency {f} above fail_above_frequency = {} (a deliberate failure)",
                values.real(12)
            ));
        }
        let k = rate(a, f);
        let ln_thr = values.real(11).ln();
        if self.migration_time.is_none() && self.ln_r - k * h <= ln_thr {
            self.migration_time = Some(t + (self.ln_r - ln_thr) / k);
        }
        self.ln_r -= k * h;
        self.t = t + h;
        values.set_real(2, self.ln_r.exp());
        let s = (2.0 * std::f64::consts::PI * f * self.t).sin();
        values.set_real(3, 0.1 * a * s * s);
        values.set_real(4, self.migration_time.unwrap_or(-1.0));
        values.set_boolean(0, self.migration_time.is_some());
        Ok(())
    }

    fn save(&self) -> Self::State {
        self.clone()
    }

    fn restore(&mut self, state: &Self::State, _values: &Values) -> Result<(), String> {
        *self = state.clone();
        Ok(())
    }

    fn from_state(state: &Self::State, _values: &Values, _log: &Log) -> Result<Self, String> {
        Ok(state.clone())
    }
}

fmi2_export::export_fmi2!(TestModel);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_consistent_and_the_optimum_is_at_one_hundredth() {
        assert_eq!(INFO.problems(), Vec::<String>::new());
        assert_eq!(rate(1.0, 0.01), 1.8);
        assert!(rate(1.0, 0.0101) < 1.8 && rate(1.0, 0.0099) < 1.8);
        assert_eq!(rate(0.0, 0.01), 1.0);
    }
}
