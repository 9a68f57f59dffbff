//! modelDescription.xml, generated from a model's variable table, units, info, capabilities and
//! start values, and the instantiation token, a hash of that XML: change a variable and the
//! token changes, so an old binary refuses a new XML and the other way round.

use crate::instance::LOG_CATEGORIES;
use crate::model::Model;
use crate::variable::{Causality, Initial, ValueType, Variable};
use std::any::TypeId;
use std::collections::HashMap;
use std::fmt::Write;
use std::sync::{Mutex, OnceLock};

/// What the layer never offers, whatever the model: each is declared false in the XML and the
/// functions behind it refuse with the reason given here.
pub const NEVER_OFFERED: &[(&str, &str)] = &[
    ("providesDirectionalDerivatives", "directional derivatives are not provided (providesDirectionalDerivatives = false)"),
    ("providesAdjointDerivatives", "adjoint derivatives are not provided (providesAdjointDerivatives = false)"),
    ("providesPerElementDependencies", "variable dependencies are not provided per element (providesPerElementDependencies = false)"),
    ("providesEvaluateDiscreteStates", "providesEvaluateDiscreteStates = false: this FMU has no discrete states"),
    ("providesIntermediateUpdate", "intermediate variables are not provided by this FMU (providesIntermediateUpdate = false)"),
    ("canReturnEarlyAfterIntermediateUpdate", "early return is not offered (canReturnEarlyAfterIntermediateUpdate = false)"),
    ("hasEventMode", "Co-Simulation event mode is not offered (hasEventMode = false); the instance is in step mode after initialization"),
];

/// The refusal text of a NEVER_OFFERED attribute.
pub fn why_not(attribute: &str) -> &'static str {
    NEVER_OFFERED.iter().find(|(a, _)| *a == attribute).map_or("not offered by this FMU", |(_, why)| why)
}

const TOKEN_PLACEHOLDER: &str = "@TOKEN@";

/// One cached string per model type and slot (a `static` in a generic function would be shared
/// by all models). `make` runs without the lock held: the XML's maker asks for the token.
fn cached<M: 'static>(slot: &'static str, make: impl FnOnce() -> String) -> &'static str {
    static CACHE: OnceLock<Mutex<HashMap<(TypeId, &'static str), &'static str>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    let key = (TypeId::of::<M>(), slot);
    let lock = || cache.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(s) = lock().get(&key) {
        return s;
    }
    let made = make();
    // Leaked once per model type and slot: a handful of strings for the life of the process.
    lock().entry(key).or_insert_with(|| Box::leak(made.into_boxed_str()))
}

/// The XML as shipped in the FMU.
pub fn xml<M: Model>() -> &'static str {
    cached::<M>("xml", || render::<M>(TOKEN_PLACEHOLDER).replace(TOKEN_PLACEHOLDER, instantiation_token::<M>()))
}

pub fn instantiation_token<M: Model>() -> &'static str {
    cached::<M>("token", || token_of(&render::<M>(TOKEN_PLACEHOLDER)))
}

/// 128-bit FNV-1a of the XML, formatted like a GUID (what FMI tools expect to see).
fn token_of(text: &str) -> String {
    let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
    for b in text.bytes() {
        h ^= u128::from(b);
        h = h.wrapping_mul(0x0000000001000000000000000000013B);
    }
    let s = format!("{h:032x}");
    format!("{{{}-{}-{}-{}-{}}}", &s[0..8], &s[8..12], &s[12..16], &s[16..20], &s[20..32])
}

pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Shortest text that parses back to the same f64.
fn number(v: f64) -> String {
    format!("{v:?}")
}

fn flag(b: bool) -> &'static str {
    if b {
        "true"
    } else {
        "false"
    }
}

fn start_value<M: Model>(model: &M, var: &Variable<M::Key>) -> Option<String> {
    if !var.has_start() {
        return None;
    }
    match var.value_type {
        ValueType::Float64 => {
            let mut vals = vec![0.0; var.len];
            model.get_float64(var, &mut vals).ok()?;
            Some(vals.iter().map(|v| number(*v)).collect::<Vec<_>>().join(" "))
        }
        ValueType::Boolean => {
            let mut vals = vec![false; var.len];
            model.get_boolean(var, &mut vals).ok()?;
            Some(vals.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(" "))
        }
        _ => None,
    }
}

fn never(attributes: &[&str]) -> String {
    attributes.iter().map(|a| format!(r#" {a}="false""#)).collect()
}

fn render<M: Model>(token: &str) -> String {
    let model = M::default();
    let info = M::INFO;
    let caps = M::CAPABILITIES;
    let id = info.identifier;
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="3.0" modelName="{id}" description="{}" generationTool="{}" version="{}" instantiationToken="{token}" variableNamingConvention="flat">"#,
        escape(info.description),
        escape(info.generation_tool),
        escape(info.version),
    );
    let common = format!(
        r#"needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false" canGetAndSetFMUState="{}" canSerializeFMUState="{}"{}"#,
        flag(caps.can_get_and_set_fmu_state),
        flag(caps.can_serialize_fmu_state),
        never(&["providesDirectionalDerivatives", "providesAdjointDerivatives", "providesPerElementDependencies"]),
    );
    if caps.model_exchange {
        let _ = writeln!(
            x,
            r#"  <ModelExchange modelIdentifier="{id}" {common} needsCompletedIntegratorStep="false"{}/>"#,
            never(&["providesEvaluateDiscreteStates"])
        );
    }
    if caps.co_simulation {
        let fixed = model.fixed_internal_step().map_or(String::new(), |h| format!(r#" fixedInternalStepSize="{}""#, number(h)));
        let _ = writeln!(
            x,
            r#"  <CoSimulation modelIdentifier="{id}" {common} canHandleVariableCommunicationStepSize="{}"{fixed} maxOutputDerivativeOrder="0"{}/>"#,
            flag(caps.can_handle_variable_communication_step_size),
            never(&["providesIntermediateUpdate", "canReturnEarlyAfterIntermediateUpdate", "hasEventMode", "providesEvaluateDiscreteStates"]),
        );
    }
    let units = M::units();
    if !units.is_empty() {
        let _ = writeln!(x, "  <UnitDefinitions>");
        for u in units {
            let mut base = String::new();
            for (k, e) in [("kg", u.kg), ("m", u.m), ("s", u.s), ("rad", u.rad)] {
                if e != 0 {
                    let _ = write!(base, r#" {k}="{e}""#);
                }
            }
            let display = u.display.map_or(String::new(), |(name, factor)| format!(r#"<DisplayUnit name="{}" factor="{}"/>"#, escape(name), number(factor)));
            let _ = writeln!(x, r#"    <Unit name="{}"><BaseUnit{base}/>{display}</Unit>"#, escape(u.name));
        }
        let _ = writeln!(x, "  </UnitDefinitions>");
        let _ = writeln!(x, "  <TypeDefinitions>");
        for u in units {
            let display = u.display.map_or(String::new(), |(name, _)| format!(r#" displayUnit="{}""#, escape(name)));
            let _ = writeln!(x, r#"    <Float64Type name="{q}" quantity="{q}" unit="{}"{display}/>"#, escape(u.name), q = escape(u.quantity));
        }
        let _ = writeln!(x, "  </TypeDefinitions>");
    }
    let _ = writeln!(x, "  <LogCategories>");
    for (name, description) in LOG_CATEGORIES {
        let _ = writeln!(x, r#"    <Category name="{name}" description="{}"/>"#, escape(description));
    }
    let _ = writeln!(x, "  </LogCategories>");
    let e = info.default_experiment;
    let _ = writeln!(x, r#"  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"/>"#, number(e.start_time), number(e.stop_time), number(e.step_size));
    let _ = writeln!(x, "  <ModelVariables>");
    for var in M::variables() {
        write_variable(&mut x, &model, var);
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    let table = M::variables();
    for var in table.iter().filter(|v| v.causality == Causality::Output) {
        let _ = writeln!(x, r#"    <Output valueReference="{}"/>"#, var.vr);
    }
    for d in table.iter().filter(|v| v.is_state_derivative()) {
        let _ = writeln!(x, r#"    <ContinuousStateDerivative valueReference="{}"/>"#, d.vr);
    }
    for var in initial_unknowns(table) {
        let _ = writeln!(x, r#"    <InitialUnknown valueReference="{}"/>"#, var.vr);
    }
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}

fn write_variable<M: Model>(x: &mut String, model: &M, var: &Variable<M::Key>) {
    let tag = var.value_type.xml_name();
    let mut attrs = format!(
        r#"name="{}" valueReference="{}" description="{}" causality="{}" variability="{}""#,
        escape(var.name),
        var.vr,
        escape(var.description),
        var.causality.xml_name(),
        var.variability.xml_name()
    );
    if let Some(unit) = var.unit.and_then(|u| M::units().iter().find(|x| x.name == u)) {
        let _ = write!(attrs, r#" declaredType="{}""#, escape(unit.quantity));
    }
    if let Some((min, max)) = var.range {
        let _ = write!(attrs, r#" min="{}" max="{}""#, number(min), number(max));
    }
    if let Some(start) = start_value(model, var) {
        let _ = write!(attrs, r#" start="{start}""#);
    }
    if let Some(of) = var.derivative_of.and_then(|k| M::variables().iter().find(|v| v.key == k)) {
        let _ = write!(attrs, r#" derivative="{}""#, of.vr);
    }
    match var.initial {
        Some(Initial::Exact) if var.causality != Causality::Input => attrs.push_str(r#" initial="exact""#),
        Some(Initial::Calculated) => attrs.push_str(r#" initial="calculated""#),
        _ => {}
    }
    if var.is_array() {
        let _ = writeln!(x, r#"    <{tag} {attrs}><Dimension start="{}"/></{tag}>"#, var.len);
    } else {
        let _ = writeln!(x, r#"    <{tag} {attrs}/>"#);
    }
}

/// What FMI requires in InitialUnknowns: outputs and calculated parameters computed during
/// initialization, and the calculated states and derivatives.
fn initial_unknowns<K: Copy + PartialEq>(table: &'static [Variable<K>]) -> Vec<&'static Variable<K>> {
    let mut out: Vec<&'static Variable<K>> = table
        .iter()
        .filter(|v| {
            let calculated = v.initial == Some(Initial::Calculated);
            let state_or_derivative = v.is_state_derivative() || v.is_state(table);
            (v.causality == Causality::Output && calculated) || v.causality == Causality::CalculatedParameter || (calculated && state_or_derivative)
        })
        .collect();
    out.sort_by_key(|v| v.vr);
    out.dedup_by_key(|v| v.vr);
    out
}

/// Every check the layer can make of a model's table without running it; the model's tests
/// call this, so a bad table fails there and never reaches an importer.
pub fn check_table<M: Model>() -> Result<(), String> {
    let table = M::variables();
    for (i, a) in table.iter().enumerate() {
        for b in &table[i + 1..] {
            if a.vr == b.vr || a.name == b.name || a.key == b.key {
                return Err(format!("{} and {} share a value reference, name or key", a.name, b.name));
            }
        }
        if let Some(u) = a.unit {
            if !M::units().iter().any(|x| x.name == u) {
                return Err(format!("{}: unit {u} is not in the model's units()", a.name));
            }
        }
        if let Some(k) = a.derivative_of {
            if !table.iter().any(|v| v.key == k) {
                return Err(format!("{}: derivative of a key that no variable has", a.name));
            }
        }
    }
    let states: usize = table.iter().filter(|v| v.is_state(table)).map(|v| v.len).sum();
    if states != M::NUMBER_OF_STATES {
        return Err(format!("the table's continuous states have {states} elements, NUMBER_OF_STATES = {}", M::NUMBER_OF_STATES));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_is_a_hash() {
        assert_eq!(token_of("a"), token_of("a"));
        assert_ne!(token_of("a"), token_of("b"));
        assert_eq!(token_of("a").len(), 38);
    }
}
