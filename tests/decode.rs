//! `chainrig decode` against cantools: a DBC of our own making that covers
//! Intel and Motorola, signed, IEEE float and double, odd lengths and
//! positions, 64-bit signals, decimal and integer factors with offsets, an
//! extended id, simple multiplexing and value tables; thousands of frames
//! with seeded random payloads (some short, some of unknown ids, on two
//! interfaces, rx and tx) written into a real MCAP and a candump log; the
//! real binary decodes them; `scripts/py/cantools_decode.py` decodes the
//! same files with cantools (reading them with the official mcap/mcap_ros2
//! and python-can readers), and every value must agree to the bit.

mod support;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::process::Command;

use chainrig::core::frame::{Direction, Frame};
use chainrig::io::mcap::{RecordingWriter, WriterOptions};
use parquet::basic::Compression;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::Field;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use support::cli::{chainrig, chainrig_err, python, read_csv, s, scratch};

const EXT_ID: u32 = 0x18FF_0010;
const UNKNOWN_ID: u32 = 0x7AB;
const T0_NS: u64 = 1_767_225_600_000_000_000;
const FRAMES: usize = 20_000;

fn header() -> &'static str {
    "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: Node\n\n"
}

/// Every layout the issue names. Bit maps (no overlaps within a byte order):
/// Mixed: Small bits 5-7; Temp 8-19; Gain 20-23; MotoSpeed byte 3 and
/// byte 4 bits 7-3 (13 bits across bytes); MotoSigned byte 5 bits 2-0, byte
/// 6, byte 7 bits 7-3 (16 bits at an odd start).
fn test_dbc() -> String {
    format!(
        "{}\
BO_ 256 Mixed: 8 Node
 SG_ Small : 5|3@1+ (1,0) [0|7] \"\" Node
 SG_ Temp : 8|12@1- (0.1,-40) [0|0] \"degC\" Node
 SG_ Gain : 20|4@1+ (3,7) [0|0] \"\" Node
 SG_ MotoSpeed : 31|13@0+ (0.01,0) [0|0] \"rpm\" Node
 SG_ MotoSigned : 42|16@0- (1e-3,0.5) [0|0] \"N.m\" Node

BO_ 512 Wide64: 8 Node
 SG_ U64 : 0|64@1+ (0.001,0) [0|0] \"\" Node

BO_ 513 S64M: 8 Node
 SG_ S64 : 7|64@0- (2,1) [0|0] \"\" Node

BO_ 768 Floats: 8 Node
 SG_ F32 : 0|32@1- (1,0) [0|0] \"\" Node
 SG_ F32M : 39|32@0- (0.5,10) [0|0] \"bar\" Node

BO_ 769 Double: 8 Node
 SG_ D64 : 0|64@1- (0.01,-3) [0|0] \"\" Node

BO_ {} ExtMsg: 8 Node
 SG_ Odd : 3|17@1+ (0.07,0.3) [0|0] \"\" Node
 SG_ OddM : 60|5@0- (1,-2) [0|0] \"\" Node

BO_ 1024 Muxed: 8 Node
 SG_ Page M : 0|2@1+ (1,0) [0|3] \"\" Node
 SG_ A m0 : 8|16@1+ (0.01,0) [0|0] \"V\" Node
 SG_ B m1 : 8|16@1- (1e-3,-1) [0|0] \"A\" Node
 SG_ C m1 : 31|8@0+ (1,0) [0|0] \"\" Node
 SG_ Plain : 56|8@1- (0.5,0) [0|0] \"\" Node

BO_ 1536 Odo: 8 Node
 SG_ Odometer : 8|55@1+ (1,0) [0|0] \"km\" Node

BO_ 1280 Gear: 4 Node
 SG_ Gear : 0|4@1+ (1,0) [0|15] \"\" Node
 SG_ Mode : 4|4@1+ (1,0) [0|15] \"\" Node
 SG_ Level : 8|24@1+ (0.01,0) [0|0] \"%\" Node

VAL_ 1280 Gear 0 \"Park\" 1 \"Reverse\" 2 \"Neutral\" 3 \"Drive\" ;
VAL_ 1280 Mode 0 \"Off\" 15 \"Fault\" ;
SIG_VALTYPE_ 768 F32 : 1;
SIG_VALTYPE_ 768 F32M : 1;
SIG_VALTYPE_ 769 D64 : 2;
",
        header(),
        EXT_ID | 1 << 31
    )
}

/// (id, extended, DBC length) of every message of [`test_dbc`].
const MESSAGES: [(u32, bool, u8); 9] = [
    (0x100, false, 8),
    (0x200, false, 8),
    (0x201, false, 8),
    (0x300, false, 8),
    (0x301, false, 8),
    (EXT_ID, true, 8),
    (0x400, false, 8),
    (0x500, false, 4),
    (0x600, false, 8),
];

struct Generated {
    iface: String,
    dir: Direction,
    frame: Frame,
}

/// Seeded random frames: 4 % of an id the DBC does not know, 5 % shorter
/// than their message, every 7th on can1, every 5th sent (tx). The bytes
/// beyond the DLC are random too: a decoder that reads them is caught.
fn random_frames(seed: u64) -> Vec<Generated> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    (0..FRAMES)
        .map(|i| {
            let (id, is_extended, len) = if rng.random_range(0..100) < 4 {
                (UNKNOWN_ID, false, 8)
            } else {
                MESSAGES[rng.random_range(0..MESSAGES.len())]
            };
            let dlc = if rng.random_range(0..100) < 5 {
                rng.random_range(0..len)
            } else {
                len
            };
            Generated {
                iface: if i % 7 == 0 { "can1" } else { "can0" }.to_string(),
                dir: if i % 5 == 0 {
                    Direction::Tx
                } else {
                    Direction::Rx
                },
                frame: Frame {
                    timestamp_ns: T0_NS + i as u64 * 1000,
                    id,
                    is_extended,
                    dlc,
                    data: rng.random::<u64>().to_le_bytes(),
                    ..Frame::default()
                },
            }
        })
        .collect()
}

fn write_mcap(frames: &[Generated], path: &Path) {
    let mut w = RecordingWriter::create(path, WriterOptions::default()).unwrap();
    for g in frames {
        w.write_frame(&g.iface, g.dir, &g.frame).unwrap();
    }
    w.finish().unwrap();
}

fn write_candump(frames: &[Generated], path: &Path) {
    let mut text = String::new();
    for g in frames {
        let f = &g.frame;
        let us = f.timestamp_ns / 1000;
        let id = if f.is_extended {
            format!("{:08X}", f.id)
        } else {
            format!("{:03X}", f.id)
        };
        let data: String = f.data[..usize::from(f.dlc)]
            .iter()
            .map(|b| format!("{b:02X}"))
            .collect();
        text.push_str(&format!(
            "({}.{:06}) {} {id}#{data}\n",
            us / 1_000_000,
            us % 1_000_000,
            g.iface
        ));
    }
    std::fs::write(path, text).unwrap();
}

/// (frame index, message, signal) → (value bits, label).
type Key = (u64, String, String);
/// A value as cantools' script writes it: `i` and the digits of an exact
/// integer, or the 16 hex digits of a double's bits.
type Decoded = BTreeMap<Key, (String, String)>;

/// A CSV (or Parquet-as-text) number in [`Decoded`]'s form: digits alone
/// are an exact integer, anything else a double.
fn value_key(v: &str) -> String {
    match v.parse::<i128>() {
        Ok(i) => format!("i{i}"),
        Err(_) => format!("{:016x}", v.parse::<f64>().unwrap().to_bits()),
    }
}

/// cantools' decoding of `input`, and the frames it counted short.
fn cantools(dbc: &Path, input: &Path) -> (Decoded, u64) {
    cantools_n(dbc, input, FRAMES)
}

fn cantools_n(dbc: &Path, input: &Path, frames: usize) -> (Decoded, u64) {
    let out = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/py/cantools_decode.py"))
        .arg(dbc)
        .arg(input)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "cantools_decode.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut map = Decoded::new();
    let mut short = None;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# frames ") {
            let parts: Vec<&str> = rest.split(' ').collect();
            assert_eq!(
                parts[0].parse::<usize>().unwrap(),
                frames,
                "python read every frame"
            );
            short = Some(parts[2].parse().unwrap());
            continue;
        }
        let p: Vec<&str> = line.split('\t').collect();
        assert_eq!(p.len(), 5, "{line}");
        map.insert(
            (p[0].parse().unwrap(), p[1].into(), p[2].into()),
            (p[3].into(), p[4].into()),
        );
    }
    (map, short.expect("the summary line"))
}

/// Our long CSV (with labels) keyed like [`cantools`]; checks each row's
/// channel, dir and id against the frame it came from.
fn ours_long_csv(path: &Path, frames: &[Generated], candump: bool) -> Decoded {
    let index: HashMap<u64, usize> = frames
        .iter()
        .enumerate()
        .map(|(i, g)| (g.frame.timestamp_ns, i))
        .collect();
    let mut map = Decoded::new();
    for row in read_csv(path) {
        let i = index[&row["time_ns"].parse::<u64>().unwrap()];
        let g = &frames[i];
        assert_eq!(row["channel"], g.iface);
        let dir = if candump { "rx" } else { g.dir.as_str() };
        assert_eq!(row["dir"], dir);
        assert_eq!(row["can_id"], g.frame.id.to_string());
        let old = map.insert(
            (i as u64, row["message"].clone(), row["signal"].clone()),
            (value_key(&row["value"]), row["label"].clone()),
        );
        assert!(old.is_none(), "one row per (frame, signal)");
    }
    map
}

/// Every key in both, every value equal to the bit (NaN equals NaN: the
/// text form does not keep payloads), every label equal. On a difference,
/// the worst one (in ulps) is printed.
fn assert_agree(ours: &Decoded, truth: &Decoded) {
    let missing: Vec<_> = truth
        .keys()
        .filter(|k| !ours.contains_key(*k))
        .take(5)
        .collect();
    let extra: Vec<_> = ours
        .keys()
        .filter(|k| !truth.contains_key(*k))
        .take(5)
        .collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "rows differ: missing (cantools has, we lack) {missing:?}; extra {extra:?}"
    );
    let mut worst: Option<(u64, &Key, f64, f64)> = None;
    let mut differing = 0;
    for (k, (theirs, label)) in truth {
        let (mine, my_label) = &ours[k];
        assert_eq!(my_label, label, "label of {k:?}");
        if mine == theirs {
            continue;
        }
        // An integer is exact on both sides or it is a difference.
        assert!(
            !mine.starts_with('i') && !theirs.starts_with('i'),
            "{k:?}: ours {mine}, cantools {theirs}"
        );
        let (mb, tb) = (
            u64::from_str_radix(mine, 16).unwrap(),
            u64::from_str_radix(theirs, 16).unwrap(),
        );
        let (a, b) = (f64::from_bits(mb), f64::from_bits(tb));
        if a.is_nan() && b.is_nan() {
            continue;
        }
        differing += 1;
        let ulps = (mb as i64).wrapping_sub(tb as i64).unsigned_abs();
        if worst.is_none_or(|w| ulps > w.0) {
            worst = Some((ulps, k, a, b));
        }
    }
    if let Some((ulps, k, a, b)) = worst {
        panic!(
            "{differing} of {} values differ from cantools; the worst: {k:?}: ours {a:e} \
             ({:016x}), cantools {b:e} ({:016x}), {ulps} ulp",
            truth.len(),
            a.to_bits(),
            b.to_bits()
        );
    }
}

/// The truth must exercise what the test claims to cover.
fn assert_covers(truth: &Decoded) {
    for signal in [
        "Small",
        "Temp",
        "Gain",
        "MotoSpeed",
        "MotoSigned",
        "U64",
        "S64",
        "F32",
        "F32M",
        "D64",
        "Odd",
        "OddM",
        "Page",
        "A",
        "B",
        "C",
        "Plain",
        "Gear",
        "Mode",
        "Level",
        "Odometer",
    ] {
        let n = truth.keys().filter(|k| k.2 == signal).count();
        assert!(n > 100, "{signal}: only {n} values");
    }
    // Integers past 2^53, where a double would round: compared exactly.
    let wide_ints = truth
        .iter()
        .filter(|(k, v)| {
            k.2 == "Odometer"
                && v.0
                    .strip_prefix('i')
                    .is_some_and(|i| i.parse::<u64>().unwrap() > 1 << 53)
        })
        .count();
    assert!(wide_ints > 100, "{wide_ints} odometer values past 2^53");
    let labelled = truth.values().filter(|v| !v.1.is_empty()).count();
    assert!(labelled > 500, "{labelled} labels");
    assert!(truth.len() > 35_000, "{} values", truth.len());
}

fn first_short(frames: &[Generated]) -> (usize, &Generated) {
    frames
        .iter()
        .enumerate()
        .find(|(_, g)| {
            MESSAGES.iter().any(|&(id, ext, len)| {
                id == g.frame.id && ext == g.frame.is_extended && g.frame.dlc < len
            })
        })
        .expect("some frame is short")
}

fn decode_ok(args: &[&str]) -> String {
    let out = chainrig(args);
    assert!(
        out.status.success(),
        "chainrig {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stderr).unwrap()
}

fn check_short_warning(stderr: &str, short: u64, frames: &[Generated]) {
    let (i, g) = first_short(frames);
    let want = format!("warning: {short} frame(s) were shorter than a signal needs; ");
    assert!(stderr.contains(&want), "{want} not in:\n{stderr}");
    let id = if g.frame.is_extended {
        format!("0x{:08X}, extended", g.frame.id)
    } else {
        format!("0x{:X}", g.frame.id)
    };
    let want = format!("The first: frame {i} (counting from 0), id {id} (");
    assert!(stderr.contains(&want), "{want} not in:\n{stderr}");
}

#[test]
fn decode_agrees_with_cantools_to_the_bit_on_mcap_and_candump() {
    let dir = scratch("decode-cantools");
    let dbc = dir.join("test.dbc");
    std::fs::write(&dbc, test_dbc()).unwrap();
    let frames = random_frames(12);

    // MCAP, rx and tx on two interfaces.
    let rec = dir.join("rec.mcap");
    write_mcap(&frames, &rec);
    let long = dir.join("long.csv");
    let err = decode_ok(&[
        "decode",
        s(&rec),
        "--dbc",
        s(&dbc),
        "--labels",
        "--out",
        s(&long),
    ]);
    let (truth, short) = cantools(&dbc, &rec);
    assert_covers(&truth);
    let ours = ours_long_csv(&long, &frames, false);
    assert_agree(&ours, &truth);
    check_short_warning(&err, short, &frames);
    check_undecoded_warnings(&err, &frames);
    assert!(
        err.contains(&format!("from {} of {FRAMES} frames (MCAP)", {
            let mut f: Vec<u64> = truth.keys().map(|k| k.0).collect();
            f.dedup();
            f.len()
        })),
        "{err}"
    );

    // The same frames as a candump log.
    let log = dir.join("rec.log");
    write_candump(&frames, &log);
    let long_log = dir.join("long-log.csv");
    let err = decode_ok(&[
        "decode",
        s(&log),
        "--dbc",
        s(&dbc),
        "--labels",
        "--out",
        s(&long_log),
    ]);
    let (truth_log, short_log) = cantools(&dbc, &log);
    assert_eq!(truth_log, truth, "cantools reads both files alike");
    assert_agree(&ours_long_csv(&long_log, &frames, true), &truth_log);
    check_short_warning(&err, short_log, &frames);
    check_undecoded_warnings(&err, &frames);
    assert!(err.contains("(candump log)"), "{err}");
}

/// The warnings for frames no row came from, counted from the generated
/// frames themselves: the unknown id's, and the Muxed frames whose Page
/// (bits 0–1) reads 2 or 3, which no signal of the DBC has.
fn check_undecoded_warnings(err: &str, frames: &[Generated]) {
    let unknown = frames
        .iter()
        .filter(|g| g.frame.id == UNKNOWN_ID && !g.frame.is_extended)
        .count();
    let line = err
        .lines()
        .find(|l| l.starts_with(&format!("warning: {unknown} frame(s) of 1 id(s) that ")))
        .unwrap_or_else(|| panic!("no unknown-id warning in {err}"));
    assert!(
        line.ends_with(&format!(
            "test.dbc does not define were not decoded: 0x{UNKNOWN_ID:X} ({unknown})"
        )),
        "{line}"
    );
    let page = |k: u8| {
        frames
            .iter()
            .filter(|g| g.frame.id == 0x400 && g.frame.dlc >= 1 && g.frame.data[0] & 3 == k)
            .count()
    };
    let (p2, p3) = (page(2), page(3));
    let named = if p2 >= p3 {
        format!("Muxed.Page = 2 ({p2}), Muxed.Page = 3 ({p3})")
    } else {
        format!("Muxed.Page = 3 ({p3}), Muxed.Page = 2 ({p2})")
    };
    assert!(
        err.contains(&format!(
            "warning: {} frame(s) carry a multiplexer value no signal of their message has; \
             their multiplexed signals were not decoded: {named}",
            p2 + p3
        )),
        "{err}"
    );
}

/// Whether a Parquet cell holds what the CSV's text says: a double to the
/// bit (the CSV's integers through f64, as a double column must hold
/// them), an integer exactly, text as it is.
fn cell_matches(f: &Field, v: &str) -> bool {
    match f {
        Field::Null => v.is_empty(),
        Field::Long(i) => v.parse::<i128>() == Ok(i128::from(*i)),
        Field::Str(t) => t == v,
        // The CSV's text keeps no NaN payload.
        Field::Double(d) if d.is_nan() => v == "NaN",
        Field::Double(d) => v.parse::<f64>().is_ok_and(|x| x.to_bits() == d.to_bits()),
        other => panic!("unexpected parquet field {other:?}"),
    }
}

/// The Parquet file's column names, rows and codecs.
fn read_parquet(path: &Path) -> (Vec<String>, Vec<Vec<Field>>, Vec<Compression>) {
    let reader = SerializedFileReader::new(std::fs::File::open(path).unwrap()).unwrap();
    let meta = reader.metadata();
    let names = meta
        .file_metadata()
        .schema_descr()
        .columns()
        .iter()
        .map(|c| c.name().to_string())
        .collect();
    let codecs = meta
        .row_groups()
        .iter()
        .flat_map(|rg| rg.columns().iter().map(|c| c.compression()))
        .collect();
    let rows = reader
        .get_row_iter(None)
        .unwrap()
        .map(|r| {
            r.unwrap()
                .get_column_iter()
                .map(|(_, f)| f.clone())
                .collect()
        })
        .collect();
    (names, rows, codecs)
}

/// The parquet rows equal the CSV's, cell for cell (numbers to the bit,
/// integers exactly). The long form's `value_int`, which the CSV does not
/// have, holds the exact integer where the CSV has one that fits an i64.
/// `int_columns`: the wide form's columns that must be INT64.
fn assert_parquet_matches_csv(pq: &Path, csv: &Path, int_columns: &[&str]) {
    let (mut names, mut rows, codecs) = read_parquet(pq);
    let mut r = csv::Reader::from_path(csv).unwrap();
    let head: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let mut value_int = None;
    if let Some(at) = names.iter().position(|n| n == "value_int") {
        names.remove(at);
        value_int = Some(rows.iter_mut().map(|r| r.remove(at)).collect::<Vec<_>>());
    }
    assert_eq!(names, head, "same columns");
    assert!(!codecs.is_empty());
    assert!(
        codecs.iter().all(|c| matches!(c, Compression::ZSTD(_))),
        "every column chunk is ZSTD: {codecs:?}"
    );
    let csv_rows: Vec<Vec<String>> = r
        .records()
        .map(|rec| rec.unwrap().iter().map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), csv_rows.len(), "row count");
    let mut ints = 0;
    for (i, (p, c)) in rows.iter().zip(&csv_rows).enumerate() {
        for ((f, v), h) in p.iter().zip(c).zip(&head) {
            assert!(cell_matches(f, v), "row {i}, {h}: parquet {f:?}, csv {v:?}");
            if int_columns.contains(&h.as_str()) && !v.is_empty() {
                assert!(
                    matches!(f, Field::Long(_)),
                    "row {i}, {h}: {f:?} is not INT64"
                );
            }
        }
        if let Some(ints_col) = &value_int {
            let v = &c[head.iter().position(|h| h == "value").unwrap()];
            let fits = v.parse::<i128>().is_ok_and(|x| i64::try_from(x).is_ok());
            assert_eq!(
                matches!(ints_col[i], Field::Long(_)),
                fits,
                "row {i}: value_int {:?} for {v}",
                ints_col[i]
            );
            if fits {
                ints += 1;
                assert!(cell_matches(&ints_col[i], v), "row {i}");
            }
        }
    }
    assert!(
        value_int.is_none() || ints > 0,
        "integer signals fill value_int"
    );
}

#[test]
fn parquet_and_wide_tables_hold_the_same_values_as_the_long_csv() {
    let dir = scratch("decode-parquet");
    let dbc = dir.join("test.dbc");
    std::fs::write(&dbc, test_dbc()).unwrap();
    let frames = random_frames(34);
    let rec = dir.join("rec.mcap");
    write_mcap(&frames, &rec);
    let out = |name: &str| dir.join(name);
    let run = |extra: &[&str], name: &str| {
        let mut args = vec!["decode", s(&rec), "--dbc", s(&dbc), "--labels", "--out"];
        let path = out(name);
        args.push(s(&path));
        args.extend_from_slice(extra);
        decode_ok(&args);
        path
    };
    let long_csv = run(&[], "long.csv");
    let long_pq = run(&[], "long.parquet");
    let wide_csv = run(&["--wide"], "wide.csv");
    let wide_pq = run(&["--wide"], "wide.parquet");

    assert_parquet_matches_csv(&long_pq, &long_csv, &[]);
    // Label columns hold text in wide form; integer signals that fit an
    // i64 are INT64 (a 64-bit unsigned one is not).
    assert_parquet_matches_csv(
        &wide_pq,
        &wide_csv,
        &[
            "Mixed.Small",
            "Mixed.Gain",
            "ExtMsg.OddM",
            "Muxed.Page",
            "Muxed.C",
            "Odo.Odometer",
        ],
    );

    // Wide = long regrouped: one row per frame, a cell exactly where the
    // long table has a row, holding its label if it has one, else its value.
    let long = read_csv(&long_csv);
    let mut by_frame: BTreeMap<u64, BTreeMap<String, (String, String)>> = BTreeMap::new();
    for r in &long {
        by_frame
            .entry(r["time_ns"].parse().unwrap())
            .or_default()
            .insert(
                format!("{}.{}", r["message"], r["signal"]),
                (r["value"].clone(), r["label"].clone()),
            );
    }
    let wide = read_csv(&wide_csv);
    assert_eq!(wide.len(), by_frame.len());
    let signal_columns = wide[0].keys().filter(|k| k.contains('.')).count();
    assert_eq!(signal_columns, 21, "one column per signal");
    for w in &wide {
        let cells = &by_frame[&w["time_ns"].parse::<u64>().unwrap()];
        for (k, v) in w.iter().filter(|(k, _)| k.contains('.')) {
            match cells.get(k) {
                None => assert_eq!(v, "", "{k} empty where the frame lacks it"),
                Some((value, label)) if label.is_empty() => assert_eq!(v, value, "{k}"),
                Some((_, label)) => assert_eq!(v, label, "{k}"),
            }
        }
    }
    // The mux pages: a Muxed row has A or B/C, never both.
    for w in wide.iter().filter(|w| w["message"] == "Muxed") {
        let a = !w["Muxed.A"].is_empty();
        let b = !w["Muxed.B"].is_empty();
        assert!(!(a && b), "{w:?}");
    }

    // --channel keeps one interface's frames.
    let can1 = read_csv(&run(&["--channel", "can1"], "can1.csv"));
    let want = long.iter().filter(|r| r["channel"] == "can1").count();
    assert!(
        want > 1000 && can1.len() == want,
        "{} of {want}",
        can1.len()
    );
    assert!(can1.iter().all(|r| r["channel"] == "can1"));

    // --signals picks by name or Message.Signal; columns in file order.
    let picked = run(&["--wide", "--signals", "Muxed.B,Gear"], "picked.csv");
    let rows = read_csv(&picked);
    let cols: Vec<&String> = rows[0].keys().filter(|k| k.contains('.')).collect();
    assert_eq!(cols.len(), 2);
    assert!(
        rows.iter()
            .all(|r| r["message"] == "Muxed" || r["message"] == "Gear")
    );
    let csv_head = std::fs::read_to_string(&picked).unwrap();
    assert!(csv_head.starts_with("time_ns,channel,dir,can_id,message,Muxed.B,Gear.Gear\n"));
}

/// Another tool's ROS 2 recording (the committed fixture, written by the
/// official mcap_ros2 writer on `/from_can_bus`) decodes like cantools.
#[test]
fn a_foreign_ros2_recording_decodes_like_cantools() {
    let dir = scratch("decode-foreign");
    let rec = support::cli::fixture("foreign-ros2.mcap");
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("rig-configs/reference-rig.dbc");
    let mut frames = Vec::new();
    chainrig::io::mcap::RecordingReader::open(&rec)
        .unwrap()
        .read(1, |item| -> Result<(), chainrig::io::mcap::RecordError> {
            if let chainrig::io::mcap::Item::Frame { iface, dir, frame } = item {
                frames.push(Generated {
                    iface: iface.to_string(),
                    dir,
                    frame,
                });
            }
            Ok(())
        })
        .unwrap();
    let stamps: std::collections::BTreeSet<u64> =
        frames.iter().map(|g| g.frame.timestamp_ns).collect();
    assert_eq!(stamps.len(), frames.len(), "timestamps name the frames");
    let out = dir.join("foreign.csv");
    let err = decode_ok(&[
        "decode",
        s(&rec),
        "--dbc",
        s(&dbc),
        "--labels",
        "--out",
        s(&out),
    ]);
    let (truth, _) = cantools_n(&dbc, &rec, frames.len());
    assert!(truth.len() > 1000, "{} values", truth.len());
    assert_agree(&ours_long_csv(&out, &frames, true), &truth);
    assert!(
        err.contains(&format!("of {} frames (MCAP)", frames.len())),
        "{err}"
    );
}

#[test]
fn bad_inputs_are_refused_naming_what_is_wrong_and_leave_no_file() {
    let dir = scratch("decode-errors");
    let dbc = dir.join("test.dbc");
    std::fs::write(&dbc, test_dbc()).unwrap();
    let frames = random_frames(5);
    let log = dir.join("rec.log");
    write_candump(&frames[..2000], &log);
    let out = dir.join("out.csv");
    let leftovers = || {
        std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(".out") || n.starts_with("out."))
            .collect::<Vec<_>>()
    };

    // A DBC with a syntax error: its file and line.
    let bad = dir.join("bad.dbc");
    std::fs::write(
        &bad,
        format!(
            "{}BO_ 256 M: 8 Node\n SG_ X : 0|8@2+ (1,0) [0|0] \"\" Node\n",
            header()
        ),
    )
    .unwrap();
    let err = chainrig_err(&["decode", s(&log), "--dbc", s(&bad), "--out", s(&out)]);
    assert!(
        err.contains(&format!("{}:10:14: DBC syntax error", s(&bad))),
        "{err}"
    );
    let err = chainrig_err(&["decode", s(&log), "--dbc", "no-such.dbc", "--out", s(&out)]);
    assert!(err.contains("no-such.dbc: No such file"), "{err}");

    // An input that is neither MCAP nor candump.
    let text = dir.join("notes.txt");
    std::fs::write(&text, "speed run 3\n").unwrap();
    let err = chainrig_err(&["decode", s(&text), "--dbc", s(&dbc), "--out", s(&out)]);
    assert!(
        err.contains(&format!(
            "{}: not an input chainrig decodes: its first line is `speed run 3`; expected an MCAP file",
            s(&text)
        )),
        "{err}"
    );

    // An unknown signal: named, with the close ones.
    let err = chainrig_err(&[
        "decode",
        s(&log),
        "--dbc",
        s(&dbc),
        "--signals",
        "Temp,Lvel",
        "--out",
        s(&out),
    ]);
    assert!(
        err.contains("--signals: no signal named \"Lvel\"; close names: Level"),
        "{err}"
    );

    // An output extension that is neither.
    let xlsx = dir.join("out.xlsx");
    let err = chainrig_err(&["decode", s(&log), "--dbc", s(&dbc), "--out", s(&xlsx)]);
    assert!(
        err.contains(
            "out.xlsx: unknown table format .xlsx; expected a .csv or a .parquet file name"
        ),
        "{err}"
    );
    assert!(leftovers().is_empty(), "{:?}", leftovers());

    // A decode that fails half-way (a bad line 1500 lines in) leaves the
    // previous OUT as it was and no temporary file.
    std::fs::write(&out, "old\n").unwrap();
    let mut text = std::fs::read_to_string(&log).unwrap();
    let at = text.match_indices('\n').nth(1498).unwrap().0 + 1;
    text.insert_str(at, "(1767225600.001500) can0 10G#00\n");
    std::fs::write(&log, text).unwrap();
    for ext in ["csv", "parquet"] {
        let out = dir.join(format!("out.{ext}"));
        let err = chainrig_err(&["decode", s(&log), "--dbc", s(&dbc), "--out", s(&out)]);
        assert!(err.contains(&format!("{}:1500: ", s(&log))), "{err}");
    }
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "old\n");
    assert_eq!(leftovers(), vec!["out.csv".to_string()]);
}

#[test]
fn extended_multiplexing_is_refused_clearly() {
    let dir = scratch("decode-extmux");
    let dbc = dir.join("ext.dbc");
    std::fs::write(
        &dbc,
        format!(
            "{}BO_ 257 Box: 8 Node\n\
             \x20SG_ Mux M : 0|8@1+ (1,0) [0|255] \"\" Node\n\
             \x20SG_ Sub m1M : 8|8@1+ (1,0) [0|255] \"\" Node\n\
             \x20SG_ X m2 : 16|16@1+ (1,0) [0|0] \"\" Node\n\
             \x20SG_ Plain : 56|8@1+ (1,0) [0|0] \"\" Node\n\n\
             SG_MUL_VAL_ 257 X Sub 2-2;\n",
            header()
        ),
    )
    .unwrap();
    let log = dir.join("box.log");
    std::fs::write(&log, "(1767225600.000000) can0 101#0102030405060708\n").unwrap();
    let out = dir.join("box.csv");
    let err = decode_ok(&["decode", s(&log), "--dbc", s(&dbc), "--out", s(&out)]);
    // The switch and the multiplexed signals; the plain signal decodes.
    for sig in ["Mux", "Sub", "X"] {
        assert!(
            err.contains(&format!(
                "warning: not decoded: {}: message Box (0x101): signal {sig}",
                s(&dbc)
            )),
            "{err}"
        );
    }
    assert!(err.contains("extended multiplexing"), "{err}");
    let rows = read_csv(&out);
    let got: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r["signal"].as_str(), r["value"].as_str()))
        .collect();
    // Plain = byte 7.
    assert_eq!(got, vec![("Plain", "8")]);
    let err = chainrig_err(&[
        "decode",
        s(&log),
        "--dbc",
        s(&dbc),
        "--signals",
        "X",
        "--out",
        s(&out),
    ]);
    assert!(
        err.contains("--signals X: ") && err.contains("which chainrig does not decode"),
        "{err}"
    );
}

#[test]
fn replay_with_zero_runs_prints_the_explanation_without_an_empty_table() {
    let dir = scratch("decode-replay-empty");
    let rec = dir.join("rec.mcap");
    write_mcap(&random_frames(7)[..500], &rec);
    let out = chainrig(&[
        "replay",
        s(&rec),
        "--config",
        "rig-configs/reference-rig.toml",
    ]);
    assert!(!out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        "",
        "no table on stdout"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no runs found (pass --allow-empty to accept that)"),
        "{err}"
    );
}
