//! Thread pools: the number of worker threads used by batch work, settable at run time.
//!
//! Results never depend on the thread count: every run is computed by one thread in a fixed
//! order, and reductions are done in a fixed block order.

use crate::error::{Error, Result};
use rayon::{ThreadPool, ThreadPoolBuilder};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

static DEFAULT_THREADS: Mutex<usize> = Mutex::new(0);
static POOLS: OnceLock<Mutex<HashMap<usize, Arc<ThreadPool>>>> = OnceLock::new();

/// Most threads a pool may have.
pub const MAX_THREADS: usize = 1024;

/// The number of logical cores (read once: `available_parallelism` reads the cgroup files on
/// Linux, about 15 µs, which a 10-step call would otherwise pay on every call).
pub fn available() -> usize {
    static CORES: OnceLock<usize> = OnceLock::new();
    *CORES.get_or_init(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    })
}

/// Set the default thread count for later calls; `0` means all cores.
pub fn set_num_threads(n: usize) -> Result<()> {
    check("threads", n)?;
    *DEFAULT_THREADS.lock().unwrap_or_else(|e| e.into_inner()) = n;
    Ok(())
}

/// The default thread count (resolved: never 0).
pub fn num_threads() -> usize {
    let n = *DEFAULT_THREADS.lock().unwrap_or_else(|e| e.into_inner());
    if n == 0 {
        available()
    } else {
        n
    }
}

fn check(arg: &str, n: usize) -> Result<()> {
    if n > MAX_THREADS {
        return Err(Error::value(
            arg,
            format!("at most {MAX_THREADS} threads, got {n}"),
        ));
    }
    Ok(())
}

/// Resolve a thread request: `None` or `Some(0)` → the default.
pub fn resolve(threads: Option<usize>) -> Result<usize> {
    match threads {
        None | Some(0) => Ok(num_threads()),
        Some(n) => {
            check("threads", n)?;
            Ok(n)
        }
    }
}

fn pool(n: usize) -> Result<Arc<ThreadPool>> {
    let pools = POOLS.get_or_init(|| Mutex::new(HashMap::new()));
    let mut map = pools.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = map.get(&n) {
        return Ok(p.clone());
    }
    let p = ThreadPoolBuilder::new()
        .num_threads(n)
        .thread_name(|i| format!("quadrs-{i}"))
        .build()
        .map_err(|e| Error::Numerical(format!("cannot start {n} threads: {e}")))?;
    let p = Arc::new(p);
    map.insert(n, p.clone());
    Ok(p)
}

/// Run `f` inside a pool of `threads` threads (`None`: the default count).
pub fn install<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    let n = resolve(threads)?;
    Ok(pool(n)?.install(f))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    #[test]
    fn pools_have_the_asked_size() {
        let n = install(Some(3), rayon::current_num_threads).unwrap();
        assert_eq!(n, 3);
        let s: u64 = install(Some(2), || (0..1000u64).into_par_iter().sum()).unwrap();
        assert_eq!(s, 499500);
        assert!(install(Some(MAX_THREADS + 1), || ()).is_err());
    }
}
