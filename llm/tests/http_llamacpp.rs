//! The HTTP backend against a real llama.cpp server (xllamacpp's prebuilt build of
//! `llama-server`) on loopback, serving the same GGUF as the embedded backend. One server for
//! the whole file, started by the first test and killed when the process exits.
//! Fails, never skips, when the server cannot be installed or started.

mod common;

use roep_llm::{CompletionRequest, Constrain, FinishReason, HttpBackend, HttpConfig, LlmBackend, LlmError, Message, Prompt, ReplyGrammar};
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

fn server_url() -> String {
    static SERVER: OnceLock<Mutex<Option<common::LlamaServer>>> = OnceLock::new();
    let cell = SERVER.get_or_init(|| Mutex::new(Some(common::LlamaServer::start())));
    let guard = cell.lock().unwrap_or_else(|p| p.into_inner());
    guard.as_ref().map(|s| s.base_url.clone()).expect("server started")
}

fn http() -> HttpBackend {
    let mut c = HttpConfig::new(server_url(), "SmolLM2-135M-Instruct");
    // One server slot serves every test of this file in turn, and loaded CI machines are slow:
    // a request may wait behind several others. Still bounded.
    c.request_timeout = Duration::from_secs(180);
    HttpBackend::new(c).unwrap()
}

fn sky() -> CompletionRequest {
    CompletionRequest::new(Prompt::Chat(vec![Message::user("Is the sky blue? Answer yes or no.")])).max_tokens(6)
}

#[test]
fn chat_completion_streams_and_matches_the_embedded_backend() {
    let mut pieces = Vec::new();
    let out = http().complete(&sky(), &mut |t| pieces.push(t.to_string())).unwrap();
    assert_eq!(pieces.concat(), out.text);
    assert_eq!(out.finish, FinishReason::Stop);
    // Same GGUF, same template, greedy: the same answer and the same prompt token count,
    // which cross-checks our tokenizer and template rendering against llama.cpp's.
    let mut emb = common::embedded();
    let local = emb.complete(&sky(), &mut |_| {}).unwrap();
    assert_eq!(out.text, local.text);
    assert_eq!(out.prompt_tokens, local.prompt_tokens);
    assert_eq!(out.completion_tokens, local.completion_tokens + 1, "llama.cpp counts the <|im_end|> token");
}

#[test]
fn raw_completion_and_stop_sequences() {
    let mut b = http();
    let req = CompletionRequest::new(Prompt::Raw("1, 2, 3, 4,".into())).max_tokens(8);
    let out = b.complete(&req, &mut |_| {}).unwrap();
    assert!(out.text.starts_with(" 5, 6"), "{:?}", out.text);
    assert_eq!(out.finish, FinishReason::Length);
    assert_eq!(out.prompt_tokens, common::embedded().tokenizer().encode("1, 2, 3, 4,").unwrap().len());
    let stopped = b.complete(&req.clone().stop(["6"]), &mut |_| {}).unwrap();
    assert_eq!(stopped.text, " 5, ");
    assert_eq!(stopped.finish, FinishReason::Stop);
}

#[test]
fn greedy_http_is_deterministic() {
    let mut b = http();
    let req = CompletionRequest::new(Prompt::Chat(vec![Message::user("Name a fruit.")])).max_tokens(10);
    let a = b.complete(&req, &mut |_| {}).unwrap();
    let c = b.complete(&req, &mut |_| {}).unwrap();
    assert_eq!(a.text, c.text);
}

#[test]
fn llama_cpp_cannot_score_and_says_so() {
    let err = http().score_choices(&Prompt::Raw("The capital of France is".into()), &[" Paris".into()]).unwrap_err();
    assert!(matches!(err, LlmError::Unsupported(_)), "{err}");
}

#[test]
fn server_side_errors_surface_as_errors() {
    // A prompt longer than the server's 2048-token context.
    let long = CompletionRequest::new(Prompt::Raw("word ".repeat(2500))).max_tokens(4);
    let err = http().complete(&long, &mut |_| {}).unwrap_err();
    assert!(matches!(err, LlmError::Status { status: 400, .. } | LlmError::ServerError { .. }), "{err}");
}

fn actions() -> ReplyGrammar {
    ReplyGrammar {
        max_reasoning: 120,
        marker: "\nAction: ".into(),
        choices: ["rotate_left", "rotate_right", "stop_and_predict => Answer: yes", "stop_and_predict => Answer: no"]
            .map(String::from)
            .to_vec(),
    }
}

#[test]
fn the_server_keeps_replies_to_the_grammar_in_both_request_styles() {
    let q = Prompt::Chat(vec![Message::user("Is there an eraser on the table? I see a pencil, a mug and a laptop.")]);
    for mode in [Constrain::Grammar, Constrain::JsonSchema] {
        let mut c = HttpConfig::new(server_url(), "SmolLM2-135M-Instruct");
        c.request_timeout = Duration::from_secs(180);
        c.constrain = mode;
        let mut b = HttpBackend::new(c).unwrap();
        for (t, seed) in [(0.0, 0), (0.9, 3), (1.3, 11)] {
            let req = CompletionRequest::new(q.clone()).grammar(actions()).max_tokens(40).temperature(t).seed(seed);
            let out = b.complete(&req, &mut |_| {}).unwrap();
            let parsed = out.parsed.clone().unwrap_or_else(|| panic!("{mode:?} at {t}: {:?}", out.text));
            // JSON replies come back in the grammar's text form; either way the text parses.
            assert_eq!(actions().parse(&out.text), Some(parsed), "{mode:?}: {:?}", out.text);
        }
    }
    // `auto` probes once and settles on what llama.cpp honours first: its GBNF grammar.
    let mut c = HttpConfig::new(server_url(), "SmolLM2-135M-Instruct");
    c.request_timeout = Duration::from_secs(180);
    let mut b = HttpBackend::new(c).unwrap();
    assert_eq!(b.constrain_mode(), Constrain::Auto);
    let out = b.complete(&CompletionRequest::new(q).grammar(actions()).max_tokens(40), &mut |_| {}).unwrap();
    assert!(out.parsed.is_some(), "{:?}", out.text);
    assert_eq!(b.constrain_mode(), Constrain::Grammar);
}
