//! Why a report could not be made or written.

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("report: no campaigns given, expected at least one results.json or recording")]
    NoInputs,
    #[error("report: plot {id}: {message}")]
    Plot { id: String, message: String },
    #[error("{file}: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
}
