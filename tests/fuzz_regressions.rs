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

/// A small export in the two layouts the fuzzer is seeded with: the raw
/// bus and signals sorted in `##DZ` lists, everything unsorted in `##DT`.
fn small_mdf4_files() -> Vec<Vec<u8>> {
    use chainrig::config::LoadedConfig;
    use chainrig::core::frame::{Direction, Frame};
    use chainrig::io::mcap::{RecordingWriter, WriterOptions, attachments::write_attachments};
    use chainrig::io::mdf4::{ExportOptions, Layout, WriteOptions, export};

    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-regressions-mdf4");
    std::fs::create_dir_all(&dir).unwrap();
    let rec = dir.join("small.mcap");
    let loaded = LoadedConfig::reference();
    let mut w = RecordingWriter::create(&rec, WriterOptions::default()).unwrap();
    write_attachments(&mut w, &loaded, 1_000).unwrap();
    for i in 0..40u64 {
        let frame = Frame {
            timestamp_ns: 1_000 + i * 1_250_000,
            id: [0x101, 0x102, 0x111, 0x112, 0x201][i as usize % 5],
            dlc: 8,
            data: [i as u8, 1, 2, 3, 4, 5, 6, 7],
            is_rtr: i == 7,
            is_error: i == 9,
            ..Frame::default()
        };
        let dir = if frame.id == 0x201 {
            Direction::Tx
        } else {
            Direction::Rx
        };
        w.write_frame("can0", dir, &frame).unwrap();
    }
    w.write_json("/rig/events", 2_000, br#"{"type":"run_start"}"#)
        .unwrap();
    w.finish().unwrap();
    [(Layout::Sorted, true), (Layout::Unsorted, false)]
        .into_iter()
        .map(|(layout, compress)| {
            let out = dir.join("small.mf4");
            export(
                &rec,
                &out,
                &ExportOptions {
                    write: WriteOptions {
                        layout,
                        compress,
                        block_bytes: 256,
                    },
                    dbc: Some(
                        chainrig::core::dbc::DecodeTable::from_dbc_str(&loaded.dbc_text, "rig.dbc")
                            .unwrap(),
                    ),
                    raw_only: false,
                    threads: 1,
                },
            )
            .unwrap();
            std::fs::read(&out).unwrap()
        })
        .collect()
}

fn read_mdf4(data: &[u8]) -> Option<u64> {
    use chainrig::io::mdf4::{Mdf4Error, Mdf4Reader};
    let mut r = Mdf4Reader::from_reader(std::io::Cursor::new(data), "damaged.mf4").ok()?;
    for a in r.info().attachments.clone() {
        let _ = r.attachment(&a);
    }
    let mut frames = 0;
    let _ = r.frames(|_, _, f| -> Result<(), Mdf4Error> {
        assert!(f.dlc <= 8);
        frames += 1;
        Ok(())
    });
    Some(frames)
}

#[test]
fn every_cut_and_every_corrupted_byte_of_an_mdf4_file_is_read_without_a_crash() {
    // What mdf4_read checks, exhaustively over one small file per layout:
    // cut at every length, and each byte inverted in turn.
    for good in small_mdf4_files() {
        assert_eq!(read_mdf4(&good), Some(40), "the whole file reads");
        LARGEST.store(0, Ordering::Relaxed);
        for len in 0..good.len() {
            read_mdf4(&good[..len]);
        }
        let mut bad = good.clone();
        for i in 0..bad.len() {
            bad[i] ^= 0xFF;
            read_mdf4(&bad);
            bad[i] ^= 0xFF;
        }
        let largest = LARGEST.load(Ordering::Relaxed);
        assert!(
            largest < 64 << 20,
            "largest allocation {largest} bytes for a {} byte file",
            good.len()
        );
    }
}
