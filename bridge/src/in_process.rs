//! Mode `in-process`: quadrotor.fmu hosted through the `fmi` crate in a plant thread, the
//! learning controller in the calling thread, the lockstep between them over channels. The
//! same proxies and files as the two-process modes, without the processes.

use crate::fmu_host::{FmuPlant, FmuVariables};
use crate::lockstep::{drive_plant, serve_plant, ControllerReport, LearningFiles, NodeOptions, PlantReport};
use crate::transport::channel;
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Observer, RunError};
use std::path::Path;

/// Both sides' results: the controller's (metrics) and the plant's (trace digest).
pub struct Outcome {
    pub controller: ControllerReport,
    pub plant: PlantReport,
}

/// Runs `setup` with the FMU at `fmu`; the plant records into `trace` (a new or resumed
/// trace); `observer` sees the controller's side, which keeps its learning in `files`.
pub fn run(
    setup: &Setup,
    fmu: &Path,
    mut trace: TraceWriter,
    plant_opts: &NodeOptions,
    controller_opts: &NodeOptions,
    files: &LearningFiles,
    observer: &mut dyn Observer,
) -> Outcome {
    let (mut plant_end, mut controller_end) = channel::pair();
    std::thread::scope(|scope| {
        let plant = scope.spawn(move || -> PlantReport {
            let failed = |e: crate::fmu_host::HostError| PlantReport { failure: Some(e.into()), ..PlantReport::default() };
            let mut fmu = match FmuPlant::load(fmu, &FmuVariables::default(), &setup.fmu_parameters(), setup.scenario.disturbance.wind()) {
                Ok(f) => setup.instrumented(f),
                Err(e) => return failed(e),
            };
            let mut report = serve_plant(setup, &mut fmu, &mut plant_end, &mut trace, plant_opts, None);
            // Whatever happened, what was recorded stays on disk.
            if let Err(e) = trace.flush() {
                report.failure.get_or_insert(e.into());
            }
            report
        });
        let controller = drive_plant(setup, &mut controller_end, controller_opts, files, observer);
        // The plant thread sees the channel close and ends, whatever the controller did.
        drop(controller_end);
        let plant = plant.join().unwrap_or_else(|_| PlantReport { failure: Some(RunError::other("the plant thread panicked")), ..PlantReport::default() });
        Outcome { controller, plant }
    })
}
