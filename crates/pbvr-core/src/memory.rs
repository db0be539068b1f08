//! Large buffers on transparent huge pages.
//!
//! A particle set takes 20 bytes a particle, and every sampling pass writes its particles
//! twice (the chunks' sinks, then the member-ordered arrays) into memory the process has
//! not touched yet: with 4 KiB pages that is one page fault and one page clear per 4 KiB,
//! about a tenth of a pass's time (perf: `exc_page_fault`, `clear_page_erms`). Where the
//! system leaves transparent huge pages to the program (`madvise` mode, the common default),
//! asking for them on the large buffers makes those faults 512 times rarer. The advice
//! changes no value, only how the kernel backs the memory; elsewhere it is a no-op.

/// Below this many bytes a buffer is left alone (it would not fill a huge page).
const MIN_BYTES: usize = 4 << 20;

/// Advise the kernel to back the capacity of `v` with huge pages (if it is large).
pub(crate) fn advise_huge<T>(v: &Vec<T>) {
    advise_range(v.as_ptr() as usize, v.capacity() * std::mem::size_of::<T>());
}

#[cfg(target_os = "linux")]
fn advise_range(start: usize, len: usize) {
    if len < MIN_BYTES {
        return;
    }
    // madvise takes page-aligned ranges: the whole pages inside the buffer.
    const PAGE: usize = 4096;
    let (lo, hi) = (start.next_multiple_of(PAGE), (start + len) / PAGE * PAGE);
    if hi > lo {
        // SAFETY: [lo, hi) lies inside the live allocation of the vector; MADV_HUGEPAGE
        // changes no content and no protection. A refusal (no THP support) is harmless.
        unsafe {
            libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE);
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn advise_range(_start: usize, _len: usize) {}

/// `Vec::with_capacity`, on huge pages if large.
pub(crate) fn with_capacity<T>(n: usize) -> Vec<T> {
    let v = Vec::with_capacity(n);
    advise_huge(&v);
    v
}

/// Make room for one more element of `v`, doubling its capacity (on huge pages if large):
/// for the push paths of buffers that grow to many megabytes.
#[inline]
pub(crate) fn reserve_one<T>(v: &mut Vec<T>) {
    if v.len() == v.capacity() {
        grow(v);
    }
}

#[cold]
#[inline(never)]
fn grow<T>(v: &mut Vec<T>) {
    v.reserve(v.capacity().max(1024));
    advise_huge(v);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The advice keeps the contents and the capacity: a large buffer filled, grown and
    /// read back.
    #[test]
    fn advised_buffers_keep_their_values() {
        let n = (MIN_BYTES / 4) * 3 + 5;
        let mut v: Vec<u32> = with_capacity(n);
        assert!(v.capacity() >= n);
        for i in 0..2 * n as u32 {
            reserve_one(&mut v);
            assert!(v.capacity() > v.len());
            v.push(i.wrapping_mul(2_654_435_761));
        }
        assert!(v.iter().enumerate().all(|(i, &x)| x == (i as u32).wrapping_mul(2_654_435_761)));
        let small: Vec<u8> = with_capacity(10);
        assert!(small.capacity() >= 10);
    }
}
