//! The virtual rig: a seeded physical simulation of the stand that speaks
//! the reference protocol (`rig`), run as a recorder much faster than real
//! time (`simulate`), in real time on a CAN interface (`rigsim`), or inside
//! the daemon (`virtual_bus`). Its ground truth goes into recordings as
//! metadata; the measurement path never reads it.

pub mod canopen;
pub mod rig;
pub mod rigsim;
pub mod simulate;
pub mod virtual_bus;
