//! The one error type of the crate: every fallible function returns [`Result`].

use std::fmt;

/// Everything that can go wrong in quadrs. No variant knows about Python; the bindings map
/// [`Error::Value`] to `ValueError`, [`Error::Memory`] to `MemoryError`, and so on.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// An argument has a wrong value or shape. `arg` names the argument as the user wrote it.
    Value {
        /// The argument's name.
        arg: String,
        /// What is wrong with it.
        msg: String,
    },
    /// A result would not fit in memory (or its size overflows `usize`).
    Memory {
        /// What was to be allocated.
        what: String,
        /// The number of bytes asked for, when it could be computed.
        bytes: Option<u128>,
    },
    /// A numerical procedure failed (for example a singular matrix).
    Numerical(String),
    /// The work was cancelled (Ctrl-C between chunks).
    Interrupted,
}

impl Error {
    /// Shorthand for [`Error::Value`].
    pub fn value(arg: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Value {
            arg: arg.into(),
            msg: msg.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Value { arg, msg } => write!(f, "{arg}: {msg}"),
            Error::Memory {
                what,
                bytes: Some(b),
            } => {
                write!(
                    f,
                    "{what}: cannot allocate {b} bytes ({:.3e} GiB)",
                    *b as f64 / 1073741824.0
                )
            }
            Error::Memory { what, bytes: None } => {
                write!(f, "{what}: size overflows the address space")
            }
            Error::Numerical(msg) => write!(f, "{msg}"),
            Error::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for Error {}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Check that `value` is finite; `arg` names it in the error.
pub fn finite(arg: &str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::value(arg, format!("must be finite, got {value}")))
    }
}

/// Check that `value` is finite and strictly positive.
pub fn positive(arg: &str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::value(
            arg,
            format!("must be a finite number > 0, got {value}"),
        ))
    }
}

/// Check that every element of `values` is finite.
pub fn all_finite(arg: &str, values: &[f64]) -> Result<()> {
    // Branch-free pass first (x · 0 is 0 for finite x and NaN otherwise), the search only on failure.
    let clean = values
        .chunks(256)
        .all(|c| c.iter().fold(0.0, |a, v| a + v * 0.0) == 0.0);
    if clean {
        return Ok(());
    }
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::value(
            arg,
            format!("must be finite; element {i} is {}", values[i]),
        )),
    }
}

/// Multiply sizes with overflow checks; `what` names the array in the error.
pub fn checked_len(what: &str, dims: &[usize]) -> Result<usize> {
    let mut n: usize = 1;
    let mut wide: u128 = 1;
    let mut overflow = false;
    for &d in dims {
        wide = wide.saturating_mul(d as u128);
        match n.checked_mul(d) {
            Some(v) => n = v,
            None => overflow = true,
        }
    }
    let bytes = wide.saturating_mul(8);
    if overflow || bytes > isize::MAX as u128 {
        return Err(Error::Memory {
            what: what.into(),
            bytes: Some(bytes),
        });
    }
    Ok(n)
}

/// Allocate a zeroed `Vec<f64>` of `dims` elements, reporting failure as [`Error::Memory`]
/// instead of aborting.
///
/// The memory comes zeroed from the allocator (fresh pages are not written twice), and on Linux
/// a large buffer is advised to use transparent huge pages, so that filling a result of
/// hundreds of megabytes costs a few page faults instead of tens of thousands.
pub fn alloc_f64(what: &str, dims: &[usize]) -> Result<Vec<f64>> {
    let n = checked_len(what, dims)?;
    if n == 0 {
        return Ok(Vec::new());
    }
    let fail = || Error::Memory {
        what: what.into(),
        bytes: Some(n as u128 * 8),
    };
    let layout = std::alloc::Layout::array::<f64>(n).map_err(|_| fail())?;
    // SAFETY: the layout has a non-zero size (n > 0).
    let ptr = unsafe { std::alloc::alloc_zeroed(layout) } as *mut f64;
    if ptr.is_null() {
        return Err(fail());
    }
    advise_huge_pages(ptr as *mut u8, layout.size());
    // SAFETY: `ptr` was allocated by the global allocator with the layout of `n` f64 (the one
    // `Vec<f64>` uses for capacity n), and all its bytes are zero, a valid f64 (0.0).
    Ok(unsafe { Vec::from_raw_parts(ptr, n, n) })
}

#[cfg(target_os = "linux")]
fn advise_huge_pages(ptr: *mut u8, len: usize) {
    const HUGE: usize = 2 << 20;
    if len < 4 * HUGE {
        return;
    }
    let start = (ptr as usize + 4095) & !4095;
    let end = (ptr as usize + len) & !4095;
    if end > start {
        // SAFETY: [start, end) lies inside the allocation just made; MADV_HUGEPAGE only changes
        // how the kernel backs those pages, never their contents. A failure is harmless.
        unsafe {
            libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn advise_huge_pages(_: *mut u8, _: usize) {}

/// Ask the kernel to back the pages of `[addr, addr + bytes)` (an allocation of ours, possibly
/// being written by another thread) with memory now, front to back, so that a thread filling it
/// later finds them present. Pages already present are left as they are; nothing is read or
/// written through the address here, and a failure (old kernel) is harmless.
pub fn populate(addr: usize, bytes: usize) {
    #[cfg(target_os = "linux")]
    {
        const CHUNK: usize = 4 << 20;
        let start = (addr + 4095) & !4095;
        let end = (addr + bytes) & !4095;
        let mut at = start;
        while at < end {
            let len = CHUNK.min(end - at);
            // SAFETY: the range lies inside a live allocation; MADV_POPULATE_WRITE only faults in
            // missing pages (zero-filled, as the allocation already reads) and never changes the
            // contents of present ones.
            let rc =
                unsafe { libc::madvise(at as *mut libc::c_void, len, libc::MADV_POPULATE_WRITE) };
            if rc != 0 {
                return;
            }
            at += len;
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (addr, bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks() {
        assert!(positive("mass", 0.0).is_err());
        assert!(positive("mass", f64::NAN).is_err());
        assert_eq!(positive("mass", 1.5), Ok(1.5));
        assert!(finite("x", f64::INFINITY).is_err());
        assert!(all_finite("u", &[1.0, f64::NAN])
            .unwrap_err()
            .to_string()
            .contains("element 1"));
        assert!(matches!(
            checked_len("x", &[usize::MAX, 2]),
            Err(Error::Memory { .. })
        ));
        assert_eq!(checked_len("x", &[3, 4]), Ok(12));
        assert!(matches!(
            alloc_f64("x", &[1 << 40, 1 << 20]),
            Err(Error::Memory { .. })
        ));
    }
}
