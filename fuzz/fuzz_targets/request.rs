//! Every operation's request, parsed and validated the way a pool worker does it
//! ([`fovea::http::op::OpEntry::dry_run`]: JSON parsing, the strict request types, the memory
//! estimate and `--max-job-bytes`, the operation's own validation and its image decoding), but
//! stopped at the first kernel call, so executions stay short.
//!
//! Input layout: byte 0 picks the family (`/v1/<family>/...`, modulo the number of families, in
//! alphabetical order), byte 1 the operation within it (modulo its count, in alphabetical order
//! of path; `fuzz/seeds.py` writes the examples of `api/openapi.json` with the same numbering). Byte 2 picks the
//! form: even = the rest is a JSON body; odd = a binary image body, the rest split at its first
//! NUL byte into the query string (before) and the image file (after). A 5xx answer or a panic
//! is a crash.
#![no_main]

use std::sync::{Arc, OnceLock};

use fovea::http::op::{DryBody, OpEntry};
use libfuzzer_sys::fuzz_target;

struct World {
    families: Vec<Vec<OpEntry>>,
    models: Arc<fovea::infer::Registry>,
}

fn world() -> &'static World {
    static WORLD: OnceLock<World> = OnceLock::new();
    WORLD.get_or_init(|| {
        let mut families: Vec<(String, Vec<OpEntry>)> = Vec::new();
        for op in fovea::http::operations() {
            let family = op.path.split('/').nth(2).unwrap_or("").to_string();
            match families.iter_mut().find(|(f, _)| *f == family) {
                Some((_, ops)) => ops.push(op),
                None => families.push((family, vec![op])),
            }
        }
        families.sort_by(|a, b| a.0.cmp(&b.0));
        for (_, ops) in &mut families {
            ops.sort_by_key(|o| o.path);
        }
        World {
            families: families.into_iter().map(|(_, ops)| ops).collect(),
            models: Arc::new(fovea::infer::Registry::builtin()),
        }
    })
}

/// The server's default `--max-job-bytes` (4 GiB).
const MAX_JOB_BYTES: u64 = 4 << 30;

fuzz_target!(|data: &[u8]| {
    if data.len() < 3 {
        return;
    }
    let w = world();
    let ops = &w.families[data[0] as usize % w.families.len()];
    let op = &ops[data[1] as usize % ops.len()];
    let rest = &data[3..];
    let body = if data[2] % 2 == 0 {
        DryBody::Json(rest)
    } else {
        let cut = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
        let Ok(query) = std::str::from_utf8(&rest[..cut]) else {
            return;
        };
        DryBody::File {
            query,
            file: rest.get(cut + 1..).unwrap_or(&[]),
        }
    };
    if let Err(e) = (op.dry_run)(body, fovea_fuzz::LIMITS, MAX_JOB_BYTES, &w.models) {
        fovea_fuzz::check_error(&e);
    }
});
