//! A bound on HDF5 calls that can loop forever.
//!
//! Reading a variable-length string from a file whose global heap is corrupt
//! can send the HDF5 C library into an endless loop
//! (`H5HG__cache_heap_deserialize`; the fuzzer's robomimic/ALOHA targets
//! found one). A loop inside C cannot be interrupted, and the library holds
//! its global lock while it spins, so nothing else in the process can touch
//! HDF5 either. So the metadata reads that reach the global heap (opening a
//! file, string attributes, string lists) run under a [`guard`]: a monitor
//! thread that finds a guard older than the timeout prints an error naming
//! the file and what was being read, and ends the process with exit code 2
//! (bad input) at once, via `_exit`, since the library's exit handlers would
//! wait for the lock the looping thread holds. Outputs are written to
//! temporaries renamed into place, so nothing half-written is left as a
//! result, and the next run removes the dead writer's temporaries.
//!
//! Numeric datasets are not guarded: they do not go through the global heap,
//! and a large one may legitimately take long. The timeout is 30 s, or
//! `DEMO_SCORE_HDF5_TIMEOUT_S`.

use std::path::Path;
use std::sync::{Mutex, Once};
use std::time::{Duration, Instant};

/// The open guards: (id, started, file, what).
static ACTIVE: Mutex<Vec<(u64, Instant, String, String)>> = Mutex::new(Vec::new());
static NEXT: Mutex<u64> = Mutex::new(0);
static MONITOR: Once = Once::new();

/// The default bound, far above what a metadata read of a sound file takes.
const DEFAULT_TIMEOUT_S: f64 = 30.0;

fn timeout() -> Duration {
    let s = std::env::var("DEMO_SCORE_HDF5_TIMEOUT_S")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|v| v.is_finite() && *v > 0.0)
        .unwrap_or(DEFAULT_TIMEOUT_S);
    Duration::from_secs_f64(s)
}

/// While it lives, `what` on `file` is being read; past the timeout the
/// process ends with exit code 2 and a message naming both.
pub struct Guard {
    id: u64,
}

/// Start guarding a read of `file`.
pub fn guard(file: &Path, what: &str) -> Guard {
    MONITOR.call_once(|| {
        let limit = timeout();
        let tick = (limit / 4).clamp(Duration::from_millis(50), Duration::from_secs(1));
        // If the thread cannot start, reads are simply unguarded.
        let _ = std::thread::Builder::new()
            .name("hdf5-watchdog".into())
            .spawn(move || loop {
                std::thread::sleep(tick);
                let stuck = ACTIVE
                    .lock()
                    .ok()
                    .and_then(|a| a.iter().find(|g| g.1.elapsed() > limit).cloned());
                if let Some((_, _, file, what)) = stuck {
                    eprintln!(
                        "error: {file}: HDF5 made no progress for {:.0} s while {what}; the file is damaged \
                         (a corrupt global heap makes the HDF5 library loop forever). Nothing was written; \
                         the input was not modified",
                        limit.as_secs_f64()
                    );
                    // SAFETY: `_exit` ends the process without running exit
                    // handlers, which would block on the lock HDF5 holds.
                    unsafe { libc::_exit(2) };
                }
            });
    });
    let id = {
        let mut n = NEXT.lock().unwrap_or_else(|e| e.into_inner());
        *n += 1;
        *n
    };
    if let Ok(mut a) = ACTIVE.lock() {
        a.push((
            id,
            Instant::now(),
            file.display().to_string(),
            what.to_string(),
        ));
    }
    Guard { id }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Ok(mut a) = ACTIVE.lock() {
            a.retain(|g| g.0 != self.id);
        }
    }
}
