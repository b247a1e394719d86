//! Deflate as MDF 4 uses it (zlib streams): `##DZ` payloads with or
//! without the byte transposition MDF 4.1 defines for fixed-size records
//! (column `c` of every record together, so that slowly changing bytes
//! compress well), and compressed attachments written and read as streams.

use std::io::{Read, Write};

use miniz_oxide::deflate::core::{CompressorOxide, create_comp_flags_from_zip_params};
use miniz_oxide::inflate::stream::InflateState;
use miniz_oxide::{DataFormat, MZError, MZFlush, MZStatus};

/// zlib level for exports: fast, with most of the ratio of the default.
const LEVEL: u8 = 1;

/// Transposes `data` as `zip_parameter`-byte rows; the bytes past the
/// last whole row stay where they are.
pub fn transpose(data: &[u8], row: usize) -> Vec<u8> {
    let mut out = vec![0u8; data.len()];
    if row == 0 {
        out.copy_from_slice(data);
        return out;
    }
    let rows = data.len() / row;
    for r in 0..rows {
        let rec = &data[r * row..(r + 1) * row];
        for (c, &b) in rec.iter().enumerate() {
            out[c * rows + r] = b;
        }
    }
    out[rows * row..].copy_from_slice(&data[rows * row..]);
    out
}

/// Undoes [`transpose`].
pub fn untranspose(data: &[u8], row: usize) -> Vec<u8> {
    let mut out = vec![0u8; data.len()];
    if row == 0 || row > data.len() {
        out.copy_from_slice(data);
        return out;
    }
    let rows = data.len() / row;
    for c in 0..row {
        let col = &data[c * rows..(c + 1) * rows];
        for (r, &b) in col.iter().enumerate() {
            out[r * row + c] = b;
        }
    }
    out[rows * row..].copy_from_slice(&data[rows * row..]);
    out
}

/// Compresses a data block: transposed first when `row` is given.
pub fn compress(data: &[u8], row: Option<usize>) -> Vec<u8> {
    match row {
        Some(r) => miniz_oxide::deflate::compress_to_vec_zlib(&transpose(data, r), LEVEL),
        None => miniz_oxide::deflate::compress_to_vec_zlib(data, LEVEL),
    }
}

/// Inflates a zlib stream that must give exactly `expected` bytes.
pub fn inflate(data: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    let out = miniz_oxide::inflate::decompress_to_vec_zlib_with_limit(data, expected)
        .map_err(|e| format!("deflate stream does not inflate: {:?}", e.status))?;
    if out.len() != expected {
        return Err(format!(
            "inflates to {} bytes; the block declares {expected}",
            out.len()
        ));
    }
    Ok(out)
}

const STREAM_BUF: usize = 64 << 10;

/// A zlib stream written through to `inner` as it is compressed.
pub struct DeflateWriter<W: Write> {
    inner: W,
    c: Box<CompressorOxide>,
    out: Vec<u8>,
    /// Bytes taken in.
    pub raw_len: u64,
}

impl<W: Write> DeflateWriter<W> {
    /// A stream into `inner`.
    pub fn new(inner: W) -> Self {
        Self {
            inner,
            c: Box::new(CompressorOxide::new(create_comp_flags_from_zip_params(
                i32::from(LEVEL),
                15,
                0,
            ))),
            out: vec![0; STREAM_BUF],
            raw_len: 0,
        }
    }

    fn step(&mut self, input: &[u8], flush: MZFlush) -> std::io::Result<(usize, bool)> {
        let r = miniz_oxide::deflate::stream::deflate(&mut self.c, input, &mut self.out, flush);
        self.inner.write_all(&self.out[..r.bytes_written])?;
        match r.status {
            Ok(MZStatus::StreamEnd) => Ok((r.bytes_consumed, true)),
            Ok(_) | Err(MZError::Buf) => Ok((r.bytes_consumed, false)),
            Err(e) => Err(std::io::Error::other(format!("deflate: {e:?}"))),
        }
    }

    /// Ends the stream and hands back the output.
    pub fn finish(mut self) -> std::io::Result<W> {
        while !self.step(&[], MZFlush::Finish)?.1 {}
        self.inner.flush()?;
        Ok(self.inner)
    }
}

impl<W: Write> Write for DeflateWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut done = 0;
        while done < buf.len() {
            done += self.step(&buf[done..], MZFlush::None)?.0;
        }
        self.raw_len += buf.len() as u64;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// A zlib stream read from `inner`, inflated as it is read.
pub struct InflateReader<R: Read> {
    inner: R,
    state: Box<InflateState>,
    input: Vec<u8>,
    start: usize,
    end: usize,
    done: bool,
}

impl<R: Read> InflateReader<R> {
    /// A stream from `inner`.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            state: InflateState::new_boxed(DataFormat::Zlib),
            input: vec![0; STREAM_BUF],
            start: 0,
            end: 0,
            done: false,
        }
    }
}

impl<R: Read> Read for InflateReader<R> {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        while !self.done && !out.is_empty() {
            if self.start == self.end {
                self.start = 0;
                self.end = self.inner.read(&mut self.input)?;
            }
            let eof = self.end == 0;
            let r = miniz_oxide::inflate::stream::inflate(
                &mut self.state,
                &self.input[self.start..self.end],
                out,
                MZFlush::None,
            );
            self.start += r.bytes_consumed;
            match r.status {
                Ok(MZStatus::StreamEnd) => self.done = true,
                Ok(_) | Err(MZError::Buf) if r.bytes_written == 0 && eof => {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "the deflate stream ends early",
                    ));
                }
                Ok(_) | Err(MZError::Buf) => {}
                Err(e) => {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        format!("the deflate stream does not inflate: {e:?}"),
                    ));
                }
            }
            if r.bytes_written > 0 {
                return Ok(r.bytes_written);
            }
        }
        Ok(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transposition_is_undone_with_a_ragged_tail() {
        let data: Vec<u8> = (0..103u8).collect();
        for row in [1, 7, 24, 200] {
            let t = transpose(&data, row);
            assert_eq!(untranspose(&t, row), data);
        }
        // Two 3-byte rows: columns together, the tail in place.
        assert_eq!(transpose(&[1, 2, 3, 4, 5, 6, 7], 3), [1, 4, 2, 5, 3, 6, 7]);
    }

    #[test]
    fn streams_round_trip_in_small_writes_and_reads() {
        let data: Vec<u8> = (0..300_000u32)
            .flat_map(|i| (i / 7).to_le_bytes())
            .collect();
        let mut w = DeflateWriter::new(Vec::new());
        for c in data.chunks(1000) {
            w.write_all(c).unwrap();
        }
        assert_eq!(w.raw_len, data.len() as u64);
        let z = w.finish().unwrap();
        assert!(z.len() < data.len() / 10);
        // The whole-block inflate reads what the stream wrote.
        assert_eq!(inflate(&z, data.len()).unwrap(), data);
        let mut back = Vec::new();
        let mut r = InflateReader::new(&z[..]);
        let mut buf = [0u8; 777];
        loop {
            let n = r.read(&mut buf).unwrap();
            if n == 0 {
                break;
            }
            back.extend_from_slice(&buf[..n]);
        }
        assert_eq!(back, data);
        let mut cut = Vec::new();
        let e = InflateReader::new(&z[..z.len() / 2])
            .read_to_end(&mut cut)
            .unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::UnexpectedEof);
    }

    #[test]
    fn compress_inflate_round_trip_and_size_check() {
        let data: Vec<u8> = (0..10_000u32).flat_map(|i| i.to_le_bytes()).collect();
        let z = compress(&data, Some(4));
        assert_eq!(untranspose(&inflate(&z, data.len()).unwrap(), 4), data);
        assert!(inflate(&z, data.len() - 1).is_err());
        assert!(inflate(&z[..z.len() / 2], data.len()).is_err());
    }
}
