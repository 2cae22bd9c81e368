//! The embedded backend on the real SmolLM2-135M-Instruct GGUF.

mod common;

use roep_llm::{CompletionRequest, FinishReason, LlmBackend, LlmError, Message, Prompt};

/// Reference ids from llama.cpp's tokenizer: the `/tokenize` endpoint of the xllamacpp
/// server (llama.cpp, scripts/requirements.txt) serving the same GGUF, asked with
/// `{"content": TEXT, "add_special": false, "parse_special": true}` on 2026-12-14.
const LLAMA_CPP_TOKENS: &[(&str, &[u32])] = &[
    ("Hello world", &[19556, 905]),
    ("Is there a red mug on the table?", &[4182, 665, 253, 2382, 283, 1433, 335, 260, 3252, 47]),
    ("12345 apples", &[33, 34, 35, 36, 37, 13855]),
    ("café naïve 🤖", &[83, 1939, 2756, 15486, 46494, 15107, 114, 240]),
    ("  two  spaces\n\nnewlines", &[216, 827, 216, 5600, 198, 198, 2241, 5110]),
    ("<|im_start|>user\nhi<|im_end|>", &[1, 4093, 198, 6004, 2]),
];

#[test]
fn tokenizer_matches_llama_cpp_and_round_trips() {
    let _one = common::one_at_a_time();
    let b = common::embedded();
    let tok = b.tokenizer();
    for (text, want) in LLAMA_CPP_TOKENS {
        let ids = tok.encode(text).unwrap();
        assert_eq!(&ids, want, "token ids of {text:?}");
        assert_eq!(tok.decode(&ids), *text, "round trip of {text:?}");
    }
    assert_eq!(tok.vocab_size(), 49152);
    assert!(tok.is_end_of_generation(2), "<|im_end|> ends a turn");
}

#[test]
fn chat_template_from_the_gguf_renders_a_two_message_conversation() {
    let _one = common::one_at_a_time();
    let b = common::embedded();
    let conv = Prompt::Chat(vec![Message::user("Is there a mug?"), Message::assistant("Yes.")]);
    // SmolLM2's template inserts its default system prompt when none is given.
    assert_eq!(
        b.render(&conv).unwrap(),
        "<|im_start|>system\nYou are a helpful AI assistant named SmolLM, trained by Hugging Face<|im_end|>\n\
         <|im_start|>user\nIs there a mug?<|im_end|>\n<|im_start|>assistant\nYes.<|im_end|>\n<|im_start|>assistant\n"
    );
    let with_system = Prompt::Chat(vec![Message::system("Answer yes or no."), Message::user("Mug?")]);
    assert_eq!(
        b.render(&with_system).unwrap(),
        "<|im_start|>system\nAnswer yes or no.<|im_end|>\n<|im_start|>user\nMug?<|im_end|>\n<|im_start|>assistant\n"
    );
}

fn question() -> Prompt {
    Prompt::Chat(vec![Message::user("Name a fruit.")])
}

#[test]
fn greedy_generation_is_deterministic_and_streams_the_same_text() {
    let _one = common::one_at_a_time();
    let mut b = common::embedded();
    let req = CompletionRequest::new(question()).max_tokens(12);
    let mut streamed = String::new();
    let a = b.complete(&req, &mut |t| streamed.push_str(t)).unwrap();
    let c = b.complete(&req, &mut |_| {}).unwrap();
    assert_eq!(a.text, c.text);
    assert_eq!(streamed, a.text);
    // The same greedy answer as llama.cpp on this GGUF (see http_llamacpp.rs).
    assert_eq!(a.text, "The fruit I mentioned is the Banana.");
    assert!(a.completion_tokens >= 1 && a.completion_tokens <= 12);
    assert!(!a.cached);
    let t = b.last_timing();
    assert_eq!(t.prompt_tokens, a.prompt_tokens);
    eprintln!(
        "embedded: prompt {} tok at {:.1} tok/s, generation {} tok at {:.1} tok/s",
        t.prompt_tokens,
        t.prompt_tps(),
        t.generated_tokens,
        t.generation_tps()
    );
}

#[test]
fn max_tokens_gives_finish_length_and_seeded_sampling_repeats() {
    let _one = common::one_at_a_time();
    let mut b = common::embedded();
    let raw = Prompt::Raw("Once upon a time".into());
    let req = CompletionRequest::new(raw).max_tokens(5).temperature(0.9).seed(42);
    let a = b.complete(&req, &mut |_| {}).unwrap();
    let c = b.complete(&req, &mut |_| {}).unwrap();
    assert_eq!(a.finish, FinishReason::Length);
    assert_eq!(a.completion_tokens, 5);
    assert_eq!(a.text, c.text, "same seed, same sample");
}

#[test]
fn stop_sequences_end_generation_before_the_stop_string() {
    let _one = common::one_at_a_time();
    let mut b = common::embedded();
    let req = CompletionRequest::new(question()).max_tokens(12);
    let full = b.complete(&req, &mut |_| {}).unwrap().text;
    let cut = full.find("Banana").expect("greedy answer names a banana");
    let stopped = b.complete(&req.clone().stop(["Banana", "never appears"]), &mut |t| assert!(!t.contains("Ban"))).unwrap();
    assert_eq!(stopped.text, full[..cut]);
    assert_eq!(stopped.finish, FinishReason::Stop);
}

#[test]
fn score_choices_prefers_the_obvious_answer() {
    let _one = common::one_at_a_time();
    let mut b = common::embedded();
    let prompt = Prompt::Raw("The capital of France is".into());
    let choices = vec![" Paris".to_string(), " a banana".to_string(), " Berlin".to_string()];
    let s = b.score_choices(&prompt, &choices).unwrap();
    assert_eq!(s.len(), 3);
    assert!(s.iter().all(|x| x.is_finite() && *x < 0.0), "{s:?}");
    assert!(s[0] > s[1] && s[0] > s[2], "{s:?}");
    // Scoring agrees with generation: the greedy first token is the best single-token choice.
    let chat = Prompt::Chat(vec![Message::user("Is the sky blue? Answer yes or no.")]);
    let s = b.score_choices(&chat, &["Yes".into(), "No".into()]).unwrap();
    let first = b.complete(&CompletionRequest::new(chat).max_tokens(1), &mut |_| {}).unwrap().text;
    let best = if s[0] > s[1] { "Yes" } else { "No" };
    assert_eq!(first, best, "scores {s:?}");
    assert!(matches!(b.score_choices(&prompt, &[String::new()]), Err(LlmError::InvalidRequest(_))));
}

#[test]
fn bad_requests_are_errors_not_panics() {
    let _one = common::one_at_a_time();
    let mut b = common::embedded();
    let neg = CompletionRequest::new(question()).temperature(-1.0);
    assert!(matches!(b.complete(&neg, &mut |_| {}), Err(LlmError::InvalidRequest(_))));
    let empty = CompletionRequest::new(Prompt::Raw(String::new()));
    assert!(matches!(b.complete(&empty, &mut |_| {}), Err(LlmError::InvalidRequest(_))));
    let long = CompletionRequest::new(Prompt::Raw("word ".repeat(3000)));
    assert!(matches!(b.complete(&long, &mut |_| {}), Err(LlmError::PromptTooLong { .. })));
    let missing = roep_llm::EmbeddedConfig { model_path: Some("/nonexistent.gguf".into()), ..Default::default() };
    assert!(matches!(roep_llm::EmbeddedBackend::load(&missing), Err(LlmError::ModelIo { .. })));
}

/// Two prompts with the same long beginning, as an agent's episodes have.
fn shared_beginning(question: &str) -> Prompt {
    let rules = "You are a robot standing by a round table. You can rotate left, rotate right, or stop \
                 and answer. Objects can hide behind larger objects. Answer only with yes or no.";
    Prompt::Chat(vec![Message::system(rules), Message::user(question)])
}

#[test]
fn reusing_a_kept_prompt_state_changes_no_number() {
    let _one = common::one_at_a_time();
    let choices = vec!["Yes".to_string(), "No".to_string()];
    let later = shared_beginning("Is there a mug on the table? I see a laptop and a pear.");
    let req = CompletionRequest::new(later.clone()).max_tokens(10);

    let mut fresh = common::embedded();
    fresh.forget_prefixes();
    let s_fresh = fresh.score_choices(&later, &choices).unwrap();
    fresh.forget_prefixes();
    let t_fresh = fresh.complete(&req, &mut |_| {}).unwrap().text;

    let mut warm = common::embedded();
    warm.forget_prefixes();
    // Reading this first keeps the shared beginning as its own state; `later` starts from it.
    warm.complete(&CompletionRequest::new(shared_beginning("Is there a coin?")).max_tokens(4), &mut |_| {}).unwrap();
    let s_warm = warm.score_choices(&later, &choices).unwrap();
    let t_warm = warm.complete(&req, &mut |_| {}).unwrap().text;
    assert_eq!(s_fresh, s_warm, "log-probabilities must match bit for bit");
    assert_eq!(t_fresh, t_warm);
}

/// The action grammar of roep's paper chain (kept here as a literal: this crate knows no actions).
fn action_grammar(max_reasoning: usize) -> roep_llm::ReplyGrammar {
    roep_llm::ReplyGrammar {
        max_reasoning,
        marker: "\nAction: ".into(),
        choices: ["rotate_left", "rotate_right", "stop_and_predict => Answer: yes", "stop_and_predict => Answer: no"]
            .map(String::from)
            .to_vec(),
    }
}

mod constrained {
    use super::*;
    use proptest::prelude::*;

    fn independent_check(max: usize) -> regex::Regex {
        regex::Regex::new(&format!(r"^[ -~]{{1,{max}}}\nAction: (rotate_left|rotate_right|stop_and_predict => Answer: (yes|no))$")).unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]
        /// Whatever the seed and temperature, the base model (which knows nothing of the task)
        /// can only produce the grammar's strings, and the grammar's parse names the action.
        #[test]
        fn the_base_model_under_the_grammar_writes_only_grammar_strings(seed in 0u64..1000, t in 0.0f32..1.5, max in 8usize..60) {
            let _one = common::one_at_a_time();
            let mut b = common::embedded();
            let q = Prompt::Chat(vec![Message::user("Is there an eraser on the table? I see a pencil, a mug and a laptop.")]);
            let g = action_grammar(max);
            let req = CompletionRequest::new(q).grammar(g.clone()).max_tokens(12).temperature(t).seed(seed);
            let mut streamed = String::new();
            let out = b.complete(&req, &mut |p| streamed.push_str(p)).unwrap();
            prop_assert_eq!(&streamed, &out.text);
            prop_assert!(independent_check(max).is_match(&out.text), "{:?}", out.text);
            let parsed = out.parsed.clone().expect("a complete reply");
            prop_assert_eq!(Some(parsed.clone()), g.parse(&out.text));
            prop_assert!(out.text.ends_with(&g.choices[parsed.choice]));
            prop_assert_eq!(out.finish, FinishReason::Stop);
        }
    }
}
