//! `##DZ` payloads: deflate (zlib stream) with or without the byte
//! transposition MDF 4.1 defines for fixed-size records (column `c` of
//! every record together, so that slowly changing bytes compress well).

/// zlib level for exports: fast, with most of the ratio of the default.
const LEVEL: u8 = 3;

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
    fn compress_inflate_round_trip_and_size_check() {
        let data: Vec<u8> = (0..10_000u32).flat_map(|i| i.to_le_bytes()).collect();
        let z = compress(&data, Some(4));
        assert_eq!(untranspose(&inflate(&z, data.len()).unwrap(), 4), data);
        assert!(inflate(&z, data.len() - 1).is_err());
        assert!(inflate(&z[..z.len() / 2], data.len()).is_err());
    }
}
