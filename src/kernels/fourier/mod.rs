//! Fourier transforms: spectra, inverse, Fourier-domain filters, phase swap.
