//! Which SIMD code path the CPU runs, decided once per process, and the lane types the hot
//! loops are written in.
//!
//! Paths, widest first: [`Level::Avx512`] (AVX-512 F/DQ/VL), [`Level::Avx2`] (AVX2 and FMA)
//! and [`Level::Portable`] (any CPU: baseline code of the target). Every hot loop is written
//! once, either as plain `#[inline(always)]` Rust compiled again inside `#[target_feature]`
//! wrappers (the compiler vectorises it for the wrapper's features), or over the lane trait
//! [`Simd`] (eight f64 or u32 lanes; [`lanes::Portable`] in plain Rust, [`avx512::Avx512`] in
//! AVX-512 intrinsics), and dispatches on [`level`]. The wrappers enable exactly the features
//! [`level`] checks: `avx512f,avx512dq,avx512vl,avx2` for [`Level::Avx512`], `avx2,fma` for
//! [`Level::Avx2`] (`#[target_feature]` takes only literals, so each wrapper spells them
//! out).
//!
//! The same bits on every path: those loops use only IEEE operations, each rounded once, in
//! the scalar definitions' order; Rust never contracts a multiply and an add into a fused
//! one, so enabling FMA changes no result (it is enabled for the code the compiler
//! generates around them, not used for arithmetic). Where an instruction's semantics differ
//! from a plain expression (min and max with NaN, truncating conversions), the portable
//! lanes spell out the instruction's rule.
//!
//! Why a small lane trait of its own rather than a crate: the kernels need the same bits on
//! every path, so each operation's rule with NaN, signed zeros and out-of-range conversions
//! must be the one the scalar definition has, operation by operation (x86 `min`/`max`
//! operand order, truncating and saturating conversions, gathers that clamp like the scalar
//! index). `wide` picks its backend at compile time only (no run-time dispatch); `pulp`
//! and `multiversion` dispatch at run time, but `pulp`'s operations are defined per backend
//! and `multiversion` only recompiles plain code; the trait here is about thirty
//! operations, each written once per backend against the rule it documents, and plain code
//! compiled again for AVX2 covers the loops that need nothing more.
//!
//! `PBVR_SIMD=avx512|avx2|neon|portable` (read once, on first use) forces a path, so that
//! one machine runs each path it supports. A path the CPU lacks is never taken: a request
//! above what the CPU has gets the widest path it has below the request (`neon` off aarch64
//! gets the portable one), and an unknown value is ignored; either way [`choice`] says so in
//! its note, and the note is written once to standard error. On aarch64 there is no
//! hand-written NEON code: `neon` names the portable path, which there is NEON code (NEON is
//! part of the aarch64 baseline, and a release build vectorises the portable lanes with it:
//! two f64 a vector, selections rather than `fmin`/`fmax`, whose NaN rule differs).

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512;
pub(crate) mod lanes;

pub(crate) use lanes::Simd;

/// A SIMD code path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    Portable,
    Avx2,
    Avx512,
}

impl Level {
    /// The name `PBVR_SIMD` takes.
    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }
}

/// The path taken and why: the widest the CPU supports, or the one `PBVR_SIMD` asked for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Choice {
    /// The path every hot loop takes.
    pub level: Level,
    /// `PBVR_SIMD` as it was set (`None` when unset or empty).
    pub requested: Option<String>,
    /// Why the path is not the one requested (an unknown value, a path the CPU lacks).
    pub note: Option<String>,
}

/// The paths this CPU supports (with this build), narrowest first: the portable one always.
pub fn supported() -> Vec<Level> {
    #[allow(unused_mut)]
    let mut out = vec![Level::Portable];
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx2") && has!("fma") {
            out.push(Level::Avx2);
        }
        if has!("avx512f") && has!("avx512dq") && has!("avx512vl") && has!("avx2") && has!("fma") {
            out.push(Level::Avx512);
        }
    }
    out
}

/// The path for a `PBVR_SIMD` value on a CPU supporting `supported` (narrowest first).
pub fn choose(request: Option<&str>, supported: &[Level]) -> Choice {
    let best = *supported.last().unwrap_or(&Level::Portable);
    let request = request.map(str::trim).filter(|r| !r.is_empty());
    let Some(r) = request else {
        return Choice { level: best, requested: None, note: None };
    };
    let name = r.to_ascii_lowercase();
    let wanted = match name.as_str() {
        "avx512" => Level::Avx512,
        "avx2" => Level::Avx2,
        // On aarch64 the portable lanes are NEON code (the baseline target has NEON); off
        // aarch64 there is no NEON path.
        "neon" | "portable" => Level::Portable,
        _ => {
            let note = format!("PBVR_SIMD={r:?} is not one of avx512, avx2, neon, portable: using {}", best.name());
            return Choice { level: best, requested: Some(r.to_string()), note: Some(note) };
        }
    };
    let level = supported.iter().copied().filter(|l| *l <= wanted).max().unwrap_or(Level::Portable);
    let neon_here = name != "neon" || cfg!(target_arch = "aarch64");
    let note = (level != wanted || !neon_here).then(|| format!("PBVR_SIMD={r} is not supported by this CPU or build (its widest path is {}): using {}", best.name(), level.name()));
    Choice { level, requested: Some(r.to_string()), note }
}

/// The path of this process: `PBVR_SIMD` and the CPU, read once.
pub fn choice() -> &'static Choice {
    static CHOICE: std::sync::OnceLock<Choice> = std::sync::OnceLock::new();
    CHOICE.get_or_init(|| {
        let request = std::env::var("PBVR_SIMD").ok();
        let c = choose(request.as_deref(), &supported());
        if let Some(note) = &c.note {
            eprintln!("pbvr: {note}");
        }
        c
    })
}

#[cfg(test)]
thread_local! {
    /// Tests run a path on their thread (one the CPU supports) to compare it with the others.
    static FORCED: std::cell::Cell<Option<Level>> = const { std::cell::Cell::new(None) };
}

/// `f` with every hot loop on this thread taking `level` (tests; `level` must be supported).
#[cfg(test)]
pub(crate) fn on_level<R>(level: Level, f: impl FnOnce() -> R) -> R {
    assert!(supported().contains(&level), "{level:?} is not supported here");
    let before = FORCED.with(|c| c.replace(Some(level)));
    let r = f();
    FORCED.with(|c| c.set(before));
    r
}

/// The path every hot loop takes ([`choice`]).
#[inline]
pub fn level() -> Level {
    #[cfg(test)]
    if let Some(l) = FORCED.with(|c| c.get()) {
        return l;
    }
    choice().level
}

/// The CPU features the paths look at that this CPU has (for the system description).
pub fn features() -> Vec<&'static str> {
    #[allow(unused_mut)]
    let mut out: Vec<&'static str> = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        macro_rules! probe {
            ($($f:tt),*) => {
                $(if has!($f) { out.push($f); })*
            };
        }
        probe!("sse2", "sse4.1", "sse4.2", "avx", "avx2", "fma", "bmi2", "avx512f", "avx512dq", "avx512vl", "avx512bw");
    }
    #[cfg(target_arch = "aarch64")]
    {
        use std::arch::is_aarch64_feature_detected as has;
        if has!("neon") {
            out.push("neon");
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_never_goes_above_the_cpu() {
        use Level::*;
        let all = [Portable, Avx2, Avx512];
        let avx2 = [Portable, Avx2];
        let none = [Portable];
        assert_eq!(choose(None, &all), Choice { level: Avx512, requested: None, note: None });
        assert_eq!(choose(Some(""), &avx2).level, Avx2);
        assert_eq!(choose(Some("avx2"), &all), Choice { level: Avx2, requested: Some("avx2".into()), note: None });
        assert_eq!(choose(Some("Portable"), &all).level, Portable);
        assert_eq!(choose(Some("portable"), &all).note, None);
        // Above the CPU: the widest below the request, with a note.
        let c = choose(Some("avx512"), &avx2);
        assert_eq!(c.level, Avx2);
        assert!(c.note.as_deref().unwrap().contains("not supported"), "{c:?}");
        assert_eq!(choose(Some("avx2"), &none).level, Portable);
        // NEON: the portable lanes (NEON code on aarch64 only).
        let c = choose(Some("neon"), &all);
        assert_eq!(c.level, Portable);
        assert_eq!(c.note.is_some(), !cfg!(target_arch = "aarch64"), "{c:?}");
        // Unknown: ignored (the widest), with a note naming the value.
        let c = choose(Some("sse9"), &avx2);
        assert_eq!(c.level, Avx2);
        assert!(c.note.as_deref().unwrap().contains("\"sse9\""), "{c:?}");
    }

    #[test]
    fn the_supported_paths_match_the_features() {
        let s = supported();
        assert_eq!(s[0], Level::Portable);
        let f = features();
        assert_eq!(s.contains(&Level::Avx2), f.contains(&"avx2") && f.contains(&"fma"));
        assert_eq!(s.contains(&Level::Avx512), f.contains(&"avx512f") && f.contains(&"avx512dq") && f.contains(&"avx512vl") && s.contains(&Level::Avx2));
        for l in s {
            assert_eq!(on_level(l, level), l);
        }
    }
}
