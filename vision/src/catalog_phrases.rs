//! The simulator's catalog as the phrase table of scene descriptions.

use roep_sim::Catalog;

use crate::description::Phrases;

impl Phrases for Catalog {
    fn phrase(&self, label: &str) -> Option<&str> {
        self.by_name(label).map(|o| o.phrase.as_str())
    }
    fn plural(&self, label: &str) -> Option<&str> {
        self.by_name(label).map(|o| o.plural.as_str())
    }
    fn canonical(&self, word: &str) -> Option<&str> {
        self.lookup(word).map(|o| o.name.as_str())
    }
}

#[cfg(test)]
mod tests {
    use crate::description::describe;
    use crate::detection::{BBox, Detection};
    use roep_sim::Catalog;

    fn det(label: &str, x: f32) -> Detection {
        Detection { label: label.into(), score: 0.9, bbox: Some(BBox::from_corners(x, 10.0, x + 10.0, 20.0)) }
    }

    #[test]
    fn describes_with_catalog_phrases_counts_and_order() {
        let c = Catalog::embedded();
        let text = describe(&[det("laptop", 200.0), det("pencil", 10.0), det("mug", 100.0), det("mug", 120.0)], c);
        assert!(text.contains("a pencil") && text.contains("two mugs") && text.contains("a laptop"), "{text}");
        assert!(text.find("pencil") < text.find("mugs") && text.find("mugs") < text.find("laptop"), "{text}");
        assert!(describe(&[det("bank card", 5.0)], c).contains("a bank card"));
    }
}
