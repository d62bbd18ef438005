//! A generic FMI 2.0 co-simulation export layer.
//!
//! A model implements [`Fmi2Model`] (physics only: build from the variable values, step,
//! save and restore its state) and invokes [`export_fmi2!`] once in its cdylib; this crate
//! supplies the 34 C entry points of FMI 2.0 (common + co-simulation), the state machine,
//! logging through the host's callback, the checks on every argument, the value store,
//! modelDescription.xml ([`vars::model_description`]) and the FMU-state format.
//!
//! Rules it enforces (FMI 2.0.5, chapters 2 and 4; `shared/notes/fmi.md`):
//! - every entry point runs under `catch_unwind`; a panic is logged and becomes fmi2Error,
//!   never an unwind across the C ABI. A silent panic hook is installed once per loaded copy
//!   (the default hook would capture backtraces and look up the thread name).
//! - each function is legal only in some states ([`InstanceState`]); an illegal call is
//!   logged and returns fmi2Error, and the instance enters the error state, where only get,
//!   the FMU-state functions, reset, free and SetDebugLogging are allowed.
//! - the callbacks struct and strings passed to fmi2Instantiate are copied.
//! - no process-global mutable state besides the once-installed panic hook: instances are
//!   independent and may be driven from any thread (one at a time per instance).
//! - a solver failure inside fmi2DoStep returns fmi2Discard with fmi2Terminated = true and
//!   fmi2LastSuccessfulTime set, with the reason logged.
//! - FMU states serialize to a versioned, pointer-free byte string (see [`state`]).
#![warn(missing_docs)]

pub mod abi;
pub mod state;
pub mod types;
pub mod vars;

pub use types::Fmi2Status;
pub use vars::{
    Causality, DefaultExperiment, ModelInfo, Unit, Value, Values, VarType, Variability, Variable,
};

use serde::{de::DeserializeOwned, Serialize};
use std::ffi::{c_void, CString};
use types::{Fmi2CallbackFunctions, Fmi2CallbackLogger};

/// A model exported as a co-simulation FMU.
pub trait Fmi2Model: Sized + Send + 'static {
    /// The model's dynamic state (what an FMU state stores besides the variable values).
    type State: Serialize + DeserializeOwned + Clone + Send + 'static;

    /// The description: variables, units, GUID, default experiment.
    fn info() -> &'static ModelInfo;

    /// Output values before the model is built (initialization mode). Default: the start
    /// values of the table.
    fn initial_outputs(_values: &mut Values) {}

    /// Build the model from the parameter and input values (at fmi2ExitInitializationMode)
    /// and write the outputs. An error names the bad value and what to change.
    fn new(values: &mut Values, log: &Log) -> Result<Self, String>;

    /// Advance from `t` to `t + h` (the model's time unit), reading inputs from `values`
    /// and writing outputs into it.
    fn do_step(&mut self, values: &mut Values, t: f64, h: f64, log: &Log) -> Result<(), String>;

    /// A copy of the dynamic state.
    fn save(&self) -> Self::State;

    /// Restore a saved state into this model (built from the same parameters).
    fn restore(&mut self, state: &Self::State, values: &Values) -> Result<(), String>;

    /// Build the model of a saved state (when the instance has none yet, e.g. after reset).
    fn from_state(state: &Self::State, values: &Values, log: &Log) -> Result<Self, String>;
}

/// States of an instance (FMI 2.0 co-simulation state machine).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum InstanceState {
    /// After fmi2Instantiate or fmi2Reset.
    Instantiated,
    /// Between fmi2EnterInitializationMode and fmi2ExitInitializationMode.
    InitializationMode,
    /// Ready for fmi2DoStep.
    StepComplete,
    /// fmi2DoStep returned fmi2Discard (the model failed); terminated.
    StepFailed,
    /// After fmi2Terminate.
    Terminated,
    /// After fmi2Error.
    Error,
}

impl InstanceState {
    /// Bit of this state in a legality mask.
    pub const fn bit(self) -> u32 {
        1 << self as u32
    }
}

/// The host's logger and what is enabled, copied at instantiation.
pub struct Log {
    logger: Option<Fmi2CallbackLogger>,
    env: *mut c_void,
    name: CString,
    /// Logging on (fmi2Instantiate's loggingOn, or fmi2SetDebugLogging).
    pub on: bool,
    /// Enabled categories (indices into the model's log categories).
    pub enabled: Vec<bool>,
    categories: &'static [(&'static str, &'static str)],
}

// SAFETY: the environment pointer is the host's and only passed back to its logger; FMI lets
// an instance be driven from any thread, one call at a time.
unsafe impl Send for Log {}

impl Log {
    fn new(
        functions: Option<&Fmi2CallbackFunctions>,
        name: &str,
        on: bool,
        categories: &'static [(&'static str, &'static str)],
    ) -> Self {
        Self {
            logger: functions.and_then(|f| f.logger),
            env: functions.map_or(std::ptr::null_mut(), |f| f.component_environment),
            name: c_string(name),
            on,
            enabled: vec![true; categories.len()],
            categories,
        }
    }

    /// Send a message. Statuses Discard and worse always go out (the host must learn why);
    /// others only with logging on and `category` enabled. The text is passed pre-formatted
    /// with `%` doubled (the logger is printf-style) and without a trailing newline.
    pub fn message(&self, status: Fmi2Status, category: &str, text: &str) {
        let Some(logger) = self.logger else { return };
        if status < Fmi2Status::Discard {
            let enabled = self
                .categories
                .iter()
                .position(|(c, _)| *c == category)
                .is_none_or(|i| self.enabled[i]);
            if !(self.on && enabled) {
                return;
            }
        }
        let text = text.trim_end_matches('\n').replace('%', "%%");
        let (cat, msg) = (c_string(category), c_string(&text));
        // SAFETY: a logger given by the host, called with NUL-terminated strings that live
        // for the call.
        unsafe {
            logger(
                self.env,
                self.name.as_ptr(),
                status,
                cat.as_ptr(),
                msg.as_ptr(),
            )
        };
    }

    /// An informational message (category `logInfo`).
    pub fn info(&self, text: &str) {
        self.message(Fmi2Status::Ok, "logInfo", text);
    }

    /// A warning (category `logStatusWarning`).
    pub fn warning(&self, text: &str) {
        self.message(Fmi2Status::Warning, "logStatusWarning", text);
    }

    /// An error (category `logStatusError`; always sent).
    pub fn error(&self, text: &str) {
        self.message(Fmi2Status::Error, "logStatusError", text);
    }
}

/// A C string of `s`, interior NULs replaced.
fn c_string(s: &str) -> CString {
    CString::new(s.replace('\0', "\u{FFFD}")).unwrap_or_default()
}

/// Log categories every model of this layer declares (pass them in [`ModelInfo`]).
pub const STANDARD_LOG_CATEGORIES: [(&str, &str); 5] = [
    ("logInfo", "Setup choices and progress"),
    ("logStatusWarning", "Messages with status fmi2Warning"),
    (
        "logStatusDiscard",
        "Messages with status fmi2Discard (a failed step)",
    ),
    (
        "logStatusError",
        "Messages with status fmi2Error (an illegal call or bad value)",
    ),
    ("logAll", "Every message"),
];

/// The reason an instance fails a call: logged, then the status returned.
pub(crate) struct Failure {
    pub status: Fmi2Status,
    pub message: String,
}

pub(crate) fn fail(message: impl Into<String>) -> Failure {
    Failure {
        status: Fmi2Status::Error,
        message: message.into(),
    }
}

/// One instance of a model.
pub struct Instance<M: Fmi2Model> {
    pub(crate) tag: u64,
    pub(crate) log: Log,
    pub(crate) state: InstanceState,
    pub(crate) values: Values,
    pub(crate) model: Option<M>,
    /// Communication point reached (host time).
    pub(crate) time: f64,
    pub(crate) start_time: f64,
    pub(crate) stop_time: Option<f64>,
    pub(crate) last_successful_time: f64,
    pub(crate) terminated: bool,
    /// The resource folder, when the host gave one that is a local path.
    pub resource_dir: Option<std::path::PathBuf>,
}

/// Tag that marks a live instance pointer (a cheap guard against stale or foreign pointers).
pub(crate) const INSTANCE_TAG: u64 = 0x4341_5053_494d_4932;

/// Everything an FMU state holds (see [`state`] for the byte format).
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct SavedState<M: Fmi2Model> {
    /// State machine.
    pub state: InstanceState,
    /// Variable values.
    pub values: Values,
    /// Communication point.
    pub time: f64,
    /// Start time of the experiment.
    pub start_time: f64,
    /// Stop time, if defined.
    pub stop_time: Option<f64>,
    /// Last successful time.
    pub last_successful_time: f64,
    /// Terminated flag.
    pub terminated: bool,
    /// The model's state (absent before initialization).
    pub model: Option<M::State>,
}

/// The heap object behind an `fmi2FMUstate` pointer.
pub(crate) struct StateBox<M: Fmi2Model> {
    pub tag: u64,
    pub saved: SavedState<M>,
}

pub(crate) const STATE_TAG: u64 = 0x4341_5053_4d53_5441;

/// Parse a resourceLocation URI into a local path: `file:/p`, `file:///p`, `file:////p`,
/// `file://localhost/p`, with percent-encoding; anything else (or NULL) gives None.
pub fn resource_path(uri: &str) -> Option<std::path::PathBuf> {
    let rest = uri.strip_prefix("file:")?;
    let rest = if let Some(r) = rest.strip_prefix("//localhost/") {
        format!("/{r}")
    } else {
        let trimmed = rest.trim_start_matches('/');
        format!("/{trimmed}")
    };
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    let s = String::from_utf8(out).ok()?;
    Some(std::path::PathBuf::from(s))
}

/// Install, once per loaded copy of the library, a panic hook that prints nothing: the entry
/// point that catches the panic logs it through the host's logger.
pub fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| std::panic::set_hook(Box::new(|_| {})));
}
