//! `modelDescription.xml` of an FMI 2.0 co-simulation FMU: the parts a host needs.

use std::collections::HashMap;
use std::path::Path;

use quick_xml::events::{BytesStart, Event};
use quick_xml::{Reader, XmlVersion};

use crate::error::Error;

/// Type of a scalar variable (the child element of `<ScalarVariable>`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VarType {
    /// `<Real>`: `fmi2Real`.
    Real,
    /// `<Integer>`: `fmi2Integer`.
    Integer,
    /// `<Boolean>`: `fmi2Boolean`.
    Boolean,
    /// `<String>`: `fmi2String`.
    String,
    /// `<Enumeration>`: accessed as `fmi2Integer`.
    Enumeration,
}

impl VarType {
    /// The element name ("Real", …).
    pub fn as_str(self) -> &'static str {
        match self {
            VarType::Real => "Real",
            VarType::Integer => "Integer",
            VarType::Boolean => "Boolean",
            VarType::String => "String",
            VarType::Enumeration => "Enumeration",
        }
    }
}

impl std::fmt::Display for VarType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `causality` of a scalar variable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Causality {
    /// Fixed during a run, set by the host before initialization.
    Parameter,
    /// Computed at initialization from parameters.
    CalculatedParameter,
    /// Set by the host, may change during the run.
    Input,
    /// Computed by the FMU, read by the host.
    Output,
    /// Internal, readable.
    Local,
    /// The independent variable (time).
    Independent,
}

impl Causality {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "parameter" => Self::Parameter,
            "calculatedParameter" => Self::CalculatedParameter,
            "input" => Self::Input,
            "output" => Self::Output,
            "local" => Self::Local,
            "independent" => Self::Independent,
            _ => return None,
        })
    }
}

/// `variability` of a scalar variable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variability {
    /// Never changes.
    Constant,
    /// Changes only before initialization ends.
    Fixed,
    /// Changes only at events (co-simulation: between steps, by the host).
    Tunable,
    /// Changes only at events.
    Discrete,
    /// Changes continuously (Real only).
    Continuous,
}

impl Variability {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "constant" => Self::Constant,
            "fixed" => Self::Fixed,
            "tunable" => Self::Tunable,
            "discrete" => Self::Discrete,
            "continuous" => Self::Continuous,
            _ => return None,
        })
    }
}

/// One `<ScalarVariable>`.
#[derive(Clone, Debug, PartialEq)]
pub struct ScalarVariable {
    /// `name`, unique within the FMU.
    pub name: String,
    /// `valueReference`.
    pub value_reference: u32,
    /// The type element.
    pub var_type: VarType,
    /// `causality` (default `local`).
    pub causality: Causality,
    /// `variability` (default `continuous`).
    pub variability: Variability,
    /// `initial`, as written ("exact", "approx", "calculated"), if present.
    pub initial: Option<String>,
    /// `start` of the type element, as written, if present.
    pub start: Option<String>,
    /// `unit` of a Real (or its declaredType's unit is not resolved), if present.
    pub unit: Option<String>,
    /// `min` of the type element, as written.
    pub min: Option<String>,
    /// `max` of the type element, as written.
    pub max: Option<String>,
    /// `description`, if present.
    pub description: Option<String>,
}

impl ScalarVariable {
    /// The start value parsed as a Real (or Integer, Boolean as 0/1) number.
    pub fn start_f64(&self) -> Option<f64> {
        let s = self.start.as_deref()?.trim();
        match s {
            "true" => Some(1.0),
            "false" => Some(0.0),
            _ => s.parse().ok(),
        }
    }
}

/// `<CoSimulation>` attributes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CoSimulation {
    /// `modelIdentifier`: the shared library's file name without extension.
    pub model_identifier: String,
    /// `needsExecutionTool`.
    pub needs_execution_tool: bool,
    /// `canHandleVariableCommunicationStepSize`.
    pub can_handle_variable_communication_step_size: bool,
    /// `canInterpolateInputs`.
    pub can_interpolate_inputs: bool,
    /// `maxOutputDerivativeOrder`.
    pub max_output_derivative_order: u32,
    /// `canRunAsynchronuously` (sic, as in the standard).
    pub can_run_asynchronuously: bool,
    /// `canBeInstantiatedOnlyOncePerProcess`.
    pub can_be_instantiated_only_once_per_process: bool,
    /// `canNotUseMemoryManagementFunctions`.
    pub can_not_use_memory_management_functions: bool,
    /// `canGetAndSetFMUstate`.
    pub can_get_and_set_fmu_state: bool,
    /// `canSerializeFMUstate`.
    pub can_serialize_fmu_state: bool,
    /// `providesDirectionalDerivative`.
    pub provides_directional_derivative: bool,
}

/// `<DefaultExperiment>` attributes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DefaultExperiment {
    /// `startTime`.
    pub start_time: Option<f64>,
    /// `stopTime`.
    pub stop_time: Option<f64>,
    /// `tolerance`.
    pub tolerance: Option<f64>,
    /// `stepSize`.
    pub step_size: Option<f64>,
}

/// The parsed model description.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelDescription {
    /// `fmiVersion` (always "2.0" once parsed).
    pub fmi_version: String,
    /// `modelName`.
    pub model_name: String,
    /// `guid`.
    pub guid: String,
    /// `description`, if present.
    pub description: Option<String>,
    /// `generationTool`, if present.
    pub generation_tool: Option<String>,
    /// The `<CoSimulation>` element.
    pub co_simulation: CoSimulation,
    /// The `<DefaultExperiment>` element, if present.
    pub default_experiment: Option<DefaultExperiment>,
    /// All `<ScalarVariable>`s in document order.
    pub variables: Vec<ScalarVariable>,
    by_name: HashMap<String, usize>,
}

impl ModelDescription {
    /// Parse `modelDescription.xml` text. `origin` names the FMU in error messages.
    ///
    /// Checks that `fmiVersion` is "2.0", that a GUID and a `<CoSimulation>` element with a
    /// modelIdentifier are present, and that variable names are unique.
    pub fn parse(xml: &str, origin: &Path) -> Result<Self, Error> {
        let bad = |message: String| Error::ModelDescription {
            path: origin.to_path_buf(),
            message,
        };
        let mut reader = Reader::from_str(xml);
        reader.config_mut().trim_text(true);

        let mut root_seen = false;
        let mut fmi_version = None;
        let mut model_name = String::new();
        let mut guid = None;
        let mut description = None;
        let mut generation_tool = None;
        let mut co_simulation = None;
        let mut default_experiment = None;
        let mut variables: Vec<ScalarVariable> = Vec::new();
        // The <ScalarVariable> being read (its type element comes as a child).
        let mut current: Option<(ScalarVariable, bool)> = None;
        let mut in_model_variables = false;

        loop {
            let event = reader.read_event().map_err(|e| {
                bad(format!(
                    "XML error at byte {}: {e}",
                    reader.error_position()
                ))
            })?;
            let (e, is_empty) = match &event {
                Event::Start(e) => (e, false),
                Event::Empty(e) => (e, true),
                Event::End(e) => {
                    match e.name().as_ref() {
                        "ScalarVariable" => {
                            if let Some((v, typed)) = current.take() {
                                if !typed {
                                    return Err(bad(format!(
                                        "variable \"{}\" has no type element (Real, Integer, Boolean, String or Enumeration)",
                                        v.name
                                    )));
                                }
                                variables.push(v);
                            }
                        }
                        "ModelVariables" => in_model_variables = false,
                        _ => {}
                    }
                    continue;
                }
                Event::Eof => break,
                _ => continue,
            };
            let attrs = attributes(e).map_err(|m| bad(m.to_string()))?;
            let get = |k: &str| attrs.get(k).cloned();
            match e.name().as_ref() {
                "fmiModelDescription" => {
                    root_seen = true;
                    fmi_version = get("fmiVersion");
                    model_name = get("modelName").unwrap_or_default();
                    guid = get("guid");
                    description = get("description");
                    generation_tool = get("generationTool");
                }
                "CoSimulation" => {
                    let flag = |k: &str| {
                        attrs
                            .get(k)
                            .map(|v| v == "true" || v == "1")
                            .unwrap_or(false)
                    };
                    co_simulation = Some(CoSimulation {
                        model_identifier: get("modelIdentifier").ok_or_else(|| {
                            bad("<CoSimulation> has no modelIdentifier attribute".into())
                        })?,
                        needs_execution_tool: flag("needsExecutionTool"),
                        can_handle_variable_communication_step_size: flag(
                            "canHandleVariableCommunicationStepSize",
                        ),
                        can_interpolate_inputs: flag("canInterpolateInputs"),
                        max_output_derivative_order: get("maxOutputDerivativeOrder")
                            .and_then(|v| v.trim().parse().ok())
                            .unwrap_or(0),
                        can_run_asynchronuously: flag("canRunAsynchronuously"),
                        can_be_instantiated_only_once_per_process: flag(
                            "canBeInstantiatedOnlyOncePerProcess",
                        ),
                        can_not_use_memory_management_functions: flag(
                            "canNotUseMemoryManagementFunctions",
                        ),
                        can_get_and_set_fmu_state: flag("canGetAndSetFMUstate"),
                        can_serialize_fmu_state: flag("canSerializeFMUstate"),
                        provides_directional_derivative: flag("providesDirectionalDerivative"),
                    });
                }
                "DefaultExperiment" => {
                    let num = |k: &str| -> Result<Option<f64>, Error> {
                        match attrs.get(k) {
                            None => Ok(None),
                            Some(v) => v.trim().parse().map(Some).map_err(|_| {
                                bad(format!("DefaultExperiment {k}=\"{v}\" is not a number"))
                            }),
                        }
                    };
                    default_experiment = Some(DefaultExperiment {
                        start_time: num("startTime")?,
                        stop_time: num("stopTime")?,
                        tolerance: num("tolerance")?,
                        step_size: num("stepSize")?,
                    });
                }
                "ModelVariables" => in_model_variables = !is_empty,
                "ScalarVariable" if in_model_variables => {
                    let name =
                        get("name").ok_or_else(|| bad("a <ScalarVariable> has no name".into()))?;
                    let vr = get("valueReference")
                        .ok_or_else(|| bad(format!("variable \"{name}\" has no valueReference")))?;
                    let value_reference = vr.trim().parse().map_err(|_| {
                        bad(format!(
                            "variable \"{name}\" has valueReference=\"{vr}\", not an unsigned integer"
                        ))
                    })?;
                    let causality = match attrs.get("causality") {
                        None => Causality::Local,
                        Some(c) => Causality::parse(c).ok_or_else(|| {
                            bad(format!("variable \"{name}\" has unknown causality=\"{c}\""))
                        })?,
                    };
                    let variability = match attrs.get("variability") {
                        None => Variability::Continuous,
                        Some(c) => Variability::parse(c).ok_or_else(|| {
                            bad(format!(
                                "variable \"{name}\" has unknown variability=\"{c}\""
                            ))
                        })?,
                    };
                    let v = ScalarVariable {
                        name,
                        value_reference,
                        var_type: VarType::Real,
                        causality,
                        variability,
                        initial: get("initial"),
                        start: None,
                        unit: None,
                        min: None,
                        max: None,
                        description: get("description"),
                    };
                    if is_empty {
                        return Err(bad(format!(
                            "variable \"{}\" has no type element (Real, Integer, Boolean, String or Enumeration)",
                            v.name
                        )));
                    }
                    current = Some((v, false));
                }
                tag @ ("Real" | "Integer" | "Boolean" | "String" | "Enumeration") => {
                    if let Some((v, typed)) = current.as_mut() {
                        if !*typed {
                            v.var_type = match tag {
                                "Real" => VarType::Real,
                                "Integer" => VarType::Integer,
                                "Boolean" => VarType::Boolean,
                                "String" => VarType::String,
                                _ => VarType::Enumeration,
                            };
                            v.start = get("start");
                            v.unit = get("unit");
                            v.min = get("min");
                            v.max = get("max");
                            *typed = true;
                        }
                    }
                }
                _ => {}
            }
        }

        if !root_seen {
            return Err(bad("no <fmiModelDescription> root element".into()));
        }
        let fmi_version = fmi_version
            .ok_or_else(|| bad("<fmiModelDescription> has no fmiVersion attribute".into()))?;
        if fmi_version.trim() != "2.0" {
            return Err(Error::FmiVersion { found: fmi_version });
        }
        let guid = guid.ok_or_else(|| bad("<fmiModelDescription> has no guid attribute".into()))?;
        let co_simulation = co_simulation.ok_or(Error::NotCoSimulation)?;
        let mut by_name = HashMap::with_capacity(variables.len());
        for (i, v) in variables.iter().enumerate() {
            if by_name.insert(v.name.clone(), i).is_some() {
                return Err(bad(format!("variable name \"{}\" appears twice", v.name)));
            }
        }
        Ok(Self {
            fmi_version,
            model_name,
            guid,
            description,
            generation_tool,
            co_simulation,
            default_experiment,
            variables,
            by_name,
        })
    }

    /// The variable of that name, if any.
    pub fn variable(&self, name: &str) -> Option<&ScalarVariable> {
        self.by_name.get(name).map(|&i| &self.variables[i])
    }

    /// The variable of that name, or [`Error::MissingVariable`] listing close names.
    pub fn require(&self, name: &str) -> Result<&ScalarVariable, Error> {
        self.variable(name).ok_or_else(|| Error::MissingVariable {
            name: name.to_string(),
            suggestions: self.close_names(name, 5),
        })
    }

    /// Up to `n` variable names closest to `name` (edit distance, case-insensitive;
    /// names containing it first).
    pub fn close_names(&self, name: &str, n: usize) -> Vec<String> {
        let lower = name.to_lowercase();
        let mut scored: Vec<(usize, &str)> = self
            .variables
            .iter()
            .map(|v| {
                let vl = v.name.to_lowercase();
                let d = edit_distance(&lower, &vl);
                let score = if !lower.is_empty() && (vl.contains(&lower) || lower.contains(&vl)) {
                    d.min(1)
                } else {
                    d
                };
                (score, v.name.as_str())
            })
            .filter(|(d, _)| *d <= (lower.chars().count() / 2).max(2))
            .collect();
        scored.sort();
        scored
            .into_iter()
            .take(n)
            .map(|(_, s)| s.to_string())
            .collect()
    }

    /// Value reference of the variable named `name`.
    pub fn value_reference(&self, name: &str) -> Result<u32, Error> {
        self.require(name).map(|v| v.value_reference)
    }
}

fn attributes(e: &BytesStart<'_>) -> Result<HashMap<String, String>, String> {
    let mut out = HashMap::new();
    for a in e.attributes() {
        let a = a.map_err(|err| format!("bad attribute: {err}"))?;
        let key = a.key.as_ref().to_string();
        let value = a
            .normalized_value(XmlVersion::Implicit1_0)
            .map_err(|err| format!("bad value of attribute {key}: {err}"))?
            .into_owned();
        out.insert(key, value);
    }
    Ok(out)
}

/// Levenshtein distance over chars.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for (i, ca) in a.chars().enumerate() {
        cur[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    const XML: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="demo" guid="{abc}" description="a &amp; b">
  <CoSimulation modelIdentifier="demo" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="true" canSerializeFMUstate="false"/>
  <DefaultExperiment startTime="0" stopTime="20" stepSize="0.05"/>
  <ModelVariables>
    <ScalarVariable name="amplitude" valueReference="0" causality="input" variability="continuous" description="A">
      <Real start="1" unit="1"/>
    </ScalarVariable>
    <ScalarVariable name="resolution" valueReference="1" causality="parameter" variability="fixed">
      <Integer start="12"/>
    </ScalarVariable>
    <ScalarVariable name="migrated" valueReference="2" causality="output" variability="discrete" initial="calculated">
      <Boolean/>
    </ScalarVariable>
    <ScalarVariable name="r_over_R" valueReference="3" causality="output">
      <Real/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="3"/><Unknown index="4"/></Outputs></ModelStructure>
</fmiModelDescription>"#;

    #[test]
    fn parses_variables_and_capabilities() {
        let md = ModelDescription::parse(XML, Path::new("demo.fmu")).unwrap();
        assert_eq!(md.guid, "{abc}");
        assert_eq!(md.description.as_deref(), Some("a & b"));
        assert_eq!(md.co_simulation.model_identifier, "demo");
        assert!(md.co_simulation.can_get_and_set_fmu_state);
        assert!(!md.co_simulation.can_serialize_fmu_state);
        assert!(md.co_simulation.can_handle_variable_communication_step_size);
        assert_eq!(
            md.default_experiment.as_ref().unwrap().stop_time,
            Some(20.0)
        );
        assert_eq!(md.variables.len(), 4);
        let a = md.variable("amplitude").unwrap();
        assert_eq!(a.var_type, VarType::Real);
        assert_eq!(a.causality, Causality::Input);
        assert_eq!(a.start_f64(), Some(1.0));
        assert_eq!(a.unit.as_deref(), Some("1"));
        let r = md.variable("resolution").unwrap();
        assert_eq!((r.var_type, r.value_reference), (VarType::Integer, 1));
        assert_eq!(r.variability, Variability::Fixed);
        let m = md.variable("migrated").unwrap();
        assert_eq!(m.var_type, VarType::Boolean);
        assert_eq!(m.initial.as_deref(), Some("calculated"));
        assert_eq!(
            md.variable("r_over_R").unwrap().causality,
            Causality::Output
        );
    }

    #[test]
    fn missing_variable_lists_close_names() {
        let md = ModelDescription::parse(XML, Path::new("demo.fmu")).unwrap();
        let err = md.require("amplitud").unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("\"amplitud\"") && text.contains("amplitude"),
            "{text}"
        );
        let err = md.require("r_over_r").unwrap_err().to_string();
        assert!(err.contains("r_over_R"), "{err}");
    }

    #[test]
    fn rejects_other_fmi_versions_and_model_exchange_only() {
        let v3 = XML.replace("fmiVersion=\"2.0\"", "fmiVersion=\"3.0\"");
        let e = ModelDescription::parse(&v3, Path::new("x")).unwrap_err();
        assert!(
            matches!(e, Error::FmiVersion { ref found } if found == "3.0"),
            "{e}"
        );
        let me = XML.replace("<CoSimulation", "<ModelExchange");
        let e = ModelDescription::parse(&me, Path::new("x")).unwrap_err();
        assert!(matches!(e, Error::NotCoSimulation), "{e}");
        let noguid = XML.replace("guid=\"{abc}\"", "");
        let e = ModelDescription::parse(&noguid, Path::new("x")).unwrap_err();
        assert!(e.to_string().contains("guid"), "{e}");
    }

    #[test]
    fn rejects_duplicate_names_and_bad_value_references() {
        let dup = XML.replace("name=\"resolution\"", "name=\"amplitude\"");
        let e = ModelDescription::parse(&dup, Path::new("x")).unwrap_err();
        assert!(e.to_string().contains("appears twice"), "{e}");
        let bad = XML.replace("valueReference=\"1\"", "valueReference=\"-1\"");
        let e = ModelDescription::parse(&bad, Path::new("x")).unwrap_err();
        assert!(e.to_string().contains("valueReference"), "{e}");
    }
}
