//! Words to catalog objects: BERT's tokenizer, MiniLM sentence embeddings, and the vocabulary
//! that maps a query to an object or says it does not know the word.

pub mod minilm;
pub mod vocabulary;
pub mod wordpiece;

pub use minilm::TextEmbedder;
pub use vocabulary::{Resolution, Vocabulary};
