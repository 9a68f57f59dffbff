//! The HIL layer: an FMU host, the lockstep protocol and its two sides, the transports
//! (in-process, zenoh, iceoryx2), the plant's trace, and the launcher of the two node processes.

pub mod fmu_host;
pub mod launch;
pub mod lockstep;
pub mod log_sink;
pub mod node;
pub mod protocol;
pub mod trace;
pub mod transport;
