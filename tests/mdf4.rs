//! ASAM MDF 4 interoperability, judged by asammdf (scripts/py/mdf4_check.py):
//! asammdf reads every layout chainrig exports with the recording's frames
//! and the signals `chainrig decode` gives, with their units; bus-logging
//! files asammdf writes import to recordings that replay as the original;
//! an export imported back is the recording again; and damaged files are
//! refused naming the block and its offset.

mod support;

use std::path::{Path, PathBuf};

use chainrig::config::LoadedConfig;
use chainrig::core::frame::Direction;
use chainrig::core::pipeline::SegmentMode;
use chainrig::io::decode::{DecodeOptions, decode_file, read_dbc};
use chainrig::io::mcap::OwnedItem;
use chainrig::io::mdf4::{self, ExportOptions, Layout, Mdf4Error, WriteOptions};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use support::cli::{chainrig, chainrig_err, mdf4_check, read_csv, s, scratch};
use support::recording::{items_of, replay_segmented};
use support::rig::two_condition_recording;

fn recording(dir: &Path) -> (PathBuf, LoadedConfig) {
    let rec = dir.join("rec.mcap");
    let loaded = two_condition_recording(31, 2, 3.0, &rec);
    (rec, loaded)
}

fn layouts() -> [(&'static str, WriteOptions); 3] {
    let o = |layout, compress| WriteOptions {
        layout,
        compress,
        // Small blocks, so that lists of several blocks and records across
        // them are what gets read.
        block_bytes: 64 << 10,
    };
    [
        ("sorted-dz", o(Layout::Sorted, true)),
        ("sorted-dt", o(Layout::Sorted, false)),
        ("unsorted-dz", o(Layout::Unsorted, true)),
    ]
}

fn export(rec: &Path, out: &Path, write: WriteOptions) -> mdf4::ExportSummary {
    mdf4::export(
        rec,
        out,
        &ExportOptions {
            write,
            threads: 1,
            ..ExportOptions::default()
        },
    )
    .unwrap()
}

/// The recording's frames as asammdf's `frames` rows spell them.
fn frame_rows(items: &[OwnedItem]) -> Vec<[String; 7]> {
    let mut rows: Vec<(u64, [String; 7])> = items
        .iter()
        .filter_map(|i| match i {
            OwnedItem::Frame { dir, frame: f, .. } => Some((
                f.timestamp_ns,
                [
                    f.timestamp_ns.to_string(),
                    "1".into(),
                    f.id.to_string(),
                    u8::from(f.is_extended).to_string(),
                    f.dlc.to_string(),
                    u8::from(*dir == Direction::Tx).to_string(),
                    f.data[..f.dlc as usize]
                        .iter()
                        .map(|b| format!("{b:02x}"))
                        .collect(),
                ],
            )),
            _ => None,
        })
        .collect();
    rows.sort_by_key(|r| r.0);
    rows.into_iter().map(|r| r.1).collect()
}

fn value_bits(v: &str) -> u64 {
    v.parse::<f64>()
        .unwrap_or_else(|_| panic!("{v} is not a number"))
        .to_bits()
}

#[test]
fn asammdf_reads_every_export_with_the_frames_and_the_decoded_signals() {
    let dir = scratch("mdf4-asammdf-reads");
    let (rec, _) = recording(&dir);
    let items = items_of(&rec);
    let want = frame_rows(&items);
    assert!(want.len() > 10_000, "{} frames", want.len());

    // `chainrig decode` of the recording: what every value must equal.
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("rig-configs/reference-rig.dbc");
    let decoded = dir.join("decoded.csv");
    decode_file(
        &rec,
        read_dbc(&dbc).unwrap(),
        &decoded,
        &DecodeOptions {
            threads: 1,
            ..DecodeOptions::default()
        },
    )
    .unwrap();
    let mut want_values: Vec<(String, String, String, u64)> = Vec::new();
    let mut units = std::collections::BTreeMap::new();
    for r in read_csv(&decoded) {
        units.insert(
            (r["message"].clone(), r["signal"].clone()),
            r["unit"].clone(),
        );
        want_values.push((
            r["message"].clone(),
            r["signal"].clone(),
            r["time_ns"].clone(),
            value_bits(&r["value"]),
        ));
    }
    want_values.sort();

    for (name, write) in layouts() {
        let mf4 = dir.join(format!("{name}.mf4"));
        let summary = export(&rec, &mf4, write);
        assert_eq!(summary.frames as usize, want.len(), "{name}");
        assert_eq!(summary.dbc.as_deref(), Some("reference-rig.dbc"));

        let frames = dir.join(format!("{name}-frames.csv"));
        mdf4_check(["frames", s(&mf4), s(&frames)]);
        let got: Vec<[String; 7]> = read_csv(&frames)
            .into_iter()
            .map(|r| {
                assert_eq!(r["kind"], "CAN_DataFrame");
                [
                    r["t_ns"].clone(),
                    r["bus"].clone(),
                    r["id"].clone(),
                    r["ide"].clone(),
                    r["dlc"].clone(),
                    r["dir"].clone(),
                    r["data"].clone(),
                ]
            })
            .collect();
        assert_eq!(got.len(), want.len(), "{name}: frames asammdf finds");
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            assert_eq!(g, w, "{name}: frame {k} as asammdf reads it");
        }

        // The attachments as recorded (the messages one inflated to JSON
        // lines, one per message), and a marker event per run event.
        let contents = dir.join(format!("{name}-contents.json"));
        mdf4_check(["contents", s(&mf4), s(&contents)]);
        let c: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&contents).unwrap()).unwrap();
        let hex = |d: &[u8]| d.iter().map(|b| format!("{b:02x}")).collect::<String>();
        let attached: Vec<(String, String, String)> = items
            .iter()
            .filter_map(|i| match i {
                OwnedItem::Attachment {
                    name,
                    media_type,
                    data,
                    ..
                } => Some((name.clone(), media_type.clone(), hex(data))),
                _ => None,
            })
            .collect();
        let got: Vec<(String, String, String)> = c["attachments"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| {
                let f = |k: &str| a[k].as_str().unwrap().to_string();
                (f("name"), f("mime"), f("hex"))
            })
            .collect();
        assert_eq!(got[..attached.len()], attached[..], "{name}: attachments");
        let (m_name, m_mime, m_hex) = &got[attached.len()];
        assert_eq!(
            (m_name.as_str(), m_mime.as_str()),
            (
                mdf4::export::MESSAGES_NAME,
                mdf4::export::MESSAGES_MEDIA_TYPE
            )
        );
        let lines = (0..m_hex.len())
            .step_by(2)
            .filter(|&i| &m_hex[i..i + 2] == "0a")
            .count() as u64;
        assert_eq!(lines, summary.messages, "{name}: one line per message");
        let events: Vec<(String, u64)> = items
            .iter()
            .filter_map(|i| match i {
                OwnedItem::Json {
                    topic,
                    log_time_ns,
                    data,
                } if topic == "/rig/events" => {
                    let v: serde_json::Value = serde_json::from_slice(data).unwrap();
                    Some((v["type"].as_str().unwrap().to_string(), *log_time_ns))
                }
                _ => None,
            })
            .collect();
        // The header's start: the first frame or message in file order.
        let first = items
            .iter()
            .find_map(|i| match i {
                OwnedItem::Frame { frame, .. } => Some(frame.timestamp_ns),
                OwnedItem::Json { log_time_ns, .. } => Some(*log_time_ns),
                _ => None,
            })
            .unwrap();
        let got_events: Vec<(String, u64)> = c["events"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                (
                    e["name"].as_str().unwrap().to_string(),
                    first + e["t_ns"].as_u64().unwrap(),
                )
            })
            .collect();
        assert_eq!(got_events, events, "{name}: events");

        let signals = dir.join(format!("{name}-signals.csv"));
        mdf4_check(["signals", s(&mf4), s(&dbc), s(&signals)]);
        for source in ["extract", "group"] {
            let mut got_values = Vec::new();
            for r in read_csv(&signals)
                .into_iter()
                .filter(|r| r["source"] == source)
            {
                let key = (r["message"].clone(), r["signal"].clone());
                assert_eq!(
                    units.get(&key),
                    Some(&r["unit"]),
                    "{name} {source}: unit of {key:?}"
                );
                got_values.push((key.0, key.1, r["t_ns"].clone(), value_bits(&r["value"])));
            }
            got_values.sort();
            assert_eq!(
                got_values.len(),
                want_values.len(),
                "{name} {source}: values"
            );
            let first_diff = got_values.iter().zip(&want_values).find(|(g, w)| g != w);
            assert!(
                first_diff.is_none(),
                "{name} {source}: asammdf {:?} vs chainrig decode {:?}",
                first_diff.unwrap().0,
                first_diff.unwrap().1
            );
        }
    }
}

#[test]
fn an_export_imports_back_to_the_same_recording() {
    let dir = scratch("mdf4-round-trip");
    let (rec, _) = recording(&dir);
    let items = items_of(&rec);
    let frames = |items: &[OwnedItem]| -> Vec<OwnedItem> {
        items
            .iter()
            .filter(|i| matches!(i, OwnedItem::Frame { .. }))
            .cloned()
            .collect()
    };
    let others = |items: &[OwnedItem]| -> Vec<OwnedItem> {
        items
            .iter()
            .filter(|i| !matches!(i, OwnedItem::Frame { .. }))
            .cloned()
            .collect()
    };
    let a = replay_file(&rec, ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
    assert!(a.runs.len() >= 4, "{} runs", a.runs.len());
    for (name, write) in layouts() {
        let mf4 = dir.join(format!("{name}.mf4"));
        export(&rec, &mf4, write);
        let back = dir.join(format!("{name}.mcap"));
        let s = mdf4::import(&mf4, None, &back).unwrap();
        assert_eq!(s.config, mdf4::import::ConfigSource::File);
        let got = items_of(&back);
        // Every frame, with its interface, direction and nanoseconds, in order.
        assert_eq!(frames(&got), frames(&items), "{name}: frames");
        // Every JSON message, metadata record and attachment, in order.
        assert_eq!(others(&got), others(&items), "{name}: the rest");
        let mut b = replay_file(&back, ReplayOptions::default(), ReplayHooks::default())
            .unwrap()
            .report;
        b.recording = a.recording.clone();
        assert_eq!(b, a, "{name}: replay");
    }
}

#[test]
fn bus_logging_written_by_asammdf_imports_and_replays_as_the_original() {
    let dir = scratch("mdf4-from-asammdf");
    let (rec, loaded) = recording(&dir);
    // asammdf's files carry no run events: both sides are cut by
    // steady-state detection.
    let a = replay_segmented(&rec, SegmentMode::SteadyState);
    assert!(a.runs.len() >= 4, "{} runs", a.runs.len());
    let n = frame_rows(&items_of(&rec)).len() as u64;
    for layout in ["plain", "deflate", "transposed", "two-buses"] {
        let mf4 = dir.join(format!("asammdf-{layout}.mf4"));
        mdf4_check(["write", s(&rec), s(&mf4), "--layout", layout]);
        let back = dir.join(format!("asammdf-{layout}.mcap"));
        let s = mdf4::import(&mf4, Some(&loaded), &back).unwrap();
        assert_eq!(s.frames, n, "{layout}");
        assert_eq!(s.bus_groups, if layout == "two-buses" { 2 } else { 1 });
        let b = replay_segmented(&back, SegmentMode::Auto);
        assert_eq!(b.summary.frames, a.summary.frames, "{layout}: frames");
        assert_eq!(b.runs, a.runs, "{layout}: runs");
        assert_eq!(b.conditions, a.conditions, "{layout}: conditions");
    }
}

/// Runs chainrig, which must succeed, and returns what it said on stderr.
fn said(args: &[&str]) -> String {
    let out = chainrig(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "chainrig {args:?}: {err}");
    err
}

#[test]
fn the_commands_export_import_and_decode_mdf4() {
    let dir = scratch("mdf4-cli");
    let (rec, _) = recording(&dir);
    let mf4 = dir.join("rec.mf4");
    let out = said(&["export", "--format", "mdf4", s(&rec), "--out", s(&mf4)]);
    assert!(out.contains("signal group(s)"), "{out}");
    let back = dir.join("back.mcap");
    let out = said(&["import", s(&mf4), "--out", s(&back)]);
    assert!(out.contains("config from the file's own"), "{out}");
    let (t1, t2) = (dir.join("a.csv"), dir.join("b.csv"));
    let dbc = "rig-configs/reference-rig.dbc";
    said(&["decode", s(&rec), "--dbc", dbc, "--out", s(&t1)]);
    let out = said(&["decode", s(&mf4), "--dbc", dbc, "--out", s(&t2)]);
    assert!(out.contains("(MDF 4)"), "{out}");
    assert_eq!(
        std::fs::read(&t1).unwrap(),
        std::fs::read(&t2).unwrap(),
        "decode of the MDF 4 file is decode of the recording"
    );
    // The extension chooses MDF 4; --candump keeps its meaning.
    let by_ext = dir.join("by-ext.mf4");
    said(&["export", s(&rec), "--out", s(&by_ext), "--raw-only"]);
    assert!(std::fs::read(&by_ext).unwrap().starts_with(b"MDF     "));
    let log = dir.join("rec.log");
    said(&["export", s(&rec), "--candump", s(&log)]);
    assert!(std::fs::read_to_string(&log).unwrap().starts_with('('));
    let e = chainrig_err(&["export", s(&rec)]);
    assert!(e.contains("--out FILE"), "{e}");
}

fn import_err(path: &Path) -> String {
    let e = mdf4::import(path, None, &path.with_extension("mcap")).unwrap_err();
    assert!(
        matches!(e, Mdf4Error::Block { .. }),
        "{}: expected a block error, got {e:?}",
        path.display()
    );
    e.to_string()
}

#[test]
fn damaged_files_are_refused_naming_the_block_and_its_offset() {
    let dir = scratch("mdf4-damaged");
    let (rec, _) = recording(&dir);
    let mf4 = dir.join("good.mf4");
    export(&rec, &mf4, layouts()[2].1);
    let good = std::fs::read(&mf4).unwrap();
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };

    let e = import_err(&write("short.mf4", &good[..40]));
    assert!(
        e.contains("short.mf4: identification block at byte 0: the file is 40 bytes"),
        "{e}"
    );
    let mut other = good.clone();
    other[..8].copy_from_slice(b"MDX     ");
    let e = import_err(&write("other.mf4", &other));
    assert!(
        e.contains("identification block at byte 0: starts with"),
        "{e}"
    );

    // Cut: the header's links point past the end.
    let e = import_err(&write("cut.mf4", &good[..good.len() / 2]));
    assert!(e.contains("cut.mf4: ##"), "{e}");
    assert!(e.contains("past the file's end"), "{e}");

    // A compressed block's bytes damaged.
    let dz = good.windows(4).position(|w| w == b"##DZ").unwrap();
    let mut bad = good.clone();
    for b in &mut bad[dz + 48..dz + 64] {
        *b ^= 0x5A;
    }
    let e = import_err(&write("dz.mf4", &bad));
    assert!(e.contains(&format!("##DZ block at byte {dz}: ")), "{e}");
    assert!(e.contains("inflate"), "{e}");

    // A block id that is not the one the link promises.
    let dg = good.windows(4).position(|w| w == b"##DG").unwrap();
    let mut bad = good.clone();
    bad[dg..dg + 4].copy_from_slice(b"##XX");
    let e = import_err(&write("id.mf4", &bad));
    assert!(
        e.contains(&format!("##DG block at byte {dg}: found \"##XX\"")),
        "{e}"
    );

    // A record id that no channel group has (the first record's).
    let raw = dir.join("raw.mf4");
    export(
        &rec,
        &raw,
        WriteOptions {
            layout: Layout::Unsorted,
            compress: false,
            block_bytes: 1 << 20,
        },
    );
    let mut bad = std::fs::read(&raw).unwrap();
    let dt = bad.windows(4).position(|w| w == b"##DT").unwrap();
    bad[dt + 24..dt + 26].copy_from_slice(&999u16.to_le_bytes());
    let e = import_err(&write("rid.mf4", &bad));
    assert!(e.contains("##DG block at byte"), "{e}");
    assert!(
        e.contains("record 0 at byte 2 of its data") && e.contains("record id 999"),
        "{e}"
    );
}
