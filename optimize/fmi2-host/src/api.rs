//! The raw FMI 2.0 C interface: the types of `fmi2TypesPlatform.h`, the callback struct of
//! `fmi2FunctionTypes.h`, and [`Fmi2Api`], a table of all 34 common + co-simulation
//! functions resolved from a loaded shared library.
//!
//! Everything here is `unsafe` to call and checks nothing: it is the layer that the safe
//! wrapper ([`crate::Instance`]) is built on, and that C ABI tests use to make illegal call
//! sequences on purpose. Status and enum arguments are plain `c_int`, so a test can pass an
//! out-of-range value and an FMU returning garbage cannot cause undefined behaviour here.
#![allow(non_camel_case_types, non_snake_case, non_upper_case_globals)]

use std::ffi::{c_char, c_int, c_uint, c_void};
use std::path::{Path, PathBuf};

use crate::error::Error;

/// `fmi2Component`: the FMU's opaque instance pointer.
pub type fmi2Component = *mut c_void;
/// `fmi2ComponentEnvironment`: the host's opaque pointer, handed back to the logger.
pub type fmi2ComponentEnvironment = *mut c_void;
/// `fmi2FMUstate`: an opaque FMU state snapshot.
pub type fmi2FMUstate = *mut c_void;
/// `fmi2ValueReference` (`unsigned int`).
pub type fmi2ValueReference = c_uint;
/// `fmi2Real` (`double`).
pub type fmi2Real = f64;
/// `fmi2Integer` (`int`).
pub type fmi2Integer = c_int;
/// `fmi2Boolean` (`int`): [`fmi2True`] or [`fmi2False`].
pub type fmi2Boolean = c_int;
/// `fmi2Char` (`char`).
pub type fmi2Char = c_char;
/// `fmi2String` (`const char*`).
pub type fmi2String = *const c_char;
/// `fmi2Byte` (`char`).
pub type fmi2Byte = c_char;

/// `fmi2True`.
pub const fmi2True: fmi2Boolean = 1;
/// `fmi2False`.
pub const fmi2False: fmi2Boolean = 0;

/// `fmi2Status` as the C enum's integer (see the `fmi2OK` … `fmi2Pending` constants).
pub type fmi2Status = c_int;
/// `fmi2OK`.
pub const fmi2OK: fmi2Status = 0;
/// `fmi2Warning`.
pub const fmi2Warning: fmi2Status = 1;
/// `fmi2Discard`.
pub const fmi2Discard: fmi2Status = 2;
/// `fmi2Error`.
pub const fmi2Error: fmi2Status = 3;
/// `fmi2Fatal`.
pub const fmi2Fatal: fmi2Status = 4;
/// `fmi2Pending`.
pub const fmi2Pending: fmi2Status = 5;

/// `fmi2Type` as the C enum's integer.
pub type fmi2Type = c_int;
/// `fmi2ModelExchange`.
pub const fmi2ModelExchange: fmi2Type = 0;
/// `fmi2CoSimulation`.
pub const fmi2CoSimulation: fmi2Type = 1;

/// `fmi2StatusKind` as the C enum's integer.
pub type fmi2StatusKind = c_int;
/// `fmi2DoStepStatus`.
pub const fmi2DoStepStatus: fmi2StatusKind = 0;
/// `fmi2PendingStatus`.
pub const fmi2PendingStatus: fmi2StatusKind = 1;
/// `fmi2LastSuccessfulTime`.
pub const fmi2LastSuccessfulTime: fmi2StatusKind = 2;
/// `fmi2Terminated`.
pub const fmi2Terminated: fmi2StatusKind = 3;

/// `fmi2CallbackLogger`: `void (*)(fmi2ComponentEnvironment, fmi2String instanceName,
/// fmi2Status, fmi2String category, fmi2String message, ...)`, printf-style variadic.
///
/// Rust cannot define such a function on stable; [`host_logger`] is one written in C.
pub type fmi2CallbackLogger = unsafe extern "C" fn(
    fmi2ComponentEnvironment,
    fmi2String,
    fmi2Status,
    fmi2String,
    fmi2String,
    ...
);
/// `fmi2CallbackAllocateMemory`: `void* (*)(size_t nobj, size_t size)` (calloc semantics).
pub type fmi2CallbackAllocateMemory = unsafe extern "C" fn(usize, usize) -> *mut c_void;
/// `fmi2CallbackFreeMemory`: `void (*)(void* obj)`.
pub type fmi2CallbackFreeMemory = unsafe extern "C" fn(*mut c_void);
/// `fmi2StepFinished`: `void (*)(fmi2ComponentEnvironment, fmi2Status)`.
pub type fmi2StepFinished = unsafe extern "C" fn(fmi2ComponentEnvironment, fmi2Status);

/// `fmi2CallbackFunctions`, passed by pointer to `fmi2Instantiate`. Every member may be
/// NULL (`None`) as far as the C type goes; FMI requires `logger`, `allocateMemory` and
/// `freeMemory` to be set.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct fmi2CallbackFunctions {
    /// Printf-style logger.
    pub logger: Option<fmi2CallbackLogger>,
    /// calloc-like allocator.
    pub allocateMemory: Option<fmi2CallbackAllocateMemory>,
    /// free-like deallocator.
    pub freeMemory: Option<fmi2CallbackFreeMemory>,
    /// Asynchronous DoStep completion (unused by this host: NULL).
    pub stepFinished: Option<fmi2StepFinished>,
    /// Passed back as the first argument of `logger` and `stepFinished`.
    pub componentEnvironment: fmi2ComponentEnvironment,
}

extern "C" {
    /// The host's variadic logger, written in C (`src/logger.c`): formats the message with
    /// `vsnprintf` and forwards it to the sink stored at the start of the
    /// `componentEnvironment` (or prints it to stderr when the environment is NULL).
    #[link_name = "fmi2_host_logger"]
    pub fn host_logger(
        env: fmi2ComponentEnvironment,
        instance_name: fmi2String,
        status: fmi2Status,
        category: fmi2String,
        message: fmi2String,
        ...
    );
    fn calloc(nobj: usize, size: usize) -> *mut c_void;
    fn free(obj: *mut c_void);
}

/// `calloc` from the C library, as an `fmi2CallbackAllocateMemory`.
///
/// # Safety
/// Any sizes are accepted; the result (or NULL) must be freed with [`host_free_memory`].
pub unsafe extern "C" fn host_allocate_memory(nobj: usize, size: usize) -> *mut c_void {
    // SAFETY: calloc accepts any sizes and returns NULL on failure.
    unsafe { calloc(nobj.max(1), size.max(1)) }
}

/// `free` from the C library, as an `fmi2CallbackFreeMemory`.
///
/// # Safety
/// `obj` must be NULL or a pointer from [`host_allocate_memory`] not yet freed.
pub unsafe extern "C" fn host_free_memory(obj: *mut c_void) {
    // SAFETY: the FMU passes back pointers from host_allocate_memory (or NULL).
    unsafe { free(obj) }
}

macro_rules! fmi2_api {
    ($( $(#[$doc:meta])* $name:ident : fn($($arg:ty),*) $(-> $ret:ty)? ;)*) => {
        /// All 34 FMI 2.0 common + co-simulation functions of one loaded shared library,
        /// with the exact C signatures of `fmi2FunctionTypes.h`.
        ///
        /// The fields are public raw function pointers: calling them is `unsafe` and nothing
        /// is checked. The library stays loaded as long as this table lives.
        pub struct Fmi2Api {
            $( $(#[$doc])* pub $name: unsafe extern "C" fn($($arg),*) $(-> $ret)?, )*
            path: PathBuf,
            _library: libloading::Library,
        }

        impl Fmi2Api {
            /// Load the shared library at `path` and resolve every FMI 2.0 function.
            ///
            /// Fails with [`Error::LoadLibrary`] if the library cannot be loaded, and with
            /// [`Error::MissingSymbol`] (naming the first missing function) if it does not
            /// export all 34.
            pub fn load(path: impl AsRef<Path>) -> Result<Self, Error> {
                let path = path.as_ref().to_path_buf();
                // SAFETY: loading a library runs its initialisers; an FMU's are trusted
                // like the rest of its code.
                let library = unsafe { libloading::Library::new(&path) }
                    .map_err(|source| Error::LoadLibrary { path: path.clone(), source })?;
                $(
                    // SAFETY: the symbol is declared with the standard's signature.
                    let $name = unsafe {
                        *library
                            .get::<unsafe extern "C" fn($($arg),*) $(-> $ret)?>(
                                concat!(stringify!($name), "\0").as_bytes(),
                            )
                            .map_err(|source| Error::MissingSymbol {
                                symbol: stringify!($name),
                                path: path.clone(),
                                source,
                            })?
                    };
                )*
                Ok(Self { $($name,)* path, _library: library })
            }
        }

        /// The names of the 34 functions, in the order of the standard's headers.
        pub const FMI2_FUNCTION_NAMES: [&str; 34] = [$(stringify!($name)),*];
    };
}

fmi2_api! {
    /// `const char* fmi2GetTypesPlatform(void)`
    fmi2GetTypesPlatform: fn() -> *const c_char;
    /// `const char* fmi2GetVersion(void)`
    fmi2GetVersion: fn() -> *const c_char;
    /// `fmi2Status fmi2SetDebugLogging(fmi2Component, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[])`
    fmi2SetDebugLogging: fn(fmi2Component, fmi2Boolean, usize, *const fmi2String) -> fmi2Status;
    /// `fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID, fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions, fmi2Boolean visible, fmi2Boolean loggingOn)`
    fmi2Instantiate: fn(fmi2String, fmi2Type, fmi2String, fmi2String, *const fmi2CallbackFunctions, fmi2Boolean, fmi2Boolean) -> fmi2Component;
    /// `void fmi2FreeInstance(fmi2Component)`
    fmi2FreeInstance: fn(fmi2Component);
    /// `fmi2Status fmi2SetupExperiment(fmi2Component, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)`
    fmi2SetupExperiment: fn(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real) -> fmi2Status;
    /// `fmi2Status fmi2EnterInitializationMode(fmi2Component)`
    fmi2EnterInitializationMode: fn(fmi2Component) -> fmi2Status;
    /// `fmi2Status fmi2ExitInitializationMode(fmi2Component)`
    fmi2ExitInitializationMode: fn(fmi2Component) -> fmi2Status;
    /// `fmi2Status fmi2Terminate(fmi2Component)`
    fmi2Terminate: fn(fmi2Component) -> fmi2Status;
    /// `fmi2Status fmi2Reset(fmi2Component)`
    fmi2Reset: fn(fmi2Component) -> fmi2Status;
    /// `fmi2Status fmi2GetReal(fmi2Component, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])`
    fmi2GetReal: fn(fmi2Component, *const fmi2ValueReference, usize, *mut fmi2Real) -> fmi2Status;
    /// `fmi2Status fmi2GetInteger(fmi2Component, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])`
    fmi2GetInteger: fn(fmi2Component, *const fmi2ValueReference, usize, *mut fmi2Integer) -> fmi2Status;
    /// `fmi2Status fmi2GetBoolean(fmi2Component, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])`
    fmi2GetBoolean: fn(fmi2Component, *const fmi2ValueReference, usize, *mut fmi2Boolean) -> fmi2Status;
    /// `fmi2Status fmi2GetString(fmi2Component, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])`
    fmi2GetString: fn(fmi2Component, *const fmi2ValueReference, usize, *mut fmi2String) -> fmi2Status;
    /// `fmi2Status fmi2SetReal(fmi2Component, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])`
    fmi2SetReal: fn(fmi2Component, *const fmi2ValueReference, usize, *const fmi2Real) -> fmi2Status;
    /// `fmi2Status fmi2SetInteger(fmi2Component, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])`
    fmi2SetInteger: fn(fmi2Component, *const fmi2ValueReference, usize, *const fmi2Integer) -> fmi2Status;
    /// `fmi2Status fmi2SetBoolean(fmi2Component, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])`
    fmi2SetBoolean: fn(fmi2Component, *const fmi2ValueReference, usize, *const fmi2Boolean) -> fmi2Status;
    /// `fmi2Status fmi2SetString(fmi2Component, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])`
    fmi2SetString: fn(fmi2Component, *const fmi2ValueReference, usize, *const fmi2String) -> fmi2Status;
    /// `fmi2Status fmi2GetFMUstate(fmi2Component, fmi2FMUstate* FMUstate)`
    fmi2GetFMUstate: fn(fmi2Component, *mut fmi2FMUstate) -> fmi2Status;
    /// `fmi2Status fmi2SetFMUstate(fmi2Component, fmi2FMUstate FMUstate)`
    fmi2SetFMUstate: fn(fmi2Component, fmi2FMUstate) -> fmi2Status;
    /// `fmi2Status fmi2FreeFMUstate(fmi2Component, fmi2FMUstate* FMUstate)`
    fmi2FreeFMUstate: fn(fmi2Component, *mut fmi2FMUstate) -> fmi2Status;
    /// `fmi2Status fmi2SerializedFMUstateSize(fmi2Component, fmi2FMUstate FMUstate, size_t* size)`
    fmi2SerializedFMUstateSize: fn(fmi2Component, fmi2FMUstate, *mut usize) -> fmi2Status;
    /// `fmi2Status fmi2SerializeFMUstate(fmi2Component, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)`
    fmi2SerializeFMUstate: fn(fmi2Component, fmi2FMUstate, *mut fmi2Byte, usize) -> fmi2Status;
    /// `fmi2Status fmi2DeSerializeFMUstate(fmi2Component, const fmi2Byte serializedState[], size_t size, fmi2FMUstate* FMUstate)`
    fmi2DeSerializeFMUstate: fn(fmi2Component, *const fmi2Byte, usize, *mut fmi2FMUstate) -> fmi2Status;
    /// `fmi2Status fmi2GetDirectionalDerivative(fmi2Component, const fmi2ValueReference vUnknown_ref[], size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])`
    fmi2GetDirectionalDerivative: fn(fmi2Component, *const fmi2ValueReference, usize, *const fmi2ValueReference, usize, *const fmi2Real, *mut fmi2Real) -> fmi2Status;
    /// `fmi2Status fmi2SetRealInputDerivatives(fmi2Component, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[], const fmi2Real value[])`
    fmi2SetRealInputDerivatives: fn(fmi2Component, *const fmi2ValueReference, usize, *const fmi2Integer, *const fmi2Real) -> fmi2Status;
    /// `fmi2Status fmi2GetRealOutputDerivatives(fmi2Component, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[], fmi2Real value[])`
    fmi2GetRealOutputDerivatives: fn(fmi2Component, *const fmi2ValueReference, usize, *const fmi2Integer, *mut fmi2Real) -> fmi2Status;
    /// `fmi2Status fmi2DoStep(fmi2Component, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)`
    fmi2DoStep: fn(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean) -> fmi2Status;
    /// `fmi2Status fmi2CancelStep(fmi2Component)`
    fmi2CancelStep: fn(fmi2Component) -> fmi2Status;
    /// `fmi2Status fmi2GetStatus(fmi2Component, const fmi2StatusKind s, fmi2Status* value)`
    fmi2GetStatus: fn(fmi2Component, fmi2StatusKind, *mut fmi2Status) -> fmi2Status;
    /// `fmi2Status fmi2GetRealStatus(fmi2Component, const fmi2StatusKind s, fmi2Real* value)`
    fmi2GetRealStatus: fn(fmi2Component, fmi2StatusKind, *mut fmi2Real) -> fmi2Status;
    /// `fmi2Status fmi2GetIntegerStatus(fmi2Component, const fmi2StatusKind s, fmi2Integer* value)`
    fmi2GetIntegerStatus: fn(fmi2Component, fmi2StatusKind, *mut fmi2Integer) -> fmi2Status;
    /// `fmi2Status fmi2GetBooleanStatus(fmi2Component, const fmi2StatusKind s, fmi2Boolean* value)`
    fmi2GetBooleanStatus: fn(fmi2Component, fmi2StatusKind, *mut fmi2Boolean) -> fmi2Status;
    /// `fmi2Status fmi2GetStringStatus(fmi2Component, const fmi2StatusKind s, fmi2String* value)`
    fmi2GetStringStatus: fn(fmi2Component, fmi2StatusKind, *mut fmi2String) -> fmi2Status;
}

impl Fmi2Api {
    /// The path the library was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `fmi2GetVersion()` as a Rust string ("2.0" for a conforming FMU).
    pub fn version(&self) -> String {
        // SAFETY: takes no arguments; returns a static C string or NULL.
        unsafe { c_str_lossy((self.fmi2GetVersion)()) }
    }

    /// `fmi2GetTypesPlatform()` as a Rust string ("default" for a conforming FMU).
    pub fn types_platform(&self) -> String {
        // SAFETY: as for version().
        unsafe { c_str_lossy((self.fmi2GetTypesPlatform)()) }
    }
}

impl std::fmt::Debug for Fmi2Api {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fmi2Api")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

/// Copy a possibly-NULL C string into a `String` (invalid UTF-8 replaced).
///
/// # Safety
/// `p` must be NULL or point to a NUL-terminated string.
pub unsafe fn c_str_lossy(p: *const c_char) -> String {
    if p.is_null() {
        return String::new();
    }
    // SAFETY: by the caller's contract.
    unsafe { std::ffi::CStr::from_ptr(p) }
        .to_string_lossy()
        .into_owned()
}
