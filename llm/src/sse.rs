//! Incremental parser for server-sent events (the `text/event-stream` format OpenAI-compatible
//! servers stream completions in). Bytes go in as they arrive, split anywhere; whole events
//! come out.

/// One dispatched event.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SseEvent {
    /// The `event:` field, if any. llama.cpp reports errors mid-stream with an `error:` field
    /// instead of `data:`; such an event has `event == Some("error")` and the payload in `data`.
    pub event: Option<String>,
    /// The `data:` lines joined with `\n`.
    pub data: String,
}

/// Buffers partial lines between calls to [`SseParser::push`].
#[derive(Debug)]
pub struct SseParser {
    line: Vec<u8>,
    event: Option<String>,
    data: Vec<String>,
    data_len: usize,
    has_data: bool,
    limit: usize,
}

impl Default for SseParser {
    fn default() -> Self {
        Self::with_limit(1 << 20)
    }
}

/// A stream whose line or event outgrew the parser's limit.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("a streamed line or event longer than {limit} bytes")]
pub struct SseTooLong {
    /// The limit, bytes.
    pub limit: usize,
}

impl SseParser {
    /// A parser whose lines and events may be 1 MiB at most.
    pub fn new() -> Self {
        Self::default()
    }

    /// A parser whose lines and events may be `limit` bytes at most: beyond that the stream is
    /// refused instead of buffered.
    pub fn with_limit(limit: usize) -> Self {
        SseParser { line: Vec::new(), event: None, data: Vec::new(), data_len: 0, has_data: false, limit }
    }

    /// Feeds bytes; returns the events completed by them.
    pub fn push(&mut self, bytes: &[u8]) -> Result<Vec<SseEvent>, SseTooLong> {
        let mut out = Vec::new();
        for &b in bytes {
            if b == b'\n' {
                let mut line = std::mem::take(&mut self.line);
                if line.last() == Some(&b'\r') {
                    line.pop();
                }
                self.line_done(&String::from_utf8_lossy(&line), &mut out);
                if self.data_len > self.limit {
                    return Err(SseTooLong { limit: self.limit });
                }
            } else {
                if self.line.len() >= self.limit {
                    return Err(SseTooLong { limit: self.limit });
                }
                self.line.push(b);
            }
        }
        Ok(out)
    }

    /// End of stream: an event not yet closed by a blank line is dispatched.
    pub fn finish(&mut self) -> Vec<SseEvent> {
        let mut out = Vec::new();
        if !self.line.is_empty() {
            let line = std::mem::take(&mut self.line);
            self.line_done(&String::from_utf8_lossy(&line), &mut out);
        }
        self.dispatch(&mut out);
        out
    }

    fn dispatch(&mut self, out: &mut Vec<SseEvent>) {
        if self.has_data {
            out.push(SseEvent { event: self.event.take(), data: self.data.join("\n") });
        }
        self.event = None;
        self.data.clear();
        self.data_len = 0;
        self.has_data = false;
    }

    fn line_done(&mut self, line: &str, out: &mut Vec<SseEvent>) {
        if line.is_empty() {
            self.dispatch(out);
            return;
        }
        if line.starts_with(':') {
            return; // comment / keep-alive
        }
        let (field, value) = match line.split_once(':') {
            Some((f, v)) => (f, v.strip_prefix(' ').unwrap_or(v)),
            None => (line, ""),
        };
        match field {
            "data" => {
                self.data_len += value.len() + 1;
                self.data.push(value.to_string());
                self.has_data = true;
            }
            "event" => self.event = Some(value.to_string()),
            "error" => {
                self.event = Some("error".into());
                self.data.push(value.to_string());
                self.has_data = true;
            }
            _ => {} // id, retry and unknown fields do not matter here
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_all(chunks: &[&[u8]]) -> Vec<SseEvent> {
        let mut p = SseParser::new();
        let mut out: Vec<SseEvent> = chunks.iter().flat_map(|c| p.push(c).unwrap()).collect();
        out.extend(p.finish());
        out
    }

    fn data(s: &str) -> SseEvent {
        SseEvent { event: None, data: s.into() }
    }

    #[test]
    fn events_split_at_every_byte_give_the_same_result() {
        let stream = b"data: {\"a\":1}\n\n: keep-alive\n\ndata: x\r\ndata: y\r\n\r\ndata: [DONE]\n\n";
        let whole = parse_all(&[stream]);
        assert_eq!(whole, vec![data("{\"a\":1}"), data("x\ny"), data("[DONE]")]);
        let bytes: Vec<&[u8]> = stream.chunks(1).collect();
        assert_eq!(parse_all(&bytes), whole);
    }

    #[test]
    fn llama_cpp_error_field_is_an_error_event() {
        let ev = parse_all(&[b"error: {\"code\":500,\"message\":\"boom\"}\n\n"]);
        assert_eq!(ev, vec![SseEvent { event: Some("error".into()), data: "{\"code\":500,\"message\":\"boom\"}".into() }]);
    }

    #[test]
    fn unterminated_last_event_is_flushed_at_finish() {
        assert_eq!(parse_all(&[b"event: done\ndata: tail"]), vec![SseEvent { event: Some("done".into()), data: "tail".into() }]);
    }

    #[test]
    fn a_line_or_event_past_the_limit_is_refused_without_growing() {
        let mut p = SseParser::with_limit(64);
        assert!(p.push(&[b'x'; 64]).is_ok());
        assert_eq!(p.push(b"x").unwrap_err(), SseTooLong { limit: 64 });
        let mut p = SseParser::with_limit(64);
        let many = "data: 0123456789\n".repeat(8);
        assert!(p.push(many.as_bytes()).is_err(), "one event of many short lines counts whole");
    }

    #[test]
    fn multibyte_characters_split_across_chunks_survive() {
        let s = "data: café\n\n".as_bytes();
        let (a, b) = s.split_at(10); // inside 'é'
        assert_eq!(parse_all(&[a, b]), vec![data("café")]);
    }

    proptest::proptest! {
        /// Arbitrary bytes in arbitrary chunks: events no longer than the limit, an error once
        /// the limit is passed, never a panic.
        #[test]
        fn arbitrary_streams_stay_within_the_limit(chunks in proptest::collection::vec(proptest::collection::vec(proptest::prop_oneof![proptest::num::u8::ANY, proptest::strategy::Just(b'\n'), proptest::strategy::Just(b':')], 0..200), 0..20)) {
            let mut p = SseParser::with_limit(256);
            for c in &chunks {
                match p.push(c) {
                    Ok(events) => for e in events {
                        proptest::prop_assert!(e.data.len() <= 256);
                    },
                    Err(e) => {
                        proptest::prop_assert_eq!(e, SseTooLong { limit: 256 });
                        break;
                    }
                }
            }
            for e in p.finish() {
                proptest::prop_assert!(e.data.len() <= 256);
            }
        }
    }
}
