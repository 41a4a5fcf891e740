//! What host memory the machine gives this process, and what a run takes of it per particle.
//! Below the scene language and the backends, which both check against it: `scene::validate`
//! refuses a scene whose particles the host cannot hold (labelled at its resolution, before any
//! lattice is generated), `backend::create` the CPU backend's larger working set.

/// Estimated working set of one particle on the CPU backend \[bytes\]: state, sort buffers and
/// neighbour ranges, generously rounded up. The CPU backend checks it when it is built
/// (`backend::create_from`), and `sph check` reports it.
pub const BYTES_PER_PARTICLE: u64 = 256;

/// What every backend holds on the host per particle \[bytes\]: the initial state (position,
/// velocity, acceleration, id: 40 B) while it is handed over, and the copy an output or the final
/// summary downloads, rounded up. The CUDA backend's working set is on the device (docs/cuda.md),
/// so a scene is checked against this; the CPU backend's larger one is checked when it is built.
/// Measured: 44 B per particle of host high-water mark for 527M particles on the CUDA backend
/// (docs/cuda.md).
pub const HOST_BYTES_PER_PARTICLE: u64 = 128;

/// A byte count for messages: `250.2 KiB`, `3.0 GiB`.
pub fn bytes(b: f64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = b;
    let mut unit = 0;
    while value >= 1024.0 && unit < UNITS.len() - 1 {
        value /= 1024.0;
        unit += 1;
    }
    format!("{value:.1} {}", UNITS[unit])
}

/// The host memory this process may still take \[bytes\]: the least of MemAvailable
/// (/proc/meminfo), the room in its memory cgroup and under its soft rlimits; `None` when none
/// is readable.
pub fn available() -> Option<u64> {
    let read = |path: &str| std::fs::read_to_string(path).ok();
    let cgroup = read("/proc/self/cgroup").and_then(|c| cgroup_room(&c, |path| read(path)));
    let limits = read("/proc/self/limits").zip(read("/proc/self/status"));
    let rlimit = limits.and_then(|(limits, status)| rlimit_room(&limits, &status));
    read("/proc/meminfo").and_then(|m| meminfo_available(&m)).into_iter().chain(cgroup).chain(rlimit).min()
}

/// `MemAvailable` of /proc/meminfo \[bytes\].
fn meminfo_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The room left under the soft limits of address space and data size (/proc/self/limits)
/// above what the process maps already (`VmSize`, `VmData` of /proc/self/status) \[bytes\].
fn rlimit_room(limits: &str, status: &str) -> Option<u64> {
    let limit = |name: &str| -> Option<u64> {
        let rest = limits.lines().find_map(|l| l.strip_prefix(name))?;
        rest.split_whitespace().next()?.parse().ok()
    };
    let used = |field: &str| -> u64 {
        let kib = status.lines().find_map(|l| l.strip_prefix(field)).and_then(|r| r.split_whitespace().next());
        kib.and_then(|k| k.parse::<u64>().ok()).unwrap_or(0) * 1024
    };
    [
        limit("Max address space").map(|l| l.saturating_sub(used("VmSize:"))),
        limit("Max data size").map(|l| l.saturating_sub(used("VmData:"))),
    ]
    .into_iter()
    .flatten()
    .min()
}

/// The room left in the process's memory cgroup, v2 (`memory.max` - `memory.current`) or v1
/// (`memory.limit_in_bytes` - `memory.usage_in_bytes`), from /proc/self/cgroup and a reader of
/// the cgroup files; none without a limit \[bytes\].
fn cgroup_room(cgroup: &str, read: impl Fn(&str) -> Option<String>) -> Option<u64> {
    let number = |path: String| read(&path).and_then(|t| t.trim().parse::<u64>().ok());
    for line in cgroup.lines() {
        let mut parts = line.splitn(3, ':');
        let (_, controllers, path) = (parts.next()?, parts.next()?, parts.next()?);
        let (limit, usage) = if controllers.is_empty() {
            (format!("/sys/fs/cgroup{path}/memory.max"), format!("/sys/fs/cgroup{path}/memory.current"))
        } else if controllers.split(',').any(|c| c == "memory") {
            let dir = format!("/sys/fs/cgroup/memory{path}");
            (format!("{dir}/memory.limit_in_bytes"), format!("{dir}/memory.usage_in_bytes"))
        } else {
            continue;
        };
        // A "max" (v2) or a page-rounded i64::MAX (v1) is no limit.
        if let Some(limit) = number(limit).filter(|&l| l < 1 << 62) {
            return Some(limit.saturating_sub(number(usage).unwrap_or(0)));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_memory_limits_of_rlimits_and_cgroups_count() {
        let limits = "Limit  Soft Limit  Hard Limit  Units\nMax data size  unlimited  unlimited  bytes\n\
                      Max address space  4294967296  unlimited  bytes\n";
        let status = "VmSize:\t 1048576 kB\nVmData:\t 4096 kB\n";
        assert_eq!(rlimit_room(limits, status), Some((4 << 30) - (1 << 30)), "address space minus VmSize");
        assert_eq!(rlimit_room("Max address space  unlimited  unlimited  bytes\n", status), None);
        let files = |path: &str| match path {
            "/sys/fs/cgroup/memory/job/memory.limit_in_bytes" => Some("2147483648\n".to_string()),
            "/sys/fs/cgroup/memory/job/memory.usage_in_bytes" => Some("536870912\n".to_string()),
            "/sys/fs/cgroup/slice/memory.max" => Some("max\n".to_string()),
            "/sys/fs/cgroup/v2/memory.max" => Some("1073741824\n".to_string()),
            "/sys/fs/cgroup/v2/memory.current" => Some("1024\n".to_string()),
            _ => None,
        };
        assert_eq!(cgroup_room("4:memory:/job\n0::/\n", files), Some(3 << 29), "v1: limit minus usage");
        assert_eq!(cgroup_room("0::/slice\n", files), None, "v2 without a limit");
        assert_eq!(cgroup_room("0::/v2\n", files), Some((1 << 30) - 1024));
        assert_eq!(cgroup_room("9:pids:/job\n", files), None, "no memory controller");
    }

    #[test]
    fn bytes_are_human() {
        assert_eq!(bytes(512.0), "512.0 B");
        assert_eq!(bytes(3.0 * 1024.0 * 1024.0 * 1024.0), "3.0 GiB");
    }

    #[test]
    fn available_reads_proc() {
        if std::path::Path::new("/proc/meminfo").exists() {
            assert!(available().is_some_and(|b| b > 0));
        }
    }
}
