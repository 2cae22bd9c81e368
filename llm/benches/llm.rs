//! `cargo bench -p roep-llm`: embedded tokens/s, HTTP (local llama.cpp server) versus the
//! embedded call of the same request, and cache hit latency. Medians of N runs; ratios are to
//! the embedded call measured in the same run.

#[path = "../tests/common/mod.rs"]
mod common;

use roep_llm::{Cached, CompletionRequest, HttpBackend, HttpConfig, LlmBackend, Message, Prompt};
use std::time::{Duration, Instant};

const RUNS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn time_calls(b: &mut dyn LlmBackend, req: &CompletionRequest, runs: usize) -> (f64, String) {
    let mut ms = Vec::new();
    let mut text = String::new();
    for _ in 0..runs {
        let t = Instant::now();
        text = b.complete(req, &mut |_| {}).expect("completion").text;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    (median(ms), text)
}

fn main() {
    let question = "You are a robot at a table. Objects seen: a red mug, a laptop, two pens. \
                    Is there a cup on the table? Answer yes or no, then explain briefly.";
    let req = CompletionRequest::new(Prompt::Chat(vec![Message::user(question)])).max_tokens(32);
    let tiny = CompletionRequest::new(Prompt::Raw("Hi".into())).max_tokens(1);

    let mut emb = common::embedded();
    emb.complete(&req, &mut |_| {}).expect("warm-up");
    let (mut p_tps, mut g_tps, mut ms) = (Vec::new(), Vec::new(), Vec::new());
    let mut gen_tokens = 0;
    // Fresh: the kept prompt states are dropped first, so the whole prompt is read each time.
    for _ in 0..RUNS {
        emb.forget_prefixes();
        let t = Instant::now();
        let out = emb.complete(&req, &mut |_| {}).expect("embedded completion");
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        let timing = emb.last_timing();
        p_tps.push(timing.prompt_tps());
        g_tps.push(timing.generation_tps());
        gen_tokens = out.completion_tokens;
    }
    let prompt_tokens = emb.last_timing().prompt_tokens;
    let fresh_ms = median(ms);
    // Kept: the same prompt again starts from the state after it (as llama.cpp's server reuses
    // its slot's cache), so this is the fair baseline for the HTTP rows.
    let (emb_ms, _) = time_calls(&mut emb, &req, RUNS);
    let mut tiny_ms = Vec::new();
    for _ in 0..RUNS {
        emb.forget_prefixes();
        let t = Instant::now();
        emb.complete(&tiny, &mut |_| {}).expect("tiny completion");
        tiny_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let emb_tiny_ms = median(tiny_ms);

    let server = common::LlamaServer::start();
    let mut cfg = HttpConfig::new(server.base_url.clone(), "SmolLM2-135M-Instruct");
    cfg.request_timeout = Duration::from_secs(120);
    let mut http = HttpBackend::new(cfg).expect("http backend");
    http.complete(&req, &mut |_| {}).expect("warm-up over HTTP");
    let (mut http_ms, mut overhead_ms) = (Vec::new(), Vec::new());
    let mut http_text = String::new();
    for _ in 0..RUNS {
        let t = Instant::now();
        http_text = http.complete(&req, &mut |_| {}).expect("HTTP completion").text;
        let wall = t.elapsed();
        http_ms.push(wall.as_secs_f64() * 1e3);
        let server = http.last_server_time().expect("llama.cpp reports timings");
        overhead_ms.push((wall.as_secs_f64() - server.as_secs_f64()) * 1e3);
    }
    let (http_ms, overhead_ms) = (median(http_ms), median(overhead_ms));
    let (http_tiny_ms, _) = time_calls(&mut http, &tiny, RUNS);
    drop(server);

    let dir = tempfile::tempdir().expect("temp dir");
    let mut cached = Cached::new(common::embedded(), dir.path()).expect("cache");
    let miss = cached.complete(&req, &mut |_| {}).expect("cache miss");
    let mut hit_us = Vec::new();
    for _ in 0..50 {
        let t = Instant::now();
        let hit = cached.complete(&req, &mut |_| {}).expect("cache hit");
        hit_us.push(t.elapsed().as_secs_f64() * 1e6);
        assert!(hit.cached && hit.text == miss.text);
    }
    let hit_us = median(hit_us);

    let threads = std::env::var("CANDLE_NUM_THREADS").unwrap_or_else(|_| "default".into());
    println!("\nroep-llm bench: SmolLM2-135M-Instruct Q4_1, {prompt_tokens}-token chat prompt, {gen_tokens} generated tokens, median of {RUNS}, candle threads {threads}, llama.cpp threads 2");
    println!("{:<52} {:>12} {:>10}", "measurement", "median", "ratio");
    println!("{:<52} {:>9.1} ms {:>10}", "embedded complete, prompt state kept (baseline)", emb_ms, "1.00");
    println!("{:<52} {:>9.1} ms {:>10.2}", "embedded complete, fresh prompt", fresh_ms, fresh_ms / emb_ms);
    println!("{:<52} {:>8.1} t/s {:>10}", "  embedded prompt processing (fresh)", median(p_tps), "");
    println!("{:<52} {:>8.1} t/s {:>10}", "  embedded generation", median(g_tps), "");
    println!("{:<52} {:>9.1} ms {:>10.2}", "HTTP complete, llama.cpp server on loopback", http_ms, http_ms / emb_ms);
    println!("{:<52} {:>9.1} ms {:>10.2}", "embedded, 1-token prompt, 1 token (fresh)", emb_tiny_ms, emb_tiny_ms / emb_ms);
    println!("{:<52} {:>9.1} ms {:>10.2}", "HTTP, 1-token prompt, 1 token", http_tiny_ms, http_tiny_ms / emb_ms);
    println!("{:<52} {:>9.1} ms {:>10.3}", "  HTTP overhead: wall minus server compute", overhead_ms, overhead_ms / emb_ms);
    println!("{:<52} {:>9.1} us {:>10.5}", "cache hit (read, verify, replay)", hit_us, hit_us / 1e3 / emb_ms);
    let same = http_text.chars().zip(miss.text.chars()).take_while(|(a, b)| a == b).count();
    println!(
        "HTTP and embedded texts agree on their first {same} characters (of {} and {})",
        http_text.chars().count(),
        miss.text.chars().count()
    );
}
