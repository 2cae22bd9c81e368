//! Every call, logged: its arguments and its result or error, one JSON line each (`roep mcp
//! --traces FILE`), and to `tracing` (stderr).

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use serde::Serialize;

use crate::error::ServeError;

/// Arguments logged longer than this (serialised) are cut to it, so a client cannot fill the
/// disk through the log faster than through its own requests.
pub const MAX_LOGGED_ARGUMENTS: usize = 4096;

/// One call, as the log keeps it.
#[derive(Debug, Clone, Serialize)]
pub struct CallRecord {
    /// The call's number in this session, from 1.
    pub seq: u64,
    /// Seconds since the session started.
    pub t: f64,
    /// The tool (or `resources/read`).
    pub tool: String,
    /// The arguments as sent (cut to [`MAX_LOGGED_ARGUMENTS`]).
    pub arguments: serde_json::Value,
    /// The episode the call ran in, after it ran.
    pub episode: u64,
    /// Whether the call succeeded.
    pub ok: bool,
    /// Its structured result (images as their saved paths, not their bytes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<serde_json::Value>,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// How long it took, ms (an operator's confirmation included).
    pub ms: f64,
    /// The agent's whole episode, for `ask` (the format of roep's traces).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trace: Option<serde_json::Value>,
}

/// Where calls are logged.
pub struct CallLog {
    file: Option<BufWriter<File>>,
}

impl CallLog {
    /// Calls go to `tracing` only.
    pub fn none() -> Self {
        CallLog { file: None }
    }

    /// Calls are appended to `path` as JSON lines (a log outlives one server run).
    pub fn append(path: &Path) -> Result<Self, ServeError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| ServeError::Io { what: format!("creating {}", dir.display()), source })?;
        }
        let f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|source| ServeError::Io { what: format!("opening {}", path.display()), source })?;
        Ok(CallLog { file: Some(BufWriter::new(f)) })
    }

    /// Logs `record`. A log line that cannot be written is reported on stderr; the call is
    /// answered all the same.
    pub fn record(&mut self, record: &CallRecord) {
        if record.ok {
            tracing::info!(seq = record.seq, tool = %record.tool, ms = record.ms, "call served");
        } else {
            tracing::warn!(seq = record.seq, tool = %record.tool, error = record.error.as_deref().unwrap_or(""), "call refused");
        }
        if let Some(f) = self.file.as_mut() {
            let written = serde_json::to_writer(&mut *f, record).map_err(std::io::Error::from).and_then(|_| {
                f.write_all(b"\n")?;
                // Flushed per call: the log must hold every call even if roep is killed.
                f.flush()
            });
            if let Err(e) = written {
                tracing::error!("writing the call log: {e}");
            }
        }
    }
}

/// `arguments` as logged: whole, or cut to [`MAX_LOGGED_ARGUMENTS`] characters of its JSON.
pub fn logged_arguments(arguments: &serde_json::Value) -> serde_json::Value {
    let text = arguments.to_string();
    if text.len() <= MAX_LOGGED_ARGUMENTS {
        return arguments.clone();
    }
    let mut end = MAX_LOGGED_ARGUMENTS;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    serde_json::json!({ "truncated": &text[..end], "bytes": text.len() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_arguments_are_cut_at_a_character_boundary() {
        let v = serde_json::json!({ "question": "é".repeat(5000) });
        let l = logged_arguments(&v);
        assert!(l["truncated"].as_str().unwrap().len() <= MAX_LOGGED_ARGUMENTS);
        assert_eq!(l["bytes"], v.to_string().len());
        let short = serde_json::json!({ "direction": "left" });
        assert_eq!(logged_arguments(&short), short);
    }

    #[test]
    fn records_are_appended_as_json_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("calls.jsonl");
        for seq in 1..=2 {
            let mut log = CallLog::append(&path).unwrap();
            log.record(&CallRecord {
                seq,
                t: 0.0,
                tool: "look".into(),
                arguments: serde_json::json!({}),
                episode: 1,
                ok: true,
                result: Some(serde_json::json!({ "pose": 0 })),
                error: None,
                ms: 1.0,
                trace: None,
            });
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[1]["seq"], 2);
        assert_eq!(lines[0]["result"]["pose"], 0);
    }
}
