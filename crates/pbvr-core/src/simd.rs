//! Which SIMD code path the CPU runs, decided once per process.
//!
//! Hot loops (shading codes, footprint classification, Philox lanes) are written once as
//! portable `#[inline(always)]` Rust and compiled again inside `#[target_feature]` wrappers;
//! they dispatch on [`level`]. The wrappers enable exactly the features [`level`] checks:
//! `avx512f,avx512dq,avx512vl,avx2` for [`Level::Avx512`], `avx2` for [`Level::Avx2`]
//! (`#[target_feature]` takes only literals, so each wrapper spells them out). Only IEEE
//! operations without contraction are used in those loops, so every path gives the same bits.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Level {
    Avx512,
    Avx2,
    Portable,
}

/// The widest path this CPU supports (detected on first use).
pub(crate) fn level() -> Level {
    static LEVEL: std::sync::OnceLock<Level> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx512f") && has!("avx512dq") && has!("avx512vl") && has!("avx2") {
                return Level::Avx512;
            }
            if has!("avx2") {
                return Level::Avx2;
            }
        }
        Level::Portable
    })
}
