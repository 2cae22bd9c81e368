//! Which catalog object a query means: by the catalog's own words first (name, phrase, plural,
//! synonyms), then by MiniLM similarity to those words, and "unknown" below a threshold, so
//! that "giraffe" is reported as a word roep does not know rather than guessed as a teddy bear.

use std::collections::HashMap;

use roep_sim::catalog::{Catalog, ObjectId};

use crate::error::VisionError;
use crate::text::minilm::{similarity, TextEmbedder};

/// Similarity a free word needs to stand for a catalog object. Measured on the catalog's words:
/// unrelated nouns reach at most 0.59 ("car" to "car key", "giraffe" to "stuffed animal"
/// 0.53), near-synonyms sit above 0.74 ("tennis ball" to "ball" 0.75, "toy bear" to "teddy
/// bear" 0.86); "pen" to "pencil" (0.67) stays unknown.
pub const DEFAULT_THRESHOLD: f32 = 0.7;

/// What a query resolved to.
#[derive(Debug, Clone, PartialEq)]
pub enum Resolution {
    /// One of the catalog's words for the object.
    Named {
        /// The catalog object the word names.
        object: ObjectId,
    },
    /// Close enough to `phrase`, a catalog word for `object`.
    Similar {
        /// The catalog object `phrase` belongs to.
        object: ObjectId,
        /// The catalog word most like the query, lowercased.
        phrase: String,
        /// Cosine similarity of the query's and `phrase`'s MiniLM embeddings, at least the threshold.
        similarity: f32,
    },
    /// Not a word roep knows; `closest` is the best catalog word and its similarity, if text
    /// embeddings were available.
    Unknown {
        /// The closest catalog object, its word and their similarity (below the threshold); `None` without an embedder.
        closest: Option<(ObjectId, String, f32)>,
    },
}

impl Resolution {
    /// The catalog object the query stands for, or `None` when it is unknown.
    pub fn object(&self) -> Option<ObjectId> {
        match self {
            Resolution::Named { object } | Resolution::Similar { object, .. } => Some(*object),
            Resolution::Unknown { .. } => None,
        }
    }
}

/// Resolves query words to catalog objects, by the catalog's own words and then by MiniLM similarity; results are cached per text.
pub struct Vocabulary<'c> {
    catalog: &'c Catalog,
    embedder: Option<TextEmbedder>,
    threshold: f32,
    /// Every catalog word with its object, and (once needed) its embedding.
    words: Vec<(String, ObjectId)>,
    embedded: Vec<Vec<f32>>,
    resolved: HashMap<String, Resolution>,
}

impl<'c> Vocabulary<'c> {
    /// Without an embedder only the catalog's own words resolve.
    pub fn new(catalog: &'c Catalog, embedder: Option<TextEmbedder>) -> Self {
        let mut words: Vec<(String, ObjectId)> = Vec::new();
        for o in catalog.objects() {
            for w in [o.name.replace('_', " "), o.noun().to_string(), o.plural.clone()].into_iter().chain(o.synonyms.iter().cloned()) {
                let w = w.to_lowercase();
                if !words.iter().any(|(x, id)| *x == w && *id == o.id) {
                    words.push((w, o.id));
                }
            }
        }
        Vocabulary { catalog, embedder, threshold: DEFAULT_THRESHOLD, words, embedded: Vec::new(), resolved: HashMap::new() }
    }

    /// The same vocabulary, with `threshold` as the similarity a free word needs (default [`DEFAULT_THRESHOLD`]).
    pub fn with_threshold(mut self, threshold: f32) -> Self {
        self.threshold = threshold;
        self
    }

    /// The similarity a free word needs to stand for a catalog object.
    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// The catalog whose objects queries resolve to.
    pub fn catalog(&self) -> &'c Catalog {
        self.catalog
    }

    /// The object `text` names, if any (results are cached per text).
    pub fn resolve(&mut self, text: &str) -> Result<Resolution, VisionError> {
        let key = text.trim().to_lowercase();
        if let Some(r) = self.resolved.get(&key) {
            return Ok(r.clone());
        }
        let r = self.resolve_uncached(&key)?;
        self.resolved.insert(key, r.clone());
        Ok(r)
    }

    fn resolve_uncached(&mut self, text: &str) -> Result<Resolution, VisionError> {
        if let Some(o) = self.catalog.lookup(text) {
            return Ok(Resolution::Named { object: o.id });
        }
        let Some(embedder) = self.embedder.as_mut() else {
            return Ok(Resolution::Unknown { closest: None });
        };
        if self.embedded.is_empty() {
            let words: Vec<&str> = self.words.iter().map(|(w, _)| w.as_str()).collect();
            self.embedded = embedder.embed(&words)?;
        }
        let q = embedder.embed(&[text])?.remove(0);
        let best = self.embedded.iter().enumerate().map(|(i, e)| (i, similarity(&q, e))).max_by(|a, b| a.1.total_cmp(&b.1));
        let Some((i, s)) = best else {
            return Ok(Resolution::Unknown { closest: None });
        };
        let (phrase, object) = self.words[i].clone();
        Ok(if s >= self.threshold {
            Resolution::Similar { object, phrase, similarity: s }
        } else {
            Resolution::Unknown { closest: Some((object, phrase, s)) }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::RuntimeOptions;

    fn name(c: &Catalog, r: &Resolution) -> Option<String> {
        r.object().map(|id| c.get(id).name.clone())
    }

    #[test]
    fn catalog_words_resolve_without_a_model() {
        let c = Catalog::embedded();
        let mut v = Vocabulary::new(c, None);
        assert_eq!(name(c, &v.resolve("Laptop Computer").unwrap()).as_deref(), Some("laptop"));
        assert_eq!(name(c, &v.resolve("bank card").unwrap()).as_deref(), Some("bank_card"));
        assert_eq!(v.resolve("giraffe").unwrap(), Resolution::Unknown { closest: None });
    }

    #[test]
    fn free_words_resolve_by_similarity_and_unrelated_ones_are_unknown() {
        // Needs scripts/setup.sh (MiniLM in .cache/minilm).
        let c = Catalog::embedded();
        let dir = TextEmbedder::locate().expect("setup exports MiniLM");
        let mut v = Vocabulary::new(c, Some(TextEmbedder::new(&dir, RuntimeOptions { threads: 1 }).unwrap()));
        for (word, object) in [("toy bear", "teddy_bear"), ("tennis ball", "baseball"), ("glass of wine", "wine"), ("apple fruit", "apple")]
        {
            let r = v.resolve(word).unwrap();
            assert!(matches!(r, Resolution::Similar { .. }), "{word}: {r:?}");
            assert_eq!(name(c, &r).as_deref(), Some(object), "{word}");
        }
        for word in ["giraffe", "car", "sofa", "dog"] {
            let r = v.resolve(word).unwrap();
            let Resolution::Unknown { closest: Some((_, _, s)) } = r else { panic!("{word}: {r:?}") };
            assert!(s < v.threshold(), "{word}: {s}");
        }
        assert!(matches!(v.resolve("laptop computer").unwrap(), Resolution::Named { .. }));
    }
}
