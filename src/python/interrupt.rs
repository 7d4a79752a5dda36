//! Long calls that Ctrl-C can stop: the work runs with the GIL released while the calling
//! thread polls Python's signal handlers, and a pending signal cancels the work's token.

use crate::error::Result;
use crate::kernel::cancel::Cancel;
use pyo3::prelude::*;
use std::sync::{mpsc, Mutex};
use std::time::Duration;

/// How often the calling thread looks at Python's signals while the work runs.
const POLL: Duration = Duration::from_millis(20);

/// Work below this many run-steps runs directly (no helper thread): it ends sooner than a
/// Ctrl-C could be noticed.
pub const SMALL_WORK: u128 = 1 << 16;

/// Run `work` with the GIL released. When `size` (in run-steps) is at least [`SMALL_WORK`], it
/// runs on a helper thread while this thread checks Python's signals every 20 ms; when a handler
/// raises (Ctrl-C: `KeyboardInterrupt`), `cancel` is cancelled, the work is waited for (it
/// stops at its next poll of the token), and the handler's exception is returned.
pub fn detach_interruptible<T: Send>(
    py: Python<'_>,
    size: u128,
    cancel: &Cancel,
    work: impl FnOnce() -> Result<T> + Send,
) -> PyResult<T> {
    if size < SMALL_WORK {
        return py.detach(work).map_err(Into::into);
    }
    std::thread::scope(|s| {
        let (tx, rx) = mpsc::sync_channel(1);
        let rx = Mutex::new(rx);
        let recv = |timeout: Option<Duration>| {
            let rx = rx.lock().unwrap_or_else(|e| e.into_inner());
            match timeout {
                Some(t) => rx.recv_timeout(t),
                None => rx.recv().map_err(|_| mpsc::RecvTimeoutError::Disconnected),
            }
        };
        s.spawn(move || {
            let _ = tx.send(work());
        });
        loop {
            match py.detach(|| recv(Some(POLL))) {
                Ok(out) => return out.map_err(Into::into),
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(pyo3::exceptions::PyRuntimeError::new_err(
                        "the worker thread stopped without a result",
                    ))
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
            if let Err(e) = py.check_signals() {
                cancel.cancel();
                let _ = py.detach(|| recv(None));
                return Err(e);
            }
        }
    })
}

/// A cancellation token Python can hold: pass it to a long call, cancel it from any thread.
#[pyclass(name = "CancelToken", module = "quadrs._core", frozen)]
#[derive(Default)]
pub struct CancelToken {
    /// The token.
    pub inner: Cancel,
}

#[pymethods]
impl CancelToken {
    #[new]
    fn py_new() -> Self {
        Self::default()
    }

    /// Ask the work holding this token to stop (it raises KeyboardInterrupt).
    fn cancel(&self) {
        self.inner.cancel();
    }

    /// True once cancelled.
    #[getter]
    fn cancelled(&self) -> bool {
        self.inner.is_cancelled()
    }
}
