//! Malformed bench-test configurations never panic `BenchConfig::from_toml_str`, a rejection
//! names the file and is marked as bad input (exit code 2). Mutations: truncation at a byte
//! offset, byte flips, a value replaced by a wrong type, +-1e308, NaN or inf, a duplicated key,
//! a deleted line, the empty file.

#[path = "../../plant/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use fuzz_support::{apply, check_answer, every_float_key_rejects_nonfinite, mutation};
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
    every_float_key_rejects_nonfinite(
        BENCH_TOML,
        "fuzz/bench_test.toml",
        BenchConfig::from_toml_str,
    );
}
