//! PFM (`PF` colour, `Pf` gray): `PF` is put in front of inputs that start with neither.
//! Runs the server's decoding path ([`fovea_fuzz::decode_file`]).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.starts_with(b"Pf") {
        fovea_fuzz::decode_file(data);
    } else {
        fovea_fuzz::decode_file(&fovea_fuzz::with_magic(b"PF", data));
    }
});
