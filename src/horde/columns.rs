//! Weight storage: a zeroed buffer (f32 weights, or the f16 bit patterns of
//! the 16-bit store) that, where the operating system offers them, lives on
//! 2 MiB pages.
//!
//! A step reads and writes a few hundred columns scattered over a block's
//! weights. On 4 KiB pages nearly every column costs a TLB miss and a page
//! walk, which at hundreds of thousands of demons costs more than the data
//! itself; on 2 MiB pages a block's weights need a handful of TLB entries.
//! On Linux large buffers are mapped directly and marked for transparent
//! huge pages (`madvise`); everywhere else, and for small buffers, this is a
//! plain `Vec<f32>`. A buffer a little short of whole huge pages is mapped
//! up to the next one (at most [`ROUND_UP_WASTE`] of it wasted): a block just
//! under 2 MiB on small pages would otherwise cost a TLB miss per column.

use std::ops::{Deref, DerefMut};

/// Buffers at least this large are mapped on their own (Linux).
#[cfg(target_os = "linux")]
const MAP_FROM: usize = 1 << 20;
/// The largest share of a mapping rounded up to whole huge pages that may lie
/// beyond the buffer.
#[cfg(target_os = "linux")]
const ROUND_UP_WASTE: f64 = 0.125;
#[cfg(target_os = "linux")]
const HUGE_PAGE: usize = 2 << 20;

/// What a buffer may hold: plain numbers whose all-zero bit pattern is 0.
pub(crate) trait Element: Copy + Default + Send + Sync + 'static {}
impl Element for f32 {}
impl Element for u16 {}

/// A zeroed, fixed-length buffer.
pub(crate) struct Columns<T: Element = f32> {
    storage: Storage<T>,
}

enum Storage<T: Element> {
    Heap(Vec<T>),
    #[cfg(target_os = "linux")]
    Mapped(Mapping<T>),
}

/// An anonymous private mapping of `len` elements, 2 MiB-aligned.
#[cfg(target_os = "linux")]
struct Mapping<T> {
    ptr: std::ptr::NonNull<T>,
    len: usize,
    bytes: usize,
}

// SAFETY: a Mapping owns its memory exclusively, like a Vec.
#[cfg(target_os = "linux")]
unsafe impl<T: Send> Send for Mapping<T> {}
// SAFETY: shared access is read-only through `&[T]`.
#[cfg(target_os = "linux")]
unsafe impl<T: Sync> Sync for Mapping<T> {}

#[cfg(target_os = "linux")]
impl<T: Element> Mapping<T> {
    fn new(len: usize) -> Option<Mapping<T>> {
        let size = std::mem::size_of::<T>();
        // Whole huge pages where that wastes little; otherwise whole small
        // pages, and a last part shorter than 2 MiB stays on small pages
        // rather than take (and make resident) a whole huge one.
        // SAFETY: sysconf has no preconditions.
        let page = usize::try_from(unsafe { libc::sysconf(libc::_SC_PAGESIZE) })
            .unwrap_or(4096)
            .max(1);
        let huge = (len * size).div_ceil(HUGE_PAGE) * HUGE_PAGE;
        let bytes = if (huge - len * size) as f64 <= ROUND_UP_WASTE * huge as f64 {
            huge
        } else {
            (len * size).div_ceil(page) * page
        };
        let span = bytes + HUGE_PAGE;
        // SAFETY: an anonymous mapping with no address hint; the result is checked.
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                span,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if base == libc::MAP_FAILED {
            return None;
        }
        // Keep the 2 MiB-aligned part and give back the slack on either side.
        let start = (base as usize).div_ceil(HUGE_PAGE) * HUGE_PAGE;
        let head = start - base as usize;
        let tail = span - head - bytes;
        // SAFETY: both ranges lie inside the mapping just made and are not used.
        unsafe {
            if head > 0 {
                libc::munmap(base, head);
            }
            if tail > 0 {
                libc::munmap((start + bytes) as *mut libc::c_void, tail);
            }
            // A hint: without transparent huge pages this changes nothing.
            libc::madvise(start as *mut libc::c_void, bytes, libc::MADV_HUGEPAGE);
        }
        Some(Mapping {
            ptr: std::ptr::NonNull::new(start as *mut T)?,
            len,
            bytes,
        })
    }
}

#[cfg(target_os = "linux")]
impl<T> Drop for Mapping<T> {
    fn drop(&mut self) {
        // SAFETY: the range is exactly the mapping this value owns.
        unsafe {
            libc::munmap(self.ptr.as_ptr().cast(), self.bytes);
        }
    }
}

impl<T: Element> Columns<T> {
    /// `len` zeros.
    pub fn zeroed(len: usize) -> Columns<T> {
        #[cfg(target_os = "linux")]
        if len * std::mem::size_of::<T>() >= MAP_FROM
            && let Some(m) = Mapping::new(len)
        {
            return Columns {
                storage: Storage::Mapped(m),
            };
        }
        Columns {
            storage: Storage::Heap(vec![T::default(); len]),
        }
    }

    /// Writes every page of the buffer once (its own values back), so that
    /// none is left to be faulted in by a later step.
    pub fn make_resident(&mut self) {
        let per_page = 4096 / std::mem::size_of::<T>();
        for i in (0..self.len()).step_by(per_page) {
            let p: *mut T = &mut self[i];
            // SAFETY: `p` points at an element of this buffer, borrowed mutably;
            // volatile so that writing a value back is not optimised away.
            unsafe { std::ptr::write_volatile(p, std::ptr::read_volatile(p)) };
        }
    }
}

impl<T: Element> Deref for Columns<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        match &self.storage {
            Storage::Heap(v) => v,
            // SAFETY: the mapping holds `len` initialised (zero-filled) f32 and lives as long as self.
            #[cfg(target_os = "linux")]
            Storage::Mapped(m) => unsafe { std::slice::from_raw_parts(m.ptr.as_ptr(), m.len) },
        }
    }
}

impl<T: Element> DerefMut for Columns<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        match &mut self.storage {
            Storage::Heap(v) => v,
            // SAFETY: as in `deref`, and `&mut self` makes the access unique.
            #[cfg(target_os = "linux")]
            Storage::Mapped(m) => unsafe { std::slice::from_raw_parts_mut(m.ptr.as_ptr(), m.len) },
        }
    }
}

impl<T: Element> std::fmt::Debug for Columns<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Columns({} x {} bytes)",
            self.len(),
            std::mem::size_of::<T>()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_and_small_buffers_start_at_zero_and_hold_what_is_written() {
        for len in [0, 3, 1 << 20, (3 << 20) + 5] {
            let mut c = Columns::<f32>::zeroed(len);
            assert_eq!(c.len(), len);
            assert!(c.iter().all(|&v| v == 0.0));
            for (i, v) in c.iter_mut().enumerate() {
                *v = i as f32;
            }
            assert!(c.iter().enumerate().all(|(i, &v)| v == i as f32));
        }
    }
}
