//! The dashboard's HTTP side: axum on a single-threaded tokio runtime of its own.
//!
//! Routes: `/` and the page's assets (built into the binary, public: they hold no run data);
//! `GET /events?token=T` (Server-Sent Events, one JSON frame per message, newest only);
//! `GET /api/frame?token=T` (the current frame once); `POST /api/control/ACTION?token=T`
//! with ACTION `toggle-pause`, `toggle-exploit`, `save-and-stop` or `stop`, which sends the
//! same [`Control`] the keys send. The token may also come in an `X-Dashboard-Token` header.
//! Controls are refused (403) without the token or from another origin: a browser says where
//! a request comes from in `Sec-Fetch-Site` and `Origin`, and a page on another site can
//! neither read the token nor pass these checks. The token check is a layer over the data
//! routes ([`require_token`]) and the security headers one over every response, refusals and
//! 404s included ([`security_headers`]).

use std::convert::Infallible;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

use axum::extract::rejection::PathRejection;
use axum::extract::{FromRef, Path, Query, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode, Uri};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc as tmpsc, oneshot, watch};

use super::state::DashState;
use super::{DashUpdate, FRAME_INTERVAL};
use crate::run::controls::Control;

/// At most this many streams at once; more get 503 (each costs a task and a socket).
pub(super) const MAX_CLIENTS: usize = 32;

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE_CSS: &str = include_str!("assets/style.css");
/// The helpers and the arena drawing both pages use.
const PAGE_JS: &str = include_str!("assets/page.js");
const UPLOT_JS: &str = include_str!("assets/vendor/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("assets/vendor/uPlot.min.css");

/// The page may load only its own scripts and styles and talk only to this server, so even a
/// string that slipped into the DOM as HTML could not run.
pub(super) const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; \
                   img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'";

/// A run's page, before it serves.
#[derive(Debug)]
pub(crate) struct Server {
    token: String,
    controls: Option<Mutex<mpsc::Sender<Control>>>,
}

/// What every page's frame and event-stream handlers share: the run's page and the fleet's
/// serve their frames the same way.
#[derive(Debug, Clone)]
pub(super) struct Frames {
    /// The newest frame.
    frames: watch::Receiver<Arc<str>>,
    /// Open event streams.
    clients: Arc<AtomicUsize>,
}

impl Frames {
    /// The frames of a page, with no event stream open yet.
    pub(super) fn new(frames: watch::Receiver<Arc<str>>) -> Self {
        Self {
            frames,
            clients: Arc::new(AtomicUsize::new(0)),
        }
    }
}

/// What the run page's handlers share.
#[derive(Debug, Clone)]
struct AppState {
    /// The loop's control queue; `None` when the page only follows files.
    controls: Option<Arc<Mutex<mpsc::Sender<Control>>>>,
    /// The page's frames.
    frames: Frames,
}

impl FromRef<AppState> for Frames {
    fn from_ref(s: &AppState) -> Self {
        s.frames.clone()
    }
}

impl Server {
    /// A server for one run.
    pub(crate) fn new(token: String, controls: Option<mpsc::Sender<Control>>) -> Self {
        Self {
            token,
            controls: controls.map(Mutex::new),
        }
    }

    /// True when the buttons reach a running loop.
    pub(crate) fn has_controls(&self) -> bool {
        self.controls.is_some()
    }

    /// Serve until `shutdown` fires (or its sender is dropped). Runs the aggregator too,
    /// publishing its frames on `frames`.
    pub(crate) fn run(
        self,
        listener: std::net::TcpListener,
        updates: tmpsc::Receiver<DashUpdate>,
        frames: (watch::Sender<Arc<str>>, watch::Receiver<Arc<str>>),
        shutdown: oneshot::Receiver<()>,
    ) {
        let Some(rt) = page_runtime("dashboard") else {
            return;
        };
        let controls = self.controls.is_some();
        rt.block_on(async move {
            let (frames_tx, frames_rx) = frames;
            tokio::spawn(aggregate(updates, frames_tx, controls));
            let state = AppState {
                controls: self.controls.map(Arc::new),
                frames: Frames::new(frames_rx),
            };
            let app = router(state, Arc::from(self.token));
            serve_until("dashboard", listener, app, shutdown).await;
        });
    }
}

/// The single-threaded runtime a page's server runs on; `None` (logged, naming `page`) when
/// it cannot start.
pub(super) fn page_runtime(page: &str) -> Option<tokio::runtime::Runtime> {
    match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => Some(rt),
        Err(e) => {
            tracing::error!("{page}: cannot start its runtime: {e}");
            None
        }
    }
}

/// Serve `app` on `listener` until `shutdown` fires (or its sender is dropped); a failure is
/// logged, naming `page`. Call it inside the page's runtime.
pub(super) async fn serve_until(
    page: &str,
    listener: std::net::TcpListener,
    app: Router,
    shutdown: oneshot::Receiver<()>,
) {
    let listener = match tokio::net::TcpListener::from_std(listener) {
        Ok(l) => l,
        Err(e) => {
            tracing::error!("{page}: cannot use the socket: {e}");
            return;
        }
    };
    // Not a graceful shutdown: that would wait for every open event stream to end.
    tokio::select! {
        r = axum::serve(listener, app) => {
            if let Err(e) = r {
                tracing::error!("{page}: server stopped: {e}");
            }
        }
        _ = shutdown => {}
    }
}

/// Fold updates into the state and publish a frame at most every [`FRAME_INTERVAL`].
async fn aggregate(
    updates: tmpsc::Receiver<DashUpdate>,
    frames: watch::Sender<Arc<str>>,
    controls: bool,
) {
    let st = DashState::new(controls);
    fold_and_publish(
        updates,
        st,
        DashState::apply,
        |st| Arc::from(st.frame()),
        frames,
    )
    .await;
    // The source ended: the last frame stays up for late viewers.
}

/// Fold every update into `st` with `apply` as it comes, and publish `frame(st)` at most every
/// [`FRAME_INTERVAL`] (the updates that arrive in between are folded into the same frame),
/// and once more when the updates end.
pub(super) async fn fold_and_publish<S, U>(
    mut updates: tmpsc::Receiver<U>,
    mut st: S,
    apply: impl Fn(&mut S, U),
    frame: impl Fn(&S) -> Arc<str>,
    frames: watch::Sender<Arc<str>>,
) {
    let mut last = Instant::now();
    while let Some(u) = updates.recv().await {
        apply(&mut st, u);
        let deadline = tokio::time::Instant::from_std(last + FRAME_INTERVAL);
        let mut open = true;
        while let Ok(next) = tokio::time::timeout_at(deadline, updates.recv()).await {
            match next {
                Some(u) => apply(&mut st, u),
                None => {
                    open = false;
                    break;
                }
            }
        }
        frames.send_replace(frame(&st));
        last = Instant::now();
        if !open {
            break;
        }
    }
}

fn router(state: AppState, token: Arc<str>) -> Router {
    // The run's buttons, like its data, need the token; the page and its assets do not.
    let data = Router::new().route("/api/control/{action}", post(control));
    page_router(
        data,
        state,
        token,
        &[
            ("/", INDEX_HTML, HTML),
            ("/app.js", APP_JS, JS),
            ("/uplot.js", UPLOT_JS, JS),
            ("/uplot.css", UPLOT_CSS, CSS),
        ],
    )
}

pub(super) const HTML: &str = "text/html; charset=utf-8";
pub(super) const JS: &str = "text/javascript; charset=utf-8";
const CSS: &str = "text/css; charset=utf-8";

/// A page's whole router: its frame (`/api/frame`), its event stream (`/events`) and its
/// other `data` routes on `state`, which need `token`; its own `assets` (path, text, content
/// type) and the stylesheet and script every page loads, which are public (they hold no run
/// data); the security headers over all.
pub(super) fn page_router<S>(
    data: Router<S>,
    state: S,
    token: Arc<str>,
    assets: &[(&str, &'static str, &'static str)],
) -> Router
where
    S: Clone + Send + Sync + 'static,
    Frames: FromRef<S>,
{
    let data = data
        .route("/events", get(events))
        .route("/api/frame", get(frame))
        .route_layer(middleware::from_fn_with_state(token, require_token))
        .with_state(state);
    let shared = [("/style.css", STYLE_CSS, CSS), ("/page.js", PAGE_JS, JS)];
    assets
        .iter()
        .chain(&shared)
        .fold(Router::new(), |r, &(path, body, kind)| {
            r.route(path, get(move || asset(body, kind)))
        })
        .merge(data)
        .layer(middleware::map_response(security_headers))
}

/// The headers every response of a page carries, refusals and 404s included.
pub(super) async fn security_headers(mut r: Response) -> Response {
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    // The token is in the page's URL: never send it on as a referrer.
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    r
}

async fn asset(body: &'static str, kind: &'static str) -> Response {
    ([(header::CONTENT_TYPE, kind)], body).into_response()
}

pub(super) fn refuse(code: StatusCode, why: &str) -> Response {
    (code, format!("{why}\n")).into_response()
}

/// The page's token, as a request may carry it in its query.
#[derive(Debug, Deserialize)]
struct TokenQuery {
    token: Option<String>,
}

/// Refuse (403) a request that does not carry the page's token.
pub(super) async fn require_token(
    State(token): State<Arc<str>>,
    req: Request,
    next: Next,
) -> Response {
    if !token_matches(&token, req.uri(), req.headers()) {
        return refuse(StatusCode::FORBIDDEN, "missing or wrong token");
    }
    next.run(req).await
}

/// `token` came with the request, in `?token=` or the `X-Dashboard-Token` header. A query
/// that does not parse carries none.
fn token_matches(token: &str, uri: &Uri, headers: &HeaderMap) -> bool {
    let from_query = Query::<TokenQuery>::try_from_uri(uri)
        .ok()
        .and_then(|q| q.0.token);
    let from_header = headers
        .get("x-dashboard-token")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    match from_query.or(from_header) {
        Some(t) => constant_time_eq(t.as_bytes(), token.as_bytes()),
        None => false,
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A browser request from this page (or typed in), not from another site. Requests without
/// either header come from programs, which need the token all the same.
fn same_origin(headers: &HeaderMap) -> bool {
    if let Some(site) = headers.get("sec-fetch-site") {
        if !matches!(site.to_str(), Ok("same-origin") | Ok("none")) {
            return false;
        }
    }
    if let Some(origin) = headers.get(header::ORIGIN) {
        let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
        return match (origin.to_str(), host) {
            (Ok(o), Some(h)) => o == format!("http://{h}"),
            _ => false,
        };
    }
    true
}

async fn frame(State(s): State<Frames>) -> Response {
    frame_response(&s.frames)
}

/// The current frame as one JSON response.
fn frame_response(frames: &watch::Receiver<Arc<str>>) -> Response {
    let f = frames.borrow().clone();
    ([(header::CONTENT_TYPE, "application/json")], f.to_string()).into_response()
}

/// One of the [`MAX_CLIENTS`] event streams; dropping it gives the slot back.
#[derive(Debug)]
pub(super) struct ClientSlot(Arc<AtomicUsize>);

impl Drop for ClientSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Take one of the [`MAX_CLIENTS`] stream slots counted in `clients`, or the 503 that says
/// there is none left.
fn take_client_slot(clients: &Arc<AtomicUsize>) -> Result<ClientSlot, Response> {
    if clients.fetch_add(1, Ordering::SeqCst) >= MAX_CLIENTS {
        clients.fetch_sub(1, Ordering::SeqCst);
        return Err(refuse(
            StatusCode::SERVICE_UNAVAILABLE,
            "too many dashboard clients",
        ));
    }
    Ok(ClientSlot(clients.clone()))
}

/// The frames as Server-Sent Events, the current one first. `slot` is held while the stream
/// lives.
fn frame_events(rx: watch::Receiver<Arc<str>>, slot: ClientSlot) -> Response {
    // The newest frame only: a client that reads slowly skips frames, one that stops reading
    // holds nothing but this receiver.
    let stream =
        futures_util::stream::unfold((rx, slot, true), |(mut rx, slot, first)| async move {
            if !first && rx.changed().await.is_err() {
                return None;
            }
            let f = rx.borrow_and_update().clone();
            Some((
                Ok::<_, Infallible>(Event::default().data(&*f)),
                (rx, slot, false),
            ))
        });
    Sse::new(stream)
        .keep_alive(KeepAlive::default())
        .into_response()
}

async fn events(State(s): State<Frames>) -> Response {
    match take_client_slot(&s.clients) {
        Ok(slot) => frame_events(s.frames.clone(), slot),
        Err(busy) => busy,
    }
}

/// The buttons, as the page names them in the path (serde reads them: anything else is the
/// 404 that lists them).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum ControlAction {
    TogglePause,
    ToggleExploit,
    SaveAndStop,
    Stop,
}

impl ControlAction {
    fn control(self) -> Control {
        match self {
            ControlAction::TogglePause => Control::TogglePause,
            ControlAction::ToggleExploit => Control::ToggleExploit,
            ControlAction::SaveAndStop => Control::SaveAndStop,
            ControlAction::Stop => Control::Stop,
        }
    }

    /// The name the page knows it by (as in the path).
    fn name(self) -> &'static str {
        match self {
            ControlAction::TogglePause => "toggle-pause",
            ControlAction::ToggleExploit => "toggle-exploit",
            ControlAction::SaveAndStop => "save-and-stop",
            ControlAction::Stop => "stop",
        }
    }
}

/// A control's answer.
#[derive(Debug, Serialize)]
struct ControlDone<'a> {
    ok: bool,
    control: &'a str,
}

async fn control(
    State(s): State<AppState>,
    action: Result<Path<ControlAction>, PathRejection>,
    headers: HeaderMap,
) -> Response {
    if !same_origin(&headers) {
        return refuse(
            StatusCode::FORBIDDEN,
            "refused: the request comes from another site",
        );
    }
    let Ok(Path(action)) = action else {
        return refuse(
            StatusCode::NOT_FOUND,
            "unknown control: toggle-pause, toggle-exploit, save-and-stop or stop",
        );
    };
    let Some(tx) = &s.controls else {
        return refuse(
            StatusCode::CONFLICT,
            "this dashboard only follows the run's files; start the run with --dashboard for the controls",
        );
    };
    let sent = tx
        .lock()
        .map(|t| t.send(action.control()).is_ok())
        .unwrap_or(false);
    if !sent {
        return refuse(StatusCode::GONE, "the run has ended");
    }
    let name = action.name();
    tracing::info!("dashboard: {name}");
    let body = serde_json::to_string(&ControlDone {
        ok: true,
        control: name,
    })
    .unwrap_or_default();
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &'static str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, HeaderValue::from_static(v));
        }
        h
    }

    #[test]
    fn origin_checks() {
        assert!(same_origin(&headers(&[])));
        assert!(same_origin(&headers(&[
            ("host", "127.0.0.1:8000"),
            ("origin", "http://127.0.0.1:8000"),
            ("sec-fetch-site", "same-origin"),
        ])));
        assert!(!same_origin(&headers(&[
            ("host", "127.0.0.1:8000"),
            ("origin", "http://evil.example"),
        ])));
        assert!(!same_origin(&headers(&[("sec-fetch-site", "cross-site")])));
        assert!(!same_origin(&headers(&[(
            "origin",
            "http://127.0.0.1:8000"
        )])));
    }

    #[test]
    fn tokens_compare_whole() {
        let s = "abcd";
        let h = HeaderMap::new();
        let uri = |q: &str| q.parse::<Uri>().unwrap();
        assert!(token_matches(s, &uri("/x?token=abcd"), &h));
        assert!(token_matches(s, &uri("/x?a=1&token=abcd"), &h));
        assert!(!token_matches(s, &uri("/x?token=abc"), &h));
        assert!(!token_matches(s, &uri("/x"), &h));
        assert!(token_matches(
            s,
            &uri("/x"),
            &headers(&[("x-dashboard-token", "abcd")])
        ));
    }
}
