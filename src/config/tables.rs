//! CSV tables that users hand us (an efficiency map, bearing-loss points),
//! read through the `csv` crate the way people write them by hand: a
//! header line, `#` comment lines, blank lines, spaces around fields, a
//! UTF-8 BOM from a spreadsheet. Every row keeps its line number, so the
//! caller's errors can point at it.

/// A header and its rows, each with the 1-based line it starts on.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvTable {
    /// 1-based line of the header.
    pub header_line: usize,
    /// Column names, trimmed.
    pub header: Vec<String>,
    /// Data rows, each with the 1-based line it is on; fields trimmed, comments
    /// and blank lines left out.
    pub rows: Vec<(usize, Vec<String>)>,
}

impl CsvTable {
    /// Column index of `name` in the header.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|c| c == name)
    }
}

/// Where the text stopped being CSV.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct CsvTableError {
    /// 1-based line where reading stopped.
    pub line: usize,
    /// The `csv` crate's description of the problem.
    pub message: String,
}

/// Reads `text` as a table; `None` when it holds no header line at all.
pub fn read_csv_table(text: &str) -> Result<Option<CsvTable>, CsvTableError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    // A record's position is where the reader began looking for it, before
    // the empty and comment lines it skipped: step over those to the line
    // the record is really on.
    let bytes = text.as_bytes();
    let newlines: Vec<usize> = (0..bytes.len()).filter(|&i| bytes[i] == b'\n').collect();
    let line_at = |byte: u64| {
        let mut start = usize::try_from(byte).map_or(bytes.len(), |b| b.min(bytes.len()));
        while let Some(&b) = bytes.get(start) {
            start = match b {
                b'\n' | b'\r' => start + 1,
                b'#' => bytes[start..]
                    .iter()
                    .position(|&b| b == b'\n')
                    .map_or(bytes.len(), |nl| start + nl + 1),
                _ => break,
            };
        }
        1 + newlines.partition_point(|&nl| nl < start)
    };
    let mut records = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| CsvTableError {
            line: e.position().map_or(1, |p| line_at(p.byte())),
            message: e.to_string(),
        })?;
        // A line of spaces is blank too, not a row of one empty field.
        if record.iter().all(str::is_empty) {
            continue;
        }
        let line = record.position().map_or(1, |p| line_at(p.byte()));
        records.push((line, record.iter().map(str::to_owned).collect::<Vec<_>>()));
    }
    let mut records = records.into_iter();
    Ok(records.next().map(|(header_line, header)| CsvTable {
        header_line,
        header,
        rows: records.collect(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_keep_line_numbers_and_skip_what_people_leave_in() {
        let t = read_csv_table(
            "\u{feff}# exported 2026-03-04\n\n speed_rpm , drag_nm\r\n50,0.03\n   \n\"100\", 0.04 ,x\n",
        )
        .unwrap()
        .unwrap();
        assert_eq!(t.header_line, 3);
        assert_eq!(t.header, ["speed_rpm", "drag_nm"]);
        assert_eq!(t.column("drag_nm"), Some(1));
        assert_eq!(
            t.rows,
            vec![
                (4, vec!["50".to_string(), "0.03".to_string()]),
                (6, vec!["100".into(), "0.04".into(), "x".into()]),
            ]
        );
        assert_eq!(read_csv_table("# only a comment\n\n").unwrap(), None);
        assert_eq!(read_csv_table("").unwrap(), None);
    }
}
