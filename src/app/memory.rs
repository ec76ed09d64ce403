//! The memory a benchmark's engine holds: the growth of the process's resident set while the engine is built
//! and warmed up (MODEL-independent bookkeeping; issue #8 asks for memory per grain beside the rates).
//!
//! Resident memory, not the sizes of the engine's arrays, so that Rapier's own structures count too. The
//! figure is approximate: memory freed earlier in the process and reused by the engine is not counted, and
//! memory the engine freed before the end of its warm-up is not either. Large arrays are mapped and returned to
//! the system on their own, so for the benchmark heaps the growth is that of the engine's live data.

/// The process's resident set in bytes (`VmRSS` of `/proc/self/status`); `None` where the system does not
/// say it (off Linux).
pub fn resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    vm_rss(&status)
}

/// `VmRSS` of a `/proc/<pid>/status` text, in bytes.
fn vm_rss(status: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let mut words = line["VmRSS:".len()..].split_whitespace();
    let kb: u64 = words.next()?.parse().ok()?;
    (words.next() == Some("kB")).then_some(kb * 1024)
}

/// Runs `build` and returns its result with the growth of the resident set meanwhile (`None` off Linux).
pub fn grown_by<T, E>(build: impl FnOnce() -> Result<T, E>) -> Result<(T, Option<u64>), E> {
    let before = resident_bytes();
    let value = build()?;
    let grown = resident_bytes()
        .zip(before)
        .map(|(after, before)| after.saturating_sub(before));
    Ok((value, grown))
}

/// Bytes per grain (free and fixed) of `bytes` held for `grains` grains.
pub fn per_grain(bytes: Option<u64>, grains: usize) -> Option<f64> {
    bytes
        .filter(|_| grains > 0)
        .map(|b| b as f64 / grains as f64)
}

/// A bytes-per-grain figure for a table: whole bytes, or `-` where unknown.
pub fn table_cell(bytes_per_grain: Option<f64>) -> String {
    bytes_per_grain.map_or_else(|| "-".into(), |b| format!("{b:.0}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vm_rss_is_read_in_kilobytes() {
        let status = "Name:\tgranpile\nVmPeak:\t  99999 kB\nVmRSS:\t   12345 kB\nThreads:\t1\n";
        assert_eq!(vm_rss(status), Some(12345 * 1024));
        assert_eq!(vm_rss("VmRSS:\t12 MB\n"), None);
        assert_eq!(vm_rss("Name:\tx\n"), None);
    }

    #[test]
    fn a_live_allocation_is_counted() {
        if !cfg!(target_os = "linux") {
            // Off Linux the figure is absent: nothing to measure.
            assert_eq!(resident_bytes(), None);
            return;
        }
        let size = 128 << 20;
        let (block, grown) = grown_by(|| Ok::<_, ()>(vec![1u8; size])).unwrap();
        // Every page written, so resident: the block, less what other tests of this process may free
        // meanwhile (they hold a few MB at most).
        assert!(grown.unwrap() as f64 >= 0.9 * size as f64, "{grown:?}");
        assert_eq!(block.len(), size);
        assert_eq!(per_grain(Some(1000), 8), Some(125.0));
        assert_eq!(per_grain(Some(1000), 0), None);
    }
}
