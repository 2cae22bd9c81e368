//! The HTTP surface: the page and its assets, a JSON API, the view images and the event
//! stream. Every error is a JSON `{"error": ...}` with a status the page shows as a message.

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::extract::{DefaultBodyLimit, Path, Query, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures_util::Stream;
use roep_sim::{Catalog, Level};
use serde::Serialize;
use tokio::sync::broadcast::error::RecvError;

use crate::agents::{Agents, ChoiceNames};
use crate::evaluation::EvalRequest;
use crate::hub::{Hub, Watcher};
use crate::live::AskRequest;
use crate::scenes::SceneRef;
use crate::traces::{FileInfo, TraceFiles};
use crate::{assets, evaluation, live, scenes, ServeConfig, WebError, MAX_BODY_BYTES};

/// What every handler shares.
pub(crate) struct App {
    pub config: ServeConfig,
    pub agents: Arc<dyn Agents>,
    pub addr: SocketAddr,
    pub hub: Arc<Hub>,
    pub traces: TraceFiles,
    pub next_episode: AtomicU64,
    pub next_eval: AtomicU64,
    /// Set from the page to stop the running evaluation.
    pub eval_stop: AtomicBool,
}

impl App {
    pub fn new(config: ServeConfig, agents: Arc<dyn Agents>, addr: SocketAddr) -> Self {
        App {
            hub: Arc::new(Hub::new(config.limits.max_clients)),
            traces: TraceFiles::new(config.traces.clone(), config.limits.max_trace_bytes),
            config,
            agents,
            addr,
            next_episode: AtomicU64::new(1),
            next_eval: AtomicU64::new(1),
            eval_stop: AtomicBool::new(false),
        }
    }
}

type Shared = State<Arc<App>>;

pub(crate) fn router(app: Arc<App>) -> Router {
    Router::new()
        .route("/", get(|| async { asset("text/html; charset=utf-8", assets::INDEX) }))
        .route("/app.js", get(|| async { asset("text/javascript; charset=utf-8", assets::APP_JS) }))
        .route("/style.css", get(|| async { asset("text/css; charset=utf-8", assets::STYLE_CSS) }))
        .route("/api/options", get(options))
        .route("/api/scene", get(scene))
        .route("/api/ask", post(ask))
        .route("/api/episode", get(|State(app): Shared| async move { Json(app.hub.episode()) }))
        .route("/api/events", get(events))
        .route("/api/view/{episode}/{k}", get(view))
        .route("/api/traces", get(|State(app): Shared| async move { Json(app.traces.list()) }))
        .route("/api/traces/{file}", get(trace_listing))
        .route("/api/traces/{file}/{i}", get(trace_episode))
        .route("/api/traces/{file}/{i}/view/{k}", get(trace_view))
        .route("/api/eval", get(|State(app): Shared| async move { Json(app.hub.eval()) }).post(eval_start))
        .route("/api/eval/stop", post(eval_stop))
        .fallback(|| async { WebError::NotFound("no such page".into()) })
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app)
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type), (header::CACHE_CONTROL, "no-cache")], body).into_response()
}

impl IntoResponse for WebError {
    fn into_response(self) -> Response {
        let status = match &self {
            WebError::UnknownScenario { .. } | WebError::NotFound(_) => StatusCode::NOT_FOUND,
            WebError::Scene(_) | WebError::Unanswerable(_) | WebError::Trace(_) => StatusCode::UNPROCESSABLE_ENTITY,
            WebError::BadRequest(_) => StatusCode::BAD_REQUEST,
            WebError::Busy(_) => StatusCode::CONFLICT,
            WebError::TooManyClients(_) => StatusCode::SERVICE_UNAVAILABLE,
            WebError::Bind { .. } | WebError::Serve(_) => StatusCode::INTERNAL_SERVER_ERROR,
        };
        error(status, live::chain(&self))
    }
}

fn error(status: StatusCode, message: String) -> Response {
    (status, Json(serde_json::json!({ "error": message }))).into_response()
}

fn json_rejected(r: JsonRejection) -> Response {
    if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
        return error(r.status(), format!("the request body is over {} KB; refused", MAX_BODY_BYTES / 1024));
    }
    error(r.status(), r.body_text())
}

/// Runs blocking work (file reads, scene generation) off the thread that serves the pages.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T, WebError> + Send + 'static) -> Result<T, WebError> {
    tokio::task::spawn_blocking(f).await.unwrap_or_else(|e| Err(WebError::NotFound(format!("the request failed: {e}"))))
}

/// Pages served from loopback only answer to loopback names, so a web page elsewhere cannot
/// reach this server through a DNS name rebound to 127.0.0.1; a request a page of another
/// origin sends (its `Origin` names another host) is refused; every answer says not to sniff
/// types, frame the page or run scripts from elsewhere.
async fn guard(State(app): Shared, req: Request, next: Next) -> Response {
    let host = req.headers().get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
    if app.addr.ip().is_loopback() && !host_is_loopback(host) {
        return error(StatusCode::FORBIDDEN, format!("this server answers to loopback names only, not `{host}`"));
    }
    if let Some(origin) = req.headers().get(header::ORIGIN) {
        let same = origin.to_str().ok().and_then(|o| o.strip_prefix("http://")).is_some_and(|o| o.eq_ignore_ascii_case(host));
        if !same {
            return error(StatusCode::FORBIDDEN, "requests from pages of other origins are refused".into());
        }
    }
    let mut res = next.run(req).await;
    let h = res.headers_mut();
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static("default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; object-src 'none'"),
    );
    res
}

fn host_is_loopback(host: &str) -> bool {
    let name = match host.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(n, _)| n),
    };
    name.eq_ignore_ascii_case("localhost") || name.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[derive(Serialize)]
struct Options {
    names: ChoiceNames,
    defaults: crate::Choice,
    scenarios: Vec<String>,
    levels: Vec<&'static str>,
    traces: Vec<FileInfo>,
    max_body_bytes: usize,
    max_eval_episodes: u64,
}

async fn options(State(app): Shared) -> Json<Options> {
    Json(Options {
        names: app.agents.names(),
        defaults: app.agents.defaults(),
        scenarios: scenes::list(&app.config.scenarios),
        levels: Level::EVERY.iter().map(|l| l.name()).collect(),
        traces: app.traces.list(),
        max_body_bytes: MAX_BODY_BYTES,
        max_eval_episodes: app.config.limits.max_eval_episodes,
    })
}

async fn scene(State(app): Shared, q: Result<Query<SceneRef>, QueryRejection>) -> Response {
    let Query(r) = match q {
        Ok(q) => q,
        Err(e) => return error(e.status(), e.body_text()),
    };
    let dir = app.config.scenarios.clone();
    match blocking(move || Ok(r.pick(Catalog::embedded(), &dir)?.info(Catalog::embedded()))).await {
        Ok(info) => Json(info).into_response(),
        Err(e) => e.into_response(),
    }
}

async fn ask(State(app): Shared, body: Result<Json<AskRequest>, JsonRejection>) -> Response {
    let Json(req) = match body {
        Ok(b) => b,
        Err(r) => return json_rejected(r),
    };
    let a = app.clone();
    match blocking(move || live::start(&a, req)).await {
        Ok(id) => (StatusCode::ACCEPTED, Json(serde_json::json!({ "episode": id }))).into_response(),
        Err(e) => e.into_response(),
    }
}

/// The open stream of one tab: dropping it (the tab closed) frees its place.
struct Stream1 {
    hub: Arc<Hub>,
    rx: tokio::sync::broadcast::Receiver<crate::hub::Message>,
    /// Messages numbered up to here are in the state the tab was sent.
    floor: u64,
    first: Option<String>,
    _watcher: Watcher,
}

async fn events(State(app): Shared) -> Result<Sse<impl Stream<Item = Result<SseEvent, Infallible>>>, WebError> {
    let watcher = app.hub.join().ok_or(WebError::TooManyClients(app.config.limits.max_clients))?;
    let (floor, snapshot, rx) = app.hub.subscribe();
    let start = Stream1 { hub: app.hub.clone(), rx, floor, first: Some(snapshot), _watcher: watcher };
    let stream = futures_util::stream::unfold(start, |mut s| async move {
        if let Some(text) = s.first.take() {
            return Some((Ok(SseEvent::default().data(text)), s));
        }
        loop {
            match s.rx.recv().await {
                Ok(m) if m.0 <= s.floor => continue,
                Ok(m) => return Some((Ok(SseEvent::default().data(m.1.as_str())), s)),
                // Fell behind: the whole state again, then what follows it.
                Err(RecvError::Lagged(_)) => {
                    let (floor, text) = s.hub.snapshot();
                    s.floor = floor;
                    return Some((Ok(SseEvent::default().data(text)), s));
                }
                Err(RecvError::Closed) => return None,
            }
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

fn png(bytes: impl Into<axum::body::Body>) -> Response {
    ([(header::CONTENT_TYPE, "image/png"), (header::CACHE_CONTROL, "no-store")], bytes.into()).into_response()
}

async fn view(State(app): Shared, Path((episode, k)): Path<(u64, usize)>) -> Response {
    match app.hub.view(episode, k) {
        Some(bytes) => png(axum::body::Bytes::from_owner(ArcBytes(bytes))),
        None => {
            WebError::NotFound(format!("view {k} of episode {episode} is not kept (only the last episodes' views are)")).into_response()
        }
    }
}

/// A kept view lent to a response without copying it.
struct ArcBytes(Arc<Vec<u8>>);

impl AsRef<[u8]> for ArcBytes {
    fn as_ref(&self) -> &[u8] {
        self.0.as_slice()
    }
}

async fn trace_listing(State(app): Shared, Path(file): Path<String>) -> Response {
    let a = app.clone();
    match blocking(move || a.traces.listing(&file)).await {
        Ok(l) => Json(l).into_response(),
        Err(e) => e.into_response(),
    }
}

async fn trace_episode(State(app): Shared, Path((file, i)): Path<(String, usize)>) -> Response {
    let a = app.clone();
    match blocking(move || a.traces.episode(&file, i)).await {
        Ok(d) => Json(d).into_response(),
        Err(e) => e.into_response(),
    }
}

async fn trace_view(State(app): Shared, Path((file, i, k)): Path<(String, usize, usize)>) -> Response {
    let a = app.clone();
    match blocking(move || a.traces.view(&file, i, k)).await {
        Ok(bytes) => png(bytes),
        Err(e) => e.into_response(),
    }
}

async fn eval_start(State(app): Shared, body: Result<Json<EvalRequest>, JsonRejection>) -> Response {
    let Json(req) = match body {
        Ok(b) => b,
        Err(r) => return json_rejected(r),
    };
    let a = app.clone();
    match blocking(move || evaluation::start(&a, req)).await {
        Ok(id) => (StatusCode::ACCEPTED, Json(serde_json::json!({ "eval": id }))).into_response(),
        Err(e) => e.into_response(),
    }
}

async fn eval_stop(State(app): Shared, body: Result<Json<serde_json::Value>, JsonRejection>) -> Response {
    // A JSON body, as every POST here takes: a cross-site form cannot send one.
    if let Err(r) = body {
        return json_rejected(r);
    }
    if !app.hub.evaluating.load(Ordering::SeqCst) {
        return WebError::NotFound("no evaluation is running".into()).into_response();
    }
    app.eval_stop.store(true, Ordering::SeqCst);
    Json(serde_json::json!({ "stopping": true })).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_names_pass_the_host_check() {
        for ok in ["127.0.0.1:8080", "localhost:1", "LOCALHOST", "[::1]:80", "127.3.2.1"] {
            assert!(host_is_loopback(ok), "{ok}");
        }
        for bad in ["evil.example:8080", "192.168.1.2:80", "", "[::2]:1", "localhost.evil.example"] {
            assert!(!host_is_loopback(bad), "{bad}");
        }
    }
}
