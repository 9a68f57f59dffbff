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
    ("providesEvaluateDiscreteStates", "discrete states are only evaluated by fmi3UpdateDiscreteStates (providesEvaluateDiscreteStates = false)"),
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

/// The FMI 3.0 XML as shipped in the FMU.
pub fn xml<M: Model>() -> &'static str {
    cached::<M>("xml", || render::<M>(TOKEN_PLACEHOLDER).replace(TOKEN_PLACEHOLDER, instantiation_token::<M>()))
}

/// The FMI 2.0 modelDescription.xml of the same model: the same variables, units, value
/// references and dependencies, with the token as its guid (so one binary serves both
/// versions). FMI 2.0 has no arrays: a table with an array variable is refused.
pub fn xml2<M: Model>() -> Result<&'static str, String> {
    if let Some(v) = M::variables().iter().find(|v| v.is_array()) {
        return Err(format!("{} is an array of {}; FMI 2.0 has scalar variables only", v.name, v.len));
    }
    if let Some(v) = M::variables().iter().find(|v| fmi2_type(v.value_type).is_none()) {
        return Err(format!("{} is {}, which FMI 2.0 has no type for", v.name, v.value_type.xml_name()));
    }
    Ok(cached::<M>("xml2", || render2::<M>(instantiation_token::<M>())))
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

/// The XML as packaged: `xml` with `generationDateAndTime` after its generationTool. The date is
/// the packaging time, not part of the XML the token hashes (a binary computes its token from
/// the XML without it, so FMUs packaged at different times of one build stay the same model).
pub fn with_generation_date(xml: &str, date: &str) -> String {
    xml.replacen(" generationTool=", &format!(r#" generationDateAndTime="{}" generationTool="#, escape(date)), 1)
}

/// Seconds since the Unix epoch as the xs:dateTime FMI asks for, in UTC: `2026-12-24T01:40:00Z`.
pub fn utc_date_time(unix_seconds: u64) -> String {
    let days = (unix_seconds / 86_400) as i64;
    let rem = unix_seconds % 86_400;
    // Howard Hinnant's civil-from-days: the proleptic Gregorian date of a day count.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem / 60 % 60, rem % 60)
}

/// The model's variables as Markdown tables for its documentation page, from the same table
/// the XML comes from: every variable (value reference, causality, variability, unit and the
/// display unit importers show, start, declared range, description), then the continuous
/// states in the order of fmi3GetContinuousStates with their derivatives. FMI 2.0's page
/// (`fmi2`) leaves the independent variable out, as its XML does.
pub fn variables_markdown<M: Model>(fmi2: bool) -> String {
    let model = M::default();
    let table = M::variables();
    let cell = |s: &str| s.replace('|', "\\|");
    let mut x =
        String::from("| name | vr | causality | variability | unit (shown in) | start | min | max | description |\n|---|---|---|---|---|---|---|---|---|\n");
    for var in table.iter().filter(|v| !(fmi2 && v.causality == Causality::Independent)) {
        let unit = var.unit.and_then(|u| M::units().iter().find(|x| x.name == u));
        let shown = var.display_unit.or_else(|| unit.and_then(|u| u.displays.first().map(|(name, _)| *name)));
        let unit_cell = match (var.unit, shown) {
            (Some(u), Some(d)) => format!("{u} ({d})"),
            (Some(u), None) => u.to_string(),
            _ => String::new(),
        };
        let (min, max) = var.range.map_or((String::new(), String::new()), |(a, b)| (number(a), number(b)));
        let _ = writeln!(
            x,
            "| `{}` | {} | {} | {} | {} | {} | {min} | {max} | {} |",
            var.name,
            var.vr,
            var.causality.xml_name(),
            var.variability.xml_name(),
            cell(&unit_cell),
            start_value(&model, var).unwrap_or_default(),
            cell(var.description)
        );
    }
    x.push_str("\n| index | continuous state | its derivative |\n|---|---|---|\n");
    let mut index = 0;
    for derivative in table.iter().filter(|v| v.is_state_derivative()) {
        if let Some(state) = table.iter().find(|v| Some(v.key) == derivative.derivative_of) {
            let _ = writeln!(x, "| {index} | `{}` | `{}` |", state.name, derivative.name);
            index += state.len;
        }
    }
    x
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
        r#"<fmiModelDescription fmiVersion="3.0" modelName="{id}" description="{}" author="{}" copyright="{}" license="{}" generationTool="{}" version="{}" instantiationToken="{token}" variableNamingConvention="flat">"#,
        escape(info.description),
        escape(info.author),
        escape(info.copyright),
        escape(info.license),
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
    write_units_to_experiment::<M>(&mut x, |name, q, unit, display| format!(r#"<Float64Type name="{name}" quantity="{q}" unit="{unit}"{display}/>"#));
    let _ = writeln!(x, "  <ModelVariables>");
    for var in M::variables() {
        write_variable(&mut x, &model, var);
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    let table = M::variables();
    let dependencies = |var: &Variable<M::Key>| match M::dependencies(var) {
        None => String::new(),
        Some(keys) => {
            let vrs: Vec<String> = keys.iter().filter_map(|k| table.iter().find(|v| v.key == *k)).map(|v| v.vr.to_string()).collect();
            format!(r#" dependencies="{}""#, vrs.join(" "))
        }
    };
    for var in table.iter().filter(|v| v.causality == Causality::Output) {
        let _ = writeln!(x, r#"    <Output valueReference="{}"{}/>"#, var.vr, dependencies(var));
    }
    for d in table.iter().filter(|v| v.is_state_derivative()) {
        let _ = writeln!(x, r#"    <ContinuousStateDerivative valueReference="{}"{}/>"#, d.vr, dependencies(d));
    }
    for var in initial_unknowns(table) {
        let _ = writeln!(x, r#"    <InitialUnknown valueReference="{}"/>"#, var.vr);
    }
    if caps.model_exchange {
        for var in table.iter().filter(|v| v.event_indicator) {
            let _ = writeln!(x, r#"    <EventIndicator valueReference="{}"{}/>"#, var.vr, dependencies(var));
        }
    }
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}

/// The FMI 2.0 type element of a value type.
fn fmi2_type(t: ValueType) -> Option<&'static str> {
    match t {
        ValueType::Float64 => Some("Real"),
        ValueType::Int32 => Some("Integer"),
        ValueType::Boolean => Some("Boolean"),
        ValueType::String => Some("String"),
        _ => None,
    }
}

fn render2<M: Model>(guid: &str) -> String {
    let model = M::default();
    let info = M::INFO;
    let caps = M::CAPABILITIES;
    let id = info.identifier;
    // The independent variable is optional in FMI 2.0 and left out: FMI Library (OSP libcosim's
    // parser) reports an error for an independent variable without a start value, which 2.0 forbids.
    let table: Vec<&Variable<M::Key>> = M::variables().iter().filter(|v| v.causality != Causality::Independent).collect();
    let table = table.as_slice();
    let indicators = table.iter().filter(|v| v.event_indicator).count();
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="2.0" modelName="{id}" guid="{guid}" description="{}" author="{}" copyright="{}" license="{}" generationTool="{}" version="{}" variableNamingConvention="flat" numberOfEventIndicators="{indicators}">"#,
        escape(info.description),
        escape(info.author),
        escape(info.copyright),
        escape(info.license),
        escape(info.generation_tool),
        escape(info.version),
    );
    // The memory callbacks are never used: Rust allocates for itself.
    let common = format!(
        r#"needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="{}" canSerializeFMUstate="{}" providesDirectionalDerivative="false""#,
        flag(caps.can_get_and_set_fmu_state),
        flag(caps.can_serialize_fmu_state),
    );
    if caps.model_exchange {
        let _ = writeln!(x, r#"  <ModelExchange modelIdentifier="{id}" {common} completedIntegratorStepNotNeeded="true"/>"#);
    }
    if caps.co_simulation {
        let _ = writeln!(
            x,
            r#"  <CoSimulation modelIdentifier="{id}" {common} canHandleVariableCommunicationStepSize="{}" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"/>"#,
            flag(caps.can_handle_variable_communication_step_size),
        );
    }
    write_units_to_experiment::<M>(&mut x, |name, q, unit, display| {
        format!(r#"<SimpleType name="{name}"><Real quantity="{q}" unit="{unit}"{display}/></SimpleType>"#)
    });
    // FMI 2.0 refers to variables by their 1-based position in ModelVariables.
    let index = |k: &M::Key| table.iter().position(|v| v.key == *k).map(|i| i + 1);
    let _ = writeln!(x, "  <ModelVariables>");
    for var in table {
        let mut attrs = identity_attributes(var);
        // FMI 2.0: inputs and the independent variable carry no initial attribute.
        if !matches!(var.causality, Causality::Input | Causality::Independent) {
            match var.initial {
                Some(Initial::Exact) => attrs.push_str(r#" initial="exact""#),
                Some(Initial::Calculated) => attrs.push_str(r#" initial="calculated""#),
                None => {}
            }
        }
        let mut typed = value_attributes(&model, var);
        if let Some(i) = var.derivative_of.as_ref().and_then(index) {
            let _ = write!(typed, r#" derivative="{i}""#);
        }
        let tag = fmi2_type(var.value_type).unwrap_or("Real");
        let _ = writeln!(x, r#"    <ScalarVariable {attrs}><{tag}{typed}/></ScalarVariable>"#);
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let unknown = |var: &Variable<M::Key>, with_dependencies: bool| {
        let i = index(&var.key).unwrap_or(0);
        let deps = if with_dependencies { M::dependencies(var) } else { None };
        match deps {
            None => format!(r#"      <Unknown index="{i}"/>"#),
            Some(keys) => {
                let mut at: Vec<usize> = keys.iter().filter_map(index).collect();
                at.sort_unstable();
                let list: Vec<String> = at.iter().map(|i| i.to_string()).collect();
                format!(r#"      <Unknown index="{i}" dependencies="{}"/>"#, list.join(" "))
            }
        }
    };
    let _ = writeln!(x, "  <ModelStructure>");
    let outputs: Vec<_> = table.iter().filter(|v| v.causality == Causality::Output).collect();
    if !outputs.is_empty() {
        let _ = writeln!(x, "    <Outputs>");
        for var in outputs {
            let _ = writeln!(x, "{}", unknown(var, true));
        }
        let _ = writeln!(x, "    </Outputs>");
    }
    let derivatives: Vec<_> = table.iter().filter(|v| v.is_state_derivative()).collect();
    if !derivatives.is_empty() {
        let _ = writeln!(x, "    <Derivatives>");
        for var in derivatives {
            let _ = writeln!(x, "{}", unknown(var, true));
        }
        let _ = writeln!(x, "    </Derivatives>");
    }
    let mut initial: Vec<_> = initial_unknowns(M::variables());
    initial.sort_by_key(|v| index(&v.key));
    if !initial.is_empty() {
        let _ = writeln!(x, "    <InitialUnknowns>");
        for var in initial {
            let _ = writeln!(x, "{}", unknown(var, false));
        }
        let _ = writeln!(x, "    </InitialUnknowns>");
    }
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}

/// UnitDefinitions, TypeDefinitions (one type per unit, written by `type_element` from the
/// escaped quantity, unit and displayUnit attribute: the versions differ only there),
/// LogCategories and DefaultExperiment: the same in FMI 2.0 and 3.0.
fn write_units_to_experiment<M: Model>(x: &mut String, type_element: impl Fn(&str, &str, &str, &str) -> String) {
    let units = M::units();
    if !units.is_empty() {
        let _ = writeln!(x, "  <UnitDefinitions>");
        for u in units {
            let _ = writeln!(x, "{}", unit_element(u));
        }
        let _ = writeln!(x, "  </UnitDefinitions>");
        let _ = writeln!(x, "  <TypeDefinitions>");
        for u in units {
            // One type per display unit (the first named after the quantity): a variable picks
            // its display unit by its declared type, which every importer reads (the `fmi`
            // crate refuses a displayUnit attribute on the variable itself).
            for k in 0..u.displays.len().max(1) {
                let display = u.displays.get(k).map_or(String::new(), |(name, _)| format!(r#" displayUnit="{}""#, escape(name)));
                let _ = writeln!(x, "    {}", type_element(&escape(&type_name(u, k)), &escape(u.quantity), &escape(u.name), &display));
            }
        }
        let _ = writeln!(x, "  </TypeDefinitions>");
    }
    let _ = writeln!(x, "  <LogCategories>");
    for (name, description) in LOG_CATEGORIES {
        let _ = writeln!(x, r#"    <Category name="{name}" description="{}"/>"#, escape(description));
    }
    let _ = writeln!(x, "  </LogCategories>");
    let e = M::INFO.default_experiment;
    let _ = writeln!(x, r#"  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"/>"#, number(e.start_time), number(e.stop_time), number(e.step_size));
}

/// The declared type of `unit` shown in its `k`-th display unit: the quantity's name for the
/// first, `<quantity>_<display unit>` (non-alphanumerics as `_`) for the others.
fn type_name(unit: &crate::variable::Unit, k: usize) -> String {
    match unit.displays.get(k) {
        Some((display, _)) if k > 0 => format!("{}_{}", unit.quantity, display.replace(|c: char| !c.is_ascii_alphanumeric(), "_")),
        _ => unit.quantity.to_string(),
    }
}

/// A `<Unit>` element with its base-unit exponents and display unit (the same in FMI 2.0 and 3.0).
fn unit_element(u: &crate::variable::Unit) -> String {
    let mut base = String::new();
    for (k, e) in [("kg", u.kg), ("m", u.m), ("s", u.s), ("rad", u.rad)] {
        if e != 0 {
            let _ = write!(base, r#" {k}="{e}""#);
        }
    }
    let display: String = u.displays.iter().map(|(name, factor)| format!(r#"<DisplayUnit name="{}" factor="{}"/>"#, escape(name), number(*factor))).collect();
    format!(r#"    <Unit name="{}"><BaseUnit{base}/>{display}</Unit>"#, escape(u.name))
}

/// name, valueReference, description, causality, variability: the same in FMI 2.0 and 3.0.
fn identity_attributes<K>(var: &Variable<K>) -> String {
    format!(
        r#"name="{}" valueReference="{}" description="{}" causality="{}" variability="{}""#,
        escape(var.name),
        var.vr,
        escape(var.description),
        var.causality.xml_name(),
        var.variability.xml_name()
    )
}

/// declaredType, min, max, start (each with a leading space): the same in FMI 2.0 and 3.0.
fn value_attributes<M: Model>(model: &M, var: &Variable<M::Key>) -> String {
    let mut attrs = String::new();
    if let Some(unit) = var.unit.and_then(|u| M::units().iter().find(|x| x.name == u)) {
        let k = var.display_unit.and_then(|d| unit.displays.iter().position(|(name, _)| *name == d)).unwrap_or(0);
        let _ = write!(attrs, r#" declaredType="{}""#, escape(&type_name(unit, k)));
    }
    if let Some((min, max)) = var.range {
        let _ = write!(attrs, r#" min="{}" max="{}""#, number(min), number(max));
    }
    if let Some(start) = start_value(model, var) {
        let _ = write!(attrs, r#" start="{start}""#);
    }
    attrs
}

fn write_variable<M: Model>(x: &mut String, model: &M, var: &Variable<M::Key>) {
    let tag = var.value_type.xml_name();
    let mut attrs = identity_attributes(var);
    attrs.push_str(&value_attributes(model, var));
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

/// The value references `vr` depends on (fmi3GetVariableDependencies), if its dependencies are
/// declared.
pub fn dependency_vrs<M: Model>(vr: u32) -> Result<Vec<u32>, String> {
    let table = M::variables();
    let var = table.iter().find(|v| v.vr == vr).ok_or_else(|| format!("unknown value reference {vr}"))?;
    let keys = M::dependencies(var).ok_or_else(|| format!("{} has no declared dependencies (it may depend on every input and state)", var.name))?;
    keys.iter().map(|k| table.iter().find(|v| v.key == *k).map(|v| v.vr).ok_or_else(|| format!("{}: a dependency names no variable", var.name))).collect()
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
        if let Some(d) = a.display_unit {
            let unit = a.unit.and_then(|u| M::units().iter().find(|x| x.name == u));
            if !unit.is_some_and(|u| u.displays.iter().any(|(name, _)| *name == d)) {
                return Err(format!("{}: display unit {d} is not one of its unit's", a.name));
            }
        }
        if let Some(k) = a.derivative_of {
            if !table.iter().any(|v| v.key == k) {
                return Err(format!("{}: derivative of a key that no variable has", a.name));
            }
        }
    }
    for var in table {
        for k in M::dependencies(var).unwrap_or_default() {
            let known = table.iter().find(|v| v.key == k).ok_or_else(|| format!("{}: a dependency names no variable", var.name))?;
            if !(known.causality == Causality::Input || known.is_state(table)) {
                return Err(format!("{} depends on {}, which is neither an input nor a continuous state", var.name, known.name));
            }
        }
        if var.event_indicator && !(var.value_type == ValueType::Float64 && var.variability == crate::Variability::Continuous) {
            return Err(format!("{}: an event indicator must be a continuous Float64", var.name));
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
