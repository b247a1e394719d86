//! The sans-IO measurement core: timestamped frames and events in, run
//! results, campaign statistics and sequencer commands out. Nothing here
//! reads a clock, a socket or a file; time is the frames' timestamps. The
//! daemon, replay and the virtual rig all drive these same types, which is
//! why their results agree to the bit.

pub mod actuator;
pub mod analyse;
pub mod calibration;
pub mod campaign;
pub mod canopen;
pub mod dbc;
pub mod digest;
pub mod events;
pub mod foreign;
pub mod frame;
pub mod pipeline;
pub(crate) mod plan;
pub mod protocol;
pub mod samples;
pub(crate) mod segment;
pub mod sequencer;
pub mod session;
pub mod signals;
pub mod undecoded;
