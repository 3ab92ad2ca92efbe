//! The HTTP side: routes, the token check and the security headers.
//!
//! | route | answer |
//! |---|---|
//! | `/` | the index page |
//! | `/run/{id}` | a run's page |
//! | `/api/runs` | every run's summary (JSON) |
//! | `/api/run/{id}` | one run's view (JSON: curve, candidates, times, warnings) |
//! | `/api/run/{id}/chart/{name}` | one of its charts (SVG) |
//! | `/assets/{app.js, style.css}` | the page's script and style, built into the binary |
//!
//! Runs are addressed by the opaque ids of the last discovery only: an id that is not in
//! the table (whatever it holds: `..`, a path, percent-encoded bytes) is a 404 and reads
//! nothing. Handlers read the published [`Snapshot`](crate::catalog::Snapshot) only.

use crate::assets;
use crate::auth::{self, Verdict};
use crate::catalog::Catalog;
use crate::charts;
use crate::watch::RunView;
use axum::Router;
use axum::extract::{Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde_json::{Value, json};
use std::sync::Arc;

/// What the handlers share.
#[derive(Debug)]
pub struct AppState {
    /// The runs.
    pub catalog: Arc<Catalog>,
    /// The token every request must carry, if any.
    pub token: Option<String>,
    /// The port listened on (it names the token's cookie).
    pub port: u16,
}

/// The application: every route behind the token check and the security headers.
pub fn router(state: Arc<AppState>) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/run/{id}", get(run_page))
        .route("/api/runs", get(api_runs))
        .route("/api/run/{id}", get(api_run))
        .route("/api/run/{id}/chart/{name}", get(api_chart))
        .route("/assets/{name}", get(asset))
        .fallback(not_found)
        .layer(middleware::from_fn_with_state(state.clone(), guard))
        .with_state(state)
}

async fn guard(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
    let verdict = auth::check(
        state.token.as_deref(),
        request.uri().query(),
        request.headers(),
    );
    let mut response = match verdict {
        Verdict::NoToken => (
            StatusCode::UNAUTHORIZED,
            "this ephe serve needs its token: open the link it printed at start (?token=...)\n",
        )
            .into_response(),
        Verdict::ForeignHost => (
            StatusCode::FORBIDDEN,
            "ephe serve answers only to localhost without a token (see docs/serve.md)\n",
        )
            .into_response(),
        Verdict::Allowed | Verdict::AllowedSetCookie => next.run(request).await,
    };
    let h = response.headers_mut();
    if verdict == Verdict::AllowedSetCookie
        && let Some(token) = &state.token
        && let Ok(v) = HeaderValue::from_str(&auth::set_cookie(token, state.port))
    {
        h.insert(header::SET_COOKIE, v);
    }
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
        ),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    response
}

async fn not_found() -> Response {
    (StatusCode::NOT_FOUND, "not found\n").into_response()
}

fn typed(content_type: &'static str, body: impl IntoResponse) -> Response {
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

async fn index() -> Response {
    typed("text/html; charset=utf-8", assets::INDEX_HTML)
}

async fn asset(Path(name): Path<String>) -> Response {
    match name.as_str() {
        "app.js" => typed("text/javascript; charset=utf-8", assets::APP_JS),
        "style.css" => typed("text/css; charset=utf-8", assets::STYLE_CSS),
        _ => not_found().await,
    }
}

fn find(state: &AppState, id: &str) -> Option<Arc<RunView>> {
    state.catalog.snapshot().by_id.get(id).cloned()
}

async fn run_page(State(state): State<Arc<AppState>>, Path(id): Path<String>) -> Response {
    match find(&state, &id) {
        Some(_) => typed("text/html; charset=utf-8", assets::RUN_HTML),
        None => not_found().await,
    }
}

/// A run's line in the index.
pub fn summary(v: &RunView) -> Value {
    json!({
        "id": v.id,
        "kind": v.kind,
        "source": v.source,
        "name": v.name,
        "method": v.method,
        "task": v.task,
        "generation": v.generation,
        "best": v.best,
        "updated": v.updated,
        "activity": v.activity,
        "version": v.version,
        "warnings": v.warnings.len(),
        "error": v.error,
    })
}

fn json_response(value: &Value) -> Response {
    typed("application/json", value.to_string())
}

async fn api_runs(State(state): State<Arc<AppState>>) -> Response {
    let snapshot = state.catalog.snapshot();
    let runs: Vec<Value> = snapshot.runs.iter().map(|v| summary(v)).collect();
    json_response(&json!({ "runs": runs }))
}

async fn api_run(State(state): State<Arc<AppState>>, Path(id): Path<String>) -> Response {
    match find(&state, &id) {
        Some(v) => {
            let mut value = serde_json::to_value(&*v).unwrap_or(Value::Null);
            value["charts"] = json!(charts::names(v.kind));
            json_response(&value)
        }
        None => not_found().await,
    }
}

async fn api_chart(
    State(state): State<Arc<AppState>>,
    Path((id, name)): Path<(String, String)>,
) -> Response {
    let Some(view) = find(&state, &id) else {
        return not_found().await;
    };
    if !charts::names(view.kind).contains(&name.as_str()) {
        return not_found().await;
    }
    // Drawing takes milliseconds: off the async workers.
    let drawn = tokio::task::spawn_blocking(move || charts::chart(&view, &name)).await;
    match drawn {
        Ok(Some(svg)) => typed("image/svg+xml", svg.as_str().to_owned()),
        _ => not_found().await,
    }
}
