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
