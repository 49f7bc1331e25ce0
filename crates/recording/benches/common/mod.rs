//! CPU time of the calling thread, so figures mean something on a loaded shared machine.

use std::time::Duration;

/// Time this thread has spent on a CPU (Linux `/proc/thread-self/schedstat`, ns resolution);
/// `None` where that file does not exist.
pub fn thread_cpu_time() -> Option<Duration> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = s.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

/// Run `f` `iters` times and return the thread's CPU time (wall time where unavailable).
pub fn cpu_time<O>(iters: u64, mut f: impl FnMut() -> O) -> Duration {
    let wall = std::time::Instant::now();
    let start = thread_cpu_time();
    for _ in 0..iters {
        std::hint::black_box(f());
    }
    match (start, thread_cpu_time()) {
        (Some(a), Some(b)) => b.saturating_sub(a),
        _ => wall.elapsed(),
    }
}
