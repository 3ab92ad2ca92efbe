//! Fuzz target: see `ephe_cli::fuzzing::state_file` for the property checked.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ephe_cli::fuzzing::state_file(data));
