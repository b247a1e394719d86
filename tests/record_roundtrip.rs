//! Recording format: CDR encoding, MCAP write → read round trips, damage
//! handling, and interop with the official Python MCAP + ROS 2 libraries.

mod support;

use std::{collections::BTreeMap, io::Cursor};

use chainrig::core::frame::{Direction, Frame};
use chainrig::io::cdr::{self, CdrError};
use chainrig::io::mcap::layout::{EVENTS_TOPIC, RESULTS_TOPIC, SIGNALS_TOPIC};
use chainrig::io::mcap::{
    Compression, Item, OwnedItem, ReadReport, ReaderOptions, RecordError, RecordingReader,
    RecordingWriter, SkipReason, SkippedKind, WriterOptions,
};
use support::cli::{fixture, interop, scratch};

// ---------------------------------------------------------------------------
// helpers
// ---------------------------------------------------------------------------

/// xorshift64*: deterministic and dependency-free.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

const T0: u64 = 1_700_000_000_000_000_000;
const RIG_IDS: [u32; 4] = [0x101, 0x102, 0x111, 0x112];

/// The reference rig at 1 kHz per id: torque/speed with counters.
fn rig_frame(i: u64, rng: &mut Rng) -> Frame {
    let id = RIG_IDS[(i % 4) as usize];
    let k = i / 4;
    let mut data = [0u8; 8];
    let counter = (k % 256) as u8;
    if id < 0x110 {
        let torque = 250_000i32 + (rng.below(4_000) as i32 - 2_000);
        data[..4].copy_from_slice(&torque.to_le_bytes());
        data[4] = counter;
    } else {
        let speed = 120_000i32 + (rng.below(200) as i32 - 100);
        data[..4].copy_from_slice(&speed.to_le_bytes());
        data[4..6].copy_from_slice(&((k * 131) as u16).to_le_bytes());
        data[6] = counter;
    }
    Frame {
        timestamp_ns: T0 + k * 1_000_000 + (i % 4) * 5_000 + rng.below(2_000),
        id,
        dlc: 8,
        data,
        ..Frame::default()
    }
}

/// Frame `i`'s interface and direction: a second interface and some tx
/// traffic, so channel caching is exercised.
fn rig_channel(i: u64) -> (&'static str, Direction) {
    match i % 50 {
        7 => ("can1", Direction::Rx),
        9 => ("can0", Direction::Tx),
        _ => ("can0", Direction::Rx),
    }
}

/// Writes a mixed recording and returns its bytes with the items a reader
/// must produce, in file order.
fn mixed_recording(n_frames: u64, opts: WriterOptions) -> (Vec<u8>, Vec<OwnedItem>) {
    let mut w = RecordingWriter::from_writer(Cursor::new(Vec::new()), opts).unwrap();
    let mut expected = Vec::new();
    let mut rng = Rng(0x5eed);

    let config = b"[rig]\nname = \"reference\"\n".to_vec();
    w.attach("rig.toml", "application/toml", T0, &config)
        .unwrap();
    expected.push(OwnedItem::Attachment {
        name: "rig.toml".into(),
        media_type: "application/toml".into(),
        log_time_ns: T0,
        data: config,
    });
    let meta: BTreeMap<String, String> = [
        ("operator".to_string(), "test".to_string()),
        ("plan".to_string(), "p1".to_string()),
    ]
    .into_iter()
    .collect();
    w.write_metadata("chainrig", meta.clone()).unwrap();
    expected.push(OwnedItem::Metadata {
        name: "chainrig".into(),
        map: meta,
    });

    for i in 0..n_frames {
        let frame = rig_frame(i, &mut rng);
        let (iface, dir) = rig_channel(i);
        w.write_frame(iface, dir, &frame).unwrap();
        expected.push(OwnedItem::Frame {
            iface: iface.into(),
            dir,
            frame,
        });
        let t = frame.timestamp_ns;
        if i % 40 == 0 {
            let json = format!(
                r#"{{"t_session_s":{},"input":{{"torque_nm":25.0}}}}"#,
                t as f64 / 1e9
            );
            w.write_json(SIGNALS_TOPIC, t, json.as_bytes()).unwrap();
            expected.push(json_item(SIGNALS_TOPIC, t, &json));
        }
        if i % 10_007 == 0 {
            let json = format!(r#"{{"type":"run_start","t_ns":{t}}}"#);
            w.write_json(EVENTS_TOPIC, t, json.as_bytes()).unwrap();
            expected.push(json_item(EVENTS_TOPIC, t, &json));
        }
        if i == n_frames / 2 {
            let json = r#"{"type":"run_result","efficiency":0.981,"valid":true}"#;
            w.write_json(RESULTS_TOPIC, t, json.as_bytes()).unwrap();
            expected.push(json_item(RESULTS_TOPIC, t, json));
            let dbc = b"VERSION \"\"\nBO_ 257 TorqueIn: 8 Input\n".to_vec();
            w.attach("rig.dbc", "text/plain", t, &dbc).unwrap();
            expected.push(OwnedItem::Attachment {
                name: "rig.dbc".into(),
                media_type: "text/plain".into(),
                log_time_ns: t,
                data: dbc,
            });
        }
    }
    let (cursor, stats) = w.finish_into_inner().unwrap();
    assert_eq!(stats.frames, n_frames);
    (cursor.into_inner(), expected)
}

fn json_item(topic: &str, t: u64, json: &str) -> OwnedItem {
    OwnedItem::Json {
        topic: topic.into(),
        log_time_ns: t,
        data: json.as_bytes().to_vec(),
    }
}

fn read_bytes(bytes: &[u8], threads: usize) -> (Vec<OwnedItem>, ReadReport) {
    read_with(bytes, threads, ReaderOptions::default()).unwrap()
}

fn read_with(
    bytes: &[u8],
    threads: usize,
    opts: ReaderOptions,
) -> Result<(Vec<OwnedItem>, ReadReport), RecordError> {
    let mut items = Vec::new();
    let mut reader = RecordingReader::from_reader(Cursor::new(bytes), opts);
    let report = reader.read(threads, |item: Item<'_>| {
        items.push(item.to_owned_item());
        Ok::<(), RecordError>(())
    })?;
    Ok((items, report))
}

/// Byte ranges and item counts of the records that produce items, from the
/// mcap crate's own summary and chunk reader: an independent view of the file.
struct Layout {
    /// (record start, record end, items produced), in file order.
    records: Vec<(u64, u64, usize)>,
    chunks: Vec<mcap::records::ChunkIndex>,
}

fn layout(bytes: &[u8]) -> Layout {
    let summary = mcap::Summary::read(bytes).unwrap().expect("summary");
    let mut records = Vec::new();
    for c in &summary.chunk_indexes {
        let n = summary.stream_chunk(bytes, c).unwrap().count();
        records.push((
            c.chunk_start_offset,
            c.chunk_start_offset + c.chunk_length,
            n,
        ));
    }
    for a in &summary.attachment_indexes {
        records.push((a.offset, a.offset + a.length, 1));
    }
    for m in &summary.metadata_indexes {
        records.push((m.offset, m.offset + m.length, 1));
    }
    records.sort();
    Layout {
        records,
        chunks: summary.chunk_indexes,
    }
}

fn frames_only(items: &[OwnedItem]) -> usize {
    items
        .iter()
        .filter(|i| matches!(i, OwnedItem::Frame { .. }))
        .count()
}

// ---------------------------------------------------------------------------
// CDR
// ---------------------------------------------------------------------------

#[test]
fn cdr_bytes_checked_by_hand() {
    let frame = Frame {
        timestamp_ns: 1_700_000_000_123_456_789,
        id: 0x101,
        dlc: 8,
        data: [1, 2, 3, 4, 5, 6, 7, 8],
        ..Frame::default()
    };
    let mut out = Vec::new();
    cdr::encode_frame(&frame, "can0", &mut out);
    #[rustfmt::skip]
    let expected: [u8; 40] = [
        0x00, 0x01, 0x00, 0x00,             // encapsulation CDR_LE
        0x00, 0xf1, 0x53, 0x65,             // stamp.sec 1_700_000_000 = 0x6553_f100
        0x15, 0xcd, 0x5b, 0x07,             // stamp.nanosec 123_456_789 = 0x075b_cd15
        0x05, 0x00, 0x00, 0x00,             // frame_id length 5, NUL included
        b'c', b'a', b'n', b'0', 0x00,       // "can0\0": ends at body offset 17
        0x00, 0x00, 0x00,                   // pad to body offset 20 for uint32
        0x01, 0x01, 0x00, 0x00,             // id 0x101
        0x00, 0x00, 0x00,                   // is_rtr, is_extended, is_error
        0x08,                               // dlc
        1, 2, 3, 4, 5, 6, 7, 8,             // data
    ];
    assert_eq!(out, expected);
    let (decoded, frame_id) = cdr::decode_frame(&out).unwrap();
    assert_eq!(decoded, frame);
    assert_eq!(frame_id, b"can0");
    assert_eq!(cdr::frame_id(&out), Some(&b"can0"[..]));
}

#[test]
fn cdr_big_endian_is_decoded() {
    #[rustfmt::skip]
    let be: [u8; 36] = [
        0x00, 0x00, 0x00, 0x00,             // encapsulation CDR_BE
        0x00, 0x00, 0x00, 0x02,             // sec 2
        0x00, 0x00, 0x00, 0x03,             // nanosec 3
        0x00, 0x00, 0x00, 0x01,             // frame_id length 1: just the NUL
        0x00, 0x00, 0x00, 0x00,             // "\0" + pad to body offset 16
        0x12, 0x34, 0x56, 0x78,             // id
        0x01, 0x01, 0x00, 0x02,             // rtr, extended, !error, dlc 2
        0xaa, 0xbb, 0, 0, 0, 0, 0, 0,
    ];
    let (f, frame_id) = cdr::decode_frame(&be).unwrap();
    assert_eq!(frame_id, b"");
    assert_eq!(cdr::frame_id(&be), Some(&b""[..]));
    assert_eq!(f.timestamp_ns, 2_000_000_003);
    assert_eq!(f.id, 0x1234_5678);
    assert!(f.is_rtr && f.is_extended && !f.is_error);
    assert_eq!((f.dlc, f.data[0], f.data[1]), (2, 0xaa, 0xbb));
}

#[test]
fn cdr_round_trip_for_every_frame_id_alignment() {
    for len in 0..=12usize {
        let frame_id: String = "abcdefghijkl"[..len].to_string();
        let frame = Frame {
            timestamp_ns: T0 + len as u64 * 1_000_001,
            id: 0x1abc_de00 | len as u32,
            is_extended: len % 2 == 0,
            is_rtr: len % 3 == 0,
            is_error: len % 5 == 0,
            dlc: (len % 9) as u8,
            data: [len as u8, 0xff, 0, 0x80, 1, 2, 3, 0x7f],
        };
        // Alignment is relative to the message, not to the buffer it is appended to.
        let prefix = len % 3;
        let mut out = vec![0xee; prefix];
        cdr::encode_frame(&frame, &frame_id, &mut out);
        let msg = &out[prefix..];
        assert_eq!(msg.len(), cdr::encoded_len(len), "len {len}");
        let id_at = 4 + (13 + len).div_ceil(4) * 4;
        assert_eq!(
            msg[id_at..id_at + 4],
            frame.id.to_le_bytes(),
            "id offset for frame_id length {len}"
        );
        assert!(
            msg[16 + len + 1..id_at].iter().all(|&b| b == 0),
            "padding is zero"
        );
        let (decoded, decoded_id) = cdr::decode_frame(msg).unwrap();
        assert_eq!(decoded, frame, "frame_id length {len}");
        assert_eq!(decoded_id, frame_id.as_bytes());
        // What a reader that has the frame already reads of the name.
        assert_eq!(cdr::frame_id(msg), Some(frame_id.as_bytes()));
        // Trailing bytes are allowed after the last field.
        let mut padded = msg.to_vec();
        padded.extend_from_slice(&[0; 3]);
        assert_eq!(cdr::decode_frame(&padded).unwrap().0, frame);
    }
}

#[test]
fn cdr_errors_say_what_and_where() {
    let mut msg = Vec::new();
    cdr::encode_frame(
        &Frame {
            dlc: 8,
            ..Frame::default()
        },
        "can0",
        &mut msg,
    );
    for cut in 0..msg.len() {
        match cdr::decode_frame(&msg[..cut]) {
            Err(CdrError::Truncated { offset, len, .. }) => {
                assert_eq!(len, cut);
                assert!(offset == 0 || offset == 24, "offset {offset}");
            }
            other => panic!("cut at {cut}: {other:?}"),
        }
    }
    let e = cdr::decode_frame(&msg[..30]).unwrap_err().to_string();
    assert!(e.contains("at byte 24") && e.contains("30 bytes"), "{e}");

    let mut bad = msg.clone();
    bad[1] = 0x03;
    let e = cdr::decode_frame(&bad).unwrap_err();
    assert_eq!(e, CdrError::BadEncapsulation { kind: 0x0003 });
    assert!(e.to_string().contains("0x0003"));

    let mut bad = msg.clone();
    bad[31] = 9;
    let e = cdr::decode_frame(&bad).unwrap_err();
    assert_eq!(e, CdrError::BadDlc { dlc: 9, offset: 31 });
    assert!(e.to_string().contains("at byte 31"));

    // A length field pointing past the end is a truncation, not a panic.
    let mut bad = msg.clone();
    bad[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        cdr::decode_frame(&bad),
        Err(CdrError::Truncated { .. })
    ));
}

#[test]
fn frame_schema_text_has_the_ros2_layout() {
    let parts: Vec<&str> = cdr::FRAME_SCHEMA_TEXT
        .split(&format!("{}\n", "=".repeat(80)))
        .collect();
    assert_eq!(parts.len(), 3);
    assert!(parts[0].starts_with("std_msgs/Header header\nuint32 id\n"));
    assert!(parts[1].starts_with("MSG: std_msgs/Header\n"));
    assert!(parts[2].starts_with("MSG: builtin_interfaces/Time\n"));
}

// ---------------------------------------------------------------------------
// MCAP round trips
// ---------------------------------------------------------------------------

#[test]
fn round_trip_100k_frames_same_items_with_1_and_2_threads() {
    let (bytes, expected) = mixed_recording(100_000, WriterOptions::default());
    let (one, report1) = read_bytes(&bytes, 1);
    assert_eq!(one.len(), expected.len());
    assert!(one == expected, "threads = 1 differs from what was written");
    for threads in [2, 3] {
        let (many, report) = read_bytes(&bytes, threads);
        assert!(many == one, "threads = {threads} differs from threads = 1");
        assert_eq!(report, report1);
    }
    assert_eq!(report1.frames, 100_000);
    assert_eq!(report1.attachments, 2);
    assert_eq!(report1.metadata, 1);
    assert_eq!(report1.json_messages as usize, expected.len() - 100_000 - 3);
    assert_eq!(report1.chunks_skipped(), 0);
    assert!(report1.truncated.is_none());
    assert!(report1.footer_present && report1.summary_present);
    assert_eq!(report1.bytes_read, bytes.len() as u64);
    assert_eq!(report1.first_problem, None);
    // 100k frames at 4 kHz is 25 s: one chunk per second, plus the two the
    // attachment split.
    assert!(
        (25..=30).contains(&report1.chunks_read),
        "{}",
        report1.chunks_read
    );
}

#[test]
fn chunks_span_less_than_a_second() {
    let (bytes, _) = mixed_recording(40_000, WriterOptions::default());
    let chunks = layout(&bytes).chunks;
    assert!(chunks.len() >= 10);
    for c in &chunks {
        let span = c.message_end_time - c.message_start_time;
        assert!(
            span < 1_000_000_000,
            "chunk at {} spans {span} ns",
            c.chunk_start_offset
        );
    }
    // The span closes chunks, not the size limit.
    assert!(
        chunks
            .iter()
            .any(|c| c.message_end_time - c.message_start_time > 990_000_000)
    );
}

#[test]
fn chunk_size_limit_closes_chunks_too() {
    let opts = WriterOptions {
        chunk_size_bytes: 64 * 1024,
        ..WriterOptions::default()
    };
    let (bytes, expected) = mixed_recording(20_000, opts);
    for c in layout(&bytes).chunks {
        assert!(c.uncompressed_size <= 64 * 1024, "{}", c.uncompressed_size);
    }
    assert!(read_bytes(&bytes, 2).0 == expected);
}

#[test]
fn lz4_and_uncompressed_round_trip() {
    for compression in [
        Compression::Lz4,
        Compression::None,
        Compression::Zstd { level: 1 },
    ] {
        let opts = WriterOptions {
            compression,
            ..WriterOptions::default()
        };
        let (bytes, expected) = mixed_recording(20_000, opts);
        for threads in [1, 2, 3] {
            let (items, report) = read_bytes(&bytes, threads);
            assert!(items == expected, "{compression:?}, threads = {threads}");
            assert_eq!(report.chunks_skipped(), 0);
        }
    }
}

#[test]
fn message_indexes_are_optional_and_summary_stays() {
    let (without, _) = mixed_recording(8_000, WriterOptions::default());
    let (with, _) = mixed_recording(
        8_000,
        WriterOptions {
            emit_message_indexes: true,
            ..WriterOptions::default()
        },
    );
    let s = mcap::Summary::read(&without).unwrap().unwrap();
    assert!(
        s.chunk_indexes
            .iter()
            .all(|c| c.message_index_offsets.is_empty())
    );
    assert!(!s.chunk_indexes.is_empty());
    assert_eq!(s.stats.as_ref().unwrap().message_count, 8_000 + 200 + 2);
    let s = mcap::Summary::read(&with).unwrap().unwrap();
    assert!(
        s.chunk_indexes
            .iter()
            .all(|c| !c.message_index_offsets.is_empty())
    );
    // 16 bytes per message plus a 15-byte record header per channel and chunk.
    assert!(with.len() - without.len() >= 16 * 8_000);
}

/// A recording with message indexes (the mcap crate's, as other recorders
/// write them), several channels, and attachments and metadata between
/// its chunks.
/// Chunks of 5 s, so that each has some 300 kB of message indexes: blocks
/// that small (under 64 KiB) are read, not seeked past.
fn indexed_recording() -> (Vec<u8>, Vec<OwnedItem>) {
    let (bytes, expected) = mixed_recording(
        150_000,
        WriterOptions {
            emit_message_indexes: true,
            max_chunk_span_ns: 5_000_000_000,
            ..WriterOptions::default()
        },
    );
    let chunks = mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes;
    assert!(chunks.len() >= 7, "{} chunks", chunks.len());
    assert!(
        chunks.iter().all(|c| c.message_index_length >= 64 * 1024),
        "{:?}",
        chunks
            .iter()
            .map(|c| c.message_index_length)
            .collect::<Vec<_>>()
    );
    (bytes, expected)
}

/// The summary's chunk-index records: (body offset in the file, body length).
fn chunk_index_bodies(bytes: &[u8]) -> Vec<(usize, usize)> {
    const FOOTER: usize = 9 + 20;
    let footer = bytes.len() - 8 - FOOTER;
    let summary_start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap());
    let (mut at, mut bodies) = (summary_start as usize, Vec::new());
    while at < footer {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == mcap::records::op::CHUNK_INDEX {
            bodies.push((at + 9, len));
        }
        at += 9 + len;
    }
    bodies
}

#[test]
fn message_indexes_are_seeked_past_and_reading_is_the_same() {
    let (bytes, expected) = indexed_recording();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let index_bytes: u64 = summary
        .chunk_indexes
        .iter()
        .map(|c| c.message_index_length)
        .sum();
    // 16 bytes a message, plus a record head per channel and chunk.
    assert!(index_bytes >= 16 * 150_000, "{index_bytes}");
    let read_all = ReaderOptions {
        skip_message_indexes: false,
        ..ReaderOptions::default()
    };
    for threads in [1, 2, 3] {
        let (items, report) = read_bytes(&bytes, threads);
        assert!(items == expected, "threads = {threads}");
        assert_eq!(report.bytes_read, bytes.len() as u64 - index_bytes);
        let (all, all_report) = read_with(&bytes, threads, read_all.clone()).unwrap();
        assert!(all == expected, "threads = {threads}, reading every byte");
        assert_eq!(all_report.bytes_read, bytes.len() as u64);
        assert_eq!(
            ReadReport {
                bytes_read: 0,
                ..report
            },
            ReadReport {
                bytes_read: 0,
                ..all_report
            }
        );
    }
}

#[test]
fn small_message_index_blocks_are_read() {
    // 64 KiB chunks: some 15 kB of indexes each.
    let (bytes, expected) = mixed_recording(
        20_000,
        WriterOptions {
            emit_message_indexes: true,
            chunk_size_bytes: 64 * 1024,
            ..WriterOptions::default()
        },
    );
    let chunks = mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes;
    assert!(chunks.len() >= 10);
    assert!(
        chunks
            .iter()
            .all(|c| c.message_index_length > 0 && c.message_index_length < 64 * 1024)
    );
    let (items, report) = read_bytes(&bytes, 1);
    assert!(items == expected);
    assert_eq!(report.bytes_read, bytes.len() as u64);
}

#[test]
fn a_summary_that_misplaces_message_indexes_costs_the_skip_not_a_record() {
    let (bytes, expected) = indexed_recording();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let bodies = chunk_index_bodies(&bytes);
    assert_eq!(bodies.len(), summary.chunk_indexes.len());
    // Chunk indexes in file order, the same as the summary's.
    let block_len = |i: usize| summary.chunk_indexes[i].message_index_length;
    let total: u64 = (0..bodies.len()).map(block_len).sum();
    let u64_at = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    let mut lying = bytes.clone();
    // Chunk 1: its message indexes said to start a byte late. Chunk 3:
    // said to be 16 bytes longer, into the next record. Chunk 5: said to
    // sit where the chunk itself starts.
    let (b1, _) = bodies[1];
    let first_offset = b1 + 32 + 4 + 2;
    let v = u64_at(&lying, first_offset) + 1;
    lying[first_offset..first_offset + 8].copy_from_slice(&v.to_le_bytes());
    let (b3, _) = bodies[3];
    let map_len = u32::from_le_bytes(lying[b3 + 32..b3 + 36].try_into().unwrap()) as usize;
    let len_at = b3 + 36 + map_len;
    let v = u64_at(&lying, len_at) + 16;
    lying[len_at..len_at + 8].copy_from_slice(&v.to_le_bytes());
    let (b5, _) = bodies[5];
    let chunk_start = u64_at(&lying, b5 + 16);
    let map_len = u32::from_le_bytes(lying[b5 + 32..b5 + 36].try_into().unwrap()) as usize;
    for e in 0..map_len / 10 {
        let at = b5 + 36 + e * 10 + 2;
        lying[at..at + 8].copy_from_slice(&chunk_start.to_le_bytes());
    }
    // The mcap crate reads the patched values back (the patch hit the fields).
    let patched = mcap::Summary::read(&lying).unwrap().unwrap();
    assert_eq!(
        patched.chunk_indexes[3].message_index_length,
        block_len(3) + 16
    );
    assert_eq!(
        patched.chunk_indexes[5]
            .message_index_offsets
            .values()
            .min()
            .copied(),
        Some(chunk_start)
    );
    for threads in [1, 2, 3] {
        let (items, report) = read_bytes(&lying, threads);
        assert!(items == expected, "threads = {threads}");
        assert_eq!(report.chunks_skipped(), 0);
        // Those three blocks are read; the others are not.
        assert_eq!(
            report.bytes_read,
            bytes.len() as u64 - total + block_len(1) + block_len(3) + block_len(5),
            "threads = {threads}"
        );
    }
}

// ---------------------------------------------------------------------------
// damage
// ---------------------------------------------------------------------------

#[test]
fn truncated_files_read_up_to_the_last_whole_record() {
    let opts = WriterOptions {
        max_chunk_span_ns: 250_000_000,
        ..WriterOptions::default()
    };
    let (bytes, full) = mixed_recording(20_000, opts);
    let layout = layout(&bytes);
    assert!(layout.records.len() > 20);
    let mut rng = Rng(42);
    let mut cuts: Vec<u64> = (0..48).map(|_| rng.below(bytes.len() as u64)).collect();
    // The edges: nothing at all, and all but the last byte.
    cuts.extend([0, bytes.len() as u64 - 1]);
    for (n, &cut) in cuts.iter().enumerate() {
        let threads = 1 + n % 2;
        let (items, report) = read_with(&bytes[..cut as usize], threads, ReaderOptions::default())
            .unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        let t = report
            .truncated
            .as_ref()
            .unwrap_or_else(|| panic!("cut at {cut}: truncation not reported"));
        assert!(t.at_byte <= cut, "cut at {cut}: at_byte {}", t.at_byte);
        let whole: usize = layout
            .records
            .iter()
            .filter(|r| r.1 <= cut)
            .map(|r| r.2)
            .sum();
        assert_eq!(items.len(), whole, "cut at {cut}");
        assert!(items[..] == full[..whole], "cut at {cut}: not a prefix");
        let last_frame_t = items.iter().rev().find_map(|i| match i {
            OwnedItem::Frame { frame, .. } => Some(frame.timestamp_ns),
            _ => None,
        });
        if let Some(ft) = last_frame_t {
            assert!(
                t.last_complete_log_time_ns >= Some(ft),
                "cut {cut}: {t:?} vs {ft} items {}",
                items.len()
            );
        }
        assert_eq!(report.chunks_skipped(), 0);
        // Only a cut inside the closing magic leaves the footer whole.
        assert_eq!(
            report.footer_present,
            cut >= bytes.len() as u64 - 8,
            "cut at {cut}"
        );
    }
}

/// Offset of a chunk's compressed records and its CRC field.
fn chunk_fields(bytes: &[u8], c: &mcap::records::ChunkIndex) -> (usize, usize) {
    let start = c.chunk_start_offset as usize + 9;
    let comp_len = u32::from_le_bytes(bytes[start + 28..start + 32].try_into().unwrap()) as usize;
    (start + 40 + comp_len, start + 24)
}

fn items_without_chunk(full: &[OwnedItem], layout: &Layout, chunk_at: u64) -> Vec<OwnedItem> {
    let mut before = 0;
    for r in &layout.records {
        if r.0 == chunk_at {
            return [&full[..before], &full[before + r.2..]].concat();
        }
        before += r.2;
    }
    panic!("no chunk at {chunk_at}");
}

#[test]
fn chunk_with_bad_crc_is_skipped_and_reported() {
    let (bytes, full) = mixed_recording(30_000, WriterOptions::default());
    let layout = layout(&bytes);
    // The first chunk holds every channel record: skipping it tests that
    // the summary's copies keep later chunks decodable.
    for victim in [0, 3] {
        let c = &layout.chunks[victim];
        let (_, crc_at) = chunk_fields(&bytes, c);
        let mut damaged = bytes.clone();
        for b in &mut damaged[crc_at..crc_at + 4] {
            *b ^= 0x5a;
        }
        for threads in [1, 2, 3] {
            let (items, report) = read_bytes(&damaged, threads);
            assert_eq!(report.chunks_skipped(), 1);
            let s = &report.skipped[0];
            assert_eq!(
                (s.kind, s.at_byte),
                (SkippedKind::Chunk, c.chunk_start_offset)
            );
            assert!(
                matches!(s.reason, SkipReason::BadCrc { .. }),
                "{}",
                s.reason
            );
            assert!(items == items_without_chunk(&full, &layout, c.chunk_start_offset));
            assert_eq!(report.chunks_read as usize, layout.chunks.len() - 1);
        }
    }
}

#[test]
fn chunk_with_flipped_data_is_skipped_and_reported() {
    for compression in [
        Compression::None,
        Compression::Zstd { level: 3 },
        Compression::Lz4,
    ] {
        let opts = WriterOptions {
            compression,
            ..WriterOptions::default()
        };
        let (bytes, full) = mixed_recording(20_000, opts);
        let layout = layout(&bytes);
        let c = &layout.chunks[2];
        let (data_at, _) = chunk_fields(&bytes, c);
        let mid = data_at + c.compressed_size as usize / 2;
        let mut damaged = bytes.clone();
        for b in &mut damaged[mid..mid + 8] {
            *b = !*b;
        }
        let (items, report) = read_bytes(&damaged, 2);
        assert_eq!(report.chunks_skipped(), 1, "{compression:?}");
        let reason = &report.skipped[0].reason;
        match compression {
            // Raw records can only be caught by the CRC.
            Compression::None => assert!(matches!(reason, SkipReason::BadCrc { .. }), "{reason}"),
            _ => assert!(
                matches!(
                    reason,
                    SkipReason::BadCrc { .. }
                        | SkipReason::Decompress(_)
                        | SkipReason::SizeMismatch { .. }
                ),
                "{reason}"
            ),
        }
        assert!(items == items_without_chunk(&full, &layout, c.chunk_start_offset));
    }
}

#[test]
fn oversized_chunks_are_refused_with_a_clear_error() {
    let (bytes, _) = mixed_recording(5_000, WriterOptions::default());
    let opts = ReaderOptions {
        max_chunk_uncompressed_bytes: 10_000,
        ..ReaderOptions::default()
    };
    let e = read_with(&bytes, 1, opts).unwrap_err();
    assert!(
        matches!(e, RecordError::ChunkTooLarge { limit: 10_000, .. }),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("<stream>: at byte ") && msg.contains("limit of 10000"),
        "{msg}"
    );
}

#[test]
fn not_an_mcap_file_is_an_error_naming_the_file() {
    let path = scratch("record-not-mcap").join("not-mcap.bin");
    std::fs::write(&path, b"this is not an MCAP file at all").unwrap();
    let e = RecordingReader::open(&path)
        .unwrap()
        .read(1, |_| Ok::<(), RecordError>(()))
        .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("not-mcap.bin: at byte 0") && msg.contains("magic"),
        "{msg}"
    );
}

#[test]
fn visit_errors_stop_the_read() {
    let (bytes, _) = mixed_recording(20_000, WriterOptions::default());
    for threads in [1, 2] {
        let mut seen = 0;
        let r = RecordingReader::from_reader(Cursor::new(&bytes), ReaderOptions::default()).read(
            threads,
            |_| {
                seen += 1;
                if seen == 5_000 {
                    Err(Stop("enough"))
                } else {
                    Ok(())
                }
            },
        );
        assert_eq!(r.unwrap_err(), Stop("enough"));
        assert_eq!(seen, 5_000);
    }
}

/// `E: From<RecordError>` for a test-local error type.
#[derive(Debug, PartialEq)]
struct Stop(&'static str);
impl From<RecordError> for Stop {
    fn from(_: RecordError) -> Self {
        Stop("record error")
    }
}

// ---------------------------------------------------------------------------
// files and interop
// ---------------------------------------------------------------------------

#[test]
fn writes_and_reads_a_real_file() {
    let path = scratch("record-file").join("file.mcap");
    let mut w = RecordingWriter::create(&path, WriterOptions::default()).unwrap();
    let mut rng = Rng(7);
    for i in 0..10_000 {
        w.write_frame("vcan0", Direction::Rx, &rig_frame(i, &mut rng))
            .unwrap();
    }
    let stats = w.finish().unwrap();
    assert_eq!(stats.frames, 10_000);
    assert!(stats.chunks >= 3);
    let mut reader = RecordingReader::open(&path).unwrap();
    let mut n = 0;
    let report = reader
        .read(2, |item| {
            if let Item::Frame { iface, .. } = item {
                assert_eq!(iface, "vcan0");
                n += 1;
            }
            Ok::<(), Stop>(())
        })
        .unwrap();
    assert_eq!(
        (n, report.frames, report.chunks_read),
        (10_000, 10_000, stats.chunks)
    );
    // Reading twice gives the same answer.
    let again = reader.read(1, |_| Ok::<(), Stop>(())).unwrap();
    assert_eq!(again, report);
}

#[test]
fn foreign_ros2_fixture_reads_as_rx_frames() {
    // Written by `scripts/py/interop.py write-foreign` (mcap_ros2.writer).
    let mut frames = Vec::new();
    let report = RecordingReader::open(&fixture("foreign-ros2.mcap"))
        .unwrap()
        .read(1, |item| {
            match item {
                Item::Frame { iface, dir, frame } => {
                    assert_eq!((iface, dir), ("can0", Direction::Rx));
                    frames.push(frame);
                }
                other => panic!("unexpected {other:?}"),
            }
            Ok::<(), Stop>(())
        })
        .unwrap();
    assert_eq!(frames.len(), 400);
    assert_eq!(report.frames, 400);
    assert_eq!(report.first_problem, None);
    for (i, f) in frames.iter().enumerate() {
        let k = (i / 4) as u64;
        assert_eq!(f.id, RIG_IDS[i % 4], "frame {i}");
        assert_eq!(f.dlc, 8);
        assert_eq!(f.timestamp_ns, T0 + k * 1_000_000 + (i as u64 % 4) * 5_000);
        let counter = if f.id < 0x110 { f.data[4] } else { f.data[6] };
        assert_eq!(u64::from(counter), k % 256, "counter of frame {i}");
    }
}

#[test]
fn python_mcap_reads_our_recording_and_we_read_theirs() {
    let dir = scratch("record-interop");
    let ours = dir.join("interop.mcap");
    let (bytes, expected) = mixed_recording(20_000, WriterOptions::default());
    std::fs::write(&ours, &bytes).unwrap();
    let n_json = expected
        .iter()
        .filter(|i| matches!(i, OwnedItem::Json { .. }))
        .count();
    let out = interop([
        "check",
        ours.to_str().unwrap(),
        "--expect-frames",
        &frames_only(&expected).to_string(),
        "--expect-json",
        &n_json.to_string(),
        "--expect-attachments",
        "2",
    ]);
    assert!(
        out.status.success(),
        "interop check failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );

    let theirs = dir.join("foreign.mcap");
    let out = interop([
        "write-foreign",
        theirs.to_str().unwrap(),
        "--frames",
        "1000",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = RecordingReader::open(&theirs)
        .unwrap()
        .read(2, |_| Ok::<(), Stop>(()))
        .unwrap();
    assert_eq!((report.frames, report.first_problem), (1000, None));

    // The committed fixture still reads with the official decoder.
    let out = interop([
        "check",
        fixture("foreign-ros2.mcap").to_str().unwrap(),
        "--expect-frames",
        "400",
        "--expect-json",
        "0",
        "--expect-attachments",
        "0",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

// ---------------------------------------------------------------------------
// A chunk with every kind of record, built byte by byte
// ---------------------------------------------------------------------------

fn put_str(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn put_record(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    out.push(opcode);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

fn message_body(channel: u16, log_time: u64, data: &[u8]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&channel.to_le_bytes());
    b.extend_from_slice(&7u32.to_le_bytes());
    b.extend_from_slice(&log_time.to_le_bytes());
    b.extend_from_slice(&log_time.to_le_bytes());
    b.extend_from_slice(data);
    b
}

fn channel_body(id: u16, schema: u16, topic: &str, encoding: &str) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&id.to_le_bytes());
    b.extend_from_slice(&schema.to_le_bytes());
    put_str(&mut b, topic);
    put_str(&mut b, encoding);
    b.extend_from_slice(&0u32.to_le_bytes());
    b
}

/// Schema 1 (`can_msgs/msg/Frame`) and channel 1 on `/can/can0/rx`.
fn put_frame_schema_and_can0(records: &mut Vec<u8>) {
    let mut schema = Vec::new();
    schema.extend_from_slice(&1u16.to_le_bytes());
    put_str(&mut schema, "can_msgs/msg/Frame");
    put_str(&mut schema, "ros2msg");
    put_str(&mut schema, cdr::FRAME_SCHEMA_TEXT);
    put_record(records, 0x03, &schema);
    put_record(records, 0x04, &channel_body(1, 1, "/can/can0/rx", "cdr"));
}

/// An MCAP file whose one uncompressed chunk (CRC 0: not computed) holds
/// good and bad messages of every kind the reader tells apart, written
/// without our writer so that nothing in it is shaped by our reader.
fn every_kind_of_record() -> Vec<u8> {
    let frame = |id: u32, t: u64| Frame {
        timestamp_ns: t,
        id,
        is_extended: id > 0x7ff,
        is_rtr: false,
        is_error: false,
        dlc: 8,
        data: [1, 2, 3, 4, 5, 6, 7, id as u8],
    };
    let cdr = |f: &Frame, frame_id: &str| {
        let mut v = Vec::new();
        cdr::encode_frame(f, frame_id, &mut v);
        v
    };
    let mut records = Vec::new();
    put_frame_schema_and_can0(&mut records);
    put_record(
        &mut records,
        0x04,
        &channel_body(2, 1, "/bus/foreign", "cdr"),
    );
    put_record(
        &mut records,
        0x04,
        &channel_body(3, 0, "/rig/events", "json"),
    );
    put_record(
        &mut records,
        0x04,
        &channel_body(4, 0, "/camera", "protobuf"),
    );
    let own = cdr(&frame(0x101, 10), "can0");
    put_record(&mut records, 0x05, &message_body(1, 10, &own));
    let mut bad_dlc = cdr(&frame(0x102, 11), "can0");
    let dlc_at = bad_dlc.len() - 9;
    bad_dlc[dlc_at] = 9;
    put_record(&mut records, 0x05, &message_body(1, 11, &bad_dlc));
    let named = cdr(&frame(0x1abc_def0, 12), "can7");
    put_record(&mut records, 0x05, &message_body(2, 12, &named));
    let unnamed = cdr(&frame(0x111, 13), "");
    put_record(&mut records, 0x05, &message_body(2, 13, &unnamed));
    put_record(&mut records, 0x05, &message_body(3, 14, br#"{"a":1}"#));
    // JSON bytes that happen to decode as CDR must still arrive as JSON.
    put_record(&mut records, 0x05, &message_body(3, 15, &own));
    put_record(&mut records, 0x05, &message_body(4, 16, b"\x08\x01"));
    put_record(&mut records, 0x05, &message_body(9, 17, &own));
    put_record(&mut records, 0x05, &[1, 0, 0, 0, 0]);
    put_record(&mut records, 0x05, &message_body(1, 18, &own[..20]));
    // Last: a record that claims more bytes than the chunk has left.
    records.extend_from_slice(&[0x05, 0xe8, 0x03, 0, 0, 0, 0, 0, 0, 1, 2, 3]);

    mcap_with_one_chunk(&records)
}

/// A whole MCAP file around one uncompressed chunk of `records`.
fn mcap_with_one_chunk(records: &[u8]) -> Vec<u8> {
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&10u64.to_le_bytes());
    chunk.extend_from_slice(&18u64.to_le_bytes());
    chunk.extend_from_slice(&(records.len() as u64).to_le_bytes());
    chunk.extend_from_slice(&0u32.to_le_bytes());
    put_str(&mut chunk, "");
    chunk.extend_from_slice(&(records.len() as u64).to_le_bytes());
    chunk.extend_from_slice(records);

    let mut file = b"\x89MCAP0\r\n".to_vec();
    let mut header = Vec::new();
    put_str(&mut header, "");
    put_str(&mut header, "hand-built");
    put_record(&mut file, 0x01, &header);
    put_record(&mut file, 0x06, &chunk);
    put_record(&mut file, 0x0f, &0u32.to_le_bytes());
    put_record(&mut file, 0x02, &[0; 20]);
    file.extend_from_slice(b"\x89MCAP0\r\n");
    file
}

#[test]
fn every_kind_of_record_reads_the_same_with_1_2_and_3_threads() {
    let bytes = every_kind_of_record();
    let (items, report) = read_bytes(&bytes, 1);
    let frame_items: Vec<(String, u32, u64)> = items
        .iter()
        .filter_map(|i| match i {
            OwnedItem::Frame { iface, frame, .. } => {
                Some((iface.clone(), frame.id, frame.timestamp_ns))
            }
            _ => None,
        })
        .collect();
    assert_eq!(
        frame_items,
        [
            ("can0".to_string(), 0x101, 10),
            ("can7".to_string(), 0x1abc_def0, 12),
            ("bus/foreign".to_string(), 0x111, 13),
        ]
    );
    let json: Vec<u64> = items
        .iter()
        .filter_map(|i| match i {
            OwnedItem::Json { log_time_ns, .. } => Some(*log_time_ns),
            _ => None,
        })
        .collect();
    assert_eq!(json, [14, 15]);
    assert_eq!(
        (
            report.frames,
            report.json_messages,
            report.other_messages,
            report.unknown_channel_messages,
        ),
        (3, 2, 1, 1)
    );
    // Bad DLC, short header, data cut inside the frame, and the overrun.
    assert_eq!(report.malformed_messages, 4, "{report:?}");
    let first = report.first_problem.as_deref().unwrap();
    assert!(
        first.contains("/can/can0/rx") && first.contains("dlc"),
        "{first}"
    );
    for threads in [2, 3] {
        let (many, many_report) = read_bytes(&bytes, threads);
        assert!(many == items, "threads = {threads}: items differ");
        assert_eq!(many_report, report, "threads = {threads}");
    }
}

#[test]
fn a_chunk_of_tiny_records_is_walked_the_same_by_any_thread_count() {
    // 200 empty message records (9 bytes each) and one good frame: more
    // than one record per 16 bytes, so a worker hands the walk back.
    let mut records = Vec::new();
    put_frame_schema_and_can0(&mut records);
    for _ in 0..200 {
        put_record(&mut records, 0x05, &[]);
    }
    let frame = Frame {
        timestamp_ns: 5,
        id: 0x101,
        is_extended: false,
        is_rtr: false,
        is_error: false,
        dlc: 8,
        data: [9; 8],
    };
    let mut cdr_bytes = Vec::new();
    cdr::encode_frame(&frame, "can0", &mut cdr_bytes);
    put_record(&mut records, 0x05, &message_body(1, 5, &cdr_bytes));
    let bytes = mcap_with_one_chunk(&records);
    let (items, report) = read_bytes(&bytes, 1);
    assert_eq!((report.frames, report.malformed_messages), (1, 200));
    assert!(matches!(items.last(), Some(OwnedItem::Frame { frame: f, .. }) if *f == frame));
    for threads in [2, 3] {
        let (many, many_report) = read_bytes(&bytes, threads);
        assert!(many == items, "threads = {threads}");
        assert_eq!(many_report, report, "threads = {threads}");
    }
}

/// Another recorder's frames name their interface in `frame_id`: each
/// message keeps its own name when it changes (the UTF-8 check is done once
/// per name, not per message), an empty one falls back to the topic, and a
/// name that is not UTF-8 drops that message, counted and named.
#[test]
fn foreign_frame_ids_name_each_message_and_bad_ones_are_counted() {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let schema = w
        .add_schema(
            cdr::FRAME_SCHEMA_NAME,
            "ros2msg",
            cdr::FRAME_SCHEMA_TEXT.as_bytes(),
        )
        .unwrap();
    let channel = w
        .add_channel(schema, "/from_can_bus", "cdr", &BTreeMap::new())
        .unwrap();
    // Then names that the reader compares as words (up to 8 bytes) and as
    // slices (longer): differing only in their last byte, and "ab" against
    // "ab\0", whose words are equal and whose lengths are not.
    // A repeated bad name is dropped twice: with two threads the worker
    // marks the repeat, and the reader must not name it by the last good one.
    let ids: [&[u8]; 15] = [
        b"can0",
        b"can0",
        b"can1",
        b"",
        b"can\xff",
        b"can\xff",
        b"can1",
        b"can0",
        b"can01234",
        b"can01235",
        b"can012345",
        b"can012346",
        b"ab",
        b"ab\0",
        b"ab",
    ];
    for (i, id) in ids.iter().enumerate() {
        let frame = Frame {
            timestamp_ns: 1_000 + i as u64,
            id: 0x100 + i as u32,
            dlc: 8,
            data: [i as u8; 8],
            ..Frame::default()
        };
        // encode_frame takes a &str: write a same-length name, then patch
        // in the bytes (4 after the 16-byte head).
        let mut buf = Vec::new();
        let placeholder = "x".repeat(id.len());
        cdr::encode_frame(&frame, &placeholder, &mut buf);
        buf[16..16 + id.len()].copy_from_slice(id);
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: frame.timestamp_ns,
                publish_time: frame.timestamp_ns,
            },
            &buf,
        )
        .unwrap();
    }
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    for threads in [1, 2, 3] {
        let (items, report) = read_bytes(&bytes, threads);
        let got: Vec<(String, u32)> = items
            .iter()
            .filter_map(|it| match it {
                OwnedItem::Frame { iface, frame, .. } => Some((iface.clone(), frame.id)),
                _ => None,
            })
            .collect();
        let want: Vec<(String, u32)> = [
            ("can0", 0x100),
            ("can0", 0x101),
            ("can1", 0x102),
            ("from_can_bus", 0x103),
            ("can1", 0x106),
            ("can0", 0x107),
            ("can01234", 0x108),
            ("can01235", 0x109),
            ("can012345", 0x10a),
            ("can012346", 0x10b),
            ("ab", 0x10c),
            ("ab\0", 0x10d),
            ("ab", 0x10e),
        ]
        .iter()
        .map(|(n, id)| (n.to_string(), *id))
        .collect();
        assert_eq!(got, want, "{threads} thread(s)");
        assert_eq!(report.malformed_messages, 2);
        let p = report.first_problem.as_deref().unwrap();
        assert!(
            p.contains("/from_can_bus") && p.contains("frame_id is not UTF-8"),
            "{p}"
        );
    }
}

// ---------------------------------------------------------------------------
// the writer against the mcap crate's
// ---------------------------------------------------------------------------

/// One step of a recording, for writing the same file with our writer and
/// with the `mcap` crate's.
enum Op {
    Attach(&'static str, Vec<u8>),
    Metadata(&'static str, BTreeMap<String, String>),
    Frame(&'static str, Direction, Frame),
    Json(&'static str, u64, String),
    Flush,
}

/// Frames on two interfaces and both directions, the three JSON topics,
/// attachments and metadata before and between chunks, and chunks closed
/// by hand (all within one second and far under the size limit, so that
/// neither writer closes one by itself).
fn script() -> Vec<Op> {
    let mut rng = Rng(0xc0ffee);
    let mut ops = vec![
        Op::Attach("rig.toml", b"[rig]\nname = \"reference\"\n".to_vec()),
        Op::Metadata(
            "chainrig",
            [("operator", "test"), ("plan", "p1")]
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .into(),
        ),
    ];
    for i in 0..3_000u64 {
        let frame = rig_frame(i, &mut rng);
        let (iface, dir) = rig_channel(i);
        ops.push(Op::Frame(iface, dir, frame));
        let t = frame.timestamp_ns;
        if i % 40 == 0 {
            ops.push(Op::Json(
                SIGNALS_TOPIC,
                t,
                format!(r#"{{"t_session_s":{i}}}"#),
            ));
        }
        if i % 1_000 == 500 {
            ops.push(Op::Json(EVENTS_TOPIC, t, format!(r#"{{"type":"e{i}"}}"#)));
            ops.push(Op::Flush);
        }
        if i == 1_700 {
            ops.push(Op::Json(RESULTS_TOPIC, t, r#"{"valid":true}"#.into()));
            ops.push(Op::Attach("rig.dbc", b"VERSION \"\"\n".to_vec()));
            ops.push(Op::Metadata("empty", BTreeMap::new()));
        }
    }
    ops
}

fn write_ours(ops: &[Op], compression: Compression, indexes: bool) -> Vec<u8> {
    let opts = WriterOptions {
        compression,
        emit_message_indexes: indexes,
        ..WriterOptions::default()
    };
    let mut w = RecordingWriter::from_writer(Cursor::new(Vec::new()), opts).unwrap();
    for op in ops {
        apply(&mut w, op).unwrap();
    }
    w.finish_into_inner().unwrap().0.into_inner()
}

fn apply<W: std::io::Write>(w: &mut RecordingWriter<W>, op: &Op) -> Result<(), RecordError> {
    match op {
        Op::Attach(name, data) => w.attach(name, "text/plain", T0, data),
        Op::Metadata(name, map) => w.write_metadata(name, map.clone()),
        Op::Frame(iface, dir, f) => w.write_frame(iface, *dir, f),
        Op::Json(topic, t, json) => w.write_json(topic, *t, json.as_bytes()),
        Op::Flush => w.flush_chunk(),
    }
}

/// The same steps through the `mcap` crate's writer, as chainrig wrote
/// recordings before it laid them out itself.
fn write_crates(ops: &[Op], compression: Option<mcap::Compression>, indexes: bool) -> Vec<u8> {
    use chainrig::io::mcap::layout::*;
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .compression_level(1)
        .compression_threads(0)
        .chunk_size(None)
        .emit_message_indexes(indexes)
        .library(concat!("chainrig/", env!("CARGO_PKG_VERSION")))
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let mut frame_schema = None;
    let mut channels: BTreeMap<String, (u16, u32)> = BTreeMap::new();
    let none = BTreeMap::new();
    for op in ops {
        match op {
            Op::Attach(name, data) => w
                .attach(&mcap::Attachment {
                    log_time: T0,
                    create_time: T0,
                    name: name.to_string(),
                    media_type: "text/plain".into(),
                    data: data.into(),
                })
                .unwrap(),
            Op::Metadata(name, map) => w
                .write_metadata(&mcap::records::Metadata {
                    name: name.to_string(),
                    metadata: map.clone(),
                })
                .unwrap(),
            Op::Flush => w.flush().unwrap(),
            Op::Frame(iface, dir, f) => {
                let topic = format!("/can/{iface}/{}", dir.as_str());
                if !channels.contains_key(&topic) {
                    let schema = *frame_schema.get_or_insert_with(|| {
                        w.add_schema(
                            cdr::FRAME_SCHEMA_NAME,
                            FRAME_SCHEMA_ENCODING,
                            cdr::FRAME_SCHEMA_TEXT.as_bytes(),
                        )
                        .unwrap()
                    });
                    let id = w
                        .add_channel(schema, &topic, FRAME_MESSAGE_ENCODING, &none)
                        .unwrap();
                    channels.insert(topic.clone(), (id, 0));
                }
                let (id, seq) = channels.get_mut(&topic).unwrap();
                let mut data = Vec::new();
                cdr::encode_frame(f, iface, &mut data);
                let header = mcap::records::MessageHeader {
                    channel_id: *id,
                    sequence: *seq,
                    log_time: f.timestamp_ns,
                    publish_time: f.timestamp_ns,
                };
                w.write_to_known_channel(&header, &data).unwrap();
                *seq += 1;
            }
            Op::Json(topic, t, json) => {
                if !channels.contains_key(*topic) {
                    let known = json_topic(topic).unwrap();
                    let (name, text) = (known.schema_name, &known.schema);
                    let schema = w
                        .add_schema(name, JSON_SCHEMA_ENCODING, text.as_bytes())
                        .unwrap();
                    let id = w
                        .add_channel(schema, topic, JSON_MESSAGE_ENCODING, &none)
                        .unwrap();
                    channels.insert(topic.to_string(), (id, 0));
                }
                let (id, seq) = channels.get_mut(*topic).unwrap();
                let header = mcap::records::MessageHeader {
                    channel_id: *id,
                    sequence: *seq,
                    log_time: *t,
                    publish_time: *t,
                };
                w.write_to_known_channel(&header, json.as_bytes()).unwrap();
                *seq += 1;
            }
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// Every record of a file as the `mcap` crate reads it with every CRC
/// checked (chunks, data section, summary), chunks opened: (opcode, body).
fn crate_records(bytes: &[u8]) -> Vec<(u8, Vec<u8>)> {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut r = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_check_finishes_after_end_magic(true),
    );
    let (mut fed, mut out) = (0, Vec::new());
    while let Some(event) = r.next_event() {
        match event.expect("the mcap crate reads the file, every CRC checked") {
            LinearReadEvent::ReadRequest(n) => {
                let n = n.min(bytes.len() - fed);
                r.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                r.notify_read(n);
                fed += n;
            }
            LinearReadEvent::Record { opcode, data } => out.push((opcode, data.to_vec())),
        }
    }
    out
}

/// Uncompressed, the writer's file is the `mcap` crate's byte for byte,
/// with and without message indexes: same records, framing, ids, indexes,
/// statistics, summary offsets and CRCs.
#[test]
fn uncompressed_files_are_the_mcap_crates_byte_for_byte() {
    let ops = script();
    for indexes in [false, true] {
        let ours = write_ours(&ops, Compression::None, indexes);
        let theirs = write_crates(&ops, None, indexes);
        assert_eq!(ours.len(), theirs.len(), "message indexes {indexes}");
        let first = ours.iter().zip(&theirs).position(|(a, b)| a != b);
        assert_eq!(
            first, None,
            "message indexes {indexes}: first differing byte"
        );
        let records = crate_records(&ours);
        let count = |opcode| records.iter().filter(|r| r.0 == opcode).count();
        use mcap::records::op;
        assert_eq!(count(op::MESSAGE) as u64, 3_000 + 75 + 3 + 1);
        assert_eq!(count(op::MESSAGE_INDEX) > 0, indexes);
        assert_eq!((count(op::ATTACHMENT), count(op::METADATA)), (2, 2));
        assert_eq!(count(op::CHUNK_INDEX), 5);
    }
}

/// Compressed, only the chunks' bytes differ (one zstd call per chunk
/// against a stream), and so the offsets and sizes that follow from them:
/// every record inside the chunks and every summary record that holds no
/// offset is the crate's, and the crate reads the file with every CRC
/// checked. So does our reader, item for item with the uncompressed file.
#[test]
fn compressed_files_hold_the_mcap_crates_records() {
    let ops = script();
    let offsets = [
        mcap::records::op::CHUNK_INDEX,
        mcap::records::op::ATTACHMENT_INDEX,
        mcap::records::op::METADATA_INDEX,
        mcap::records::op::SUMMARY_OFFSET,
        mcap::records::op::FOOTER,
        mcap::records::op::DATA_END,
    ];
    let (plain, _) = read_bytes(&write_ours(&ops, Compression::None, false), 1);
    for (ours, theirs) in [
        (Compression::Zstd { level: 1 }, mcap::Compression::Zstd),
        (Compression::Lz4, mcap::Compression::Lz4),
    ] {
        for indexes in [false, true] {
            let mine = write_ours(&ops, ours, indexes);
            let a = crate_records(&mine);
            let b = crate_records(&write_crates(&ops, Some(theirs), indexes));
            let ops_of = |r: &[(u8, Vec<u8>)]| r.iter().map(|(o, _)| *o).collect::<Vec<_>>();
            assert_eq!(ops_of(&a), ops_of(&b), "{ours:?}, indexes {indexes}");
            for (i, (x, y)) in a.iter().zip(&b).enumerate() {
                if !offsets.contains(&x.0) {
                    assert_eq!(x, y, "{ours:?}, indexes {indexes}: record {i}");
                }
            }
            let (items, report) = read_bytes(&mine, 2);
            assert_eq!(items, plain, "{ours:?}");
            assert!(report.skipped.is_empty(), "{report:?}");
        }
    }
}

/// Takes `room` bytes (kept in `taken`, shared, since a failed writer is
/// not handed back), then fails every write as a full disk does.
struct FullAfter {
    taken: std::rc::Rc<std::cell::RefCell<Vec<u8>>>,
    room: usize,
}

impl std::io::Write for FullAfter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut taken = self.taken.borrow_mut();
        let n = buf.len().min(self.room - taken.len());
        if n == 0 && !buf.is_empty() {
            return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
        }
        taken.extend_from_slice(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A write that fails (the disk full in the middle of a chunk) names the
/// byte it was writing at, and from then on the writer refuses to write:
/// no later chunk and no summary (not even when dropped) lands after the
/// cut, so the file reads back up to its last whole chunk with nothing
/// lost before it.
#[test]
fn a_failed_write_names_its_offset_and_nothing_is_written_after_it() {
    let ops = script();
    let full = write_ours(&ops, Compression::None, false);
    let (all, _) = read_bytes(&full, 1);
    // Cut inside the third chunk: find it from the summary.
    let chunks = mcap::Summary::read(&full).unwrap().unwrap().chunk_indexes;
    let cut = (chunks[2].chunk_start_offset + chunks[2].chunk_length / 2) as usize;
    let taken = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
    let opts = WriterOptions {
        compression: Compression::None,
        ..WriterOptions::default()
    };
    let out = FullAfter {
        taken: taken.clone(),
        room: cut,
    };
    let mut w = RecordingWriter::from_writer(out, opts).unwrap();
    let mut errors = Vec::new();
    for op in &ops {
        if let Err(e) = apply(&mut w, op) {
            errors.push(e.to_string());
        }
    }
    assert!(w.finish().is_err(), "finishing a broken recording fails");
    let first = &errors[0];
    let at = chunks[2].chunk_start_offset;
    assert!(
        first.contains(&format!("writing the recording failed at byte {at}"))
            && first.contains("No space left on device"),
        "{first}"
    );
    assert!(
        errors[1..]
            .iter()
            .all(|e| e.contains("an earlier write to this recording failed")),
        "{errors:?}"
    );
    let written = taken.borrow().clone();
    assert_eq!(written.len(), cut, "nothing past the cut");
    assert_eq!(&written[..], &full[..cut]);
    let (items, report) = read_bytes(&written, 1);
    assert!(report.truncated.is_some(), "{report:?}");
    // Everything before the cut chunk, in order.
    let before_cut = read_bytes(&full[..at as usize], 1).0;
    assert!(!before_cut.is_empty());
    assert_eq!(items, before_cut);
    assert_eq!(&all[..items.len()], &items[..]);
}
