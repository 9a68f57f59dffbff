//! Mode `in-process`: quadrotor.fmu hosted through the `fmi` crate in a plant thread, the
//! learning controller in the calling thread, the lockstep between them over channels. The
//! same proxies and files as the two-process modes, without the processes.

use crate::fmu_host::{FmuPlant, FmuVariables};
use crate::lockstep::{drive_plant, serve_plant, NodeOptions, PlantReport};
use crate::transport::channel;
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Observer, RunError, RunOutcome};
use std::path::Path;

/// Both sides' results: the controller's (metrics) and the plant's (trace digest).
pub struct Outcome {
    pub controller: Result<RunOutcome, RunError>,
    pub plant: Result<PlantReport, RunError>,
}

/// Runs `setup` with the FMU at `fmu`; the plant writes its trace (every `output.decimation`-th
/// sample) to `trace` if given; `observer` sees the controller's side.
pub fn run(setup: &Setup, fmu: &Path, trace: Option<&Path>, plant_opts: &NodeOptions, controller_opts: &NodeOptions, observer: &mut dyn Observer) -> Outcome {
    let (mut plant_end, mut controller_end) = channel::pair();
    std::thread::scope(|scope| {
        let plant = scope.spawn(move || -> Result<PlantReport, RunError> {
            let mut trace = TraceWriter::new(trace, setup.scenario.output.decimation).map_err(RunError::other)?;
            let mut fmu = FmuPlant::load(fmu, &FmuVariables::default(), &setup.fmu_parameters(), setup.scenario.disturbance.wind()).map_err(RunError::other)?;
            let report = serve_plant(setup, &mut fmu, &mut plant_end, &mut trace, plant_opts);
            // Whatever happened, what was recorded stays on disk.
            let flushed = trace.flush();
            let report = report?;
            flushed.map_err(RunError::other)?;
            Ok(report)
        });
        let controller = drive_plant(setup, &mut controller_end, controller_opts, observer);
        // The plant thread sees the channel close and ends, whatever the controller did.
        drop(controller_end);
        let plant = plant.join().unwrap_or_else(|_| Err(RunError::other("the plant thread panicked")));
        Outcome { controller, plant }
    })
}
