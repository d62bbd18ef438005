//! The per-instance logger state behind the C shim (`src/logger.c`).

use std::collections::VecDeque;
use std::ffi::{c_char, c_int, c_void};
use std::sync::{Arc, Mutex};

use crate::api::c_str_lossy;
use crate::Status;

/// How many messages an instance keeps (the oldest are dropped first).
pub const LOG_CAPACITY: usize = 1000;

/// One message the FMU sent through the logger callback.
#[derive(Clone, Debug, PartialEq)]
pub struct LogMessage {
    /// The instance name the FMU passed.
    pub instance: String,
    /// The status the FMU passed (`None` when out of range).
    pub status: Option<Status>,
    /// The category the FMU passed.
    pub category: String,
    /// The formatted message.
    pub message: String,
}

impl std::fmt::Display for LogMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let status = self.status.map(|s| s.as_str()).unwrap_or("?");
        write!(
            f,
            "[{}] {} ({status}): {}",
            self.instance, self.category, self.message
        )
    }
}

/// The messages of one instance, shared with the C callback (which may be called from
/// the FMU's own threads).
#[derive(Debug, Default)]
pub struct LogBuffer {
    messages: Mutex<VecDeque<LogMessage>>,
}

impl LogBuffer {
    /// All messages kept so far, oldest first.
    pub fn messages(&self) -> Vec<LogMessage> {
        self.lock().iter().cloned().collect()
    }

    /// The last `n` messages, formatted.
    pub fn last(&self, n: usize) -> Vec<String> {
        let m = self.lock();
        m.iter()
            .skip(m.len().saturating_sub(n))
            .map(|m| m.to_string())
            .collect()
    }

    /// Remove and return all messages.
    pub fn take(&self) -> Vec<LogMessage> {
        self.lock().drain(..).collect()
    }

    fn push(&self, msg: LogMessage) {
        let mut m = self.lock();
        if m.len() == LOG_CAPACITY {
            m.pop_front();
        }
        m.push_back(msg);
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<LogMessage>> {
        // A panic while holding the lock leaves the messages usable.
        self.messages.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The non-variadic sink called by the C shim.
pub(crate) type Sink = extern "C" fn(
    env: *mut c_void,
    instance: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
);

/// The componentEnvironment handed to the FMU. `#[repr(C)]` with the sink first: the C
/// shim reads it as `struct { fmi2_host_sink sink; }`.
#[repr(C)]
pub(crate) struct LoggerEnv {
    sink: Sink,
    /// Print each message to stderr as it arrives.
    pub(crate) echo: bool,
    pub(crate) buffer: Arc<LogBuffer>,
}

impl LoggerEnv {
    pub(crate) fn new(echo: bool) -> Box<Self> {
        Box::new(Self {
            sink: log_sink,
            echo,
            buffer: Arc::new(LogBuffer::default()),
        })
    }
}

/// The host's callback functions for `fmi2Instantiate`, with their own message buffer:
/// the C logger shim ([`crate::api::host_logger`]), calloc/free, no stepFinished, and a
/// componentEnvironment that routes messages here. For raw calls through
/// [`crate::Fmi2Api`]; [`crate::Instance`] uses one internally.
///
/// The componentEnvironment stays valid as long as this value lives, so a copy of
/// [`Self::functions`] may be passed to fmi2Instantiate and then dropped (the FMU must copy
/// the struct), as long as `HostCallbacks` outlives the instance.
pub struct HostCallbacks {
    env: Box<LoggerEnv>,
    functions: Box<crate::api::fmi2CallbackFunctions>,
}

impl HostCallbacks {
    /// New callbacks; with `echo`, each message is also printed to stderr as
    /// `[instance] category (status): message`.
    pub fn new(echo: bool) -> Self {
        let mut env = LoggerEnv::new(echo);
        let env_ptr: *mut LoggerEnv = &mut *env;
        let functions = Box::new(crate::api::fmi2CallbackFunctions {
            logger: Some(crate::api::host_logger),
            allocateMemory: Some(crate::api::host_allocate_memory),
            freeMemory: Some(crate::api::host_free_memory),
            stepFinished: None,
            componentEnvironment: env_ptr.cast(),
        });
        Self { env, functions }
    }

    /// A copy of the callback struct.
    pub fn functions(&self) -> crate::api::fmi2CallbackFunctions {
        *self.functions
    }

    /// A pointer to the callback struct, valid as long as `self`.
    pub fn as_ptr(&self) -> *const crate::api::fmi2CallbackFunctions {
        &*self.functions
    }

    /// Every message received so far (at most [`LOG_CAPACITY`], oldest dropped first).
    pub fn messages(&self) -> Vec<LogMessage> {
        self.env.buffer.messages()
    }

    /// The last `n` messages, formatted.
    pub fn last(&self, n: usize) -> Vec<String> {
        self.env.buffer.last(n)
    }

    /// Remove and return all messages.
    pub fn take(&self) -> Vec<LogMessage> {
        self.env.buffer.take()
    }

    pub(crate) fn buffer(&self) -> Arc<LogBuffer> {
        self.env.buffer.clone()
    }
}

// SAFETY: the env is only read by the sink (its buffer is a Mutex); the raw pointer in
// the callback struct points into the box owned by this value.
unsafe impl Send for HostCallbacks {}
unsafe impl Sync for HostCallbacks {}

impl std::fmt::Debug for HostCallbacks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HostCallbacks").finish_non_exhaustive()
    }
}

extern "C" fn log_sink(
    env: *mut c_void,
    instance: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
) {
    // Never unwind into the FMU.
    let _ = std::panic::catch_unwind(|| {
        // SAFETY: the shim only calls this with the env we created (a live LoggerEnv,
        // freed after fmi2FreeInstance) and C strings valid for the call.
        let env = unsafe { &*(env as *const LoggerEnv) };
        let msg = unsafe {
            LogMessage {
                instance: c_str_lossy(instance),
                status: Status::from_raw(status),
                category: c_str_lossy(category),
                message: c_str_lossy(message),
            }
        };
        if env.echo {
            eprintln!("{msg}");
        }
        env.buffer.push(msg);
    });
}
