//! Which backend answers, as a user chose it: parsed from flags, written into traces and
//! configs, and turned into a backend by [`BackendSpec::build`]. A spec holds no secret: the
//! API key is read from the environment variable it names when the backend is built.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::{ApiKey, Cached, EmbeddedBackend, EmbeddedConfig, HttpBackend, HttpConfig, LlmBackend, LlmError};

/// Which LoRA adapter the embedded model runs with.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Adapter {
    /// roep's reasoning adapter for SmolLM2-135M-Instruct, committed in the repository
    /// (`llm/adapters/roep-smollm2`, or `$ROEP_LLM_ADAPTER`).
    Roep,
    /// The base model alone.
    #[default]
    None,
    /// An adapter file.
    File(PathBuf),
}

impl std::str::FromStr for Adapter {
    type Err = std::convert::Infallible;
    /// `roep`, `none`, or a path.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s.trim() {
            "roep" => Adapter::Roep,
            "none" => Adapter::None,
            p => Adapter::File(PathBuf::from(p)),
        })
    }
}

impl Adapter {
    /// The adapter's file, if any.
    pub fn path(&self) -> Result<Option<PathBuf>, LlmError> {
        match self {
            Adapter::Roep => crate::locate_adapter().map(Some),
            Adapter::None => Ok(None),
            Adapter::File(p) => Ok(Some(p.clone())),
        }
    }
}

/// A backend and its settings.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BackendSpec {
    /// A GGUF model in-process (`model: None` is the default SmolLM2 from the repository's
    /// `.venv`).
    Embedded {
        /// The GGUF file (`None`: the default SmolLM2).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        model: Option<PathBuf>,
        /// The LoRA adapter applied to it.
        #[serde(default)]
        adapter: Adapter,
        /// Threads of the model's kernels.
        threads: usize,
    },
    /// An OpenAI-compatible server.
    Http {
        /// The server's base URL (credentials are never kept).
        base_url: String,
        /// The model name sent with each request.
        model: String,
        /// The environment variable holding the API key, if one is sent.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        api_key_env: Option<String>,
        /// How reply grammars are sent.
        #[serde(default)]
        constrain: crate::http::Constrain,
        /// Milliseconds a whole request may take, streamed body included.
        #[serde(default = "default_timeout_ms")]
        timeout_ms: u64,
    },
}

fn default_timeout_ms() -> u64 {
    120_000
}

impl Default for BackendSpec {
    fn default() -> Self {
        BackendSpec::Embedded { model: None, adapter: Adapter::default(), threads: 2 }
    }
}

impl BackendSpec {
    /// The backend, wrapped in the on-disk response cache at `cache` when given.
    pub fn build(&self, cache: Option<&std::path::Path>) -> Result<Box<dyn LlmBackend>, LlmError> {
        let inner: Box<dyn LlmBackend> = match self {
            BackendSpec::Embedded { model, adapter, threads } => {
                let cfg =
                    EmbeddedConfig { model_path: model.clone(), adapter: adapter.path()?, threads: Some((*threads).max(1)), context: None };
                Box::new(EmbeddedBackend::load(&cfg)?)
            }
            BackendSpec::Http { base_url, model, api_key_env, constrain, timeout_ms } => {
                let mut cfg = HttpConfig::new(base_url.clone(), model.clone());
                cfg.constrain = *constrain;
                if *timeout_ms == 0 {
                    return Err(LlmError::InvalidRequest("--llm-timeout must be more than 0 seconds".into()));
                }
                cfg.request_timeout = std::time::Duration::from_millis(*timeout_ms);
                cfg.api_key_env = api_key_env.clone();
                cfg.api_key = api_key_env.as_ref().and_then(|v| std::env::var(v).ok()).filter(|k| !k.is_empty()).map(ApiKey::new);
                Box::new(HttpBackend::new(cfg)?)
            }
        };
        match cache {
            Some(dir) => Ok(Box::new(Cached::new(inner, dir)?)),
            None => Ok(inner),
        }
    }

    /// `embedded` or `http`.
    pub fn kind(&self) -> &'static str {
        match self {
            BackendSpec::Embedded { .. } => "embedded",
            BackendSpec::Http { .. } => "http",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_round_trip_through_json_without_secrets() {
        let h = BackendSpec::Http {
            base_url: "http://127.0.0.1:8080".into(),
            model: "m".into(),
            api_key_env: Some("OPENAI_API_KEY".into()),
            constrain: Default::default(),
            timeout_ms: 120_000,
        };
        let text = serde_json::to_string(&h).unwrap();
        assert!(text.contains("\"kind\":\"http\"") && text.contains("OPENAI_API_KEY"), "{text}");
        assert_eq!(serde_json::from_str::<BackendSpec>(&text).unwrap(), h);
        let e = BackendSpec::default();
        assert_eq!(serde_json::from_str::<BackendSpec>(&serde_json::to_string(&e).unwrap()).unwrap(), e);
    }
}
