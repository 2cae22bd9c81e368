//! OpenAI-compatible HTTP backend: llama.cpp's `llama-server`, Ollama, vLLM or OpenAI.
//!
//! Differences handled here:
//! * Base URLs are accepted with or without a trailing `/v1` (Ollama's docs give
//!   `http://localhost:11434/v1`, llama.cpp's `http://localhost:8080`).
//! * Stop sequences are sent to the server (OpenAI takes at most 4) and always applied again
//!   on the client, so the result is the same whatever the server does with them.
//! * Token usage comes from the final chunk when the server sends it (`stream_options.
//!   include_usage`: OpenAI, vLLM, llama.cpp); otherwise content chunks are counted.
//! * Errors arrive as an HTTP status, as `data: {"error": ...}` (OpenAI, vLLM), or as an SSE
//!   `error:` field (llama.cpp); all become [`LlmError::ServerError`].
//! * `score_choices` needs prompt log-probabilities (`/v1/completions` with `echo` and
//!   `logprobs`, the legacy OpenAI format that vLLM also serves). llama.cpp and Ollama return
//!   log-probabilities only for generated tokens: the backend detects that and returns
//!   [`LlmError::Unsupported`] instead of a wrong number.

use crate::sse::SseParser;
use crate::stop::StopMatcher;
use crate::{BackendId, Completion, CompletionRequest, FinishReason, LlmBackend, LlmError, Prompt};
use serde_json::{json, Value};
use std::fmt;
use std::time::{Duration, Instant};

/// A secret API key. Its `Debug` shows only whether one is set, and it has no `Display`, so
/// it cannot end up in logs or error messages by accident.
#[derive(Clone, PartialEq, Eq)]
pub struct ApiKey(String);

impl ApiKey {
    /// Wraps a key.
    pub fn new(key: impl Into<String>) -> Self {
        Self(key.into())
    }
    /// The secret itself, for the `Authorization` header only.
    pub fn expose_secret(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for ApiKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("ApiKey(<redacted>)")
    }
}

/// Retries with exponential backoff on 429, 5xx, failed connections and connections closed
/// before a reply.
#[derive(Clone, Debug, PartialEq)]
pub struct RetryPolicy {
    /// Total attempts, the first included (1 = no retries).
    pub max_attempts: u32,
    /// Wait before the first retry; doubled each time.
    pub initial_backoff: Duration,
    /// Cap on any one wait, including one asked for by `Retry-After`.
    pub max_backoff: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        Self { max_attempts: 4, initial_backoff: Duration::from_millis(500), max_backoff: Duration::from_secs(20) }
    }
}

impl RetryPolicy {
    /// Wait before retry number `retry` (0-based), honouring the server's `Retry-After`.
    pub fn backoff(&self, retry: u32, retry_after: Option<Duration>) -> Duration {
        let exp = self.initial_backoff.saturating_mul(2u32.saturating_pow(retry.min(20)));
        retry_after.map_or(exp, |ra| ra.max(exp)).min(self.max_backoff)
    }
}

/// How a request's [`crate::ReplyGrammar`] is enforced by the server.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Constrain {
    /// Probe once which of `grammar` and `json-schema` the server honours; else `none`.
    #[default]
    Auto,
    /// llama.cpp's `grammar` field (GBNF).
    Grammar,
    /// `response_format` with a strict JSON schema (OpenAI-style structured outputs; llama.cpp
    /// and vLLM accept it too).
    JsonSchema,
    /// Free text; only the strict parser guards the reply.
    None,
}

impl std::str::FromStr for Constrain {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "auto" => Ok(Constrain::Auto),
            "grammar" => Ok(Constrain::Grammar),
            "json-schema" => Ok(Constrain::JsonSchema),
            "none" => Ok(Constrain::None),
            o => Err(format!("`{o}`: expected auto, grammar, json-schema or none")),
        }
    }
}

impl Constrain {
    /// The name `--constrain` takes.
    pub fn name(self) -> &'static str {
        match self {
            Constrain::Auto => "auto",
            Constrain::Grammar => "grammar",
            Constrain::JsonSchema => "json-schema",
            Constrain::None => "none",
        }
    }
}

/// Bytes of an error response read at most (the rest is dropped).
pub const MAX_ERROR_BODY: usize = 64 << 10;
/// Characters of a server's error message kept in an error.
pub const MAX_ERROR_TEXT: usize = 500;
/// Bytes of one streamed line at most.
pub const MAX_SSE_LINE: usize = 1 << 20;
/// Bytes of reply text per requested token at most: a server that ignores `max_tokens` is cut off
/// (a token of SmolLM2's vocabulary is at most a few dozen bytes).
pub const MAX_BYTES_PER_TOKEN: usize = 64;

/// Text as it may be shown or kept: control characters other than newline and tab removed (a
/// server's reply must not move the terminal's cursor or change its colours).
pub fn sanitize(text: &str) -> String {
    text.chars().filter(|c| !c.is_control() || *c == '\n' || *c == '\t').collect()
}

/// `text` cut to `n` characters, with an ellipsis when cut, and sanitized.
fn clip(text: &str, n: usize) -> String {
    let s = sanitize(text);
    if s.chars().count() <= n {
        s
    } else {
        s.chars().take(n).collect::<String>() + "..."
    }
}

/// `url` with any `user:password@` removed, for messages and cache keys.
pub fn redact_url(url: &str) -> String {
    match reqwest::Url::parse(url) {
        Ok(mut u) if !u.username().is_empty() || u.password().is_some() => {
            let _ = u.set_username("");
            let _ = u.set_password(None);
            u.to_string()
        }
        Ok(_) => url.to_string(),
        // Not a URL: still drop anything that looks like credentials before an `@`.
        Err(_) => match url.rsplit_once('@') {
            Some((_, host)) => format!("<credentials removed>@{host}"),
            None => url.to_string(),
        },
    }
}

/// Where the server is and how to talk to it. The CLI fills it from flags or
/// [`HttpConfig::from_env`].
#[derive(Clone, Debug)]
pub struct HttpConfig {
    /// e.g. `http://127.0.0.1:8080` (a trailing `/v1` is accepted).
    pub base_url: String,
    /// Model name sent with each request (llama.cpp ignores it, the others need it).
    pub model: String,
    /// Sent as a bearer token in the `Authorization` header; `None` sends no header.
    pub api_key: Option<ApiKey>,
    /// The environment variable the key was read from (recorded in specs; never the key).
    pub api_key_env: Option<String>,
    /// Time allowed to establish a connection.
    pub connect_timeout: Duration,
    /// Whole request, including the streamed body.
    pub request_timeout: Duration,
    /// When and how often failed requests are retried.
    pub retry: RetryPolicy,
    /// How grammars are sent.
    pub constrain: Constrain,
}

impl HttpConfig {
    /// No API key, 5 s to connect, 120 s per request, the default [`RetryPolicy`] and
    /// [`Constrain::Auto`].
    pub fn new(base_url: impl Into<String>, model: impl Into<String>) -> Self {
        Self {
            base_url: base_url.into(),
            model: model.into(),
            api_key: None,
            api_key_env: None,
            connect_timeout: Duration::from_secs(5),
            request_timeout: Duration::from_secs(120),
            retry: RetryPolicy::default(),
            constrain: Constrain::Auto,
        }
    }

    /// `ROEP_LLM_BASE_URL` (default `http://127.0.0.1:8080`), `ROEP_LLM_MODEL_NAME` (default
    /// `default`) and `OPENAI_API_KEY` (optional).
    pub fn from_env() -> Self {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        let mut c = Self::new(
            var("ROEP_LLM_BASE_URL").unwrap_or_else(|| "http://127.0.0.1:8080".into()),
            var("ROEP_LLM_MODEL_NAME").unwrap_or_else(|| "default".into()),
        );
        c.api_key = var("OPENAI_API_KEY").map(ApiKey::new);
        c.api_key_env = c.api_key.as_ref().map(|_| "OPENAI_API_KEY".to_string());
        c
    }

    fn endpoint(&self, path: &str) -> String {
        let base = self.base_url.trim_end_matches('/');
        let base = base.strip_suffix("/v1").unwrap_or(base);
        format!("{base}/v1/{path}")
    }
}

/// Client of an OpenAI-compatible server. Owns a single-threaded tokio runtime and blocks on
/// it, so callers stay synchronous; do not call it from inside another tokio runtime.
pub struct HttpBackend {
    config: HttpConfig,
    client: reqwest::Client,
    runtime: tokio::runtime::Runtime,
    last_server_time: Option<Duration>,
    last_timing: Option<ServerTiming>,
    /// What `Constrain::Auto` found the server to honour (probed once, on first need).
    probed: Option<Constrain>,
}

impl fmt::Debug for HttpBackend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("HttpBackend").field("config", &self.config).finish_non_exhaustive()
    }
}

enum Attempt {
    Retry { last: String, retry_after: Option<Duration> },
    Fail(LlmError),
}

fn parse_retry_after(resp: &reqwest::Response) -> Option<Duration> {
    let v = resp.headers().get(reqwest::header::RETRY_AFTER)?.to_str().ok()?;
    v.trim().parse::<f64>().ok().filter(|s| s.is_finite() && *s >= 0.0).map(Duration::from_secs_f64)
}

fn error_message(v: &Value) -> Option<String> {
    let e = v.get("error")?;
    Some(match e {
        Value::String(s) => s.clone(),
        other => other.get("message").and_then(Value::as_str).map(str::to_string).unwrap_or_else(|| other.to_string()),
    })
}

/// What one streamed chunk contributed.
#[derive(Debug, Default, PartialEq)]
pub(crate) struct ChunkDelta {
    pub text: String,
    pub finish: Option<String>,
    pub prompt_tokens: Option<usize>,
    pub completion_tokens: Option<usize>,
    /// llama.cpp's `timings`: prompt plus generation time on the server, in ms.
    pub server_ms: Option<f64>,
    /// llama.cpp's `timings` in full, when it sends them.
    pub timing: Option<ServerTiming>,
}

/// What llama.cpp's server reports of one completion's compute.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServerTiming {
    /// Prompt tokens the server read (those its cache did not hold).
    pub prompt_n: usize,
    /// Time reading them, ms.
    pub prompt_ms: f64,
    /// Tokens generated.
    pub predicted_n: usize,
    /// Time generating them, ms.
    pub predicted_ms: f64,
}

/// Parses one `data:` payload of a chat or text completion stream.
pub(crate) fn parse_chunk(data: &str, url: &str) -> Result<ChunkDelta, LlmError> {
    let v: Value = serde_json::from_str(data)
        .map_err(|e| LlmError::BadResponse { url: url.into(), reason: format!("chunk is not JSON ({e}): {data}") })?;
    if let Some(message) = error_message(&v) {
        return Err(LlmError::ServerError { url: url.into(), message });
    }
    let mut d = ChunkDelta::default();
    if let Some(choice) = v.get("choices").and_then(|c| c.get(0)) {
        let text = choice.get("delta").and_then(|d| d.get("content")).or_else(|| choice.get("text")).and_then(Value::as_str);
        d.text = text.unwrap_or_default().to_string();
        d.finish = choice.get("finish_reason").and_then(Value::as_str).map(str::to_string);
    }
    if let Some(u) = v.get("usage").filter(|u| u.is_object()) {
        d.prompt_tokens = u.get("prompt_tokens").and_then(Value::as_u64).map(|n| n as usize);
        d.completion_tokens = u.get("completion_tokens").and_then(Value::as_u64).map(|n| n as usize);
    }
    if let Some(t) = v.get("timings") {
        let ms = |k: &str| t.get(k).and_then(Value::as_f64);
        if let (Some(p), Some(g)) = (ms("prompt_ms"), ms("predicted_ms")) {
            d.server_ms = Some(p + g);
            let n = |k: &str| t.get(k).and_then(Value::as_u64).unwrap_or(0) as usize;
            d.timing = Some(ServerTiming { prompt_n: n("prompt_n"), prompt_ms: p, predicted_n: n("predicted_n"), predicted_ms: g });
        }
    }
    Ok(d)
}

impl HttpBackend {
    /// Builds the client and its runtime; no request is sent until the first call.
    pub fn new(config: HttpConfig) -> Result<Self, LlmError> {
        let url = config.endpoint("");
        let client = reqwest::Client::builder()
            .connect_timeout(config.connect_timeout)
            .timeout(config.request_timeout)
            .build()
            .map_err(|e| LlmError::Http { url: url.clone(), reason: format!("building the client: {e}") })?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| LlmError::Http { url, reason: format!("starting the tokio runtime: {e}") })?;
        Ok(Self { config, client, runtime, last_server_time: None, last_timing: None, probed: None })
    }

    /// The configuration it was made with.
    pub fn config(&self) -> &HttpConfig {
        &self.config
    }

    /// Compute time the server reported for the last completion (llama.cpp's `timings`;
    /// `None` for servers that do not report it). Wall time minus this is the HTTP overhead.
    pub fn last_server_time(&self) -> Option<Duration> {
        self.last_server_time
    }

    /// The server's own timings of the last completion (llama.cpp only).
    pub fn last_timing(&self) -> Option<ServerTiming> {
        self.last_timing
    }

    fn map_reqwest(&self, e: reqwest::Error, url: &str) -> LlmError {
        // reqwest's messages name the URL, credentials and all: drop it, name the redacted one.
        let url = redact_url(url);
        if e.is_timeout() {
            LlmError::Timeout { url, secs: self.config.request_timeout.as_secs_f64() }
        } else {
            LlmError::Http { url, reason: e.without_url().to_string() }
        }
    }

    /// POSTs `body`, retrying per the policy until a 2xx response's headers arrive.
    async fn post(&self, url: &str, body: &Value) -> Result<reqwest::Response, LlmError> {
        let policy = &self.config.retry;
        let attempts = policy.max_attempts.max(1);
        let mut last = String::new();
        for attempt in 0..attempts {
            let mut rb = self.client.post(url).json(body);
            if let Some(key) = &self.config.api_key {
                rb = rb.bearer_auth(key.expose_secret());
            }
            let outcome = match rb.send().await {
                Ok(resp) if resp.status().is_success() => return Ok(resp),
                Ok(mut resp) => {
                    let status = resp.status();
                    let retry_after = parse_retry_after(&resp);
                    // At most MAX_ERROR_BODY of it: an error page can be any size.
                    let mut body = Vec::new();
                    while let Ok(Some(chunk)) = resp.chunk().await {
                        body.extend_from_slice(&chunk[..chunk.len().min(MAX_ERROR_BODY - body.len())]);
                        if body.len() >= MAX_ERROR_BODY {
                            break;
                        }
                    }
                    let text = String::from_utf8_lossy(&body);
                    let message = clip(
                        &serde_json::from_str::<Value>(&text).ok().and_then(|v| error_message(&v)).unwrap_or_else(|| text.into_owned()),
                        MAX_ERROR_TEXT,
                    );
                    if status.as_u16() == 429 || status.is_server_error() {
                        Attempt::Retry { last: format!("HTTP {status}: {message}"), retry_after }
                    } else {
                        Attempt::Fail(LlmError::Status { url: redact_url(url), status: status.as_u16(), body: message })
                    }
                }
                // Refused, or closed before any reply (a kept-alive connection the server
                // dropped as the request went out): no answer was started, so sending again is safe.
                Err(e) if e.is_connect() || (e.is_request() && !e.is_timeout()) => {
                    Attempt::Retry { last: e.without_url().to_string(), retry_after: None }
                }
                Err(e) => Attempt::Fail(self.map_reqwest(e, url)),
            };
            match outcome {
                Attempt::Fail(e) => return Err(e),
                Attempt::Retry { last: l, retry_after } => {
                    last = l;
                    if attempt + 1 < attempts {
                        let wait = policy.backoff(attempt, retry_after);
                        tracing::warn!(url = %redact_url(url), attempt = attempt + 1, error = %last, wait_ms = wait.as_millis() as u64, "LLM request failed; retrying");
                        tokio::time::sleep(wait).await;
                    }
                }
            }
        }
        Err(LlmError::RetriesExhausted { url: redact_url(url), attempts, last })
    }

    /// How grammars go to this server: the configured mode, or what a probe found for `auto`.
    pub fn constrain_mode(&self) -> Constrain {
        match self.config.constrain {
            Constrain::Auto => self.probed.unwrap_or(Constrain::Auto),
            m => m,
        }
    }

    /// Tries `grammar` then `json-schema` on a tiny request whose reply only a working
    /// constraint can make valid; the first the server honours wins, else `none`.
    fn probe(&mut self) -> Constrain {
        let g = crate::ReplyGrammar { max_reasoning: 3, marker: "\nAnswer: ".into(), choices: vec!["zebra-7".into()] };
        let prompt = Prompt::Chat(vec![crate::Message::user("Write one word.")]);
        for mode in [Constrain::Grammar, Constrain::JsonSchema] {
            let req = CompletionRequest::new(prompt.clone()).max_tokens(24).grammar(g.clone());
            let this = &*self;
            let ok = this.runtime.block_on(this.stream_completion(&req, mode, &mut |_| {})).ok().is_some_and(|(c, _)| c.parsed.is_some());
            tracing::info!(server = %redact_url(&self.config.base_url), mode = mode.name(), honoured = ok, "probing structured output");
            if ok {
                return mode;
            }
        }
        Constrain::None
    }

    async fn stream_completion(
        &self,
        req: &CompletionRequest,
        mode: Constrain,
        on_token: &mut dyn FnMut(&str),
    ) -> Result<(Completion, Option<ServerTiming>), LlmError> {
        let start = Instant::now();
        let mut body = json!({
            "model": self.config.model,
            "max_tokens": req.max_tokens,
            "temperature": req.temperature,
            "seed": req.seed,
            "stream": true,
            "stream_options": { "include_usage": true },
        });
        let grammar = req.grammar.as_ref();
        let stops: Vec<&String> = req.stop.iter().filter(|s| !s.is_empty()).collect();
        if grammar.is_none() && !stops.is_empty() && stops.len() <= 4 {
            body["stop"] = json!(stops);
        }
        if let Some(g) = grammar {
            // The grammar bounds the reasoning in bytes and a token is at least one: room for
            // all of it, the answer line and (for JSON) the braces.
            body["max_tokens"] = json!(g.max_reasoning + 64);
            match mode {
                Constrain::Grammar => body["grammar"] = json!(g.gbnf()),
                Constrain::JsonSchema => {
                    body["response_format"] =
                        json!({ "type": "json_schema", "json_schema": { "name": "roep_reply", "strict": true, "schema": g.json_schema() } })
                }
                Constrain::Auto | Constrain::None => {}
            }
        }
        let url = match &req.prompt {
            Prompt::Chat(messages) => {
                body["messages"] = json!(messages);
                self.config.endpoint("chat/completions")
            }
            Prompt::Raw(text) => {
                body["prompt"] = json!(text);
                self.config.endpoint("completions")
            }
        };
        let mut resp = self.post(&url, &body).await?;
        let shown = redact_url(&url);
        let mut parser = SseParser::with_limit(MAX_SSE_LINE);
        let mut stopper = StopMatcher::new(if grammar.is_some() { &[] } else { &req.stop });
        let mut text = String::new();
        let (mut chunks, mut prompt_tokens, mut completion_tokens) = (0usize, None, None);
        let mut finish = None;
        let mut timing = None;
        let mut done = false;
        // The client enforces the token budget too: a server that ignores it is cut off.
        let budget = body["max_tokens"].as_u64().unwrap_or(req.max_tokens as u64) as usize;
        let mut cut_off = false;
        while !done {
            let bytes = match resp.chunk().await.map_err(|e| self.map_reqwest(e, &url))? {
                Some(b) => b,
                None => break,
            };
            let events = parser.push(&bytes).map_err(|e| LlmError::BadResponse { url: shown.clone(), reason: e.to_string() })?;
            for ev in events {
                if ev.event.as_deref() == Some("error") {
                    let message = serde_json::from_str::<Value>(&ev.data)
                        .ok()
                        .and_then(|v| v.get("message").and_then(Value::as_str).map(str::to_string).or_else(|| error_message(&v)))
                        .unwrap_or(ev.data);
                    return Err(LlmError::ServerError { url: shown, message: clip(&message, MAX_ERROR_TEXT) });
                }
                if ev.data.trim() == "[DONE]" {
                    done = true;
                    break;
                }
                let d = parse_chunk(&ev.data, &shown)?;
                if !d.text.is_empty() {
                    chunks += 1;
                    if !stopper.stopped() {
                        let piece = stopper.push(&sanitize(&d.text));
                        if !piece.is_empty() {
                            on_token(&piece);
                            text.push_str(&piece);
                        }
                    }
                    if chunks > budget + 8 || text.len() > (budget + 8) * MAX_BYTES_PER_TOKEN {
                        tracing::warn!(url = %shown, chunks, bytes = text.len(), budget, "the server streamed past max_tokens; cut off");
                        cut_off = true;
                        done = true;
                        break;
                    }
                }
                finish = d.finish.or(finish);
                prompt_tokens = d.prompt_tokens.or(prompt_tokens);
                completion_tokens = d.completion_tokens.or(completion_tokens);
                timing = d.timing.or(timing);
            }
        }
        if !done && finish.is_none() {
            return Err(LlmError::BadResponse { url: shown, reason: "stream ended without [DONE] or a finish reason".into() });
        }
        let finish = if cut_off {
            FinishReason::Length
        } else if stopper.stopped() {
            FinishReason::Stop
        } else {
            let tail = stopper.finish();
            if !tail.is_empty() {
                on_token(&tail);
                text.push_str(&tail);
            }
            match finish.as_deref() {
                Some("length") => FinishReason::Length,
                _ => FinishReason::Stop,
            }
        };
        // A JSON reply is taken apart by the schema and kept in the grammar's text form, so the
        // conversation reads the same whichever way the server enforced it.
        let parsed = grammar.and_then(|g| match mode {
            Constrain::JsonSchema => g.parse_json(&text),
            _ => g.parse(text.trim_end()),
        });
        if let (Some(g), Some(p), Constrain::JsonSchema) = (grammar, &parsed, mode) {
            text = g.render(p);
        }
        let completion = Completion {
            text,
            prompt_tokens: prompt_tokens.unwrap_or(0),
            completion_tokens: completion_tokens.unwrap_or(chunks),
            finish,
            elapsed: start.elapsed(),
            cached: false,
            parsed,
        };
        Ok((completion, timing))
    }

    async fn score(&self, prompt: &str, choice: &str) -> Result<f64, LlmError> {
        let url = self.config.endpoint("completions");
        let full = format!("{prompt}{choice}");
        let body = json!({
            "model": self.config.model,
            "prompt": full,
            "max_tokens": 1,
            "temperature": 0.0,
            "echo": true,
            "logprobs": 1,
        });
        let resp = self.post(&url, &body).await?;
        let v: Value = resp.json().await.map_err(|e| self.map_reqwest(e, &url))?;
        let unsupported = || {
            LlmError::Unsupported(format!(
                "score_choices over HTTP: the server at {url} returns no prompt log-probabilities for \
                 `echo` + `logprobs` (llama.cpp and Ollama do not; vLLM and OpenAI's legacy completions do)"
            ))
        };
        let lp = v.get("choices").and_then(|c| c.get(0)).and_then(|c| c.get("logprobs")).ok_or_else(unsupported)?;
        let (Some(tok_lp), Some(offsets)) =
            (lp.get("token_logprobs").and_then(Value::as_array), lp.get("text_offset").and_then(Value::as_array))
        else {
            return Err(unsupported());
        };
        // Tokens that start inside the choice; the one generated token starts at or after its end.
        let (from, to) = (prompt.len() as u64, full.len() as u64);
        let mut sum = 0.0;
        let mut n = 0;
        for (lp, off) in tok_lp.iter().zip(offsets) {
            let Some(off) = off.as_u64() else { return Err(unsupported()) };
            if off >= from && off < to {
                sum += lp.as_f64().ok_or_else(unsupported)?;
                n += 1;
            }
        }
        if n == 0 {
            return Err(unsupported());
        }
        Ok(sum)
    }
}

impl LlmBackend for HttpBackend {
    fn id(&self) -> BackendId {
        BackendId { kind: "http".into(), model: self.config.model.clone(), digest: Some(redact_url(&self.config.base_url)) }
    }
    fn spec(&self) -> crate::BackendSpec {
        crate::BackendSpec::Http {
            base_url: redact_url(&self.config.base_url),
            model: self.config.model.clone(),
            api_key_env: self.config.api_key_env.clone(),
            constrain: self.config.constrain,
            timeout_ms: self.config.request_timeout.as_millis() as u64,
        }
    }

    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, LlmError> {
        if req.grammar.is_some() && self.config.constrain == Constrain::Auto && self.probed.is_none() {
            self.probed = Some(self.probe());
        }
        let mode = if req.grammar.is_some() { self.constrain_mode() } else { Constrain::None };
        let this = &*self;
        let (completion, timing) = this.runtime.block_on(this.stream_completion(req, mode, on_token))?;
        self.last_timing = timing;
        self.last_server_time = timing
            .map(|t| t.prompt_ms + t.predicted_ms)
            .filter(|ms| ms.is_finite() && *ms >= 0.0)
            .map(|ms| Duration::from_secs_f64(ms / 1e3));
        Ok(completion)
    }

    /// Raw prompts only: scoring a chat prompt needs the server's chat template applied to a
    /// completions request, which the OpenAI API has no way to ask for.
    fn score_choices(&mut self, prompt: &Prompt, choices: &[String]) -> Result<Vec<f64>, LlmError> {
        let Prompt::Raw(text) = prompt else {
            return Err(LlmError::Unsupported(
                "score_choices over HTTP with a chat prompt (use a raw prompt or the embedded backend)".into(),
            ));
        };
        let this = &*self;
        this.runtime.block_on(async {
            let mut out = Vec::with_capacity(choices.len());
            for c in choices {
                out.push(this.score(text, c).await?);
            }
            Ok(out)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn api_key_never_shows_in_debug_output() {
        let mut c = HttpConfig::new("http://127.0.0.1:1", "m");
        c.api_key = Some(ApiKey::new("sk-very-secret-123"));
        let shown = format!("{c:?} {:?}", HttpBackend::new(c.clone()).unwrap());
        assert!(!shown.contains("sk-very-secret-123"), "{shown}");
        assert!(shown.contains("<redacted>"), "{shown}");
        assert_eq!(c.api_key.as_ref().unwrap().expose_secret(), "sk-very-secret-123");
    }

    #[test]
    fn endpoints_accept_base_urls_with_or_without_v1() {
        for base in ["http://h:1", "http://h:1/", "http://h:1/v1", "http://h:1/v1/"] {
            assert_eq!(HttpConfig::new(base, "m").endpoint("completions"), "http://h:1/v1/completions");
        }
    }

    #[test]
    fn backoff_doubles_honours_retry_after_and_is_capped() {
        let p = RetryPolicy { max_attempts: 5, initial_backoff: Duration::from_millis(100), max_backoff: Duration::from_secs(1) };
        assert_eq!(p.backoff(0, None), Duration::from_millis(100));
        assert_eq!(p.backoff(2, None), Duration::from_millis(400));
        assert_eq!(p.backoff(0, Some(Duration::from_millis(700))), Duration::from_millis(700));
        assert_eq!(p.backoff(10, None), Duration::from_secs(1));
        assert_eq!(p.backoff(0, Some(Duration::from_secs(3600))), Duration::from_secs(1));
    }

    #[test]
    fn chat_text_and_usage_chunks_parse() {
        let d = parse_chunk(r#"{"choices":[{"index":0,"delta":{"content":"Hi"},"finish_reason":null}]}"#, "u").unwrap();
        assert_eq!(d.text, "Hi");
        assert_eq!(d.finish, None);
        let d = parse_chunk(r#"{"choices":[{"text":" there","finish_reason":"length"}]}"#, "u").unwrap();
        assert_eq!((d.text.as_str(), d.finish.as_deref()), (" there", Some("length")));
        let d = parse_chunk(r#"{"choices":[],"usage":{"prompt_tokens":7,"completion_tokens":3}}"#, "u").unwrap();
        assert_eq!((d.prompt_tokens, d.completion_tokens), (Some(7), Some(3)));
    }

    #[test]
    fn error_payloads_become_server_errors() {
        let e = parse_chunk(r#"{"error":{"message":"model overloaded","type":"server_error"}}"#, "u").unwrap_err();
        assert!(matches!(&e, LlmError::ServerError { message, .. } if message == "model overloaded"), "{e}");
        assert!(matches!(parse_chunk("not json", "u"), Err(LlmError::BadResponse { .. })));
    }
}
