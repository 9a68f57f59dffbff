//! The plant as a ROS 2 simulator (docs/ROS2.md): a ROS 2 controller (rclpy, rclcpp, ...) flies
//! the quadhil plant in deterministic lockstep on simulated time, over DDS, with
//! ros2-client (RustDDS, pure Rust) inside the plant: no ROS installation on the plant's host.
//!
//! - [`msgs`]: the standard messages spoken, as serde structs (CDR on the wire);
//! - [`frames`]: the one conversion of the model's frames to REP 103 / REP 105;
//! - [`link`]: the lockstep as a `quadhil_sim::Controller`: measurement out, command in;
//! - [`flight`]: one flight of a scenario through it (`ros2-plant`, `quadhil run --controller ros2`).

pub mod flight;
pub mod frames;
pub mod link;
pub mod msgs;
