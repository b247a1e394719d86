//! Why a virtual rig cannot be built: a DBC that lacks a signal, or a
//! model that cannot give the true efficiency.

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("virtual rig: the DBC lacks a signal the reference protocol needs: {0}")]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
    #[error("virtual rig: {0}")]
    Model(#[from] crate::model::ModelError),
}
