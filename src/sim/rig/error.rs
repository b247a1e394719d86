//! Why a virtual rig cannot be built: a DBC that lacks a signal, or a
//! model that cannot give the true efficiency.

/// Why a virtual rig cannot be built or stepped.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The DBC lacks a reference-protocol signal.
    #[error("virtual rig: the DBC lacks a signal the reference protocol needs: {0}")]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    /// The Zhang–Tak model cannot give the true efficiency at a condition.
    #[error("virtual rig: {0}")]
    Model(#[from] crate::model::ModelError),
}
