#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| imaginarium_tests::fuzz::config_toml(data));
