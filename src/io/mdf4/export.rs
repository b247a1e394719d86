//! A recording into an MDF 4 file, in one streaming pass: every frame into
//! the ASAM CAN bus-logging groups (`CAN_DataFrame`, and `CAN_RemoteFrame`
//! / `CAN_ErrorFrame` when there are such frames), every DBC message seen
//! into a channel group of its signals (raw values with the DBC's linear
//! conversion, invalid where a multiplexed or short frame does not carry
//! them), `/rig/events` as MDF marker events, the recording's attachments
//! embedded, and its JSON messages and metadata embedded as one compressed
//! JSON-lines attachment that `import` reads back in place.
//!
//! Times are integers: each master value is ns after the header's start
//! time (the first frame's), converted to seconds by a factor of 1e-9, so
//! MDF tools show seconds and chainrig reads the nanoseconds back exactly.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::Mdf4Error;
use super::blocks::{self, dt};
use super::dz::DeflateWriter;
use super::reader::BUS_PROPERTY;
use super::writer::{
    ChannelSpec, ConversionSpec, GroupId, GroupSpec, Mdf4Writer, SourceSpec, WriteOptions,
};
use crate::core::dbc::{DecodeTable, RawValue, SignalRef};
use crate::core::frame::{Direction, Frame};
use crate::core::signals::{Cell, SignalDecoder};
use crate::io::mcap::attachments::DBC_MEDIA_TYPE;
use crate::io::mcap::layout::EVENTS_TOPIC;
use crate::io::mcap::{Item, RecordingReader};

/// Name of the attachment holding the recording's JSON messages and metadata.
pub const MESSAGES_NAME: &str = "chainrig-messages.jsonl";
/// Its media type.
pub const MESSAGES_MEDIA_TYPE: &str = "application/x-ndjson; chainrig=messages";

/// Bytes of a bus-logging record: time 8, bus 1, id 4, DLC 1, data
/// length 1, direction 1, data 8.
const BUS_RECORD: u32 = 24;

/// What to export besides the raw bus.
#[derive(Clone, Debug, Default)]
pub struct ExportOptions {
    /// Layout and compression of the data.
    pub write: WriteOptions,
    /// Decode signals with this DBC instead of the recording's own.
    pub dbc: Option<DecodeTable>,
    /// No signal groups, only the raw bus.
    pub raw_only: bool,
    /// Decompression threads for the recording.
    pub threads: usize,
}

/// What an export wrote.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ExportSummary {
    /// Frames in the bus-logging groups.
    pub frames: u64,
    /// Records in the signal groups.
    pub signal_records: u64,
    /// Signal groups (DBC messages seen).
    pub signal_groups: usize,
    /// The DBC the signals came from (`None`: raw bus only).
    pub dbc: Option<String>,
    /// Marker events.
    pub events: u64,
    /// JSON messages and metadata records embedded.
    pub messages: u64,
    /// Attachments embedded (the messages attachment not counted).
    pub attachments: u64,
    /// Bytes of the file.
    pub bytes: u64,
}

fn master_channel() -> ChannelSpec {
    ChannelSpec {
        name: "t".into(),
        cn_type: blocks::CN_TYPE_MASTER,
        sync_type: blocks::SYNC_TIME,
        data_type: dt::INT_LE,
        bit_count: 64,
        unit: "s".into(),
        conversion: Some(ConversionSpec::Linear {
            factor: 1e-9,
            offset: 0.0,
        }),
        ..ChannelSpec::default()
    }
}

fn bus_group(prefix: &str) -> GroupSpec {
    let member =
        |name: &str, byte_offset: u32, bit_offset: u8, bit_count: u32, data_type: u8| ChannelSpec {
            name: format!("{prefix}.{name}"),
            data_type,
            byte_offset,
            bit_offset,
            bit_count,
            flags: blocks::CN_FLAG_BUS_EVENT,
            ..ChannelSpec::default()
        };
    let mut children = vec![
        member("BusChannel", 8, 0, 8, dt::UINT_LE),
        member("ID", 9, 0, 29, dt::UINT_LE),
        member("IDE", 12, 7, 1, dt::UINT_LE),
        member("DLC", 13, 0, 4, dt::UINT_LE),
        member("DataLength", 14, 0, 7, dt::UINT_LE),
        member("Dir", 15, 0, 1, dt::UINT_LE),
    ];
    if prefix != "CAN_RemoteFrame" {
        children.push(member("DataBytes", 16, 0, 64, dt::BYTES));
    }
    GroupSpec {
        acq_name: "CAN".into(),
        source: Some(SourceSpec {
            name: "CAN".into(),
            path: "CAN".into(),
            si_type: blocks::SI_TYPE_BUS,
            bus_type: blocks::SI_BUS_CAN,
        }),
        comment: String::new(),
        flags: blocks::CG_FLAGS_BUS_EVENT,
        data_bytes: BUS_RECORD,
        inval_bytes: 0,
        channels: vec![
            master_channel(),
            ChannelSpec {
                name: prefix.into(),
                data_type: dt::BYTES,
                byte_offset: 8,
                bit_count: (BUS_RECORD - 8) * 8,
                flags: blocks::CN_FLAG_BUS_EVENT,
                children,
                ..ChannelSpec::default()
            },
        ],
    }
}

fn bus_record(
    rec: &mut [u8; BUS_RECORD as usize],
    rel_ns: i64,
    bus: u8,
    dir: Direction,
    f: &Frame,
) {
    rec[..8].copy_from_slice(&rel_ns.to_le_bytes());
    rec[8] = bus;
    let ide = if f.is_extended { 1u32 << 31 } else { 0 };
    rec[9..13].copy_from_slice(&((f.id & 0x1FFF_FFFF) | ide).to_le_bytes());
    rec[13] = f.dlc;
    rec[14] = if f.is_rtr { 0 } else { f.dlc };
    rec[15] = u8::from(dir == Direction::Tx);
    rec[16..24].copy_from_slice(&f.data);
}

/// One DBC message's signal group: its signals in DBC order.
struct MessagePlan {
    group: Option<GroupId>,
    columns: Vec<u32>,
    refs: Vec<SignalRef>,
}

/// The DBC's signals, by message slot, and the decoder that says which a
/// frame carries.
struct Signals {
    decoder: SignalDecoder,
    table: DecodeTable,
    by_slot: BTreeMap<u16, MessagePlan>,
    /// Column → (slot, index in its message's list).
    place: Vec<(u16, usize)>,
    cells: Vec<Cell>,
    rec: Vec<u8>,
    records: u64,
}

impl Signals {
    fn new(table: DecodeTable) -> Option<Signals> {
        let (decoder, _skipped) = SignalDecoder::new(table.clone(), None).ok()?;
        let mut by_slot: BTreeMap<u16, MessagePlan> = BTreeMap::new();
        let mut place = Vec::new();
        for (i, c) in decoder.columns().iter().enumerate() {
            let sig = table.signal(&c.message, &c.signal).ok()?;
            let plan = by_slot.entry(sig.slot()).or_insert(MessagePlan {
                group: None,
                columns: Vec::new(),
                refs: Vec::new(),
            });
            place.push((sig.slot(), plan.columns.len()));
            plan.columns.push(i as u32);
            plan.refs.push(sig);
        }
        Some(Signals {
            decoder,
            table,
            by_slot,
            place,
            cells: Vec::new(),
            rec: Vec::new(),
            records: 0,
        })
    }

    fn group_spec(&self, slot: u16) -> GroupSpec {
        let plan = &self.by_slot[&slot];
        let cols = self.decoder.columns();
        let message = cols[plan.columns[0] as usize].message.clone();
        let id = cols[plan.columns[0] as usize].id;
        let source = SourceSpec {
            name: message.clone(),
            path: self.table.source().to_string(),
            si_type: blocks::SI_TYPE_BUS,
            bus_type: blocks::SI_BUS_CAN,
        };
        let mut channels = vec![master_channel()];
        for (k, (&col, &sig)) in plan.columns.iter().zip(&plan.refs).enumerate() {
            let c = &cols[col as usize];
            let (factor, offset) = self.table.factor_offset(sig);
            let labels = self.table.labels(sig);
            let data_type = match self.table.decode_raw(sig, &[0; 8]) {
                RawValue::Unsigned(_) => dt::UINT_LE,
                RawValue::Signed(_) => dt::INT_LE,
                RawValue::Float(_) => dt::FLOAT_LE,
            };
            let conversion = if factor == 1.0 && offset == 0.0 {
                (!labels.is_empty()).then(|| ConversionSpec::ValueToText(labels.to_vec()))
            } else {
                Some(ConversionSpec::Linear { factor, offset })
            };
            channels.push(ChannelSpec {
                name: c.signal.clone(),
                data_type,
                byte_offset: 8 + 8 * k as u32,
                bit_count: 64,
                flags: blocks::CN_FLAG_INVAL_VALID,
                inval_bit: k as u32,
                unit: c.unit.clone(),
                conversion,
                source: Some(source.clone()),
                ..ChannelSpec::default()
            });
        }
        let n = plan.columns.len() as u32;
        GroupSpec {
            acq_name: message.clone(),
            source: Some(source),
            comment: format!(
                "{message}: CAN id 0x{:X}{} decoded with {}",
                id.id,
                if id.is_extended { " (extended)" } else { "" },
                self.table.source()
            ),
            flags: 0,
            data_bytes: 8 + 8 * n,
            inval_bytes: n.div_ceil(8),
            channels,
        }
    }

    fn frame<W: Write + Seek>(
        &mut self,
        w: &mut Mdf4Writer<W>,
        index: u64,
        rel_ns: i64,
        f: &Frame,
    ) -> Result<(), Mdf4Error> {
        let Some(slot) = self.decoder.handle_frame(index, f, &mut self.cells) else {
            return Ok(());
        };
        if self.by_slot.get(&slot).is_some_and(|p| p.group.is_none()) {
            let spec = self.group_spec(slot);
            self.by_slot.get_mut(&slot).expect("checked").group = Some(w.add_group(spec));
        }
        let Some(plan) = self.by_slot.get(&slot) else {
            return Ok(());
        };
        let n = plan.columns.len();
        self.rec.clear();
        self.rec.extend_from_slice(&rel_ns.to_le_bytes());
        self.rec.resize(8 + 8 * n, 0);
        let inval_at = self.rec.len();
        // Every signal invalid until the frame is seen to carry it.
        self.rec.resize(inval_at + n.div_ceil(8), 0xFF);
        for cell in &self.cells {
            let (_, k) = self.place[cell.column as usize];
            let bytes = match self.table.decode_raw(plan.refs[k], &f.data) {
                RawValue::Unsigned(u) => u.to_le_bytes(),
                RawValue::Signed(i) => i.to_le_bytes(),
                RawValue::Float(x) => x.to_le_bytes(),
            };
            self.rec[8 + 8 * k..16 + 8 * k].copy_from_slice(&bytes);
            self.rec[inval_at + k / 8] &= !(1 << (k % 8));
        }
        // Bits past the last signal stay clear.
        if n % 8 != 0 {
            self.rec[inval_at + n / 8] &= (1u8 << (n % 8)) - 1;
        }
        self.records += 1;
        w.record(plan.group.expect("made above"), &self.rec)
    }
}

struct Exporter<'a> {
    w: Mdf4Writer<BufWriter<File>>,
    opts: &'a ExportOptions,
    signals: Option<Signals>,
    signals_decided: bool,
    recording_dbc: Option<(String, String)>,
    started: bool,
    buses: Vec<String>,
    data_group: GroupId,
    remote_group: Option<GroupId>,
    error_group: Option<GroupId>,
    messages: DeflateWriter<BufWriter<File>>,
    summary: ExportSummary,
    rec: [u8; BUS_RECORD as usize],
}

impl Exporter<'_> {
    fn start(&mut self, t_ns: u64) {
        if !self.started {
            self.started = true;
            self.w.set_start_time_ns(t_ns);
        }
    }

    fn rel(&self, t_ns: u64) -> i64 {
        (i128::from(t_ns) - i128::from(self.w.start_time_ns())) as i64
    }

    fn decide_signals(&mut self) -> Result<(), Mdf4Error> {
        if self.signals_decided {
            return Ok(());
        }
        self.signals_decided = true;
        if self.opts.raw_only {
            return Ok(());
        }
        let table = match (&self.opts.dbc, &self.recording_dbc) {
            (Some(t), _) => Some(t.clone()),
            (None, Some((name, text))) => Some(DecodeTable::from_dbc_str(text, name)?),
            (None, None) => None,
        };
        if let Some(t) = table {
            self.summary.dbc = Some(t.source().to_string());
            self.signals = Signals::new(t);
        }
        Ok(())
    }

    fn frame(&mut self, iface: &str, dir: Direction, f: &Frame) -> Result<(), Mdf4Error> {
        self.start(f.timestamp_ns);
        self.decide_signals()?;
        let bus = match self.buses.iter().position(|b| b == iface) {
            Some(i) => i + 1,
            None => {
                self.buses.push(iface.to_string());
                self.buses.len()
            }
        };
        let rel = self.rel(f.timestamp_ns);
        bus_record(&mut self.rec, rel, bus.min(255) as u8, dir, f);
        let group = if f.is_error {
            *self
                .error_group
                .get_or_insert_with(|| self.w.add_group(bus_group("CAN_ErrorFrame")))
        } else if f.is_rtr {
            *self
                .remote_group
                .get_or_insert_with(|| self.w.add_group(bus_group("CAN_RemoteFrame")))
        } else {
            self.data_group
        };
        self.w.record(group, &self.rec)?;
        if let Some(s) = &mut self.signals {
            s.frame(&mut self.w, self.summary.frames, rel, f)?;
        }
        self.summary.frames += 1;
        Ok(())
    }

    fn message_line(&mut self, line: serde_json::Value) -> Result<(), Mdf4Error> {
        let path = self.w.path().to_string();
        serde_json::to_writer(&mut self.messages, &line)
            .map_err(std::io::Error::other)
            .and_then(|_| self.messages.write_all(b"\n"))
            .map_err(|e| Mdf4Error::io(&path, e))?;
        self.summary.messages += 1;
        Ok(())
    }

    fn json(&mut self, topic: &str, t_ns: u64, data: &[u8]) -> Result<(), Mdf4Error> {
        self.start(t_ns);
        let text = String::from_utf8_lossy(data);
        self.message_line(serde_json::json!({
            "topic": topic,
            "log_time_ns": t_ns,
            "after_frames": self.summary.frames,
            "json": text,
        }))?;
        if topic == EVENTS_TOPIC {
            let kind = serde_json::from_slice::<serde_json::Value>(data)
                .ok()
                .and_then(|v| v.get("type").and_then(|t| t.as_str()).map(str::to_string))
                .unwrap_or_else(|| "event".into());
            self.w.event(&kind, t_ns, &text)?;
            self.summary.events += 1;
        }
        Ok(())
    }
}

fn partial(out: &Path, what: &str) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    out.with_file_name(format!(".{name}.{what}.partial"))
}

/// Exports `recording` to the MDF 4 file `out`, written under a temporary
/// name and renamed once whole.
pub fn export(
    recording: &Path,
    out: &Path,
    opts: &ExportOptions,
) -> Result<ExportSummary, Mdf4Error> {
    let name = out.display().to_string();
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Mdf4Error::io(&name, e))?;
    }
    let tmp = partial(out, "mf4");
    let tmp_messages = partial(out, "messages");
    let create = |p: &Path| {
        File::options()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(p)
            .map_err(|e| Mdf4Error::io(&p.display().to_string(), e))
    };
    let result = (|| {
        let file = BufWriter::with_capacity(1 << 20, create(&tmp)?);
        let mut w = Mdf4Writer::new(file, &name, 0, opts.write)?;
        let data_group = w.add_group(bus_group("CAN_DataFrame"));
        let mut x = Exporter {
            w,
            opts,
            signals: None,
            signals_decided: false,
            recording_dbc: None,
            started: false,
            buses: Vec::new(),
            data_group,
            remote_group: None,
            error_group: None,
            messages: DeflateWriter::new(BufWriter::new(create(&tmp_messages)?)),
            summary: ExportSummary::default(),
            rec: [0; BUS_RECORD as usize],
        };
        RecordingReader::open(recording)?.read(
            opts.threads.max(1),
            |item| -> Result<(), Mdf4Error> {
                match item {
                    Item::Frame { iface, dir, frame } => x.frame(iface, dir, &frame)?,
                    Item::Json {
                        topic,
                        log_time_ns,
                        data,
                    } => x.json(topic, log_time_ns, data)?,
                    Item::Attachment {
                        name,
                        media_type,
                        data,
                        ..
                    } => {
                        if media_type == DBC_MEDIA_TYPE && x.recording_dbc.is_none() {
                            x.recording_dbc = Some((
                                name.to_string(),
                                String::from_utf8_lossy(data).into_owned(),
                            ));
                        }
                        x.w.attach(name, media_type, data)?;
                        x.summary.attachments += 1;
                    }
                    Item::Metadata { name, map } => {
                        x.message_line(serde_json::json!({
                            "metadata": name,
                            "after_frames": x.summary.frames,
                            "map": map,
                        }))?;
                    }
                    Item::Other { .. } => {}
                }
                Ok(())
            },
        )?;
        x.decide_signals()?;
        let tmp_name = tmp_messages.display().to_string();
        let inflated = x.messages.raw_len;
        let mut messages = x
            .messages
            .finish()
            .and_then(|b| b.into_inner().map_err(|e| e.into_error()))
            .map_err(|e| Mdf4Error::io(&tmp_name, e))?;
        let len = messages
            .seek(SeekFrom::End(0))
            .and_then(|l| messages.seek(SeekFrom::Start(0)).map(|_| l))
            .map_err(|e| Mdf4Error::io(&tmp_name, e))?;
        if inflated > 0 {
            x.w.attach_from(
                MESSAGES_NAME,
                MESSAGES_MEDIA_TYPE,
                len,
                Some(inflated),
                &mut messages,
            )?;
        }
        let props: Vec<(String, String)> = x
            .buses
            .iter()
            .enumerate()
            .map(|(i, b)| (format!("{BUS_PROPERTY}{}", i + 1), b.clone()))
            .collect();
        if let Some(s) = &x.signals {
            x.summary.signal_records = s.records;
            x.summary.signal_groups = s.by_slot.values().filter(|p| p.group.is_some()).count();
        }
        let source = recording
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let (file, stats) =
            x.w.finish(&format!("exported by chainrig from {source}"), &props)?;
        file.into_inner()
            .map_err(|e| Mdf4Error::io(&name, e.into_error()))?
            .sync_all()
            .map_err(|e| Mdf4Error::io(&name, e))?;
        x.summary.bytes = stats.bytes;
        Ok(x.summary)
    })();
    let _ = std::fs::remove_file(&tmp_messages);
    match result {
        Ok(s) => {
            std::fs::rename(&tmp, out).map_err(|e| Mdf4Error::io(&name, e))?;
            Ok(s)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}
