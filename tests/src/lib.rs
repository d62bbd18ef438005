//! Helpers of the C ABI tests: package the FMUs (dev profile) once per test process, and a
//! raw logger environment for calls made without the safe wrapper.
#![warn(missing_docs)]

use std::ffi::{c_char, c_int, c_void, CStr};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace root")
        .to_path_buf()
}

fn package(test_fmu: bool) -> PathBuf {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = std::process::Command::new(cargo);
    cmd.current_dir(workspace_root())
        .args(["run", "-q", "-p", "xtask", "--", "fmu", "--dev"]);
    if test_fmu {
        cmd.arg("--test");
    }
    let out = cmd.output().expect("running cargo xtask fmu");
    assert!(
        out.status.success(),
        "cargo xtask fmu failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let path = String::from_utf8_lossy(&out.stdout).trim().to_string();
    PathBuf::from(path)
}

/// `target/fmu/dev/capsim.fmu`, packaged (dev profile) on first use in this process.
pub fn capsim_fmu() -> &'static Path {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| package(false))
}

/// `target/fmu/dev/capsim_test.fmu`, packaged on first use in this process.
pub fn test_fmu() -> &'static Path {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| package(true))
}

/// A componentEnvironment for raw calls with `fmi2_host::api::host_logger` (the C shim reads
/// the sink from the first field) that collects every message.
#[repr(C)]
pub struct RawLog {
    sink: extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char),
    /// (status, category, message) of every message received.
    pub messages: Mutex<Vec<(c_int, String, String)>>,
}

extern "C" fn raw_sink(
    env: *mut c_void,
    _name: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
) {
    let s = |p: *const c_char| {
        if p.is_null() {
            String::new()
        } else {
            // SAFETY: NUL-terminated strings from the shim, valid for the call.
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }
    };
    // SAFETY: the env is a live RawLog (the tests keep it until after fmi2FreeInstance).
    let log = unsafe { &*(env as *const RawLog) };
    log.messages
        .lock()
        .unwrap()
        .push((status, s(category), s(message)));
}

impl RawLog {
    /// A new, empty log (boxed: its address is handed to the FMU).
    pub fn new() -> Box<Self> {
        Box::new(Self {
            sink: raw_sink,
            messages: Mutex::new(Vec::new()),
        })
    }

    /// The environment pointer to pass in the callbacks.
    pub fn env(&self) -> *mut c_void {
        self as *const Self as *mut c_void
    }

    /// All messages so far, joined (for assertions).
    pub fn text(&self) -> String {
        self.messages
            .lock()
            .unwrap()
            .iter()
            .map(|(_, c, m)| format!("{c}: {m}"))
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Number of messages so far.
    pub fn len(&self) -> usize {
        self.messages.lock().unwrap().len()
    }

    /// Whether no message arrived.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Callbacks with the C shim logger and `env` as the component environment.
pub fn callbacks(env: *mut c_void) -> fmi2_host::api::fmi2CallbackFunctions {
    fmi2_host::api::fmi2CallbackFunctions {
        logger: Some(fmi2_host::api::host_logger),
        allocateMemory: Some(fmi2_host::api::host_allocate_memory),
        freeMemory: Some(fmi2_host::api::host_free_memory),
        stepFinished: None,
        componentEnvironment: env,
    }
}
