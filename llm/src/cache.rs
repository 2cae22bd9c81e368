//! On-disk response cache: one JSON file per entry, named by the SHA-256 of everything that
//! determines the answer (backend, model, prompt and every request parameter).

use crate::{BackendId, Completion, CompletionRequest, LlmBackend, LlmError, Prompt};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Bumped when the entry format or the meaning of a key changes, so old entries miss.
const FORMAT_VERSION: u32 = 2;

/// `$ROEP_CACHE_DIR/llm`, else `.cache/llm` in the repository (found from this crate's
/// manifest directory), else `.cache/llm` under the current directory.
pub fn default_cache_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("ROEP_CACHE_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(dir).join("llm");
    }
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf);
    match repo.filter(|r| r.join("Cargo.toml").is_file()) {
        Some(r) => r.join(".cache").join("llm"),
        None => PathBuf::from(".cache").join("llm"),
    }
}

#[derive(Serialize, Deserialize, PartialEq, Debug)]
#[serde(tag = "op", rename_all = "snake_case")]
enum Key {
    Complete { version: u32, backend: BackendId, request: CompletionRequest },
    Score { version: u32, backend: BackendId, prompt: Prompt, choices: Vec<String> },
}

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum Value {
    Complete { completion: Completion, pieces: Vec<String> },
    Score { scores: Vec<f64> },
}

#[derive(Serialize, Deserialize)]
struct Entry {
    key: Key,
    value: Value,
}

/// Hits, misses and ignored (corrupt or mismatched) entries since the wrapper was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Calls answered from the cache.
    pub hits: u64,
    /// Calls passed on to the inner backend.
    pub misses: u64,
    /// Entries that could not be read, did not parse, or were for a different request; each
    /// was treated as a miss.
    pub corrupt: u64,
}

/// Any backend with a response cache in front of it. A hit replays the recorded token
/// pieces through `on_token` and returns the recorded completion with `cached: true`.
pub struct Cached<B: LlmBackend> {
    inner: B,
    dir: PathBuf,
    stats: CacheStats,
}

impl<B: LlmBackend> Cached<B> {
    /// Creates the cache directory if needed.
    pub fn new(inner: B, dir: impl Into<PathBuf>) -> Result<Self, LlmError> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir).map_err(|source| LlmError::CacheIo { path: dir.clone(), source })?;
        Ok(Self { inner, dir, stats: CacheStats::default() })
    }

    /// The wrapped backend.
    pub fn inner(&self) -> &B {
        &self.inner
    }
    /// The wrapped backend, mutably (calls made on it directly bypass the cache).
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }
    /// Unwraps the backend, dropping the cache handle (the entries stay on disk).
    pub fn into_inner(self) -> B {
        self.inner
    }
    /// The directory holding the entries.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
    /// Counts since this wrapper was made.
    pub fn stats(&self) -> CacheStats {
        self.stats
    }

    fn path_for(&self, key: &Key) -> Result<PathBuf, LlmError> {
        let bytes = serde_json::to_vec(key).map_err(|e| LlmError::InvalidRequest(format!("cache key: {e}")))?;
        let hash: String = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
        Ok(self.dir.join(&hash[..2]).join(format!("{hash}.json")))
    }

    /// The stored value for `key`, or `None` on a miss. Unreadable entries are reported and
    /// treated as misses (the next store overwrites them).
    fn lookup(&mut self, key: &Key, path: &Path) -> Option<Value> {
        let text = match std::fs::read(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => {
                tracing::warn!(path = %path.display(), error = %e, "cannot read LLM cache entry; ignoring it");
                self.stats.corrupt += 1;
                return None;
            }
        };
        match serde_json::from_slice::<Entry>(&text) {
            Ok(entry) if &entry.key == key => Some(entry.value),
            Ok(_) => {
                tracing::warn!(path = %path.display(), "LLM cache entry is for a different request; ignoring it");
                self.stats.corrupt += 1;
                None
            }
            Err(e) => {
                tracing::warn!(path = %path.display(), error = %e, "corrupt LLM cache entry; ignoring it");
                self.stats.corrupt += 1;
                None
            }
        }
    }

    /// Written to a temporary file and renamed, so a crash never leaves half an entry.
    fn store(&self, path: &Path, entry: &Entry) -> Result<(), LlmError> {
        let io = |source| LlmError::CacheIo { path: path.to_path_buf(), source };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        let json = serde_json::to_vec_pretty(entry).map_err(|e| LlmError::InvalidRequest(format!("cache entry: {e}")))?;
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, json).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }
}

impl<B: LlmBackend> LlmBackend for Cached<B> {
    fn spec(&self) -> crate::BackendSpec {
        self.inner.spec()
    }

    fn id(&self) -> BackendId {
        self.inner.id()
    }

    fn complete(&mut self, req: &CompletionRequest, on_token: &mut dyn FnMut(&str)) -> Result<Completion, LlmError> {
        let start = Instant::now();
        let key = Key::Complete { version: FORMAT_VERSION, backend: self.inner.id(), request: req.clone() };
        let path = self.path_for(&key)?;
        if let Some(Value::Complete { mut completion, pieces }) = self.lookup(&key, &path) {
            self.stats.hits += 1;
            for p in &pieces {
                on_token(p);
            }
            completion.cached = true;
            completion.elapsed = start.elapsed();
            return Ok(completion);
        }
        self.stats.misses += 1;
        let mut pieces = Vec::new();
        let completion = self.inner.complete(req, &mut |p| {
            pieces.push(p.to_string());
            on_token(p);
        })?;
        let mut stored = completion.clone();
        stored.cached = false;
        let entry = Entry { key, value: Value::Complete { completion: stored, pieces } };
        if let Err(e) = self.store(&path, &entry) {
            tracing::warn!(error = %e, "cannot write LLM cache entry; continuing without it");
        }
        Ok(completion)
    }

    fn score_choices(&mut self, prompt: &Prompt, choices: &[String]) -> Result<Vec<f64>, LlmError> {
        let key = Key::Score { version: FORMAT_VERSION, backend: self.inner.id(), prompt: prompt.clone(), choices: choices.to_vec() };
        let path = self.path_for(&key)?;
        if let Some(Value::Score { scores }) = self.lookup(&key, &path) {
            if scores.len() == choices.len() {
                self.stats.hits += 1;
                return Ok(scores);
            }
        }
        self.stats.misses += 1;
        let scores = self.inner.score_choices(prompt, choices)?;
        if scores.iter().any(|s| !s.is_finite()) {
            return Ok(scores); // JSON cannot hold -inf; such answers are recomputed.
        }
        let entry = Entry { key, value: Value::Score { scores: scores.clone() } };
        if let Err(e) = self.store(&path, &entry) {
            tracing::warn!(error = %e, "cannot write LLM cache entry; continuing without it");
        }
        Ok(scores)
    }
}
