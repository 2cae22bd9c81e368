//! The response cache, in front of a scripted backend that counts its calls.

use roep_llm::{BackendId, Cached, Completion, CompletionRequest, FinishReason, LlmBackend, LlmError, Message, Prompt};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Answers with the prompt's debug text split into 3-character pieces.
struct Scripted {
    model: String,
    calls: usize,
}

impl LlmBackend for Scripted {
    fn id(&self) -> BackendId {
        BackendId { kind: "scripted".into(), model: self.model.clone(), digest: None }
    }
    fn spec(&self) -> roep_llm::BackendSpec {
        roep_llm::BackendSpec::Http {
            base_url: "scripted".into(),
            model: self.model.clone(),
            api_key_env: None,
            constrain: Default::default(),
            timeout_ms: 1000,
        }
    }
    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, LlmError> {
        self.calls += 1;
        let text = format!("{:?}|{}|{}", req.prompt, req.temperature, self.calls);
        let chars: Vec<char> = text.chars().collect();
        for piece in chars.chunks(3) {
            on_token(&piece.iter().collect::<String>());
        }
        Ok(Completion {
            text,
            prompt_tokens: 3,
            completion_tokens: chars.len().div_ceil(3),
            finish: FinishReason::Stop,
            elapsed: Duration::from_millis(5),
            cached: false,
            parsed: None,
        })
    }
    fn score_choices(&mut self, _p: &Prompt, choices: &[String]) -> Result<Vec<f64>, LlmError> {
        self.calls += 1;
        Ok(choices.iter().map(|c| -(c.len() as f64)).collect())
    }
}

fn scripted(model: &str) -> Scripted {
    Scripted { model: model.into(), calls: 0 }
}

fn entries(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for sub in std::fs::read_dir(dir).unwrap().flatten() {
        if sub.path().is_dir() {
            out.extend(std::fs::read_dir(sub.path()).unwrap().flatten().map(|e| e.path()));
        }
    }
    out
}

fn req() -> CompletionRequest {
    CompletionRequest::new(Prompt::Chat(vec![Message::user("Is there a mug?")])).max_tokens(16)
}

#[test]
fn a_hit_replays_the_tokens_and_is_marked_cached() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Cached::new(scripted("m"), dir.path()).unwrap();
    let mut first = Vec::new();
    let a = c.complete(&req(), &mut |t| first.push(t.to_string())).unwrap();
    let mut again = Vec::new();
    let b = c.complete(&req(), &mut |t| again.push(t.to_string())).unwrap();
    assert_eq!(c.inner().calls, 1, "second call served from the cache");
    assert!(!a.cached && b.cached);
    assert_eq!(a.text, b.text);
    assert_eq!(first, again);
    assert_eq!((b.prompt_tokens, b.completion_tokens, b.finish), (a.prompt_tokens, a.completion_tokens, a.finish));
    assert_eq!(c.stats().hits, 1);
    assert_eq!(c.stats().misses, 1);
    assert_eq!(entries(dir.path()).len(), 1);
}

#[test]
fn entries_persist_across_instances() {
    let dir = tempfile::tempdir().unwrap();
    let a = Cached::new(scripted("m"), dir.path()).unwrap().complete(&req(), &mut |_| {}).unwrap();
    let mut c = Cached::new(scripted("m"), dir.path()).unwrap();
    let b = c.complete(&req(), &mut |_| {}).unwrap();
    assert_eq!(c.inner().calls, 0);
    assert_eq!(a.text, b.text);
}

#[test]
fn every_parameter_and_the_backend_are_part_of_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Cached::new(scripted("m"), dir.path()).unwrap();
    let variants = [
        req(),
        req().max_tokens(17),
        req().temperature(0.5),
        req().seed(7),
        req().stop(["\n"]),
        CompletionRequest::new(Prompt::Raw("Is there a mug?".into())).max_tokens(16),
    ];
    for v in &variants {
        c.complete(v, &mut |_| {}).unwrap();
    }
    assert_eq!(c.inner().calls, variants.len());
    let mut other_model = Cached::new(scripted("other"), dir.path()).unwrap();
    other_model.complete(&req(), &mut |_| {}).unwrap();
    assert_eq!(other_model.inner().calls, 1, "another model misses");
    assert_eq!(entries(dir.path()).len(), variants.len() + 1);
}

#[test]
fn corrupt_entries_are_reported_ignored_and_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Cached::new(scripted("m"), dir.path()).unwrap();
    c.complete(&req(), &mut |_| {}).unwrap();
    let path = entries(dir.path()).pop().unwrap();
    for garbage in [&b"{ not json"[..], b"", b"{\"key\":{\"op\":\"complete\"},\"value\":3}"] {
        std::fs::write(&path, garbage).unwrap();
        let before = c.inner().calls;
        let out = c.complete(&req(), &mut |_| {}).unwrap();
        assert!(!out.cached);
        assert_eq!(c.inner().calls, before + 1);
    }
    assert_eq!(c.stats().corrupt, 3);
    // The last miss rewrote a good entry.
    assert!(c.complete(&req(), &mut |_| {}).unwrap().cached);
}

#[test]
fn scores_are_cached_too() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Cached::new(scripted("m"), dir.path()).unwrap();
    let p = Prompt::Raw("The capital of France is".into());
    let choices = vec![" Paris".to_string(), " Rome".to_string()];
    let a = c.score_choices(&p, &choices).unwrap();
    let b = c.score_choices(&p, &choices).unwrap();
    assert_eq!(a, b);
    assert_eq!(c.inner().calls, 1);
    c.score_choices(&p, &choices[..1]).unwrap();
    assert_eq!(c.inner().calls, 2, "different choices miss");
}

#[test]
fn an_unwritable_cache_dir_is_an_error_at_construction() {
    let file = tempfile::NamedTempFile::new().unwrap();
    let err = Cached::new(scripted("m"), file.path().join("sub")).err().expect("a file is not a dir");
    assert!(matches!(err, LlmError::CacheIo { .. }), "{err}");
}
