//! Thread pools: the number of worker threads used by batch work, settable at run time.
//!
//! Results never depend on the thread count: every run is computed by one thread in a fixed
//! order, and reductions are done in a fixed block order.
//!
//! Resources stay bounded: at most [`MAX_THREADS`] threads per call and at most [`MAX_POOLS`]
//! pools of different sizes alive at once (the least recently used is dropped, and its threads
//! end). After a `fork`, the child does not inherit running threads, so a pool made before the
//! fork is useless there: the pools belong to the process that made them, and a child makes
//! its own on first use.

use crate::error::{Error, Result};
use rayon::{ThreadPool, ThreadPoolBuilder};
use std::sync::{Arc, Mutex, OnceLock};

static DEFAULT_THREADS: Mutex<usize> = Mutex::new(0);
static POOLS: OnceLock<Mutex<Pools>> = OnceLock::new();

/// Most threads a pool may have (`threads=` above it is refused).
pub const MAX_THREADS: usize = 256;

/// Most pools kept alive at once.
pub const MAX_POOLS: usize = 4;

/// The pools of this process, most recently used last.
struct Pools {
    pid: u32,
    pools: Vec<(usize, Arc<ThreadPool>)>,
}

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
    let cell = POOLS.get_or_init(|| {
        Mutex::new(Pools {
            pid: std::process::id(),
            pools: Vec::new(),
        })
    });
    let lock = || {
        let mut all = cell.lock().unwrap_or_else(|e| e.into_inner());
        let pid = std::process::id();
        if all.pid != pid {
            // A forked child: the parent's pools have no threads here. Forget them without
            // running their destructors (which would wait for threads that do not exist).
            std::mem::forget(std::mem::take(&mut all.pools));
            all.pid = pid;
        }
        all
    };
    let take = |all: &mut Pools| -> Option<Arc<ThreadPool>> {
        let i = all.pools.iter().position(|(k, _)| *k == n)?;
        let entry = all.pools.remove(i);
        let p = entry.1.clone();
        all.pools.push(entry);
        Some(p)
    };
    if let Some(p) = take(&mut lock()) {
        return Ok(p);
    }
    // Built with the lock released: a fork from another thread meanwhile finds it free.
    let mut builder = ThreadPoolBuilder::new()
        .num_threads(n)
        .thread_name(|i| format!("quadrs-{i}"));
    if cfg!(debug_assertions) {
        // Unoptimized, the SIMD kernels' frames (every size and pattern inlined) can outgrow
        // the default 2 MiB; optimized builds use a small fraction of it.
        builder = builder.stack_size(16 << 20);
    }
    let p = builder
        .build()
        .map_err(|e| Error::Numerical(format!("threads: cannot start {n} threads: {e}")))?;
    let mut all = lock();
    if let Some(q) = take(&mut all) {
        return Ok(q); // another thread made one meanwhile; ours is dropped
    }
    let p = Arc::new(p);
    if all.pools.len() >= MAX_POOLS {
        all.pools.remove(0); // its threads end once no call uses it any more
    }
    all.pools.push((n, p.clone()));
    Ok(p)
}

/// Pools alive now (for tests of the bounds).
pub fn pools_alive() -> usize {
    POOLS
        .get()
        .map(|c| c.lock().unwrap_or_else(|e| e.into_inner()).pools.len())
        .unwrap_or(0)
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
        for k in 1..=(MAX_POOLS + 3) {
            assert_eq!(install(Some(k), rayon::current_num_threads).unwrap(), k);
        }
        assert!(pools_alive() <= MAX_POOLS);
    }
}
