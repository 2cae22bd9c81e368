//! Detections -> the sentence the LLM reads: "I see a pencil, two mugs and a laptop."
//!
//! Objects are named by the catalog's phrases, counted, and listed left to right by the
//! centre of their leftmost box, so the same view always gives the same text.

use std::cmp::Ordering;
use std::collections::BTreeMap;

use crate::detection::Detection;

/// What the describer needs to know about the catalog. `roep_sim::catalog::Catalog` implements
/// it; [`PhraseTable`] is a small stand-alone one.
pub trait Phrases {
    /// The singular phrase with its article, e.g. `bank_card` -> "a bank card".
    fn phrase(&self, label: &str) -> Option<&str>;
    /// The plural phrase without a count, e.g. `bank_card` -> "bank cards".
    fn plural(&self, label: &str) -> Option<&str>;
    /// The catalog name for a name or synonym, e.g. "cellphone" -> `phone`.
    fn canonical(&self, word: &str) -> Option<&str>;
}

/// One catalog entry as [`PhraseTable`] holds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PhraseEntry {
    /// Catalog name that detections carry, e.g. `bank_card`.
    pub name: String,
    /// Singular phrase with its article, e.g. "a bank card".
    pub phrase: String,
    /// Plural phrase without a count, e.g. "bank cards".
    pub plural: String,
    /// Other words a detector may report for this object, e.g. "credit card"; matched ignoring case, `_` and extra spaces.
    pub synonyms: Vec<String>,
}

/// A list of catalog entries; names and synonyms match ignoring case, `_` and extra spaces.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PhraseTable {
    entries: Vec<PhraseEntry>,
}

impl PhraseTable {
    /// A table holding `entries`, looked up by exact catalog name.
    pub fn new(entries: Vec<PhraseEntry>) -> Self {
        PhraseTable { entries }
    }

    /// Adds an entry; `synonyms` are other words detectors may report for it.
    pub fn with(mut self, name: &str, phrase: &str, plural: &str, synonyms: &[&str]) -> Self {
        self.entries.push(PhraseEntry {
            name: name.into(),
            phrase: phrase.into(),
            plural: plural.into(),
            synonyms: synonyms.iter().map(|s| s.to_string()).collect(),
        });
        self
    }

    fn entry(&self, label: &str) -> Option<&PhraseEntry> {
        self.entries.iter().find(|e| e.name == label)
    }
}

fn normalise(word: &str) -> String {
    word.replace('_', " ").split_whitespace().collect::<Vec<_>>().join(" ").to_lowercase()
}

impl Phrases for PhraseTable {
    fn phrase(&self, label: &str) -> Option<&str> {
        self.entry(label).map(|e| e.phrase.as_str())
    }
    fn plural(&self, label: &str) -> Option<&str> {
        self.entry(label).map(|e| e.plural.as_str())
    }
    fn canonical(&self, word: &str) -> Option<&str> {
        let w = normalise(word);
        self.entries.iter().find(|e| normalise(&e.name) == w || e.synonyms.iter().any(|s| normalise(s) == w)).map(|e| e.name.as_str())
    }
}

/// The sentence for a view with nothing recognised in it.
pub const EMPTY_VIEW: &str = "I see nothing on the table.";

/// One kind of object in the view: its catalog name and how many were detected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneItem {
    /// Catalog name of this kind of object, with synonyms already merged into it.
    pub label: String,
    /// How many detections of this kind the view has (at least 1).
    pub count: usize,
}

/// The objects in the view, synonyms merged into catalog names, in left-to-right order of each
/// kind's leftmost box centre; kinds without a box come last; ties go by label.
pub fn scene_items(detections: &[Detection], phrases: &dyn Phrases) -> Vec<SceneItem> {
    // label -> (count, leftmost centre x)
    let mut groups: BTreeMap<String, (usize, Option<f32>)> = BTreeMap::new();
    for d in detections {
        let label = phrases.canonical(&d.label).map(str::to_owned).unwrap_or_else(|| d.label.clone());
        let x = d.bbox.map(|b| b.center().0).filter(|x| x.is_finite());
        let g = groups.entry(label).or_insert((0, None));
        g.0 += 1;
        g.1 = match (g.1, x) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
    }
    let mut items: Vec<(String, usize, Option<f32>)> = groups.into_iter().map(|(l, (c, x))| (l, c, x)).collect();
    items.sort_by(|a, b| {
        let by_x = match (a.2, b.2) {
            (Some(xa), Some(xb)) => xa.partial_cmp(&xb).unwrap_or(Ordering::Equal),
            (Some(_), None) => Ordering::Less,
            (None, Some(_)) => Ordering::Greater,
            (None, None) => Ordering::Equal,
        };
        by_x.then_with(|| a.0.cmp(&b.0))
    });
    items.into_iter().map(|(label, count, _)| SceneItem { label, count }).collect()
}

/// The scene description the LLM reads, e.g. "I see a pencil, two mugs and a laptop.",
/// or [`EMPTY_VIEW`] when there are no detections.
pub fn describe(detections: &[Detection], phrases: &dyn Phrases) -> String {
    let items = scene_items(detections, phrases);
    if items.is_empty() {
        return EMPTY_VIEW.to_string();
    }
    let parts: Vec<String> = items.iter().map(|it| item_phrase(it, phrases)).collect();
    format!("I see {}.", join_english(&parts))
}

fn item_phrase(item: &SceneItem, phrases: &dyn Phrases) -> String {
    let words = item.label.replace('_', " ");
    if item.count == 1 {
        phrases.phrase(&item.label).map(str::to_owned).unwrap_or_else(|| with_article(&words))
    } else {
        let plural = phrases.plural(&item.label).map(str::to_owned).unwrap_or_else(|| pluralise(&words));
        format!("{} {plural}", count_word(item.count))
    }
}

/// "a"/"an" by the first letter's sound, for labels the catalog does not know.
pub fn with_article(noun: &str) -> String {
    let first = noun.chars().next().map(|c| c.to_ascii_lowercase());
    let article = match first {
        Some('a' | 'e' | 'i' | 'o' | 'u') => "an",
        _ => "a",
    };
    format!("{article} {noun}")
}

/// English plural of the last word, for labels the catalog does not know (`box` -> `boxes`).
pub fn pluralise(noun: &str) -> String {
    let (head, last) = match noun.rfind(' ') {
        Some(i) => noun.split_at(i + 1),
        None => ("", noun),
    };
    let irregular = [("die", "dice"), ("knife", "knives"), ("leaf", "leaves"), ("mouse", "mice"), ("person", "people")];
    if let Some((_, p)) = irregular.iter().find(|(s, _)| *s == last) {
        return format!("{head}{p}");
    }
    let lower = last.to_lowercase();
    let plural = if ["s", "x", "z", "ch", "sh"].iter().any(|e| lower.ends_with(e)) {
        format!("{last}es")
    } else if lower.ends_with('y') && !lower.ends_with("ay") && !lower.ends_with("ey") && !lower.ends_with("oy") && !lower.ends_with("uy") {
        format!("{}ies", &last[..last.len() - 1])
    } else {
        format!("{last}s")
    };
    format!("{head}{plural}")
}

/// "two" .. "twelve", then digits.
pub fn count_word(n: usize) -> String {
    const WORDS: [&str; 13] = ["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve"];
    WORDS.get(n).map(|w| w.to_string()).unwrap_or_else(|| n.to_string())
}

/// "a", "a and b", "a, b and c".
fn join_english(parts: &[String]) -> String {
    match parts {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detection::BBox;

    fn table() -> PhraseTable {
        PhraseTable::default()
            .with("mug", "a mug", "mugs", &["cup", "coffee mug"])
            .with("apple", "an apple", "apples", &[])
            .with("bank_card", "a bank card", "bank cards", &["credit card"])
            .with("die", "a die", "dice", &["dice"])
            .with("laptop", "a laptop", "laptops", &["notebook computer"])
            .with("pencil", "a pencil", "pencils", &[])
    }

    fn det(label: &str, x: f32) -> Detection {
        Detection { label: label.into(), score: 0.9, bbox: Some(BBox::from_corners(x - 5.0, 0.0, x + 5.0, 10.0)) }
    }

    #[test]
    fn empty_view_has_its_own_sentence() {
        assert_eq!(describe(&[], &table()), "I see nothing on the table.");
    }

    #[test]
    fn single_objects_use_the_catalog_phrase_and_its_article() {
        assert_eq!(describe(&[det("apple", 10.0)], &table()), "I see an apple.");
        assert_eq!(describe(&[det("bank_card", 10.0)], &table()), "I see a bank card.");
    }

    #[test]
    fn duplicates_are_counted_with_the_catalog_plural() {
        let d = [det("mug", 10.0), det("die", 50.0), det("mug", 30.0), det("die", 60.0), det("die", 70.0)];
        assert_eq!(describe(&d, &table()), "I see two mugs and three dice.");
    }

    #[test]
    fn order_is_left_to_right_by_box_centre_regardless_of_input_order() {
        let d = [det("laptop", 300.0), det("pencil", 20.0), det("mug", 150.0), det("mug", 400.0)];
        assert_eq!(describe(&d, &table()), "I see a pencil, two mugs and a laptop.");
        let mut rev = d.to_vec();
        rev.reverse();
        assert_eq!(describe(&rev, &table()), "I see a pencil, two mugs and a laptop.");
    }

    #[test]
    fn ties_and_boxless_detections_are_ordered_by_label_after_boxed_ones() {
        let boxless = |l: &str| Detection { label: l.into(), score: 0.5, bbox: None };
        let d = [boxless("pencil"), det("mug", 10.0), det("laptop", 10.0), boxless("apple")];
        assert_eq!(describe(&d, &table()), "I see a laptop, a mug, an apple and a pencil.");
    }

    #[test]
    fn synonyms_are_merged_into_the_catalog_name() {
        let d = [det("cup", 10.0), det("Coffee_Mug", 20.0), det("credit card", 30.0)];
        assert_eq!(describe(&d, &table()), "I see two mugs and a bank card.");
        let items = scene_items(&d, &table());
        assert_eq!(items, vec![SceneItem { label: "mug".into(), count: 2 }, SceneItem { label: "bank_card".into(), count: 1 }]);
    }

    #[test]
    fn labels_unknown_to_the_catalog_get_a_derived_phrase() {
        let d = [det("orange", 1.0), det("glass_box", 2.0), det("glass_box", 3.0), det("toy_lorry", 4.0), det("toy_lorry", 5.0)];
        assert_eq!(describe(&d, &table()), "I see an orange, two glass boxes and two toy lorries.");
        assert_eq!(pluralise("key"), "keys");
        assert_eq!(count_word(13), "13");
    }
}
