//! The object catalog: every object a scene can hold, with its words, size and looks.
//!
//! The catalog ships as `data/catalog.toml` (embedded in the binary) and can be replaced by a
//! user's file. Loading validates every field against the thesis's size categories and reports
//! the file, line and field of the first problem.

use serde::Deserialize;
use std::fmt;
use std::path::Path;
use std::sync::OnceLock;
use toml::Spanned;

use crate::source::{line_of, SourceError};

/// The embedded catalog file.
pub const EMBEDDED_TOML: &str = include_str!("../data/catalog.toml");

/// Size category of table 5.1, ordered from smallest to largest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Category {
    /// At most 0.03 m high (a coin, a key).
    Small,
    /// Between 0.05 and 0.14 m high.
    Medium,
    /// At least 0.21 m high.
    Large,
}

impl Category {
    /// The three categories, largest first.
    pub const ALL: [Category; 3] = [Category::Large, Category::Medium, Category::Small];

    /// Capitalised name of the category, as table 5.1 writes it: "Large", "Medium" or "Small".
    pub fn name(self) -> &'static str {
        match self {
            Category::Large => "Large",
            Category::Medium => "Medium",
            Category::Small => "Small",
        }
    }

    /// Whether an object of this height (metres) belongs in the category (table 5.1's bounds).
    pub fn admits_height(self, h: f32) -> bool {
        match self {
            Category::Large => h >= 0.21,
            Category::Medium => (0.05..=0.14).contains(&h),
            Category::Small => h <= 0.03,
        }
    }

    fn bounds_text(self) -> &'static str {
        match self {
            Category::Large => "at least 0.21 m",
            Category::Medium => "between 0.05 and 0.14 m",
            Category::Small => "at most 0.03 m",
        }
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The collision primitive that stands for an object in occlusion tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// A cuboid of the object's size.
    Box,
    /// An upright elliptic-free cylinder: diameter max(width, depth), the object's height.
    Cylinder,
    /// A ball of diameter max(size).
    Sphere,
    /// A thin base slab (the keyboard) and an open lid standing at its back edge.
    Laptop,
}

/// Index of an object in its catalog. Only a `Catalog` hands these out, so an `ObjectId`
/// always names a real entry of the catalog it came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(transparent)]
pub struct ObjectId(u16);

impl ObjectId {
    /// Position of the object in its catalog, from 0.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// One catalog entry.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ObjectSpec {
    /// The entry's index in its catalog.
    pub id: ObjectId,
    /// Identifier used in files, labels and traces, e.g. `bank_card`.
    pub name: String,
    /// Singular phrase with its article, as a scene description says it: "a bank card".
    pub phrase: String,
    /// Plural for counted descriptions: "bank cards".
    pub plural: String,
    /// Other words a person may use for it.
    pub synonyms: Vec<String>,
    /// Size category of table 5.1, checked against the height.
    pub category: Category,
    /// Width (x), depth (y), height (z) in metres at yaw 0.
    pub size: [f32; 3],
    /// Collision primitive used for occlusion tests.
    pub shape: Shape,
    /// Renderer's procedural model name.
    pub model: String,
    /// Main colour, sRGB.
    pub color: [u8; 3],
    /// What the renderer draws, in words, e.g. "a blue plastic pitcher with a spout and a handle".
    pub description: String,
    /// One of the thesis's 21 objects (table 5.1).
    pub thesis: bool,
}

impl ObjectSpec {
    /// Width along the object's x axis, metres.
    pub fn width(&self) -> f32 {
        self.size[0]
    }
    /// Depth along the object's y axis, metres.
    pub fn depth(&self) -> f32 {
        self.size[1]
    }
    /// Height (z) of the object standing on the table, metres.
    pub fn height(&self) -> f32 {
        self.size[2]
    }
    /// The phrase without its article: "bank card".
    pub fn noun(&self) -> &str {
        self.phrase.strip_prefix("a ").or_else(|| self.phrase.strip_prefix("an ")).unwrap_or(&self.phrase)
    }
    /// Radius of the smallest circle around the footprint, for placement without overlap.
    /// How far from the table centre the footprint reaches when the object stands at (x, y)
    /// turned by `yaw` (the box's farthest corner; a round object's rim).
    pub fn reach(&self, x: f32, y: f32, yaw: f32) -> f32 {
        match self.shape {
            Shape::Box | Shape::Laptop => {
                let (hw, hd) = (0.5 * self.width(), 0.5 * self.depth());
                let (s, c) = yaw.sin_cos();
                [(hw, hd), (hw, -hd), (-hw, hd), (-hw, -hd)]
                    .iter()
                    .map(|&(u, v)| (x + u * c - v * s).hypot(y + u * s + v * c))
                    .fold(0.0, f32::max)
            }
            Shape::Cylinder | Shape::Sphere => x.hypot(y) + self.footprint_radius(),
        }
    }

    /// Radius of the circle around the footprint's centre that holds it in every rotation
    /// (for a box, half its diagonal).
    pub fn footprint_radius(&self) -> f32 {
        match self.shape {
            Shape::Box | Shape::Laptop => 0.5 * (self.width().hypot(self.depth())),
            Shape::Cylinder => 0.5 * self.width().max(self.depth()),
            Shape::Sphere => 0.5 * self.size.iter().cloned().fold(0.0, f32::max),
        }
    }
}

/// Which objects a generator draws from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ObjectSet {
    /// Table 5.1's 21 objects, so results compare with the thesis.
    #[default]
    Thesis,
    /// Every catalog object, appendix A's demo objects included.
    All,
}

impl std::str::FromStr for ObjectSet {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "thesis" => Ok(ObjectSet::Thesis),
            "all" => Ok(ObjectSet::All),
            other => Err(format!("unknown object set `{other}`: expected `thesis` (table 5.1's 21) or `all`")),
        }
    }
}

/// The loaded, validated catalog.
#[derive(Debug, Clone)]
pub struct Catalog {
    objects: Vec<ObjectSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    object: Vec<Spanned<RawObject>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObject {
    name: Spanned<String>,
    phrase: Spanned<String>,
    plural: Spanned<String>,
    #[serde(default)]
    synonyms: Vec<Spanned<String>>,
    category: Category,
    size: Spanned<Vec<f32>>,
    shape: Shape,
    model: Spanned<String>,
    color: Spanned<String>,
    description: String,
    #[serde(default)]
    thesis: bool,
}

impl Catalog {
    /// The catalog shipped with roep, parsed once.
    pub fn embedded() -> &'static Catalog {
        static CATALOG: OnceLock<Catalog> = OnceLock::new();
        CATALOG.get_or_init(|| {
            Catalog::parse(EMBEDDED_TOML, "<embedded catalog.toml>")
                .unwrap_or_else(|e| panic!("the embedded catalog is invalid (a build defect): {e}"))
        })
    }

    /// Loads and validates a catalog file.
    pub fn load(path: &Path) -> Result<Catalog, SourceError> {
        let text = std::fs::read_to_string(path).map_err(|e| SourceError::io(path, e))?;
        Catalog::parse(&text, &path.display().to_string())
    }

    /// Parses and validates catalog text; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Catalog, SourceError> {
        let raw: RawFile = toml::from_str(text).map_err(|e| SourceError::toml(origin, text, &e))?;
        let err = |span: std::ops::Range<usize>, field: &str, expected: String| SourceError::Invalid {
            file: origin.to_string(),
            line: line_of(text, span.start),
            field: field.to_string(),
            expected,
        };
        if raw.object.is_empty() {
            return Err(err(0..0, "object", "at least one [[object]] table".into()));
        }
        let mut objects = Vec::with_capacity(raw.object.len());
        let mut seen = std::collections::HashMap::<String, usize>::new();
        for (i, entry) in raw.object.into_iter().enumerate() {
            let span = entry.span();
            let o = entry.into_inner();
            let name = o.name.get_ref();
            if name.is_empty() || !name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_') {
                return Err(err(o.name.span(), "name", format!("a lowercase identifier like `bank_card`, got `{name}`")));
            }
            if let Some(prev) = seen.insert(name.clone(), line_of(text, span.start)) {
                return Err(err(o.name.span(), "name", format!("a unique name; `{name}` is already defined on line {prev}")));
            }
            let phrase = o.phrase.get_ref();
            if !(phrase.starts_with("a ") || phrase.starts_with("an ")) {
                return Err(err(o.phrase.span(), "phrase", format!("a phrase with its article, like \"a bank card\", got \"{phrase}\"")));
            }
            if o.plural.get_ref().trim().is_empty() {
                return Err(err(o.plural.span(), "plural", "a non-empty plural".into()));
            }
            let size = o.size.get_ref();
            if size.len() != 3 || size.iter().any(|v| !v.is_finite() || *v <= 0.0 || *v > 1.0) {
                return Err(err(o.size.span(), "size", "[width, depth, height] in metres, each in (0, 1]".into()));
            }
            let size = [size[0], size[1], size[2]];
            if !o.category.admits_height(size[2]) {
                return Err(err(
                    o.size.span(),
                    "size",
                    format!("a height {} for a {} object, got {} m", o.category.bounds_text(), o.category, size[2]),
                ));
            }
            let color = parse_hex_color(o.color.get_ref())
                .ok_or_else(|| err(o.color.span(), "color", format!("a colour like \"#c8281e\", got \"{}\"", o.color.get_ref())))?;
            if o.model.get_ref().trim().is_empty() {
                return Err(err(o.model.span(), "model", "a renderer model name".into()));
            }
            let mut synonyms = Vec::with_capacity(o.synonyms.len());
            for s in o.synonyms {
                if s.get_ref().trim().is_empty() {
                    return Err(err(s.span(), "synonyms", "non-empty words".into()));
                }
                synonyms.push(s.into_inner().to_lowercase());
            }
            let id = ObjectId(u16::try_from(i).map_err(|_| err(span.clone(), "object", "at most 65535 objects".into()))?);
            objects.push(ObjectSpec {
                id,
                name: o.name.into_inner(),
                phrase: o.phrase.into_inner(),
                plural: o.plural.into_inner(),
                synonyms,
                category: o.category,
                size,
                shape: o.shape,
                model: o.model.into_inner(),
                color,
                description: o.description,
                thesis: o.thesis,
            });
        }
        Ok(Catalog { objects })
    }

    /// Every entry, in file order (an entry's `ObjectId` is its index here).
    pub fn objects(&self) -> &[ObjectSpec] {
        &self.objects
    }

    /// Number of objects in the catalog.
    pub fn len(&self) -> usize {
        self.objects.len()
    }

    /// Whether the catalog holds no objects (never true for a loaded catalog).
    pub fn is_empty(&self) -> bool {
        self.objects.is_empty()
    }

    /// The entry `id` names.
    pub fn get(&self, id: ObjectId) -> &ObjectSpec {
        &self.objects[id.index()]
    }

    /// The entry with exactly this identifier (e.g. `bank_card`), if any.
    pub fn by_name(&self, name: &str) -> Option<&ObjectSpec> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// The objects of a set, in catalog order.
    pub fn set(&self, set: ObjectSet) -> Vec<ObjectId> {
        self.objects.iter().filter(|o| set == ObjectSet::All || o.thesis).map(|o| o.id).collect()
    }

    /// Finds the object a word or phrase names: its name, its noun ("bank card"), its plural
    /// or a synonym, ignoring case, articles and surrounding spaces.
    pub fn lookup(&self, word: &str) -> Option<&ObjectSpec> {
        let w = normalise(word);
        let w = w.strip_prefix("a ").or_else(|| w.strip_prefix("an ")).or_else(|| w.strip_prefix("the ")).unwrap_or(&w);
        self.objects.iter().find(|o| {
            o.name.replace('_', " ") == w
                || normalise(o.noun()) == w
                || normalise(&o.plural) == w
                || o.synonyms.iter().any(|s| normalise(s) == w)
        })
    }

    /// Finds the catalog object a question mentions ("Is there an eraser on the table?").
    /// The longest matching phrase wins, so "bank card" beats "card".
    pub fn find_in_text(&self, text: &str) -> Option<&ObjectSpec> {
        let t = format!(" {} ", normalise(text));
        let mut best: Option<(&ObjectSpec, usize)> = None;
        for o in &self.objects {
            let name = o.name.replace('_', " ");
            let words = std::iter::once(name.as_str())
                .chain(std::iter::once(o.noun()))
                .chain(std::iter::once(o.plural.as_str()))
                .chain(o.synonyms.iter().map(String::as_str));
            for w in words {
                let w = normalise(w);
                if !w.is_empty() && t.contains(&format!(" {w} ")) && best.is_none_or(|(_, len)| w.len() > len) {
                    best = Some((o, w.len()));
                }
            }
        }
        best.map(|(o, _)| o)
    }
}

/// Lowercase, punctuation to spaces (apostrophes kept), single spaces.
fn normalise(s: &str) -> String {
    let mapped: String = s.chars().map(|c| if c.is_alphanumeric() || c == '\'' { c.to_ascii_lowercase() } else { ' ' }).collect();
    mapped.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn parse_hex_color(s: &str) -> Option<[u8; 3]> {
    let h = s.strip_prefix('#')?;
    if h.len() != 6 {
        return None;
    }
    let v = u32::from_str_radix(h, 16).ok()?;
    Some([(v >> 16) as u8, (v >> 8) as u8, v as u8])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_catalog_has_the_thesis_objects_and_appendix_a() {
        let c = Catalog::embedded();
        assert_eq!(c.set(ObjectSet::Thesis).len(), 21);
        assert_eq!(c.set(ObjectSet::All).len(), 27);
        for cat in Category::ALL {
            let n = c.objects().iter().filter(|o| o.thesis && o.category == cat).count();
            assert_eq!(n, 7, "{cat}");
        }
        for name in ["pencil", "eraser", "coin", "bank_card", "pear", "electric_kettle", "mug", "laptop", "apple", "key", "button_battery"]
        {
            assert!(c.by_name(name).is_some(), "{name} missing");
        }
    }

    #[test]
    fn every_height_respects_its_category() {
        for o in Catalog::embedded().objects() {
            assert!(o.category.admits_height(o.height()), "{} {}", o.name, o.height());
        }
    }

    #[test]
    fn lookup_understands_synonyms_articles_and_case() {
        let c = Catalog::embedded();
        assert_eq!(c.lookup("Laptop Computer").map(|o| o.name.as_str()), Some("laptop"));
        assert_eq!(c.lookup("a bank card").map(|o| o.name.as_str()), Some("bank_card"));
        assert_eq!(c.lookup("dice").map(|o| o.name.as_str()), Some("dice"));
        assert!(c.lookup("giraffe").is_none());
    }

    #[test]
    fn questions_name_their_object_longest_match_first() {
        let c = Catalog::embedded();
        let find = |q: &str| c.find_in_text(q).map(|o| o.name.clone());
        assert_eq!(find("Is there an eraser on the table?").as_deref(), Some("eraser"));
        assert_eq!(find("is there a BANK CARD on the table").as_deref(), Some("bank_card"));
        assert_eq!(find("Is there a card on the table?").as_deref(), Some("card"));
        assert_eq!(find("Is there a rubik's cube?").as_deref(), Some("rubiks_cube"));
        assert_eq!(find("Is there a giraffe on the table?"), None);
    }

    #[test]
    fn bad_height_names_file_line_and_field() {
        let text = EMBEDDED_TOML.replacen("size = [0.160, 0.060, 0.215]", "size = [0.160, 0.060, 0.100]", 1);
        let e = Catalog::parse(&text, "cat.toml").unwrap_err().to_string();
        let line = text.lines().position(|l| l.contains("0.060, 0.100")).unwrap() + 1;
        assert!(e.contains(&format!("cat.toml:{line}")), "{e}");
        assert!(e.contains("size") && e.contains("at least 0.21 m"), "{e}");
    }

    #[test]
    fn syntax_and_unknown_fields_are_reported_with_lines() {
        let e = Catalog::parse("[[object]]\nname = \"x\"\nflavour = 1\n", "c.toml").unwrap_err().to_string();
        assert!(e.contains("c.toml") && e.contains("flavour"), "{e}");
        let e = Catalog::parse("[[object]\n", "c.toml").unwrap_err().to_string();
        assert!(e.contains("c.toml:1"), "{e}");
        let dup = format!("{EMBEDDED_TOML}\n[[object]]\nname = \"mug\"\nphrase = \"a mug\"\nplural = \"mugs\"\ncategory = \"medium\"\nsize = [0.08, 0.08, 0.09]\nshape = \"cylinder\"\nmodel = \"mug\"\ncolor = \"#ffffff\"\ndescription = \"\"\n");
        let e = Catalog::parse(&dup, "c.toml").unwrap_err().to_string();
        assert!(e.contains("already defined"), "{e}");
    }

    #[test]
    fn bad_colour_is_rejected() {
        let text = EMBEDDED_TOML.replacen("color = \"#c8281e\"", "color = \"red\"", 1);
        let e = Catalog::parse(&text, "c.toml").unwrap_err().to_string();
        assert!(e.contains("color") && e.contains("#c8281e"), "{e}");
    }
}
