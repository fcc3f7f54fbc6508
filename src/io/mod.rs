//! Image I/O: [`read`] for inputs, [`write`] for layers, views and reports.

pub mod read;
pub mod write;

pub use read::{read_image, InputImage, InputInfo, ReadOptions, SampleRule};

/// Half of the machine's physical memory (8 GiB when it cannot be read).
pub fn default_max_memory_mib() -> u64 {
    let total_kib = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| {
                    l.split_whitespace()
                        .nth(1)
                        .and_then(|v| v.parse::<u64>().ok())
                })
        })
        .unwrap_or(16 << 20);
    total_kib / 1024 / 2
}
