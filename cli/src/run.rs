//! `quadhil run` and `quadhil resume`: their flags, checked, turned into planned runs for the
//! orchestration (`crate::orchestrate`), which does the rest.

use crate::error::CliError;
use crate::orchestrate::batch::{self, Batch, Engine, EngineArgs, Kind};
use crate::orchestrate::{self, own_session, Planned, Show, Work};
use crate::rundir::{RecordKind, RunRecord};
use quadhil_bridge::args::{ControllerKind, TransportArgs};
use quadhil_bridge::pacing::PacingArgs;
use quadhil_scenario::{Setup, TransportKind};
use quadhil_sim::Stop;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct RunArgs {
    /// Scenario file (TOML); several run at once (one run directory each in --out, and a table)
    #[arg(required = true, num_args = 1..)]
    pub files: Vec<PathBuf>,
    /// Run directory (default: <output.dir>/<name>-<UTC timestamp>); with several files, the
    /// directory that holds their runs and the table
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// With several files: runs at once (default: one per core for direct runs, else 1)
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub jobs: Option<u32>,
    /// Keep each run to one core: no writer thread for its trace digest without trace files,
    /// no second thread for its fuzzy update (for runs that share a machine with others, as
    /// every task of --engine ray does)
    #[arg(long)]
    pub one_core: bool,
    #[command(flatten)]
    pub show: Show,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Whose controller flies the plant (external: only the plant node is started; needs
    /// --transport zenoh or iceoryx2; ros2: a ROS 2 node on DDS, docs/ROS2.md)
    #[arg(long, value_enum, default_value_t)]
    pub controller: ControllerKind,
    #[command(flatten)]
    pub pacing: PacingArgs,
    /// Fly a fleet: N plant/controller pairs at once, each its own run in vehicles/vK/ on
    /// session <session>/vK (zenoh through one router, or peer to peer on ports + K)
    #[arg(long, value_name = "N")]
    pub vehicles: Option<u32>,
    /// With --vehicles: vehicle K's sensor and gust seeds are the scenario's + K x this
    #[arg(long, default_value_t = 1, requires = "vehicles")]
    pub seed_stride: u64,
    /// The plant node publishes telemetry on a zenoh session of its own listening here (what
    /// iceoryx2 runs need to be watched; zenoh runs publish on their own session anyway)
    #[arg(long, value_name = "ENDPOINT")]
    pub telemetry_listen: Option<String>,
    #[command(flatten)]
    pub transport: TransportArgs,
}

#[derive(clap::Args)]
pub struct ResumeArgs {
    /// The run directory of an interrupted or failed run (or of a fleet: every vehicle goes on)
    pub run: PathBuf,
    #[command(flatten)]
    pub show: Show,
    /// Names the topics of a cross-process run (default: one of its own, run-<pid>; a fleet's
    /// vehicles get <session>/vK)
    #[arg(long)]
    pub session: Option<String>,
}

pub fn run(args: &RunArgs, stop: &Stop) -> ExitCode {
    if args.one_core {
        quadhil_controller::learning::share_cores(true);
    }
    match plan(args) {
        Ok(Plan::One(p)) => orchestrate::single(&p, args.show, stop),
        Ok(Plan::Many(b)) => batch::run_batch(b, args.show, stop),
        Err(e) => crate::error::report(&e),
    }
}

enum Plan {
    One(Planned),
    Many(Batch),
}

/// Every flag and file checked, nothing written.
fn plan(args: &RunArgs) -> Result<Plan, CliError> {
    let flag = |e: &str| Err(CliError::Flag(e.to_string()));
    if args.files.len() > 1 {
        if args.vehicles.is_some() || args.controller.is_foreign() || args.telemetry_listen.is_some() || args.pacing.real_time.is_some() {
            return flag(
                "several scenario files run as plain runs: --vehicles, --controller external or ros2, --telemetry-listen and --real-time take one file",
            );
        }
        return plan_files(args).map(Plan::Many);
    }
    if args.engine.engine != batch::EngineKind::Local {
        return flag("--engine ray flies several scenario files or a sweep; one file flies here");
    }
    let Some(file) = args.files.first() else { return flag("no scenario file") };
    let setup = args.transport.load(file)?;
    let scenario = &setup.scenario;
    let cross_process = matches!(scenario.transport.kind, TransportKind::Iceoryx2 | TransportKind::Zenoh);
    args.pacing.pacing_for(setup.step_ns)?;
    let ros2 = args.controller == ControllerKind::Ros2;
    if ros2 {
        // ROS 2 is the link: the plant flies in this process, as in a direct run.
        if scenario.transport.kind != TransportKind::Direct {
            return flag(&format!(
                "--controller ros2 flies the model in quadhil's process with DDS as the link; {}'s transport is {} (leave transport.kind direct, give no --transport)",
                file.display(),
                scenario.transport.kind
            ));
        }
        if args.vehicles.is_some() {
            return flag("--controller ros2 flies one vehicle on its own topics: no --vehicles");
        }
        quadhil_ros2::flight::check(&setup, file)?;
    }
    if args.pacing.real_time.is_some() && scenario.transport.kind == TransportKind::Direct && !ros2 {
        return flag("--real-time paces a plant node: use --transport in-process, iceoryx2 or zenoh (or --controller ros2)");
    }
    if args.telemetry_listen.is_some() && !cross_process && !ros2 {
        return flag("--telemetry-listen is the plant node's: use --transport zenoh or iceoryx2 (or --controller ros2)");
    }
    if args.telemetry_listen.is_some() && args.vehicles.is_some() {
        return flag("--telemetry-listen with --vehicles: the vehicles' plants cannot share one endpoint (fleets over zenoh publish on their sessions)");
    }
    if args.controller == ControllerKind::External && !cross_process {
        return flag("--controller external needs a transport another process can reach: --transport zenoh or iceoryx2");
    }
    let dir = args.out.clone().unwrap_or_else(|| Path::new(&scenario.output.dir).join(format!("{}-{}", scenario.name, orchestrate::timestamp())));
    let record = RunRecord {
        kind: RecordKind::Run,
        controller: args.controller,
        pacing: args.pacing.clone(),
        telemetry_listen: args.telemetry_listen.clone(),
        vehicles: None,
    };
    let session = own_session(args.transport.session.as_deref());
    if let Some(n) = args.vehicles {
        return crate::fleet::plan(&setup, dir, n, args.seed_stride, &record, &session).map(Plan::Many);
    }
    Ok(Plan::One(Planned { dir, session, labels: vec![], work: Work::fresh(setup, record) }))
}

/// `quadhil run A.toml B.toml ...`: every file checked first, each in --out/<index>-<name>
/// on a session of its own, with the table of sweep.csv beside them.
fn plan_files(args: &RunArgs) -> Result<Batch, CliError> {
    let mut setups: Vec<(&PathBuf, Setup)> = Vec::new();
    for file in &args.files {
        setups.push((file, args.transport.load(file)?));
    }
    let dir = args.out.clone().unwrap_or_else(|| Path::new("runs").join(format!("batch-{}", orchestrate::timestamp())));
    let prefix = own_session(args.transport.session.as_deref());
    let runs: Vec<Planned> = setups
        .into_iter()
        .enumerate()
        .map(|(i, (file, setup))| {
            let rdir = dir.join(format!("{i:03}-{}", setup.scenario.name));
            Planned {
                session: orchestrate::batch_session(&prefix, &rdir),
                dir: rdir,
                labels: vec![("file".to_string(), file.display().to_string())],
                work: Work::fresh(setup, RunRecord::default()),
            }
        })
        .collect();
    let all_direct = runs.iter().all(|r| matches!(&r.work, Work::Fresh { scenario, .. } if scenario.transport.kind == TransportKind::Direct));
    let jobs = args.jobs.map_or_else(|| batch::default_jobs(all_direct), |j| j as usize);
    let engine = args.engine.engine(args.jobs)?;
    match engine {
        Engine::Here => batch::check_ports(&runs, jobs)?,
        Engine::Ray(_) => crate::orchestrate::ray::check(&runs)?,
    }
    Ok(Batch { dir, kind: Kind::Files, runs, jobs, engine, record: RunRecord { kind: RecordKind::Batch, ..RunRecord::default() } })
}

/// `quadhil resume RUN`: goes on with an interrupted or failed run after its last complete
/// trial, verified, in its own mode and with its own controller; a fleet goes on with every
/// vehicle.
pub fn resume(args: &ResumeArgs, stop: &Stop) -> ExitCode {
    let dir = &args.run;
    let record = match RunRecord::read(dir) {
        Ok(r) => r.unwrap_or_default(),
        Err(e) => return crate::error::report(&CliError::resume(dir, e)),
    };
    let session = own_session(args.session.as_deref());
    match record.kind {
        RecordKind::Run => {
            if !args.show.json && !args.show.quiet {
                println!("resuming {}", dir.display());
            }
            orchestrate::single(&Planned { dir: dir.clone(), session, labels: vec![], work: Work::Resume }, args.show, stop)
        }
        RecordKind::Fleet => {
            let n = record.vehicles.unwrap_or(0);
            let runs: Vec<Planned> = (0..n)
                .map(|k| Planned {
                    dir: dir.join("vehicles").join(format!("v{k}")),
                    session: format!("{session}/v{k}"),
                    labels: vec![("vehicle".to_string(), k.to_string())],
                    work: Work::Resume,
                })
                .collect();
            let scenario = match Setup::load(&dir.join("scenario.toml"), &Default::default()) {
                Ok(s) => s.scenario,
                Err(e) => return crate::error::report(&e.into()),
            };
            let jobs = runs.len();
            batch::run_batch(
                Batch { dir: dir.clone(), kind: Kind::Fleet { scenario: Box::new(scenario) }, runs, jobs, engine: Engine::Here, record },
                args.show,
                stop,
            )
        }
        RecordKind::Batch => {
            crate::error::report(&CliError::resume(dir, "a sweep or batch of several runs: resume each of its run directories (quadhil resume DIR/NNN-...)"))
        }
    }
}
