//! The variable table, the value store and modelDescription.xml, all from one description
//! of the model ([`ModelInfo`]), so that the XML and the get/set dispatch cannot disagree.

use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Base type of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    /// `fmi2Real`.
    Real,
    /// `fmi2Integer`.
    Integer,
    /// `fmi2Boolean`.
    Boolean,
}

/// FMI causality.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// Set before or during initialization (or while stepping when tunable).
    Parameter,
    /// Set by the host while stepping.
    Input,
    /// Computed by the FMU.
    Output,
    /// Internal, exposed for inspection.
    Local,
}

/// FMI variability.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    /// Fixed after initialization.
    Fixed,
    /// Changes only at communication points but may be set while stepping.
    Tunable,
    /// Changes only at communication points.
    Discrete,
    /// Changes continuously.
    Continuous,
}

impl Causality {
    /// The attribute value in modelDescription.xml.
    pub const fn as_str(self) -> &'static str {
        match self {
            Causality::Parameter => "parameter",
            Causality::Input => "input",
            Causality::Output => "output",
            Causality::Local => "local",
        }
    }
}

impl Variability {
    /// The attribute value in modelDescription.xml.
    pub const fn as_str(self) -> &'static str {
        match self {
            Variability::Fixed => "fixed",
            Variability::Tunable => "tunable",
            Variability::Discrete => "discrete",
            Variability::Continuous => "continuous",
        }
    }
}

/// A value of one variable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Value {
    /// Real.
    Real(f64),
    /// Integer.
    Integer(i32),
    /// Boolean.
    Boolean(bool),
}

/// One scalar variable of the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Variable {
    /// Name (what hosts show and look up).
    pub name: &'static str,
    /// Value reference, unique within its base type.
    pub vr: u32,
    /// Causality.
    pub causality: Causality,
    /// Variability.
    pub variability: Variability,
    /// Start value (and base type). Outputs carry their initial value here, which is not
    /// written to the XML (their `initial` is `calculated`).
    pub start: Value,
    /// Unit name (Real only; must be one of [`ModelInfo::units`]).
    pub unit: Option<&'static str>,
    /// Smallest allowed value (Real and Integer; checked on every set).
    pub min: Option<f64>,
    /// Largest allowed value.
    pub max: Option<f64>,
    /// One-line description (with its unit in words).
    pub description: &'static str,
}

impl Variable {
    /// A Real variable.
    pub const fn real(
        name: &'static str,
        vr: u32,
        causality: Causality,
        variability: Variability,
        start: f64,
        description: &'static str,
    ) -> Self {
        Self {
            name,
            vr,
            causality,
            variability,
            start: Value::Real(start),
            unit: None,
            min: None,
            max: None,
            description,
        }
    }

    /// An Integer variable.
    pub const fn integer(
        name: &'static str,
        vr: u32,
        causality: Causality,
        variability: Variability,
        start: i32,
        description: &'static str,
    ) -> Self {
        Self {
            start: Value::Integer(start),
            ..Self::real(name, vr, causality, variability, 0.0, description)
        }
    }

    /// A Boolean variable.
    pub const fn boolean(
        name: &'static str,
        vr: u32,
        causality: Causality,
        variability: Variability,
        start: bool,
        description: &'static str,
    ) -> Self {
        Self {
            start: Value::Boolean(start),
            ..Self::real(name, vr, causality, variability, 0.0, description)
        }
    }

    /// With a unit.
    pub const fn unit(self, unit: &'static str) -> Self {
        Self {
            unit: Some(unit),
            ..self
        }
    }

    /// With an allowed range [min, max].
    pub const fn range(self, min: f64, max: f64) -> Self {
        Self {
            min: Some(min),
            max: Some(max),
            ..self
        }
    }

    /// The base type.
    pub const fn ty(&self) -> VarType {
        match self.start {
            Value::Real(_) => VarType::Real,
            Value::Integer(_) => VarType::Integer,
            Value::Boolean(_) => VarType::Boolean,
        }
    }

    /// The allowed range in words.
    pub fn range_text(&self) -> String {
        match (self.min, self.max) {
            (Some(lo), Some(hi)) => format!("[{lo}, {hi}]"),
            (Some(lo), None) => format!("≥ {lo}"),
            (None, Some(hi)) => format!("≤ {hi}"),
            (None, None) => "any finite value".into(),
        }
    }
}

/// A unit of the UnitDefinitions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unit {
    /// Name (as variables and `DefaultExperiment` use it).
    pub name: &'static str,
    /// Meaning, for the documentation.
    pub description: &'static str,
}

/// `DefaultExperiment`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DefaultExperiment {
    /// Start time.
    pub start_time: f64,
    /// Stop time.
    pub stop_time: f64,
    /// Suggested communication step.
    pub step_size: f64,
}

/// Everything modelDescription.xml says, and what the layer checks against.
#[derive(Debug, Clone, Copy)]
pub struct ModelInfo {
    /// `modelName`.
    pub model_name: &'static str,
    /// `modelIdentifier` (the shared library's file name without extension).
    pub model_identifier: &'static str,
    /// `guid`, compiled in.
    pub guid: &'static str,
    /// `description`.
    pub description: &'static str,
    /// `version`.
    pub version: &'static str,
    /// `generationTool`.
    pub generation_tool: &'static str,
    /// Unit definitions (every unit a variable names).
    pub units: &'static [Unit],
    /// Log categories (name, description). Messages of status Discard and worse are always
    /// sent; others only when logging is on and their category is enabled.
    pub log_categories: &'static [(&'static str, &'static str)],
    /// Default experiment.
    pub default_experiment: DefaultExperiment,
    /// The variable table, in the order of the XML (scalar-variable index = position + 1).
    pub variables: &'static [Variable],
}

impl ModelInfo {
    /// Index of the variable of type `ty` with value reference `vr`.
    pub fn find(&self, ty: VarType, vr: u32) -> Option<usize> {
        self.variables
            .iter()
            .position(|v| v.vr == vr && v.ty() == ty)
    }

    /// Index of the variable named `name`.
    pub fn find_name(&self, name: &str) -> Option<usize> {
        self.variables.iter().position(|v| v.name == name)
    }

    /// Consistency of the table: unique names, unique (type, vr), units defined, start
    /// values inside their range, inputs and parameters never `Local`-like. Returns the
    /// problems found (empty when consistent).
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (i, v) in self.variables.iter().enumerate() {
            for w in &self.variables[..i] {
                if w.name == v.name {
                    out.push(format!("duplicate name {}", v.name));
                }
                if w.vr == v.vr && w.ty() == v.ty() {
                    out.push(format!("{} and {} share vr {}", w.name, v.name, v.vr));
                }
            }
            if let Some(u) = v.unit {
                if !self.units.iter().any(|d| d.name == u) {
                    out.push(format!("{}: unit {u} is not defined", v.name));
                }
                if v.ty() != VarType::Real {
                    out.push(format!("{}: only Real variables carry units", v.name));
                }
            }
            let start = match v.start {
                Value::Real(x) => Some(x),
                Value::Integer(n) => Some(n as f64),
                Value::Boolean(_) => None,
            };
            if let Some(x) = start {
                if v.causality != Causality::Output && !in_range(v, x) {
                    out.push(format!("{}: start {x} outside {}", v.name, v.range_text()));
                }
            }
            if matches!(v.causality, Causality::Output | Causality::Input)
                && !matches!(
                    v.variability,
                    Variability::Discrete | Variability::Continuous
                )
            {
                out.push(format!(
                    "{}: inputs and outputs must be discrete or continuous",
                    v.name
                ));
            }
            if v.causality == Causality::Parameter
                && !matches!(v.variability, Variability::Fixed | Variability::Tunable)
            {
                out.push(format!("{}: a parameter must be fixed or tunable", v.name));
            }
        }
        out
    }
}

/// Whether `x` is finite and inside the variable's range.
pub fn in_range(v: &Variable, x: f64) -> bool {
    x.is_finite() && v.min.is_none_or(|lo| x >= lo) && v.max.is_none_or(|hi| x <= hi)
}

/// The current value of every variable, in table order.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Values {
    values: Vec<Value>,
    #[serde(skip)]
    info: Option<&'static ModelInfo>,
}

impl PartialEq for Values {
    fn eq(&self, other: &Self) -> bool {
        self.values == other.values
    }
}

impl Values {
    /// The start values of `info`.
    pub fn start(info: &'static ModelInfo) -> Self {
        Self {
            values: info.variables.iter().map(|v| v.start).collect(),
            info: Some(info),
        }
    }

    /// Re-attach the table after deserialization; false if the lengths or types differ.
    pub fn attach(&mut self, info: &'static ModelInfo) -> bool {
        let fits = self.values.len() == info.variables.len()
            && self
                .values
                .iter()
                .zip(info.variables)
                .all(|(a, v)| std::mem::discriminant(a) == std::mem::discriminant(&v.start));
        if fits {
            self.info = Some(info);
        }
        fits
    }

    fn index(&self, ty: VarType, vr: u32) -> usize {
        self.info
            .and_then(|i| i.find(ty, vr))
            .unwrap_or_else(|| panic!("no {ty:?} variable with value reference {vr}"))
    }

    /// The value at table index `i`.
    pub fn get(&self, i: usize) -> Value {
        self.values[i]
    }

    /// Set the value at table index `i` (no checks: the layer checks host input).
    pub fn set(&mut self, i: usize, v: Value) {
        self.values[i] = v;
    }

    /// The Real with value reference `vr` (the model's own table: a wrong vr is a bug of the
    /// model and panics, which the layer turns into fmi2Error).
    pub fn real(&self, vr: u32) -> f64 {
        match self.values[self.index(VarType::Real, vr)] {
            Value::Real(x) => x,
            _ => unreachable!("typed lookup"),
        }
    }

    /// The Integer with value reference `vr`.
    pub fn integer(&self, vr: u32) -> i32 {
        match self.values[self.index(VarType::Integer, vr)] {
            Value::Integer(x) => x,
            _ => unreachable!("typed lookup"),
        }
    }

    /// The Boolean with value reference `vr`.
    pub fn boolean(&self, vr: u32) -> bool {
        match self.values[self.index(VarType::Boolean, vr)] {
            Value::Boolean(x) => x,
            _ => unreachable!("typed lookup"),
        }
    }

    /// Write a Real.
    pub fn set_real(&mut self, vr: u32, x: f64) {
        let i = self.index(VarType::Real, vr);
        self.values[i] = Value::Real(x);
    }

    /// Write an Integer.
    pub fn set_integer(&mut self, vr: u32, x: i32) {
        let i = self.index(VarType::Integer, vr);
        self.values[i] = Value::Integer(x);
    }

    /// Write a Boolean.
    pub fn set_boolean(&mut self, vr: u32, x: bool) {
        let i = self.index(VarType::Boolean, vr);
        self.values[i] = Value::Boolean(x);
    }
}

/// `s` with the five XML special characters escaped (also fine for HTML text).
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

/// `xs:double` text that reads back to the same f64.
fn num(x: f64) -> String {
    format!("{x:?}")
}

/// modelDescription.xml of a co-simulation FMU (FMI 2.0) described by `info`.
/// `generation_date` is an xs:dateTime (e.g. `2026-12-13T00:00:00Z`), or empty to omit it.
pub fn model_description(info: &ModelInfo, generation_date: &str) -> String {
    let mut x = String::new();
    let date = if generation_date.is_empty() {
        String::new()
    } else {
        format!("\n  generationDateAndTime=\"{}\"", escape(generation_date))
    };
    let _ = write!(
        x,
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="{}"
  guid="{}"
  description="{}"
  version="{}"
  generationTool="{}"{date}
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="{}"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"
    providesDirectionalDerivative="false"/>
"#,
        escape(info.model_name),
        escape(info.guid),
        escape(info.description),
        escape(info.version),
        escape(info.generation_tool),
        escape(info.model_identifier),
    );
    if !info.units.is_empty() {
        x.push_str("  <UnitDefinitions>\n");
        for u in info.units {
            let _ = writeln!(x, "    <Unit name=\"{}\"/>", escape(u.name));
        }
        x.push_str("  </UnitDefinitions>\n");
    }
    if !info.log_categories.is_empty() {
        x.push_str("  <LogCategories>\n");
        for (n, d) in info.log_categories {
            let _ = writeln!(
                x,
                "    <Category name=\"{}\" description=\"{}\"/>",
                escape(n),
                escape(d)
            );
        }
        x.push_str("  </LogCategories>\n");
    }
    let e = info.default_experiment;
    let _ = writeln!(
        x,
        "  <DefaultExperiment startTime=\"{}\" stopTime=\"{}\" stepSize=\"{}\"/>",
        num(e.start_time),
        num(e.stop_time),
        num(e.step_size)
    );
    x.push_str("  <ModelVariables>\n");
    for (i, v) in info.variables.iter().enumerate() {
        let (causality, variability) = (v.causality.as_str(), v.variability.as_str());
        let _ = writeln!(
            x,
            "    <!-- index {} -->\n    <ScalarVariable name=\"{}\" valueReference=\"{}\" description=\"{}\" causality=\"{causality}\" variability=\"{variability}\">",
            i + 1,
            escape(v.name),
            v.vr,
            escape(v.description),
        );
        // Outputs and locals are `calculated`: no start. Inputs and parameters: start.
        let with_start = matches!(v.causality, Causality::Parameter | Causality::Input);
        let mut attrs = String::new();
        if with_start {
            match v.start {
                Value::Real(s) => {
                    let _ = write!(attrs, " start=\"{}\"", num(s));
                }
                Value::Integer(s) => {
                    let _ = write!(attrs, " start=\"{s}\"");
                }
                Value::Boolean(s) => {
                    let _ = write!(attrs, " start=\"{s}\"");
                }
            }
        }
        if let Some(u) = v.unit {
            let _ = write!(attrs, " unit=\"{}\"", escape(u));
        }
        match v.ty() {
            VarType::Real | VarType::Integer => {
                let int = v.ty() == VarType::Integer;
                let fmt = |b: f64| if int { format!("{}", b as i64) } else { num(b) };
                if let Some(lo) = v.min {
                    let _ = write!(attrs, " min=\"{}\"", fmt(lo));
                }
                if let Some(hi) = v.max {
                    let _ = write!(attrs, " max=\"{}\"", fmt(hi));
                }
            }
            VarType::Boolean => {}
        }
        let tag = match v.ty() {
            VarType::Real => "Real",
            VarType::Integer => "Integer",
            VarType::Boolean => "Boolean",
        };
        let _ = writeln!(x, "      <{tag}{attrs}/>\n    </ScalarVariable>");
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n");
    let outputs: Vec<usize> = (0..info.variables.len())
        .filter(|&i| info.variables[i].causality == Causality::Output)
        .collect();
    if !outputs.is_empty() {
        x.push_str("    <Outputs>\n");
        for &i in &outputs {
            // Co-simulation outputs depend on the internal state only (no direct feedthrough).
            let _ = writeln!(x, "      <Unknown index=\"{}\" dependencies=\"\"/>", i + 1);
        }
        x.push_str("    </Outputs>\n    <InitialUnknowns>\n");
        for &i in &outputs {
            let _ = writeln!(x, "      <Unknown index=\"{}\"/>", i + 1);
        }
        x.push_str("    </InitialUnknowns>\n");
    }
    x.push_str("  </ModelStructure>\n</fmiModelDescription>\n");
    x
}
