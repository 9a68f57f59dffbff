//! `quadhil`: run scenario files end to end, check them, plot and compare runs.

mod error;
mod fleet;
mod lab;
mod orchestrate;
mod plots;
mod run;
mod rundir;
mod statistics;
mod sweep;
mod watch;

use clap::{Parser, Subcommand};
use error::CliError;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "quadhil", version, about = "Co-simulation and HIL bench for learning flight controllers")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scenario end to end: learning iterations, per-iteration metrics, traces and plots,
    /// all in a run directory. In-process by default; --transport iceoryx2|zenoh runs the plant
    /// FMU and the controller as two processes in lockstep.
    Run(run::RunArgs),
    /// Run a scenario once per point of a parameter sweep (--set plant.mass=0.8,1.0,1.2), on
    /// every core, with a table and a plot of the final error and the iterations to 1 mm
    Sweep(sweep::SweepArgs),
    /// Continue an interrupted or failed run after its last complete iteration: it ends with the
    /// same digest and tables as a run that was never stopped
    Resume(run::ResumeArgs),
    /// Validate scenario files without running them (exit 2 on the first bad one)
    Check {
        #[arg(required_unless_present = "fields")]
        files: Vec<PathBuf>,
        /// Print the table of every scenario field (type, unit, accepted range, meaning) as
        /// Markdown: docs/SCENARIOS.md is this
        #[arg(long, conflicts_with = "files")]
        fields: bool,
    },
    /// List the scenario files in a directory with their descriptions
    List {
        #[arg(default_value = "scenarios")]
        dir: PathBuf,
    },
    /// Regenerate a run directory's plots from its files, without simulating
    Plot { run: PathBuf },
    /// Overlay two runs (e.g. fuzzy vs fixed-gain PID-ILC) in the same plots
    Compare {
        run_a: PathBuf,
        run_b: PathBuf,
        /// Where the comparison plots go (default: RUN_A/compare)
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Watch a running session live: trial, step, current and max error, steps/s, late steps
    /// (from the plant's telemetry over zenoh)
    Watch(watch::WatchArgs),
    /// (internal) the plant node that `run --transport iceoryx2|zenoh` starts; also `plant-node`
    #[command(hide = true)]
    PlantNode(quadhil_bridge::node::PlantNodeArgs),
    /// (internal) the controller node that `run --transport iceoryx2|zenoh` starts
    #[command(hide = true)]
    ControllerNode(quadhil_bridge::node::ControllerNodeArgs),
    /// Make a throw-away CA, certificates, passwords and filled zenoh configs for a secure lab
    /// (deploy/*.json5: TLS, authentication, access control)
    LabCerts(lab::LabArgs),
    /// Package quadrotor.fmu (FMI 3.0 or 2.0) from the libquadrotor.so of this build, with
    /// libraries built on other machines merged in
    BuildFmu {
        #[command(flatten)]
        package: quadrotor::package::PackageArgs,
        #[arg(long, default_value = "target/fmu/quadrotor.fmu")]
        out: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Signals are taken before any thread starts: every command ends cleanly on them.
    quadhil_bridge::lifeline::with_signals(|stop| match cli.command {
        Cmd::Run(args) => run::run(&args, stop),
        Cmd::Sweep(args) => sweep::sweep(&args, stop),
        Cmd::Resume(args) => run::resume(&args, stop),
        Cmd::Check { fields: true, .. } => {
            print!("{}", quadhil_scenario::fields::markdown());
            ExitCode::SUCCESS
        }
        Cmd::Check { files, .. } => check(&files),
        Cmd::List { dir } => list(&dir),
        Cmd::Plot { run } => report(locked(&run, "quadhil plot").and_then(|_lock| {
            plots::plot_run(&run).map(|files| format!("wrote {} plots in {}", files.len(), run.join("plots").display())).map_err(CliError::Plot)
        })),
        Cmd::Compare { run_a, run_b, out } => {
            let out = out.unwrap_or_else(|| run_a.join("compare"));
            // The plots go into RUN_A unless told otherwise: it is written to, so it is locked.
            let lock = if out.starts_with(&run_a) { locked(&run_a, "quadhil compare").map(Some) } else { Ok(None) };
            report(lock.and_then(|_lock| {
                plots::compare(&run_a, &run_b, &out).map(|files| format!("wrote {} plots in {}", files.len(), out.display())).map_err(CliError::Plot)
            }))
        }
        Cmd::Watch(args) => watch::watch(&args, stop),
        Cmd::LabCerts(args) => lab::lab_certs(&args),
        Cmd::PlantNode(args) => quadhil_bridge::node::plant_main(&args, stop),
        Cmd::ControllerNode(args) => quadhil_bridge::node::controller_main(&args, stop),
        Cmd::BuildFmu { package, out } => report(
            quadrotor::package::library_next_to_exe()
                .and_then(|lib| quadrotor::package::write_fmu_with(&lib, &package, &out))
                .map(|()| format!("wrote {}", out.display()))
                .map_err(CliError::Other),
        ),
    })
}

/// The run directory `dir`, locked against runs and resumes while `what` writes in it.
fn locked(dir: &std::path::Path, what: &str) -> Result<quadhil_bridge::lock::RunLock, CliError> {
    if !dir.is_dir() {
        return Err(CliError::file(dir, "not a run directory (no such directory, so no iterations.csv)"));
    }
    Ok(quadhil_bridge::lock::RunLock::acquire(dir, what)?)
}

fn report(r: Result<String, CliError>) -> ExitCode {
    match r {
        Ok(msg) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Err(e) => error::report(&e),
    }
}

fn check(files: &[PathBuf]) -> ExitCode {
    for f in files {
        match quadhil_scenario::Setup::load(f, &Default::default()) {
            Ok(s) => println!("{}: ok ({}, {})", f.display(), s.scenario.name, orchestrate::count(s.scenario.learning.iterations as usize, "iteration")),
            Err(e) => return error::report(&e.into()),
        }
    }
    ExitCode::SUCCESS
}

fn list(dir: &std::path::Path) -> ExitCode {
    let mut entries: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(rd) => rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "toml")).collect(),
        Err(e) => return error::report(&CliError::Flag(format!("cannot read {}: {e}", dir.display()))),
    };
    entries.sort();
    for p in entries {
        match quadhil_scenario::Setup::load(&p, &Default::default()) {
            Ok(s) => println!("{:<40} {}", p.display(), s.scenario.description),
            Err(e) => println!("{:<40} INVALID: {e}", p.display()),
        }
    }
    ExitCode::SUCCESS
}
