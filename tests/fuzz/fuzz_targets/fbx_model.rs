#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| imaginarium_tests::fuzz::fbx_model(data));
