//! The one trial runner every path uses: `quadhil run` in one thread (`direct`), both sides of
//! the lockstep (`in-process`, iceoryx2, zenoh) and the benchmarks. A plant and a controller meet
//! only through the [`Plant`] and [`Controller`] traits and the plant's output record; what sits
//! behind them (the dynamics, the FMU, a transport to another process) is the caller's choice.

pub mod checkpoint;
pub mod error;
pub mod evaluate;
pub mod exit;
pub mod instrument;
pub mod plant;
pub mod report;
pub mod run;
pub mod session;
pub mod stop;
pub mod trace;

pub use error::FileError;
pub use exit::Exit;
pub use instrument::{Instrumented, Sample, SensorModel};
pub use plant::{DirectPlant, Plant};
pub use run::{run, Command, Controller, Learner, Observer, RunError, RunOutcome, Singularity, Timing, TrialStart};
pub use stop::{Stop, StopReason};
