//! A streaming MDF 4.1 writer. Records go into one buffer per data
//! stream (one per channel group when sorted, one for the file when
//! unsorted); a full buffer becomes a `##DT` or `##DZ` block at the end of
//! the file at once, so memory holds one block per stream whatever the
//! file's length. Attachments and events are written as they come. At
//! `finish` the block tree (data lists, DG, CG, CN, CC, SI, TX) goes after
//! the data, the header at offset 64 is rewritten to point at it, and the
//! identification block is marked finished last: a file cut short by a
//! crash says so (`UnFinMF `).

use std::io::{Read, Seek, SeekFrom, Write};

use super::Mdf4Error;
use super::blocks::{self, Fields, HD_OFFSET, id};
use super::xml::escape;

/// How records are laid out in data groups.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Layout {
    /// One channel group per data group, records without ids (what
    /// analysis tools read fastest).
    #[default]
    Sorted,
    /// Every channel group in one data group, each record led by a 2-byte
    /// record id, in arrival order (what loggers write).
    Unsorted,
}

/// How the writer lays out and compresses its data.
#[derive(Clone, Copy, Debug)]
pub struct WriteOptions {
    /// Sorted or unsorted data groups.
    pub layout: Layout,
    /// `##DZ` blocks (transposed deflate for sorted groups) instead of `##DT`.
    pub compress: bool,
    /// Raw bytes buffered per stream before a data block is written.
    pub block_bytes: usize,
}

impl Default for WriteOptions {
    fn default() -> Self {
        Self {
            layout: Layout::Sorted,
            compress: true,
            block_bytes: 1 << 20,
        }
    }
}

/// A conversion from raw to physical values.
#[derive(Clone, Debug, PartialEq)]
pub enum ConversionSpec {
    /// `phys = factor * raw + offset`.
    Linear {
        /// The factor.
        factor: f64,
        /// The offset.
        offset: f64,
    },
    /// Labels for raw values; others have no text.
    ValueToText(Vec<(i64, String)>),
}

/// Where a channel group's or channel's values come from (`##SI`).
#[derive(Clone, Debug, PartialEq)]
pub struct SourceSpec {
    /// The source's name.
    pub name: String,
    /// Its path (the bus, the DBC).
    pub path: String,
    /// `si_type` ([`blocks::SI_TYPE_BUS`], …).
    pub si_type: u8,
    /// `si_bus_type` ([`blocks::SI_BUS_CAN`] or 0).
    pub bus_type: u8,
}

/// One channel (`##CN`) and, for a structure, its members.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ChannelSpec {
    /// The channel's name.
    pub name: String,
    /// `cn_type`.
    pub cn_type: u8,
    /// `cn_sync_type`.
    pub sync_type: u8,
    /// `cn_data_type`.
    pub data_type: u8,
    /// Byte offset in the record (after the record id).
    pub byte_offset: u32,
    /// Bit offset in the first byte.
    pub bit_offset: u8,
    /// Width in bits.
    pub bit_count: u32,
    /// `cn_flags`.
    pub flags: u32,
    /// Invalidation bit position (with [`blocks::CN_FLAG_INVAL_VALID`]).
    pub inval_bit: u32,
    /// Physical unit.
    pub unit: String,
    /// Raw to physical, `None` for identity.
    pub conversion: Option<ConversionSpec>,
    /// Where the values come from.
    pub source: Option<SourceSpec>,
    /// A comment (plain text).
    pub comment: String,
    /// Members of a structure (`cn_composition`), in record order.
    pub children: Vec<ChannelSpec>,
}

/// One channel group (`##CG`): its records' size and its channels.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GroupSpec {
    /// Acquisition name.
    pub acq_name: String,
    /// Acquisition source.
    pub source: Option<SourceSpec>,
    /// Comment (plain text).
    pub comment: String,
    /// `cg_flags`.
    pub flags: u16,
    /// Record bytes, without the record id and invalidation bytes.
    pub data_bytes: u32,
    /// Invalidation bytes after the data.
    pub inval_bytes: u32,
    /// The channels, master first.
    pub channels: Vec<ChannelSpec>,
}

/// A channel group being written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GroupId(usize);

struct Stream {
    buf: Vec<u8>,
    /// (file offset of the block, raw bytes before it in the stream).
    blocks: Vec<(u64, u64)>,
    raw_len: u64,
    /// Transposition row for `##DZ` (the record size of a sorted group).
    row: Option<usize>,
}

struct Group {
    spec: GroupSpec,
    stream: usize,
    cycles: u64,
    record_id: u64,
}

/// Counts of what a writer wrote.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WrittenStats {
    /// Records in every group.
    pub records: u64,
    /// Data blocks (`##DT` or `##DZ`).
    pub data_blocks: u64,
    /// Bytes of the file.
    pub bytes: u64,
}

/// The streaming writer (see the module's documentation).
pub struct Mdf4Writer<W: Write + Seek> {
    out: W,
    path: String,
    pos: u64,
    opts: WriteOptions,
    start_time_ns: u64,
    groups: Vec<Group>,
    streams: Vec<Stream>,
    attachments: Vec<u64>,
    events: Vec<u64>,
    stats: WrittenStats,
}

const UNSORTED_ID_BYTES: usize = 2;

impl<W: Write + Seek> Mdf4Writer<W> {
    /// Starts a file whose times are relative to `start_time_ns` (ns since
    /// the Unix epoch, UTC), named `path` in errors.
    pub fn new(
        mut out: W,
        path: &str,
        start_time_ns: u64,
        opts: WriteOptions,
    ) -> Result<Self, Mdf4Error> {
        let mut head = blocks::identification(false).to_vec();
        head.extend(hd_block(start_time_ns, [0; 6]));
        out.write_all(&head).map_err(|e| Mdf4Error::io(path, e))?;
        let mut w = Self {
            out,
            path: path.to_string(),
            pos: head.len() as u64,
            opts,
            start_time_ns,
            groups: Vec::new(),
            streams: Vec::new(),
            attachments: Vec::new(),
            events: Vec::new(),
            stats: WrittenStats::default(),
        };
        if opts.layout == Layout::Unsorted {
            w.streams.push(Stream {
                buf: Vec::new(),
                blocks: Vec::new(),
                raw_len: 0,
                row: None,
            });
        }
        Ok(w)
    }

    /// Sets the time the master values count from; before any record or
    /// event.
    pub fn set_start_time_ns(&mut self, t_ns: u64) {
        debug_assert!(self.stats.records == 0 && self.events.is_empty());
        self.start_time_ns = t_ns;
    }

    /// The file's name, as errors give it.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The time all records' master values count from.
    pub fn start_time_ns(&self) -> u64 {
        self.start_time_ns
    }

    fn put(&mut self, bytes: &[u8]) -> Result<u64, Mdf4Error> {
        let at = self.pos;
        self.out
            .write_all(bytes)
            .map_err(|e| Mdf4Error::io(&self.path, e))?;
        self.pos += bytes.len() as u64;
        Ok(at)
    }

    /// Declares a channel group; its records follow with [`record`](Self::record).
    pub fn add_group(&mut self, spec: GroupSpec) -> GroupId {
        let stream = match self.opts.layout {
            Layout::Unsorted => 0,
            Layout::Sorted => {
                self.streams.push(Stream {
                    buf: Vec::new(),
                    blocks: Vec::new(),
                    raw_len: 0,
                    row: Some((spec.data_bytes + spec.inval_bytes) as usize),
                });
                self.streams.len() - 1
            }
        };
        self.groups.push(Group {
            stream,
            cycles: 0,
            record_id: self.groups.len() as u64 + 1,
            spec,
        });
        GroupId(self.groups.len() - 1)
    }

    /// Appends one record of `group`: its data bytes, then its
    /// invalidation bytes, each as long as the group declares.
    pub fn record(&mut self, group: GroupId, record: &[u8]) -> Result<(), Mdf4Error> {
        let g = &mut self.groups[group.0];
        debug_assert_eq!(
            record.len(),
            (g.spec.data_bytes + g.spec.inval_bytes) as usize
        );
        g.cycles += 1;
        let s = &mut self.streams[g.stream];
        if self.opts.layout == Layout::Unsorted {
            s.buf
                .extend_from_slice(&(g.record_id as u16).to_le_bytes()[..UNSORTED_ID_BYTES]);
        }
        s.buf.extend_from_slice(record);
        let (stream, full) = (g.stream, s.buf.len() >= self.opts.block_bytes);
        self.stats.records += 1;
        if full {
            self.flush_stream(stream)?;
        }
        Ok(())
    }

    fn flush_stream(&mut self, i: usize) -> Result<(), Mdf4Error> {
        if self.streams[i].buf.is_empty() {
            return Ok(());
        }
        let buf = std::mem::take(&mut self.streams[i].buf);
        let block = if self.opts.compress {
            let row = self.streams[i].row.filter(|&r| r > 1);
            let z = super::dz::compress(&buf, row);
            let mut d = Fields::default();
            d.0.extend_from_slice(b"DT");
            d.u8(if row.is_some() {
                blocks::ZIP_TRANSPOSE_DEFLATE
            } else {
                blocks::ZIP_DEFLATE
            })
            .u8(0)
            .u32(row.unwrap_or(0) as u32)
            .u64(buf.len() as u64)
            .u64(z.len() as u64);
            d.0.extend_from_slice(&z);
            blocks::encode_data(id::DZ, &d.0)
        } else {
            blocks::encode_data(id::DT, &buf)
        };
        let at = self.put(&block)?;
        let s = &mut self.streams[i];
        s.blocks.push((at, s.raw_len));
        s.raw_len += buf.len() as u64;
        self.stats.data_blocks += 1;
        // Keep the allocation for the next block.
        let mut buf = buf;
        buf.clear();
        s.buf = buf;
        Ok(())
    }

    /// Embeds an attachment of `len` bytes read from `data`; with
    /// `inflated_len`, `data` is a zlib stream of that many bytes.
    pub fn attach_from(
        &mut self,
        name: &str,
        media_type: &str,
        len: u64,
        inflated_len: Option<u64>,
        data: &mut impl Read,
    ) -> Result<(), Mdf4Error> {
        let tx_name = self.put(&blocks::text(id::TX, name))?;
        let tx_mime = self.put(&blocks::text(id::TX, media_type))?;
        let mut d = Fields::default();
        // Flags: embedded (1), compressed (2).
        let flags = if inflated_len.is_some() { 3 } else { 1 };
        d.u16(flags)
            .u16(0)
            .zeros(4)
            .zeros(16)
            .u64(inflated_len.unwrap_or(len))
            .u64(len);
        let unpadded = blocks::HEAD_LEN + 4 * 8 + d.0.len() as u64 + len;
        let total = unpadded.next_multiple_of(8);
        let mut head = Vec::with_capacity(blocks::HEAD_LEN as usize + 32 + d.0.len());
        head.extend_from_slice(&id::AT);
        head.extend_from_slice(&[0; 4]);
        head.extend_from_slice(&total.to_le_bytes());
        head.extend_from_slice(&4u64.to_le_bytes());
        for l in [0, tx_name, tx_mime, 0u64] {
            head.extend_from_slice(&l.to_le_bytes());
        }
        head.extend_from_slice(&d.0);
        let at = self.put(&head)?;
        let copied = std::io::copy(&mut data.take(len), &mut self.out)
            .map_err(|e| Mdf4Error::io(&self.path, e))?;
        if copied != len {
            return Err(Mdf4Error::io(
                &self.path,
                std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    format!("attachment {name}: {copied} of {len} bytes"),
                ),
            ));
        }
        self.pos += len;
        self.put(&vec![0u8; (total - unpadded) as usize])?;
        self.attachments.push(at);
        Ok(())
    }

    /// Embeds an attachment.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<(), Mdf4Error> {
        self.attach_from(name, media_type, data.len() as u64, None, &mut &data[..])
    }

    /// A marker event at `t_ns` (ns since the Unix epoch) named `name`,
    /// with an XML comment body `comment` (plain text, escaped here).
    pub fn event(&mut self, name: &str, t_ns: u64, comment: &str) -> Result<(), Mdf4Error> {
        let tx = self.put(&blocks::text(id::TX, name))?;
        let md = if comment.is_empty() {
            0
        } else {
            self.put(&blocks::text(
                id::MD,
                &format!(
                    "<EVcomment xmlns=\"http://www.asam.net/mdf/v4\"><TX>{}</TX></EVcomment>",
                    escape(comment)
                ),
            ))?
        };
        let mut d = Fields::default();
        // Marker (6), time sync (1), a point (0), cause tool (2).
        d.u8(6)
            .u8(1)
            .u8(0)
            .u8(2)
            .u8(0)
            .zeros(3)
            .u32(0)
            .u16(0)
            .u16(0);
        d.u64(t_ns.wrapping_sub(self.start_time_ns)).f64(1e-9);
        let at = self.put(&blocks::encode(id::EV, &[0, 0, 0, tx, md], &d.0))?;
        self.events.push(at);
        Ok(())
    }

    fn source(&mut self, s: &Option<SourceSpec>) -> Result<u64, Mdf4Error> {
        let Some(s) = s else { return Ok(0) };
        let name = self.put(&blocks::text(id::TX, &s.name))?;
        let path = self.put(&blocks::text(id::TX, &s.path))?;
        let mut d = Fields::default();
        d.u8(s.si_type).u8(s.bus_type).u8(0).zeros(5);
        self.put(&blocks::encode(id::SI, &[name, path, 0], &d.0))
    }

    fn conversion(&mut self, c: &Option<ConversionSpec>, unit: u64) -> Result<u64, Mdf4Error> {
        let Some(c) = c else { return Ok(0) };
        let mut d = Fields::default();
        let mut links = vec![0, unit, 0, 0];
        match c {
            ConversionSpec::Linear { factor, offset } => {
                d.u8(blocks::CC_LINEAR).u8(0).u16(0).u16(0).u16(2);
                d.f64(0.0).f64(0.0).f64(*offset).f64(*factor);
            }
            ConversionSpec::ValueToText(labels) => {
                for (_, text) in labels {
                    links.push(self.put(&blocks::text(id::TX, text))?);
                }
                links.push(0);
                let n = labels.len() as u16;
                d.u8(blocks::CC_VALUE_TO_TEXT)
                    .u8(0)
                    .u16(0)
                    .u16(n + 1)
                    .u16(n);
                d.f64(0.0).f64(0.0);
                for (k, _) in labels {
                    d.f64(*k as f64);
                }
            }
        }
        self.put(&blocks::encode(id::CC, &links, &d.0))
    }

    /// Writes a channel list, last first, and returns the first's offset.
    fn channels(&mut self, list: &[ChannelSpec]) -> Result<u64, Mdf4Error> {
        let mut next = 0;
        for c in list.iter().rev() {
            let composition = self.channels(&c.children)?;
            let name = self.put(&blocks::text(id::TX, &c.name))?;
            let unit = if c.unit.is_empty() {
                0
            } else {
                self.put(&blocks::text(id::TX, &c.unit))?
            };
            let cc = self.conversion(&c.conversion, unit)?;
            let si = self.source(&c.source)?;
            let comment = if c.comment.is_empty() {
                0
            } else {
                self.put(&blocks::text(id::TX, &c.comment))?
            };
            let mut d = Fields::default();
            d.u8(c.cn_type)
                .u8(c.sync_type)
                .u8(c.data_type)
                .u8(c.bit_offset)
                .u32(c.byte_offset)
                .u32(c.bit_count)
                .u32(c.flags)
                .u32(c.inval_bit)
                .u8(0)
                .u8(0)
                .u16(0)
                .zeros(48);
            next = self.put(&blocks::encode(
                id::CN,
                &[next, composition, name, si, cc, 0, unit, comment],
                &d.0,
            ))?;
        }
        Ok(next)
    }

    /// The data link of a stream: nil, one `##DT`, or a list (under a
    /// `##HL` when compressed, as MDF 4.1 asks for `##DZ` lists).
    fn data_link(&mut self, i: usize) -> Result<u64, Mdf4Error> {
        let blocks_ = std::mem::take(&mut self.streams[i].blocks);
        match blocks_.len() {
            0 => Ok(0),
            1 if !self.opts.compress => Ok(blocks_[0].0),
            n => {
                let links: Vec<u64> = std::iter::once(0)
                    .chain(blocks_.iter().map(|b| b.0))
                    .collect();
                let mut d = Fields::default();
                d.u8(0).zeros(3).u32(n as u32);
                for b in &blocks_ {
                    d.u64(b.1);
                }
                let dl = self.put(&blocks::encode(id::DL, &links, &d.0))?;
                if !self.opts.compress {
                    return Ok(dl);
                }
                let mut h = Fields::default();
                h.u16(0).u8(blocks::ZIP_DEFLATE).zeros(5);
                self.put(&blocks::encode(id::HL, &[dl], &h.0))
            }
        }
    }

    fn group_block(&mut self, g: usize, next: u64) -> Result<u64, Mdf4Error> {
        let spec = self.groups[g].spec.clone();
        let cn = self.channels(&spec.channels)?;
        let name = self.put(&blocks::text(id::TX, &spec.acq_name))?;
        let si = self.source(&spec.source)?;
        let comment = if spec.comment.is_empty() {
            0
        } else {
            self.put(&blocks::text(id::TX, &spec.comment))?
        };
        let mut d = Fields::default();
        let record_id = match self.opts.layout {
            Layout::Sorted => 0,
            Layout::Unsorted => self.groups[g].record_id,
        };
        d.u64(record_id)
            .u64(self.groups[g].cycles)
            .u16(spec.flags)
            .u16(u16::from(b'.'))
            .zeros(4)
            .u32(spec.data_bytes)
            .u32(spec.inval_bytes);
        self.put(&blocks::encode(
            id::CG,
            &[next, cn, name, si, 0, comment],
            &d.0,
        ))
    }

    fn data_group(
        &mut self,
        next: u64,
        cg: u64,
        data: u64,
        id_bytes: u8,
    ) -> Result<u64, Mdf4Error> {
        let mut d = Fields::default();
        d.u8(id_bytes).zeros(7);
        self.put(&blocks::encode(id::DG, &[next, cg, data, 0], &d.0))
    }

    fn patch_chain(&mut self, chain: &[u64]) -> Result<(), Mdf4Error> {
        for w in chain.windows(2) {
            self.out
                .seek(SeekFrom::Start(w[0] + blocks::HEAD_LEN))
                .and_then(|_| self.out.write_all(&w[1].to_le_bytes()))
                .map_err(|e| Mdf4Error::io(&self.path, e))?;
        }
        Ok(())
    }

    /// Writes the block tree and the header (with `hd_comment`, plain text,
    /// and `properties` as `common_properties`), marks the file finished
    /// and hands back the output.
    pub fn finish(
        mut self,
        hd_comment: &str,
        properties: &[(String, String)],
    ) -> Result<(W, WrittenStats), Mdf4Error> {
        for i in 0..self.streams.len() {
            self.flush_stream(i)?;
        }
        let mut dg_next = 0;
        match self.opts.layout {
            Layout::Sorted => {
                for g in (0..self.groups.len()).rev() {
                    let cg = self.group_block(g, 0)?;
                    let data = self.data_link(self.groups[g].stream)?;
                    dg_next = self.data_group(dg_next, cg, data, 0)?;
                }
            }
            Layout::Unsorted if !self.groups.is_empty() => {
                let mut cg_next = 0;
                for g in (0..self.groups.len()).rev() {
                    cg_next = self.group_block(g, cg_next)?;
                }
                let data = self.data_link(0)?;
                dg_next = self.data_group(0, cg_next, data, UNSORTED_ID_BYTES as u8)?;
            }
            Layout::Unsorted => {}
        }
        let fh_md = self.put(&blocks::text(
            id::MD,
            &format!(
                "<FHcomment xmlns=\"http://www.asam.net/mdf/v4\"><TX>written by chainrig</TX>\
                 <tool_id>chainrig</tool_id><tool_vendor>chainrig</tool_vendor>\
                 <tool_version>{}</tool_version></FHcomment>",
                env!("CARGO_PKG_VERSION")
            ),
        ))?;
        let mut fh = Fields::default();
        fh.u64(self.start_time_ns).u16(0).u16(0).u8(0).zeros(3);
        let fh = self.put(&blocks::encode(id::FH, &[0, fh_md], &fh.0))?;
        let mut props = String::new();
        for (k, v) in properties {
            props.push_str(&format!("<e name=\"{}\">{}</e>", escape(k), escape(v)));
        }
        let hd_md = self.put(&blocks::text(
            id::MD,
            &format!(
                "<HDcomment xmlns=\"http://www.asam.net/mdf/v4\"><TX>{}</TX>\
                 <common_properties>{props}</common_properties></HDcomment>",
                escape(hd_comment)
            ),
        ))?;
        let attachments = std::mem::take(&mut self.attachments);
        let events = std::mem::take(&mut self.events);
        self.patch_chain(&attachments)?;
        self.patch_chain(&events)?;
        let links = [
            dg_next,
            fh,
            0,
            attachments.first().copied().unwrap_or(0),
            events.first().copied().unwrap_or(0),
            hd_md,
        ];
        let hd = hd_block(self.start_time_ns, links);
        self.stats.bytes = self.pos;
        let path = self.path.clone();
        let io = |e| Mdf4Error::io(&path, e);
        self.out.seek(SeekFrom::Start(HD_OFFSET)).map_err(io)?;
        self.out.write_all(&hd).map_err(io)?;
        self.out.flush().map_err(io)?;
        self.out.seek(SeekFrom::Start(0)).map_err(io)?;
        self.out
            .write_all(&blocks::identification(true))
            .map_err(io)?;
        self.out.seek(SeekFrom::Start(self.pos)).map_err(io)?;
        self.out.flush().map_err(io)?;
        Ok((self.out, self.stats))
    }
}

fn hd_block(start_time_ns: u64, links: [u64; 6]) -> Vec<u8> {
    let mut d = Fields::default();
    // UTC, no offsets; time class 0 (local PC clock); no flags.
    d.u64(start_time_ns)
        .u16(0)
        .u16(0)
        .u8(0)
        .u8(0)
        .u8(0)
        .u8(0)
        .f64(0.0)
        .f64(0.0);
    blocks::encode(id::HD, &links, &d.0)
}
