//! The field tables describe the payloads exactly: every byte of each struct belongs to one
//! entry or is repr(C) padding, entries do not overlap, and names are unique. A field added to
//! a struct without its table entry (or the other way round) fails here.

use core::mem::{align_of, size_of};
use shm_schema::fields::{Field, CONTROL_COMMAND_FIELDS, PLANT_STATE_FIELDS};
use shm_schema::{ControlCommand, Header, PlantState};

fn assert_covers(name: &str, fields: &[Field], size: usize, align: usize) {
    let mut sorted: Vec<&Field> = fields.iter().collect();
    sorted.sort_by_key(|f| f.offset);
    let mut end = 0usize;
    for f in &sorted {
        assert!(
            f.offset >= end,
            "{name}: field {} at {} overlaps the previous one ending at {end}",
            f.name,
            f.offset
        );
        let gap = f.offset - end;
        assert!(
            gap < f.kind.size(),
            "{name}: {gap} bytes before {} at {} are not padding: a field is missing from the table",
            f.name,
            f.offset
        );
        end = f.offset + f.size();
    }
    assert!(
        size - end < align,
        "{name}: {} bytes after the last entry (ending at {end} of {size}) are not padding",
        size - end
    );
    let mut names: Vec<&str> = fields.iter().map(|f| f.name).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), fields.len(), "{name}: duplicated field names");
}

#[test]
fn the_plant_state_table_covers_every_byte_of_the_struct() {
    assert_covers(
        "PlantState",
        &PLANT_STATE_FIELDS,
        size_of::<PlantState>(),
        align_of::<PlantState>(),
    );
}

#[test]
fn the_control_command_table_covers_every_byte_of_the_struct() {
    assert_covers(
        "ControlCommand",
        &CONTROL_COMMAND_FIELDS,
        size_of::<ControlCommand>(),
        align_of::<ControlCommand>(),
    );
}

#[test]
fn header_entries_are_marked_and_cover_the_header() {
    for fields in [&PLANT_STATE_FIELDS[..], &CONTROL_COMMAND_FIELDS[..]] {
        let hdr: Vec<&Field> = fields.iter().filter(|f| f.header).collect();
        assert!(hdr.iter().all(|f| f.name.starts_with("header.")));
        let bytes: usize = hdr.iter().map(|f| f.size()).sum();
        assert_eq!(bytes, size_of::<Header>());
        assert!(fields
            .iter()
            .filter(|f| !f.header)
            .all(|f| f.offset >= size_of::<Header>()));
    }
}

#[test]
fn a_table_missing_a_field_is_caught() {
    // The check itself must fail on a table with a hole (here: soc removed).
    let holed: Vec<Field> = PLANT_STATE_FIELDS
        .iter()
        .copied()
        .filter(|f| f.name != "soc")
        .collect();
    let r = std::panic::catch_unwind(|| {
        assert_covers("holed", &holed, size_of::<PlantState>(), 8);
    });
    assert!(r.is_err(), "a missing field went unnoticed");
}

#[test]
fn units_are_given_for_floats_only_and_ranges_are_ordered() {
    for f in PLANT_STATE_FIELDS
        .iter()
        .chain(CONTROL_COMMAND_FIELDS.iter())
    {
        if f.kind != shm_schema::fields::FieldKind::F64 {
            assert!(f.unit.is_empty(), "{}: a unit on an integer", f.name);
        }
        if let (Some(a), Some(b)) = (f.min, f.max) {
            assert!(a < b, "{}: min {a} not below max {b}", f.name);
        }
    }
}
