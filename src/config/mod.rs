//! Configuration: the rig config (`rig-configs/<rig>.toml`), the chain and
//! model reading it states, the bearing-calibration file, and the loading
//! of all three from disk or from a recording's attachments. Every error
//! names the file, the key, the line where the parser knows it, and what
//! was expected; a typo gets the closest known name.

mod calibration;
mod canopen;
mod chain;
mod checks;
pub mod eds;
mod loaded;
mod parse;
mod rig;
pub(crate) mod suggest;
mod tables;

pub use calibration::{BearingCalibration, FORMAT as BEARINGS_FORMAT};
pub use canopen::{
    ActuatorProtocol, ActuatorsSection, CanopenNode, CanopenSection, Cia402Axis, Cia402Mode,
    SdoWrite,
};
pub use chain::{
    Beta, ChainGeometry, ContactFactor, LinkModel, ModelKind, ModelOptions, Preset, TensionFrom,
    ThetaFrom, UnknownPreset,
};
pub use loaded::{LoadedCalibration, LoadedConfig, REFERENCE_FILES, file_name};
pub use parse::{ConfigError, line_col, parse_toml};
pub use rig::{
    AccuracyOf, BearingsSection, CalibrationPlan, CanSection, Channel, DaemonSection, DataSheet,
    EventsMapping, Grouping, Limits, RigConfig, RigSection, Safety, SignalRoles, StatusBits,
    SteadyBands, TareConfig, TestPlan, TimeUnit, TorqueShaft, Transducers, ValidityLimits,
};
pub use tables::{CsvTable, CsvTableError, read_csv_table};
