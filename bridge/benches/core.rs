//! The per-operation costs behind docs/BENCHMARKS.md (`cargo bench -p quadhil-bridge --bench core`):
//! one RK4 step, one plant step through the FMU and the `fmi` crate against the same step of the
//! dynamics called directly, the protocol's two per-step messages, one fuzzy inference per
//! defuzzification method, and one ILC update of a 45 s trial.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use fmi::fmi3::import::Fmi3Import;
use fmi::fmi3::{CoSimulation, Common, Fmi3Model, GetSet};
use quadhil_bridge::fmu_host::{fmu_path, FmuPlant, FmuVariables};
use quadhil_bridge::protocol::{Message, COMMAND_LEN};
use quadhil_controller::fuzzy::{self, Defuzzification, FuzzySets};
use quadhil_controller::ilc::{self, ChannelLaw};
use quadhil_sim::{DirectPlant, Plant};
use quadrotor::disturbance::Wind;
use quadrotor::dynamics::{self, Inputs, Params, State};
use quadrotor::outputs::PlantOutputs;
use std::hint::black_box;

fn hover() -> PlantOutputs {
    PlantOutputs { rotor_speed: [100.0; 4], ..PlantOutputs::default() }
}

fn plant_steps(c: &mut Criterion) {
    let params = Params::default();
    let inputs = Inputs { rotor_speed_command: [100.02, 100.01, 99.98, 100.0], wind_force: [0.1, 0.15, 0.12] };
    let mut g = c.benchmark_group("plant");
    g.bench_function("rk4 step (dynamics)", |b| {
        let mut s = State { rotor_speed: [100.0; 4], ..State::default() };
        b.iter(|| s = dynamics::rk4_step(&params, black_box(&s), &inputs, 1e-3));
    });
    // One lockstep step of the plant: read the outputs, step with a command. Direct vs FMU.
    let command = [100.02, 100.01, 99.98, 100.0];
    // The same loop for both: read the outputs, step with the command.
    let mut steps = |name: &str, p: &mut dyn Plant| {
        p.start_trial(0, &hover()).unwrap();
        let mut k = 0u64;
        g.bench_function(name, |b| {
            b.iter(|| {
                black_box(p.outputs(k).unwrap());
                p.step(k, k as f64 * 1e-3, 1e-3, &command).unwrap();
                k += 1;
            });
        });
    };
    steps("step + outputs, direct", &mut DirectPlant::new(params, 1e-3, Wind::Paper));
    steps("step + outputs, FMU via fmi crate", &mut FmuPlant::load(&fmu_path(None).unwrap(), &FmuVariables::default(), &[], Wind::Paper).unwrap());
    g.finish();
}

/// The FMU step taken apart: each of its three calls through the `fmi` crate, against the
/// dynamics' own step and outputs (what docs/BENCHMARKS.md says the FMU's overhead is made of).
fn fmu_calls(c: &mut Criterion) {
    let mut g = c.benchmark_group("fmu call");
    let import: Fmi3Import = fmi::import::from_path(fmu_path(None).unwrap()).unwrap();
    let mut fmu = import.instantiate_cs("bench", false, false, false, false, &[]).unwrap();
    fmu.enter_initialization_mode(None, 0.0, None).unwrap();
    fmu.exit_initialization_mode().unwrap();
    let vr = |name: &str| quadrotor::variables::by_name(name).unwrap().vr;
    let inputs: Vec<u32> = FmuVariables::default().commands.iter().chain(&FmuVariables::default().disturbance).map(|n| vr(n)).collect();
    let outputs: Vec<u32> = PlantOutputs::fmu_outputs().map(vr).collect();
    let values = [100.02, 100.01, 99.98, 100.0, 0.1, 0.15, 0.12];
    let mut out = vec![0.0; outputs.len()];
    g.bench_function("fmi3SetFloat64, 7 inputs", |b| b.iter(|| fmu.set_float64(black_box(&inputs), black_box(&values)).unwrap()));
    g.bench_function("fmi3GetFloat64, 16 outputs", |b| b.iter(|| fmu.get_float64(black_box(&outputs), &mut out).unwrap()));
    let mut t = 0.0;
    let (mut event, mut terminate, mut early, mut last) = (false, false, false, 0.0);
    g.bench_function("fmi3DoStep, 1 ms", |b| {
        b.iter(|| {
            fmu.do_step(t, 1e-3, true, &mut event, &mut terminate, &mut early, &mut last).unwrap();
            t += 1e-3;
        })
    });
    let params = Params::default();
    let held = Inputs { rotor_speed_command: [100.02, 100.01, 99.98, 100.0], wind_force: [0.1, 0.15, 0.12] };
    let mut s = State { rotor_speed: [100.0; 4], ..State::default() };
    g.bench_function("dynamics advance, 1 ms", |b| b.iter(|| s = dynamics::advance(&params, black_box(&s), &held, 1e-3, 1e-3)));
    g.bench_function("outputs of the dynamics state", |b| b.iter(|| PlantOutputs::of(&params, black_box(&s), &held.rotor_speed_command)));
    g.finish();
}

/// The controller's share of a lockstep step: the command (on the critical path, between the
/// State arriving and the Command leaving) and the record kept after it is sent.
fn controller_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("controller");
    let text = include_str!("../../scenarios/paper-helix.toml");
    let setup = quadhil_scenario::Setup::parse(text, "paper-helix.toml", &Default::default()).unwrap();
    let mut controller = setup.controller();
    let start = controller.initial_state();
    controller.begin_trial(&start);
    let m = start;
    let mut k = 0usize;
    g.bench_function("command (one step)", |b| b.iter(|| controller.command(black_box(1000), black_box(&m))));
    g.bench_function("command + record (one step)", |b| {
        b.iter(|| {
            // Within one trial's steps, then a new trial (the record grows with the trial).
            if k == setup.steps {
                controller.begin_trial(&start);
                k = 0;
            }
            let out = controller.command(k, &m);
            controller.record_step(k, &m, &out);
            k += 1;
        })
    });
    g.finish();
}

fn protocol(c: &mut Criterion) {
    let mut g = c.benchmark_group("protocol");
    let state = Message::State { trial: 3, step: 12_345, time_ns: 12_345_000_000, outputs: hover(), measured: hover() };
    let command = Message::Command { trial: 3, step: 12_345, rotor_speed: [100.0; COMMAND_LEN] };
    let (state_bytes, command_bytes) = (state.encode(7), command.encode(7));
    g.bench_function("encode State", |b| b.iter(|| black_box(&state).encode(7)));
    g.bench_function("decode State", |b| b.iter(|| Message::decode(black_box(&state_bytes)).unwrap()));
    g.bench_function("encode Command", |b| b.iter(|| black_box(&command).encode(7)));
    g.bench_function("decode Command", |b| b.iter(|| Message::decode(black_box(&command_bytes)).unwrap()));
    g.finish();
}

fn learning(c: &mut Criterion) {
    let mut g = c.benchmark_group("learning");
    let sets = FuzzySets::default();
    for (name, method) in [("fuzzy inference, centroid", Defuzzification::Centroid), ("fuzzy inference, weighted average", Defuzzification::WeightedAverage)] {
        let tuner = fuzzy::Tuner::new(&sets, method);
        g.bench_function(name, |b| {
            let mut x = 0.0f64;
            b.iter(|| {
                x = (x + 0.137) % 2.0;
                tuner.infer(black_box(x - 1.0), black_box(0.6 - x * 0.5))
            });
        });
    }
    // One channel's update after a 45 s trial at 1 ms (45 000 commands, 45 001 errors).
    let n = 45_000;
    let e: Vec<f64> = (0..=n).map(|i| 1e-3 * (i as f64 * 1e-3).sin()).collect();
    let u = vec![0.0; n];
    let law = ChannelLaw::scaled([2.0, 2.0], 0.8, 0.4, 10);
    for (name, fuzzy) in [("ILC update, fixed gains (45 s trial)", None), ("ILC update, fuzzy (45 s trial)", Some((Defuzzification::Centroid, sets)))] {
        g.bench_function(name, |b| b.iter(|| ilc::update(black_box(&u), black_box(&e), ilc::ErrorRates::default(), 1e-3, &law, fuzzy)));
    }
    g.finish();
}

criterion_group!(benches, plant_steps, fmu_calls, controller_step, protocol, learning);
criterion_main!(benches);
