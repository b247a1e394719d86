//! MDF 4.1 blocks as bytes: the common header (`##XX`, length, links),
//! each block kind's fixed fields at their offsets, and reading a block
//! back with its length and links checked against the file. Only the
//! fields chainrig writes or reads are named; the layout is ASAM MDF 4.1's.

use std::io::{Read, Seek, SeekFrom};

use super::Mdf4Error;

/// Size of the identification block at the start of every file.
pub const ID_BLOCK_LEN: u64 = 64;
/// Offset of the header block (`##HD`), right after the identification.
pub const HD_OFFSET: u64 = ID_BLOCK_LEN;
/// Block header: id (4), reserved (4), length (8), link count (8).
pub const HEAD_LEN: u64 = 24;
/// The version chainrig writes (`4.10`).
pub const VERSION: u16 = 410;
/// Largest metadata block read whole (a TX, MD, CN, …): a corrupt length
/// must not dictate an allocation.
pub const MAX_META_BLOCK: u64 = 16 << 20;

/// Block ids.
pub mod id {
    /// Header.
    pub const HD: [u8; 4] = *b"##HD";
    /// File history.
    pub const FH: [u8; 4] = *b"##FH";
    /// Data group.
    pub const DG: [u8; 4] = *b"##DG";
    /// Channel group.
    pub const CG: [u8; 4] = *b"##CG";
    /// Channel.
    pub const CN: [u8; 4] = *b"##CN";
    /// Conversion.
    pub const CC: [u8; 4] = *b"##CC";
    /// Text.
    pub const TX: [u8; 4] = *b"##TX";
    /// XML metadata.
    pub const MD: [u8; 4] = *b"##MD";
    /// Source information.
    pub const SI: [u8; 4] = *b"##SI";
    /// Data.
    pub const DT: [u8; 4] = *b"##DT";
    /// Compressed data.
    pub const DZ: [u8; 4] = *b"##DZ";
    /// Data list.
    pub const DL: [u8; 4] = *b"##DL";
    /// Header list (of compressed data lists).
    pub const HL: [u8; 4] = *b"##HL";
    /// Attachment.
    pub const AT: [u8; 4] = *b"##AT";
    /// Event.
    pub const EV: [u8; 4] = *b"##EV";
    /// Signal data (variable-length values).
    pub const SD: [u8; 4] = *b"##SD";
}

/// `cn_type`: a channel holding values.
pub const CN_TYPE_VALUE: u8 = 0;
/// `cn_type`: variable-length signal data (an offset into an SD block).
pub const CN_TYPE_VLSD: u8 = 1;
/// `cn_type`: the master (time) channel.
pub const CN_TYPE_MASTER: u8 = 2;
/// `cn_type`: a virtual master (the record index).
pub const CN_TYPE_VIRTUAL_MASTER: u8 = 3;
/// `cn_sync_type`: time.
pub const SYNC_TIME: u8 = 1;
/// `cn_data_type` values.
pub mod dt {
    /// Unsigned integer, little endian.
    pub const UINT_LE: u8 = 0;
    /// Unsigned integer, big endian.
    pub const UINT_BE: u8 = 1;
    /// Signed integer, little endian.
    pub const INT_LE: u8 = 2;
    /// Signed integer, big endian.
    pub const INT_BE: u8 = 3;
    /// IEEE float, little endian.
    pub const FLOAT_LE: u8 = 4;
    /// IEEE float, big endian.
    pub const FLOAT_BE: u8 = 5;
    /// Byte array.
    pub const BYTES: u8 = 10;
}
/// `cn_flags`: the invalidation bit is valid.
pub const CN_FLAG_INVAL_VALID: u32 = 1 << 1;
/// `cn_flags`: a bus event channel.
pub const CN_FLAG_BUS_EVENT: u32 = 1 << 10;
/// `cg_flags`: a VLSD channel group.
pub const CG_FLAG_VLSD: u16 = 1;
/// `cg_flags`: bus event and plain bus event.
pub const CG_FLAGS_BUS_EVENT: u16 = (1 << 1) | (1 << 2);
/// `si_type`: a bus.
pub const SI_TYPE_BUS: u8 = 2;
/// `si_type`: a tool.
pub const SI_TYPE_TOOL: u8 = 4;
/// `si_bus_type`: CAN.
pub const SI_BUS_CAN: u8 = 2;
/// `cc_type`: identity.
pub const CC_IDENTITY: u8 = 0;
/// `cc_type`: linear (`phys = val[1] * raw + val[0]`).
pub const CC_LINEAR: u8 = 1;
/// `cc_type`: value to text.
pub const CC_VALUE_TO_TEXT: u8 = 7;
/// `dz_zip_type`: deflate.
pub const ZIP_DEFLATE: u8 = 0;
/// `dz_zip_type`: transposition, then deflate.
pub const ZIP_TRANSPOSE_DEFLATE: u8 = 1;

/// One block as bytes: header, links and data, padded to 8 bytes (the
/// padding counted in the length, as readers expect blocks 8-aligned).
pub fn encode(id: [u8; 4], links: &[u64], data: &[u8]) -> Vec<u8> {
    let unpadded = HEAD_LEN as usize + 8 * links.len() + data.len();
    let len = unpadded.next_multiple_of(8);
    let mut b = Vec::with_capacity(len);
    b.extend_from_slice(&id);
    b.extend_from_slice(&[0; 4]);
    b.extend_from_slice(&(len as u64).to_le_bytes());
    b.extend_from_slice(&(links.len() as u64).to_le_bytes());
    for l in links {
        b.extend_from_slice(&l.to_le_bytes());
    }
    b.extend_from_slice(data);
    b.resize(len, 0);
    b
}

/// A data block (`##DT`, `##DZ`) as bytes: its length exact, so readers
/// see no padding as data, and zeros after it up to the next 8 bytes.
pub fn encode_data(id: [u8; 4], data: &[u8]) -> Vec<u8> {
    let len = HEAD_LEN as usize + data.len();
    let mut b = Vec::with_capacity(len.next_multiple_of(8));
    b.extend_from_slice(&id);
    b.extend_from_slice(&[0; 4]);
    b.extend_from_slice(&(len as u64).to_le_bytes());
    b.extend_from_slice(&0u64.to_le_bytes());
    b.extend_from_slice(data);
    b.resize(len.next_multiple_of(8), 0);
    b
}

/// A `##TX` (text) or `##MD` (XML) block: UTF-8, NUL-terminated.
pub fn text(id: [u8; 4], s: &str) -> Vec<u8> {
    let mut d = Vec::with_capacity(s.len() + 1);
    d.extend_from_slice(s.as_bytes());
    d.push(0);
    encode(id, &[], &d)
}

/// The identification block; `finished` false marks the file as still
/// being written (`UnFinMF `), which readers report rather than trust.
pub fn identification(finished: bool) -> [u8; 64] {
    let mut b = [0u8; 64];
    b[..8].copy_from_slice(if finished { b"MDF     " } else { b"UnFinMF " });
    b[8..16].copy_from_slice(b"4.10    ");
    b[16..24].copy_from_slice(b"chainrig");
    b[28..30].copy_from_slice(&VERSION.to_le_bytes());
    if !finished {
        // id_unfin_flags: bit 0, the cycle counters of the CG blocks are not updated.
        b[60..62].copy_from_slice(&1u16.to_le_bytes());
    }
    b
}

/// Little-endian field writer for a block's data section.
#[derive(Default)]
pub struct Fields(pub Vec<u8>);

impl Fields {
    /// An unsigned byte.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    /// A 16-bit field.
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A 32-bit field.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A 64-bit field.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A double.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// `n` zero bytes.
    pub fn zeros(&mut self, n: usize) -> &mut Self {
        self.0.resize(self.0.len() + n, 0);
        self
    }
}

/// A block read back: its id, where it starts, its links and its data.
#[derive(Debug)]
pub struct Block {
    /// The block's id (`##CG`, …).
    pub id: [u8; 4],
    /// Its offset in the file.
    pub at: u64,
    /// Its length as its header gives it.
    pub length: u64,
    /// Its links, in order.
    pub links: Vec<u64>,
    /// Its data section (empty when read with [`BlockReader::head`]).
    pub data: Vec<u8>,
}

impl Block {
    /// The block's id as text, for messages.
    pub fn name(&self) -> String {
        String::from_utf8_lossy(&self.id).into_owned()
    }
    /// Link `i`, 0 (nil) if the block has fewer.
    pub fn link(&self, i: usize) -> u64 {
        self.links.get(i).copied().unwrap_or(0)
    }
    fn need(&self, end: usize, path: &str) -> Result<(), Mdf4Error> {
        if self.data.len() < end {
            return Err(Mdf4Error::block(
                path,
                &self.name(),
                self.at,
                format!(
                    "data section is {} bytes; expected at least {end}",
                    self.data.len()
                ),
            ));
        }
        Ok(())
    }
    /// A byte of the data section.
    pub fn u8(&self, at: usize, path: &str) -> Result<u8, Mdf4Error> {
        self.need(at + 1, path)?;
        Ok(self.data[at])
    }
    /// A 16-bit field of the data section.
    pub fn u16(&self, at: usize, path: &str) -> Result<u16, Mdf4Error> {
        self.need(at + 2, path)?;
        Ok(u16::from_le_bytes([self.data[at], self.data[at + 1]]))
    }
    /// A 32-bit field of the data section.
    pub fn u32(&self, at: usize, path: &str) -> Result<u32, Mdf4Error> {
        self.need(at + 4, path)?;
        Ok(u32::from_le_bytes(
            self.data[at..at + 4].try_into().expect("4 bytes"),
        ))
    }
    /// A 64-bit field of the data section.
    pub fn u64(&self, at: usize, path: &str) -> Result<u64, Mdf4Error> {
        self.need(at + 8, path)?;
        Ok(u64::from_le_bytes(
            self.data[at..at + 8].try_into().expect("8 bytes"),
        ))
    }
    /// A double of the data section.
    pub fn f64(&self, at: usize, path: &str) -> Result<f64, Mdf4Error> {
        Ok(f64::from_bits(self.u64(at, path)?))
    }
}

/// Reads blocks from a seekable file, checking each against the file's
/// length before believing its header.
pub struct BlockReader<R> {
    /// The source.
    pub src: R,
    /// The file's name, for errors.
    pub path: String,
    /// The file's length.
    pub file_len: u64,
}

impl<R: Read + Seek> BlockReader<R> {
    /// A reader over `src`, named `path` in errors.
    pub fn new(mut src: R, path: &str) -> Result<Self, Mdf4Error> {
        let file_len = src
            .seek(SeekFrom::End(0))
            .map_err(|e| Mdf4Error::io(path, e))?;
        Ok(Self {
            src,
            path: path.to_string(),
            file_len,
        })
    }

    /// Reads `buf.len()` bytes at `at`.
    pub fn read_at(&mut self, at: u64, buf: &mut [u8]) -> Result<(), Mdf4Error> {
        self.src
            .seek(SeekFrom::Start(at))
            .and_then(|_| self.src.read_exact(buf))
            .map_err(|e| Mdf4Error::io(&self.path, e))
    }

    /// The id of the block at `at`, whatever it is.
    pub fn id_at(&mut self, at: u64, what: &str) -> Result<[u8; 4], Mdf4Error> {
        if at < ID_BLOCK_LEN || at.checked_add(HEAD_LEN).is_none_or(|e| e > self.file_len) {
            return Err(Mdf4Error::block(
                &self.path,
                what,
                at,
                format!(
                    "link points outside the file's blocks ({} bytes)",
                    self.file_len
                ),
            ));
        }
        let mut b = [0u8; 4];
        self.read_at(at, &mut b)?;
        Ok(b)
    }

    /// The header and links of the block at `at`, which must be one of
    /// `want` (named `what` in errors); its data is not read.
    pub fn head(&mut self, at: u64, want: &[[u8; 4]], what: &str) -> Result<Block, Mdf4Error> {
        let path = self.path.clone();
        let fail = |id: &str, message: String| Mdf4Error::block(&path, id, at, message);
        if at < ID_BLOCK_LEN {
            return Err(fail(
                what,
                "link points into the identification block".into(),
            ));
        }
        if at.checked_add(HEAD_LEN).is_none_or(|e| e > self.file_len) {
            return Err(fail(
                what,
                format!(
                    "the block's header would end past the file's end ({} bytes); the file is cut \
                     short or the link is corrupt",
                    self.file_len
                ),
            ));
        }
        let mut h = [0u8; HEAD_LEN as usize];
        self.read_at(at, &mut h)?;
        let bid: [u8; 4] = h[..4].try_into().expect("4 bytes");
        let name = String::from_utf8_lossy(&bid).into_owned();
        if !want.contains(&bid) {
            let wanted: Vec<String> = want
                .iter()
                .map(|w| String::from_utf8_lossy(w).into_owned())
                .collect();
            return Err(fail(
                what,
                format!(
                    "found {:?} where a {} block was expected",
                    name.escape_default().to_string(),
                    wanted.join(" or ")
                ),
            ));
        }
        let length = u64::from_le_bytes(h[8..16].try_into().expect("8 bytes"));
        let link_count = u64::from_le_bytes(h[16..24].try_into().expect("8 bytes"));
        let links_end = link_count
            .checked_mul(8)
            .and_then(|l| l.checked_add(HEAD_LEN));
        if links_end.is_none_or(|e| e > length) {
            return Err(fail(
                &name,
                format!("{link_count} links do not fit in a block of {length} bytes"),
            ));
        }
        if at.checked_add(length).is_none_or(|e| e > self.file_len) {
            return Err(fail(
                &name,
                format!(
                    "the block is {length} bytes long and would end past the file's end ({} \
                     bytes); the file is cut short or the block is corrupt",
                    self.file_len
                ),
            ));
        }
        let mut raw = vec![0u8; 8 * link_count as usize];
        self.read_at(at + HEAD_LEN, &mut raw)?;
        let links = raw
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        Ok(Block {
            id: bid,
            at,
            length,
            links,
            data: Vec::new(),
        })
    }

    /// The whole block at `at` (links and data), refused above
    /// [`MAX_META_BLOCK`].
    pub fn block(&mut self, at: u64, want: &[[u8; 4]], what: &str) -> Result<Block, Mdf4Error> {
        let mut b = self.head(at, want, what)?;
        if b.length > MAX_META_BLOCK {
            return Err(Mdf4Error::block(
                &self.path,
                &b.name(),
                at,
                format!(
                    "block is {} bytes; chainrig reads such blocks whole only up to {MAX_META_BLOCK}",
                    b.length
                ),
            ));
        }
        let start = HEAD_LEN + 8 * b.links.len() as u64;
        let mut data = vec![0u8; (b.length - start) as usize];
        self.read_at(at + start, &mut data)?;
        b.data = data;
        Ok(b)
    }

    /// The text of a `##TX` or `##MD` block, `""` for a nil link.
    pub fn text(&mut self, at: u64, what: &str) -> Result<String, Mdf4Error> {
        if at == 0 {
            return Ok(String::new());
        }
        let b = self.block(at, &[id::TX, id::MD], what)?;
        let end = b.data.iter().position(|&c| c == 0).unwrap_or(b.data.len());
        Ok(String::from_utf8_lossy(&b.data[..end]).into_owned())
    }
}
