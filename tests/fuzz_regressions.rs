//! Inputs the fuzzers found, kept so they stay fixed. Each must be read
//! without a crash and without an allocation out of proportion to the file.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use chainrig::io::mcap::{ReaderOptions, RecordError, RecordingReader};

/// Tracks the largest single allocation: a declared length trusted before
/// it is checked shows up here even when the OS would lazily grant it.
struct Largest;
static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Largest = Largest;

#[test]
fn a_summary_record_declaring_a_4_gb_string_is_not_believed() {
    // mcap_read found it: an AttachmentIndex whose name claims ~4 GB in a
    // 148 kB file made `mcap::parse_record` reserve 4 GB up front.
    let data = include_bytes!("fuzz_regressions/mcap_read-oom-attachment-index-name.mcap");
    for threads in [1, 2] {
        LARGEST.store(0, Ordering::Relaxed);
        let mut r =
            RecordingReader::from_reader(std::io::Cursor::new(&data[..]), ReaderOptions::default());
        let mut items = 0;
        let _ = r.read(threads, |_| -> Result<(), RecordError> {
            items += 1;
            Ok(())
        });
        let largest = LARGEST.load(Ordering::Relaxed);
        assert!(
            largest < 64 << 20,
            "largest allocation {largest} bytes for a {} byte file",
            data.len()
        );
        assert!(
            items > 0,
            "the damaged summary must not hide the data section"
        );
    }
}
