//! A recording read back: the traces its episodes end with.

use std::path::Path;

use roep_agent::episode::Trace;

use crate::{topics, RecordError};

/// The largest recording read back (it is read into memory whole).
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// Every episode's trace in the order the file holds them, each named `FILE message N
/// (episode K)`. A file that is not MCAP, is larger than [`MAX_FILE_BYTES`], holds no roep
/// episodes, or whose episode record is malformed is an error naming it.
pub fn read_traces(path: &Path) -> Result<Vec<(String, Trace)>, RecordError> {
    let io = |source| RecordError::Io { path: path.to_path_buf(), source };
    let malformed = |reason: String| RecordError::Malformed { path: path.to_path_buf(), reason };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > MAX_FILE_BYTES {
        return Err(malformed(format!("{size} bytes, more than the {MAX_FILE_BYTES} a recording may have to be read back")));
    }
    let bytes = std::fs::read(path).map_err(io)?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|source| RecordError::Mcap { path: path.to_path_buf(), source })?;
    let mut out = Vec::new();
    for (n, message) in stream.enumerate() {
        let m = message.map_err(|source| RecordError::Mcap { path: path.to_path_buf(), source })?;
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
        return Err(malformed(format!("no roep episodes (no `end` record on {})", topics::EPISODE)));
    }
    Ok(out)
}
