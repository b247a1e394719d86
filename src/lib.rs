//! chainrig: data acquisition and comparison for a roller-chain efficiency
//! test stand. See ARCHITECTURE.md for the map.

pub mod analyse;
pub mod bearing;
pub mod campaign;
pub mod cdr;
pub mod compare;
pub mod config;
pub mod dbc;
pub mod decode;
pub mod events;
pub mod filter;
pub mod fit;
pub mod frame;
pub mod grid;
pub mod inputs;
pub mod model;
pub mod pipeline;
pub mod record;
pub mod replay;
pub mod report;
pub mod results;
pub mod segment;
pub mod session;
pub mod sim;
pub mod simulate;
pub mod units;
