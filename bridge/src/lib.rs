//! The HIL layer: the lockstep protocol and its two proxies, the transports (in-process,
//! zenoh, iceoryx2), the FMU host, the node programs and the launcher of the two node processes.

pub mod args;
pub mod fmu_host;
pub mod in_process;
pub mod lab;
pub mod lifeline;
pub mod lock;
pub mod lockstep;
pub mod log_sink;
pub mod node;
pub mod pacing;
pub mod protocol;
pub mod supervise;
pub mod telemetry;
pub mod text;
pub mod transport;
