//! The variable descriptor a model's table is made of. The table is the one place a variable is
//! defined: value access, the checks and modelDescription.xml all read it.

/// FMI 3.0 variable types. The layer moves values of every type; a model declares variables of
/// the types its `Model` implementation reads and writes (Float64 and Boolean today).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ValueType {
    Float32,
    Float64,
    Int8,
    UInt8,
    Int16,
    UInt16,
    Int32,
    UInt32,
    Int64,
    UInt64,
    Boolean,
    String,
    Binary,
    Clock,
}

impl ValueType {
    /// fmi3Get<Name> or fmi3Set<Name>: a static name, since every call of a run needs one.
    pub fn fmi3_accessor(self, set: bool) -> &'static str {
        macro_rules! names {
            ($($v:ident),*) => {
                match (self, set) {
                    $((ValueType::$v, false) => concat!("fmi3Get", stringify!($v)), (ValueType::$v, true) => concat!("fmi3Set", stringify!($v)),)*
                }
            };
        }
        names!(Float32, Float64, Int8, UInt8, Int16, UInt16, Int32, UInt32, Int64, UInt64, Boolean, String, Binary, Clock)
    }

    /// The element name in modelDescription.xml (and in fmi3Get<Name>).
    pub fn xml_name(self) -> &'static str {
        match self {
            ValueType::Float32 => "Float32",
            ValueType::Float64 => "Float64",
            ValueType::Int8 => "Int8",
            ValueType::UInt8 => "UInt8",
            ValueType::Int16 => "Int16",
            ValueType::UInt16 => "UInt16",
            ValueType::Int32 => "Int32",
            ValueType::UInt32 => "UInt32",
            ValueType::Int64 => "Int64",
            ValueType::UInt64 => "UInt64",
            ValueType::Boolean => "Boolean",
            ValueType::String => "String",
            ValueType::Binary => "Binary",
            ValueType::Clock => "Clock",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    Independent,
    Input,
    Output,
    Parameter,
    CalculatedParameter,
    Local,
}

impl Causality {
    pub fn xml_name(self) -> &'static str {
        match self {
            Causality::Independent => "independent",
            Causality::Input => "input",
            Causality::Output => "output",
            Causality::Parameter => "parameter",
            Causality::CalculatedParameter => "calculatedParameter",
            Causality::Local => "local",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variability {
    Fixed,
    Discrete,
    Continuous,
}

impl Variability {
    pub fn xml_name(self) -> &'static str {
        match self {
            Variability::Fixed => "fixed",
            Variability::Discrete => "discrete",
            Variability::Continuous => "continuous",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Initial {
    Exact,
    Calculated,
}

/// One variable. `K` is the model's own name for it (e.g. an enum of quantities): the layer only
/// compares keys, to find a derivative's state; the model matches on them.
#[derive(Clone, Copy, Debug)]
pub struct Variable<K: 'static> {
    pub key: K,
    pub vr: u32,
    pub name: &'static str,
    pub value_type: ValueType,
    /// Number of elements: 1 for a scalar, otherwise a 1-D array of this length.
    pub len: usize,
    pub causality: Causality,
    pub variability: Variability,
    /// None where FMI forbids the attribute (the independent variable).
    pub initial: Option<Initial>,
    /// A unit of the model's `units()` table.
    pub unit: Option<&'static str>,
    pub description: &'static str,
    /// For a continuous state's derivative: the key of the state it is the derivative of. The
    /// table order of the derivatives is the order of the continuous state vector.
    pub derivative_of: Option<K>,
    /// Inclusive [min, max] of every element (Float64): declared in modelDescription.xml and
    /// enforced on every set by the layer ([`Variable::check_range`]).
    pub range: Option<(f64, f64)>,
    /// A Model Exchange event indicator (Float64, continuous): an event happens where it
    /// crosses zero. The table order of the indicators is the order of the indicator vector.
    pub event_indicator: bool,
    /// The display unit importers show it in, when not its unit's first (one of the unit's
    /// `displays`: rotor speeds in rpm where body rates, of the same unit, show in deg/s).
    pub display_unit: Option<&'static str>,
}

impl<K: Copy + PartialEq> Variable<K> {
    /// The same variable, shown in another of its unit's display units.
    pub const fn shown_in(mut self, display_unit: &'static str) -> Variable<K> {
        self.display_unit = Some(display_unit);
        self
    }

    /// The same variable with a declared and enforced range.
    pub const fn ranged(mut self, min: f64, max: f64) -> Variable<K> {
        self.range = Some((min, max));
        self
    }

    /// The same variable, declared an event indicator.
    pub const fn event_indicator(mut self) -> Variable<K> {
        self.event_indicator = true;
        self
    }

    /// Refuses values outside the declared range (NaN included), naming the variable and range.
    pub fn check_range(&self, values: &[f64]) -> Result<(), String> {
        let Some((min, max)) = self.range else { return Ok(()) };
        match values.iter().enumerate().find(|(_, v)| !(**v >= min && **v <= max)) {
            None => Ok(()),
            Some((i, v)) => {
                let at = if self.len > 1 { format!("[{i}]") } else { String::new() };
                let unit = self.unit.map_or(String::new(), |u| format!(" {u}"));
                Err(format!("{}{at} = {v:?} is outside its range [{min:?}, {max:?}]{unit}", self.name))
            }
        }
    }

    pub fn is_array(&self) -> bool {
        self.len > 1
    }

    /// Whether the model carries a start value for it (FMI: exact initial, or an input).
    pub fn has_start(&self) -> bool {
        self.initial == Some(Initial::Exact) || self.causality == Causality::Input
    }

    pub fn is_state_derivative(&self) -> bool {
        self.derivative_of.is_some()
    }

    /// A continuous state: some variable of `table` is its derivative.
    pub fn is_state(&self, table: &[Variable<K>]) -> bool {
        table.iter().any(|d| d.derivative_of == Some(self.key))
    }
}

/// A unit: its name, the Float64Type that carries it (FMI 3 importers such as the `fmi` crate
/// read units from declared types), and its SI base-unit exponents.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unit {
    pub name: &'static str,
    pub quantity: &'static str,
    pub kg: i32,
    pub m: i32,
    pub s: i32,
    pub rad: i32,
    /// How importers may show it: display units' names and factors (display = factor x value),
    /// e.g. deg for rad. The first is the default; a variable may name another
    /// ([`Variable::shown_in`]).
    pub displays: &'static [(&'static str, f64)],
}

impl Unit {
    pub const fn new(name: &'static str, quantity: &'static str) -> Unit {
        Unit { name, quantity, kg: 0, m: 0, s: 0, rad: 0, displays: &[] }
    }
    pub const fn display(self, displays: &'static [(&'static str, f64)]) -> Unit {
        Unit { displays, ..self }
    }
    pub const fn kg(self, e: i32) -> Unit {
        Unit { kg: e, ..self }
    }
    pub const fn m(self, e: i32) -> Unit {
        Unit { m: e, ..self }
    }
    pub const fn s(self, e: i32) -> Unit {
        Unit { s: e, ..self }
    }
    pub const fn rad(self, e: i32) -> Unit {
        Unit { rad: e, ..self }
    }
}
