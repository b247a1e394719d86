//! CAN frames out of an MDF 4 file: every data group holding ASAM bus
//! logging (sorted or unsorted, plain or compressed) is read as a stream
//! of records, and the groups' frames are merged by time, so frames come
//! out in time order whichever group or bus they were logged in. Records
//! of other channel groups (signals, VLSD data) are skipped by their size.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek};
use std::path::Path;

use super::Mdf4Error;
use super::blocks::BlockReader;
use super::stream::{DataStream, MAX_INFLATED};
use super::tree::{AttachmentInfo, BusGroup, DataGroup, FileInfo, FrameKind, read_tree};
use crate::core::frame::{Direction, Frame};

/// The property naming bus `N`'s interface in files chainrig writes
/// (`chainrig.bus.N`).
pub const BUS_PROPERTY: &str = "chainrig.bus.";

/// What reading the frames found.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FrameCounts {
    /// Frames visited.
    pub frames: u64,
    /// Of which remote frames.
    pub remote: u64,
    /// Of which error frames.
    pub error: u64,
    /// Records of channel groups that are not CAN bus logging.
    pub other_records: u64,
    /// Data groups with CAN bus logging.
    pub bus_groups: usize,
    /// Problems read past (a group with fewer records than it declares).
    pub warnings: Vec<String>,
}

/// An MDF 4 file opened for its CAN frames and attachments.
pub struct Mdf4Reader<R> {
    br: BlockReader<R>,
    info: FileInfo,
    names: BTreeMap<u64, String>,
}

impl Mdf4Reader<BufReader<File>> {
    /// Opens `path` and reads its block tree.
    pub fn open(path: &Path) -> Result<Self, Mdf4Error> {
        let name = path.display().to_string();
        let f = File::open(path).map_err(|e| Mdf4Error::io(&name, e))?;
        Self::from_reader(BufReader::with_capacity(64 << 10, f), &name)
    }
}

struct Cursor {
    dg: usize,
    stream: DataStream,
    /// Records left in a sorted group.
    left: Option<u64>,
    rec: Vec<u8>,
    records: u64,
    head: Option<(u64, Direction, Frame)>,
}

impl<R: Read + Seek> Mdf4Reader<R> {
    /// Reads the block tree of `src`, named `name` in errors.
    pub fn from_reader(src: R, name: &str) -> Result<Self, Mdf4Error> {
        let mut br = BlockReader::new(src, name)?;
        let info = read_tree(&mut br)?;
        let names = info
            .properties
            .iter()
            .filter_map(|(k, v)| {
                let n = k.strip_prefix(BUS_PROPERTY)?.parse().ok()?;
                Some((n, v.clone()))
            })
            .collect();
        Ok(Self { br, info, names })
    }

    /// The block tree as read.
    pub fn info(&self) -> &FileInfo {
        &self.info
    }

    /// The interface name of bus channel `n`: the one chainrig wrote, or
    /// `CAN<n>` as the logging tools name their buses.
    pub fn bus_name(&self, n: u64) -> String {
        self.names
            .get(&n)
            .cloned()
            .unwrap_or_else(|| format!("CAN{n}"))
    }

    /// An embedded attachment's bytes (inflated if compressed).
    pub fn attachment(&mut self, a: &AttachmentInfo) -> Result<Vec<u8>, Mdf4Error> {
        let path = self.br.path.clone();
        let fail = |m: String| Mdf4Error::block(&path, "##AT", a.at, m);
        if !a.embedded {
            return Err(fail(
                "refers to an external file; only embedded data is read".into(),
            ));
        }
        if a.len > MAX_INFLATED || a.compressed && a.original_len > MAX_INFLATED {
            return Err(fail(format!(
                "{} bytes; chainrig reads attachments up to {MAX_INFLATED}",
                a.len.max(a.original_len)
            )));
        }
        let mut data = vec![0u8; a.len as usize];
        self.br.read_at(a.data_at, &mut data)?;
        if a.compressed {
            data = super::dz::inflate(&data, a.original_len as usize).map_err(fail)?;
        }
        Ok(data)
    }

    /// Calls `visit` with every CAN frame (interface, direction, frame) in
    /// time order.
    pub fn frames<E, F>(&mut self, mut visit: F) -> Result<FrameCounts, E>
    where
        E: From<Mdf4Error>,
        F: FnMut(&str, Direction, &Frame) -> Result<(), E>,
    {
        let mut counts = FrameCounts::default();
        let mut cursors = Vec::new();
        for (i, dg) in self.info.groups.iter().enumerate() {
            if dg.groups.iter().all(|g| g.bus.is_none()) {
                continue;
            }
            counts.bus_groups += 1;
            cursors.push(Cursor {
                dg: i,
                stream: DataStream::open(&mut self.br, dg.data)?,
                left: (dg.rec_id_size == 0).then(|| dg.groups[0].cycles),
                rec: Vec::new(),
                records: 0,
                head: None,
            });
        }
        for c in &mut cursors {
            self.advance(c, &mut counts)?;
        }
        loop {
            let mut best: Option<usize> = None;
            for (i, c) in cursors.iter().enumerate() {
                if let Some((t, ..)) = c.head
                    && best.is_none_or(|b| t < cursors[b].head.expect("has a head").0)
                {
                    best = Some(i);
                }
            }
            let Some(b) = best else { break };
            let (bus, dir, frame) = cursors[b].head.take().expect("has a head");
            if !self.names.contains_key(&bus) {
                let n = self.bus_name(bus);
                self.names.insert(bus, n);
            }
            visit(&self.names[&bus], dir, &frame)?;
            counts.frames += 1;
            counts.remote += u64::from(frame.is_rtr);
            counts.error += u64::from(frame.is_error);
            self.advance(&mut cursors[b], &mut counts)?;
        }
        Ok(counts)
    }

    /// Reads records of `c`'s group until its next frame or its end.
    fn advance(&mut self, c: &mut Cursor, counts: &mut FrameCounts) -> Result<(), Mdf4Error> {
        let dg: &DataGroup = &self.info.groups[c.dg];
        let path = self.br.path.clone();
        let at_stream = |c: &Cursor, m: String| {
            Mdf4Error::block(
                &path,
                "##DG",
                dg.at,
                format!(
                    "record {} at byte {} of its data (in the block at {}): {m}",
                    c.records, c.stream.consumed, c.stream.block_at
                ),
            )
        };
        loop {
            let cg = if dg.rec_id_size == 0 {
                if c.left == Some(0) {
                    return Ok(());
                }
                &dg.groups[0]
            } else {
                let mut idb = [0u8; 8];
                let n = usize::from(dg.rec_id_size);
                match c.stream.take(&mut self.br, &mut idb[..n])? {
                    0 => return Ok(()),
                    k if k < n => {
                        return Err(at_stream(c, "the data ends inside a record id".into()));
                    }
                    _ => {}
                }
                let rid = u64::from_le_bytes(idb);
                let Some(cg) = dg.groups.iter().find(|g| g.record_id == rid) else {
                    return Err(at_stream(
                        c,
                        format!("record id {rid} belongs to no channel group of this data group"),
                    ));
                };
                if cg.vlsd {
                    let mut lb = [0u8; 4];
                    if c.stream.take(&mut self.br, &mut lb)? < 4 {
                        return Err(at_stream(c, "the data ends inside a VLSD length".into()));
                    }
                    let len = u64::from(u32::from_le_bytes(lb));
                    if c.stream.skip(&mut self.br, len)? < len {
                        return Err(at_stream(c, "the data ends inside a VLSD value".into()));
                    }
                    c.records += 1;
                    counts.other_records += 1;
                    continue;
                }
                cg
            };
            let Some(bus) = &cg.bus else {
                let n = u64::from(cg.record_bytes);
                if c.stream.skip(&mut self.br, n)? < n {
                    return Err(at_stream(c, "the data ends inside a record".into()));
                }
                c.records += 1;
                counts.other_records += 1;
                continue;
            };
            c.rec.resize(cg.record_bytes as usize, 0);
            let got = c.stream.take(&mut self.br, &mut c.rec)?;
            if got == 0 && dg.rec_id_size == 0 {
                if let Some(left) = c.left {
                    counts.warnings.push(format!(
                        "{path}: the channel group at {} declares {} records; its data holds {} \
                         (read as many as there are)",
                        cg.at,
                        c.records.saturating_add(left),
                        c.records
                    ));
                }
                c.left = Some(0);
                return Ok(());
            }
            if got < c.rec.len() {
                return Err(at_stream(
                    c,
                    format!(
                        "the data ends inside a record ({got} of {} bytes)",
                        c.rec.len()
                    ),
                ));
            }
            if let Some(l) = c.left.as_mut() {
                *l -= 1;
            }
            let frame = self.frame(bus, &c.rec, self.info.start_time_ns);
            let frame = frame.map_err(|m| at_stream(c, m))?;
            c.records += 1;
            c.head = Some(frame);
            return Ok(());
        }
    }

    fn frame(
        &self,
        g: &BusGroup,
        rec: &[u8],
        start_ns: u64,
    ) -> Result<(u64, Direction, Frame), String> {
        let t = i128::from(start_ns) + g.master.relative_ns(rec);
        let timestamp_ns = u64::try_from(t).map_err(|_| {
            format!("time {t} ns is outside 1970..2554, as ns since the Unix epoch")
        })?;
        let raw_id = g.id.uint(rec);
        let ide = match g.ide {
            Some(f) => f.uint(rec) != 0,
            None => g.id.bit_count >= 32 && raw_id >> 31 & 1 == 1,
        };
        let id = (raw_id & 0x1FFF_FFFF) as u32;
        let dlc = g.dlc.map(|f| f.uint(rec));
        let len = g.data_length.map(|f| f.uint(rec)).or(dlc).unwrap_or(0);
        if g.edl.is_some_and(|f| f.uint(rec) != 0) || len > 8 {
            return Err(format!(
                "a CAN FD frame (id 0x{id:X}, {len} data bytes); chainrig records classic CAN only"
            ));
        }
        let mut frame = Frame {
            timestamp_ns,
            id,
            is_extended: ide || id > 0x7FF,
            dlc: len as u8,
            ..Frame::default()
        };
        match g.kind {
            FrameKind::Remote => {
                frame.is_rtr = true;
                frame.dlc = dlc.unwrap_or(len).min(8) as u8;
            }
            FrameKind::Error => {
                frame.is_error = true;
                frame.is_extended = false;
            }
            FrameKind::Data => {}
        }
        if !frame.is_rtr
            && let Some(f) = g.data_bytes
        {
            let b = f.bytes(rec);
            let n = b.len().min(frame.dlc as usize);
            frame.data[..n].copy_from_slice(&b[..n]);
        }
        let dir = match g.dir {
            Some(f) if f.uint(rec) != 0 => Direction::Tx,
            _ => Direction::Rx,
        };
        let bus = g.bus_channel.map_or(1, |f| f.uint(rec));
        Ok((bus, dir, frame))
    }
}
