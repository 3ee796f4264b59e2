//! The programs' global allocator: the system's, asking for transparent huge pages for large blocks.
//!
//! A CG step sweeps vectors of tens of MB (GB at 1M particles) and gathers from them in scattered
//! order. On 4 KiB pages most of those reads miss the TLB, and the first touch of every page is a fault.
//! Where the kernel gives transparent huge pages on request (`/sys/kernel/mm/transparent_hugepage/enabled`
//! is `madvise`, Debian's default, or `always`), each block of at least [`FROM`] bytes is a mapping of
//! its own at a 2 MiB boundary, advised `MADV_HUGEPAGE` (which is how the C library maps a large block,
//! less the advice; the kernel zeroes it, so a zeroed block costs no second write). Only the speed
//! changes: the bytes and every result are the same. A kernel without huge pages refuses the advice,
//! and the block stays on small pages.
//!
//! The binary and the Python module install it with `#[global_allocator]`. It is not the library's
//! choice, so the tests run on the system allocator.

use std::alloc::{GlobalAlloc, Layout, System};

/// The transparent huge page of x86-64 and aarch64 with 4 KiB base pages.
pub const HUGE_PAGE: usize = 2 << 20;

/// Blocks from this size on get huge pages. Below it, the vectors are too small for the TLB to matter,
/// and the 2 MiB alignment would waste address space on every small block.
pub const FROM: usize = 4 << 20;

/// [`System`], but blocks of at least [`FROM`] bytes are mappings at a [`HUGE_PAGE`] boundary, advised huge.
#[derive(Clone, Copy, Debug, Default)]
pub struct HugePages;

/// Whether a block is one of ours: large, and aligned no more strictly than a page (every Rust type is).
fn ours(layout: Layout) -> bool {
    cfg!(target_os = "linux") && layout.size() >= FROM && layout.align() <= PAGE
}

/// The base page of x86-64 and aarch64 Linux, to which `mmap` aligns.
const PAGE: usize = 4096;

/// The length of the mapping that holds `size` bytes: whole pages.
fn mapped(size: usize) -> usize {
    size.div_ceil(PAGE) * PAGE
}

/// A fresh anonymous mapping of `size` bytes at a huge-page boundary, advised huge; null if refused.
/// The kernel hands it out zeroed.
#[cfg(target_os = "linux")]
fn map(size: usize) -> *mut u8 {
    let len = mapped(size);
    let Some(padded) = len.checked_add(HUGE_PAGE) else {
        return std::ptr::null_mut();
    };
    // SAFETY: an anonymous private mapping at an address of the kernel's choice; no memory is touched.
    let raw = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            padded,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
            -1,
            0,
        )
    };
    if raw == libc::MAP_FAILED {
        return std::ptr::null_mut();
    }
    let start = raw as usize;
    let aligned = start.next_multiple_of(HUGE_PAGE);
    // SAFETY: the head `[start, aligned)` and the tail past `aligned + len` are whole pages of the mapping
    // just made, which nothing else refers to.
    unsafe {
        if aligned > start {
            libc::munmap(raw, aligned - start);
        }
        let tail = start + padded - (aligned + len);
        if tail > 0 {
            libc::munmap((aligned + len) as *mut libc::c_void, tail);
        }
        // Errors are ignored: a kernel without huge pages leaves the block on small pages.
        libc::madvise(aligned as *mut libc::c_void, len, libc::MADV_HUGEPAGE);
    }
    aligned as *mut u8
}

#[cfg(not(target_os = "linux"))]
fn map(_: usize) -> *mut u8 {
    unreachable!("`ours` is false off Linux")
}

/// Returns a block of [`map`] to the kernel.
#[cfg(target_os = "linux")]
fn unmap(block: *mut u8, size: usize) {
    // SAFETY: `block` is the start of a mapping of `mapped(size)` bytes made by `map`, no longer used.
    unsafe {
        libc::munmap(block.cast(), mapped(size));
    }
}

#[cfg(not(target_os = "linux"))]
fn unmap(_: *mut u8, _: usize) {
    unreachable!("`ours` is false off Linux")
}

// SAFETY: a block of at least `FROM` bytes (page alignment or less asked) is a mapping of its own, at a
// huge-page boundary, which satisfies any alignment up to a page, zeroed by the kernel, and is unmapped
// with the size it was made with; every other block is `System`'s, with the caller's layout.
unsafe impl GlobalAlloc for HugePages {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ours(layout) {
            return map(layout.size());
        }
        // SAFETY: the caller's layout, forwarded.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if ours(layout) {
            return map(layout.size());
        }
        // SAFETY: the caller's layout, forwarded.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, block: *mut u8, layout: Layout) {
        if ours(layout) {
            return unmap(block, layout.size());
        }
        // SAFETY: `block` came from `System` with this layout.
        unsafe { System.dealloc(block, layout) }
    }

    unsafe fn realloc(&self, block: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: the caller guarantees that `new_size`, rounded up to `layout.align()`, does not overflow.
        let new = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        if !ours(layout) && !ours(new) {
            // SAFETY: `System`'s block and layouts, forwarded.
            return unsafe { System.realloc(block, layout, new_size) };
        }
        // SAFETY: `new` has a non-zero size (the caller's contract) and the caller's alignment.
        let moved = unsafe { self.alloc(new) };
        if !moved.is_null() {
            // SAFETY: both blocks hold at least the smaller size, and distinct blocks do not overlap.
            unsafe {
                std::ptr::copy_nonoverlapping(block, moved, layout.size().min(new_size));
                self.dealloc(block, layout);
            }
        }
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A block of `HugePages`, freed on drop.
    struct Block {
        ptr: *mut u8,
        layout: Layout,
    }

    impl Block {
        fn new(size: usize, zeroed: bool) -> Self {
            let layout = Layout::from_size_align(size, 8).unwrap();
            // SAFETY: a non-zero size.
            let ptr = unsafe {
                if zeroed {
                    HugePages.alloc_zeroed(layout)
                } else {
                    HugePages.alloc(layout)
                }
            };
            assert!(!ptr.is_null());
            Self { ptr, layout }
        }

        fn bytes(&mut self) -> &mut [u8] {
            // SAFETY: the block holds `layout.size()` bytes, initialised by the caller or zeroed.
            unsafe { std::slice::from_raw_parts_mut(self.ptr, self.layout.size()) }
        }

        fn resize(&mut self, size: usize) {
            // SAFETY: our own block and layout, a non-zero size.
            let ptr = unsafe { HugePages.realloc(self.ptr, self.layout, size) };
            assert!(!ptr.is_null());
            self.ptr = ptr;
            self.layout = Layout::from_size_align(size, 8).unwrap();
        }
    }

    impl Drop for Block {
        fn drop(&mut self) {
            // SAFETY: our own block and layout.
            unsafe { HugePages.dealloc(self.ptr, self.layout) }
        }
    }

    #[test]
    fn large_blocks_are_huge_page_aligned_and_small_ones_are_not_raised() {
        let big = Block::new(FROM + 1, false);
        assert_eq!(big.ptr as usize % HUGE_PAGE, 0);
        assert!(!ours(Layout::from_size_align(FROM - 1, 8).unwrap()));
    }

    #[test]
    fn contents_survive_every_resize_across_the_threshold() {
        let pattern = |i: usize| (i * 31 % 251) as u8;
        let mut block = Block::new(1000, false);
        for (i, b) in block.bytes().iter_mut().enumerate() {
            *b = pattern(i);
        }
        for size in [FROM + 12_345, 3 * FROM, FROM - 8, 500] {
            let kept = block.layout.size().min(size);
            block.resize(size);
            assert!(
                block.bytes()[..kept]
                    .iter()
                    .enumerate()
                    .all(|(i, &b)| b == pattern(i))
            );
            for (i, b) in block.bytes().iter_mut().enumerate() {
                *b = pattern(i);
            }
        }
    }

    #[test]
    fn zeroed_large_blocks_are_zero() {
        // A block freed dirty and allocated again must still read zero.
        let mut dirty = Block::new(FROM + 4096, false);
        dirty.bytes().fill(0xA5);
        drop(dirty);
        let mut block = Block::new(FROM + 4096, true);
        assert!(block.bytes().iter().all(|&b| b == 0));
    }

    /// Where the kernel has transparent huge pages, the mapping holding a large block carries the advice
    /// (`hg` among its `VmFlags` in /proc/self/smaps).
    #[cfg(target_os = "linux")]
    #[test]
    fn the_kernel_records_the_advice_on_a_large_block() {
        if !std::path::Path::new("/sys/kernel/mm/transparent_hugepage/enabled").exists() {
            eprintln!("this kernel has no transparent huge pages: nothing to check");
            return;
        }
        let mut block = Block::new(2 * FROM, false);
        block.bytes().fill(1);
        let at = block.ptr as usize;
        let smaps = std::fs::read_to_string("/proc/self/smaps").unwrap();
        let mut inside = false;
        let mut flags = None;
        for line in smaps.lines() {
            let range = line
                .split_whitespace()
                .next()
                .and_then(|r| r.split_once('-'));
            let bounds = range
                .map(|(lo, hi)| (usize::from_str_radix(lo, 16), usize::from_str_radix(hi, 16)));
            // A mapping's header line starts with its address range; its fields follow it.
            if let Some((Ok(lo), Ok(hi))) = bounds {
                inside = lo <= at && at < hi;
            } else if inside && let Some(v) = line.strip_prefix("VmFlags:") {
                flags = Some(v.to_string());
                break;
            }
        }
        let flags = flags.expect("the block's mapping is listed in /proc/self/smaps");
        assert!(
            flags.split_whitespace().any(|f| f == "hg"),
            "no huge-page advice on the block's mapping: VmFlags {flags}"
        );
    }
}
