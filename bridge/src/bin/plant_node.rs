//! `plant-node`: hosts the plant FMU and serves the lockstep to one controller node.

use clap::Parser;
use std::process::ExitCode;

#[derive(Parser)]
#[command(about = "Plant node: hosts the FMU and steps it in lockstep with a controller node")]
struct Args {
    #[command(flatten)]
    node: quadhil_bridge::node::PlantNodeArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    quadhil_bridge::lifeline::with_signals(|stop| quadhil_bridge::node::plant_main(&args.node, stop))
}
