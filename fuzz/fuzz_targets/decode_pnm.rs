//! PNM (P1 to P7): the first byte is replaced by `P` and the second taken modulo 7 as the
//! format digit, so every input reaches the PNM decoder. Runs the server's decoding path
//! ([`fovea_fuzz::decode_file`]).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let mut file = data.to_vec();
    file[0] = b'P';
    if !(b'1'..=b'7').contains(&file[1]) {
        file[1] = b'1' + file[1] % 7;
    }
    fovea_fuzz::decode_file(&file);
});
