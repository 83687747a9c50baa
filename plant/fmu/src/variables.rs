//! The FMU's variables and its modelDescription.xml, both generated from the wire contract's
//! field tables ([`shm_schema::fields`]).
//!
//! - Parameters (value references 1..): the cycle, the slice and the plant configuration.
//! - Inputs (100..): every signal field of [`shm_schema::ControlCommand`] (the header is the
//!   FMU's own: it stamps each command with the step it answers).
//! - Outputs (1000..): every field of [`shm_schema::PlantState`], header included, then two
//!   outputs the wire does not carry: the fuel used and the run's trace digest.
//!
//! Array fields are flattened into one scalar per element (`cmd.element_pressure_pa[0]`).

use std::fmt::Write as _;

use shm_schema::fields::{Field, FieldKind, CONTROL_COMMAND_FIELDS, PLANT_STATE_FIELDS};
use shm_schema::{SCHEMA_VERSION, STEP_S};

/// The FMU's model identifier: the shared library's name inside the FMU.
pub const MODEL_IDENTIFIER: &str = "hev_plant";

/// First value reference of the inputs.
pub const VR_INPUTS: u32 = 100;
/// First value reference of the outputs.
pub const VR_OUTPUTS: u32 = 1000;
/// Value reference of the fuel output.
pub const VR_FUEL_G: u32 = 2000;
/// Value reference of the trace-digest output.
pub const VR_TRACE_DIGEST: u32 = 2001;

/// FMI type of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    /// fmi3Float64.
    Float64,
    /// fmi3Int32.
    Int32,
    /// fmi3UInt32.
    UInt32,
    /// fmi3UInt64.
    UInt64,
    /// fmi3String.
    String,
}

impl VarType {
    fn of(kind: FieldKind) -> Self {
        match kind {
            FieldKind::F64 => Self::Float64,
            FieldKind::I32 => Self::Int32,
            FieldKind::U32 => Self::UInt32,
            FieldKind::U64 => Self::UInt64,
        }
    }

    /// The XML element name.
    pub fn element(self) -> &'static str {
        match self {
            Self::Float64 => "Float64",
            Self::Int32 => "Int32",
            Self::UInt32 => "UInt32",
            Self::UInt64 => "UInt64",
            Self::String => "String",
        }
    }
}

/// The FMU's parameters (fixed once initialization ends).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// `ftp72` (built in) or the path of a cycle CSV.
    Cycle,
    /// Slice start on the cycle, s.
    T0,
    /// Slice length, s; 0 runs to the cycle's end.
    Duration,
    /// Plant configuration folder or plant.toml; empty: the built-in one.
    PlantConfig,
}

/// Where a variable's value lives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Slot {
    /// A parameter.
    Param(Param),
    /// Element `index` of a [`shm_schema::ControlCommand`] field.
    Command(Field, usize),
    /// Element `index` of a [`shm_schema::PlantState`] field.
    State(Field, usize),
    /// Fuel used since the slice started, g.
    FuelG,
    /// The run's trace digest (hex), as `hil run` reports it.
    TraceDigest,
    /// Simulation time from the slice start, s (the independent variable).
    Time,
}

/// FMI causality.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// The independent variable (time).
    Independent,
    /// A parameter.
    Parameter,
    /// An input.
    Input,
    /// An output.
    Output,
}

/// One FMU variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    /// Value reference.
    pub vr: u32,
    /// Name.
    pub name: String,
    /// FMI type.
    pub ty: VarType,
    /// Causality.
    pub causality: Causality,
    /// Where the value lives.
    pub slot: Slot,
    /// Unit (empty: none).
    pub unit: &'static str,
    /// Smallest allowed value, if any.
    pub min: Option<f64>,
    /// Largest allowed value, if any.
    pub max: Option<f64>,
    /// Start value of a parameter or an input, as written in the XML.
    pub start: Option<String>,
    /// Description.
    pub description: String,
}

fn flatten(
    fields: &[Field],
    prefix: &str,
    vr0: u32,
    causality: Causality,
    skip_header: bool,
    slot: fn(Field, usize) -> Slot,
) -> Vec<Variable> {
    let mut out = Vec::new();
    let mut vr = vr0;
    for f in fields.iter().filter(|f| !(skip_header && f.header)) {
        for i in 0..f.len {
            let name = if f.len == 1 {
                format!("{prefix}.{}", f.name)
            } else {
                format!("{prefix}.{}[{i}]", f.name)
            };
            out.push(Variable {
                vr,
                name,
                ty: VarType::of(f.kind),
                causality,
                slot: slot(*f, i),
                unit: f.unit,
                min: f.min,
                max: f.max,
                start: (causality == Causality::Input).then(|| "0".to_string()),
                description: f.description.to_string(),
            });
            vr += 1;
        }
    }
    out
}

fn param(
    vr: u32,
    name: &str,
    ty: VarType,
    p: Param,
    unit: &'static str,
    start: &str,
    d: &str,
) -> Variable {
    Variable {
        vr,
        name: name.to_string(),
        ty,
        causality: Causality::Parameter,
        slot: Slot::Param(p),
        unit,
        min: (ty == VarType::Float64).then_some(0.0),
        max: None,
        start: Some(start.to_string()),
        description: d.to_string(),
    }
}

/// Every variable of the FMU, in value-reference order.
pub fn variables() -> Vec<Variable> {
    let mut v = vec![
        Variable {
            vr: 0,
            name: "time".into(),
            ty: VarType::Float64,
            causality: Causality::Independent,
            slot: Slot::Time,
            unit: "s",
            min: None,
            max: None,
            start: None,
            description: "Simulation time from the slice start".into(),
        },
        param(
            1,
            "cycle",
            VarType::String,
            Param::Cycle,
            "",
            "ftp72",
            "Drive cycle the plant's driver follows: ftp72 (built in) or a cycle CSV path",
        ),
        param(
            2,
            "t0_s",
            VarType::Float64,
            Param::T0,
            "s",
            "0",
            "Slice start on the cycle",
        ),
        param(
            3,
            "duration_s",
            VarType::Float64,
            Param::Duration,
            "s",
            "0",
            "Slice length; 0 runs to the cycle's end",
        ),
        param(
            4,
            "plant_config",
            VarType::String,
            Param::PlantConfig,
            "",
            "",
            "Plant configuration folder or plant.toml; empty: the built-in configuration",
        ),
    ];
    v.extend(flatten(
        &CONTROL_COMMAND_FIELDS,
        "cmd",
        VR_INPUTS,
        Causality::Input,
        true,
        Slot::Command,
    ));
    v.extend(flatten(
        &PLANT_STATE_FIELDS,
        "state",
        VR_OUTPUTS,
        Causality::Output,
        false,
        Slot::State,
    ));
    v.push(Variable {
        vr: VR_FUEL_G,
        name: "fuel_g".into(),
        ty: VarType::Float64,
        causality: Causality::Output,
        slot: Slot::FuelG,
        unit: "g",
        min: None,
        max: None,
        start: None,
        description: "Fuel used since the slice started".into(),
    });
    v.push(Variable {
        vr: VR_TRACE_DIGEST,
        name: "trace_digest".into(),
        ty: VarType::String,
        causality: Causality::Output,
        slot: Slot::TraceDigest,
        unit: "",
        min: None,
        max: None,
        start: None,
        description: "xxh3-128 digest of every trace row so far, as hil run's summary.json".into(),
    });
    v
}

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

fn num(x: f64) -> String {
    // Shortest text that reads back as the same f64.
    format!("{x:?}")
}

fn model_variables_xml(vars: &[Variable]) -> String {
    let mut s = String::new();
    s.push_str("  <ModelVariables>\n");
    for v in vars {
        let (causality, variability) = match v.causality {
            Causality::Independent => ("independent", "continuous"),
            Causality::Parameter => ("parameter", "fixed"),
            Causality::Input => ("input", "discrete"),
            Causality::Output => ("output", "discrete"),
        };
        let _ = write!(
            s,
            "    <{} name=\"{}\" valueReference=\"{}\" causality=\"{causality}\" variability=\"{variability}\" description=\"{}\"",
            v.ty.element(),
            esc(&v.name),
            v.vr,
            esc(&v.description)
        );
        if !v.unit.is_empty() {
            let _ = write!(s, " unit=\"{}\"", esc(v.unit));
        }
        if let Some(m) = v.min {
            let _ = write!(s, " min=\"{}\"", int_or_num(v.ty, m));
        }
        if let Some(m) = v.max {
            let _ = write!(s, " max=\"{}\"", int_or_num(v.ty, m));
        }
        match (&v.start, v.ty) {
            (Some(st), VarType::String) => {
                let _ = writeln!(s, ">\n      <Start value=\"{}\"/>\n    </String>", esc(st));
            }
            (Some(st), _) => {
                let _ = writeln!(s, " start=\"{}\"/>", esc(st));
            }
            (None, _) => s.push_str("/>\n"),
        }
    }
    s.push_str("  </ModelVariables>\n");
    s
}

fn int_or_num(ty: VarType, x: f64) -> String {
    match ty {
        VarType::Float64 => num(x),
        _ => format!("{}", x as i64),
    }
}

/// The instantiation token: a GUID-shaped xxh3-128 over the model variables and the wire
/// contract's version, so a library and a description from different builds do not pair.
pub fn instantiation_token() -> String {
    let body = model_variables_xml(&variables());
    let h = xxhash_rust::xxh3::xxh3_128(format!("{SCHEMA_VERSION}\n{body}").as_bytes());
    let x = format!("{h:032x}");
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &x[0..8],
        &x[8..12],
        &x[12..16],
        &x[16..20],
        &x[20..32]
    )
}

/// modelDescription.xml of the FMU.
pub fn model_description_xml() -> String {
    let vars = variables();
    let mut units: Vec<&str> = vars
        .iter()
        .map(|v| v.unit)
        .filter(|u| !u.is_empty())
        .collect();
    units.sort_unstable();
    units.dedup();
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        s,
        "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"{MODEL_IDENTIFIER}\" instantiationToken=\"{}\" description=\"{}\" version=\"{}\" generationTool=\"hil fmu\" variableNamingConvention=\"flat\">",
        instantiation_token(),
        esc("Plant of an AT-based parallel HEV (six-speed planetary gear train, wet mode clutch, \
             oil pumps, line-pressure regulator) with its cycle-following driver, fixed 1 ms step; \
             inputs: the ControlCommand signals, outputs: the PlantState fields (wire contract v")
            + &SCHEMA_VERSION.to_string()
            + ")",
        env!("CARGO_PKG_VERSION"),
    );
    let _ = writeln!(
        s,
        "  <CoSimulation modelIdentifier=\"{MODEL_IDENTIFIER}\" canHandleVariableCommunicationStepSize=\"true\" fixedInternalStepSize=\"{}\" canGetAndSetFMUState=\"true\" canSerializeFMUState=\"false\" providesIntermediateUpdate=\"false\" hasEventMode=\"false\" canReturnEarlyAfterIntermediateUpdate=\"false\"/>",
        num(STEP_S)
    );
    s.push_str("  <UnitDefinitions>\n");
    for u in &units {
        let _ = writeln!(s, "    <Unit name=\"{}\"/>", esc(u));
    }
    s.push_str("  </UnitDefinitions>\n");
    let _ = writeln!(
        s,
        "  <DefaultExperiment startTime=\"0\" stopTime=\"10\" stepSize=\"{}\"/>",
        num(STEP_S)
    );
    s.push_str(&model_variables_xml(&vars));
    s.push_str("  <ModelStructure>\n");
    for v in vars.iter().filter(|v| v.causality == Causality::Output) {
        let _ = writeln!(s, "    <Output valueReference=\"{}\"/>", v.vr);
    }
    for v in vars.iter().filter(|v| v.causality == Causality::Output) {
        let _ = writeln!(s, "    <InitialUnknown valueReference=\"{}\"/>", v.vr);
    }
    s.push_str("  </ModelStructure>\n");
    s.push_str("</fmiModelDescription>\n");
    s
}
