//! The edges where bytes meet the core: MCAP recordings, `can_msgs/msg/Frame`
//! CDR, SocketCAN, can-utils candump logs, recovery of damaged files,
//! replay (a recording through the core) with what is built on it,
//! `decode` (any DBC's signals into CSV or Parquet tables), ASAM MDF 4
//! files in and out, and locking the
//! bus-timed processes' pages in RAM.

pub mod bus;
pub mod calibration;
pub mod can;
pub mod candump;
pub mod cdr;
pub mod config_files;
pub mod decode;
pub mod mcap;
pub mod mdf4;
pub mod memlock;
pub mod realtime;
pub mod recover;
pub mod replay;
pub mod table;
