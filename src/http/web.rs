//! The playground (`GET /`, `/playground`) and the API reference (`GET /docs`): plain ES modules
//! and one stylesheet from `web/`, embedded in the binary with `include_bytes!` and served as
//! they are (no build step, no Node, nothing fetched from anywhere but this server).
//!
//! - The pages read `/v1/ops` and `/openapi.json` and generate everything from them (the form
//!   of each operation from its request schema, the reference from the document), so a new
//!   operation shows up without touching them.
//! - Assets live under `/web/`: `style.css`, `js/*.js`, `samples/*` (the playground's bundled
//!   images: `web/samples/SOURCE.md` and `src/http/examples/SOURCE.md`).
//! - Every page and asset is open without an API key (like `/openapi.json`); the playground
//!   sends the key a person enters as `Authorization: Bearer` on the operations it runs.
//! - HTML answers carry a `Content-Security-Policy` allowing only this origin (plus `data:` and
//!   `blob:` images), so the pages cannot load or send anything elsewhere.
//!
//! These routes are not part of the API and not in the OpenAPI document.

use axum::Router;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use crate::http::AppState;

/// One embedded file: the path it is served at, its media type, its bytes.
pub struct Asset {
    /// Absolute path.
    pub path: &'static str,
    /// `Content-Type`.
    pub media_type: &'static str,
    /// The file.
    pub bytes: &'static [u8],
}

const HTML: &str = "text/html; charset=utf-8";
const JS: &str = "text/javascript; charset=utf-8";
const CSS: &str = "text/css; charset=utf-8";

macro_rules! asset {
    ($path:literal, $ty:expr, $file:literal) => {
        Asset {
            path: $path,
            media_type: $ty,
            bytes: include_bytes!($file),
        }
    };
}

/// Every page and asset served.
pub const ASSETS: &[Asset] = &[
    asset!("/", HTML, "../../web/index.html"),
    asset!("/playground", HTML, "../../web/index.html"),
    asset!("/docs", HTML, "../../web/docs.html"),
    asset!("/web/style.css", CSS, "../../web/style.css"),
    asset!("/web/js/api.js", JS, "../../web/js/api.js"),
    asset!("/web/js/decode.js", JS, "../../web/js/decode.js"),
    asset!("/web/js/docs.js", JS, "../../web/js/docs.js"),
    asset!("/web/js/dom.js", JS, "../../web/js/dom.js"),
    asset!("/web/js/playground.js", JS, "../../web/js/playground.js"),
    asset!("/web/js/render.js", JS, "../../web/js/render.js"),
    asset!("/web/js/samples.js", JS, "../../web/js/samples.js"),
    asset!("/web/js/schema.js", JS, "../../web/js/schema.js"),
    asset!(
        "/web/samples/home.jpg",
        "image/jpeg",
        "../../web/samples/home.jpg"
    ),
    asset!(
        "/web/samples/teddy-left.jpg",
        "image/jpeg",
        "../../web/samples/teddy-left.jpg"
    ),
    asset!(
        "/web/samples/teddy-right.jpg",
        "image/jpeg",
        "../../web/samples/teddy-right.jpg"
    ),
    asset!(
        "/web/samples/rubberwhale-10.jpg",
        "image/jpeg",
        "../../web/samples/rubberwhale-10.jpg"
    ),
    asset!(
        "/web/samples/rubberwhale-11.jpg",
        "image/jpeg",
        "../../web/samples/rubberwhale-11.jpg"
    ),
    asset!(
        "/web/samples/pair_a.png",
        "image/png",
        "examples/pair_a.png"
    ),
    asset!(
        "/web/samples/pair_b.png",
        "image/png",
        "examples/pair_b.png"
    ),
    asset!("/web/samples/left.png", "image/png", "examples/left.png"),
    asset!("/web/samples/right.png", "image/png", "examples/right.png"),
    asset!(
        "/web/samples/shapes.png",
        "image/png",
        "examples/shapes.png"
    ),
    asset!("/web/samples/photo.png", "image/png", "examples/photo.png"),
    asset!(
        "/web/samples/texture.png",
        "image/png",
        "examples/texture.png"
    ),
];

/// The policy of the HTML pages: scripts, styles, fetches and images from this origin only.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
     img-src 'self' data: blob:; connect-src 'self'; base-uri 'none'; form-action 'none'; \
     frame-ancestors 'none'";

/// Whether `path` is one of the pages or assets (open without an API key).
pub fn is_web_path(path: &str) -> bool {
    ASSETS.iter().any(|a| a.path == path)
}

fn answer(asset: &'static Asset) -> Response {
    let mut r = (StatusCode::OK, asset.bytes).into_response();
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(asset.media_type),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    if asset.media_type == HTML {
        h.insert(
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CONTENT_SECURITY_POLICY),
        );
        h.insert(
            header::REFERRER_POLICY,
            HeaderValue::from_static("no-referrer"),
        );
    }
    r
}

/// The routes of every page and asset.
pub fn routes(mut router: Router<AppState>) -> Router<AppState> {
    for asset in ASSETS {
        router = router.route(asset.path, get(move || async move { answer(asset) }));
    }
    router
}
