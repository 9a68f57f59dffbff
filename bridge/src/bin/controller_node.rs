//! `controller-node`: runs the learning controller in its own process, in lockstep with a plant node.

use clap::Parser;
use std::process::ExitCode;

#[derive(Parser)]
#[command(about = "Controller node: the fuzzy PID-ILC controller, in lockstep with a plant node")]
struct Args {
    #[command(flatten)]
    node: quadhil_bridge::node::ControllerNodeArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    quadhil_bridge::lifeline::with_signals(|stop| quadhil_bridge::node::controller_main(&args.node, stop))
}
