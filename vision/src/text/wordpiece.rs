//! BERT's uncased tokenizer (basic splitting, then WordPiece), for all-MiniLM-L6-v2.
//!
//! Queries are short English object names, so the basic step lowercases, drops accents of
//! Latin letters, and splits on whitespace and punctuation; WordPiece then takes the longest
//! vocabulary prefix, then `##`-continuations, and a word it cannot cover becomes `[UNK]`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::VisionError;

/// Longest word WordPiece tries to split (BERT's limit); longer ones are `[UNK]`.
const MAX_WORD_CHARS: usize = 100;

#[derive(Debug)]
/// BERT's uncased WordPiece tokenizer, built from a `vocab.txt`.
pub struct WordPiece {
    ids: HashMap<String, i64>,
    cls: i64,
    sep: i64,
    unk: i64,
}

impl WordPiece {
    /// Reads `vocab.txt`: one token per line, its id is its line number from 0.
    pub fn from_file(path: &Path) -> Result<Self, VisionError> {
        let text = std::fs::read_to_string(path).map_err(|e| bad(path, format!("cannot read it: {e}")))?;
        Self::from_vocab(&text).map_err(|reason| bad(path, reason))
    }

    /// The tokenizer from `vocab.txt`'s text; fails when it lacks the `[CLS]`, `[SEP]` or `[UNK]` token.
    pub fn from_vocab(text: &str) -> Result<Self, String> {
        let ids: HashMap<String, i64> = text.lines().enumerate().map(|(i, t)| (t.to_string(), i as i64)).collect();
        let get = |t: &str| ids.get(t).copied().ok_or_else(|| format!("no `{t}` token: is this a BERT vocab.txt?"));
        Ok(WordPiece { cls: get("[CLS]")?, sep: get("[SEP]")?, unk: get("[UNK]")?, ids })
    }

    /// `[CLS] tokens [SEP]` ids, at most `max_len` long (the middle is cut, the markers kept).
    pub fn encode(&self, text: &str, max_len: usize) -> Vec<i64> {
        let mut out = vec![self.cls];
        for word in basic_split(text) {
            self.word_pieces(&word, &mut out);
        }
        out.truncate(max_len.max(2) - 1);
        out.push(self.sep);
        out
    }

    fn word_pieces(&self, word: &str, out: &mut Vec<i64>) {
        let chars: Vec<char> = word.chars().collect();
        if chars.len() > MAX_WORD_CHARS {
            out.push(self.unk);
            return;
        }
        let mut pieces = Vec::new();
        let mut start = 0;
        while start < chars.len() {
            let mut end = chars.len();
            let mut found = None;
            while end > start {
                let mut piece: String = chars[start..end].iter().collect();
                if start > 0 {
                    piece.insert_str(0, "##");
                }
                if let Some(&id) = self.ids.get(&piece) {
                    found = Some(id);
                    break;
                }
                end -= 1;
            }
            match found {
                Some(id) => {
                    pieces.push(id);
                    start = end;
                }
                None => {
                    out.push(self.unk);
                    return;
                }
            }
        }
        out.extend(pieces);
    }
}

fn bad(path: &Path, reason: String) -> VisionError {
    VisionError::TextModel { path: PathBuf::from(path), reason }
}

/// Lowercased words and single punctuation characters.
fn basic_split(text: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut current = String::new();
    for c in text.chars().flat_map(char::to_lowercase).map(fold_accent) {
        if c.is_whitespace() || c.is_control() {
            if !current.is_empty() {
                words.push(std::mem::take(&mut current));
            }
        } else if is_punctuation(c) {
            if !current.is_empty() {
                words.push(std::mem::take(&mut current));
            }
            words.push(c.to_string());
        } else {
            current.push(c);
        }
    }
    if !current.is_empty() {
        words.push(current);
    }
    words
}

/// BERT counts every ASCII non-alphanumeric printable as punctuation, and Unicode's P* classes.
fn is_punctuation(c: char) -> bool {
    c.is_ascii_punctuation() || (!c.is_ascii() && !c.is_alphanumeric() && !c.is_whitespace())
}

/// The unaccented letter for the accented Latin-1 lowercase letters (what BERT's NFD + strip does).
fn fold_accent(c: char) -> char {
    match c {
        'à'..='å' => 'a',
        'ç' => 'c',
        'è'..='ë' => 'e',
        'ì'..='ï' => 'i',
        'ñ' => 'n',
        'ò'..='ö' | 'ø' => 'o',
        'ù'..='ü' => 'u',
        'ý' | 'ÿ' => 'y',
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toy() -> WordPiece {
        WordPiece::from_vocab("[PAD]\n[UNK]\n[CLS]\n[SEP]\nlap\n##top\ncard\n,\n?\ncafe\n").unwrap()
    }

    #[test]
    fn words_split_into_the_longest_pieces_and_unknown_words_are_unk() {
        let t = toy();
        assert_eq!(t.encode("Laptop, card?", 16), [2, 4, 5, 7, 6, 8, 3]);
        assert_eq!(t.encode("giraffe", 16), [2, 1, 3]);
        assert_eq!(t.encode("café", 16), [2, 9, 3]);
        assert_eq!(t.encode("card card card", 3), [2, 6, 3]);
    }

    #[test]
    fn a_vocabulary_without_markers_is_rejected() {
        assert!(WordPiece::from_vocab("a\nb\n").err().unwrap().contains("[CLS]"));
    }
}
