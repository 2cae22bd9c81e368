//! `cargo bench -p roep-llm`: the embedded backend (llama.cpp built by cargo) against
//! llama.cpp's own server (the `xllamacpp` wheel) on the same GGUF and the same thread count,
//! side by side in one run: a ~300-token prompt read from scratch, then 40 generated tokens.
//! Medians of RUNS; each side's own timers (the embedded backend's, the server's `timings`).
//! Then the agent's case (a prompt whose beginning was read before, as each turn of a
//! conversation is), HTTP overhead and a cache hit.
//!
//! `ROEP_BENCH_THREADS` sets the thread count of both (default 2), `ROEP_BENCH_RUNS` the runs.

#[path = "../tests/common/mod.rs"]
mod common;

use roep_llm::{Cached, CompletionRequest, EmbeddedBackend, EmbeddedConfig, HttpBackend, HttpConfig, LlmBackend, Message, Prompt};
use std::time::{Duration, Instant};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// About 300 tokens of plain text; `k` makes each run's beginning different, so that neither
/// side can reuse an earlier run's state.
fn prompt(k: usize) -> Prompt {
    let body = "The robot stands beside a round table and looks at the objects on it: a pencil, a mug and a laptop. \
                Behind the laptop there could be something small, such as an eraser or a coin. "
        .repeat(7);
    Prompt::Raw(format!("Run {k}. {body}The robot now walks around the table and sees"))
}

fn main() {
    let threads: usize = std::env::var("ROEP_BENCH_THREADS").ok().and_then(|v| v.parse().ok()).unwrap_or(2);
    let runs: usize = std::env::var("ROEP_BENCH_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(7);
    let gen = 40;
    let mut emb = EmbeddedBackend::load(&EmbeddedConfig { threads: Some(threads), ..Default::default() }).expect("the embedded model");
    let server = common::LlamaServer::start_with_threads(threads);
    let mut cfg = HttpConfig::new(server.base_url.clone(), "SmolLM2-135M-Instruct");
    cfg.request_timeout = Duration::from_secs(120);
    let mut http = HttpBackend::new(cfg).expect("http backend");
    // Warm both (page in the weights, start the thread pools).
    let warm = CompletionRequest::new(prompt(999)).max_tokens(4);
    emb.complete(&warm, &mut |_| {}).expect("warm-up");
    http.complete(&warm, &mut |_| {}).expect("warm-up over HTTP");

    let (mut e_pp, mut e_tg, mut s_pp, mut s_tg) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut e_pp_ms, mut e_tg_ms, mut s_pp_ms, mut s_tg_ms) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut prompt_tokens = 0;
    for k in 0..runs {
        // Alternate which side goes first, so drift in the machine's speed falls on both.
        let req = CompletionRequest::new(prompt(k)).max_tokens(gen);
        let mut run_embedded = |emb: &mut EmbeddedBackend| {
            emb.forget_prefixes();
            let out = emb.complete(&req, &mut |_| {}).expect("embedded completion");
            let t = emb.last_timing();
            assert_eq!(t.prompt_tokens_read, t.prompt_tokens, "read from scratch");
            prompt_tokens = t.prompt_tokens;
            e_pp.push(t.prompt_tps());
            e_pp_ms.push(t.prompt_time.as_secs_f64() * 1e3);
            // Tokens after the first (which comes from the prompt's logits), as the server counts.
            e_tg.push(t.generation_tps());
            e_tg_ms.push(t.generation_time.as_secs_f64() * 1e3 / out.completion_tokens.saturating_sub(1).max(1) as f64);
        };
        let mut run_server = |http: &mut HttpBackend| {
            http.complete(&req, &mut |_| {}).expect("HTTP completion");
            let t = http.last_timing().expect("llama.cpp reports timings");
            s_pp.push(t.prompt_n as f64 / (t.prompt_ms / 1e3));
            s_pp_ms.push(t.prompt_ms);
            s_tg.push(t.predicted_n as f64 / (t.predicted_ms / 1e3));
            s_tg_ms.push(t.predicted_ms / t.predicted_n.max(1) as f64);
        };
        if k % 2 == 0 {
            run_embedded(&mut emb);
            run_server(&mut http);
        } else {
            run_server(&mut http);
            run_embedded(&mut emb);
        }
    }

    // The agent's case: one conversation growing a turn at a time (the kept prompt state).
    let turns: Vec<Prompt> = (1..=6)
        .map(|n| {
            let mut m = vec![Message::system("You are roep, a robot at a round table.")];
            for t in 0..n {
                m.push(Message::user(format!("Observation after {t} moves: I see a pencil on the left and a laptop on the right.")));
                if t + 1 < n {
                    m.push(Message::assistant("The laptop could hide it, so I look behind it.\nAction: rotate_right"));
                }
            }
            Prompt::Chat(m)
        })
        .collect();
    emb.forget_prefixes();
    let mut turn_ms = Vec::new();
    for p in &turns {
        let t = Instant::now();
        emb.complete(&CompletionRequest::new(p.clone()).max_tokens(1), &mut |_| {}).expect("turn");
        turn_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let last_read = emb.last_timing();
    let mut overhead = Vec::new();
    let tiny = CompletionRequest::new(Prompt::Raw("Hi".into())).max_tokens(1);
    for _ in 0..runs {
        let t = Instant::now();
        http.complete(&tiny, &mut |_| {}).expect("tiny");
        overhead.push((t.elapsed().as_secs_f64() - http.last_server_time().expect("timings").as_secs_f64()) * 1e3);
    }
    drop(server);
    let dir = tempfile::tempdir().expect("temp dir");
    let mut cached = Cached::new(common::embedded(), dir.path()).expect("cache");
    let req = CompletionRequest::new(prompt(0)).max_tokens(8);
    let miss = cached.complete(&req, &mut |_| {}).expect("cache miss");
    let mut hit_us = Vec::new();
    for _ in 0..50 {
        let t = Instant::now();
        let hit = cached.complete(&req, &mut |_| {}).expect("cache hit");
        hit_us.push(t.elapsed().as_secs_f64() * 1e6);
        assert!(hit.cached && hit.text == miss.text);
    }

    println!("\nroep-llm bench: SmolLM2-135M-Instruct Q4_1, {prompt_tokens}-token prompt read from scratch, {gen} generated tokens, {threads} threads each, median of {runs}");
    println!("| | embedded (llama-cpp-2) | llama.cpp server | embedded / server (time) |");
    println!("|---|---|---|---|");
    let (epp, spp) = (median(e_pp_ms.clone()), median(s_pp_ms.clone()));
    let (etg, stg) = (median(e_tg_ms.clone()), median(s_tg_ms.clone()));
    println!("| prompt reading | {:.0} tok/s ({epp:.0} ms) | {:.0} tok/s ({spp:.0} ms) | {:.2}x |", median(e_pp), median(s_pp), epp / spp);
    println!(
        "| generation | {:.1} tok/s ({etg:.1} ms/token) | {:.1} tok/s ({stg:.1} ms/token) | {:.2}x |",
        median(e_tg),
        median(s_tg),
        etg / stg
    );
    println!("target: each ratio at most 1.25");
    println!(
        "\nembedded, a conversation growing a turn at a time (state kept): {} ms for the first turn, {} ms median for the next five (last read {} of {} prompt tokens)",
        turn_ms[0].round(),
        median(turn_ms[1..].to_vec()).round(),
        last_read.prompt_tokens_read,
        last_read.prompt_tokens
    );
    println!("HTTP overhead beyond the server's compute: {:.1} ms per request", median(overhead));
    println!("cache hit (read, verify, replay): {:.0} us", median(hit_us));
}
