//! The one seam every detector implements: an image and what to look for in, detections out.

use crate::detection::Detection;
use crate::error::VisionError;
use crate::image::RgbImage;

/// What to look for: the catalog name that detections will carry, and the words an
/// open-vocabulary model reads (by default the name with `_` as spaces: `bank_card` -> "bank card").
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Query {
    pub label: String,
    pub text: String,
}

impl Query {
    pub fn new(label: impl Into<String>) -> Self {
        let label = label.into();
        let text = label.replace('_', " ");
        Query { label, text }
    }

    /// A query whose detections are labelled `label` but whose model text is `text`
    /// (for example the catalog phrase "bank card" for `bank_card`).
    pub fn with_text(label: impl Into<String>, text: impl Into<String>) -> Self {
        Query {
            label: label.into(),
            text: text.into(),
        }
    }

    /// Queries from a comma-separated list such as `"mug, laptop,eraser"`; empty items are dropped.
    pub fn parse_list(list: &str) -> Vec<Query> {
        list.split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(Query::new)
            .collect()
    }
}

/// A detector: ground truth from the simulator, an ONNX model, a trained network.
pub trait Detector {
    /// Detections of the queried objects in `image`. Labels are the queries' `label`s.
    fn detect(
        &mut self,
        image: &RgbImage,
        queries: &[Query],
    ) -> Result<Vec<Detection>, VisionError>;
}

/// Rejects an empty query list or an empty query, which a detector cannot act on.
pub fn check_queries(queries: &[Query]) -> Result<(), VisionError> {
    if queries.is_empty() {
        return Err(VisionError::EmptyQueries);
    }
    match queries
        .iter()
        .position(|q| q.label.trim().is_empty() || q.text.trim().is_empty())
    {
        Some(index) => Err(VisionError::EmptyQuery { index }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_text_replaces_underscores_and_lists_parse() {
        assert_eq!(Query::new("bank_card").text, "bank card");
        let qs = Query::parse_list(" mug,laptop, ,eraser ");
        assert_eq!(
            qs.iter().map(|q| q.label.as_str()).collect::<Vec<_>>(),
            ["mug", "laptop", "eraser"]
        );
    }

    #[test]
    fn empty_queries_are_rejected() {
        assert!(matches!(check_queries(&[]), Err(VisionError::EmptyQueries)));
        let qs = [Query::new("mug"), Query::with_text("x", " ")];
        assert!(matches!(
            check_queries(&qs),
            Err(VisionError::EmptyQuery { index: 1 })
        ));
        assert!(check_queries(&[Query::new("mug")]).is_ok());
    }
}
