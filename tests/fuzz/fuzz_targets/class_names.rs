#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| imaginarium_tests::fuzz::class_names(data));
