//! Constrained decoding: a reply that can only take one shape, checked byte by byte as it is
//! generated, so that every reply is valid by construction.
//!
//! The shape roep's chains need is free reasoning, then a marker line, then exactly one of a few
//! fixed answers ([`ReplyGrammar`]). [`Matcher`] follows a reply through that shape and says which
//! tokens may come next (the embedded backend masks all others out of the logits); when the
//! reply is complete, [`Matcher::parsed`] returns the reasoning and the answer chosen, read from
//! the grammar's own state rather than by searching the text. For servers, the same grammar is
//! written as llama.cpp's GBNF ([`ReplyGrammar::gbnf`]) or as a strict JSON schema
//! ([`ReplyGrammar::json_schema`]).

use serde::{Deserialize, Serialize};

/// Free reasoning (printable ASCII, no newline, 1 to `max_reasoning` bytes), then `marker`
/// (which starts with a newline), then exactly one of `choices`, then the end of the reply.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ReplyGrammar {
    /// Longest reasoning, in bytes.
    pub max_reasoning: usize,
    /// What separates the reasoning from the answer, e.g. `"\nAction: "`.
    pub marker: String,
    /// The answers, e.g. `rotate_left` ... `stop_and_predict => Answer: no`.
    pub choices: Vec<String>,
}

/// Why a grammar cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GrammarError {
    /// [`ReplyGrammar::marker`] does not start with a newline, or holds a byte outside
    /// printable ASCII after it.
    #[error("the marker must start with a newline and hold only printable ASCII after it")]
    Marker,
    /// [`ReplyGrammar::choices`] is empty, or a choice is empty or not printable ASCII.
    #[error("a grammar needs at least one choice, each non-empty printable ASCII")]
    Choices,
    /// [`ReplyGrammar::max_reasoning`] is 0.
    #[error("max_reasoning must be at least 1")]
    Reasoning,
}

/// A reply the grammar accepted, taken apart.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Parsed {
    /// The free text before the marker.
    pub reasoning: String,
    /// Index of the answer in [`ReplyGrammar::choices`].
    pub choice: usize,
}

fn printable(b: u8) -> bool {
    (0x20..=0x7e).contains(&b)
}

impl ReplyGrammar {
    /// Checks the grammar can be followed.
    pub fn validate(&self) -> Result<(), GrammarError> {
        let m = self.marker.as_bytes();
        if m.first() != Some(&b'\n') || !m[1..].iter().all(|&b| printable(b)) {
            return Err(GrammarError::Marker);
        }
        if self.choices.is_empty() || self.choices.iter().any(|c| c.is_empty() || !c.bytes().all(printable)) {
            return Err(GrammarError::Choices);
        }
        if self.max_reasoning == 0 {
            return Err(GrammarError::Reasoning);
        }
        Ok(())
    }

    /// The full text that ends a reply with choice `i`.
    fn tail(&self, i: usize) -> String {
        format!("{}{}", self.marker, self.choices[i])
    }

    /// Whether `text` is a whole reply of this grammar, and if so its parts.
    pub fn parse(&self, text: &str) -> Option<Parsed> {
        let mut m = Matcher::new(self);
        m.push(text.as_bytes()).then_some(())?;
        m.parsed()
    }

    /// llama.cpp's GBNF for this grammar (the `grammar` field of its completion requests).
    pub fn gbnf(&self) -> String {
        let lit = |s: &str| format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n"));
        let choices: Vec<String> = self.choices.iter().map(|c| lit(c)).collect();
        format!(
            "root ::= reasoning {} answer\nreasoning ::= [ -~]{{1,{}}}\nanswer ::= {}\n",
            lit(&self.marker),
            self.max_reasoning,
            choices.join(" | ")
        )
    }

    /// A strict JSON schema for the same reply as `{"reasoning": ..., "action": ...}`.
    pub fn json_schema(&self) -> serde_json::Value {
        serde_json::json!({
            "type": "object",
            "properties": {
                "reasoning": { "type": "string", "maxLength": self.max_reasoning },
                "action": { "type": "string", "enum": self.choices },
            },
            "required": ["reasoning", "action"],
            "additionalProperties": false,
        })
    }

    /// A reply in the JSON schema's form, taken apart (the reasoning's newlines and characters
    /// outside printable ASCII make it invalid, as in the text form).
    pub fn parse_json(&self, text: &str) -> Option<Parsed> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Reply {
            reasoning: String,
            action: String,
        }
        let r: Reply = serde_json::from_str(text.trim()).ok()?;
        let choice = self.choices.iter().position(|c| *c == r.action)?;
        let ok = !r.reasoning.is_empty() && r.reasoning.len() <= self.max_reasoning && r.reasoning.bytes().all(printable);
        ok.then_some(Parsed { reasoning: r.reasoning, choice })
    }

    /// The reply in text form for a parse (what the text grammar would have produced).
    pub fn render(&self, p: &Parsed) -> String {
        format!("{}{}", p.reasoning, self.tail(p.choice))
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
enum State {
    /// In the reasoning, `len` bytes so far.
    Reasoning { len: usize },
    /// In the tail: `at` bytes of it matched, by the choices still possible.
    Tail { at: usize },
}

/// Follows one reply through a grammar.
#[derive(Clone, Debug)]
pub struct Matcher<'g> {
    grammar: &'g ReplyGrammar,
    state: State,
    reasoning: Vec<u8>,
    /// Choices whose tail still agrees with what was matched.
    alive: Vec<usize>,
}

impl<'g> Matcher<'g> {
    /// At the start of a reply: in the reasoning, every choice still possible.
    pub fn new(grammar: &'g ReplyGrammar) -> Self {
        Matcher { grammar, state: State::Reasoning { len: 0 }, reasoning: Vec::new(), alive: (0..grammar.choices.len()).collect() }
    }

    /// Whether `bytes` may come next; on `true` they are taken, on `false` nothing changes.
    pub fn push(&mut self, bytes: &[u8]) -> bool {
        let mut next = self.clone();
        for &b in bytes {
            if !next.step(b) {
                return false;
            }
        }
        *self = next;
        true
    }

    /// Whether `bytes` may come next, without taking them.
    pub fn accepts(&self, bytes: &[u8]) -> bool {
        self.clone().push(bytes)
    }

    fn step(&mut self, b: u8) -> bool {
        match self.state {
            State::Reasoning { len } => {
                if b == b'\n' {
                    if len == 0 {
                        return false;
                    }
                    self.state = State::Tail { at: 1 };
                    true
                } else if printable(b) && len < self.grammar.max_reasoning {
                    self.reasoning.push(b);
                    self.state = State::Reasoning { len: len + 1 };
                    true
                } else {
                    false
                }
            }
            State::Tail { at } => {
                let g = self.grammar;
                let alive: Vec<usize> = self.alive.iter().copied().filter(|&i| g.tail(i).as_bytes().get(at) == Some(&b)).collect();
                if alive.is_empty() {
                    return false;
                }
                self.alive = alive;
                self.state = State::Tail { at: at + 1 };
                true
            }
        }
    }

    /// The reply is complete (one choice matched whole).
    pub fn complete(&self) -> bool {
        self.finished_choice().is_some()
    }

    /// The reply may not continue: complete, and no longer choice extends it.
    pub fn closed(&self) -> bool {
        match self.state {
            State::Reasoning { .. } => false,
            State::Tail { at } => self.complete() && self.alive.iter().all(|&i| self.grammar.tail(i).len() == at),
        }
    }

    /// In the reasoning and at its length limit: only the newline may follow.
    pub fn reasoning_full(&self) -> bool {
        matches!(self.state, State::Reasoning { len } if len >= self.grammar.max_reasoning)
    }

    /// Still in the free reasoning.
    pub fn in_reasoning(&self) -> bool {
        matches!(self.state, State::Reasoning { .. })
    }

    fn finished_choice(&self) -> Option<usize> {
        match self.state {
            State::Tail { at } => self.alive.iter().copied().find(|&i| self.grammar.tail(i).len() == at),
            State::Reasoning { .. } => None,
        }
    }

    /// The bytes every way on agrees on, from here (empty in the reasoning or when the choices
    /// diverge): a decoder can feed them at once instead of sampling them one by one.
    pub fn forced(&self) -> Vec<u8> {
        let State::Tail { at } = self.state else { return Vec::new() };
        if self.complete() {
            return Vec::new();
        }
        let tails: Vec<String> = self.alive.iter().map(|&i| self.grammar.tail(i)).collect();
        let mut out = Vec::new();
        let mut k = at;
        loop {
            let next: Vec<Option<u8>> = tails.iter().map(|t| t.as_bytes().get(k).copied()).collect();
            match next.first().copied().flatten() {
                Some(b) if next.iter().all(|n| *n == Some(b)) => {
                    out.push(b);
                    k += 1;
                }
                _ => return out,
            }
        }
    }

    /// The reasoning and the answer, once the reply is complete.
    pub fn parsed(&self) -> Option<Parsed> {
        let choice = self.finished_choice()?;
        Some(Parsed { reasoning: String::from_utf8(self.reasoning.clone()).ok()?, choice })
    }
}

/// Per-token facts about a vocabulary that make the mask cheap: each token's bytes, and
/// whether they are plain reasoning (printable ASCII, no newline).
pub struct TokenTable {
    bytes: Vec<Vec<u8>>,
    plain: Vec<bool>,
    /// Tokens that are never text (control tokens): never allowed by a grammar.
    special: Vec<bool>,
}

impl TokenTable {
    /// `tokens[i]` is token `i`'s bytes, `special[i]` whether it is a control token.
    pub fn new(tokens: Vec<Vec<u8>>, special: Vec<bool>) -> Self {
        let plain = tokens.iter().map(|t| !t.is_empty() && t.iter().all(|&b| printable(b))).collect();
        TokenTable { bytes: tokens, plain, special }
    }

    /// Tokens in the vocabulary.
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    /// Whether the vocabulary has no tokens.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// Token `token`'s bytes (panics if it is not in the vocabulary).
    pub fn bytes(&self, token: usize) -> &[u8] {
        &self.bytes[token]
    }

    /// Sets `allowed[t]` for every token `t` the matcher accepts next.
    pub fn mask(&self, m: &Matcher, allowed: &mut [bool]) {
        let room = match m.state {
            State::Reasoning { len } => Some(m.grammar.max_reasoning - len.min(m.grammar.max_reasoning)),
            State::Tail { .. } => None,
        };
        for (t, a) in allowed.iter_mut().enumerate().take(self.bytes.len()) {
            *a = if self.special[t] || self.bytes[t].is_empty() {
                false
            } else if let (Some(room), true) = (room, self.plain[t]) {
                self.bytes[t].len() <= room
            } else {
                m.accepts(&self.bytes[t])
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn actions() -> ReplyGrammar {
        ReplyGrammar {
            max_reasoning: 40,
            marker: "\nAction: ".into(),
            choices: vec![
                "rotate_left".into(),
                "rotate_right".into(),
                "stop_and_predict => Answer: yes".into(),
                "stop_and_predict => Answer: no".into(),
            ],
        }
    }

    #[test]
    fn replies_of_the_grammar_parse_and_others_do_not() {
        let g = actions();
        g.validate().unwrap();
        assert_eq!(
            g.parse("The laptop could hide it.\nAction: rotate_right"),
            Some(Parsed { reasoning: "The laptop could hide it.".into(), choice: 1 })
        );
        assert_eq!(g.parse("Seen.\nAction: stop_and_predict => Answer: no").map(|p| p.choice), Some(3));
        for bad in [
            "\nAction: rotate_left",
            "ok\nAction: move_forward",
            "ok\nAction: rotate_left; rm -rf /",
            "ok\nAction: rotate",
            "a\u{1b}[31m\nAction: rotate_left",
            "x".repeat(41).as_str(),
        ] {
            assert_eq!(g.parse(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn the_forced_part_is_what_every_choice_shares() {
        let g = actions();
        let mut m = Matcher::new(&g);
        assert!(m.push(b"Thinking.\n"));
        assert_eq!(m.forced(), b"Action: ");
        assert!(m.push(b"Action: stop"));
        assert_eq!(m.forced(), b"_and_predict => Answer: ");
        assert!(m.push(b"_and_predict => Answer: y"));
        assert_eq!(m.forced(), b"es");
        assert!(m.push(b"es") && m.closed());
        assert_eq!(m.parsed().unwrap().choice, 2);
    }

    #[test]
    fn the_mask_allows_exactly_what_the_matcher_accepts() {
        let g = actions();
        let words: Vec<&[u8]> =
            vec![b"The", b" laptop", b".\n", b"\n", b"Action", b":", b" rotate", b"_left", b"_right", b"\xc3\xa9", b"\x1b", b"stop"];
        let table = TokenTable::new(words.iter().map(|w| w.to_vec()).collect(), vec![false; words.len()]);
        let mut m = Matcher::new(&g);
        let mut allowed = vec![false; table.len()];
        for step in [&b"The"[..], b" laptop", b".\n"] {
            table.mask(&m, &mut allowed);
            for (t, &a) in allowed.iter().enumerate() {
                assert_eq!(a, m.accepts(table.bytes(t)), "token {t} at {step:?}");
            }
            assert!(m.push(step));
        }
        table.mask(&m, &mut allowed);
        assert_eq!(allowed.iter().filter(|a| **a).count(), 1, "only `Action` after the newline");
    }

    #[test]
    fn gbnf_and_json_schema_describe_the_same_replies() {
        let g = actions();
        let gbnf = g.gbnf();
        assert!(gbnf.contains("root ::= reasoning \"\\nAction: \" answer") && gbnf.contains("[ -~]{1,40}"), "{gbnf}");
        assert!(gbnf.contains("\"stop_and_predict => Answer: yes\""), "{gbnf}");
        let p = g.parse_json(r#"{"reasoning": "Nothing could hide it.", "action": "stop_and_predict => Answer: no"}"#).unwrap();
        assert_eq!(p.choice, 3);
        assert_eq!(g.render(&p), "Nothing could hide it.\nAction: stop_and_predict => Answer: no");
        assert_eq!(g.parse_json(r#"{"reasoning": "x", "action": "move_forward"}"#), None);
        assert_eq!(g.parse_json(r#"{"reasoning": "a\nb", "action": "rotate_left"}"#), None);
    }
}
