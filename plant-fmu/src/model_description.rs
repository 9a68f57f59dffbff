//! modelDescription.xml, generated from the variable table and the model's own start values, and
//! the instantiationToken, which is a hash of that XML: change a variable and the token changes.

use crate::fmi::instance::LOG_CATEGORIES;
use crate::fmi::Model;
use crate::model::Quadrotor;
use crate::variables::{by_var, type_of_unit, Causality, Initial, ValueType, Variability, Variable, STATES, UNITS, VARIABLES};
use std::fmt::Write;
use std::sync::OnceLock;

const TOKEN_PLACEHOLDER: &str = "@TOKEN@";

/// The XML as shipped in the FMU.
pub fn xml() -> String {
    static XML: OnceLock<String> = OnceLock::new();
    XML.get_or_init(|| {
        let body = render(TOKEN_PLACEHOLDER);
        body.replace(TOKEN_PLACEHOLDER, &token_of(&body))
    })
    .clone()
}

pub fn instantiation_token() -> String {
    static TOKEN: OnceLock<String> = OnceLock::new();
    TOKEN.get_or_init(|| token_of(&render(TOKEN_PLACEHOLDER))).clone()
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

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Shortest text that parses back to the same f64.
fn number(v: f64) -> String {
    format!("{v:?}")
}

fn start_value(model: &Quadrotor, var: &Variable) -> Option<String> {
    if !(var.has_start() || var.causality == Causality::Input) {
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
    }
}

fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Independent => "independent",
        Causality::Input => "input",
        Causality::Output => "output",
        Causality::Parameter => "parameter",
        Causality::CalculatedParameter => "calculatedParameter",
        Causality::Local => "local",
    }
}

fn variability(v: Variability) -> &'static str {
    match v {
        Variability::Fixed => "fixed",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

fn render(token: &str) -> String {
    let model = Quadrotor::default();
    let id = Quadrotor::MODEL_IDENTIFIER;
    let step = model.internal_step;
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="3.0" modelName="{id}" description="Quadrotor UAV plant: full nonlinear model of Fuzzy PID-Type ILC for Quadrotor UAV, eqs 5-7 (rotor speeds in, rigid-body state out)" generationTool="quadhil plant-fmu {ver}" version="{ver}" instantiationToken="{token}" variableNamingConvention="flat">"#,
        ver = env!("CARGO_PKG_VERSION"),
    );
    let caps = r#"needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false" canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false" providesAdjointDerivatives="false" providesPerElementDependencies="false""#;
    let _ = writeln!(x, r#"  <ModelExchange modelIdentifier="{id}" {caps} needsCompletedIntegratorStep="false" providesEvaluateDiscreteStates="false"/>"#);
    let _ = writeln!(
        x,
        r#"  <CoSimulation modelIdentifier="{id}" {caps} canHandleVariableCommunicationStepSize="true" fixedInternalStepSize="{}" maxOutputDerivativeOrder="0" providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false" providesEvaluateDiscreteStates="false"/>"#,
        number(step)
    );
    let _ = writeln!(x, "  <UnitDefinitions>");
    for (name, _, [kg, m, s, rad]) in UNITS {
        let mut base = String::new();
        for (k, e) in [("kg", kg), ("m", m), ("s", s), ("rad", rad)] {
            if *e != 0 {
                let _ = write!(base, r#" {k}="{e}""#);
            }
        }
        let _ = writeln!(x, r#"    <Unit name="{}"><BaseUnit{base}/></Unit>"#, escape(name));
    }
    let _ = writeln!(x, "  </UnitDefinitions>");
    let _ = writeln!(x, "  <TypeDefinitions>");
    for (unit, type_name, _) in UNITS {
        let _ = writeln!(x, r#"    <Float64Type name="{type_name}" quantity="{type_name}" unit="{}"/>"#, escape(unit));
    }
    let _ = writeln!(x, "  </TypeDefinitions>");
    let _ = writeln!(x, "  <LogCategories>");
    for (name, description) in LOG_CATEGORIES {
        let _ = writeln!(x, r#"    <Category name="{name}" description="{}"/>"#, escape(description));
    }
    let _ = writeln!(x, "  </LogCategories>");
    let _ = writeln!(x, r#"  <DefaultExperiment startTime="0" stopTime="45" stepSize="{}"/>"#, number(step));
    let _ = writeln!(x, "  <ModelVariables>");
    for var in VARIABLES {
        write_variable(&mut x, &model, var);
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    for var in VARIABLES.iter().filter(|v| v.causality == Causality::Output) {
        let _ = writeln!(x, r#"    <Output valueReference="{}"/>"#, var.vr);
    }
    for (_, derivative) in STATES {
        if let Some(d) = by_var(derivative) {
            let _ = writeln!(x, r#"    <ContinuousStateDerivative valueReference="{}"/>"#, d.vr);
        }
    }
    for var in initial_unknowns() {
        let _ = writeln!(x, r#"    <InitialUnknown valueReference="{}"/>"#, var.vr);
    }
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}

fn write_variable(x: &mut String, model: &Quadrotor, var: &Variable) {
    let tag = match var.value_type {
        ValueType::Float64 => "Float64",
        ValueType::Boolean => "Boolean",
    };
    let mut attrs = format!(
        r#"name="{}" valueReference="{}" description="{}" causality="{}" variability="{}""#,
        escape(var.name),
        var.vr,
        escape(var.description),
        causality(var.causality),
        variability(var.variability)
    );
    if let Some(declared) = var.unit.and_then(type_of_unit) {
        let _ = write!(attrs, r#" declaredType="{declared}""#);
    }
    if let Some(start) = start_value(model, var) {
        let _ = write!(attrs, r#" start="{start}""#);
    }
    if let Some(of) = var.derivative_of.and_then(by_var) {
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
fn initial_unknowns() -> Vec<&'static Variable> {
    let mut out: Vec<&'static Variable> = VARIABLES
        .iter()
        .filter(|v| {
            let calculated = v.initial == Some(Initial::Calculated);
            let is_state_or_derivative = STATES.iter().any(|(s, d)| *s == v.var || *d == v.var);
            (v.causality == Causality::Output && calculated)
                || v.causality == Causality::CalculatedParameter
                || (calculated && is_state_or_derivative)
        })
        .collect();
    out.sort_by_key(|v| v.vr);
    out.dedup_by_key(|v| v.vr);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_is_stable_and_embedded() {
        let x = xml();
        assert!(x.contains(&instantiation_token()));
        assert!(!x.contains(TOKEN_PLACEHOLDER));
        assert_eq!(token_of("a"), token_of("a"));
        assert_ne!(token_of("a"), token_of("b"));
    }

    #[test]
    fn every_variable_appears_with_its_value_reference() {
        let x = xml();
        for v in VARIABLES {
            assert!(x.contains(&format!(r#"name="{}" valueReference="{}""#, v.name, v.vr)), "{}", v.name);
        }
    }
}
