//! CPU time of the calling thread, for the cost records of a sweep.
//!
//! A sweep task (one deposition or one discharge) runs start to end on one thread of the sweep's pool, and
//! the engine's own force loop stays serial inside that pool, so the thread's CPU time is the task's cost.
//! Unlike its wall time, it does not grow when the machine is shared: the cost estimates of
//! `sweep --dry-run` prefer it.

/// CPU seconds the calling thread has used so far (`CLOCK_THREAD_CPUTIME_ID`), or `None` where the clock is
/// not available.
pub fn thread_cpu_s() -> Option<f64> {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; the call only writes it.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        (rc == 0).then_some(ts.tv_sec as f64 + 1e-9 * ts.tv_nsec as f64)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// CPU seconds since `start` (a [`thread_cpu_s`] reading on this thread), if both readings exist.
pub fn since(start: Option<f64>) -> Option<f64> {
    Some((thread_cpu_s()? - start?).max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_time_advances_with_work_and_not_with_sleep() {
        let t0 = thread_cpu_s();
        assert!(
            t0.is_some(),
            "CLOCK_THREAD_CPUTIME_ID is available on Linux"
        );
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
        }
        std::hint::black_box(x);
        let worked = since(t0).unwrap();
        assert!(worked > 0.0);
        let t1 = thread_cpu_s();
        std::thread::sleep(std::time::Duration::from_millis(200));
        // Sleeping costs (almost) no CPU: far below the 0.2 s of wall time.
        assert!(since(t1).unwrap() < 0.1);
    }
}
