//! libFuzzer target: any bytes through the MCAP image-topic reader (see `fuzz_one`).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    vservo_datasets_fuzz::fuzz_one(data);
});
