//! The HTTP backend against a scripted fake server on 127.0.0.1: retries and backoff,
//! recorded SSE streams split into small chunks, error payloads, timeouts.

use roep_llm::{ApiKey, CompletionRequest, FinishReason, HttpBackend, HttpConfig, LlmBackend, LlmError, Message, Prompt, RetryPolicy};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const CHAT_STREAM: &[u8] = include_bytes!("fixtures/llamacpp_chat_stream.sse");
const COMPLETION_STREAM: &[u8] = include_bytes!("fixtures/llamacpp_completion_stream.sse");

#[derive(Clone)]
enum Reply {
    Status {
        code: u16,
        retry_after: Option<&'static str>,
        body: &'static str,
    },
    /// 200 with an event stream written in `chunk`-byte pieces, `gap` apart.
    Stream {
        body: Vec<u8>,
        chunk: usize,
        gap: Duration,
    },
    /// Accept, read the request, never answer.
    Hang,
    /// Accept, read the request, close the connection without a word: what a client sees when
    /// a server drops a kept-alive connection just as a request goes out on it.
    Drop,
}

struct Fake {
    base_url: String,
    /// Raw request texts, in order.
    requests: Arc<Mutex<Vec<String>>>,
}

fn read_request(s: &mut TcpStream) -> String {
    let mut buf = Vec::new();
    let mut byte = [0u8; 4096];
    loop {
        let n = s.read(&mut byte).unwrap_or(0);
        if n == 0 {
            break;
        }
        buf.extend_from_slice(&byte[..n]);
        let text = String::from_utf8_lossy(&buf).to_string();
        if let Some(end) = text.find("\r\n\r\n") {
            let len = text[..end]
                .lines()
                .find_map(|l| l.to_ascii_lowercase().strip_prefix("content-length:").map(|v| v.trim().parse::<usize>().unwrap_or(0)))
                .unwrap_or(0);
            if buf.len() >= end + 4 + len {
                break;
            }
        }
    }
    String::from_utf8_lossy(&buf).into_owned()
}

/// Serves `replies` in order, one per connection; the last one repeats.
fn fake(replies: Vec<Reply>) -> Fake {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let base_url = format!("http://{}", listener.local_addr().unwrap());
    let requests = Arc::new(Mutex::new(Vec::new()));
    let log = requests.clone();
    std::thread::spawn(move || {
        for (i, conn) in listener.incoming().enumerate() {
            let Ok(mut s) = conn else { continue };
            let reply = replies[i.min(replies.len() - 1)].clone();
            let log = log.clone();
            std::thread::spawn(move || {
                log.lock().unwrap().push(read_request(&mut s));
                match reply {
                    Reply::Status { code, retry_after, body } => {
                        let ra = retry_after.map(|r| format!("Retry-After: {r}\r\n")).unwrap_or_default();
                        let _ = write!(
                            s,
                            "HTTP/1.1 {code} X\r\nContent-Type: application/json\r\n{ra}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
                            body.len()
                        );
                    }
                    Reply::Stream { body, chunk, gap } => {
                        let _ = write!(s, "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nConnection: close\r\n\r\n");
                        for piece in body.chunks(chunk) {
                            if s.write_all(piece).and_then(|_| s.flush()).is_err() {
                                return;
                            }
                            std::thread::sleep(gap);
                        }
                    }
                    Reply::Hang => std::thread::sleep(Duration::from_secs(5)),
                    Reply::Drop => {}
                }
            });
        }
    });
    Fake { base_url, requests }
}

fn backend(base: &str) -> HttpBackend {
    let mut c = HttpConfig::new(base, "smollm2");
    c.retry = RetryPolicy { max_attempts: 3, initial_backoff: Duration::from_millis(20), max_backoff: Duration::from_secs(2) };
    c.request_timeout = Duration::from_secs(5);
    HttpBackend::new(c).unwrap()
}

fn chat() -> CompletionRequest {
    CompletionRequest::new(Prompt::Chat(vec![Message::user("Say hi in three words.")])).max_tokens(8)
}

fn stream(body: &[u8], chunk: usize) -> Reply {
    Reply::Stream { body: body.to_vec(), chunk, gap: Duration::from_millis(1) }
}

/// A connection closed before any reply is retried like a refused one: the request never
/// reached an answer, so sending it again is safe (seen once against llama.cpp's server, whose
/// kept-alive connection closed under a second request).
#[test]
fn a_connection_dropped_before_the_reply_is_retried() {
    let f = fake(vec![Reply::Drop, stream(CHAT_STREAM, 64)]);
    let out = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap();
    assert_eq!(out.text, "Awesome! I'm glad you");
    assert_eq!(f.requests.lock().unwrap().len(), 2, "the first attempt reached the server and was sent again");
    // Dropped every time: the retries run out and the error says what happened.
    let f = fake(vec![Reply::Drop]);
    let err = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap_err();
    assert!(matches!(&err, LlmError::RetriesExhausted { attempts: 3, .. }), "{err}");
    assert_eq!(f.requests.lock().unwrap().len(), 3);
}

#[test]
fn recorded_chat_stream_split_into_7_byte_chunks_parses() {
    let f = fake(vec![stream(CHAT_STREAM, 7)]);
    let mut pieces = Vec::new();
    let mut b = backend(&f.base_url);
    let out = b.complete(&chat(), &mut |t| pieces.push(t.to_string())).unwrap();
    assert_eq!(out.text, "Awesome! I'm glad you");
    // The recorded `timings`: prompt_ms 1835.117 + predicted_ms 3955.742.
    let server = b.last_server_time().expect("llama.cpp timings");
    assert!((server.as_secs_f64() - 5.790859).abs() < 1e-6, "{server:?}");
    assert_eq!(pieces.concat(), out.text);
    assert_eq!(pieces.len(), 8);
    assert_eq!((out.prompt_tokens, out.completion_tokens), (36, 8), "usage from the final chunk");
    assert_eq!(out.finish, FinishReason::Length);
    let req = f.requests.lock().unwrap()[0].clone();
    assert!(req.starts_with("POST /v1/chat/completions "), "{req}");
    assert!(req.contains("\"stream\":true") && req.contains("\"max_tokens\":8"), "{req}");
}

#[test]
fn raw_prompts_use_the_completions_endpoint() {
    let f = fake(vec![stream(COMPLETION_STREAM, 13)]);
    let req = CompletionRequest::new(Prompt::Raw("The table has a".into())).max_tokens(6);
    let out = backend(&f.base_url).complete(&req, &mut |_| {}).unwrap();
    assert_eq!(out.text, " total of 100");
    assert_eq!(out.completion_tokens, 6);
    let sent = f.requests.lock().unwrap()[0].clone();
    assert!(sent.starts_with("POST /v1/completions "), "{sent}");
    assert!(sent.contains("\"prompt\":\"The table has a\""), "{sent}");
}

#[test]
fn client_side_stop_cuts_a_stream_the_server_did_not_stop() {
    let f = fake(vec![stream(CHAT_STREAM, 5)]);
    let out = backend(&f.base_url).complete(&chat().stop([" I'm"]), &mut |_| {}).unwrap();
    assert_eq!(out.text, "Awesome!");
    assert_eq!(out.finish, FinishReason::Stop);
}

#[test]
fn retries_a_429_then_succeeds_and_honours_retry_after() {
    let f = fake(vec![
        Reply::Status { code: 429, retry_after: Some("1"), body: r#"{"error":{"message":"slow down"}}"# },
        stream(CHAT_STREAM, 64),
    ]);
    let t = Instant::now();
    let out = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap();
    assert_eq!(out.text, "Awesome! I'm glad you");
    assert_eq!(f.requests.lock().unwrap().len(), 2);
    assert!(t.elapsed() >= Duration::from_secs(1), "waited as Retry-After asked: {:?}", t.elapsed());
}

#[test]
fn gives_up_after_max_attempts_on_5xx_with_exponential_waits() {
    let f = fake(vec![Reply::Status { code: 503, retry_after: None, body: "overloaded" }]);
    let t = Instant::now();
    let err = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap_err();
    assert!(matches!(&err, LlmError::RetriesExhausted { attempts: 3, last, .. } if last.contains("overloaded")), "{err}");
    assert_eq!(f.requests.lock().unwrap().len(), 3);
    // 20 ms + 40 ms of backoff, and no more than a second in all.
    assert!(t.elapsed() >= Duration::from_millis(60) && t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
}

#[test]
fn client_errors_are_not_retried() {
    let f = fake(vec![Reply::Status { code: 400, retry_after: None, body: r#"{"error":{"code":400,"message":"bad temperature"}}"# }]);
    let err = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap_err();
    assert!(matches!(&err, LlmError::Status { status: 400, body, .. } if body == "bad temperature"), "{err}");
    assert_eq!(f.requests.lock().unwrap().len(), 1);
}

#[test]
fn error_payloads_in_the_stream_become_errors() {
    // llama.cpp writes an `error:` field; OpenAI and vLLM a data payload with `error`.
    let llama =
        b"data: {\"choices\":[{\"delta\":{\"content\":\"A\"}}]}\n\nerror: {\"code\":500,\"message\":\"context shift failed\"}\n\n".to_vec();
    let openai = b"data: {\"error\":{\"message\":\"The server had an error\",\"type\":\"server_error\"}}\n\n".to_vec();
    for (body, want) in [(llama, "context shift failed"), (openai, "The server had an error")] {
        let f = fake(vec![stream(&body, 3)]);
        let err = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap_err();
        assert!(matches!(&err, LlmError::ServerError { message, .. } if message == want), "{err}");
    }
}

#[test]
fn a_stream_cut_short_is_an_error() {
    let cut = CHAT_STREAM[..CHAT_STREAM.len() / 2].to_vec();
    let f = fake(vec![stream(&cut, 50)]);
    let err = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, LlmError::BadResponse { .. }), "{err}");
}

#[test]
fn a_silent_server_times_out_within_the_request_timeout() {
    let f = fake(vec![Reply::Hang]);
    let mut c = HttpConfig::new(&f.base_url, "m");
    c.request_timeout = Duration::from_millis(300);
    let t = Instant::now();
    let err = HttpBackend::new(c).unwrap().complete(&chat(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, LlmError::Timeout { .. }), "{err}");
    assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
}

#[test]
fn refused_connections_are_retried_then_reported() {
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let err = backend(&format!("http://127.0.0.1:{port}")).complete(&chat(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, LlmError::RetriesExhausted { attempts: 3, .. }), "{err}");
    assert!(err.to_string().contains(&format!("127.0.0.1:{port}")), "{err}");
}

#[test]
fn the_api_key_is_sent_as_a_bearer_token_but_never_shown() {
    let f = fake(vec![Reply::Status { code: 401, retry_after: None, body: r#"{"error":{"message":"invalid key"}}"# }]);
    let mut c = HttpConfig::new(&f.base_url, "m");
    c.api_key = Some(ApiKey::new("sk-test-5ecret"));
    let mut b = HttpBackend::new(c).unwrap();
    let err = b.complete(&chat(), &mut |_| {}).unwrap_err();
    assert!(f.requests.lock().unwrap()[0].contains("authorization: Bearer sk-test-5ecret"));
    for shown in [err.to_string(), format!("{err:?}"), format!("{b:?}")] {
        assert!(!shown.contains("5ecret"), "{shown}");
    }
}

#[test]
fn score_choices_reports_unsupported_without_prompt_logprobs() {
    // llama.cpp's answer to echo + logprobs: log-probabilities of generated tokens only.
    let body = r#"{"choices":[{"text":"The capital of France is Paris","logprobs":{"content":[{"id":7042,"token":" Paris","logprob":-0.26}]},"finish_reason":"length"}]}"#;
    let f = fake(vec![Reply::Status { code: 200, retry_after: None, body }]);
    let mut b = backend(&f.base_url);
    let p = Prompt::Raw("The capital of France is".into());
    let err = b.score_choices(&p, &[" Paris".into()]).unwrap_err();
    assert!(matches!(err, LlmError::Unsupported(_)), "{err}");
    let chat = Prompt::Chat(vec![Message::user("hi")]);
    assert!(matches!(b.score_choices(&chat, &["x".into()]), Err(LlmError::Unsupported(_))));
}

#[test]
fn score_choices_sums_prompt_logprobs_in_the_legacy_format() {
    // vLLM / OpenAI legacy completions with echo: one entry per token, offsets into the text.
    let body = r#"{"choices":[{"text":"The sky is blue.","logprobs":{"tokens":["The"," sky"," is"," blue","."],"token_logprobs":[null,-5.0,-1.0,-0.5,-0.25],"text_offset":[0,3,7,10,15]}}]}"#;
    let f = fake(vec![Reply::Status { code: 200, retry_after: None, body }]);
    let s = backend(&f.base_url).score_choices(&Prompt::Raw("The sky is".into()), &[" blue".into()]).unwrap();
    assert_eq!(s, vec![-0.5], "only the choice's token counts, not the generated one");
    let sent = f.requests.lock().unwrap()[0].clone();
    assert!(sent.contains("\"echo\":true") && sent.contains("\"logprobs\":1"), "{sent}");
}

/// One chat-completion SSE chunk carrying `text`.
fn chunk(text: &str) -> String {
    format!("data: {}\n\n", serde_json::json!({"choices": [{"index": 0, "delta": {"content": text}, "finish_reason": null}]}))
}

#[test]
fn one_endless_sse_line_is_refused_at_the_cap_not_buffered() {
    // 3 MiB without a newline: the parser gives up at MAX_SSE_LINE (1 MiB).
    let body = [b"data: ".to_vec(), vec![b'x'; 3 << 20]].concat();
    let f = fake(vec![Reply::Stream { body, chunk: 64 << 10, gap: Duration::ZERO }]);
    let err = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap_err().to_string();
    assert!(err.len() < 2000, "the error is short: {} bytes", err.len());
    assert!(err.contains("1048576") || err.to_lowercase().contains("long"), "{err}");
}

#[test]
fn a_server_that_ignores_max_tokens_is_cut_off_by_the_client() {
    // 20,000 chunks for a request of 8 tokens.
    let body: String = (0..20_000).map(|i| chunk(&format!("w{i} "))).collect();
    let f = fake(vec![Reply::Stream { body: body.into_bytes(), chunk: 4096, gap: Duration::ZERO }]);
    let mut streamed = 0;
    let out = backend(&f.base_url).complete(&chat(), &mut |t| streamed += t.len()).unwrap();
    assert_eq!(out.finish, FinishReason::Length, "{}", out.text);
    // The client allows 8 chunks of slack at 64 bytes per token (MAX_BYTES_PER_TOKEN).
    assert!(out.text.len() <= (8 + 8) * 64, "{} bytes kept", out.text.len());
    assert_eq!(streamed, out.text.len());
}

#[test]
fn escape_sequences_in_a_reply_never_reach_the_caller() {
    let body = [chunk("safe \u{1b}[2J\u{1b}]0;owned\u{7} text"), "data: [DONE]\n\n".to_string()].concat();
    let f = fake(vec![Reply::Stream { body: body.into_bytes(), chunk: 3, gap: Duration::ZERO }]);
    let mut shown = String::new();
    let out = backend(&f.base_url).complete(&chat(), &mut |t| shown.push_str(t)).unwrap();
    assert!(!out.text.chars().any(|c| c.is_control() && c != '\n' && c != '\t'), "{:?}", out.text);
    assert_eq!(shown, out.text);
    assert!(out.text.starts_with("safe ") && out.text.ends_with(" text"), "{:?}", out.text);
}

#[test]
fn a_huge_error_body_is_read_and_shown_only_in_part_and_credentials_never() {
    let body: &'static str = Box::leak(format!("{{\"error\":{{\"message\":\"{}\"}}}}", "e".repeat(5 << 20)).into_boxed_str());
    let f = fake(vec![Reply::Status { code: 500, retry_after: None, body }]);
    let url = f.base_url.replace("http://", "http://roep:SECRET-PASSWORD@");
    let err = backend(&url).complete(&chat(), &mut |_| {}).unwrap_err().to_string();
    assert!(err.len() < 4000, "{} bytes of error text", err.len());
    assert!(!err.contains("SECRET-PASSWORD"), "{err}");
    assert_eq!(f.requests.lock().unwrap().len(), 3, "500s are retried up to the cap");
}

#[test]
fn a_slow_server_within_the_timeout_still_answers() {
    let f = fake(vec![Reply::Stream { body: CHAT_STREAM.to_vec(), chunk: 40, gap: Duration::from_millis(30) }]);
    let start = Instant::now();
    let out = backend(&f.base_url).complete(&chat(), &mut |_| {}).unwrap();
    assert_eq!(out.text, "Awesome! I'm glad you");
    assert!(start.elapsed() < Duration::from_secs(5));
}
