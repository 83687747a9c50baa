//! Regression golden (issue 5): FTP-72 under both strategies against tests/golden/ftp72.json.

use hil_tools::golden::{default_path, first_divergence, read, record_all};

#[test]
fn ftp72_under_both_strategies_matches_the_committed_golden() {
    let want = read(&default_path()).expect("golden file readable");
    let got = record_all().expect("both runs complete");
    if let Some(msg) = first_divergence(&want, &got) {
        panic!("{msg}\nif the change is intended, run `hil golden --update` and commit the file");
    }
}

#[test]
fn a_divergence_names_the_first_second_and_the_signals_that_differ() {
    let want = read(&default_path()).expect("golden file readable");
    let mut got = want.clone();
    let run = got.runs.get_mut("optimal").expect("optimal run in golden");
    let col = want
        .columns
        .iter()
        .position(|c| c == "line_pressure_bar")
        .expect("line_pressure_bar column");
    for (d, row) in run.seconds.iter_mut().skip(400) {
        d.replace_range(0..1, if d.starts_with('0') { "1" } else { "0" });
        row[col].push('9');
    }
    let msg = first_divergence(&want, &got).expect("a divergence");
    assert!(msg.contains("strategy optimal"), "{msg}");
    assert!(msg.contains("t = 400..401 s"), "{msg}");
    assert!(msg.contains("line_pressure_bar"), "{msg}");
    assert!(!msg.contains("vehicle_speed_kmh"), "{msg}");
    assert_eq!(first_divergence(&want, &want), None);
}
