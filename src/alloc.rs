//! Allocation of result buffers: sizes checked first, failures reported as [`Error::Memory`]
//! instead of aborting, large buffers advised to huge pages and faulted in ahead of a writer.

use crate::error::{Error, Result};
use crate::validate::checked_len;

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

/// An empty `Vec` with room for `n` values, reporting failure as [`Error::Memory`] naming `what`.
pub fn reserved<T>(what: &str, n: usize) -> Result<Vec<T>> {
    let mut out = Vec::new();
    out.try_reserve_exact(n).map_err(|_| Error::Memory {
        what: what.into(),
        bytes: Some(n as u128 * std::mem::size_of::<T>() as u128),
    })?;
    Ok(out)
}

/// A `Vec` of `n` copies of `v`, reporting failure as [`Error::Memory`] naming `what`.
pub fn try_vec<T: Clone>(what: &str, n: usize, v: T) -> Result<Vec<T>> {
    let mut out = reserved(what, n)?;
    out.resize(n, v);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_sizes_are_memory_errors() {
        assert!(matches!(
            alloc_f64("x", &[1 << 40, 1 << 20]),
            Err(Error::Memory { .. })
        ));
        assert!(matches!(
            try_vec("x", usize::MAX / 2, 0u64),
            Err(Error::Memory { .. })
        ));
        assert_eq!(alloc_f64("x", &[2, 3]).unwrap(), vec![0.0; 6]);
    }
}
