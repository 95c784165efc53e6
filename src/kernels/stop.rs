//! Cooperative cancellation for long kernels.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::kernels::KernelError;

/// A flag a kernel polls between units of work (rows, iterations, pyramid levels). The job layer
/// raises it when the deadline passes; the kernel then returns [`KernelError::Cancelled`].
#[derive(Clone, Copy, Debug, Default)]
pub struct Stop<'a> {
    flag: Option<&'a AtomicBool>,
}

impl<'a> Stop<'a> {
    /// A stop that is never raised (tests, benches, library use).
    pub const fn never() -> Self {
        Self { flag: None }
    }

    /// A stop raised when `flag` becomes true.
    pub const fn new(flag: &'a AtomicBool) -> Self {
        Self { flag: Some(flag) }
    }

    /// Whether cancellation was requested.
    #[inline]
    pub fn raised(&self) -> bool {
        self.flag.is_some_and(|f| f.load(Ordering::Relaxed))
    }

    /// `Err(Cancelled)` once cancellation was requested.
    #[inline]
    pub fn check(&self) -> Result<(), KernelError> {
        if self.raised() {
            Err(KernelError::Cancelled)
        } else {
            Ok(())
        }
    }
}
