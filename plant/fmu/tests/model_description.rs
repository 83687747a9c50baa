//! The modelDescription.xml and the FMU's getters agree with the wire contract: every field of
//! `PlantState` is an output and every signal of `ControlCommand` an input, with the table's
//! name, type, unit and range, and nothing else is there but time, the parameters, fuel and the
//! digest; the outputs read through the FMI getters are the plant's `PlantState`, field for
//! field, at every step of a driven slice.

mod common;

use std::collections::BTreeMap;

use common::Fmu;
use hev_plant::abi::FMI3_OK;
use hev_plant::model_description_xml;
use hev_plant::variables::MODEL_IDENTIFIER;
use plant::runner::{RunnerInputs, RunnerSetup};
use shm_schema::fields::{Field, FieldKind, CONTROL_COMMAND_FIELDS, PLANT_STATE_FIELDS};
use shm_schema::{ControlCommand, Header, ServiceNames, STEP_S};

/// The variable elements of the XML: name -> (element, attributes).
fn xml_variables(xml: &str) -> BTreeMap<String, (String, BTreeMap<String, String>)> {
    let body = &xml[xml.find("<ModelVariables>").unwrap()..xml.find("</ModelVariables>").unwrap()];
    let mut out = BTreeMap::new();
    for line in body
        .lines()
        .map(str::trim)
        .filter(|l| l.contains("valueReference="))
    {
        let elem = line[1..line.find(' ').unwrap()].to_string();
        let mut attrs = BTreeMap::new();
        let mut rest = &line[line.find(' ').unwrap()..];
        while let Some(eq) = rest.find("=\"") {
            let key = rest[..eq].trim().to_string();
            let after = &rest[eq + 2..];
            let end = after.find('"').unwrap();
            attrs.insert(key, after[..end].to_string());
            rest = &after[end + 1..];
        }
        out.insert(attrs["name"].clone(), (elem, attrs));
    }
    out
}

fn element_of(kind: FieldKind) -> &'static str {
    match kind {
        FieldKind::F64 => "Float64",
        FieldKind::I32 => "Int32",
        FieldKind::U32 => "UInt32",
        FieldKind::U64 => "UInt64",
    }
}

fn expect_field(
    vars: &BTreeMap<String, (String, BTreeMap<String, String>)>,
    prefix: &str,
    f: &Field,
    causality: &str,
) -> usize {
    for i in 0..f.len {
        let name = if f.len == 1 {
            format!("{prefix}.{}", f.name)
        } else {
            format!("{prefix}.{}[{i}]", f.name)
        };
        let (elem, a) = vars.get(&name).unwrap_or_else(|| {
            panic!(
                "{name} (wire field {}) is not in modelDescription.xml",
                f.name
            )
        });
        assert_eq!(elem, element_of(f.kind), "{name}: type");
        assert_eq!(a["causality"], causality, "{name}: causality");
        assert_eq!(
            a.get("unit").map(String::as_str).unwrap_or(""),
            f.unit,
            "{name}: unit"
        );
        assert_eq!(
            a.get("min").map(|s| s.parse::<f64>().unwrap()),
            f.min,
            "{name}: min"
        );
        assert_eq!(
            a.get("max").map(|s| s.parse::<f64>().unwrap()),
            f.max,
            "{name}: max"
        );
    }
    f.len
}

#[test]
fn the_model_description_lists_exactly_the_wire_contracts_fields() {
    let xml = model_description_xml();
    let vars = xml_variables(&xml);
    let mut n = 0;
    for f in CONTROL_COMMAND_FIELDS.iter().filter(|f| !f.header) {
        n += expect_field(&vars, "cmd", f, "input");
    }
    for f in PLANT_STATE_FIELDS.iter() {
        n += expect_field(&vars, "state", f, "output");
    }
    let extra: Vec<&String> = vars
        .keys()
        .filter(|k| !k.starts_with("cmd.") && !k.starts_with("state."))
        .collect();
    assert_eq!(
        extra,
        [
            "cycle",
            "duration_s",
            "fuel_g",
            "plant_config",
            "t0_s",
            "time",
            "trace_digest"
        ],
        "variables beside the wire fields"
    );
    assert_eq!(
        vars.len(),
        n + extra.len(),
        "a variable that is not a wire field"
    );
    // Value references are unique, and every output is in the model structure.
    let mut vrs: Vec<&String> = vars.values().map(|(_, a)| &a["valueReference"]).collect();
    vrs.sort();
    vrs.dedup();
    assert_eq!(vrs.len(), vars.len());
    for (_, a) in vars.values().filter(|(_, a)| a["causality"] == "output") {
        let vr = &a["valueReference"];
        assert!(xml.contains(&format!("<Output valueReference=\"{vr}\"/>")));
        assert!(xml.contains(&format!("<InitialUnknown valueReference=\"{vr}\"/>")));
    }
    assert!(xml.contains("fixedInternalStepSize=\"0.001\""));
    assert!(xml.contains(&format!("modelIdentifier=\"{MODEL_IDENTIFIER}\"")));
}

#[test]
fn the_outputs_are_the_plants_state_field_for_field_at_every_step() {
    // The same plant stepped directly, with the same command at every step.
    let inputs = RunnerInputs {
        cycle: "ftp72".into(),
        t0_s: Some(340.0),
        duration_s: Some(3.0),
        ..RunnerInputs::default()
    };
    let tag = ServiceNames::run_tag(MODEL_IDENTIFIER);
    let mut direct = RunnerSetup::build(&inputs, tag, u64::MAX)
        .expect("plant")
        .runner;
    let fmu = Fmu::instantiate("fields");
    assert_eq!(fmu.set_f64("t0_s", 340.0), FMI3_OK);
    assert_eq!(fmu.set_f64("duration_s", 3.0), FMI3_OK);
    assert_eq!(fmu.enter_init(), FMI3_OK);
    assert_eq!(fmu.exit_init(), FMI3_OK);
    let mut cmd = ControlCommand {
        motor_torque_nm: 80.0,
        lcsv_current_a: 0.4,
        eop_speed_rad_s: 200.0,
        gear_cmd: 1,
        hpcu_mode: 0,
        strategy: 1,
        calibration_id: 0xdead_beef,
        ..ControlCommand::default()
    };
    for (i, p) in cmd.element_pressure_pa.iter_mut().enumerate() {
        *p = 1.0e5 * (i as f64 + 1.0);
    }
    for k in 0..3000u64 {
        let want = direct.state();
        let got = fmu.read_state();
        assert_eq!(got, want, "step {k}: outputs differ from the plant's state");
        fmu.write_command(&cmd);
        let (s, _) = fmu.do_step(k as f64 * STEP_S, STEP_S);
        assert_eq!(s, FMI3_OK, "{}", fmu.last_log());
        let mut c = cmd;
        c.header = Header::new(k, tag);
        direct.apply(Some(&c));
    }
    assert!(
        direct.state().input_speed_rad_s.abs() > 0.0,
        "the drive moved"
    );
    assert_eq!(fmu.get_string("trace_digest"), direct.trace_digest());
}
