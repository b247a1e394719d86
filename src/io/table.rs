//! Decoded signals as a table file: CSV through the `csv` crate, Parquet
//! (ZSTD) through the `parquet` crate's column writers, chosen by the
//! extension. Long form has one row per (frame, signal); wide form one row
//! per frame and one column per signal (`Message.Signal`), empty where the
//! frame does not carry it.
//!
//! The table is written to a hidden temporary file beside OUT and renamed
//! over it only when complete, so a decode that fails leaves no half file.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use parquet::basic::{Compression, LogicalType, Repetition, Type as Physical, ZstdLevel};
use parquet::data_type::{ByteArray, ByteArrayType, DataType, DoubleType, Int64Type};
use parquet::errors::ParquetError;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::{SerializedFileWriter, SerializedRowGroupWriter};
use parquet::schema::types::{Type, TypePtr};

use crate::core::signals::{Cell, Column, SignalValue};

/// Rows buffered per Parquet row group. Long rows hold six strings, so this
/// bounds the buffer to some tens of MB.
const LONG_ROWS_PER_GROUP: usize = 1 << 17;
const WIDE_ROWS_PER_GROUP: usize = 1 << 15;
/// zstd's own default level: a good ratio at several hundred MB/s.
const ZSTD_LEVEL: i32 = 3;

/// How `chainrig decode` writes its table, chosen by OUT's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableFormat {
    /// `.csv`, through the `csv` crate.
    Csv,
    /// `.parquet`, through the `parquet` crate's column writers (ZSTD).
    Parquet,
}

impl TableFormat {
    /// The format OUT's extension names (case-insensitive).
    pub fn of(path: &Path) -> Result<TableFormat, TableError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("csv") => Ok(TableFormat::Csv),
            Some("parquet") => Ok(TableFormat::Parquet),
            _ => Err(TableError::Extension {
                path: path.to_owned(),
                ext: ext.map_or_else(|| "(none)".to_string(), |e| format!(".{e}")),
            }),
        }
    }
}

/// Why the table could not be written; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// OUT's extension is neither `.csv` nor `.parquet`.
    #[error(
        "{}: unknown table format {ext}; expected a .csv or a .parquet file name",
        path.display()
    )]
    Extension {
        /// OUT as given.
        path: PathBuf,
        /// The extension found, or `(none)`.
        ext: String,
    },
    /// Creating, writing or renaming the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// The CSV writer failed.
    #[error("{}: {source}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// The `csv` crate's error.
        source: csv::Error,
    },
    /// The Parquet writer failed.
    #[error("{}: writing Parquet: {source}", path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The `parquet` crate's error.
        source: ParquetError,
    },
}

/// What every row says about its frame.
#[derive(Clone, Copy, Debug)]
pub struct FrameMeta<'a> {
    /// Receive time, ns since the Unix epoch.
    pub time_ns: u64,
    /// The CAN interface (channel) the frame came on.
    pub channel: &'a str,
    /// `rx` or `tx`.
    pub dir: &'a str,
    /// The CAN id, without flag bits.
    pub can_id: u32,
    /// The message's name in the DBC.
    pub message: &'a str,
}

/// The fixed leading columns, in both forms.
pub const FRAME_COLUMNS: [&str; 5] = ["time_ns", "channel", "dir", "can_id", "message"];
/// Long form's columns after those (plus `label` with labels on).
pub const LONG_COLUMNS: [&str; 3] = ["signal", "value", "unit"];

/// A decoded value as CSV text: an integer in all its digits, a double as
/// [`format_value`] writes it, with a `.0` when it would otherwise read as
/// an integer (a reader then tells cantools' two kinds apart).
pub fn format_signal(v: SignalValue) -> String {
    match v {
        SignalValue::Int(i) => i.to_string(),
        SignalValue::Float(f) => {
            let mut t = format_value(f);
            if f.is_finite() && !t.contains(['.', 'e']) {
                t.push_str(".0");
            }
            t
        }
    }
}

/// A value as CSV text: the shortest text that reads back to the same f64,
/// in exponent form only when plain digits would be very long.
pub fn format_value(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && a.is_finite() && !(1e-5..1e16).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// `chainrig decode`'s table, long or wide, as CSV or Parquet: written to
/// `OUT.partial` and renamed at [`finish`](Self::finish), so a failed decode leaves no half file.
pub struct TableWriter {
    out: PathBuf,
    temp: TempFile,
    wide: bool,
    labels: bool,
    columns: Vec<Column>,
    rows: u64,
    sink: Serialiser,
}

enum Serialiser {
    Csv {
        w: csv::Writer<BufWriter<File>>,
        /// The wide row being filled, one field per column.
        row: Vec<String>,
    },
    Parquet {
        w: Option<SerializedFileWriter<BufWriter<File>>>,
        buf: ParquetBuf,
        strings: Strings,
    },
}

/// Each distinct name or label is one shared buffer: a `ByteArray` clone
/// is a reference count, not an allocation per row.
#[derive(Default)]
struct Strings(BTreeMap<String, ByteArray>);

impl Strings {
    fn get(&mut self, s: &str) -> ByteArray {
        if let Some(b) = self.0.get(s) {
            return b.clone();
        }
        let b = ByteArray::from(s);
        self.0.insert(s.to_string(), b.clone());
        b
    }
}

/// One row group's columns, in schema order.
#[derive(Default)]
struct ParquetBuf {
    rows: usize,
    time_ns: Vec<i64>,
    channel: Vec<ByteArray>,
    dir: Vec<ByteArray>,
    can_id: Vec<i64>,
    message: Vec<ByteArray>,
    // Long form.
    signal: Vec<ByteArray>,
    value: Vec<f64>,
    /// The exact integer, for integer signals (null for the others).
    value_int: Vec<i64>,
    value_int_def: Vec<i16>,
    unit: Vec<ByteArray>,
    label: Vec<ByteArray>,
    label_def: Vec<i16>,
    // Wide form: one per signal column.
    wide: Vec<WideColumn>,
}

enum WideColumn {
    Number {
        values: Vec<f64>,
        def: Vec<i16>,
    },
    Int {
        values: Vec<i64>,
        def: Vec<i16>,
    },
    Text {
        values: Vec<ByteArray>,
        def: Vec<i16>,
    },
}

impl TableWriter {
    /// Starts the table for these columns at OUT (through a temporary file).
    pub fn create(
        out: &Path,
        columns: &[Column],
        wide: bool,
        labels: bool,
    ) -> Result<TableWriter, TableError> {
        let format = TableFormat::of(out)?;
        let name = out
            .file_name()
            .map_or_else(|| "table".into(), |n| n.to_string_lossy().into_owned());
        let temp = out.with_file_name(format!(".{name}.partial"));
        let io = |source| TableError::Io {
            path: out.to_owned(),
            source,
        };
        // Like replay's --out directory, a missing folder is made.
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = BufWriter::with_capacity(1 << 20, File::create(&temp).map_err(io)?);
        // From here on, dropping the guard removes the temporary file.
        let guard = TempFile {
            path: temp,
            committed: false,
        };
        let pq = |source| TableError::Parquet {
            path: out.to_owned(),
            source,
        };
        let sink = match format {
            TableFormat::Csv => {
                let mut w = csv::Writer::from_writer(file);
                let mut head: Vec<String> = FRAME_COLUMNS.iter().map(|s| s.to_string()).collect();
                if wide {
                    head.extend(columns.iter().map(Column::qualified));
                } else {
                    head.extend(LONG_COLUMNS.iter().map(|s| s.to_string()));
                    if labels {
                        head.push("label".into());
                    }
                }
                w.write_record(&head).map_err(|source| TableError::Csv {
                    path: out.to_owned(),
                    source,
                })?;
                Serialiser::Csv {
                    w,
                    row: vec![String::new(); columns.len()],
                }
            }
            TableFormat::Parquet => {
                let props = WriterProperties::builder()
                    .set_compression(Compression::ZSTD(
                        ZstdLevel::try_new(ZSTD_LEVEL).expect("a valid zstd level"),
                    ))
                    .set_created_by(format!("chainrig {}", env!("CARGO_PKG_VERSION")))
                    .build();
                let schema = schema(columns, wide, labels).map_err(pq)?;
                let w = SerializedFileWriter::new(file, schema, Arc::new(props)).map_err(pq)?;
                let mut buf = ParquetBuf::default();
                if wide {
                    buf.wide = columns
                        .iter()
                        .map(|c| WideColumn::for_column(c, labels))
                        .collect();
                }
                Serialiser::Parquet {
                    w: Some(w),
                    buf,
                    strings: Strings::default(),
                }
            }
        };
        Ok(TableWriter {
            out: out.to_owned(),
            temp: guard,
            wide,
            labels,
            columns: columns.to_vec(),
            rows: 0,
            sink,
        })
    }

    fn pq_err(&self, source: ParquetError) -> TableError {
        TableError::Parquet {
            path: self.out.clone(),
            source,
        }
    }

    /// One frame's cells (from [`crate::core::signals::SignalDecoder`]);
    /// `label` gives a cell's label text.
    pub fn write_frame<'l>(
        &mut self,
        meta: &FrameMeta<'_>,
        cells: &[Cell],
        label: impl Fn(&Cell) -> Option<&'l str>,
    ) -> Result<(), TableError> {
        if cells.is_empty() {
            return Ok(());
        }
        let out = self.out.clone();
        let csv_err = |source| TableError::Csv {
            path: out.clone(),
            source,
        };
        let (wide, labels) = (self.wide, self.labels);
        match &mut self.sink {
            Serialiser::Csv { w, row } => {
                let time = meta.time_ns.to_string();
                let id = meta.can_id.to_string();
                if wide {
                    for c in cells {
                        row[c.column as usize] = match label(c).filter(|_| labels) {
                            Some(text) => text.to_string(),
                            None => format_signal(c.value),
                        };
                    }
                    let head = [&time, meta.channel, meta.dir, &id, meta.message];
                    w.write_record(
                        head.iter()
                            .map(|s| s.as_bytes())
                            .chain(row.iter().map(|s| s.as_bytes())),
                    )
                    .map_err(csv_err)?;
                    for c in cells {
                        row[c.column as usize].clear();
                    }
                    self.rows += 1;
                } else {
                    for c in cells {
                        let col = &self.columns[c.column as usize];
                        let value = format_signal(c.value);
                        let mut rec = vec![
                            time.as_str(),
                            meta.channel,
                            meta.dir,
                            &id,
                            meta.message,
                            &col.signal,
                            &value,
                            &col.unit,
                        ];
                        if labels {
                            rec.push(label(c).unwrap_or(""));
                        }
                        w.write_record(&rec).map_err(csv_err)?;
                        self.rows += 1;
                    }
                }
            }
            Serialiser::Parquet { buf, strings, .. } => {
                let channel = strings.get(meta.channel);
                let dir = strings.get(meta.dir);
                let message = strings.get(meta.message);
                let frame_cols = |buf: &mut ParquetBuf| {
                    buf.time_ns.push(meta.time_ns as i64);
                    buf.channel.push(channel.clone());
                    buf.dir.push(dir.clone());
                    buf.can_id.push(i64::from(meta.can_id));
                    buf.message.push(message.clone());
                    buf.rows += 1;
                };
                if wide {
                    frame_cols(buf);
                    let mut next = cells.iter().peekable();
                    for (i, col) in buf.wide.iter_mut().enumerate() {
                        let cell = next.next_if(|c| c.column as usize == i);
                        match (col, cell) {
                            (WideColumn::Number { values, def }, Some(c)) => {
                                values.push(c.value.as_f64());
                                def.push(1);
                            }
                            (WideColumn::Int { values, def }, Some(c)) => {
                                values.push(match c.value {
                                    SignalValue::Int(i) => {
                                        i64::try_from(i).expect("an integer column's range fits")
                                    }
                                    SignalValue::Float(f) => f as i64,
                                });
                                def.push(1);
                            }
                            (WideColumn::Text { values, def }, Some(c)) => {
                                values.push(match label(c) {
                                    Some(t) => strings.get(t),
                                    None => format_signal(c.value).as_str().into(),
                                });
                                def.push(1);
                            }
                            (
                                WideColumn::Number { def, .. }
                                | WideColumn::Int { def, .. }
                                | WideColumn::Text { def, .. },
                                None,
                            ) => def.push(0),
                        }
                    }
                    debug_assert!(next.next().is_none(), "cells come in column order");
                    self.rows += 1;
                } else {
                    for c in cells {
                        let col = &self.columns[c.column as usize];
                        frame_cols(buf);
                        buf.signal.push(strings.get(&col.signal));
                        buf.value.push(c.value.as_f64());
                        match c.value {
                            SignalValue::Int(i) if let Ok(i) = i64::try_from(i) => {
                                buf.value_int.push(i);
                                buf.value_int_def.push(1);
                            }
                            _ => buf.value_int_def.push(0),
                        }
                        buf.unit.push(strings.get(&col.unit));
                        if labels {
                            match label(c) {
                                Some(t) => {
                                    buf.label.push(strings.get(t));
                                    buf.label_def.push(1);
                                }
                                None => buf.label_def.push(0),
                            }
                        }
                        self.rows += 1;
                    }
                }
                let limit = if wide {
                    WIDE_ROWS_PER_GROUP
                } else {
                    LONG_ROWS_PER_GROUP
                };
                if buf.rows >= limit {
                    self.flush_row_group()?;
                }
            }
        }
        Ok(())
    }

    fn flush_row_group(&mut self) -> Result<(), TableError> {
        let Serialiser::Parquet {
            w: Some(w), buf, ..
        } = &mut self.sink
        else {
            return Ok(());
        };
        if buf.rows == 0 {
            return Ok(());
        }
        let path = self.out.clone();
        let pq = |source| TableError::Parquet {
            path: path.clone(),
            source,
        };
        let mut rg = w.next_row_group().map_err(pq)?;
        let wide = self.wide;
        let labels = self.labels;
        let mut write = || -> Result<(), ParquetError> {
            put::<Int64Type>(&mut rg, &buf.time_ns, None)?;
            put::<ByteArrayType>(&mut rg, &buf.channel, None)?;
            put::<ByteArrayType>(&mut rg, &buf.dir, None)?;
            put::<Int64Type>(&mut rg, &buf.can_id, None)?;
            put::<ByteArrayType>(&mut rg, &buf.message, None)?;
            if wide {
                for w in &buf.wide {
                    match w {
                        WideColumn::Number { values, def } => {
                            put::<DoubleType>(&mut rg, values, Some(def))?
                        }
                        WideColumn::Int { values, def } => {
                            put::<Int64Type>(&mut rg, values, Some(def))?
                        }
                        WideColumn::Text { values, def } => {
                            put::<ByteArrayType>(&mut rg, values, Some(def))?
                        }
                    }
                }
            } else {
                put::<ByteArrayType>(&mut rg, &buf.signal, None)?;
                put::<DoubleType>(&mut rg, &buf.value, None)?;
                put::<Int64Type>(&mut rg, &buf.value_int, Some(&buf.value_int_def))?;
                put::<ByteArrayType>(&mut rg, &buf.unit, None)?;
                if labels {
                    put::<ByteArrayType>(&mut rg, &buf.label, Some(&buf.label_def))?;
                }
            }
            Ok(())
        };
        write().map_err(pq)?;
        rg.close().map_err(pq)?;
        let mut wide = std::mem::take(&mut buf.wide);
        for w in &mut wide {
            w.clear();
        }
        *buf = ParquetBuf {
            wide,
            ..ParquetBuf::default()
        };
        Ok(())
    }

    /// Completes the file and renames it to OUT. Returns the rows written.
    pub fn finish(mut self) -> Result<u64, TableError> {
        let out = self.out.clone();
        let io = |source| TableError::Io {
            path: out.clone(),
            source,
        };
        self.flush_row_group()?;
        match &mut self.sink {
            Serialiser::Csv { w, .. } => {
                w.flush().map_err(io)?;
            }
            Serialiser::Parquet { w, .. } => {
                let w = w.take().expect("finish runs once");
                let mut file = w.into_inner().map_err(|e| self.pq_err(e))?;
                file.flush().map_err(io)?;
            }
        }
        std::fs::rename(&self.temp.path, &self.out).map_err(io)?;
        self.temp.committed = true;
        Ok(self.rows)
    }
}

/// The table being written; removed unless it was renamed to OUT.
struct TempFile {
    path: PathBuf,
    committed: bool,
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

impl WideColumn {
    /// The buffer for a signal's column: its labels as text when asked,
    /// exact integers where they fit, doubles otherwise.
    fn for_column(c: &Column, labels: bool) -> WideColumn {
        if labels && c.has_labels {
            WideColumn::Text {
                values: Vec::new(),
                def: Vec::new(),
            }
        } else if c.integer {
            WideColumn::Int {
                values: Vec::new(),
                def: Vec::new(),
            }
        } else {
            WideColumn::Number {
                values: Vec::new(),
                def: Vec::new(),
            }
        }
    }

    fn clear(&mut self) {
        match self {
            WideColumn::Number { values, def } => {
                values.clear();
                def.clear();
            }
            WideColumn::Int { values, def } => {
                values.clear();
                def.clear();
            }
            WideColumn::Text { values, def } => {
                values.clear();
                def.clear();
            }
        }
    }
}

fn schema(columns: &[Column], wide: bool, labels: bool) -> Result<TypePtr, ParquetError> {
    let prim = |name: &str, t: Physical, rep: Repetition, text: bool| {
        Type::primitive_type_builder(name, t)
            .with_repetition(rep)
            .with_logical_type(text.then_some(LogicalType::String))
            .build()
            .map(Arc::new)
    };
    const OPTIONAL: Repetition = Repetition::OPTIONAL;
    const REQUIRED: Repetition = Repetition::REQUIRED;
    let mut fields = vec![
        prim("time_ns", Physical::INT64, REQUIRED, false)?,
        prim("channel", Physical::BYTE_ARRAY, REQUIRED, true)?,
        prim("dir", Physical::BYTE_ARRAY, REQUIRED, true)?,
        prim("can_id", Physical::INT64, REQUIRED, false)?,
        prim("message", Physical::BYTE_ARRAY, REQUIRED, true)?,
    ];
    if wide {
        for c in columns {
            let text = labels && c.has_labels;
            let t = if text {
                Physical::BYTE_ARRAY
            } else if c.integer {
                Physical::INT64
            } else {
                Physical::DOUBLE
            };
            fields.push(prim(&c.qualified(), t, OPTIONAL, text)?);
        }
    } else {
        fields.push(prim("signal", Physical::BYTE_ARRAY, REQUIRED, true)?);
        fields.push(prim("value", Physical::DOUBLE, REQUIRED, false)?);
        fields.push(prim("value_int", Physical::INT64, OPTIONAL, false)?);
        fields.push(prim("unit", Physical::BYTE_ARRAY, REQUIRED, true)?);
        if labels {
            fields.push(prim("label", Physical::BYTE_ARRAY, OPTIONAL, true)?);
        }
    }
    Ok(Arc::new(
        Type::group_type_builder("chainrig_signals")
            .with_fields(fields)
            .build()?,
    ))
}

/// One column chunk of the row group, in schema order.
fn put<T: DataType>(
    rg: &mut SerializedRowGroupWriter<'_, BufWriter<File>>,
    values: &[T::T],
    def: Option<&[i16]>,
) -> Result<(), ParquetError> {
    let mut c = rg
        .next_column()?
        .expect("one buffer per schema column, in schema order");
    c.typed::<T>().write_batch(values, def, None)?;
    c.close()
}
