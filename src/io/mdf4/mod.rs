//! ASAM MDF 4 (`.mf4`), the file of CANape, CANalyzer, INCA, catman,
//! Dewesoft, DIAdem and asammdf: a recording's raw bus as ASAM CAN bus
//! logging (`CAN_DataFrame` with ID, IDE, DLC, data bytes, bus channel and
//! direction), its DBC signals as channel groups with units, conversions
//! and sources, its run events as MDF events and its JSON messages and
//! attachments embedded; and back from any tool's CAN bus-logging file
//! (sorted or unsorted, `##DT` or `##DZ`, one bus or several) to frames.
//!
//! The block layer is written here, one concern a file: `blocks` (the
//! bytes of each block, reading one back checked against the file),
//! `dz` (deflate and the transposition), `xml` (the comments' few
//! elements), `writer` (streaming: one data block per stream in memory),
//! `tree` (the block tree read back into the groups and fields of bus
//! logging), `stream` (a data group's blocks as one byte stream),
//! `reader` (records into frames, groups merged by time), `export` and
//! `import` (a recording to a file and back). The crates weighed,
//! `mdf4-rs` and `mf4-rs`, buffer a whole measurement or map the file, and
//! neither reads unsorted `##DZ` bus logging as a stream.

use thiserror::Error;

pub mod blocks;
pub mod dz;
pub mod export;
pub mod import;
pub mod reader;
pub mod stream;
pub mod tree;
pub mod writer;
pub mod xml;

pub use export::{ExportOptions, ExportSummary, export};
pub use import::{ImportSummary, import};
pub use reader::{FrameCounts, Mdf4Reader};
pub use writer::{Layout, Mdf4Writer, WriteOptions};

/// Why an MDF 4 file could not be read or written. Each names the file
/// and, for a bad block, the block and its byte offset.
#[derive(Debug, Error)]
pub enum Mdf4Error {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The IO error.
        #[source]
        source: std::io::Error,
    },
    /// A block that is not what MDF 4 or chainrig expects.
    #[error("{path}: {block} block at byte {offset}: {message}")]
    Block {
        /// The file.
        path: String,
        /// The block (`##CG`, …) or what was expected there.
        block: String,
        /// Its byte offset in the file.
        offset: u64,
        /// What is wrong.
        message: String,
    },
    /// The recording could not be read or written.
    #[error(transparent)]
    Record(Box<crate::io::mcap::RecordError>),
    /// The DBC for the signal groups could not be loaded.
    #[error(transparent)]
    Dbc(Box<crate::core::dbc::DbcLoadError>),
    /// The recording's attachments do not make a config.
    #[error(transparent)]
    Config(Box<crate::config::ConfigError>),
    /// A line of chainrig's messages attachment that does not parse.
    #[error("{path}: messages attachment line {line}: {message}")]
    Messages {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

// Boxed: the error travels through every record's read, and those three
// are large.
impl From<crate::io::mcap::RecordError> for Mdf4Error {
    fn from(e: crate::io::mcap::RecordError) -> Self {
        Mdf4Error::Record(Box::new(e))
    }
}

impl From<crate::core::dbc::DbcLoadError> for Mdf4Error {
    fn from(e: crate::core::dbc::DbcLoadError) -> Self {
        Mdf4Error::Dbc(Box::new(e))
    }
}

impl From<crate::config::ConfigError> for Mdf4Error {
    fn from(e: crate::config::ConfigError) -> Self {
        Mdf4Error::Config(Box::new(e))
    }
}

impl Mdf4Error {
    /// An IO error on `path`.
    pub fn io(path: &str, source: std::io::Error) -> Self {
        Mdf4Error::Io {
            path: path.to_string(),
            source,
        }
    }

    /// A bad block.
    pub fn block(path: &str, block: &str, offset: u64, message: String) -> Self {
        Mdf4Error::Block {
            path: path.to_string(),
            block: block.to_string(),
            offset,
            message,
        }
    }
}
