//! A small FMI 2.0 co-simulation host.
//!
//! - [`Fmu::open`] unpacks an `.fmu` (a zip archive) into a temporary directory, parses
//!   `modelDescription.xml` ([`ModelDescription`]: fmiVersion must be "2.0"; GUID,
//!   `<CoSimulation>` capabilities, variables, DefaultExperiment) and loads
//!   `binaries/linux64/<modelIdentifier>.so` once.
//! - [`Fmu::instantiate`] creates an [`Instance`], a safe wrapper over one co-simulation
//!   slave: setup/initialize, get/set by name or value reference, `do_step`, FMU state,
//!   reset, terminate; dropping it calls `fmi2FreeInstance`. Each instance owns its logger
//!   state: the FMU's messages are printed to stderr with the instance name and category,
//!   and kept so callers can read them ([`Instance::log_messages`]); errors carry the last
//!   ones.
//! - [`Fmi2Api`] is the raw table of all 34 FMI 2.0 functions with their exact C
//!   signatures, for tests that make illegal call sequences on purpose;
//!   [`Fmi2Api::load`] loads just a shared library.
//!
//! The variadic `fmi2CallbackLogger` is implemented in C (`src/logger.c`, built by
//! `build.rs` with the `cc` crate), since stable Rust cannot define C-variadic functions;
//! it formats the message with `vsnprintf` and forwards it to a Rust callback.
//!
//! ```no_run
//! # fn main() -> Result<(), fmi2_host::Error> {
//! let fmu = fmi2_host::Fmu::open("target/fmu/capsim_test.fmu")?;
//! let mut inst = fmu.instantiate("run1", false)?;
//! inst.set_real("frequency", 0.01)?;
//! inst.initialize(0.0, Some(10.0))?;
//! let mut t = 0.0;
//! while t < 10.0 {
//!     inst.do_step(t, 0.05)?;
//!     t += 0.05;
//! }
//! println!("r/R = {}", inst.get_real("r_over_R")?);
//! inst.terminate()?;
//! # Ok(()) }
//! ```
#![warn(missing_docs)]

pub mod api;
mod error;
mod fmu;
mod logger;
pub mod model_description;

pub use api::Fmi2Api;
pub use error::Error;
pub use fmu::{file_uri, platform_dir, Fmu, FmuState, Instance, InstanceOptions, StepOutcome};
pub use logger::{HostCallbacks, LogMessage, LOG_CAPACITY};
pub use model_description::{
    Causality, CoSimulation, DefaultExperiment, ModelDescription, ScalarVariable, VarType,
    Variability,
};

/// `fmi2Status` as a Rust enum.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Status {
    /// fmi2OK.
    Ok,
    /// fmi2Warning.
    Warning,
    /// fmi2Discard.
    Discard,
    /// fmi2Error.
    Error,
    /// fmi2Fatal.
    Fatal,
    /// fmi2Pending.
    Pending,
}

impl Status {
    /// From the C enum's integer; `None` when out of range.
    pub fn from_raw(raw: api::fmi2Status) -> Option<Self> {
        Some(match raw {
            api::fmi2OK => Self::Ok,
            api::fmi2Warning => Self::Warning,
            api::fmi2Discard => Self::Discard,
            api::fmi2Error => Self::Error,
            api::fmi2Fatal => Self::Fatal,
            api::fmi2Pending => Self::Pending,
            _ => return None,
        })
    }

    /// The C name ("fmi2OK", …).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Ok => "fmi2OK",
            Self::Warning => "fmi2Warning",
            Self::Discard => "fmi2Discard",
            Self::Error => "fmi2Error",
            Self::Fatal => "fmi2Fatal",
            Self::Pending => "fmi2Pending",
        }
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
