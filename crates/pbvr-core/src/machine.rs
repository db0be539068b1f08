//! The machine pbvr runs on, read once: its data cache sizes (which size the renderer's
//! binning chunks and batches and the sampler's batches), its threads and its SIMD path.
//!
//! Cache sizes come from Linux's sysfs (`/sys/devices/system/cpu/cpu0/cache/index*/`), else
//! from the CPU's own description (x86-64 `cpuid` leaf 4, or 0x8000001D on AMD), else from
//! constants (32 KiB, 512 KiB, 8 MiB). `PBVR_CACHE_L2` (bytes, or with a `K` or `M` suffix)
//! replaces the L2 size that the derived sizes use, so that a machine can emulate a smaller
//! cache (benchmarks of the derived sizes); the value read is still reported.

/// Per-core L1 data and L2 cache, and the L3 (shared) cache, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Caches {
    pub l1d: usize,
    pub l2: usize,
    pub l3: usize,
    /// Where they were read: `"sysfs"`, `"cpuid"` or `"defaults"`.
    pub source: &'static str,
}

/// The constants used where nothing can be read.
pub const DEFAULT_CACHES: Caches = Caches { l1d: 32 << 10, l2: 512 << 10, l3: 8 << 20, source: "defaults" };

/// This machine's caches (read once).
pub fn caches() -> Caches {
    static CACHES: std::sync::OnceLock<Caches> = std::sync::OnceLock::new();
    *CACHES.get_or_init(|| sysfs_caches(std::path::Path::new("/sys/devices/system/cpu/cpu0/cache")).or_else(cpuid_caches).unwrap_or(DEFAULT_CACHES))
}

/// The L2 size the derived sizes use: `PBVR_CACHE_L2` if set and valid, else [`caches`]'s.
pub fn l2_budget() -> usize {
    static L2: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *L2.get_or_init(|| std::env::var("PBVR_CACHE_L2").ok().and_then(|v| parse_size(&v)).filter(|&b| b >= 4096).unwrap_or(caches().l2))
}

/// The threads available to this process (affinity and cgroup quota included).
pub fn threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// `"32K"`, `"1024K"`, `"32M"`, `"65536"` (sysfs's forms, and `PBVR_CACHE_L2`'s) in bytes.
pub fn parse_size(text: &str) -> Option<usize> {
    let t = text.trim();
    let (digits, unit) = match t.char_indices().find(|(_, c)| !c.is_ascii_digit()) {
        Some((i, _)) => t.split_at(i),
        None => (t, ""),
    };
    let n: usize = digits.parse().ok()?;
    let scale = match unit.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 1,
        "K" | "KB" | "KIB" => 1 << 10,
        "M" | "MB" | "MIB" => 1 << 20,
        "G" | "GB" | "GIB" => 1 << 30,
        _ => return None,
    };
    n.checked_mul(scale).filter(|&b| b > 0)
}

/// The caches listed under `dir` (sysfs layout: `index*/{level,type,size}`), if L1 data and
/// L2 are among them (L3 is 0 where there is none).
pub fn sysfs_caches(dir: &std::path::Path) -> Option<Caches> {
    let (mut l1d, mut l2, mut l3) = (0, 0, 0);
    for entry in std::fs::read_dir(dir).ok()?.flatten() {
        if !entry.file_name().to_string_lossy().starts_with("index") {
            continue;
        }
        let read = |f: &str| std::fs::read_to_string(entry.path().join(f)).ok();
        let (Some(level), Some(ty), Some(size)) = (read("level"), read("type"), read("size")) else { continue };
        let Some(size) = parse_size(&size) else { continue };
        match (level.trim(), ty.trim()) {
            ("1", "Data" | "Unified") => l1d = size,
            ("2", "Unified" | "Data") => l2 = size,
            ("3", "Unified" | "Data") => l3 = size,
            _ => {}
        }
    }
    (l1d > 0 && l2 > 0).then_some(Caches { l1d, l2, l3, source: "sysfs" })
}

/// The caches from `cpuid`'s deterministic cache parameters (leaf 4; AMD's 0x8000001D).
#[cfg(target_arch = "x86_64")]
fn cpuid_caches() -> Option<Caches> {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    // (cpuid exists on every x86-64 CPU; leaves beyond the maximum are not queried.)
    {
        let vendor = __cpuid(0);
        let amd = vendor.ebx == 0x6874_7541; // "Auth" of "AuthenticAMD"
        let leaf = if amd {
            if __cpuid(0x8000_0000).eax < 0x8000_001D {
                return None;
            }
            0x8000_001D
        } else {
            if vendor.eax < 4 {
                return None;
            }
            4
        };
        let (mut l1d, mut l2, mut l3) = (0, 0, 0);
        for i in 0..16 {
            let r = __cpuid_count(leaf, i);
            let ty = r.eax & 0x1F; // 0 none, 1 data, 2 instruction, 3 unified
            if ty == 0 {
                break;
            }
            let level = (r.eax >> 5) & 0x7;
            let ways = ((r.ebx >> 22) & 0x3FF) as usize + 1;
            let partitions = ((r.ebx >> 12) & 0x3FF) as usize + 1;
            let line = (r.ebx & 0xFFF) as usize + 1;
            let sets = r.ecx as usize + 1;
            let size = ways * partitions * line * sets;
            match (level, ty) {
                (1, 1 | 3) => l1d = size,
                (2, 1 | 3) => l2 = size,
                (3, 1 | 3) => l3 = size,
                _ => {}
            }
        }
        (l1d > 0 && l2 > 0).then_some(Caches { l1d, l2, l3, source: "cpuid" })
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn cpuid_caches() -> Option<Caches> {
    None
}

/// `2^floor(log2 n)` (1 for 0).
fn pow2_floor(n: usize) -> usize {
    if n == 0 {
        1
    } else {
        1 << (usize::BITS - 1 - n.leading_zeros())
    }
}

// The sizes below grow with the L2 budget from floors measured on a 512 KiB-L2 AMD EPYC
// (Zen 3) against the values tuned on a 2 MiB-L2 Xeon: smaller chunks and batches for the
// smaller cache gave no gain there (single-thread CPU time of examples/sample_pass.rs and
// render_synthetic.rs with PBVR_CACHE_L2 = 128K, 512K, 2M, 8M: the 2M sizes 3-8% faster,
// about the noise), so the floors are the 2 MiB values and only larger caches raise them.

/// Particles per binning chunk of the tiled renderer: a chunk's particles, its records and
/// their sorted copy (about 64 bytes a particle) in the L2 budget: a power of two within
/// `2^15..=2^16`.
pub fn render_chunk() -> usize {
    pow2_floor(l2_budget() / 64).clamp(1 << 15, 1 << 16)
}

/// Cells whose count blocks the exact sampler draws together (their plans and count
/// blocks): one per 4 KiB of the L2 budget, a power of two within `512..=2048`.
pub fn sampler_batch_cells() -> usize {
    pow2_floor(l2_budget() / 4096).clamp(512, 2048)
}

/// Random blocks the exact sampler computes at once (20 bytes each with their groups): one
/// per 512 bytes of the L2 budget, a power of two within `4096..=16384`.
pub fn sampler_lanes() -> usize {
    pow2_floor(l2_budget() / 512).clamp(4096, 16384)
}

/// The sizes derived from the caches, by name.
pub fn sizes() -> Vec<(&'static str, usize)> {
    vec![("render_chunk", render_chunk()), ("sampler_batch_cells", sampler_batch_cells()), ("sampler_lanes", sampler_lanes())]
}

/// What the system description holds (the binding's `system_info`).
#[derive(Clone, Debug)]
pub struct System {
    pub simd: crate::simd::Choice,
    /// Paths this CPU supports, narrowest first.
    pub supported: Vec<crate::simd::Level>,
    pub features: Vec<&'static str>,
    pub caches: Caches,
    /// The L2 size the derived sizes use ([`l2_budget`]).
    pub l2_budget: usize,
    /// The sizes derived from the L2 budget ([`sizes`]).
    pub sizes: Vec<(&'static str, usize)>,
    pub threads: usize,
    pub arch: &'static str,
}

pub fn system() -> System {
    System {
        simd: crate::simd::choice().clone(),
        supported: crate::simd::supported(),
        features: crate::simd::features(),
        caches: caches(),
        l2_budget: l2_budget(),
        sizes: sizes(),
        threads: threads(),
        arch: std::env::consts::ARCH,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_in_sysfs_forms() {
        assert_eq!(parse_size("32K\n"), Some(32 << 10));
        assert_eq!(parse_size("1024K"), Some(1 << 20));
        assert_eq!(parse_size("32M"), Some(32 << 20));
        assert_eq!(parse_size("65536"), Some(65536));
        assert_eq!(parse_size(" 2 MiB "), Some(2 << 20));
        for bad in ["", "K", "0", "-1K", "12Q", "1.5M", "99999999999999999999999G"] {
            assert_eq!(parse_size(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn derived_sizes_are_powers_of_two_in_range() {
        assert_eq!([0, 1, 2, 3, 4, 1023, 1024].map(pow2_floor), [1, 1, 2, 2, 4, 512, 1024]);
        for (name, v) in sizes() {
            assert!(v.is_power_of_two(), "{name} {v}");
        }
        assert!((1 << 15..=1 << 16).contains(&render_chunk()));
        assert!((512..=2048).contains(&sampler_batch_cells()));
        assert!((4096..=16384).contains(&sampler_lanes()));
    }

    #[test]
    fn sysfs_caches_are_read_by_level_and_type() {
        let dir = std::env::temp_dir().join(format!("pbvr-cache-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for (i, level, ty, size) in [(0, "1", "Data", "48K"), (1, "1", "Instruction", "32K"), (2, "2", "Unified", "1280K"), (3, "3", "Unified", "54M")] {
            let d = dir.join(format!("index{i}"));
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("level"), format!("{level}\n")).unwrap();
            std::fs::write(d.join("type"), format!("{ty}\n")).unwrap();
            std::fs::write(d.join("size"), format!("{size}\n")).unwrap();
        }
        std::fs::create_dir_all(dir.join("uevent_dir")).unwrap();
        assert_eq!(sysfs_caches(&dir), Some(Caches { l1d: 48 << 10, l2: 1280 << 10, l3: 54 << 20, source: "sysfs" }));
        // Without an L2: not a description.
        std::fs::remove_dir_all(dir.join("index2")).unwrap();
        assert_eq!(sysfs_caches(&dir), None);
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(sysfs_caches(std::path::Path::new("/nonexistent/pbvr")), None);
    }

    /// This machine's caches, whichever way they were read, are plausible ones.
    #[test]
    fn this_machines_caches_are_plausible() {
        let c = caches();
        assert!((8 << 10..=4 << 20).contains(&c.l1d), "{c:?}");
        assert!(c.l2 >= c.l1d && c.l2 <= 256 << 20, "{c:?}");
        assert!(c.l3 == 0 || c.l3 >= c.l2 / 4, "{c:?}");
        #[cfg(target_arch = "x86_64")]
        if let (Some(s), Some(q)) = (sysfs_caches(std::path::Path::new("/sys/devices/system/cpu/cpu0/cache")), cpuid_caches()) {
            // Two independent readings agree on the per-core caches.
            assert_eq!((s.l1d, s.l2), (q.l1d, q.l2), "sysfs {s:?}, cpuid {q:?}");
        }
        assert!(threads() >= 1);
    }
}
