//! The MCP side: rmcp's server on stdio or streamable HTTP, on a tokio thread of its own. Each
//! request becomes a job for the [`crate::Session`] on the robot's thread, and waits for its
//! answer; only the five tools and the listed resources exist.

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use base64::Engine;
use http_body_util::{BodyExt, Full};
use hyper::body::{Bytes, Incoming};
use hyper_util::rt::{TokioIo, TokioTimer};
use rmcp::handler::server::common::reject_cursor;
use rmcp::model::{
    CallToolRequestParams, CallToolResponse, CallToolResult, ContentBlock, Implementation, JsonObject, ListResourcesResult,
    ListToolsResult, PaginatedRequestParams, ProgressNotificationParam, ReadResourceRequestParams, ReadResourceResponse,
    ReadResourceResult, Resource, ResourceContents, ServerCapabilities, ServerConfig, Tool,
};
use rmcp::service::RequestContext;
use rmcp::transport::async_rw::AsyncRwTransport;
use rmcp::transport::streamable_http_server::session::local::LocalSessionManager;
use rmcp::transport::{StreamableHttpServerConfig, StreamableHttpService};
use rmcp::{ErrorData as McpError, RoleServer, ServerHandler, ServiceExt};
use tokio::sync::oneshot;

use crate::error::{CallError, ServeError};
use crate::session::{Progress, Reply, ResourceInfo, ResourceText};

/// Where the server listens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// JSON-RPC lines on stdin and stdout (what a client that starts `roep mcp` speaks).
    Stdio,
    /// Streamable HTTP at `http://ADDR:PORT/mcp`.
    Http(SocketAddr),
}

/// Bounds on what a client may send.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// The largest request, bytes: a stdio line or an HTTP body.
    pub max_request_bytes: usize,
    /// Calls that may wait for the robot; one more is refused as busy.
    pub queue: usize,
    /// HTTP connections open at once; more are closed at once.
    pub max_connections: usize,
}

impl Default for Limits {
    fn default() -> Self {
        // Every tool's arguments fit in a few hundred bytes; 256 KiB leaves room for _meta.
        Limits { max_request_bytes: 256 << 10, queue: 8, max_connections: 32 }
    }
}

/// A request for the robot's thread.
pub(crate) enum Request {
    /// A tool call; `progress` is there when the client asked for progress notifications.
    Call {
        name: String,
        arguments: Option<JsonObject>,
        progress: Option<Progress>,
    },
    ListResources,
    ReadResource {
        uri: String,
    },
}

/// The robot thread's answer.
#[derive(Debug)]
pub(crate) enum Response {
    Tool(Result<Reply, CallError>),
    Resources(Vec<ResourceInfo>),
    Resource(Result<ResourceText, CallError>),
}

/// A request and where its answer goes.
pub(crate) struct Job {
    pub(crate) request: Request,
    pub(crate) reply: oneshot::Sender<Response>,
}

/// The requests for the robot's thread, until the transport ends.
pub struct Inbox {
    jobs: mpsc::Receiver<Job>,
}

impl Inbox {
    /// The next request; `None` once the server has stopped.
    pub(crate) fn next(&self) -> Option<Job> {
        self.jobs.recv().ok()
    }
}

/// The running MCP transport.
pub struct Endpoint {
    thread: JoinHandle<Result<(), ServeError>>,
    addr: Option<SocketAddr>,
    stop: Arc<AtomicBool>,
}

impl Endpoint {
    /// The address the HTTP server is bound to (port 0 asked for any free one).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.addr
    }

    /// Stops the transport (if it has not ended by itself) and waits for its thread.
    pub fn join(self) -> Result<(), ServeError> {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.join().unwrap_or_else(|_| Err(ServeError::Transport("the MCP thread panicked".into())))
    }
}

/// Starts the MCP transport on a thread of its own. Requests arrive in the [`Inbox`], for
/// [`crate::Session::serve`]; setting `stop` ends the transport, and with it the inbox.
pub fn start(transport: Transport, limits: Limits, stop: Arc<AtomicBool>) -> Result<(Endpoint, Inbox), ServeError> {
    let (tx, jobs) = mpsc::sync_channel(limits.queue.max(1));
    let handler = Handler { jobs: tx, tools: Arc::new(crate::tools::list()) };
    let listener = match transport {
        Transport::Stdio => None,
        Transport::Http(addr) => {
            let l = std::net::TcpListener::bind(addr).map_err(|source| ServeError::Bind { addr, source })?;
            l.set_nonblocking(true).map_err(|source| ServeError::Io { what: "setting up the listener".into(), source })?;
            Some(l)
        }
    };
    let addr = match &listener {
        Some(l) => Some(l.local_addr().map_err(|source| ServeError::Io { what: "reading the bound address".into(), source })?),
        None => None,
    };
    if let Some(a) = addr.filter(|a| !a.ip().is_loopback()) {
        tracing::warn!("serving MCP on {a}, which is not loopback: anyone who can reach it can move the robot");
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|source| ServeError::Io { what: "starting the async runtime".into(), source })?;
    let flag = stop.clone();
    let thread = std::thread::Builder::new()
        .name("roep-mcp".into())
        .spawn(move || {
            let served = match listener {
                None => runtime.block_on(serve_stdio(handler, limits, &flag)),
                Some(l) => runtime.block_on(serve_http(l, handler, limits, &flag)),
            };
            // A blocking stdin read cannot be cancelled; do not wait on it.
            runtime.shutdown_timeout(Duration::from_millis(200));
            served
        })
        .map_err(|source| ServeError::Io { what: "starting the MCP thread".into(), source })?;
    Ok((Endpoint { thread, addr, stop }, Inbox { jobs }))
}

/// Resolves once `flag` is set.
async fn stopped(flag: &AtomicBool) {
    while !flag.load(Ordering::SeqCst) {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn serve_stdio(handler: Handler, limits: Limits, stop: &AtomicBool) -> Result<(), ServeError> {
    let (read, write) = rmcp::transport::stdio_pipes();
    let transport = AsyncRwTransport::new_server(read, write).with_max_line_length(limits.max_request_bytes);
    let running = tokio::select! {
        r = handler.serve(transport) => r.map_err(|e| ServeError::Transport(e.to_string()))?,
        _ = stopped(stop) => return Ok(()),
    };
    tokio::select! {
        quit = running.waiting() => {
            tracing::info!("the MCP client closed stdio ({quit:?})");
            Ok(())
        }
        _ = stopped(stop) => Ok(()),
    }
}

async fn serve_http(listener: std::net::TcpListener, handler: Handler, limits: Limits, stop: &AtomicBool) -> Result<(), ServeError> {
    let listener = tokio::net::TcpListener::from_std(listener).map_err(|source| ServeError::Io { what: "listening".into(), source })?;
    let addr = listener.local_addr().map_err(|source| ServeError::Io { what: "reading the bound address".into(), source })?;
    // No browser page may drive the robot: a request that carries an Origin header is refused
    // (MCP clients send none).
    let mut config =
        StreamableHttpServerConfig::default().with_max_request_body_bytes(limits.max_request_bytes).enforce_origin_validation();
    if !addr.ip().is_loopback() {
        // rmcp accepts loopback Host headers only (against DNS rebinding); add the address bound.
        let mut hosts = config.allowed_hosts.clone();
        hosts.push(addr.ip().to_string());
        config = config.with_allowed_hosts(hosts);
    }
    let cancel = config.cancellation_token.clone();
    let service = StreamableHttpService::new(move || Ok(handler.clone()), Arc::new(LocalSessionManager::default()), config);
    let connections = Arc::new(tokio::sync::Semaphore::new(limits.max_connections.max(1)));
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    tracing::warn!("accepting a connection: {e}");
                    continue;
                }
            },
            _ = stopped(stop) => break,
        };
        let Ok(permit) = connections.clone().try_acquire_owned() else {
            tracing::warn!("refusing {peer}: {} connections are open", limits.max_connections);
            continue;
        };
        let service = service.clone();
        tokio::spawn(async move {
            let svc = hyper::service::service_fn(move |req: hyper::Request<Incoming>| {
                let service = service.clone();
                async move {
                    if req.uri().path() != "/mcp" {
                        let mut not_found = hyper::Response::new(Full::new(Bytes::from_static(b"roep serves MCP at /mcp\n")).boxed());
                        *not_found.status_mut() = hyper::StatusCode::NOT_FOUND;
                        return Ok::<_, Infallible>(not_found);
                    }
                    Ok(service.handle(req).await)
                }
            });
            let conn = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                // A client that never finishes its headers does not hold a connection.
                .header_read_timeout(Duration::from_secs(10))
                .serve_connection(TokioIo::new(stream), svc);
            if let Err(e) = conn.await {
                tracing::debug!("connection from {peer}: {e}");
            }
            drop(permit);
        });
    }
    cancel.cancel();
    Ok(())
}

/// rmcp's handler: forwards to the robot's thread and turns its answers into MCP results.
#[derive(Clone)]
struct Handler {
    jobs: SyncSender<Job>,
    tools: Arc<Vec<Tool>>,
}

impl Handler {
    async fn submit(&self, request: Request) -> Result<Response, McpError> {
        let (reply, answer) = oneshot::channel();
        self.jobs.try_send(Job { request, reply }).map_err(|e| match e {
            TrySendError::Full(_) => {
                McpError::internal_error("roep is busy: the robot serves one call at a time and others are waiting; try again", None)
            }
            TrySendError::Disconnected(_) => McpError::internal_error("the robot's session has ended", None),
        })?;
        answer.await.map_err(|_| McpError::internal_error("the robot's session ended before answering", None))
    }
}

fn unexpected() -> McpError {
    McpError::internal_error("the robot's session answered another request", None)
}

/// A tool's reply as MCP content: its JSON (also as text, for clients that read no
/// structured content), then each view as a PNG image.
fn tool_result(reply: Reply) -> CallToolResult {
    let mut result = CallToolResult::structured(reply.structured);
    let b64 = base64::engine::general_purpose::STANDARD;
    result.content.extend(reply.images.iter().map(|png| ContentBlock::image(b64.encode(png), "image/png")));
    result
}

impl ServerHandler for Handler {
    fn get_info(&self) -> ServerConfig {
        ServerConfig::new(ServerCapabilities::builder().enable_tools().enable_resources().build())
            .with_server_info(Implementation::new("roep", env!("CARGO_PKG_VERSION")).with_title("roep: a robot that looks around a table"))
            .with_instructions(
                "A robot stands by a round table. Ask it whether an object is on the table with `ask` (roep's agent looks and answers), \
                 or look around yourself: `look`, `rotate` left or right (30 degrees, six moves an episode), `status`, and `reset` to a \
                 scenario (see the roep://scenarios resources) or a generated scene.",
            )
    }

    async fn list_tools(
        &self,
        request: Option<PaginatedRequestParams>,
        _: RequestContext<RoleServer>,
    ) -> Result<ListToolsResult, McpError> {
        reject_cursor(request.as_ref())?;
        Ok(ListToolsResult::with_all_items(self.tools.as_ref().clone()))
    }

    fn get_tool(&self, name: &str) -> Option<Tool> {
        self.tools.iter().find(|t| t.name == name).cloned()
    }

    async fn call_tool(&self, request: CallToolRequestParams, ctx: RequestContext<RoleServer>) -> Result<CallToolResponse, McpError> {
        // A client that sent a progress token hears of each view and move of an `ask` while
        // the episode runs: the robot's thread sends them here, and this task forwards them.
        let (progress, forward) = match ctx.meta.get_progress_token() {
            Some(token) => {
                let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(u32, String)>();
                let peer = ctx.peer.clone();
                let forward = tokio::spawn(async move {
                    while let Some((step, message)) = rx.recv().await {
                        let p = ProgressNotificationParam::new(token.clone(), step as f64)
                            .with_total(crate::session::PROGRESS_STEPS as f64)
                            .with_message(message);
                        if peer.notify_progress(p).await.is_err() {
                            break;
                        }
                    }
                });
                let sink: Progress = Box::new(move |step, message| {
                    let _ = tx.send((step, message));
                });
                (Some(sink), Some(forward))
            }
            None => (None, None),
        };
        let call = Request::Call { name: request.name.into_owned(), arguments: request.arguments, progress };
        let response = self.submit(call).await;
        // Every notification goes out before the result (the sender is gone with the call).
        if let Some(f) = forward {
            let _ = f.await;
        }
        match response? {
            Response::Tool(Ok(reply)) => Ok(tool_result(reply).into()),
            Response::Tool(Err(e)) if e.is_protocol() => Err(McpError::invalid_params(e.to_string(), None)),
            // The robot refused or failed: a result the model reads, not an opaque protocol error.
            Response::Tool(Err(e)) => Ok(CallToolResult::error(vec![ContentBlock::text(e.to_string())]).into()),
            _ => Err(unexpected()),
        }
    }

    async fn list_resources(
        &self,
        request: Option<PaginatedRequestParams>,
        _: RequestContext<RoleServer>,
    ) -> Result<ListResourcesResult, McpError> {
        reject_cursor(request.as_ref())?;
        let Response::Resources(list) = self.submit(Request::ListResources).await? else { return Err(unexpected()) };
        let resources =
            list.into_iter().map(|r| Resource::new(r.uri, r.name).with_description(r.description).with_mime_type(r.mime)).collect();
        Ok(ListResourcesResult::with_all_items(resources))
    }

    async fn read_resource(
        &self,
        request: ReadResourceRequestParams,
        _: RequestContext<RoleServer>,
    ) -> Result<ReadResourceResponse, McpError> {
        match self.submit(Request::ReadResource { uri: request.uri }).await? {
            Response::Resource(Ok(r)) => {
                let contents = ResourceContents::text(r.text, r.uri).with_mime_type(r.mime);
                // The trace changes with every call: no client may cache it.
                Ok(ReadResourceResult::new(vec![contents]).with_ttl_ms(0).into())
            }
            Response::Resource(Err(e @ CallError::UnknownResource(_))) => Err(McpError::resource_not_found(e.to_string(), None)),
            Response::Resource(Err(e)) => Err(McpError::internal_error(e.to_string(), None)),
            _ => Err(unexpected()),
        }
    }
}
