//! Malformed bench-test configurations never panic `BenchConfig::from_toml_str`, a rejection
//! names the file and is marked as bad input (exit code 2). Mutations: truncation at a byte
//! offset, byte flips, a value replaced by a wrong type, +-1e308, NaN or inf, a duplicated key,
//! a deleted line, the empty file.

#[path = "../../plant/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use fuzz_support::{apply, check_answer, each_float_replaced, mutation};
use hil_tools::bench_test::BenchConfig;
use hil_tools::BadInput;
use proptest::prelude::*;

const BENCH_TOML: &str = include_str!("../../plant/config/bench_test.toml");

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 3000,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_bench_test_toml_never_panics_and_a_rejection_is_bad_input_naming_the_file(
        m in mutation()
    ) {
        let origin = "fuzz/bench_test.toml";
        let text = apply(BENCH_TOML, &m, false);
        let r = BenchConfig::from_toml_str(&text, origin);
        if let Err(e) = &r {
            prop_assert!(
                e.chain().any(|c| c.downcast_ref::<BadInput>().is_some()),
                "not marked bad input: {e:#}"
            );
        }
        let r = r.map_err(|e| format!("{e:#}"));
        check_answer(&r, origin, &m, BENCH_TOML, false)?;
    }
}

#[test]
fn bench_test_toml_rejects_nonfinite_in_every_float_key() {
    let origin = "fuzz/bench_test.toml";
    let mut accepted = Vec::new();
    let mut checked = 0;
    for lit in ["nan", "inf", "-inf"] {
        for (line, text) in each_float_replaced(BENCH_TOML, lit) {
            checked += 1;
            let key = line.split('=').next().unwrap().trim().to_string();
            match BenchConfig::from_toml_str(&text, origin) {
                Ok(_) => accepted.push(format!("{key} = {lit}")),
                Err(e) => {
                    let msg = format!("{e:#}");
                    assert!(msg.contains(origin), "{key} = {lit}: {msg}");
                    assert!(
                        msg.contains(&key),
                        "{key} = {lit}: message lacks the key: {msg}"
                    );
                }
            }
        }
    }
    assert!(checked > 0, "no float keys found");
    assert!(
        accepted.is_empty(),
        "accepted non-finite values: {accepted:?}"
    );
}
