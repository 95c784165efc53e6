//! `POST /v1/calibrate/corners`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{PATTERN_LIMIT, SUBPIX_WINDOW_LIMIT, chessboard_params, pattern};
use crate::http::codec::ImageInput;
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::calibrate::chessboard::find_chessboard;

/// Corners request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateCornersRequest {
    /// The image (any channels; their mean is searched).
    pub image: ImageInput,
    /// Inner corners `[cols, rows]` of the board (a board of `cols + 1` x `rows + 1` squares);
    /// each 2 to 64 and one at least 3.
    pub pattern: [usize; 2],
    /// Half-size of the sub-pixel window, px (OpenCV's `cornerSubPix` `winSize`; default 11,
    /// OpenCV's calibration sample's, a 23 x 23 window). Keep it under half a square's side.
    #[serde(default)]
    pub subpix_window: Option<usize>,
}

/// Corners answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateCornersResponse {
    /// Whether the whole board was found.
    pub found: bool,
    /// The `cols x rows` inner corners `[x, y]` (px, sub-pixel), row by row from the top-left as
    /// OpenCV orders them; empty when not found.
    pub corners: Vec<[f64; 2]>,
}

/// The operation.
pub struct Corners;

impl Operation for Corners {
    type Request = CalibrateCornersRequest;
    type Response = CalibrateCornersResponse;
    const PATH: &'static str = "/v1/calibrate/corners";
    const SUMMARY: &'static str =
        "Inner corners of a chessboard, ordered row by row and refined to sub-pixel";
    const DESCRIPTION: &'static str = "Corner candidates are the local maxima of a saddle response (the negative determinant of the Hessian at sigma 1.5 px, then 3 px when nothing is found) that pass an X test (four alternating dark and bright sectors on a ring); the grid is grown from each candidate along its two edge directions, row by row and column by column with perspective prediction, and accepted when it holds exactly `cols x rows` corners. The order is OpenCV's: row by row, from the corner OpenCV starts from (the black outer square fixes it when one side is odd). Each corner is then refined by the gradient-orthogonality method (OpenCV's `cornerSubPix`: the point q where sum over the window of g g^T (p - q) = 0, iterated; window 2 `subpix_window` + 1, 30 iterations, eps 0.001 px). `found: false` (not an error) when the board is not in the image. A pattern that cannot be a chessboard is a 422 naming `pattern`.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"image": examples::chessboard(0), "pattern": examples::CHESSBOARD_PATTERN, "subpix_window": 4})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<CalibrateCornersRequest>()]
    }

    fn run(
        req: CalibrateCornersRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateCornersResponse, ApiError> {
        let (cols, rows) = pattern(req.pattern)?;
        let params = chessboard_params(cols, rows, req.subpix_window)?;
        let img = ctx.decode("image", &req.image)?;
        let corners = ctx.kernel(|stop| find_chessboard(&img, &params, stop))?;
        Ok(CalibrateCornersResponse {
            found: corners.is_some(),
            corners: corners.unwrap_or_default(),
        })
    }
}

impl Limited for CalibrateCornersRequest {
    const LIMITS: &'static [FieldLimit] = &[PATTERN_LIMIT, SUBPIX_WINDOW_LIMIT];
}
