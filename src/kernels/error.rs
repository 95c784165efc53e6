//! The typed error every kernel returns instead of panicking.

use std::borrow::Cow;

/// Why a kernel refused or stopped. The HTTP layer maps [`KernelError::Invalid`] to 422 (naming
/// the field) and [`KernelError::Cancelled`] to 504.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KernelError {
    /// A parameter or input is out of the kernel's domain.
    #[error("{field}: {message}")]
    Invalid {
        /// The offending parameter, as the caller named it (e.g. `sigma`, `kernel`).
        field: Cow<'static, str>,
        /// What is wrong, with the range and the value where there is one.
        message: String,
    },
    /// The job's [`Stop`](crate::kernels::Stop) was raised (deadline passed).
    #[error("cancelled")]
    Cancelled,
    /// The computation could not produce a result for these inputs (e.g. a singular system).
    #[error("{0}")]
    Failed(String),
}

impl KernelError {
    /// An [`KernelError::Invalid`] for `field`.
    pub fn invalid(field: impl Into<Cow<'static, str>>, message: impl Into<String>) -> Self {
        KernelError::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// `field` must lie in `[lo, hi]`; says so with the value otherwise.
    pub fn check_range<T: PartialOrd + std::fmt::Display + Copy>(
        field: &'static str,
        value: T,
        lo: T,
        hi: T,
    ) -> Result<(), KernelError> {
        // `!(a <= b)` also rejects NaN.
        if !(lo <= value && value <= hi) {
            return Err(Self::invalid(
                field,
                format!("must be in [{lo}, {hi}], got {value}"),
            ));
        }
        Ok(())
    }
}
