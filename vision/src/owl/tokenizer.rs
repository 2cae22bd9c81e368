//! CLIP's byte-level BPE tokenizer (Radford et al. 2021), as OWL-ViT's text tower reads it.
//!
//! A port of `SimpleTokenizer` from OpenAI's CLIP / open_clip: byte -> unicode mapping, the
//! pre-tokenising regex, greedy lowest-rank merges, `<start_of_text>` = 49406 and
//! `<end_of_text>` = 49407, sequences padded with 0 to 16 tokens. The merges come from
//! `bpe_simple_vocab_16e6.txt.gz`, which scripts/setup.sh extracts from the open_clip_torch wheel.
//! Unlike open_clip, text is not passed through `ftfy` (mojibake repair); object names need none.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use regex::Regex;

use crate::error::VisionError;

/// Id of CLIP's `<start_of_text>` token, put before every prompt.
pub const START_OF_TEXT: i64 = 49406;
/// Id of CLIP's `<end_of_text>` token, put after every prompt.
pub const END_OF_TEXT: i64 = 49407;
/// OWL-ViT's text context: 16 tokens including start and end.
pub const CONTEXT_LENGTH: usize = 16;
/// The vocabulary file's name, as open_clip ships it.
pub const VOCAB_FILE: &str = "bpe_simple_vocab_16e6.txt.gz";
/// Environment variable naming the vocabulary file explicitly.
pub const VOCAB_ENV: &str = "ROEP_CLIP_VOCAB";
// open_clip keeps lines 1 ..= 49152-256-2 of the merges file: 48894 merges, 49408 ids in all.
const N_MERGES: usize = 49152 - 256 - 2;

/// CLIP's tokenizer: text -> BPE token ids.
pub struct ClipTokenizer {
    encoder: HashMap<String, i64>,
    ranks: HashMap<(String, String), usize>,
    byte_encoder: [char; 256],
    pattern: Regex,
}

/// GPT-2's reversible byte -> printable-unicode table, in its insertion order.
fn bytes_to_unicode() -> Vec<(u8, char)> {
    let mut bs: Vec<u32> = (b'!' as u32..=b'~' as u32).chain(0xA1..=0xAC).chain(0xAE..=0xFF).collect();
    let mut cs = bs.clone();
    let mut n = 0;
    for b in 0..256u32 {
        if !bs.contains(&b) {
            bs.push(b);
            cs.push(256 + n);
            n += 1;
        }
    }
    bs.into_iter().zip(cs).map(|(b, c)| (b as u8, char::from_u32(c).unwrap_or('?'))).collect()
}

impl ClipTokenizer {
    /// The tokenizer from the gzipped merges file.
    pub fn from_file(path: &Path) -> Result<Self, VisionError> {
        let err = |reason: String| VisionError::Vocabulary { path: path.into(), reason };
        let file = std::fs::File::open(path).map_err(|e| err(format!("cannot open it: {e}")))?;
        let mut text = String::new();
        flate2::read::GzDecoder::new(file).read_to_string(&mut text).map_err(|e| err(format!("not a gzipped UTF-8 text file: {e}")))?;
        Self::from_merges(&text).map_err(err)
    }

    /// The tokenizer from the merges file's text (first line is a header).
    pub fn from_merges(text: &str) -> Result<Self, String> {
        let merges: Vec<(String, String)> = text
            .split('\n')
            .skip(1)
            .take(N_MERGES)
            .map(|l| {
                let mut it = l.split_whitespace();
                match (it.next(), it.next(), it.next()) {
                    (Some(a), Some(b), None) => Ok((a.to_string(), b.to_string())),
                    _ => Err(format!("malformed merge line {l:?}")),
                }
            })
            .collect::<Result<_, _>>()?;
        if merges.len() != N_MERGES {
            return Err(format!("expected {N_MERGES} merges, found {}", merges.len()));
        }
        let table = bytes_to_unicode();
        let mut byte_encoder = ['\0'; 256];
        for (b, c) in &table {
            byte_encoder[*b as usize] = *c;
        }
        let mut vocab: Vec<String> = table.iter().map(|(_, c)| c.to_string()).collect();
        vocab.extend(table.iter().map(|(_, c)| format!("{c}</w>")));
        vocab.extend(merges.iter().map(|(a, b)| format!("{a}{b}")));
        vocab.push("<start_of_text>".into());
        vocab.push("<end_of_text>".into());
        let encoder: HashMap<String, i64> = vocab.into_iter().enumerate().map(|(i, t)| (t, i as i64)).collect();
        let ranks = merges.into_iter().enumerate().map(|(i, m)| (m, i)).collect();
        let pattern = Regex::new(r"(?i)<start_of_text>|<end_of_text>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|[^\s\p{L}\p{N}]+")
            .map_err(|e| format!("internal regex error: {e}"))?;
        Ok(ClipTokenizer { encoder, ranks, byte_encoder, pattern })
    }

    /// The vocabulary file: `$ROEP_CLIP_VOCAB`, else `DIR/bpe_simple_vocab_16e6.txt.gz` for the
    /// model directory, else `.cache/clip/` under the working directory or one of its ancestors.
    pub fn locate(model_dir: Option<&Path>) -> Result<PathBuf, VisionError> {
        if let Some(p) = std::env::var_os(VOCAB_ENV).filter(|p| !p.is_empty()) {
            return Ok(PathBuf::from(p));
        }
        let mut tried = Vec::new();
        if let Some(d) = model_dir {
            tried.push(d.join(VOCAB_FILE));
        }
        tried.extend(crate::runtime::search_roots().into_iter().map(|r| r.join(".cache").join("clip").join(VOCAB_FILE)));
        if let Some(p) = tried.iter().find(|p| p.is_file()) {
            return Ok(p.clone());
        }
        Err(VisionError::Vocabulary {
            path: tried.first().cloned().unwrap_or_else(|| PathBuf::from(VOCAB_FILE)),
            reason: format!("not found (tried {})", tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")),
        })
    }

    /// BPE token ids of `text`, without start/end tokens. Text is lower-cased and its
    /// whitespace collapsed, as open_clip's default `lower` cleaning does.
    pub fn encode(&self, text: &str) -> Vec<i64> {
        let clean = unescape_html(text).split_whitespace().collect::<Vec<_>>().join(" ").to_lowercase();
        let mut ids = Vec::new();
        for m in self.pattern.find_iter(&clean) {
            let piece = m.as_str();
            if let Some(&id) = (piece == "<start_of_text>" || piece == "<end_of_text>").then(|| self.encoder.get(piece)).flatten() {
                ids.push(id);
                continue;
            }
            let mapped: String = piece.bytes().map(|b| self.byte_encoder[b as usize]).collect();
            for tok in self.bpe(&mapped) {
                // Every BPE output is in the vocabulary by construction (bytes and merges are).
                if let Some(&id) = self.encoder.get(&tok) {
                    ids.push(id);
                }
            }
        }
        ids
    }

    /// Start + tokens + end, cut to `context` (keeping the end token) and padded with 0, with
    /// its attention mask (1 for real tokens), as OWL-ViT's processor produces.
    pub fn tokenize(&self, text: &str, context: usize) -> (Vec<i64>, Vec<i64>) {
        let mut ids = vec![START_OF_TEXT];
        ids.extend(self.encode(text));
        ids.push(END_OF_TEXT);
        if ids.len() > context {
            ids.truncate(context);
            if let Some(last) = ids.last_mut() {
                *last = END_OF_TEXT;
            }
        }
        let mut mask = vec![1; ids.len()];
        ids.resize(context, 0);
        mask.resize(context, 0);
        (ids, mask)
    }

    /// Greedy merging of the lowest-ranked adjacent pair until none is in the merge table.
    fn bpe(&self, token: &str) -> Vec<String> {
        let chars: Vec<char> = token.chars().collect();
        let Some((last, init)) = chars.split_last() else {
            return Vec::new();
        };
        let mut word: Vec<String> = init.iter().map(|c| c.to_string()).collect();
        word.push(format!("{last}</w>"));
        while word.len() > 1 {
            let best =
                word.windows(2).enumerate().filter_map(|(i, w)| self.ranks.get(&(w[0].clone(), w[1].clone())).map(|r| (*r, i))).min();
            let Some((_, i)) = best else { break };
            let (first, second) = (word[i].clone(), word[i + 1].clone());
            let mut merged = Vec::with_capacity(word.len());
            let mut j = 0;
            while j < word.len() {
                if j + 1 < word.len() && word[j] == first && word[j + 1] == second {
                    merged.push(format!("{first}{second}"));
                    j += 2;
                } else {
                    merged.push(word[j].clone());
                    j += 1;
                }
            }
            word = merged;
        }
        word
    }
}

/// The few HTML entities open_clip's `html.unescape` would turn up in object names.
fn unescape_html(text: &str) -> String {
    text.replace("&quot;", "\"").replace("&#39;", "'").replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tokenizer() -> &'static ClipTokenizer {
        static T: std::sync::OnceLock<ClipTokenizer> = std::sync::OnceLock::new();
        T.get_or_init(|| {
            let path = ClipTokenizer::locate(None).expect("CLIP vocabulary (run scripts/setup.sh)");
            ClipTokenizer::from_file(&path).expect("vocabulary loads")
        })
    }

    proptest::proptest! {
        #[test]
        fn any_text_gives_a_well_formed_sequence(text in "\\PC{0,60}") {
            let (ids, mask) = tokenizer().tokenize(&text, CONTEXT_LENGTH);
            let n = mask.iter().filter(|&&m| m == 1).count();
            proptest::prop_assert_eq!(ids.len(), CONTEXT_LENGTH);
            proptest::prop_assert!(n >= 2 && mask[..n].iter().all(|&m| m == 1));
            proptest::prop_assert_eq!(ids[0], START_OF_TEXT);
            proptest::prop_assert_eq!(ids[n - 1], END_OF_TEXT);
            proptest::prop_assert!(ids[1..n - 1].iter().all(|&i| (0..START_OF_TEXT).contains(&i)));
            proptest::prop_assert!(ids[n..].iter().all(|&i| i == 0));
        }
    }

    /// Reference ids from open_clip 4.3.0's `SimpleTokenizer().encode(text, add_special_tokens=True)`
    /// (Python, with the wheel's own bpe_simple_vocab_16e6.txt.gz; ftfy 6.3.1, regex 2026.12.10).
    const REFERENCE: &[(&str, &[i64])] = &[
        ("a photo of a mug", &[49406, 320, 1125, 539, 320, 9722, 49407]),
        ("a photo of a bank card", &[49406, 320, 1125, 539, 320, 2723, 2601, 49407]),
        ("a photo of a Rubik's cube", &[49406, 320, 1125, 539, 320, 27856, 330, 568, 11353, 49407]),
        ("a photo of a USB stick", &[49406, 320, 1125, 539, 320, 10281, 4987, 49407]),
        ("a photo of an 8-ball", &[49406, 320, 1125, 539, 550, 279, 268, 1069, 49407]),
        ("  A   photo of  a toothbrush!! ", &[49406, 320, 1125, 539, 320, 36841, 748, 49407]),
        ("a photo of a café", &[49406, 320, 1125, 539, 320, 15304, 49407]),
        ("a photo of a hairdryer", &[49406, 320, 1125, 539, 320, 4658, 24425, 49407]),
        ("a photo of a 3.5mm jack", &[49406, 320, 1125, 539, 320, 274, 269, 276, 2848, 3267, 49407]),
    ];

    #[test]
    fn token_ids_match_open_clip() {
        let t = tokenizer();
        for (text, want) in REFERENCE {
            let (ids, mask) = t.tokenize(text, CONTEXT_LENGTH);
            assert_eq!(&ids[..want.len()], *want, "{text:?}");
            assert!(ids[want.len()..].iter().all(|&i| i == 0), "{text:?} pads with 0");
            assert_eq!(mask.iter().sum::<i64>() as usize, want.len(), "{text:?}");
            assert_eq!(ids.len(), CONTEXT_LENGTH);
        }
    }

    #[test]
    fn long_text_is_cut_to_the_context_keeping_the_end_token() {
        // open_clip's ids for this text are 19 long; `tokenize(.., context_length=16)` keeps the
        // first 16 and sets the last to <end_of_text>.
        let t = tokenizer();
        let (ids, mask) =
            t.tokenize("a photo of a very small red and white striped ceramic coffee mug with a chipped handle", CONTEXT_LENGTH);
        let want = [49406, 320, 1125, 539, 320, 1070, 2442, 736, 537, 1579, 22192, 15112, 2453, 9722, 593, 49407];
        assert_eq!(ids, want);
        assert!(mask.iter().all(|&m| m == 1));
    }

    #[test]
    fn a_missing_or_corrupt_vocabulary_is_a_clear_error() {
        let err = ClipTokenizer::from_file(Path::new("/nonexistent/bpe.txt.gz")).err().expect("error");
        assert!(err.to_string().contains("/nonexistent/bpe.txt.gz") && err.to_string().contains("setup.sh"), "{err}");
        assert!(ClipTokenizer::from_merges("header\na b\n").is_err());
    }
}
