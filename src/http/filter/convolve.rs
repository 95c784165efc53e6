//! `POST /v1/filter/convolve`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::filter::step::{FilterStep, StepPlan};
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::http::params::{PaddingName, padding};
use crate::http::with_image::WithImage;
use crate::kernels::filter::convolve::{
    ConvolveParams, Kernel2, MAX_KERNEL_SIDE, Method, Mode, convolve, convolve_detailed,
};
use crate::kernels::range::Range;

/// Output geometry.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ConvolveModeName {
    /// The input's size, aligned as SciPy `convolve2d(mode="same")`.
    Same,
    /// Only where the kernel lies inside the image: (w - kw + 1) x (h - kh + 1).
    Valid,
    /// Everywhere the kernel touches: (w + kw - 1) x (h + kh - 1).
    Full,
}

/// Algorithm.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ConvolveMethodName {
    /// The cheapest exact method by estimated cost.
    Auto,
    /// The double sum.
    Direct,
    /// Two 1-D passes (the kernel must have rank 1).
    Separable,
    /// A sum of `rank` separable passes from the kernel's SVD (approximate below full rank).
    Svd,
    /// Product in the Fourier domain.
    Fft,
}

/// Convolution parameters (the request beside `image`; every channel is convolved).
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ConvolveOptions {
    /// Kernel rows (finite, all of one length). True convolution: the kernel is flipped.
    pub kernel: Vec<Vec<f32>>,
    /// Output geometry (default `same`).
    #[serde(default)]
    pub mode: Option<ConvolveModeName>,
    /// Border handling (default `zero`).
    #[serde(default)]
    pub padding: Option<PaddingName>,
    /// The constant outside the image with `padding: constant` (default 0).
    #[serde(default)]
    pub value: Option<f32>,
    /// Algorithm (default `auto`).
    #[serde(default)]
    pub method: Option<ConvolveMethodName>,
    /// Number of SVD terms with `method: svd` (default: the kernel's numerical rank).
    #[serde(default)]
    pub rank: Option<usize>,
}

/// Convolution request: the image and [`ConvolveOptions`].
pub type ConvolveRequest = WithImage<ConvolveOptions>;

/// Convolution answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct ConvolveResponse {
    /// The result (default encoding `png`; ask for `raw` to keep negative values).
    pub image: ImageOutput,
    /// The method that ran (never `auto`).
    pub method: ConvolveMethodName,
    /// Relative Frobenius error of the kernel actually applied (0 for exact methods).
    pub kernel_error: f64,
}

/// The operation.
pub struct Convolve;

impl Operation for Convolve {
    type Request = ConvolveRequest;
    type Response = ConvolveResponse;
    const PATH: &'static str = "/v1/filter/convolve";
    const SUMMARY: &'static str =
        "2-D convolution: valid/same/full, six paddings, direct/separable/SVD/FFT";
    const DESCRIPTION: &'static str = "True convolution (kernel flipped), matching scipy.signal.convolve2d. `auto` picks direct, separable (rank-1 kernels), SVD (low-rank) or FFT by estimated cost.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "kernel": [[0.0625, 0.125, 0.0625], [0.125, 0.25, 0.125], [0.0625, 0.125, 0.0625]], "mode": "same", "padding": "reflect", "encoding": "raw"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<ConvolveRequest>(),
            limits::of::<ConvolveOptions>(),
        ]
    }

    fn run(req: ConvolveRequest, ctx: &mut OpCtx<'_>) -> Result<ConvolveResponse, ApiError> {
        let (kernel, params) = req.params.validate()?;
        let img = ctx.decode("image", &req.image)?;
        let out = ctx.kernel(|stop| convolve_detailed(&img, &kernel, &params, stop))?;
        let method = match out.method {
            Method::Auto | Method::Direct => ConvolveMethodName::Direct,
            Method::Separable => ConvolveMethodName::Separable,
            Method::Svd { .. } => ConvolveMethodName::Svd,
            Method::Fft => ConvolveMethodName::Fft,
        };
        Ok(ConvolveResponse {
            image: ctx.main_image("image", &out.image, ImageKind::Unit)?,
            method,
            kernel_error: out.kernel_error,
        })
    }
}

impl ConvolveOptions {
    const KERNEL: FieldLimit = FieldLimit::matrix("kernel", MAX_KERNEL_SIDE);
    /// SVD terms: at least 1, at most the kernel's smaller side (checked beside the kernel).
    const RANK: FieldLimit = FieldLimit::number("rank", Range::int(1, MAX_KERNEL_SIDE as i64));

    fn validate(&self) -> Result<(Kernel2, ConvolveParams), ApiError> {
        let padding = padding(self.padding, self.value, PaddingName::Zero)?;
        Self::KERNEL.check_matrix(&self.kernel)?;
        Self::RANK.check_opt(self.rank)?;
        let kernel = Kernel2::from_rows(&self.kernel)?;
        let method_name = self.method.unwrap_or(ConvolveMethodName::Auto);
        if self.rank.is_some() && method_name != ConvolveMethodName::Svd {
            return Err(ApiError::invalid(
                "rank",
                "applies only with method \"svd\"",
            ));
        }
        let method = match method_name {
            ConvolveMethodName::Auto => Method::Auto,
            ConvolveMethodName::Direct => Method::Direct,
            ConvolveMethodName::Separable => Method::Separable,
            ConvolveMethodName::Fft => Method::Fft,
            ConvolveMethodName::Svd => {
                let max = kernel.width().min(kernel.height());
                let rank = self.rank.unwrap_or(max);
                ApiError::check_range("rank", rank, 1, max)?;
                Method::Svd { rank }
            }
        };
        let mode = match self.mode.unwrap_or(ConvolveModeName::Same) {
            ConvolveModeName::Same => Mode::Same,
            ConvolveModeName::Valid => Mode::Valid,
            ConvolveModeName::Full => Mode::Full,
        };
        let params = ConvolveParams {
            mode,
            padding,
            method,
        };
        Ok((kernel, params))
    }
}

impl Limited for ConvolveOptions {
    const LIMITS: &'static [FieldLimit] = &[Self::KERNEL, Self::RANK];
}

impl FilterStep for ConvolveOptions {
    fn plan(&self, _: u64) -> Result<StepPlan, ApiError> {
        let (k, p) = self.validate()?;
        Ok(StepPlan::unit(move |img, stop| convolve(img, &k, &p, stop)))
    }
}
