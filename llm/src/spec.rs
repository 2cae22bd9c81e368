//! Which backend answers, as a user chose it: parsed from flags, written into traces and
//! configs, and turned into a backend by [`BackendSpec::build`]. A spec holds no secret: the
//! API key is read from the environment variable it names when the backend is built.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::{ApiKey, Cached, EmbeddedBackend, EmbeddedConfig, HttpBackend, HttpConfig, LlmBackend, LlmError};

/// A backend and its settings.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BackendSpec {
    /// A GGUF model in-process (`model: None` is the default SmolLM2 from the repository's
    /// `.venv`).
    Embedded {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        model: Option<PathBuf>,
        /// Threads of the model's kernels.
        threads: usize,
    },
    /// An OpenAI-compatible server.
    Http {
        base_url: String,
        model: String,
        /// The environment variable holding the API key, if one is sent.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        api_key_env: Option<String>,
    },
}

impl Default for BackendSpec {
    fn default() -> Self {
        BackendSpec::Embedded { model: None, threads: 1 }
    }
}

impl BackendSpec {
    /// The backend, wrapped in the on-disk response cache at `cache` when given.
    pub fn build(&self, cache: Option<&std::path::Path>) -> Result<Box<dyn LlmBackend>, LlmError> {
        let inner: Box<dyn LlmBackend> = match self {
            BackendSpec::Embedded { model, threads } => {
                let cfg = EmbeddedConfig { model_path: model.clone(), threads: Some((*threads).max(1)), context: None };
                Box::new(EmbeddedBackend::load(&cfg)?)
            }
            BackendSpec::Http { base_url, model, api_key_env } => {
                let mut cfg = HttpConfig::new(base_url.clone(), model.clone());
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
        let h =
            BackendSpec::Http { base_url: "http://127.0.0.1:8080".into(), model: "m".into(), api_key_env: Some("OPENAI_API_KEY".into()) };
        let text = serde_json::to_string(&h).unwrap();
        assert!(text.contains("\"kind\":\"http\"") && text.contains("OPENAI_API_KEY"), "{text}");
        assert_eq!(serde_json::from_str::<BackendSpec>(&text).unwrap(), h);
        let e = BackendSpec::default();
        assert_eq!(serde_json::from_str::<BackendSpec>(&serde_json::to_string(&e).unwrap()).unwrap(), e);
    }
}
