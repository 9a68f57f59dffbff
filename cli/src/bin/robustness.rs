//! `robustness`: every learning scheme against a wrong model and noisy sensors, 300 iterations a
//! row (docs/RESULTS.md, "Robustness"). The true error (reference minus plant) is judged.
//!
//! robustness [--iterations N] [--rows a,b,..] [--schemes a,b,..] [--controller 'key = value']...
//!            [--results FILE] [--jobs N]
//!
//! With --results the table goes into FILE's `robustness` section; the rest of FILE is kept.
//! With --versus-fixed: the fuzzy laws against the best fixed gain (rates 0.5-1.0) on issue
//! 23's rows instead, into the `fuzzy-laws` section.

use clap::Parser;
use quadhil_controller::learning::{Scheme, TrialMetrics};
use quadhil_scenario::{Overrides, Setup};
use quadhil_sim::{Learner, RunError};
use std::fmt::Write as _;
use std::os::fd::AsFd;
use std::process::ExitCode;
use std::time::Instant;

const PAPER: &str = include_str!("../../../scenarios/paper-helix.toml");

/// One row: what is wrong with the world, as scenario sections.
struct Row {
    name: &'static str,
    plant: &'static str,
    sensor: &'static str,
    /// What the controller is told beyond the scheme's defaults.
    controller: &'static str,
    actuator: &'static str,
    /// The rows (each must stay bounded) or the others (reported).
    required: bool,
}

const ROWS: &[Row] = &[
    Row { name: "nominal", plant: "", sensor: "", controller: "", actuator: "", required: true },
    Row { name: "mass x0.8", plant: "mass = 0.8", sensor: "", controller: "", actuator: "", required: true },
    Row { name: "mass x1.2", plant: "mass = 1.2", sensor: "", controller: "", actuator: "", required: true },
    Row { name: "inertia x0.8", plant: "inertia = [3.2e-3, 3.2e-3, 6.4e-3]", sensor: "", controller: "", actuator: "", required: true },
    Row { name: "inertia x1.2", plant: "inertia = [4.8e-3, 4.8e-3, 9.6e-3]", sensor: "", controller: "", actuator: "", required: true },
    Row { name: "thrust_coefficient x0.9", plant: "thrust_coefficient = 2.20725e-4", sensor: "", controller: "", actuator: "", required: true },
    Row {
        name: "noise 10 um / 0.01 mrad",
        plant: "",
        sensor: "seed = 1\nposition_noise = 1e-5\nattitude_noise = 1e-5",
        controller: "",
        actuator: "",
        required: true,
    },
    Row {
        name: "noise 0.1 mm / 0.1 mrad",
        plant: "",
        sensor: "seed = 1\nposition_noise = 1e-4\nattitude_noise = 1e-4",
        controller: "",
        actuator: "",
        required: true,
    },
    Row {
        name: "noise 1 mm / 1 mrad",
        plant: "",
        sensor: "seed = 1\nposition_noise = 1e-3\nattitude_noise = 1e-3",
        controller: "",
        actuator: "",
        required: true,
    },
    Row { name: "velocity noise 1 mm/s", plant: "", sensor: "seed = 1\nvelocity_noise = 1e-3", controller: "", actuator: "", required: false },
    Row { name: "velocity noise 10 mm/s", plant: "", sensor: "seed = 1\nvelocity_noise = 1e-2", controller: "", actuator: "", required: false },
    Row { name: "rate noise 1 mrad/s", plant: "", sensor: "seed = 1\nrate_noise = 1e-3", controller: "", actuator: "", required: false },
    Row { name: "rate noise 10 mrad/s", plant: "", sensor: "seed = 1\nrate_noise = 1e-2", controller: "", actuator: "", required: false },
    Row { name: "sensor delay 2 steps", plant: "", sensor: "delay_steps = 2", controller: "", actuator: "", required: true },
    Row { name: "sensor delay 2 steps, known", plant: "", sensor: "delay_steps = 2", controller: "sensor_delay_steps = 2", actuator: "", required: false },
    Row { name: "actuator delay 1 step", plant: "", sensor: "", controller: "", actuator: "delay_steps = 1", required: false },
    Row { name: "actuator delay 2 steps", plant: "", sensor: "", controller: "", actuator: "delay_steps = 2", required: false },
    Row { name: "actuator delay 3 steps", plant: "", sensor: "", controller: "", actuator: "delay_steps = 3", required: false },
    Row {
        name: "gps-grade 2 cm/s / 1 mm / 1 mrad, estimator",
        plant: "",
        sensor: "seed = 1\nposition_noise = 1e-3\nvelocity_noise = 2e-2\nattitude_noise = 1e-3",
        controller: "estimator = { kind = \"kalman\" }",
        actuator: "",
        required: true,
    },
    Row {
        name: "gps-grade and 5 ms late (told), estimator",
        plant: "",
        sensor: "seed = 1\nposition_noise = 1e-3\nvelocity_noise = 2e-2\nattitude_noise = 1e-3\ndelay_steps = 5",
        controller: "sensor_delay_steps = 5\nestimator = { kind = \"kalman\" }",
        actuator: "",
        required: false,
    },
    Row {
        name: "velocity noise 10 cm/s, estimator",
        plant: "",
        sensor: "seed = 1\nvelocity_noise = 1e-1",
        controller: "estimator = { kind = \"kalman\", velocity_noise = 1e-1 }",
        actuator: "",
        required: true,
    },
    Row {
        name: "gps-grade 2 cm/s / 1 mm / 1 mrad, no estimator",
        plant: "",
        sensor: "seed = 1\nposition_noise = 1e-3\nvelocity_noise = 2e-2\nattitude_noise = 1e-3",
        controller: "",
        actuator: "",
        required: false,
    },
    Row {
        name: "mass x1.2, noise 1 mm / 1 mrad",
        plant: "mass = 1.2",
        sensor: "seed = 1\nposition_noise = 1e-3\nattitude_noise = 1e-3",
        controller: "",
        actuator: "",
        required: false,
    },
    Row {
        name: "mass x1.2, noise 0.1 mm",
        plant: "mass = 1.2",
        sensor: "seed = 1\nposition_noise = 1e-4\nattitude_noise = 1e-4",
        controller: "",
        actuator: "",
        required: true,
    },
];

#[derive(Parser)]
#[command(about = "Every learning scheme against a wrong model and noisy sensors: the robustness table of docs/RESULTS.md")]
struct Args {
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u32).range(2..))]
    iterations: u32,
    /// Rows by name prefix, comma-separated (default: all)
    #[arg(long, value_delimiter = ',')]
    rows: Vec<String>,
    #[arg(long, value_delimiter = ',', value_enum)]
    schemes: Vec<Scheme>,
    /// Extra [controller] settings, e.g. --controller 'later_rate = 0.3'
    #[arg(long)]
    controller: Vec<String>,
    /// Print every iteration's max and RMS position error
    #[arg(long)]
    verbose: bool,
    /// Write the table into this Markdown file's robustness section
    #[arg(long)]
    results: Option<String>,
    /// Rows run side by side
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// The fuzzy laws (Table 2 and ours) against the best fixed gain of rates 0.5-1.0, per row
    #[arg(long)]
    versus_fixed: bool,
    /// Delays the controller is not told of: the actuator delay each trial shows, and the floor
    /// with and without it in the learning shift (the `delays` section; always here)
    #[arg(long)]
    delays: bool,
    /// Where the rows fly: here (--jobs at once), or as a campaign on a Ray cluster
    /// (`quadhil run ROW.toml ... --engine ray`: each row a task, its iterations read back)
    #[arg(long, value_enum, default_value_t)]
    engine: Engine,
    /// With --engine ray: the cluster's head, HOST:PORT (default: RAY_ADDRESS, else this machine's)
    #[arg(long, value_name = "HOST:PORT")]
    address: Option<String>,
    /// With --engine ray: the campaign's directory (the rows' scenarios and run directories;
    /// default target/robustness-campaign-<pid>)
    #[arg(long)]
    campaign: Option<std::path::PathBuf>,
}

/// Where the rows fly.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
enum Engine {
    #[default]
    Local,
    Ray,
}

/// The rows on which a fuzzy law must beat the best fixed gain (issue 23).
const VERSUS_ROWS: &[&str] = &["nominal", "mass x1.2", "noise 1 mm / 1 mrad", "mass x1.2, noise 1 mm / 1 mrad", "gps-grade 2 cm/s / 1 mm / 1 mrad, estimator"];

/// The fixed gains a fuzzy law is held against: eq 18's rate on x, y, z and yaw.
const FIXED_RATES: [f64; 6] = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0];

/// What a row's run showed.
struct Outcome {
    metrics: Vec<TrialMetrics>,
    seconds: f64,
    /// The actuator delay the controller estimated after each trial (here only, not on Ray).
    actuator_delays: Vec<Option<usize>>,
}

fn scenario(scheme: Scheme, row: &Row, iterations: u32, extra: &[String]) -> String {
    let scheme_name = scheme.name();
    let mut controller = format!("[controller]\nscheme = \"{scheme_name}\"\n");
    for e in extra.iter().map(String::as_str).chain((!row.controller.is_empty()).then_some(row.controller)) {
        controller.push_str(e);
        controller.push('\n');
    }
    let mut text = PAPER.replace("[controller]\nscheme = \"fuzzy-pid-ilc\"\n", &controller);
    text = text.replace("iterations = 10", &format!("iterations = {iterations}")).replace("epsilon = 1e-5\n", "");
    if !row.plant.is_empty() {
        text = text.replace("[controller]", &format!("[plant]\n{}\n\n[controller]", row.plant));
    }
    if !row.sensor.is_empty() {
        text = text.replace("[transport]", &format!("[sensor]\n{}\n\n[transport]", row.sensor));
    }
    if !row.actuator.is_empty() {
        text = text.replace("[transport]", &format!("[actuator]\n{}\n\n[transport]", row.actuator));
    }
    text
}

fn run(text: &str) -> Result<Outcome, RunError> {
    let setup = Setup::parse(text, "robustness.toml", &Overrides::default()).map_err(|e| RunError::other(e.to_string()))?;
    let mut controller = setup.controller();
    let mut learner = Learner::new(&mut controller, setup.scenario.learning.iterations, None);
    let start = Instant::now();
    let outcome = quadhil_sim::run(&mut setup.direct_plant(), &mut learner, setup.timing(), Some(&setup.reference), &mut ());
    drop(learner);
    Ok(Outcome { metrics: outcome.into_result()?.metrics, seconds: start.elapsed().as_secs_f64(), actuator_delays: controller.actuator_delays().to_vec() })
}

fn rms_position(m: &TrialMetrics) -> f64 {
    ((m.rms[0] * m.rms[0] + m.rms[1] * m.rms[1] + m.rms[2] * m.rms[2]) / 3.0).sqrt()
}

/// The table's columns for one run.
struct Judged {
    to_1mm: Option<u32>,
    to_01mm: Option<u32>,
    /// Smallest max position error of any iteration, and that iteration.
    floor: f64,
    floor_at: u32,
    /// Mean late RMS of the window's last 50 iterations over that of its first 50 (fewer in a
    /// short run): below 1 still falling, about 1 flat, above 1 growing.
    trend: f64,
    /// Largest max position error over iterations 50.. (or the second half of a shorter run).
    late_max: f64,
    /// RMS at iteration 0 and the smallest and largest late RMS.
    rms0: f64,
    late_rms: (f64, f64),
    late_rms_mean: f64,
    bounded: bool,
}

fn judge(ms: &[TrialMetrics]) -> Judged {
    let maxes: Vec<f64> = ms.iter().map(TrialMetrics::max_position_error).collect();
    let first_below = |b: f64| ms.iter().find(|m| m.max_position_error() < b).map(|m| m.trial);
    let late_from = late_start(ms.len());
    let late: Vec<&TrialMetrics> = ms[late_from..].iter().collect();
    let late_max = late.iter().map(|m| m.max_position_error()).fold(0.0, f64::max);
    let rms: Vec<f64> = late.iter().map(|m| rms_position(m)).collect();
    let (rmin, rmax) = (rms.iter().copied().fold(f64::INFINITY, f64::min), rms.iter().copied().fold(0.0, f64::max));
    let finite = maxes.iter().all(|v| v.is_finite());
    // Bounded: no late iteration is more than 2x (RMS) or 3x (max) above the best the run had
    // reached since iteration 50. For a noise floor this is the plain "within 2x / 3x of its
    // minimum"; a run still converging (each iteration below the last) is bounded too.
    let mut best = (f64::INFINITY, f64::INFINITY);
    let mut no_growth = true;
    for m in &late {
        let (r, x) = (rms_position(m), m.max_position_error());
        best = (best.0.min(r), best.1.min(x));
        no_growth &= r <= 2.0 * best.0 && x <= 3.0 * best.1;
    }
    let (floor_at, floor) = ms.iter().map(|m| (m.trial, m.max_position_error())).fold((0, f64::INFINITY), |best, m| if m.1 < best.1 { m } else { best });
    let chunk = (rms.len() / 2).clamp(1, 50);
    let mean = |r: &[f64]| r.iter().sum::<f64>() / r.len().max(1) as f64;
    let trend = mean(&rms[rms.len().saturating_sub(chunk)..]) / mean(&rms[..chunk.min(rms.len())]);
    Judged {
        to_1mm: first_below(1e-3),
        to_01mm: first_below(1e-4),
        floor,
        floor_at,
        trend,
        late_max,
        rms0: ms.first().map_or(f64::NAN, rms_position),
        late_rms: (rmin, rmax),
        late_rms_mean: mean(&rms),
        bounded: finite && no_growth,
    }
}

/// The first iteration of the late window: 50, or the second half of a shorter run.
fn late_start(iterations: usize) -> usize {
    if iterations > 100 {
        50
    } else {
        iterations / 2
    }
}

fn it(v: Option<u32>) -> String {
    v.map_or("-".into(), |k| k.to_string())
}

/// Runs every scenario text where `args` says; the outcomes in the texts' order.
fn run_all(texts: &[String], args: &Args) -> Vec<Option<Result<Outcome, RunError>>> {
    match args.engine {
        Engine::Local => run_here(texts, args.jobs),
        Engine::Ray => run_on_ray(texts, args).unwrap_or_else(|e| {
            eprintln!("robustness: --engine ray: {e}");
            texts.iter().map(|_| None).collect()
        }),
    }
}

/// The rows as one campaign of `quadhil run ROW.toml ... --engine ray`: each row a Ray task,
/// its run directory brought back and verified by quadhil, its iterations read from there.
fn run_on_ray(texts: &[String], args: &Args) -> Result<Vec<Option<Result<Outcome, RunError>>>, String> {
    let dir = args.campaign.clone().unwrap_or_else(|| std::path::PathBuf::from(format!("target/robustness-campaign-{}", std::process::id())));
    let scenarios = dir.join("scenarios");
    std::fs::create_dir_all(&scenarios).map_err(|e| format!("{}: {e}", scenarios.display()))?;
    let mut files = Vec::new();
    for (i, text) in texts.iter().enumerate() {
        let f = scenarios.join(format!("{i:03}.toml"));
        std::fs::write(&f, text).map_err(|e| format!("{}: {e}", f.display()))?;
        files.push(f);
    }
    let quadhil = quadhil_bridge::supervise::sibling("quadhil").map_err(|e| e.to_string())?;
    let runs = dir.join("runs");
    let mut c = std::process::Command::new(&quadhil);
    c.arg("run").args(&files).args(["--engine", "ray", "--no-traces", "--no-plots", "--out"]).arg(&runs);
    if let Some(a) = &args.address {
        c.args(["--address", a]);
    }
    // Its lines go to stderr: stdout is the table's.
    let stderr = std::io::stderr().as_fd().try_clone_to_owned().map_err(|e| e.to_string())?;
    let status = c.stdout(std::process::Stdio::from(stderr)).status().map_err(|e| format!("{}: {e}", quadhil.display()))?;
    let table = runs.join("sweep.json");
    let text = std::fs::read_to_string(&table).map_err(|e| format!("{} ({status}): {e}", table.display()))?;
    let sweep: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", table.display()))?;
    let points = sweep["points"].as_array().ok_or_else(|| format!("{}: no points", table.display()))?;
    if points.len() != texts.len() {
        return Err(format!("{}: {} points for {} rows", table.display(), points.len(), texts.len()));
    }
    Ok(points
        .iter()
        .map(|p| {
            let verdict = p["verdict"].as_str().unwrap_or("");
            if !matches!(verdict, "converged" | "not converged" | "diverging") {
                return (verdict != "not-run").then(|| Err(RunError::other(format!("{verdict}: {}", p["error"].as_str().unwrap_or("")))));
            }
            let run = std::path::Path::new(p["dir"].as_str().unwrap_or(""));
            let metrics = match quadhil_sim::trace::read_metrics(&run.join("iterations.csv")) {
                Ok(m) if Some(m.len() as u64) == p["iterations"].as_u64() => m,
                Ok(m) => return Some(Err(RunError::other(format!("{}: {} iterations, its summary says {}", run.display(), m.len(), p["iterations"])))),
                Err(e) => return Some(Err(RunError::other(e.to_string()))),
            };
            Some(Ok(Outcome { metrics, seconds: p["wall_time_s"].as_f64().unwrap_or(f64::NAN), actuator_delays: Vec::new() }))
        })
        .collect())
}

/// Runs every scenario text here, `jobs` at a time; the outcomes in the texts' order.
fn run_here(texts: &[String], jobs: usize) -> Vec<Option<Result<Outcome, RunError>>> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: std::sync::Mutex<Vec<Option<Result<Outcome, RunError>>>> = std::sync::Mutex::new((0..texts.len()).map(|_| None).collect());
    // Several runs at once fill the cores: each keeps its fuzzy update on its own thread.
    quadhil_controller::learning::share_cores(jobs > 1);
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(text) = texts.get(i) else { break };
                let r = run(text);
                if let Ok(mut all) = results.lock() {
                    all[i] = Some(r);
                }
            });
        }
    });
    results.into_inner().unwrap_or_default()
}

/// The fuzzy laws against the best fixed gain per row: the `fuzzy-laws` section.
fn versus_fixed(args: &Args) -> ExitCode {
    let rows: Vec<&Row> = VERSUS_ROWS.iter().filter_map(|n| ROWS.iter().find(|r| r.name == *n)).collect();
    let with = |extra: String| -> Vec<String> { args.controller.iter().cloned().chain([extra]).collect() };
    // Per row: the fixed rates, then Table 2, then ours.
    let laws = [("fuzzy, Table 2 (the paper's)", "fuzzy_law = \"table-2\""), ("fuzzy, noise floor (ours)", "fuzzy_law = \"noise-floor\"")];
    let mut texts = Vec::new();
    for row in &rows {
        for r in FIXED_RATES {
            texts.push(scenario(Scheme::PidIlc, row, args.iterations, &with(format!("base_rate = [{r:?}, {r:?}, {r:?}, {r:?}, 0.0, 0.0]"))));
        }
        for (_, law) in laws {
            texts.push(scenario(Scheme::FuzzyPidIlc, row, args.iterations, &with(law.to_string())));
        }
    }
    let results = run_all(&texts, args);
    let per_row = FIXED_RATES.len() + laws.len();
    let late_from = late_start(args.iterations as usize);
    let mut md = String::new();
    let _ = writeln!(
        md,
        "## Fuzzy laws against the best fixed gain
"
    );
    let _ = writeln!(
        md,
        "Issue 23's rows, {} iterations each, true error. The best fixed gain is the PID-ILC rate of 0.5, 0.6, .., 1.0 (on x, y, z and \
         yaw) with the lowest mean RMS over iterations {late_from}-{last}; each fuzzy law (default settings: base 0.8, fuzzy 0.4) is judged \
         against it: no slower to 0.1 mm (\"-\" never reaches it: a law that never does is no slower than a gain that never does) \
         and a mean late RMS at least 10 % lower. Ours (`fuzzy_law = \"noise-floor\"`): one rate per channel and trial, \
         up to base + fuzzy, falling as the trial's RMS error nears its noise floor (from the error's second differences, or the \
         estimator's smoothed position deviation where it learns from the estimator; docs/MODEL.md, \"Fuzzy laws\").\n",
        args.iterations,
        last = args.iterations - 1
    );
    let _ = writeln!(
        md,
        "Made by `cargo run --release -p quadhil --bin robustness -- --versus-fixed --iterations {} --results docs/RESULTS.md`.\n",
        args.iterations
    );
    let _ = writeln!(
        md,
        "| row | best fixed gain | its to 0.1 mm | its mean late RMS | fastest fixed gain to 0.1 mm | law | to 0.1 mm | mean late RMS | RMS / best fixed | no slower, 10 % lower |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    let mut failed = false;
    for (row, chunk) in rows.iter().zip(results.chunks(per_row)) {
        let judged: Vec<Option<Judged>> = chunk.iter().map(|r| r.as_ref().and_then(|r| r.as_ref().ok()).map(|o| judge(&o.metrics))).collect();
        if judged.iter().any(Option::is_none) {
            failed = true;
            let _ = writeln!(md, "| {} | a run failed | | | | | | | | |", row.name);
            continue;
        }
        let judged: Vec<Judged> = judged.into_iter().flatten().collect();
        let (fixed, fuzzy) = judged.split_at(FIXED_RATES.len());
        let Some((best, b)) = fixed.iter().enumerate().min_by(|a, b| a.1.late_rms_mean.total_cmp(&b.1.late_rms_mean)) else { continue };
        let fastest = fixed.iter().filter_map(|j| j.to_01mm).min();
        for ((law, _), j) in laws.iter().zip(fuzzy) {
            let no_slower = match (j.to_01mm, b.to_01mm) {
                (Some(f), Some(g)) => f <= g,
                (None, Some(_)) => false,
                (_, None) => true,
            };
            let ratio = j.late_rms_mean / b.late_rms_mean;
            let _ = writeln!(
                md,
                "| {} | {:.1} | {} | {:.3e} m | {} | {law} | {} | {:.3e} m | {:.3} | {} |",
                row.name,
                FIXED_RATES[best],
                it(b.to_01mm),
                b.late_rms_mean,
                it(fastest),
                it(j.to_01mm),
                j.late_rms_mean,
                ratio,
                if no_slower && ratio <= 0.9 { "yes" } else { "**no**" }
            );
        }
    }
    print!("{md}");
    finish(args, &md, "fuzzy-laws", failed)
}

/// The delays the controller is not told of: the `delays` section.
fn delays(args: &Args) -> ExitCode {
    // (actuator delay, sensor delay the controller is told of)
    let cases = [(0usize, 0usize), (1, 0), (2, 0), (3, 0), (0, 2), (2, 2)];
    let schemes = [Scheme::PidIlc, Scheme::FuzzyPidIlc];
    let mut texts = Vec::new();
    for scheme in schemes {
        for (actuator, sensor) in cases {
            for used in [false, true] {
                let row = Row {
                    name: "",
                    plant: "",
                    sensor: if sensor > 0 { "delay_steps = 2" } else { "" },
                    controller: if sensor > 0 { "sensor_delay_steps = 2" } else { "" },
                    actuator: "",
                    required: false,
                };
                let mut extra = args.controller.clone();
                extra.push(format!("estimate_actuator_delay = {used}"));
                let mut text = scenario(scheme, &row, args.iterations, &extra);
                if actuator > 0 {
                    text = text.replace("[transport]", &format!("[actuator]\ndelay_steps = {actuator}\n\n[transport]"));
                }
                texts.push(text);
            }
        }
    }
    let results = run_here(&texts, args.jobs);
    let mut md = String::new();
    let _ = writeln!(md, "## Delays the controller is not told of\n");
    let _ = writeln!(
        md,
        "The paper's helix and wind, {} iterations, rotor commands reaching the plant late by as many steps as named, which the \
         controller is not told of (and in the last rows a sensor delay of 2 steps it is told of). After every trial the controller \
         estimates the actuator delay from the trial's own data: the lag of the rotor speeds the plant reports behind the commands it \
         sent (least squares over lags 0-20, `controller/src/delay.rs`), less the step a command takes and the sensor delay it is told of. \
         With `estimate_actuator_delay = true` the estimate goes into the learning shift of the channels whose anticipation is no \
         longer than it (z, yaw, the attitudes; x and y anticipate 10 steps, which span the attitude loop's lag the delay is part of). \
         Floor: the smallest max position error of any iteration (true error). Target (issue 23): the floor within 3x of the floor \
         without the actuator delay (the same sensor delay, told).\n",
        args.iterations
    );
    let _ = writeln!(md, "Made by `cargo run --release -p quadhil --bin robustness -- --delays --iterations {} --results docs/RESULTS.md`.\n", args.iterations);
    let _ = writeln!(
        md,
        "| scheme | actuator delay (not told) | sensor delay (told) | estimated, every trial | floor, estimate unused | floor, estimate in the shift | floor, no actuator delay | in the shift / no actuator delay | within 3x |\n|---|---|---|---|---|---|---|---|---|"
    );
    let mut failed = false;
    let per_scheme = cases.len() * 2;
    for (scheme, chunk) in schemes.iter().zip(results.chunks(per_scheme)) {
        let outcomes: Vec<Option<&Outcome>> = chunk.iter().map(|r| r.as_ref().and_then(|r| r.as_ref().ok())).collect();
        let name = scheme.name();
        // Each row against the same controller and sensor delay without the actuator's.
        let clean_floor =
            |sensor: usize| cases.iter().position(|c| *c == (0, sensor)).and_then(|k| outcomes.get(2 * k).copied().flatten()).map(|o| judge(&o.metrics).floor);
        for ((actuator, sensor), pair) in cases.iter().zip(outcomes.chunks(2)) {
            let Some(clean_floor) = clean_floor(*sensor) else {
                failed = true;
                let _ = writeln!(md, "| {name} | {actuator} | {sensor} | a run failed | | | | | |");
                continue;
            };
            let [Some(unused), Some(used)] = pair else {
                failed = true;
                let _ = writeln!(md, "| {name} | {actuator} | {sensor} | a run failed | | | | | |");
                continue;
            };
            let estimates: Vec<Option<usize>> = used.actuator_delays.clone();
            let right = estimates.iter().filter(|e| **e == Some(*actuator)).count();
            let said = if right == estimates.len() {
                format!("{actuator} in all {}", estimates.len())
            } else {
                let other: std::collections::BTreeSet<String> =
                    estimates.iter().filter(|e| **e != Some(*actuator)).map(|e| e.map_or("none".into(), |d| d.to_string())).collect();
                format!("{actuator} in {right} of {} (else {})", estimates.len(), other.into_iter().collect::<Vec<_>>().join(", "))
            };
            let (f_unused, f_used) = (judge(&unused.metrics).floor, judge(&used.metrics).floor);
            let ratio = f_used / clean_floor;
            let _ = writeln!(
                md,
                "| {name} | {actuator} | {sensor} | {said} | {f_unused:.3e} m | {f_used:.3e} m | {clean_floor:.3e} m | {ratio:.2} | {} |",
                if ratio <= 3.0 { "yes" } else { "**no**" }
            );
        }
    }
    print!("{md}");
    finish(args, &md, "delays", failed)
}

/// Writes `md` into the results file's `section` unless a row failed; the exit code.
fn finish(args: &Args, md: &str, section: &str, failed: bool) -> ExitCode {
    if let Some(path) = &args.results {
        if failed {
            eprintln!("robustness: a row failed; {path} left as it was");
            return ExitCode::FAILURE;
        }
        if let Err(e) = quadhil_sim::report::write_section(std::path::Path::new(path), section, md) {
            eprintln!("robustness: {e}");
            return ExitCode::FAILURE;
        }
    }
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    if args.engine == Engine::Local && (args.address.is_some() || args.campaign.is_some()) {
        eprintln!("robustness: --address and --campaign are a Ray campaign's: add --engine ray");
        return ExitCode::from(2);
    }
    if args.versus_fixed {
        return versus_fixed(&args);
    }
    if args.delays {
        return delays(&args);
    }
    let schemes = if args.schemes.is_empty() { vec![Scheme::PidIlc, Scheme::FuzzyPidIlc, Scheme::NormOptimalIlc] } else { args.schemes.clone() };
    let rows: Vec<&Row> = ROWS.iter().filter(|r| args.rows.is_empty() || args.rows.iter().any(|p| r.name.starts_with(p.as_str()))).collect();
    let jobs: Vec<(Scheme, &Row)> = schemes.iter().flat_map(|s| rows.iter().map(move |r| (*s, *r))).collect();
    let texts: Vec<String> = jobs.iter().map(|(scheme, row)| scenario(*scheme, row, args.iterations, &args.controller)).collect();
    let results = run_all(&texts, &args);
    let mut md = String::new();
    let _ = writeln!(md, "## Robustness: a wrong model, a noisy sensor\n");
    let _ = writeln!(
        md,
        "The paper's helix and wind, {} iterations per row, each scheme with its default settings; the controller's model is \
         always Table 1, the row changes the plant or the sensor (or names what the controller is told or uses: an estimator row has \
         `[controller.estimator] kind = \"kalman\"` with its defaults, and 10 cm/s its velocity_noise = 0.1). Errors are the **true** position error (reference minus \
         plant, never the measurement): max over x, y, z per iteration, and the RMS over x, y, z. \"to 1 mm\": the first \
         iteration whose max is below 1 mm. Floor: the smallest max of any iteration, at the iteration named. Trend: the mean late RMS of \
         the window's last 50 iterations over its first 50 (below 1: still falling). Bounded: no iteration of the late \
         window (from 50 on) is more than 2x (RMS) or 3x (max) above the best reached since the window began (for a noise floor, the issue's \"within 2x / 3x \
         of its minimum\"; a run still converging passes too). Noise rows: position and attitude noise as named, \
         velocity and rate noise 0, seed 1.\n",
        args.iterations
    );
    let _ = writeln!(md, "Made by `cargo run --release -p quadhil --bin robustness -- --iterations {} --results docs/RESULTS.md`.\n", args.iterations);
    let late_from = late_start(args.iterations as usize);
    let header = format!(
        "| scheme | row | to 1 mm | to 0.1 mm | floor (best max) | floor at | max over {late_from}-{last} | RMS at 0 | RMS over {late_from}-{last} (min..max) | RMS trend (last / first 50 of {late_from}-{last}) | RMS ratio 0 / late | bounded | s per trial |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        last = args.iterations - 1
    );
    let mut failed = false;
    let mut lines: [Vec<String>; 2] = [Vec::new(), Vec::new()];
    for ((scheme, row), result) in jobs.iter().zip(results) {
        let name = scheme.name();
        let line = match result {
            Some(Ok(o)) => {
                if args.verbose {
                    for m in &o.metrics {
                        eprintln!(
                            "{name} {} {:>3}: max {:.3e} rms {:.3e} (max x, y, z {:.2e} {:.2e} {:.2e} at {:.3} {:.3} {:.3} s)",
                            row.name,
                            m.trial,
                            m.max_position_error(),
                            rms_position(m),
                            m.max_abs[0],
                            m.max_abs[1],
                            m.max_abs[2],
                            m.max_at[0],
                            m.max_at[1],
                            m.max_at[2]
                        );
                    }
                }
                let j = judge(&o.metrics);
                format!(
                    "| {name} | {} | {} | {} | {:.2e} m | {} | {:.2e} m | {:.2e} m | {:.2e}..{:.2e} m | {:.2} | {:.0} | {} | {:.3} |",
                    row.name,
                    it(j.to_1mm),
                    it(j.to_01mm),
                    j.floor,
                    j.floor_at,
                    j.late_max,
                    j.rms0,
                    j.late_rms.0,
                    j.late_rms.1,
                    j.trend,
                    j.rms0 / j.late_rms.1,
                    if j.bounded { "yes" } else { "**no**" },
                    o.seconds / o.metrics.len().max(1) as f64
                )
            }
            Some(Err(e)) => {
                failed = true;
                format!("| {name} | {} | failed: {e} |", row.name)
            }
            None => {
                failed = true;
                format!("| {name} | {} | did not run |", row.name)
            }
        };
        println!("{line}");
        lines[usize::from(!row.required)].push(line);
    }
    let _ = writeln!(md, "{header}\n{}\n", lines[0].join("\n"));
    if !lines[1].is_empty() {
        let _ = writeln!(md, "### Velocity and rate noise, delays\n");
        let _ = writeln!(
            md,
            "Reported, not required to stay bounded: noise on the measured velocity (rate) alone, GPS-grade sensors 5 ms \
             late (told) with the estimator and without it (not late), a sensor delay the controller is told of (`[controller] sensor_delay_steps = 2`), and rotor commands \
             that reach the plant 1-3 steps late, which the controller is not told of.\n"
        );
        let _ = writeln!(md, "{header}\n{}\n", lines[1].join("\n"));
    }
    finish(&args, &md, "robustness", failed)
}
