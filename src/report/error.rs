//! Why a report could not be made or written.

/// Why a report could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// No campaign was given.
    #[error("report: no campaigns given, expected at least one results.json or recording")]
    NoInputs,
    /// A plot could not be drawn.
    #[error("report: plot {id}: {message}")]
    Plot {
        /// The plot's id.
        id: String,
        /// What went wrong.
        message: String,
    },
    /// A report file could not be written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The IO error.
        #[source]
        source: std::io::Error,
    },
}
