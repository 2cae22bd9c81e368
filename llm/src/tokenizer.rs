//! The model's tokenizer, built from the GGUF metadata (`tokenizer.ggml.*`): a GPT-2 style
//! byte-level BPE. Encoding goes through the `tokenizers` crate; decoding maps tokens back to
//! raw bytes here so that streamed text is cut only on UTF-8 boundaries.

use crate::LlmError;
use candle_core::quantized::gguf_file::Value;
use std::collections::{HashMap, HashSet};
use tokenizers::models::bpe::BPE;
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::pre_tokenizers::digits::Digits;
use tokenizers::pre_tokenizers::sequence::Sequence;
use tokenizers::{AddedToken, PreTokenizerWrapper, Tokenizer};

// GGUF token types (llama.cpp's llama_token_type).
const TOKEN_TYPE_CONTROL: i32 = 3;
const TOKEN_TYPE_USER_DEFINED: i32 = 4;

/// Byte-level BPE tokenizer of a GGUF model.
pub struct GgufTokenizer {
    inner: Tokenizer,
    /// Raw bytes of each token (control tokens: their literal text).
    token_bytes: Vec<Vec<u8>>,
    tokens: Vec<String>,
    special: HashSet<u32>,
    end_of_generation: HashSet<u32>,
    bos: Option<u32>,
    eos: Option<u32>,
    add_bos: bool,
}

fn md<'a>(metadata: &'a HashMap<String, Value>, key: &str) -> Result<&'a Value, LlmError> {
    metadata.get(key).ok_or_else(|| LlmError::Tokenizer(format!("GGUF metadata has no `{key}`")))
}

fn strings(v: &Value, key: &str) -> Result<Vec<String>, LlmError> {
    let bad = |e: candle_core::Error| LlmError::Tokenizer(format!("`{key}`: {e}"));
    v.to_vec().map_err(bad)?.iter().map(|s| s.to_string().cloned().map_err(bad)).collect()
}

fn opt_u32(metadata: &HashMap<String, Value>, key: &str) -> Option<u32> {
    metadata.get(key).and_then(|v| v.to_u32().ok())
}

/// GPT-2's reversible map from bytes to printable characters (`bytes_to_unicode`).
fn byte_to_char() -> [char; 256] {
    let mut table = ['\0'; 256];
    let mut n = 0u32;
    for b in 0..=255u8 {
        let printable = matches!(b, b'!'..=b'~' | 0xA1..=0xAC | 0xAE..=0xFF);
        table[b as usize] = if printable {
            b as char
        } else {
            n += 1;
            char::from_u32(255 + n).unwrap_or('\0')
        };
    }
    table
}

impl GgufTokenizer {
    /// Builds the tokenizer from a GGUF file's metadata.
    pub fn from_gguf_metadata(metadata: &HashMap<String, Value>) -> Result<Self, LlmError> {
        let model = md(metadata, "tokenizer.ggml.model")?.to_string().map_err(|e| LlmError::Tokenizer(e.to_string()))?;
        if model != "gpt2" {
            return Err(LlmError::Tokenizer(format!("tokenizer model `{model}` is not supported (only byte-level BPE, `gpt2`)")));
        }
        let tokens = strings(md(metadata, "tokenizer.ggml.tokens")?, "tokenizer.ggml.tokens")?;
        let merges = strings(md(metadata, "tokenizer.ggml.merges")?, "tokenizer.ggml.merges")?;
        let types: Vec<i32> = match metadata.get("tokenizer.ggml.token_type") {
            Some(v) => v.to_vec().map_err(|e| LlmError::Tokenizer(e.to_string()))?.iter().map(|t| t.to_i32().unwrap_or(1)).collect(),
            None => vec![1; tokens.len()],
        };
        let pre = metadata.get("tokenizer.ggml.pre").and_then(|v| v.to_string().ok()).cloned().unwrap_or_default();

        let vocab: tokenizers::models::bpe::Vocab = tokens.iter().enumerate().map(|(i, t)| (t.clone(), i as u32)).collect();
        let merges: Vec<(String, String)> = merges
            .iter()
            .map(|m| {
                m.split_once(' ')
                    .map(|(a, b)| (a.to_string(), b.to_string()))
                    .ok_or_else(|| LlmError::Tokenizer(format!("merge `{m}` has no space")))
            })
            .collect::<Result<_, _>>()?;
        let bpe = BPE::builder().vocab_and_merges(vocab, merges).build().map_err(|e| LlmError::Tokenizer(format!("building BPE: {e}")))?;
        let mut inner = Tokenizer::new(bpe);
        // llama.cpp's `smollm` pre-tokenizer: each digit alone, then GPT-2's regex.
        let mut pre_tokenizers: Vec<PreTokenizerWrapper> = Vec::new();
        match pre.as_str() {
            "smollm" | "" => pre_tokenizers.push(Digits::new(true).into()),
            "gpt2" | "gpt-2" | "default" => {}
            other => tracing::warn!(pre = other, "unknown GGUF pre-tokenizer; using GPT-2's, token ids may differ from llama.cpp"),
        }
        pre_tokenizers.push(ByteLevel::new(false, false, true).into());
        inner.with_pre_tokenizer(Some(Sequence::new(pre_tokenizers)));

        let mut special = HashSet::new();
        let mut added = Vec::new();
        for (id, t) in types.iter().enumerate() {
            if *t == TOKEN_TYPE_CONTROL || *t == TOKEN_TYPE_USER_DEFINED {
                special.insert(id as u32);
                added.push(AddedToken::from(tokens[id].clone(), true));
            }
        }
        inner.add_special_tokens(&added);

        let mut char_to_byte = HashMap::new();
        for (b, c) in byte_to_char().iter().enumerate() {
            char_to_byte.insert(*c, b as u8);
        }
        let token_bytes = tokens
            .iter()
            .enumerate()
            .map(|(id, t)| {
                if special.contains(&(id as u32)) {
                    t.as_bytes().to_vec()
                } else {
                    t.chars().map(|c| char_to_byte.get(&c).copied().unwrap_or(b'?')).collect()
                }
            })
            .collect();

        let bos = opt_u32(metadata, "tokenizer.ggml.bos_token_id");
        let eos = opt_u32(metadata, "tokenizer.ggml.eos_token_id");
        let add_bos = metadata.get("tokenizer.ggml.add_bos_token").and_then(|v| v.to_bool().ok()).unwrap_or(false);
        // Like llama.cpp's end-of-generation set: EOS, EOT and the usual end-of-turn tokens.
        let mut end_of_generation: HashSet<u32> = eos.into_iter().collect();
        end_of_generation.extend(opt_u32(metadata, "tokenizer.ggml.eot_token_id"));
        for name in ["<|im_end|>", "<|endoftext|>", "<|eot_id|>", "<|end|>", "</s>"] {
            if let Some(i) = tokens.iter().position(|t| t == name) {
                if special.contains(&(i as u32)) {
                    end_of_generation.insert(i as u32);
                }
            }
        }
        Ok(Self { inner, token_bytes, tokens, special, end_of_generation, bos, eos, add_bos })
    }

    /// Token ids of `text`. Special tokens written in the text (`<|im_start|>`) become their
    /// ids, as the chat template needs; no BOS is added here.
    pub fn encode(&self, text: &str) -> Result<Vec<u32>, LlmError> {
        let enc = self.inner.encode(text, false).map_err(|e| LlmError::Tokenizer(format!("encoding: {e}")))?;
        Ok(enc.get_ids().to_vec())
    }

    /// Ids of a whole prompt: BOS first when the model asks for it.
    pub fn encode_prompt(&self, text: &str) -> Result<Vec<u32>, LlmError> {
        let mut ids = Vec::new();
        if self.add_bos {
            ids.extend(self.bos);
        }
        ids.extend(self.encode(text)?);
        Ok(ids)
    }

    /// Raw bytes of one token (may be part of a UTF-8 character); empty for unknown ids.
    pub fn token_bytes(&self, id: u32) -> &[u8] {
        self.token_bytes.get(id as usize).map(Vec::as_slice).unwrap_or(&[])
    }

    /// Text of a token sequence (invalid UTF-8 replaced by U+FFFD).
    pub fn decode(&self, ids: &[u32]) -> String {
        let bytes: Vec<u8> = ids.iter().flat_map(|&i| self.token_bytes(i).iter().copied()).collect();
        String::from_utf8_lossy(&bytes).into_owned()
    }

    /// The token's vocabulary entry as stored in the GGUF (`Ġthe` for " the").
    pub fn token_str(&self, id: u32) -> Option<&str> {
        self.tokens.get(id as usize).map(String::as_str)
    }

    pub fn token_id(&self, token: &str) -> Option<u32> {
        self.tokens.iter().position(|t| t == token).map(|i| i as u32)
    }

    pub fn vocab_size(&self) -> usize {
        self.tokens.len()
    }

    pub fn is_special(&self, id: u32) -> bool {
        self.special.contains(&id)
    }

    /// True for tokens that end the assistant's turn.
    pub fn is_end_of_generation(&self, id: u32) -> bool {
        self.end_of_generation.contains(&id)
    }

    pub fn bos_token(&self) -> Option<&str> {
        self.bos.and_then(|i| self.token_str(i))
    }

    pub fn eos_token(&self) -> Option<&str> {
        self.eos.and_then(|i| self.token_str(i))
    }
}

/// Turns a stream of token bytes into text pieces that are always whole UTF-8 characters.
#[derive(Default)]
pub(crate) struct Utf8Stream {
    pending: Vec<u8>,
}

impl Utf8Stream {
    pub(crate) fn push(&mut self, bytes: &[u8]) -> String {
        self.pending.extend_from_slice(bytes);
        let mut out = String::new();
        loop {
            match std::str::from_utf8(&self.pending) {
                Ok(s) => {
                    out.push_str(s);
                    self.pending.clear();
                    return out;
                }
                Err(e) => {
                    let valid = e.valid_up_to();
                    // Safe: from_utf8 vouched for the first `valid` bytes.
                    out.push_str(std::str::from_utf8(&self.pending[..valid]).unwrap_or_default());
                    match e.error_len() {
                        // Incomplete character at the end: wait for the next token.
                        None => {
                            self.pending.drain(..valid);
                            return out;
                        }
                        Some(n) => {
                            out.push(char::REPLACEMENT_CHARACTER);
                            self.pending.drain(..valid + n);
                        }
                    }
                }
            }
        }
    }

    pub(crate) fn finish(&mut self) -> String {
        let s = String::from_utf8_lossy(&self.pending).into_owned();
        self.pending.clear();
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_table_is_a_bijection_with_gpt2_landmarks() {
        let t = byte_to_char();
        let set: HashSet<char> = t.iter().copied().collect();
        assert_eq!(set.len(), 256);
        assert_eq!(t[b' ' as usize], 'Ġ');
        assert_eq!(t[b'\n' as usize], 'Ċ');
        assert_eq!(t[b'a' as usize], 'a');
    }

    #[test]
    fn utf8_stream_waits_for_whole_characters() {
        let mut s = Utf8Stream::default();
        let e = "é".as_bytes();
        assert_eq!(s.push(&[b'a', e[0]]), "a");
        assert_eq!(s.push(&e[1..]), "é");
        assert_eq!(s.push(&[0xFF, b'b']), "\u{FFFD}b");
        assert_eq!(s.push(&[0xE2, 0x82]), "");
        assert_eq!(s.finish(), "\u{FFFD}");
    }
}
