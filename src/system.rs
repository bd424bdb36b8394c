//! What the machine offers: the memory available to a new allocation.
//!
//! Builders use it to refuse, with an error, a configuration whose weights
//! cannot fit, instead of letting the allocation abort the process.

/// Memory the machine has available now, from /proc/meminfo (None elsewhere).
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}
