//! PNG: the signature is put in front of inputs without it.
//! Runs the server's decoding path ([`fovea_fuzz::decode_file`]).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    fovea_fuzz::decode_file(&fovea_fuzz::with_magic(b"\x89PNG\r\n\x1a\n", data));
});
