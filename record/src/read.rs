//! A recording read back: the traces its episodes end with.

use std::path::Path;

use roep_agent::episode::Trace;

use crate::{topics, RecordError};

/// The largest recording read back (it is read into memory whole).
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// The episodes a recording gave back.
#[derive(Debug)]
pub struct ReadBack {
    /// Every episode's trace in the order the file holds them, each named `FILE message N
    /// (episode K)`.
    pub traces: Vec<(String, Trace)>,
    /// Why the file ends early, when it does: a command killed while recording leaves its last
    /// chunk unfinished and no summary. Every episode before the cut is in `traces`.
    pub cut_short: Option<String>,
}

/// Every episode's trace in the order the file holds them. A file that is not MCAP, is larger
/// than [`MAX_FILE_BYTES`], holds no complete roep episode, or whose episode record is malformed
/// is an error naming it; a file cut short keeps the episodes before the cut.
pub fn read_traces(path: &Path) -> Result<ReadBack, RecordError> {
    let io = |source| RecordError::Io { path: path.to_path_buf(), source };
    let malformed = |reason: String| RecordError::Malformed { path: path.to_path_buf(), reason };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > MAX_FILE_BYTES {
        return Err(malformed(format!("{size} bytes, more than the {MAX_FILE_BYTES} a recording may have to be read back")));
    }
    let bytes = std::fs::read(path).map_err(io)?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|source| RecordError::Mcap { path: path.to_path_buf(), source })?;
    let mut out = Vec::new();
    let mut cut_short = None;
    for (n, message) in stream.enumerate() {
        let m = match message {
            Ok(m) => m,
            // The start was MCAP, so a failure later is a file that stops early (or is damaged
            // there): what came before stands.
            Err(e) => {
                cut_short = Some(format!("after message {n}: {e}"));
                break;
            }
        };
        if m.channel.topic != topics::EPISODE {
            continue;
        }
        let v: serde_json::Value =
            serde_json::from_slice(&m.data).map_err(|e| malformed(format!("message {n} on {}: not JSON ({e})", topics::EPISODE)))?;
        if v.get("event").and_then(|e| e.as_str()) != Some("end") {
            continue;
        }
        let episode = v.get("episode").and_then(|e| e.as_u64()).unwrap_or(n as u64);
        let trace = v.get("trace").cloned().ok_or_else(|| malformed(format!("message {n}: an episode end without its trace")))?;
        let trace: Trace =
            serde_json::from_value(trace).map_err(|e| malformed(format!("message {n} (episode {episode}): not an episode trace ({e})")))?;
        out.push((format!("{} message {n} (episode {episode})", path.display()), trace));
    }
    if out.is_empty() {
        let cut = cut_short.map(|c| format!("; the file ends early, {c}")).unwrap_or_default();
        return Err(malformed(format!("no roep episodes (no `end` record on {}){cut}", topics::EPISODE)));
    }
    Ok(ReadBack { traces: out, cut_short })
}
