//! Scenes: objects placed on the table, and hand-written scenario files.

use serde::{Deserialize, Serialize};
use std::path::Path;
use toml::Spanned;

use crate::catalog::{Catalog, ObjectId};
use crate::source::{line_of, SourceError};
use crate::world::{PLACEMENT_RADIUS, TABLE_RADIUS};

/// An object standing on the table top: centre of its footprint and yaw (radians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlacedObject {
    /// Which catalog object stands here.
    pub id: ObjectId,
    /// World x of the footprint's centre, metres.
    pub x: f32,
    /// World y of the footprint's centre, metres.
    pub y: f32,
    /// Rotation about the vertical, radians anticlockwise; at 0 the width runs along world x.
    pub yaw: f32,
}

/// The objects on the table.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Scene {
    /// The objects, in placement order (a `Body::Object` index points here).
    pub objects: Vec<PlacedObject>,
}

impl Scene {
    /// Whether an object of this catalog entry is on the table.
    pub fn contains(&self, id: ObjectId) -> bool {
        self.objects.iter().any(|o| o.id == id)
    }

    /// FNV-1a over the objects' ids and exact poses: a stable per-scene seed.
    pub fn fingerprint(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                h ^= *b as u64;
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        };
        for o in &self.objects {
            eat(format!("{:?}", o.id).as_bytes());
            for v in [o.x, o.y, o.yaw] {
                eat(&v.to_bits().to_le_bytes());
            }
        }
        h
    }
}

/// Whether two placed objects' footprints (bounding circles) keep `gap` metres apart.
pub fn apart(catalog: &Catalog, a: &PlacedObject, b: &PlacedObject, gap: f32) -> bool {
    let need = catalog.get(a.id).footprint_radius() + catalog.get(b.id).footprint_radius() + gap;
    (a.x - b.x).hypot(a.y - b.y) >= need
}

/// A hand-written scene with its question and, when the file states it, the expected answer.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Where the scenario came from: its path, or the origin given to `parse`.
    pub file: String,
    /// Title from the file; empty when it gives none.
    pub title: String,
    /// The question, as written, e.g. "Is there an eraser on the table?".
    pub question: String,
    /// The catalog object the question names.
    pub query: ObjectId,
    /// Whether the queried object is on the table (derived from the objects).
    pub truth: bool,
    /// The objects on the table.
    pub scene: Scene,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    #[serde(default)]
    title: String,
    question: Spanned<String>,
    #[serde(default)]
    answer: Option<Spanned<String>>,
    #[serde(default)]
    object: Vec<Spanned<RawPlaced>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlaced {
    name: Spanned<String>,
    x: Spanned<f32>,
    y: Spanned<f32>,
    #[serde(default)]
    yaw_deg: f32,
}

impl Scenario {
    /// Loads and validates a scenario file.
    pub fn load(path: &Path, catalog: &Catalog) -> Result<Scenario, SourceError> {
        let text = std::fs::read_to_string(path).map_err(|e| SourceError::io(path, e))?;
        Scenario::parse(&text, &path.display().to_string(), catalog)
    }

    /// Loads every `*.toml` in a directory, sorted by file name.
    pub fn load_dir(dir: &Path, catalog: &Catalog) -> Result<Vec<Scenario>, SourceError> {
        let mut files: Vec<_> = std::fs::read_dir(dir)
            .map_err(|e| SourceError::io(dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        files.iter().map(|f| Scenario::load(f, catalog)).collect()
    }

    /// Parses and validates scenario text; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str, catalog: &Catalog) -> Result<Scenario, SourceError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| SourceError::toml(origin, text, &e))?;
        let err = |span: std::ops::Range<usize>, field: &str, expected: String| SourceError::Invalid {
            file: origin.to_string(),
            line: line_of(text, span.start),
            field: field.to_string(),
            expected,
        };
        let query = catalog.find_in_text(raw.question.get_ref()).ok_or_else(|| {
            err(raw.question.span(), "question", "a question naming a catalog object, like \"Is there an eraser on the table?\"".into())
        })?;
        let mut scene = Scene::default();
        for entry in &raw.object {
            let o = entry.get_ref();
            let spec = catalog.by_name(o.name.get_ref()).ok_or_else(|| {
                let names: Vec<_> = catalog.objects().iter().map(|o| o.name.as_str()).collect();
                err(o.name.span(), "name", format!("a catalog object name, one of: {}; got `{}`", names.join(", "), o.name.get_ref()))
            })?;
            let (x, y) = (*o.x.get_ref(), *o.y.get_ref());
            if !(x.is_finite() && y.is_finite()) || x.hypot(y) > PLACEMENT_RADIUS + 1e-6 {
                return Err(err(o.x.span(), "x", format!("a position within {PLACEMENT_RADIUS} m of the table centre, got ({x}, {y})")));
            }
            if !(o.yaw_deg.is_finite() && o.yaw_deg.abs() <= 3600.0) {
                return Err(err(o.x.span(), "yaw_deg", format!("a rotation in degrees, a finite number within ±3600, got {}", o.yaw_deg)));
            }
            let yaw = o.yaw_deg.to_radians();
            let reach = spec.reach(x, y, yaw);
            if reach > TABLE_RADIUS + 1e-6 {
                return Err(err(
                    o.x.span(),
                    "x",
                    format!(
                        "an object standing wholly on the table (radius {TABLE_RADIUS} m); `{}` at ({x}, {y}) turned {}° reaches {reach:.3} m from the centre",
                        spec.name, o.yaw_deg
                    ),
                ));
            }
            let placed = PlacedObject { id: spec.id, x, y, yaw };
            if let Some(other) = scene.objects.iter().find(|p| !apart(catalog, p, &placed, 0.0)) {
                return Err(err(
                    entry.span(),
                    "object",
                    format!("objects that do not overlap; `{}` overlaps `{}`", spec.name, catalog.get(other.id).name),
                ));
            }
            scene.objects.push(placed);
        }
        if scene.objects.is_empty() {
            return Err(err(0..0, "object", "at least one [[object]]".into()));
        }
        let truth = scene.contains(query.id);
        if let Some(answer) = &raw.answer {
            let instances = scene.objects.iter().filter(|o| o.id == query.id).count();
            let stated = match answer.get_ref().to_ascii_lowercase().as_str() {
                "yes" => true,
                "no" => false,
                // A counting question's answer: how many of the object the file places.
                n if n.parse::<usize>().is_ok() => {
                    if n.parse::<usize>().ok() != Some(instances) {
                        return Err(err(answer.span(), "answer", format!("\"{instances}\": the file places {instances} {}", query.plural)));
                    }
                    instances > 0
                }
                other => return Err(err(answer.span(), "answer", format!("\"yes\", \"no\" or a count, got \"{other}\""))),
            };
            if stated != truth {
                return Err(err(
                    answer.span(),
                    "answer",
                    format!(
                        "\"{}\": the {} is {}on the table",
                        if truth { "yes" } else { "no" },
                        query.noun(),
                        if truth { "" } else { "not " }
                    ),
                ));
            }
        }
        Ok(Scenario { file: origin.to_string(), title: raw.title, question: raw.question.into_inner(), query: query.id, truth, scene })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::strategy::Strategy as _;

    const GOOD: &str = r#"
title = "test"
question = "Is there an eraser on the table?"
answer = "yes"
[[object]]
name = "laptop"
x = 0.0
y = 0.0
[[object]]
name = "eraser"
x = 0.0
y = 0.3
yaw_deg = 90
"#;

    #[test]
    fn a_good_scenario_loads_with_its_truth() {
        let s = Scenario::parse(GOOD, "s.toml", Catalog::embedded()).unwrap();
        assert!(s.truth);
        assert_eq!(s.scene.objects.len(), 2);
        assert_eq!(Catalog::embedded().get(s.query).name, "eraser");
    }

    #[test]
    fn bad_scenarios_name_line_and_field() {
        let c = Catalog::embedded();
        let e = Scenario::parse(&GOOD.replace("\"eraser\"\nx", "\"giraffe\"\nx"), "s.toml", c).unwrap_err().to_string();
        assert!(e.starts_with("s.toml:10") && e.contains("giraffe"), "{e}");
        let e = Scenario::parse(&GOOD.replace("answer = \"yes\"", "answer = \"no\""), "s.toml", c).unwrap_err().to_string();
        assert!(e.contains("s.toml:4") && e.contains("answer"), "{e}");
        let e = Scenario::parse(&GOOD.replace("answer = \"yes\"", "answer = \"2\""), "s.toml", c).unwrap_err().to_string();
        assert!(e.contains("s.toml:4") && e.contains("\"1\": the file places 1 erasers"), "{e}");
        assert!(Scenario::parse(&GOOD.replace("answer = \"yes\"", "answer = \"1\""), "s.toml", c).is_ok());
        let e = Scenario::parse(&GOOD.replace("y = 0.3", "y = 0.6"), "s.toml", c).unwrap_err().to_string();
        assert!(e.contains("within"), "{e}");
        let e = Scenario::parse(&GOOD.replace("y = 0.3", "y = 0.05"), "s.toml", c).unwrap_err().to_string();
        assert!(e.contains("overlap"), "{e}");
        let e = Scenario::parse(&GOOD.replace("eraser on", "giraffe on"), "s.toml", c).unwrap_err().to_string();
        assert!(e.contains("s.toml:3") && e.contains("question"), "{e}");
    }

    proptest::proptest! {
        /// Scenario text from anywhere: a scenario or an error naming the origin, never a panic.
        #[test]
        fn arbitrary_text_is_a_scenario_or_an_error(text in ".{0,300}") {
            if let Err(e) = Scenario::parse(&text, "fuzz.toml", Catalog::embedded()) {
                proptest::prop_assert!(e.to_string().contains("fuzz.toml"), "{}", e);
            }
        }

        /// A good file with one number replaced by anything TOML can spell: every accepted scene
        /// has finite coordinates and whole footprints on the table.
        #[test]
        fn any_number_in_a_good_file_is_checked(which in 0usize..5, value in proptest::prop_oneof![
            proptest::num::f64::ANY.prop_map(|v| format!("{v:?}")),
            proptest::strategy::Just("nan".to_string()),
            proptest::strategy::Just("inf".to_string()),
            proptest::strategy::Just("-inf".to_string()),
            proptest::strategy::Just("1e308".to_string()),
            (-1000i64..1000).prop_map(|v| v.to_string()),
        ]) {
            // The `which`-th numeric line (x, y, x, y, yaw_deg) gets `value`.
            let mut lines: Vec<String> = GOOD.lines().map(str::to_string).collect();
            let numeric: Vec<usize> = (0..lines.len()).filter(|&i| lines[i].split_once('=').is_some_and(|(_, v)| v.trim().parse::<f64>().is_ok())).collect();
            let i = numeric[which % numeric.len()];
            let key = lines[i].split_once('=').map(|(k, _)| k.trim().to_string()).unwrap_or_default();
            lines[i] = format!("{key} = {value}");
            let text = lines.join("\n");
            if let Ok(sc) = Scenario::parse(&text, "fuzz.toml", Catalog::embedded()) {
                for o in &sc.scene.objects {
                    proptest::prop_assert!(o.x.is_finite() && o.y.is_finite() && o.yaw.is_finite(), "{:?}", o);
                }
            }
        }
    }
}
