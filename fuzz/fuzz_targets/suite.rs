#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| trellis_fuzz::suite(data));
