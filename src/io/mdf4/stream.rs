//! A data group's records as one byte stream over its data blocks: a
//! `##DT` read in pieces, a `##DZ` inflated (and untransposed) whole,
//! through `##DL` lists and `##HL` headers, so a record may straddle two
//! blocks. Memory is one piece or one inflated block, whatever the file.

use std::collections::BTreeSet;
use std::io::{Read, Seek};

use super::Mdf4Error;
use super::blocks::{self, BlockReader, id};

/// Bytes of a `##DT` read at a time.
const PIECE: u64 = 1 << 20;
/// Largest block inflated whole (a corrupt header must not size a buffer).
pub const MAX_INFLATED: u64 = 64 << 20;

#[derive(Clone, Copy, Debug)]
enum DataRef {
    /// A `##DT`'s data: offset and length.
    Dt { at: u64, data_at: u64, len: u64 },
    /// A `##DZ` block.
    Dz { at: u64 },
}

/// One data group's bytes in order.
pub struct DataStream {
    blocks: Vec<DataRef>,
    next_block: usize,
    /// The `##DT` being read in pieces: (block offset, next offset, end).
    dt: Option<(u64, u64, u64)>,
    buf: Vec<u8>,
    pos: usize,
    /// Bytes handed out so far (the stream offset, for errors).
    pub consumed: u64,
    /// The block the current bytes come from, for errors.
    pub block_at: u64,
}

impl DataStream {
    /// The stream behind a data group's data link (0: empty).
    pub fn open<R: Read + Seek>(br: &mut BlockReader<R>, link: u64) -> Result<Self, Mdf4Error> {
        let mut blocks = Vec::new();
        if link != 0 {
            let mut seen = BTreeSet::new();
            collect(br, link, &mut blocks, &mut seen, 0)?;
        }
        Ok(Self {
            blocks,
            next_block: 0,
            dt: None,
            buf: Vec::new(),
            pos: 0,
            consumed: 0,
            block_at: link,
        })
    }

    /// Loads the next piece; false at the stream's end.
    fn refill<R: Read + Seek>(&mut self, br: &mut BlockReader<R>) -> Result<bool, Mdf4Error> {
        loop {
            if let Some((at, next, end)) = self.dt {
                if next < end {
                    let n = (end - next).min(PIECE) as usize;
                    self.buf.resize(n, 0);
                    br.read_at(next, &mut self.buf)?;
                    self.pos = 0;
                    self.block_at = at;
                    self.dt = Some((at, next + n as u64, end));
                    return Ok(true);
                }
                self.dt = None;
            }
            let Some(&b) = self.blocks.get(self.next_block) else {
                return Ok(false);
            };
            self.next_block += 1;
            match b {
                DataRef::Dt { at, data_at, len } => self.dt = Some((at, data_at, data_at + len)),
                DataRef::Dz { at } => {
                    self.buf = inflate_block(br, at)?;
                    self.pos = 0;
                    self.block_at = at;
                    if !self.buf.is_empty() {
                        return Ok(true);
                    }
                }
            }
        }
    }

    /// Fills `out` from the stream; returns how many bytes it got, fewer
    /// than asked only at the stream's end.
    pub fn take<R: Read + Seek>(
        &mut self,
        br: &mut BlockReader<R>,
        out: &mut [u8],
    ) -> Result<usize, Mdf4Error> {
        let mut got = 0;
        while got < out.len() {
            if self.pos == self.buf.len() && !self.refill(br)? {
                break;
            }
            let n = (out.len() - got).min(self.buf.len() - self.pos);
            out[got..got + n].copy_from_slice(&self.buf[self.pos..self.pos + n]);
            self.pos += n;
            got += n;
        }
        self.consumed += got as u64;
        Ok(got)
    }

    /// Skips `n` bytes; returns how many it skipped.
    pub fn skip<R: Read + Seek>(
        &mut self,
        br: &mut BlockReader<R>,
        mut n: u64,
    ) -> Result<u64, Mdf4Error> {
        let want = n;
        while n > 0 {
            if self.pos == self.buf.len() && !self.refill(br)? {
                break;
            }
            let k = n.min((self.buf.len() - self.pos) as u64);
            self.pos += k as usize;
            n -= k;
        }
        self.consumed += want - n;
        Ok(want - n)
    }
}

fn collect<R: Read + Seek>(
    br: &mut BlockReader<R>,
    at: u64,
    out: &mut Vec<DataRef>,
    seen: &mut BTreeSet<u64>,
    depth: u32,
) -> Result<(), Mdf4Error> {
    if !seen.insert(at) || depth > 8 {
        return Err(Mdf4Error::block(
            &br.path,
            "data",
            at,
            "the data blocks' links come back to this block (a loop)".into(),
        ));
    }
    let h = br.head(
        at,
        &[id::DT, id::DZ, id::DL, id::HL],
        "data (##DT, ##DZ, ##DL or ##HL)",
    )?;
    match h.id {
        id::DT => out.push(DataRef::Dt {
            at,
            data_at: at + blocks::HEAD_LEN + 8 * h.links.len() as u64,
            len: h.length - blocks::HEAD_LEN - 8 * h.links.len() as u64,
        }),
        id::DZ => out.push(DataRef::Dz { at }),
        id::HL => {
            if h.link(0) != 0 {
                collect(br, h.link(0), out, seen, depth + 1)?;
            }
        }
        _ => {
            // ##DL: next list, then the data blocks, in order.
            let mut dl = h;
            loop {
                for &b in dl.links.iter().skip(1) {
                    if b != 0 {
                        collect(br, b, out, seen, depth + 1)?;
                    }
                }
                let next = dl.link(0);
                if next == 0 {
                    break;
                }
                if !seen.insert(next) {
                    return Err(Mdf4Error::block(
                        &br.path,
                        "##DL",
                        next,
                        "the list of data lists comes back to this block (a loop)".into(),
                    ));
                }
                dl = br.head(next, &[id::DL], "##DL")?;
            }
        }
    }
    Ok(())
}

/// A `##DZ` block's original bytes.
fn inflate_block<R: Read + Seek>(br: &mut BlockReader<R>, at: u64) -> Result<Vec<u8>, Mdf4Error> {
    let path = br.path.clone();
    let fail = |m: String| Mdf4Error::block(&path, "##DZ", at, m);
    let h = br.head(at, &[id::DZ], "##DZ")?;
    let data_at = at + blocks::HEAD_LEN + 8 * h.links.len() as u64;
    let room = h.length - blocks::HEAD_LEN - 8 * h.links.len() as u64;
    if room < 24 {
        return Err(fail(format!(
            "{room} bytes after the header; a DZ block has 24 bytes of fields"
        )));
    }
    let mut f = [0u8; 24];
    br.read_at(data_at, &mut f)?;
    let org = &f[..2];
    let zip_type = f[2];
    let param = u32::from_le_bytes(f[4..8].try_into().expect("4 bytes"));
    let org_len = u64::from_le_bytes(f[8..16].try_into().expect("8 bytes"));
    let z_len = u64::from_le_bytes(f[16..24].try_into().expect("8 bytes"));
    if org != b"DT" {
        return Err(fail(format!(
            "compresses a {:?} block; chainrig reads compressed DT blocks in data lists",
            String::from_utf8_lossy(org)
        )));
    }
    if z_len > room - 24 {
        return Err(fail(format!(
            "declares {z_len} compressed bytes in a block with room for {}",
            room - 24
        )));
    }
    if org_len > MAX_INFLATED {
        return Err(fail(format!(
            "declares {org_len} bytes uncompressed, over chainrig's limit of {MAX_INFLATED}"
        )));
    }
    let mut z = vec![0u8; z_len as usize];
    br.read_at(data_at + 24, &mut z)?;
    let raw = super::dz::inflate(&z, org_len as usize).map_err(fail)?;
    match zip_type {
        blocks::ZIP_DEFLATE => Ok(raw),
        blocks::ZIP_TRANSPOSE_DEFLATE => Ok(super::dz::untranspose(&raw, param as usize)),
        other => Err(fail(format!(
            "zip type {other}; expected 0 (deflate) or 1 (transposition + deflate)"
        ))),
    }
}
