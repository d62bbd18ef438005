//! The safe layer: [`Fmu`] (an unpacked FMU with its library loaded once) and
//! [`Instance`] (one co-simulation slave).

use std::collections::HashSet;
use std::ffi::{c_char, CString};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::api::{self, fmi2Boolean, fmi2Component, fmi2FMUstate, fmi2Status, Fmi2Api};
use crate::error::Error;
use crate::logger::{HostCallbacks, LogBuffer, LogMessage};
use crate::model_description::{ModelDescription, ScalarVariable, VarType};
use crate::Status;

/// How many of the FMU's last log messages an error carries.
const LOG_LINES_IN_ERRORS: usize = 8;

struct FmuInner {
    // Field order is drop order: unload the library before deleting its directory.
    api: Fmi2Api,
    md: ModelDescription,
    root: PathBuf,
    resource_uri: String,
    _dir: Option<tempfile::TempDir>,
}

/// An FMU opened for co-simulation: unpacked (into a temporary directory that is removed
/// when the last user is gone), its `modelDescription.xml` parsed and its shared library
/// loaded once. Cheap to clone (shared); `Send + Sync`, so instances can be created from
/// several threads.
#[derive(Clone)]
pub struct Fmu {
    inner: Arc<FmuInner>,
}

impl std::fmt::Debug for Fmu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fmu")
            .field("model", &self.inner.md.model_name)
            .field("guid", &self.inner.md.guid)
            .field("root", &self.inner.root)
            .finish()
    }
}

impl Fmu {
    /// Open an `.fmu` file (a zip archive) or an already unpacked FMU directory.
    ///
    /// Checks fmiVersion = "2.0", the presence of `<CoSimulation>`, and that
    /// `binaries/linux64/<modelIdentifier>.so` exists and exports all 34 functions.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, Error> {
        let path = path.as_ref();
        if path.is_dir() {
            return Self::from_dir(path.to_path_buf(), None, path);
        }
        let file = std::fs::File::open(path).map_err(|source| Error::Io {
            action: "cannot open FMU",
            path: path.to_path_buf(),
            source,
        })?;
        let mut archive = zip::ZipArchive::new(file).map_err(|source| Error::Zip {
            path: path.to_path_buf(),
            source,
        })?;
        let dir = tempfile::Builder::new()
            .prefix("fmi2-host-")
            .tempdir()
            .map_err(|source| Error::Io {
                action: "cannot create a temporary directory to unpack",
                path: std::env::temp_dir(),
                source,
            })?;
        archive.extract(dir.path()).map_err(|source| Error::Zip {
            path: path.to_path_buf(),
            source,
        })?;
        let root = dir.path().to_path_buf();
        Self::from_dir(root, Some(dir), path)
    }

    fn from_dir(
        root: PathBuf,
        dir: Option<tempfile::TempDir>,
        origin: &Path,
    ) -> Result<Self, Error> {
        let md_path = root.join("modelDescription.xml");
        if !md_path.is_file() {
            return Err(Error::MissingModelDescription {
                path: origin.to_path_buf(),
            });
        }
        let xml = std::fs::read_to_string(&md_path).map_err(|source| Error::Io {
            action: "cannot read",
            path: md_path.clone(),
            source,
        })?;
        let md = ModelDescription::parse(&xml, origin)?;
        let id = &md.co_simulation.model_identifier;
        let lib = root
            .join("binaries")
            .join(platform_dir())
            .join(format!("{id}.{}", std::env::consts::DLL_EXTENSION));
        if !lib.is_file() {
            return Err(Error::MissingBinary {
                path: lib,
                model_identifier: id.clone(),
            });
        }
        let api = Fmi2Api::load(&lib)?;
        let resource_uri = file_uri(&root.join("resources"));
        Ok(Self {
            inner: Arc::new(FmuInner {
                api,
                md,
                root,
                resource_uri,
                _dir: dir,
            }),
        })
    }

    /// The parsed `modelDescription.xml`.
    pub fn model_description(&self) -> &ModelDescription {
        &self.inner.md
    }

    /// The raw function table of the loaded library.
    pub fn api(&self) -> &Fmi2Api {
        &self.inner.api
    }

    /// The directory the FMU is unpacked in.
    pub fn root(&self) -> &Path {
        &self.inner.root
    }

    /// The `file://` URI of the FMU's `resources` directory, as passed to fmi2Instantiate.
    pub fn resource_uri(&self) -> &str {
        &self.inner.resource_uri
    }

    /// Fail with [`Error::WrongGuid`] unless the FMU's GUID is `expected`.
    pub fn expect_guid(&self, expected: &str) -> Result<(), Error> {
        if self.inner.md.guid == expected {
            Ok(())
        } else {
            Err(Error::WrongGuid {
                expected: expected.to_string(),
                found: self.inner.md.guid.clone(),
            })
        }
    }

    /// Instantiate a co-simulation slave with the defaults of [`InstanceOptions`] and the
    /// given debug logging switch.
    pub fn instantiate(&self, name: &str, logging_on: bool) -> Result<Instance, Error> {
        self.instantiate_with(
            name,
            &InstanceOptions {
                logging_on,
                ..InstanceOptions::default()
            },
        )
    }

    /// Instantiate a co-simulation slave.
    pub fn instantiate_with(&self, name: &str, opts: &InstanceOptions) -> Result<Instance, Error> {
        let c_name = CString::new(name).map_err(|_| Error::InteriorNul {
            what: "the instance name",
        })?;
        let guid = opts.guid.as_deref().unwrap_or(&self.inner.md.guid);
        let c_guid = CString::new(guid).map_err(|_| Error::InteriorNul { what: "the GUID" })?;
        let c_res =
            CString::new(self.inner.resource_uri.as_str()).map_err(|_| Error::InteriorNul {
                what: "the resource location",
            })?;
        let callbacks = HostCallbacks::new(opts.echo_log);
        // SAFETY: all pointers are valid for the call; callbacks and env outlive the
        // instance (they are freed after fmi2FreeInstance).
        let component = unsafe {
            (self.inner.api.fmi2Instantiate)(
                c_name.as_ptr(),
                api::fmi2CoSimulation,
                c_guid.as_ptr(),
                c_res.as_ptr(),
                callbacks.as_ptr(),
                to_fmi(opts.visible),
                to_fmi(opts.logging_on),
            )
        };
        if component.is_null() {
            return Err(Error::InstantiateFailed {
                instance: name.to_string(),
                guid: guid.to_string(),
                log: callbacks.last(LOG_LINES_IN_ERRORS),
            });
        }
        Ok(Instance {
            fmu: self.clone(),
            component,
            name: name.to_string(),
            log: callbacks.buffer(),
            states: HashSet::new(),
            _callbacks: callbacks,
        })
    }
}

/// Options of [`Fmu::instantiate_with`].
#[derive(Clone, Debug)]
pub struct InstanceOptions {
    /// `loggingOn` passed to fmi2Instantiate (debug logging). Default false.
    pub logging_on: bool,
    /// `visible` passed to fmi2Instantiate. Default false.
    pub visible: bool,
    /// Print every message the FMU logs to stderr as it arrives, as
    /// `[instance] category (status): message`. Default true. Messages are collected
    /// either way ([`Instance::log_messages`]).
    pub echo_log: bool,
    /// Pass this GUID instead of the one in modelDescription.xml (to test an FMU's check).
    pub guid: Option<String>,
}

impl Default for InstanceOptions {
    fn default() -> Self {
        Self {
            logging_on: false,
            visible: false,
            echo_log: true,
            guid: None,
        }
    }
}

/// What [`Instance::do_step`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepOutcome {
    /// fmi2OK or fmi2Warning: the step was taken.
    Completed,
    /// fmi2Discard: the step was not (fully) taken.
    Discarded {
        /// `fmi2GetBooleanStatus(fmi2Terminated)` (false if the FMU would not say).
        terminated: bool,
        /// `fmi2GetRealStatus(fmi2LastSuccessfulTime)`, if the FMU gave it.
        last_successful_time: Option<f64>,
    },
}

/// An FMU state snapshot taken with [`Instance::get_fmu_state`]. Freed by
/// [`Instance::free_fmu_state`] or, at the latest, when its instance is dropped.
#[derive(Debug)]
pub struct FmuState {
    ptr: fmi2FMUstate,
    owner: fmi2Component,
}

// SAFETY: an opaque handle; it is only dereferenced by the FMU through its owner instance.
unsafe impl Send for FmuState {}

/// One co-simulation slave. Calls go straight to the FMU; this wrapper maps statuses to
/// [`Error`]s (with the FMU's last log messages), resolves variable names, and frees the
/// instance (and any FMU states still held) on drop.
///
/// `Send`: an instance may be created on one thread and driven or dropped on another
/// (FMI 2.0 allows that as long as calls to one instance do not overlap, which `&mut self`
/// guarantees). Several instances of one [`Fmu`] may run at once on different threads.
pub struct Instance {
    fmu: Fmu,
    component: fmi2Component,
    name: String,
    log: Arc<LogBuffer>,
    states: HashSet<usize>,
    // Kept alive until after fmi2FreeInstance (the FMU may keep the pointers).
    _callbacks: HostCallbacks,
}

// SAFETY: the component is used only through &mut self (no concurrent calls); FMI 2.0
// places no thread affinity on an instance. The logger env is shared via Mutex.
unsafe impl Send for Instance {}

impl std::fmt::Debug for Instance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance")
            .field("name", &self.name)
            .field("component", &self.component)
            .finish()
    }
}

macro_rules! scalar_accessors {
    ($ty:expr, $tyname:literal, $rust:ty, $raw:ty, $get:ident, $set:ident,
     $get_vr:ident, $set_vr:ident, $get_vrs:ident, $set_vrs:ident,
     $fget:ident, $fset:ident, $to_raw:expr, $from_raw:expr) => {
        #[doc = concat!("Read the ", $tyname, " variable `name`.")]
        pub fn $get(&mut self, name: &str) -> Result<$rust, Error> {
            let vr = self.vr_of(name, $ty)?;
            self.$get_vr(vr)
        }

        #[doc = concat!("Set the ", $tyname, " variable `name`.")]
        pub fn $set(&mut self, name: &str, value: $rust) -> Result<(), Error> {
            let vr = self.vr_of(name, $ty)?;
            self.$set_vr(vr, value)
        }

        #[doc = concat!("Read one ", $tyname, " by value reference.")]
        pub fn $get_vr(&mut self, vr: u32) -> Result<$rust, Error> {
            Ok(self.$get_vrs(&[vr])?[0])
        }

        #[doc = concat!("Set one ", $tyname, " by value reference.")]
        pub fn $set_vr(&mut self, vr: u32, value: $rust) -> Result<(), Error> {
            self.$set_vrs(&[vr], &[value])
        }

        #[doc = concat!("Read several ", $tyname, "s by value reference (`fmi2Get", $tyname, "`).")]
        pub fn $get_vrs(&mut self, vrs: &[u32]) -> Result<Vec<$rust>, Error> {
            let mut raw: Vec<$raw> = vec![Default::default(); vrs.len()];
            // SAFETY: arrays of length vrs.len().
            let s = unsafe {
                (self.api().$fget)(self.component, vrs.as_ptr(), vrs.len(), raw.as_mut_ptr())
            };
            self.check(concat!("fmi2Get", $tyname), s)?;
            Ok(raw.into_iter().map($from_raw).collect())
        }

        #[doc = concat!("Set several ", $tyname, "s by value reference (`fmi2Set", $tyname, "`).")]
        pub fn $set_vrs(&mut self, vrs: &[u32], values: &[$rust]) -> Result<(), Error> {
            assert_eq!(vrs.len(), values.len(), "one value per value reference");
            let raw: Vec<$raw> = values.iter().copied().map($to_raw).collect();
            // SAFETY: arrays of length vrs.len().
            let s = unsafe {
                (self.api().$fset)(self.component, vrs.as_ptr(), vrs.len(), raw.as_ptr())
            };
            self.check(concat!("fmi2Set", $tyname), s)
        }
    };
}

impl Instance {
    /// The instance name given at instantiation.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The FMU this instance belongs to.
    pub fn fmu(&self) -> &Fmu {
        &self.fmu
    }

    /// The raw `fmi2Component`, for calls through [`Fmi2Api`] directly.
    pub fn raw_component(&self) -> fmi2Component {
        self.component
    }

    /// The raw function table.
    pub fn api(&self) -> &Fmi2Api {
        &self.fmu.inner.api
    }

    /// Every message the FMU logged for this instance so far (at most
    /// [`crate::LOG_CAPACITY`], oldest dropped first).
    pub fn log_messages(&self) -> Vec<LogMessage> {
        self.log.messages()
    }

    /// Remove and return the collected log messages.
    pub fn take_log_messages(&self) -> Vec<LogMessage> {
        self.log.take()
    }

    /// The last `n` log messages, formatted `[instance] category (status): message`.
    pub fn last_log_lines(&self, n: usize) -> Vec<String> {
        self.log.last(n)
    }

    /// Map a raw status to a result, naming the call.
    fn check(&self, call: &'static str, raw: fmi2Status) -> Result<(), Error> {
        match Status::from_raw(raw) {
            Some(Status::Ok | Status::Warning) => Ok(()),
            Some(Status::Discard) => Err(Error::Discard {
                call,
                instance: self.name.clone(),
                log: self.log.last(LOG_LINES_IN_ERRORS),
            }),
            other => Err(Error::CallFailed {
                call,
                instance: self.name.clone(),
                status: other.unwrap_or(Status::Fatal),
                log: self.log.last(LOG_LINES_IN_ERRORS),
            }),
        }
    }

    /// The variable named `name`, or [`Error::MissingVariable`] listing close names.
    pub fn variable(&self, name: &str) -> Result<&ScalarVariable, Error> {
        self.fmu.inner.md.require(name)
    }

    fn vr_of(&self, name: &str, ty: VarType) -> Result<u32, Error> {
        let v = self.variable(name)?;
        let ok = v.var_type == ty || (ty == VarType::Integer && v.var_type == VarType::Enumeration);
        if !ok {
            return Err(Error::TypeMismatch {
                name: name.to_string(),
                expected: ty.as_str(),
                found: v.var_type.as_str(),
            });
        }
        Ok(v.value_reference)
    }

    /// `fmi2SetDebugLogging(loggingOn, categories)`; no categories = all.
    pub fn set_debug_logging(
        &mut self,
        logging_on: bool,
        categories: &[&str],
    ) -> Result<(), Error> {
        let owned: Vec<CString> = categories
            .iter()
            .map(|c| {
                CString::new(*c).map_err(|_| Error::InteriorNul {
                    what: "a log category",
                })
            })
            .collect::<Result<_, _>>()?;
        let ptrs: Vec<*const c_char> = owned.iter().map(|c| c.as_ptr()).collect();
        // SAFETY: ptrs.len() valid C strings.
        let s = unsafe {
            (self.api().fmi2SetDebugLogging)(
                self.component,
                to_fmi(logging_on),
                ptrs.len(),
                if ptrs.is_empty() {
                    std::ptr::null()
                } else {
                    ptrs.as_ptr()
                },
            )
        };
        self.check("fmi2SetDebugLogging", s)
    }

    /// `fmi2SetupExperiment`: no tolerance, `start_time`, and `stop_time` if given.
    pub fn setup_experiment(
        &mut self,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<(), Error> {
        // SAFETY: plain values.
        let s = unsafe {
            (self.api().fmi2SetupExperiment)(
                self.component,
                api::fmi2False,
                0.0,
                start_time,
                to_fmi(stop_time.is_some()),
                stop_time.unwrap_or(0.0),
            )
        };
        self.check("fmi2SetupExperiment", s)
    }

    /// `fmi2EnterInitializationMode`.
    pub fn enter_initialization_mode(&mut self) -> Result<(), Error> {
        // SAFETY: valid component.
        let s = unsafe { (self.api().fmi2EnterInitializationMode)(self.component) };
        self.check("fmi2EnterInitializationMode", s)
    }

    /// `fmi2ExitInitializationMode`.
    pub fn exit_initialization_mode(&mut self) -> Result<(), Error> {
        // SAFETY: valid component.
        let s = unsafe { (self.api().fmi2ExitInitializationMode)(self.component) };
        self.check("fmi2ExitInitializationMode", s)
    }

    /// Setup (start 0 or the DefaultExperiment's start, given stop time), enter and exit
    /// initialization mode, in that order.
    pub fn initialize(&mut self, start_time: f64, stop_time: Option<f64>) -> Result<(), Error> {
        self.setup_experiment(start_time, stop_time)?;
        self.enter_initialization_mode()?;
        self.exit_initialization_mode()
    }

    /// `fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = false)`.
    ///
    /// fmi2Discard is an outcome, not an error: [`StepOutcome::Discarded`] carries the
    /// FMU's Terminated flag and last successful time. fmi2Error/Fatal are errors.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<StepOutcome, Error> {
        // SAFETY: plain values.
        let s = unsafe { (self.api().fmi2DoStep)(self.component, t, h, api::fmi2False) };
        if Status::from_raw(s) == Some(Status::Discard) {
            let terminated = self
                .get_boolean_status_raw(api::fmi2Terminated)
                .unwrap_or(false);
            let last_successful_time = self.get_real_status_raw(api::fmi2LastSuccessfulTime).ok();
            return Ok(StepOutcome::Discarded {
                terminated,
                last_successful_time,
            });
        }
        self.check("fmi2DoStep", s)?;
        Ok(StepOutcome::Completed)
    }

    /// `fmi2CancelStep`.
    pub fn cancel_step(&mut self) -> Result<(), Error> {
        // SAFETY: valid component.
        let s = unsafe { (self.api().fmi2CancelStep)(self.component) };
        self.check("fmi2CancelStep", s)
    }

    /// `fmi2GetBooleanStatus(fmi2Terminated)`: the FMU asks the host to stop.
    pub fn get_boolean_status_terminated(&mut self) -> Result<bool, Error> {
        self.get_boolean_status_raw(api::fmi2Terminated)
    }

    /// `fmi2GetRealStatus(fmi2LastSuccessfulTime)`.
    pub fn get_real_status_last_successful_time(&mut self) -> Result<f64, Error> {
        self.get_real_status_raw(api::fmi2LastSuccessfulTime)
    }

    /// `fmi2GetBooleanStatus(kind)`.
    pub fn get_boolean_status_raw(&mut self, kind: api::fmi2StatusKind) -> Result<bool, Error> {
        let mut v: fmi2Boolean = 0;
        // SAFETY: valid out pointer.
        let s = unsafe { (self.api().fmi2GetBooleanStatus)(self.component, kind, &mut v) };
        self.check("fmi2GetBooleanStatus", s)?;
        Ok(v != 0)
    }

    /// `fmi2GetRealStatus(kind)`.
    pub fn get_real_status_raw(&mut self, kind: api::fmi2StatusKind) -> Result<f64, Error> {
        let mut v = 0.0;
        // SAFETY: valid out pointer.
        let s = unsafe { (self.api().fmi2GetRealStatus)(self.component, kind, &mut v) };
        self.check("fmi2GetRealStatus", s)?;
        Ok(v)
    }

    scalar_accessors!(
        VarType::Real,
        "Real",
        f64,
        f64,
        get_real,
        set_real,
        get_real_vr,
        set_real_vr,
        get_reals,
        set_reals,
        fmi2GetReal,
        fmi2SetReal,
        |v| v,
        |v| v
    );
    scalar_accessors!(
        VarType::Integer,
        "Integer",
        i32,
        api::fmi2Integer,
        get_integer,
        set_integer,
        get_integer_vr,
        set_integer_vr,
        get_integers,
        set_integers,
        fmi2GetInteger,
        fmi2SetInteger,
        |v| v,
        |v| v
    );
    scalar_accessors!(
        VarType::Boolean,
        "Boolean",
        bool,
        fmi2Boolean,
        get_boolean,
        set_boolean,
        get_boolean_vr,
        set_boolean_vr,
        get_booleans,
        set_booleans,
        fmi2GetBoolean,
        fmi2SetBoolean,
        to_fmi,
        |v: fmi2Boolean| v != 0
    );

    /// Read the String variable `name`.
    pub fn get_string(&mut self, name: &str) -> Result<String, Error> {
        let vr = self.vr_of(name, VarType::String)?;
        let mut p: api::fmi2String = std::ptr::null();
        // SAFETY: one vr, one out pointer.
        let s = unsafe { (self.api().fmi2GetString)(self.component, &vr, 1, &mut p) };
        self.check("fmi2GetString", s)?;
        // SAFETY: the FMU returns a C string valid until the next call.
        Ok(unsafe { api::c_str_lossy(p) })
    }

    /// Set the String variable `name`.
    pub fn set_string(&mut self, name: &str, value: &str) -> Result<(), Error> {
        let vr = self.vr_of(name, VarType::String)?;
        let c = CString::new(value).map_err(|_| Error::InteriorNul {
            what: "the string value",
        })?;
        let p = c.as_ptr();
        // SAFETY: one vr, one valid C string.
        let s = unsafe { (self.api().fmi2SetString)(self.component, &vr, 1, &p) };
        self.check("fmi2SetString", s)
    }

    /// Set a variable by name from an `f64`, converted to its declared type (Integer:
    /// must be integral; Boolean: 0 or 1). Handy for `--set NAME=VALUE` style parameters.
    pub fn set_number(&mut self, name: &str, value: f64) -> Result<(), Error> {
        let (ty, vr) = {
            let v = self.variable(name)?;
            (v.var_type, v.value_reference)
        };
        match ty {
            VarType::Real => self.set_real_vr(vr, value),
            VarType::Integer | VarType::Enumeration => {
                if value.fract() != 0.0 || !value.is_finite() || value.abs() > i32::MAX as f64 {
                    return Err(Error::TypeMismatch {
                        name: name.to_string(),
                        expected: "Real",
                        found: ty.as_str(),
                    });
                }
                self.set_integer_vr(vr, value as i32)
            }
            VarType::Boolean => self.set_boolean_vr(vr, value != 0.0),
            VarType::String => Err(Error::TypeMismatch {
                name: name.to_string(),
                expected: "Real",
                found: "String",
            }),
        }
    }

    fn require_capability(
        &self,
        ok: bool,
        capability: &'static str,
        call: &'static str,
    ) -> Result<(), Error> {
        if ok {
            Ok(())
        } else {
            Err(Error::Unsupported { capability, call })
        }
    }

    /// `fmi2GetFMUstate`: a snapshot of the whole instance.
    pub fn get_fmu_state(&mut self) -> Result<FmuState, Error> {
        let cs = &self.fmu.inner.md.co_simulation;
        self.require_capability(
            cs.can_get_and_set_fmu_state,
            "canGetAndSetFMUstate",
            "fmi2GetFMUstate",
        )?;
        let mut p: fmi2FMUstate = std::ptr::null_mut();
        // SAFETY: out pointer.
        let s = unsafe { (self.api().fmi2GetFMUstate)(self.component, &mut p) };
        self.check("fmi2GetFMUstate", s)?;
        self.states.insert(p as usize);
        Ok(FmuState {
            ptr: p,
            owner: self.component,
        })
    }

    fn own(&self, state: &FmuState) -> Result<(), Error> {
        if state.owner == self.component && self.states.contains(&(state.ptr as usize)) {
            Ok(())
        } else {
            Err(Error::ForeignState)
        }
    }

    /// `fmi2SetFMUstate`: restore a snapshot of this instance.
    pub fn set_fmu_state(&mut self, state: &FmuState) -> Result<(), Error> {
        self.own(state)?;
        // SAFETY: a state this instance created and has not freed.
        let s = unsafe { (self.api().fmi2SetFMUstate)(self.component, state.ptr) };
        self.check("fmi2SetFMUstate", s)
    }

    /// `fmi2FreeFMUstate`.
    pub fn free_fmu_state(&mut self, state: FmuState) -> Result<(), Error> {
        self.own(&state)?;
        self.states.remove(&(state.ptr as usize));
        let mut p = state.ptr;
        // SAFETY: a state this instance created, freed once.
        let s = unsafe { (self.api().fmi2FreeFMUstate)(self.component, &mut p) };
        self.check("fmi2FreeFMUstate", s)
    }

    /// `fmi2SerializedFMUstateSize` + `fmi2SerializeFMUstate`: the snapshot as bytes.
    pub fn serialize_fmu_state(&mut self, state: &FmuState) -> Result<Vec<u8>, Error> {
        let cs = &self.fmu.inner.md.co_simulation;
        self.require_capability(
            cs.can_serialize_fmu_state,
            "canSerializeFMUstate",
            "fmi2SerializeFMUstate",
        )?;
        self.own(state)?;
        let mut size = 0usize;
        // SAFETY: out pointer.
        let s = unsafe {
            (self.api().fmi2SerializedFMUstateSize)(self.component, state.ptr, &mut size)
        };
        self.check("fmi2SerializedFMUstateSize", s)?;
        let mut buf = vec![0u8; size];
        // SAFETY: buffer of `size` bytes.
        let s = unsafe {
            (self.api().fmi2SerializeFMUstate)(
                self.component,
                state.ptr,
                buf.as_mut_ptr().cast(),
                size,
            )
        };
        self.check("fmi2SerializeFMUstate", s)?;
        Ok(buf)
    }

    /// `fmi2DeSerializeFMUstate`: a new snapshot from bytes (then [`Self::set_fmu_state`]).
    pub fn deserialize_fmu_state(&mut self, bytes: &[u8]) -> Result<FmuState, Error> {
        let cs = &self.fmu.inner.md.co_simulation;
        self.require_capability(
            cs.can_serialize_fmu_state,
            "canSerializeFMUstate",
            "fmi2DeSerializeFMUstate",
        )?;
        let mut p: fmi2FMUstate = std::ptr::null_mut();
        // SAFETY: buffer of bytes.len() bytes, out pointer.
        let s = unsafe {
            (self.api().fmi2DeSerializeFMUstate)(
                self.component,
                bytes.as_ptr().cast(),
                bytes.len(),
                &mut p,
            )
        };
        self.check("fmi2DeSerializeFMUstate", s)?;
        self.states.insert(p as usize);
        Ok(FmuState {
            ptr: p,
            owner: self.component,
        })
    }

    /// `fmi2Reset`: back to the state right after instantiation.
    pub fn reset(&mut self) -> Result<(), Error> {
        // SAFETY: valid component.
        let s = unsafe { (self.api().fmi2Reset)(self.component) };
        self.check("fmi2Reset", s)
    }

    /// `fmi2Terminate`.
    pub fn terminate(&mut self) -> Result<(), Error> {
        // SAFETY: valid component.
        let s = unsafe { (self.api().fmi2Terminate)(self.component) };
        self.check("fmi2Terminate", s)
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        let api = &self.fmu.inner.api;
        for p in self.states.drain() {
            let mut p = p as fmi2FMUstate;
            // SAFETY: states this instance created and did not free.
            unsafe { (api.fmi2FreeFMUstate)(self.component, &mut p) };
        }
        // SAFETY: a live component, freed once; callbacks and env are dropped after this.
        unsafe { (api.fmi2FreeInstance)(self.component) };
    }
}

fn to_fmi(b: bool) -> fmi2Boolean {
    if b {
        api::fmi2True
    } else {
        api::fmi2False
    }
}

/// The platform folder under `binaries/` for this host (`linux64`, `win64`, `darwin64`).
pub fn platform_dir() -> &'static str {
    match std::env::consts::OS {
        "windows" => "win64",
        "macos" => "darwin64",
        _ => "linux64",
    }
}

/// `file://` URI of an absolute path, percent-encoding everything but unreserved
/// characters and `/`.
pub fn file_uri(path: &Path) -> String {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = String::from("file://");
    for b in abs.to_string_lossy().bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_uri_percent_encodes() {
        assert_eq!(
            file_uri(Path::new("/tmp/a b/é")),
            "file:///tmp/a%20b/%C3%A9"
        );
    }

    #[test]
    fn instances_and_fmus_are_send() {
        fn send<T: Send>() {}
        fn sync<T: Send + Sync>() {}
        send::<Instance>();
        send::<FmuState>();
        sync::<Fmu>();
        sync::<Fmi2Api>();
    }
}
