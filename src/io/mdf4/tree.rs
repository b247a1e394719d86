//! The block tree of an MDF 4 file as chainrig reads it: the header (start
//! time, properties), the attachments, and every data group with its
//! channel groups; for a CAN bus-logging group (`CAN_DataFrame`,
//! `CAN_RemoteFrame`, `CAN_ErrorFrame`, as a structure or as flat
//! `CAN_DataFrame.ID`-style channels) where each field sits in the record
//! and how its master channel becomes nanoseconds.

use std::collections::BTreeSet;
use std::io::{Read, Seek};

use super::Mdf4Error;
use super::blocks::{self, Block, BlockReader, dt, id};
use super::xml;

/// Largest record chainrig reads (a corrupt size must not size a buffer).
pub const MAX_RECORD_BYTES: u32 = 1 << 20;

/// What an ASAM bus-logging channel group carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameKind {
    /// `CAN_DataFrame`.
    Data,
    /// `CAN_RemoteFrame`.
    Remote,
    /// `CAN_ErrorFrame`.
    Error,
}

impl FrameKind {
    fn of(name: &str) -> Option<FrameKind> {
        match name {
            "CAN_DataFrame" => Some(FrameKind::Data),
            "CAN_RemoteFrame" => Some(FrameKind::Remote),
            "CAN_ErrorFrame" => Some(FrameKind::Error),
            _ => None,
        }
    }
}

/// Where a value sits in a record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    /// The `##CN` block, for errors.
    pub cn_at: u64,
    /// Byte offset after the record id.
    pub byte_offset: u32,
    /// Bit offset in the first byte.
    pub bit_offset: u8,
    /// Width in bits.
    pub bit_count: u32,
    /// `cn_data_type`.
    pub data_type: u8,
}

impl Field {
    /// The bytes the field spans.
    fn span(&self) -> u64 {
        (u64::from(self.bit_offset) + u64::from(self.bit_count)).div_ceil(8)
    }

    /// An unsigned integer field's value (big-endian fields byte-aligned).
    pub fn uint(&self, rec: &[u8]) -> u64 {
        let start = self.byte_offset as usize;
        let n = (self.span() as usize).min(8);
        let b = &rec[start..start + n];
        let mut w = [0u8; 8];
        let v = if self.data_type == dt::UINT_BE || self.data_type == dt::INT_BE {
            w[8 - n..].copy_from_slice(b);
            u64::from_be_bytes(w)
        } else {
            w[..n].copy_from_slice(b);
            u64::from_le_bytes(w) >> self.bit_offset
        };
        if self.bit_count >= 64 {
            v
        } else {
            v & ((1u64 << self.bit_count) - 1)
        }
    }

    /// A byte-array field's bytes (at most the first 8 kept by callers).
    pub fn bytes<'a>(&self, rec: &'a [u8]) -> &'a [u8] {
        let start = self.byte_offset as usize;
        &rec[start..start + (self.bit_count / 8) as usize]
    }

    /// The master value as a number (integers sign-extended, floats read).
    fn number(&self, rec: &[u8]) -> f64 {
        let raw = self.uint(rec);
        match self.data_type {
            dt::FLOAT_LE | dt::FLOAT_BE if self.bit_count == 32 => {
                f64::from(f32::from_bits(raw as u32))
            }
            dt::FLOAT_LE | dt::FLOAT_BE => f64::from_bits(raw),
            dt::INT_LE | dt::INT_BE => sign_extend(raw, self.bit_count) as f64,
            _ => raw as f64,
        }
    }
}

fn sign_extend(raw: u64, bits: u32) -> i64 {
    if bits == 0 || bits >= 64 {
        return raw as i64;
    }
    let shift = 64 - bits;
    ((raw << shift) as i64) >> shift
}

/// The master channel and how its values become ns after the start time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Master {
    /// The channel.
    pub field: Field,
    /// Linear conversion to seconds: factor.
    pub factor: f64,
    /// Linear conversion to seconds: offset.
    pub offset: f64,
    /// For an integer master whose factor is a whole number of ns and whose
    /// offset is a whole number of ns: (ns per raw unit, offset ns), so
    /// times stay exact.
    pub exact_ns: Option<(i128, i128)>,
}

impl Master {
    /// The record's time relative to the file's start, ns.
    pub fn relative_ns(&self, rec: &[u8]) -> i128 {
        if let Some((mul, off)) = self.exact_ns {
            let raw = self.field.uint(rec);
            let raw = if matches!(self.field.data_type, dt::INT_LE | dt::INT_BE) {
                i128::from(sign_extend(raw, self.field.bit_count))
            } else {
                i128::from(raw)
            };
            return raw * mul + off;
        }
        ((self.field.number(rec) * self.factor + self.offset) * 1e9).round() as i128
    }
}

/// The fields of a CAN bus-logging channel group.
#[derive(Clone, Debug, PartialEq)]
pub struct BusGroup {
    /// Data, remote or error frames.
    pub kind: FrameKind,
    /// The master (time) channel.
    pub master: Master,
    /// `BusChannel`.
    pub bus_channel: Option<Field>,
    /// `ID` (the IDE flag in bit 31 where there is no `IDE` field).
    pub id: Field,
    /// `IDE`.
    pub ide: Option<Field>,
    /// `DLC`.
    pub dlc: Option<Field>,
    /// `DataLength`.
    pub data_length: Option<Field>,
    /// `DataBytes`.
    pub data_bytes: Option<Field>,
    /// `Dir` (0 received, 1 sent).
    pub dir: Option<Field>,
    /// `EDL` (a CAN FD frame when 1).
    pub edl: Option<Field>,
}

/// One channel group.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelGroup {
    /// The `##CG` block.
    pub at: u64,
    /// Its acquisition name.
    pub name: String,
    /// Record id in an unsorted data group.
    pub record_id: u64,
    /// Records it declares.
    pub cycles: u64,
    /// A VLSD group: records are a 4-byte length and that many bytes.
    pub vlsd: bool,
    /// Data and invalidation bytes of a record.
    pub record_bytes: u32,
    /// Its CAN bus-logging fields, if it is such a group.
    pub bus: Option<BusGroup>,
}

/// One data group.
#[derive(Clone, Debug, PartialEq)]
pub struct DataGroup {
    /// The `##DG` block.
    pub at: u64,
    /// Record id bytes (0: sorted).
    pub rec_id_size: u8,
    /// Link to its data (`##DT`, `##DZ`, `##DL`, `##HL`), 0 for none.
    pub data: u64,
    /// Its channel groups.
    pub groups: Vec<ChannelGroup>,
}

/// An attachment.
#[derive(Clone, Debug, PartialEq)]
pub struct AttachmentInfo {
    /// The `##AT` block.
    pub at: u64,
    /// Its file name.
    pub name: String,
    /// Its MIME type.
    pub media_type: String,
    /// Embedded in the file (not a reference to another file).
    pub embedded: bool,
    /// Embedded data deflate-compressed.
    pub compressed: bool,
    /// Offset of the embedded bytes.
    pub data_at: u64,
    /// Embedded bytes.
    pub len: u64,
    /// Bytes once inflated.
    pub original_len: u64,
}

/// What chainrig reads of a file's block tree.
#[derive(Clone, Debug, PartialEq)]
pub struct FileInfo {
    /// `id_ver` (410, 420, …).
    pub version: u16,
    /// Not marked unfinished.
    pub finished: bool,
    /// The header's start time, ns since the Unix epoch (UTC).
    pub start_time_ns: u64,
    /// The header comment's `common_properties`.
    pub properties: Vec<(String, String)>,
    /// The data groups.
    pub groups: Vec<DataGroup>,
    /// The attachments.
    pub attachments: Vec<AttachmentInfo>,
}

/// Follows a chain of `next` links (link 0), refusing a loop.
fn chain<R: Read + Seek>(
    br: &mut BlockReader<R>,
    first: u64,
    want: [u8; 4],
    what: &str,
) -> Result<Vec<Block>, Mdf4Error> {
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    let mut at = first;
    while at != 0 {
        if !seen.insert(at) {
            return Err(Mdf4Error::block(
                &br.path,
                what,
                at,
                "the chain of links comes back to this block (a loop)".into(),
            ));
        }
        let b = br.block(at, &[want], what)?;
        at = b.link(0);
        out.push(b);
    }
    Ok(out)
}

/// Reads the identification, header, attachments and data groups.
pub fn read_tree<R: Read + Seek>(br: &mut BlockReader<R>) -> Result<FileInfo, Mdf4Error> {
    let path = br.path.clone();
    if br.file_len < blocks::ID_BLOCK_LEN {
        return Err(Mdf4Error::block(
            &path,
            "identification",
            0,
            format!(
                "the file is {} bytes, shorter than the 64-byte identification block",
                br.file_len
            ),
        ));
    }
    let mut idb = [0u8; 64];
    br.read_at(0, &mut idb)?;
    let finished = match &idb[..8] {
        b"MDF     " => true,
        b"UnFinMF " => false,
        other => {
            return Err(Mdf4Error::block(
                &path,
                "identification",
                0,
                format!(
                    "starts with {:?}; expected \"MDF     \" (or \"UnFinMF \")",
                    String::from_utf8_lossy(other)
                ),
            ));
        }
    };
    let version = u16::from_le_bytes([idb[28], idb[29]]);
    if !(400..500).contains(&version) {
        return Err(Mdf4Error::block(
            &path,
            "identification",
            0,
            format!("version {version}; chainrig reads MDF 4.x"),
        ));
    }
    let hd = br.block(blocks::HD_OFFSET, &[id::HD], "##HD")?;
    let mut start_time_ns = hd.u64(0, &path)?;
    let tz_min = i64::from(hd.u16(8, &path)? as i16);
    let dst_min = i64::from(hd.u16(10, &path)? as i16);
    let time_flags = hd.u8(12, &path)?;
    if time_flags & 1 != 0 && time_flags & 2 != 0 {
        // Local time with its offsets: back to UTC.
        let shift = (tz_min + dst_min) * 60_000_000_000;
        start_time_ns =
            (i128::from(start_time_ns) - i128::from(shift)).clamp(0, i128::from(u64::MAX)) as u64;
    }
    let comment = br.text(hd.link(5), "##HD comment")?;
    let properties = xml::properties(&comment);

    let mut attachments = Vec::new();
    let mut seen = BTreeSet::new();
    let mut at = hd.link(3);
    while at != 0 {
        if !seen.insert(at) {
            return Err(Mdf4Error::block(
                &path,
                "##AT",
                at,
                "the chain of links comes back to this block (a loop)".into(),
            ));
        }
        // The head and the fixed fields only: the embedded data can be large.
        let mut b = br.head(at, &[id::AT], "##AT")?;
        let fields_at = at + blocks::HEAD_LEN + 8 * b.links.len() as u64;
        let room = b.length - (fields_at - at);
        if room < 40 {
            return Err(Mdf4Error::block(
                &path,
                "##AT",
                at,
                format!("{room} bytes after the links; an AT block has 40 bytes of fields"),
            ));
        }
        b.data = vec![0u8; 40];
        br.read_at(fields_at, &mut b.data)?;
        attachments.push(attachment(br, &b, room - 40)?);
        at = b.link(0);
    }
    let mut groups = Vec::new();
    for dg in chain(br, hd.link(0), id::DG, "##DG")? {
        let rec_id_size = dg.u8(0, &path)?;
        if !matches!(rec_id_size, 0 | 1 | 2 | 4 | 8) {
            return Err(Mdf4Error::block(
                &path,
                "##DG",
                dg.at,
                format!("record id size {rec_id_size}; expected 0, 1, 2, 4 or 8"),
            ));
        }
        let mut cgs = Vec::new();
        for cg in chain(br, dg.link(1), id::CG, "##CG")? {
            cgs.push(channel_group(br, &cg)?);
        }
        if rec_id_size == 0 && cgs.len() > 1 {
            return Err(Mdf4Error::block(
                &path,
                "##DG",
                dg.at,
                format!(
                    "{} channel groups in a data group without record ids",
                    cgs.len()
                ),
            ));
        }
        groups.push(DataGroup {
            at: dg.at,
            rec_id_size,
            data: dg.link(2),
            groups: cgs,
        });
    }
    Ok(FileInfo {
        version,
        finished,
        start_time_ns,
        properties,
        groups,
        attachments,
    })
}

fn attachment<R: Read + Seek>(
    br: &mut BlockReader<R>,
    at: &Block,
    room: u64,
) -> Result<AttachmentInfo, Mdf4Error> {
    let path = br.path.clone();
    let flags = at.u16(0, &path)?;
    let original_len = at.u64(24, &path)?;
    let len = at.u64(32, &path)?;
    if len > room {
        return Err(Mdf4Error::block(
            &path,
            "##AT",
            at.at,
            format!("embeds {len} bytes in a block with room for {room}"),
        ));
    }
    Ok(AttachmentInfo {
        at: at.at,
        name: br.text(at.link(1), "##AT file name")?,
        media_type: br.text(at.link(2), "##AT MIME type")?,
        embedded: flags & 1 != 0,
        compressed: flags & 2 != 0,
        data_at: at.at + blocks::HEAD_LEN + 8 * at.links.len() as u64 + 40,
        len,
        original_len,
    })
}

/// A channel and its name, with its composition's members flattened after
/// it under `Parent.Member` names where they are not already prefixed.
struct Named {
    name: String,
    block: Block,
}

fn channels<R: Read + Seek>(
    br: &mut BlockReader<R>,
    first: u64,
    prefix: &str,
    depth: u32,
    out: &mut Vec<Named>,
) -> Result<(), Mdf4Error> {
    if depth > 4 {
        return Err(Mdf4Error::block(
            &br.path,
            "##CN",
            first,
            "structures nested deeper than 4 levels".into(),
        ));
    }
    for cn in chain(br, first, id::CN, "##CN")? {
        let mut name = br.text(cn.link(2), "##CN name")?;
        if !prefix.is_empty() && !name.starts_with(&format!("{prefix}.")) {
            name = format!("{prefix}.{name}");
        }
        let composition = cn.link(1);
        // A composition is a structure (`##CN` members) or an array (`##CA`, …).
        let is_struct = composition != 0 && br.id_at(composition, "##CN composition")? == id::CN;
        let child_prefix = name.clone();
        out.push(Named { name, block: cn });
        if is_struct {
            channels(br, composition, &child_prefix, depth + 1, out)?;
        }
    }
    Ok(())
}

fn field(cn: &Block, path: &str, record_bytes: u32) -> Result<Field, Mdf4Error> {
    let f = Field {
        cn_at: cn.at,
        data_type: cn.u8(2, path)?,
        bit_offset: cn.u8(3, path)?,
        byte_offset: cn.u32(4, path)?,
        bit_count: cn.u32(8, path)?,
    };
    if f.bit_offset > 7 {
        return Err(Mdf4Error::block(
            path,
            "##CN",
            cn.at,
            format!("bit offset {}; expected 0..7", f.bit_offset),
        ));
    }
    if u64::from(f.byte_offset) + f.span() > u64::from(record_bytes) {
        return Err(Mdf4Error::block(
            path,
            "##CN",
            cn.at,
            format!(
                "the channel's bytes {}..{} lie outside the {record_bytes}-byte record",
                f.byte_offset,
                u64::from(f.byte_offset) + f.span()
            ),
        ));
    }
    Ok(f)
}

fn int_field(cn: &Block, path: &str, record_bytes: u32, what: &str) -> Result<Field, Mdf4Error> {
    let f = field(cn, path, record_bytes)?;
    let big = matches!(f.data_type, dt::UINT_BE | dt::INT_BE);
    if !matches!(
        f.data_type,
        dt::UINT_LE | dt::UINT_BE | dt::INT_LE | dt::INT_BE
    ) || f.bit_count == 0
        || f.bit_count > 64
        || (big && (f.bit_offset != 0 || f.bit_count % 8 != 0))
    {
        return Err(Mdf4Error::block(
            path,
            "##CN",
            cn.at,
            format!(
                "{what}: data type {} with {} bits at bit {}; expected an integer of 1..64 bits \
                 (big-endian ones byte-aligned)",
                f.data_type, f.bit_count, f.bit_offset
            ),
        ));
    }
    Ok(f)
}

fn master<R: Read + Seek>(
    br: &mut BlockReader<R>,
    cn: &Block,
    record_bytes: u32,
) -> Result<Master, Mdf4Error> {
    let path = br.path.clone();
    let f = field(cn, &path, record_bytes)?;
    let is_float = matches!(f.data_type, dt::FLOAT_LE | dt::FLOAT_BE);
    if is_float && !(f.bit_count == 32 || f.bit_count == 64) || f.bit_offset != 0 && is_float {
        return Err(Mdf4Error::block(
            &path,
            "##CN",
            cn.at,
            format!("master: a float of {} bits", f.bit_count),
        ));
    }
    let f = if is_float {
        f
    } else {
        int_field(cn, &path, record_bytes, "master")?
    };
    let (factor, offset) = match cn.link(4) {
        0 => (1.0, 0.0),
        cc_at => {
            let cc = br.block(cc_at, &[id::CC], "##CC of the master channel")?;
            match cc.u8(0, &path)? {
                blocks::CC_IDENTITY => (1.0, 0.0),
                blocks::CC_LINEAR => (cc.f64(32, &path)?, cc.f64(24, &path)?),
                other => {
                    return Err(Mdf4Error::block(
                        &path,
                        "##CC",
                        cc_at,
                        format!(
                            "the master channel's conversion is of type {other}; chainrig reads \
                             identity (0) and linear (1) time conversions"
                        ),
                    ));
                }
            }
        }
    };
    let ns = |x: f64| {
        let k = (x * 1e9).round();
        ((x * 1e9 - k).abs() <= 1e-6 * k.abs().max(1.0) && k.abs() < 9e15).then_some(k as i128)
    };
    let exact_ns = match (is_float, ns(factor), ns(offset)) {
        (false, Some(m), Some(o)) if m != 0 => Some((m, o)),
        _ => None,
    };
    Ok(Master {
        field: f,
        factor,
        offset,
        exact_ns,
    })
}

fn channel_group<R: Read + Seek>(
    br: &mut BlockReader<R>,
    cg: &Block,
) -> Result<ChannelGroup, Mdf4Error> {
    let path = br.path.clone();
    let record_id = cg.u64(0, &path)?;
    let cycles = cg.u64(8, &path)?;
    let flags = cg.u16(16, &path)?;
    let data_bytes = cg.u32(24, &path)?;
    let inval_bytes = cg.u32(28, &path)?;
    let record_bytes = data_bytes.saturating_add(inval_bytes);
    let vlsd = flags & blocks::CG_FLAG_VLSD != 0;
    let name = br.text(cg.link(2), "##CG acquisition name")?;
    if !vlsd && record_bytes > MAX_RECORD_BYTES {
        return Err(Mdf4Error::block(
            &path,
            "##CG",
            cg.at,
            format!(
                "records of {record_bytes} bytes; chainrig reads records up to {MAX_RECORD_BYTES}"
            ),
        ));
    }
    let mut group = ChannelGroup {
        at: cg.at,
        name,
        record_id,
        cycles,
        vlsd,
        record_bytes,
        bus: None,
    };
    if vlsd {
        return Ok(group);
    }
    let mut list = Vec::new();
    channels(br, cg.link(1), "", 0, &mut list)?;
    let Some(kind) = list.iter().find_map(|c| {
        let (head, field) = c.name.split_once('.')?;
        (field == "ID").then(|| FrameKind::of(head)).flatten()
    }) else {
        return Ok(group);
    };
    let prefix = match kind {
        FrameKind::Data => "CAN_DataFrame",
        FrameKind::Remote => "CAN_RemoteFrame",
        FrameKind::Error => "CAN_ErrorFrame",
    };
    let find = |f: &str| {
        let want = format!("{prefix}.{f}");
        list.iter().find(|c| c.name == want).map(|c| &c.block)
    };
    let master_cn = list
        .iter()
        .find(|c| c.block.data.first() == Some(&blocks::CN_TYPE_MASTER))
        .map(|c| &c.block)
        .ok_or_else(|| {
            Mdf4Error::block(
                &path,
                "##CG",
                cg.at,
                format!("{prefix} group has no master (time) channel"),
            )
        })?;
    let master = master(br, master_cn, data_bytes)?;
    let opt_int = |f: &str| -> Result<Option<Field>, Mdf4Error> {
        find(f)
            .map(|cn| int_field(cn, &path, data_bytes, &format!("{prefix}.{f}")))
            .transpose()
    };
    let id_field = opt_int("ID")?.expect("found above");
    let data_bytes_field = match find("DataBytes") {
        None => None,
        Some(cn) => {
            if cn.data.first() == Some(&blocks::CN_TYPE_VLSD) {
                return Err(Mdf4Error::block(
                    &path,
                    "##CN",
                    cn.at,
                    format!(
                        "{prefix}.DataBytes is variable-length signal data; chainrig reads data \
                         bytes stored in the record"
                    ),
                ));
            }
            let f = field(cn, &path, data_bytes)?;
            if f.data_type != dt::BYTES || f.bit_offset != 0 || f.bit_count % 8 != 0 {
                return Err(Mdf4Error::block(
                    &path,
                    "##CN",
                    cn.at,
                    format!("{prefix}.DataBytes: expected a byte array"),
                ));
            }
            Some(f)
        }
    };
    group.bus = Some(BusGroup {
        kind,
        master,
        bus_channel: opt_int("BusChannel")?,
        id: id_field,
        ide: opt_int("IDE")?,
        dlc: opt_int("DLC")?,
        data_length: opt_int("DataLength")?,
        data_bytes: data_bytes_field,
        dir: opt_int("Dir")?,
        edl: opt_int("EDL")?,
    });
    Ok(group)
}
