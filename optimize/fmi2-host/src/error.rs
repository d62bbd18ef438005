//! Typed errors of the host. Every message says what was wrong and, where there is one,
//! what to do about it.

use std::path::PathBuf;

use crate::Status;

/// Everything that can go wrong while opening or driving an FMU.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done ("cannot open FMU", …).
        action: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The .fmu file is not a readable zip archive.
    #[error("{path} is not a readable FMU (zip archive): {source}; check the file was packaged completely")]
    Zip {
        /// The .fmu file.
        path: PathBuf,
        /// The zip error.
        source: zip::result::ZipError,
    },
    /// modelDescription.xml is missing at the root of the FMU.
    #[error("{path} has no modelDescription.xml at its root; it is not an FMU")]
    MissingModelDescription {
        /// The FMU (file or unpacked directory).
        path: PathBuf,
    },
    /// modelDescription.xml could not be parsed or lacks a required attribute.
    #[error("modelDescription.xml of {path}: {message}")]
    ModelDescription {
        /// The FMU.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The FMU is not FMI 2.0.
    #[error("the FMU declares fmiVersion=\"{found}\"; this host supports FMI 2.0 only (fmiVersion=\"2.0\")")]
    FmiVersion {
        /// The fmiVersion attribute found.
        found: String,
    },
    /// The FMU has no `<CoSimulation>` element.
    #[error("the FMU does not support co-simulation (no <CoSimulation> element in modelDescription.xml); this host runs co-simulation FMUs only")]
    NotCoSimulation,
    /// The binary for this platform is not in the FMU.
    #[error("the FMU has no binary for this platform: {path} is missing (modelIdentifier \"{model_identifier}\"); rebuild the FMU for linux64")]
    MissingBinary {
        /// The expected path of the shared library.
        path: PathBuf,
        /// The modelIdentifier of `<CoSimulation>`.
        model_identifier: String,
    },
    /// The shared library could not be loaded.
    #[error("cannot load the FMU library {path}: {source}")]
    LoadLibrary {
        /// The shared library.
        path: PathBuf,
        /// The loader's error.
        source: libloading::Error,
    },
    /// A required FMI function is not exported by the library.
    #[error("the FMU library {path} does not export `{symbol}` ({source}); an FMI 2.0 co-simulation FMU must export all 34 functions")]
    MissingSymbol {
        /// The missing function's name.
        symbol: &'static str,
        /// The shared library.
        path: PathBuf,
        /// The loader's error.
        source: libloading::Error,
    },
    /// The FMU's GUID is not the expected one.
    #[error("wrong GUID: expected {expected}, the FMU has {found}; this is a different build of the model than the one expected")]
    WrongGuid {
        /// The GUID the caller expected.
        expected: String,
        /// The GUID in modelDescription.xml.
        found: String,
    },
    /// No variable of that name.
    #[error("the FMU has no variable named \"{name}\"{}", suggestions_text(.suggestions))]
    MissingVariable {
        /// The requested name.
        name: String,
        /// Names of the FMU's variables that are close to it.
        suggestions: Vec<String>,
    },
    /// A variable exists but has another type than the call needs.
    #[error("variable \"{name}\" is of type {found}, not {expected}; use the {found} accessor")]
    TypeMismatch {
        /// The variable.
        name: String,
        /// The type the call needs.
        expected: &'static str,
        /// The variable's declared type.
        found: &'static str,
    },
    /// A string passed to the FMU contains a NUL byte.
    #[error("{what} contains a NUL byte, which cannot be passed to C")]
    InteriorNul {
        /// What the string was.
        what: &'static str,
    },
    /// fmi2Instantiate returned NULL.
    #[error("fmi2Instantiate(\"{instance}\") returned NULL (GUID {guid}){}", log_text(.log))]
    InstantiateFailed {
        /// The instance name.
        instance: String,
        /// The GUID passed.
        guid: String,
        /// The FMU's last log messages.
        log: Vec<String>,
    },
    /// A call returned fmi2Error, fmi2Fatal or fmi2Pending.
    #[error("{call} on instance \"{instance}\" returned {status}{}", log_text(.log))]
    CallFailed {
        /// The FMI function.
        call: &'static str,
        /// The instance name.
        instance: String,
        /// The status returned.
        status: Status,
        /// The FMU's last log messages.
        log: Vec<String>,
    },
    /// A call returned fmi2Discard.
    #[error("{call} on instance \"{instance}\" returned fmi2Discard{}", log_text(.log))]
    Discard {
        /// The FMI function.
        call: &'static str,
        /// The instance name.
        instance: String,
        /// The FMU's last log messages.
        log: Vec<String>,
    },
    /// The FMU does not declare a capability that the call needs.
    #[error("the FMU does not declare {capability}=\"true\" in modelDescription.xml, so {call} cannot be used")]
    Unsupported {
        /// The capability attribute.
        capability: &'static str,
        /// The call that needs it.
        call: &'static str,
    },
    /// An FMU state handle was passed to an instance that did not create it (or was freed).
    #[error("this FMU state belongs to another instance or was already freed")]
    ForeignState,
}

fn suggestions_text(s: &[String]) -> String {
    if s.is_empty() {
        "; see modelDescription.xml for the variable names".to_string()
    } else {
        format!("; close names: {}", s.join(", "))
    }
}

fn log_text(log: &[String]) -> String {
    if log.is_empty() {
        "; the FMU logged nothing (instantiate with logging on for details)".to_string()
    } else {
        format!("; the FMU's last messages:\n  {}", log.join("\n  "))
    }
}
