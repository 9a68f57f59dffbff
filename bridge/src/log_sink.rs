//! Sends the FMU's log messages (which the `fmi` crate forwards to the `log` facade with module
//! path "fmu") and our warnings to stderr, prefixed with the node's name, and keeps the FMU's
//! last message so that an error can say what the FMU said.

use std::sync::Mutex;

static LAST_FMU_MESSAGE: Mutex<Option<String>> = Mutex::new(None);

/// The FMU's last log message since the previous call (the reason of a failed call).
pub fn take_last_fmu_message() -> Option<String> {
    LAST_FMU_MESSAGE.lock().unwrap_or_else(|p| p.into_inner()).take()
}

struct Sink {
    node: &'static str,
}

impl log::Log for Sink {
    fn enabled(&self, m: &log::Metadata) -> bool {
        m.level() <= log::Level::Info
    }

    fn log(&self, r: &log::Record) {
        let from_fmu = r.module_path() == Some("fmu");
        if !(from_fmu || r.level() <= log::Level::Warn) {
            return;
        }
        if from_fmu {
            *LAST_FMU_MESSAGE.lock().unwrap_or_else(|p| p.into_inner()) = Some(r.args().to_string());
        }
        let source = if from_fmu { format!("fmu {}", r.target()) } else { r.target().to_string() };
        eprintln!("[{} {} {}] {}", self.node, r.level(), source, r.args());
    }

    fn flush(&self) {}
}

/// Installs the sink once per process (later calls are ignored).
pub fn install(node: &'static str) {
    let sink: &'static Sink = Box::leak(Box::new(Sink { node }));
    if log::set_logger(sink).is_ok() {
        log::set_max_level(log::LevelFilter::Info);
    }
}
