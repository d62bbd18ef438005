//! The generic bodies of the 34 FMI 2.0 entry points. [`export_fmi2!`](crate::export_fmi2)
//! wraps each in a `#[no_mangle] extern "C"` function for one model.
//!
//! Every function here is `unsafe`: the host passes raw pointers, which are checked for
//! NULL and for the instance tag before use, and every body runs under `catch_unwind`.
#![allow(clippy::missing_safety_doc)]

use crate::state::{frame, unframe};
use crate::types::*;
use crate::vars::{in_range, Causality, Value, VarType, Variability};
use crate::{
    fail, install_panic_hook, resource_path, Failure, Fmi2Model, Instance, InstanceState, Log,
    SavedState, StateBox, Values, INSTANCE_TAG, STATE_TAG,
};
use std::ffi::{c_char, c_int, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

use InstanceState as S;

const ALL: u32 = S::Instantiated.bit()
    | S::InitializationMode.bit()
    | S::StepComplete.bit()
    | S::StepFailed.bit()
    | S::Terminated.bit()
    | S::Error.bit();
const GET: u32 = S::InitializationMode.bit()
    | S::StepComplete.bit()
    | S::StepFailed.bit()
    | S::Terminated.bit()
    | S::Error.bit();
const SET: u32 = S::Instantiated.bit() | S::InitializationMode.bit() | S::StepComplete.bit();
const STATUS: u32 =
    S::StepComplete.bit() | S::StepFailed.bit() | S::Terminated.bit() | S::Error.bit();
const NONE: u32 = 0;

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic payload".into()
    }
}

fn state_words(s: InstanceState) -> &'static str {
    match s {
        S::Instantiated => "instantiated (before fmi2EnterInitializationMode)",
        S::InitializationMode => "initialization mode",
        S::StepComplete => "stepping (after fmi2ExitInitializationMode)",
        S::StepFailed => "step failed (after fmi2DoStep returned fmi2Discard)",
        S::Terminated => "terminated",
        S::Error => "error (after fmi2Error: only get, reset and free are allowed)",
    }
}

/// Run `body` on the instance behind `c` if `func` is legal in its state; log and map every
/// failure and panic to a status.
unsafe fn with_instance<M: Fmi2Model>(
    c: Fmi2Component,
    func: &'static str,
    allowed: u32,
    body: impl FnOnce(&mut Instance<M>) -> Result<Fmi2Status, Failure>,
) -> Fmi2Status {
    if c.is_null() {
        return Fmi2Status::Error;
    }
    let ptr = c as *mut Instance<M>;
    // SAFETY: a non-NULL component is an instance from fmi2Instantiate (tag checked next).
    let inst = unsafe { &mut *ptr };
    if inst.tag != INSTANCE_TAG {
        return Fmi2Status::Error;
    }
    if allowed & inst.state.bit() == 0 {
        let msg = format!(
            "{func} is not allowed when the instance is {}; the instance is now in the error state (fmi2Reset makes it usable again)",
            state_words(inst.state)
        );
        inst.log.error(&msg);
        inst.state = S::Error;
        return Fmi2Status::Error;
    }
    let result = catch_unwind(AssertUnwindSafe(|| body(unsafe { &mut *ptr })));
    let inst = unsafe { &mut *ptr };
    match result {
        Ok(Ok(s)) => s,
        Ok(Err(f)) => {
            let cat = match f.status {
                Fmi2Status::Discard => "logStatusDiscard",
                Fmi2Status::Warning => "logStatusWarning",
                _ => "logStatusError",
            };
            inst.log
                .message(f.status, cat, &format!("{func}: {}", f.message));
            if f.status >= Fmi2Status::Error {
                inst.state = S::Error;
            }
            f.status
        }
        Err(p) => {
            inst.log.error(&format!(
                "{func}: internal error (panic: {}); the instance is now in the error state",
                panic_text(p.as_ref())
            ));
            inst.state = S::Error;
            Fmi2Status::Error
        }
    }
}

/// A slice from a host pointer; NULL is accepted only for n = 0.
unsafe fn slice<'a, T>(p: *const T, n: usize, what: &str) -> Result<&'a [T], Failure> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(fail(format!(
            "{what} is NULL but {n} values were announced"
        )));
    }
    // SAFETY: the host promises n valid elements.
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

unsafe fn slice_mut<'a, T>(p: *mut T, n: usize, what: &str) -> Result<&'a mut [T], Failure> {
    if n == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return Err(fail(format!(
            "{what} is NULL but {n} values were announced"
        )));
    }
    // SAFETY: the host promises n valid elements.
    Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
}

unsafe fn text(p: *const c_char) -> Option<String> {
    if p.is_null() {
        None
    } else {
        // SAFETY: a NUL-terminated string from the host.
        Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }
}

/// `fmi2GetTypesPlatform`.
pub fn get_types_platform() -> *const c_char {
    c"default".as_ptr()
}

/// `fmi2GetVersion`.
pub fn get_version() -> *const c_char {
    c"2.0".as_ptr()
}

/// `fmi2Instantiate`: NULL (with a logged reason) for a wrong GUID, a non-co-simulation
/// type, or a NULL or blank instance name; otherwise a new independent instance.
#[allow(clippy::too_many_arguments)]
pub unsafe fn instantiate<M: Fmi2Model>(
    name: Fmi2String,
    fmu_type: c_int,
    guid: Fmi2String,
    resource_location: Fmi2String,
    functions: *const Fmi2CallbackFunctions,
    _visible: Fmi2Boolean,
    logging_on: Fmi2Boolean,
) -> Fmi2Component {
    install_panic_hook();
    let built = catch_unwind(AssertUnwindSafe(|| {
        let info = M::info();
        // SAFETY: the callbacks struct is valid during this call; it is copied.
        let functions = unsafe { functions.as_ref() }.copied();
        let name_s = unsafe { text(name) };
        let log = Log::new(
            functions.as_ref(),
            name_s.as_deref().unwrap_or("(no name)"),
            logging_on != 0,
            info.log_categories,
        );
        let name_s = match name_s {
            Some(n) if !n.trim().is_empty() => n,
            _ => {
                log.error("fmi2Instantiate: the instance name is NULL or blank");
                return None;
            }
        };
        if fmu_type != FMI2_CO_SIMULATION {
            log.error(&format!(
                "fmi2Instantiate: fmuType = {fmu_type}; this FMU supports only co-simulation (fmi2CoSimulation = 1)"
            ));
            return None;
        }
        match unsafe { text(guid) } {
            Some(g) if g == info.guid => {}
            g => {
                log.error(&format!(
                    "fmi2Instantiate: GUID {:?} does not match this binary's {} (modelDescription.xml and binary from different builds?)",
                    g.unwrap_or_else(|| "NULL".into()),
                    info.guid
                ));
                return None;
            }
        }
        let resource = unsafe { text(resource_location) };
        let resource_dir = resource.as_deref().and_then(resource_path);
        log.info(&format!(
            "instance {name_s:?} of {} created (resources: {})",
            info.model_name,
            resource_dir
                .as_ref()
                .map_or("none".into(), |p| p.display().to_string())
        ));
        let mut values = Values::start(info);
        M::initial_outputs(&mut values);
        Some(Box::new(Instance::<M> {
            tag: INSTANCE_TAG,
            log,
            state: S::Instantiated,
            values,
            model: None,
            time: 0.0,
            start_time: 0.0,
            stop_time: None,
            last_successful_time: 0.0,
            terminated: false,
            resource_dir,
        }))
    }));
    match built {
        Ok(Some(b)) => Box::into_raw(b) as Fmi2Component,
        _ => std::ptr::null_mut(),
    }
}

/// `fmi2FreeInstance` (NULL is a no-op).
pub unsafe fn free_instance<M: Fmi2Model>(c: Fmi2Component) {
    if c.is_null() {
        return;
    }
    let ptr = c as *mut Instance<M>;
    // SAFETY: checked tag; the pointer came from Box::into_raw in instantiate.
    if unsafe { (*ptr).tag } != INSTANCE_TAG {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        unsafe { (*ptr).tag = 0 };
        drop(unsafe { Box::from_raw(ptr) });
    }));
}

/// `fmi2SetDebugLogging`.
pub unsafe fn set_debug_logging<M: Fmi2Model>(
    c: Fmi2Component,
    on: Fmi2Boolean,
    n: usize,
    categories: *const Fmi2String,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2SetDebugLogging", ALL, |inst| {
        let cats = unsafe { slice(categories, n, "categories") }?;
        let names = M::info().log_categories;
        let mut idx = Vec::with_capacity(n);
        for &p in cats {
            let Some(cat) = (unsafe { text(p) }) else {
                return Err(fail("a category name is NULL"));
            };
            match names.iter().position(|(c, _)| *c == cat) {
                Some(i) => idx.push(i),
                None => {
                    return Err(fail(format!(
                        "unknown log category {cat:?}; declared: {}",
                        names.iter().map(|(c, _)| *c).collect::<Vec<_>>().join(", ")
                    )))
                }
            }
        }
        let on = on != 0;
        if idx.is_empty() {
            inst.log.on = on;
            inst.log.enabled.iter_mut().for_each(|e| *e = true);
        } else if on {
            inst.log.on = true;
            inst.log.enabled.iter_mut().for_each(|e| *e = false);
            // logAll enables everything.
            let all = names.iter().position(|(c, _)| *c == "logAll");
            if idx.iter().any(|i| Some(*i) == all) {
                inst.log.enabled.iter_mut().for_each(|e| *e = true);
            }
            for i in idx {
                inst.log.enabled[i] = true;
            }
        } else {
            for i in idx {
                inst.log.enabled[i] = false;
            }
        }
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2SetupExperiment`.
pub unsafe fn setup_experiment<M: Fmi2Model>(
    c: Fmi2Component,
    _tolerance_defined: Fmi2Boolean,
    _tolerance: f64,
    start_time: f64,
    stop_time_defined: Fmi2Boolean,
    stop_time: f64,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2SetupExperiment", S::Instantiated.bit(), |inst| {
        if !start_time.is_finite() {
            return Err(fail(format!("startTime = {start_time} is not finite")));
        }
        if stop_time_defined != 0 && !(stop_time.is_finite() && stop_time >= start_time) {
            return Err(fail(format!(
                "stopTime = {stop_time} must be finite and ≥ startTime = {start_time}"
            )));
        }
        inst.start_time = start_time;
        inst.time = start_time;
        inst.last_successful_time = start_time;
        inst.stop_time = (stop_time_defined != 0).then_some(stop_time);
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2EnterInitializationMode`.
pub unsafe fn enter_initialization_mode<M: Fmi2Model>(c: Fmi2Component) -> Fmi2Status {
    with_instance::<M>(
        c,
        "fmi2EnterInitializationMode",
        S::Instantiated.bit(),
        |inst| {
            M::initial_outputs(&mut inst.values);
            inst.state = S::InitializationMode;
            Ok(Fmi2Status::Ok)
        },
    )
}

/// `fmi2ExitInitializationMode`: builds the model from the values set so far.
pub unsafe fn exit_initialization_mode<M: Fmi2Model>(c: Fmi2Component) -> Fmi2Status {
    with_instance::<M>(
        c,
        "fmi2ExitInitializationMode",
        S::InitializationMode.bit(),
        |inst| {
            let model = M::new(&mut inst.values, &inst.log).map_err(fail)?;
            inst.model = Some(model);
            inst.state = S::StepComplete;
            Ok(Fmi2Status::Ok)
        },
    )
}

/// `fmi2Terminate`.
pub unsafe fn terminate<M: Fmi2Model>(c: Fmi2Component) -> Fmi2Status {
    with_instance::<M>(
        c,
        "fmi2Terminate",
        S::StepComplete.bit() | S::StepFailed.bit(),
        |inst| {
            inst.state = S::Terminated;
            Ok(Fmi2Status::Ok)
        },
    )
}

/// `fmi2Reset`: back to the instantiated state with the start values; a following run is
/// bit-identical to one of a fresh instance.
pub unsafe fn reset<M: Fmi2Model>(c: Fmi2Component) -> Fmi2Status {
    with_instance::<M>(c, "fmi2Reset", ALL, |inst| {
        inst.model = None;
        inst.values = Values::start(M::info());
        M::initial_outputs(&mut inst.values);
        inst.state = S::Instantiated;
        inst.time = 0.0;
        inst.start_time = 0.0;
        inst.stop_time = None;
        inst.last_successful_time = 0.0;
        inst.terminated = false;
        Ok(Fmi2Status::Ok)
    })
}

fn unknown(ty: VarType, vr: u32) -> Failure {
    fail(format!(
        "unknown value reference {vr} for a {ty:?} variable (see modelDescription.xml)"
    ))
}

unsafe fn get<M: Fmi2Model, T>(
    c: Fmi2Component,
    func: &'static str,
    ty: VarType,
    vr: *const Fmi2ValueReference,
    n: usize,
    out: *mut T,
    convert: impl Fn(Value) -> T,
) -> Fmi2Status {
    with_instance::<M>(c, func, GET, |inst| {
        let vrs = unsafe { slice(vr, n, "vr") }?;
        let out = unsafe { slice_mut(out, n, "value") }?;
        let info = M::info();
        if inst.state == S::InitializationMode {
            M::initial_outputs(&mut inst.values);
        }
        for (o, &r) in out.iter_mut().zip(vrs) {
            let i = info.find(ty, r).ok_or_else(|| unknown(ty, r))?;
            *o = convert(inst.values.get(i));
        }
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2GetReal`.
pub unsafe fn get_real<M: Fmi2Model>(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    n: usize,
    value: *mut Fmi2Real,
) -> Fmi2Status {
    get::<M, f64>(c, "fmi2GetReal", VarType::Real, vr, n, value, |v| match v {
        Value::Real(x) => x,
        _ => unreachable!("typed lookup"),
    })
}

/// `fmi2GetInteger`.
pub unsafe fn get_integer<M: Fmi2Model>(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    n: usize,
    value: *mut Fmi2Integer,
) -> Fmi2Status {
    get::<M, c_int>(
        c,
        "fmi2GetInteger",
        VarType::Integer,
        vr,
        n,
        value,
        |v| match v {
            Value::Integer(x) => x,
            _ => unreachable!("typed lookup"),
        },
    )
}

/// `fmi2GetBoolean`.
pub unsafe fn get_boolean<M: Fmi2Model>(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    n: usize,
    value: *mut Fmi2Boolean,
) -> Fmi2Status {
    get::<M, c_int>(
        c,
        "fmi2GetBoolean",
        VarType::Boolean,
        vr,
        n,
        value,
        |v| match v {
            Value::Boolean(x) => x as c_int,
            _ => unreachable!("typed lookup"),
        },
    )
}

/// `fmi2GetString`: this layer has no String variables (any vr is unknown).
pub unsafe fn get_string<M: Fmi2Model>(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    n: usize,
    _value: *mut Fmi2String,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2GetString", GET, |_| {
        let vrs = unsafe { slice(vr, n, "vr") }?;
        match vrs.first() {
            Some(&r) => Err(fail(format!(
                "unknown value reference {r} for a String variable (this FMU has none)"
            ))),
            None => Ok(Fmi2Status::Ok),
        }
    })
}

/// Whether the variable may be set now; the reason when not.
fn settable(v: &crate::Variable, state: InstanceState) -> Result<(), String> {
    match (v.causality, state) {
        (Causality::Output | Causality::Local, _) => Err(format!(
            "{} is an output of the FMU and cannot be set",
            v.name
        )),
        (Causality::Input, _) => Ok(()),
        (Causality::Parameter, S::Instantiated | S::InitializationMode) => Ok(()),
        (Causality::Parameter, _) if v.variability == Variability::Tunable => Ok(()),
        (Causality::Parameter, _) => Err(format!(
            "{} is a fixed parameter: set it before fmi2ExitInitializationMode (or fmi2Reset first)",
            v.name
        )),
    }
}

unsafe fn set<M: Fmi2Model, T: Copy>(
    c: Fmi2Component,
    func: &'static str,
    ty: VarType,
    vr: *const Fmi2ValueReference,
    n: usize,
    values: *const T,
    convert: impl Fn(T) -> (Value, Option<f64>),
) -> Fmi2Status {
    with_instance::<M>(c, func, SET, |inst| {
        let vrs = unsafe { slice(vr, n, "vr") }?;
        let vals = unsafe { slice(values, n, "value") }?;
        let info = M::info();
        // Check everything first: a refused call changes nothing.
        let mut apply = Vec::with_capacity(n);
        for (&r, &x) in vrs.iter().zip(vals) {
            let i = info.find(ty, r).ok_or_else(|| unknown(ty, r))?;
            let var = &info.variables[i];
            settable(var, inst.state).map_err(fail)?;
            let (value, numeric) = convert(x);
            if let Some(num) = numeric {
                if !in_range(var, num) {
                    return Err(fail(format!(
                        "{} = {num} is out of range: allowed {} ({})",
                        var.name,
                        var.range_text(),
                        var.description
                    )));
                }
            }
            apply.push((i, value));
        }
        for (i, v) in apply {
            inst.values.set(i, v);
        }
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2SetReal` (finite values inside the declared range only).
pub unsafe fn set_real<M: Fmi2Model>(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    n: usize,
    value: *const Fmi2Real,
) -> Fmi2Status {
    set::<M, f64>(c, "fmi2SetReal", VarType::Real, vr, n, value, |x| {
        (Value::Real(x), Some(x))
    })
}

/// `fmi2SetInteger`.
pub unsafe fn set_integer<M: Fmi2Model>(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    n: usize,
    value: *const Fmi2Integer,
) -> Fmi2Status {
    set::<M, c_int>(c, "fmi2SetInteger", VarType::Integer, vr, n, value, |x| {
        (Value::Integer(x), Some(x as f64))
    })
}

/// `fmi2SetBoolean`.
pub unsafe fn set_boolean<M: Fmi2Model>(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    n: usize,
    value: *const Fmi2Boolean,
) -> Fmi2Status {
    set::<M, c_int>(c, "fmi2SetBoolean", VarType::Boolean, vr, n, value, |x| {
        (Value::Boolean(x != 0), None)
    })
}

/// `fmi2SetString`: no String variables.
pub unsafe fn set_string<M: Fmi2Model>(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    n: usize,
    _value: *const Fmi2String,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2SetString", SET, |_| {
        let vrs = unsafe { slice(vr, n, "vr") }?;
        match vrs.first() {
            Some(&r) => Err(fail(format!(
                "unknown value reference {r} for a String variable (this FMU has none)"
            ))),
            None => Ok(Fmi2Status::Ok),
        }
    })
}

/// `fmi2DoStep`: advance from `t` (must be the current communication point, within a
/// relative 1e-9) by `h` > 0. A model failure returns fmi2Discard with fmi2Terminated = true
/// and fmi2LastSuccessfulTime = `t`.
pub unsafe fn do_step<M: Fmi2Model>(
    c: Fmi2Component,
    t: f64,
    h: f64,
    _no_set_prior: Fmi2Boolean,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2DoStep", S::StepComplete.bit(), |inst| {
        if !(h.is_finite() && h > 0.0) {
            return Err(fail(format!(
                "communicationStepSize = {h} must be finite and > 0"
            )));
        }
        let tol = 1e-9 * inst.time.abs().max(1.0);
        if !(t.is_finite() && (t - inst.time).abs() <= tol) {
            return Err(fail(format!(
                "currentCommunicationPoint = {t} but the FMU is at t = {}: steps must follow each other (use the FMU state to go back)",
                inst.time
            )));
        }
        if let Some(stop) = inst.stop_time {
            if t + h > stop + 1e-9 * stop.abs().max(1.0) {
                return Err(fail(format!(
                    "a step to t = {} goes past stopTime = {stop} declared in fmi2SetupExperiment",
                    t + h
                )));
            }
        }
        let model = inst
            .model
            .as_mut()
            .expect("built at fmi2ExitInitializationMode");
        match model.do_step(&mut inst.values, t - inst.start_time, h, &inst.log) {
            Ok(()) => {
                inst.time = t + h;
                inst.last_successful_time = inst.time;
                Ok(Fmi2Status::Ok)
            }
            Err(reason) => {
                inst.state = S::StepFailed;
                inst.terminated = true;
                inst.last_successful_time = t;
                Err(Failure {
                    status: Fmi2Status::Discard,
                    message: format!(
                        "the step from t = {t} failed and the simulation is terminated (fmi2Terminated = true, last successful time {t}): {reason}"
                    ),
                })
            }
        }
    })
}

/// `fmi2CancelStep`: steps are synchronous, there is nothing to cancel.
pub unsafe fn cancel_step<M: Fmi2Model>(c: Fmi2Component) -> Fmi2Status {
    with_instance::<M>(c, "fmi2CancelStep (steps are synchronous)", NONE, |_| {
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2GetStatus`: only `fmi2DoStepStatus`, which is never pending.
pub unsafe fn get_status<M: Fmi2Model>(
    c: Fmi2Component,
    kind: Fmi2StatusKind,
    value: *mut Fmi2Status,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2GetStatus", STATUS, |_| {
        let v = unsafe { slice_mut(value, 1, "value") }?;
        if kind == FMI2_DO_STEP_STATUS {
            v[0] = Fmi2Status::Ok;
            Ok(Fmi2Status::Ok)
        } else {
            Ok(Fmi2Status::Discard)
        }
    })
}

/// `fmi2GetRealStatus`: `fmi2LastSuccessfulTime`.
pub unsafe fn get_real_status<M: Fmi2Model>(
    c: Fmi2Component,
    kind: Fmi2StatusKind,
    value: *mut Fmi2Real,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2GetRealStatus", STATUS, |inst| {
        let v = unsafe { slice_mut(value, 1, "value") }?;
        if kind == FMI2_LAST_SUCCESSFUL_TIME {
            v[0] = inst.last_successful_time;
            Ok(Fmi2Status::Ok)
        } else {
            Ok(Fmi2Status::Discard)
        }
    })
}

/// `fmi2GetIntegerStatus`: no integer status kinds.
pub unsafe fn get_integer_status<M: Fmi2Model>(
    c: Fmi2Component,
    _kind: Fmi2StatusKind,
    _value: *mut Fmi2Integer,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2GetIntegerStatus", STATUS, |_| {
        Ok(Fmi2Status::Discard)
    })
}

/// `fmi2GetBooleanStatus`: `fmi2Terminated`.
pub unsafe fn get_boolean_status<M: Fmi2Model>(
    c: Fmi2Component,
    kind: Fmi2StatusKind,
    value: *mut Fmi2Boolean,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2GetBooleanStatus", STATUS, |inst| {
        let v = unsafe { slice_mut(value, 1, "value") }?;
        if kind == FMI2_TERMINATED {
            v[0] = inst.terminated as Fmi2Boolean;
            Ok(Fmi2Status::Ok)
        } else {
            Ok(Fmi2Status::Discard)
        }
    })
}

/// `fmi2GetStringStatus`: no pending steps, nothing to report.
pub unsafe fn get_string_status<M: Fmi2Model>(
    c: Fmi2Component,
    _kind: Fmi2StatusKind,
    _value: *mut Fmi2String,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2GetStringStatus", STATUS, |_| {
        Ok(Fmi2Status::Discard)
    })
}

fn saved_of<M: Fmi2Model>(inst: &Instance<M>) -> SavedState<M> {
    SavedState {
        state: inst.state,
        values: inst.values.clone(),
        time: inst.time,
        start_time: inst.start_time,
        stop_time: inst.stop_time,
        last_successful_time: inst.last_successful_time,
        terminated: inst.terminated,
        model: inst.model.as_ref().map(|m| m.save()),
    }
}

unsafe fn state_box<'a, M: Fmi2Model>(s: Fmi2FmuState) -> Result<&'a mut StateBox<M>, Failure> {
    if s.is_null() {
        return Err(fail("the FMU state is NULL"));
    }
    let b = s as *mut StateBox<M>;
    // SAFETY: a non-NULL state from fmi2GetFMUstate/fmi2DeSerializeFMUstate (tag checked).
    if unsafe { (*b).tag } != STATE_TAG {
        return Err(fail("not an FMU state of this FMU (or one already freed)"));
    }
    Ok(unsafe { &mut *b })
}

/// `fmi2GetFMUstate`: a copy of the whole instance state (reusing `*state` if given).
pub unsafe fn get_fmu_state<M: Fmi2Model>(
    c: Fmi2Component,
    state: *mut Fmi2FmuState,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2GetFMUstate", ALL, |inst| {
        if state.is_null() {
            return Err(fail("the FMUstate pointer is NULL"));
        }
        let saved = saved_of(inst);
        // SAFETY: the host's pointer to its state slot.
        let slot = unsafe { &mut *state };
        if slot.is_null() {
            let b = Box::new(StateBox::<M> {
                tag: STATE_TAG,
                saved,
            });
            *slot = Box::into_raw(b) as Fmi2FmuState;
        } else {
            unsafe { state_box::<M>(*slot) }?.saved = saved;
        }
        Ok(Fmi2Status::Ok)
    })
}

fn restore_into<M: Fmi2Model>(
    inst: &mut Instance<M>,
    saved: &SavedState<M>,
) -> Result<(), Failure> {
    let mut values = saved.values.clone();
    if !values.attach(M::info()) {
        return Err(fail(
            "the FMU state's variable table does not match this FMU",
        ));
    }
    let model = match (&saved.model, inst.model.take()) {
        (None, _) => None,
        (Some(ms), Some(mut m)) => match m.restore(ms, &values) {
            Ok(()) => Some(m),
            Err(_) => Some(M::from_state(ms, &values, &inst.log).map_err(fail)?),
        },
        (Some(ms), None) => Some(M::from_state(ms, &values, &inst.log).map_err(fail)?),
    };
    inst.model = model;
    inst.values = values;
    inst.state = saved.state;
    inst.time = saved.time;
    inst.start_time = saved.start_time;
    inst.stop_time = saved.stop_time;
    inst.last_successful_time = saved.last_successful_time;
    inst.terminated = saved.terminated;
    Ok(())
}

/// `fmi2SetFMUstate`.
pub unsafe fn set_fmu_state<M: Fmi2Model>(c: Fmi2Component, state: Fmi2FmuState) -> Fmi2Status {
    with_instance::<M>(c, "fmi2SetFMUstate", ALL, |inst| {
        let b = unsafe { state_box::<M>(state) }?;
        restore_into(inst, &b.saved)?;
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2FreeFMUstate` (sets `*state` to NULL).
pub unsafe fn free_fmu_state<M: Fmi2Model>(
    c: Fmi2Component,
    state: *mut Fmi2FmuState,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2FreeFMUstate", ALL, |_| {
        if state.is_null() {
            return Ok(Fmi2Status::Ok);
        }
        let slot = unsafe { &mut *state };
        if slot.is_null() {
            return Ok(Fmi2Status::Ok);
        }
        let b = unsafe { state_box::<M>(*slot) }?;
        b.tag = 0;
        drop(unsafe { Box::from_raw(b as *mut StateBox<M>) });
        *slot = std::ptr::null_mut();
        Ok(Fmi2Status::Ok)
    })
}

fn serialize_saved<M: Fmi2Model>(saved: &SavedState<M>) -> Result<Vec<u8>, Failure> {
    let payload = postcard::to_stdvec(saved)
        .map_err(|e| fail(format!("could not serialize the FMU state: {e}")))?;
    Ok(frame(M::info().guid, &payload))
}

/// `fmi2SerializedFMUstateSize`.
pub unsafe fn serialized_fmu_state_size<M: Fmi2Model>(
    c: Fmi2Component,
    state: Fmi2FmuState,
    size: *mut usize,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2SerializedFMUstateSize", ALL, |_| {
        let b = unsafe { state_box::<M>(state) }?;
        let out = unsafe { slice_mut(size, 1, "size") }?;
        out[0] = serialize_saved(&b.saved)?.len();
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2SerializeFMUstate` into the host's buffer of `size` bytes.
pub unsafe fn serialize_fmu_state<M: Fmi2Model>(
    c: Fmi2Component,
    state: Fmi2FmuState,
    bytes: *mut Fmi2Byte,
    size: usize,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2SerializeFMUstate", ALL, |_| {
        let b = unsafe { state_box::<M>(state) }?;
        let data = serialize_saved(&b.saved)?;
        if data.len() != size {
            return Err(fail(format!(
                "buffer of {size} bytes given, the state needs {} (ask fmi2SerializedFMUstateSize)",
                data.len()
            )));
        }
        let out = unsafe { slice_mut(bytes as *mut u8, size, "serializedState") }?;
        out.copy_from_slice(&data);
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2DeSerializeFMUstate`: checks magic, version, GUID, length and checksum.
pub unsafe fn deserialize_fmu_state<M: Fmi2Model>(
    c: Fmi2Component,
    bytes: *const Fmi2Byte,
    size: usize,
    state: *mut Fmi2FmuState,
) -> Fmi2Status {
    with_instance::<M>(c, "fmi2DeSerializeFMUstate", ALL, |_| {
        if state.is_null() {
            return Err(fail("the FMUstate pointer is NULL"));
        }
        let data = unsafe { slice(bytes as *const u8, size, "serializedState") }?;
        let payload = unframe(M::info().guid, data).map_err(fail)?;
        let mut saved: SavedState<M> = postcard::from_bytes(payload)
            .map_err(|e| fail(format!("serialized FMU state unreadable: {e}")))?;
        if !saved.values.attach(M::info()) {
            return Err(fail(
                "the FMU state's variable table does not match this FMU",
            ));
        }
        let slot = unsafe { &mut *state };
        if !slot.is_null() {
            if let Ok(b) = unsafe { state_box::<M>(*slot) } {
                b.saved = saved;
                return Ok(Fmi2Status::Ok);
            }
        }
        *slot = Box::into_raw(Box::new(StateBox::<M> {
            tag: STATE_TAG,
            saved,
        })) as Fmi2FmuState;
        Ok(Fmi2Status::Ok)
    })
}

/// `fmi2GetDirectionalDerivative`: not provided (providesDirectionalDerivative = false).
pub unsafe fn get_directional_derivative<M: Fmi2Model>(c: Fmi2Component) -> Fmi2Status {
    with_instance::<M>(
        c,
        "fmi2GetDirectionalDerivative (not provided: providesDirectionalDerivative = false)",
        NONE,
        |_| Ok(Fmi2Status::Ok),
    )
}

/// `fmi2SetRealInputDerivatives`: not supported (canInterpolateInputs = false).
pub unsafe fn set_real_input_derivatives<M: Fmi2Model>(c: Fmi2Component) -> Fmi2Status {
    with_instance::<M>(
        c,
        "fmi2SetRealInputDerivatives (not supported: canInterpolateInputs = false)",
        NONE,
        |_| Ok(Fmi2Status::Ok),
    )
}

/// `fmi2GetRealOutputDerivatives`: not supported (maxOutputDerivativeOrder = 0).
pub unsafe fn get_real_output_derivatives<M: Fmi2Model>(c: Fmi2Component) -> Fmi2Status {
    with_instance::<M>(
        c,
        "fmi2GetRealOutputDerivatives (not supported: maxOutputDerivativeOrder = 0)",
        NONE,
        |_| Ok(Fmi2Status::Ok),
    )
}

/// Export the 34 FMI 2.0 co-simulation functions for the model type `$m` (call once, at the
/// root of a cdylib).
#[macro_export]
macro_rules! export_fmi2 {
    ($m:ty) => {
        mod __fmi2_exports {
            #![allow(non_snake_case, clippy::missing_safety_doc)]
            use super::*;
            use std::ffi::{c_char, c_int, c_void};
            use $crate::abi;
            use $crate::types::*;
            type M = $m;

            #[no_mangle]
            pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
                abi::get_types_platform()
            }
            #[no_mangle]
            pub extern "C" fn fmi2GetVersion() -> *const c_char {
                abi::get_version()
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetDebugLogging(
                c: Fmi2Component,
                on: Fmi2Boolean,
                n: usize,
                cats: *const Fmi2String,
            ) -> Fmi2Status {
                abi::set_debug_logging::<M>(c, on, n, cats)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Instantiate(
                name: Fmi2String,
                ty: c_int,
                guid: Fmi2String,
                res: Fmi2String,
                f: *const Fmi2CallbackFunctions,
                visible: Fmi2Boolean,
                logging: Fmi2Boolean,
            ) -> Fmi2Component {
                abi::instantiate::<M>(name, ty, guid, res, f, visible, logging)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2FreeInstance(c: Fmi2Component) {
                abi::free_instance::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetupExperiment(
                c: Fmi2Component,
                tol_def: Fmi2Boolean,
                tol: f64,
                start: f64,
                stop_def: Fmi2Boolean,
                stop: f64,
            ) -> Fmi2Status {
                abi::setup_experiment::<M>(c, tol_def, tol, start, stop_def, stop)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2EnterInitializationMode(c: Fmi2Component) -> Fmi2Status {
                abi::enter_initialization_mode::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Fmi2Component) -> Fmi2Status {
                abi::exit_initialization_mode::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Terminate(c: Fmi2Component) -> Fmi2Status {
                abi::terminate::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Reset(c: Fmi2Component) -> Fmi2Status {
                abi::reset::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetReal(
                c: Fmi2Component,
                vr: *const Fmi2ValueReference,
                n: usize,
                v: *mut Fmi2Real,
            ) -> Fmi2Status {
                abi::get_real::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetInteger(
                c: Fmi2Component,
                vr: *const Fmi2ValueReference,
                n: usize,
                v: *mut Fmi2Integer,
            ) -> Fmi2Status {
                abi::get_integer::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetBoolean(
                c: Fmi2Component,
                vr: *const Fmi2ValueReference,
                n: usize,
                v: *mut Fmi2Boolean,
            ) -> Fmi2Status {
                abi::get_boolean::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetString(
                c: Fmi2Component,
                vr: *const Fmi2ValueReference,
                n: usize,
                v: *mut Fmi2String,
            ) -> Fmi2Status {
                abi::get_string::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetReal(
                c: Fmi2Component,
                vr: *const Fmi2ValueReference,
                n: usize,
                v: *const Fmi2Real,
            ) -> Fmi2Status {
                abi::set_real::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetInteger(
                c: Fmi2Component,
                vr: *const Fmi2ValueReference,
                n: usize,
                v: *const Fmi2Integer,
            ) -> Fmi2Status {
                abi::set_integer::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetBoolean(
                c: Fmi2Component,
                vr: *const Fmi2ValueReference,
                n: usize,
                v: *const Fmi2Boolean,
            ) -> Fmi2Status {
                abi::set_boolean::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetString(
                c: Fmi2Component,
                vr: *const Fmi2ValueReference,
                n: usize,
                v: *const Fmi2String,
            ) -> Fmi2Status {
                abi::set_string::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetFMUstate(
                c: Fmi2Component,
                s: *mut Fmi2FmuState,
            ) -> Fmi2Status {
                abi::get_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetFMUstate(
                c: Fmi2Component,
                s: Fmi2FmuState,
            ) -> Fmi2Status {
                abi::set_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2FreeFMUstate(
                c: Fmi2Component,
                s: *mut Fmi2FmuState,
            ) -> Fmi2Status {
                abi::free_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
                c: Fmi2Component,
                s: Fmi2FmuState,
                size: *mut usize,
            ) -> Fmi2Status {
                abi::serialized_fmu_state_size::<M>(c, s, size)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SerializeFMUstate(
                c: Fmi2Component,
                s: Fmi2FmuState,
                bytes: *mut Fmi2Byte,
                size: usize,
            ) -> Fmi2Status {
                abi::serialize_fmu_state::<M>(c, s, bytes, size)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
                c: Fmi2Component,
                bytes: *const Fmi2Byte,
                size: usize,
                s: *mut Fmi2FmuState,
            ) -> Fmi2Status {
                abi::deserialize_fmu_state::<M>(c, bytes, size, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
                c: Fmi2Component,
                _unknown: *const Fmi2ValueReference,
                _n_unknown: usize,
                _known: *const Fmi2ValueReference,
                _n_known: usize,
                _dv_known: *const Fmi2Real,
                _dv_unknown: *mut Fmi2Real,
            ) -> Fmi2Status {
                abi::get_directional_derivative::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
                c: Fmi2Component,
                _vr: *const Fmi2ValueReference,
                _n: usize,
                _order: *const Fmi2Integer,
                _v: *const Fmi2Real,
            ) -> Fmi2Status {
                abi::set_real_input_derivatives::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
                c: Fmi2Component,
                _vr: *const Fmi2ValueReference,
                _n: usize,
                _order: *const Fmi2Integer,
                _v: *mut Fmi2Real,
            ) -> Fmi2Status {
                abi::get_real_output_derivatives::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2DoStep(
                c: Fmi2Component,
                t: f64,
                h: f64,
                no_prior: Fmi2Boolean,
            ) -> Fmi2Status {
                abi::do_step::<M>(c, t, h, no_prior)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2CancelStep(c: Fmi2Component) -> Fmi2Status {
                abi::cancel_step::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetStatus(
                c: Fmi2Component,
                k: Fmi2StatusKind,
                v: *mut Fmi2Status,
            ) -> Fmi2Status {
                abi::get_status::<M>(c, k, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetRealStatus(
                c: Fmi2Component,
                k: Fmi2StatusKind,
                v: *mut Fmi2Real,
            ) -> Fmi2Status {
                abi::get_real_status::<M>(c, k, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetIntegerStatus(
                c: Fmi2Component,
                k: Fmi2StatusKind,
                v: *mut Fmi2Integer,
            ) -> Fmi2Status {
                abi::get_integer_status::<M>(c, k, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetBooleanStatus(
                c: Fmi2Component,
                k: Fmi2StatusKind,
                v: *mut Fmi2Boolean,
            ) -> Fmi2Status {
                abi::get_boolean_status::<M>(c, k, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetStringStatus(
                c: Fmi2Component,
                k: Fmi2StatusKind,
                v: *mut Fmi2String,
            ) -> Fmi2Status {
                abi::get_string_status::<M>(c, k, v)
            }
            // Keep the unused-import lint quiet for models that use none of these.
            #[allow(dead_code)]
            fn _types(_: *mut c_void) {}
        }
    };
}
