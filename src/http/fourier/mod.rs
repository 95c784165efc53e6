//! `/v1/fourier/*`: spectra, inverse transform, Fourier-domain filters, phase swap.

pub mod filter;
pub mod inverse;
pub mod phase_swap;
pub mod spectrum;

use crate::http::op::{OpEntry, entry};

/// The Fourier family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<spectrum::Spectrum>(),
        entry::<inverse::Inverse>(),
        entry::<filter::Filter>(),
        entry::<phase_swap::PhaseSwap>(),
    ]
}
