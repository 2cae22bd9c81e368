//! The table and the objects on it as Foxglove scene entities (`foxglove.SceneUpdate`, JSON), so
//! that Foxglove's 3D panel draws the world the robot looked at next to its path, scans and
//! camera. Only simulated scenes have one: a real robot's recording has no ground truth.

use roep_msgs::Time;
use roep_sim::catalog::Shape;
use roep_sim::physics::TABLE_TOP_THICKNESS;
use roep_sim::world::{TABLE_HEIGHT, TABLE_RADIUS};
use roep_sim::{Catalog, Scene};
use serde_json::{json, Value};

use crate::topics::ODOM_FRAME;
use crate::writer::JsonSchema;

/// The schema name and a permissive JSON Schema for `/scene`.
pub(crate) const SCENE_SCHEMA: JsonSchema = JsonSchema {
    name: "foxglove.SceneUpdate",
    schema: r#"{"type":"object","properties":{"deletions":{"type":"array"},"entities":{"type":"array"}}}"#,
};

/// One object as drawn: a primitive of the catalog's size where the scene put it.
#[derive(Debug, Clone, PartialEq)]
struct Item {
    name: String,
    shape: Shape,
    size: [f32; 3],
    at: [f32; 2],
    yaw: f32,
    color: [u8; 3],
}

/// What the 3D panel draws of one simulated scene: the round table top and each object (a box,
/// cylinder or ball of the catalog's size and colour, a laptop as its bounding box) labelled
/// with its name, in the `odom` frame (the table's centre on the floor).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneMarkers {
    items: Vec<Item>,
}

impl SceneMarkers {
    /// The markers of `scene`, its objects looked up in `catalog`.
    pub fn new(catalog: &Catalog, scene: &Scene) -> Self {
        let items = scene
            .objects
            .iter()
            .map(|o| {
                let spec = catalog.get(o.id);
                Item { name: spec.name.clone(), shape: spec.shape, size: spec.size, at: [o.x, o.y], yaw: o.yaw, color: spec.color }
            })
            .collect();
        SceneMarkers { items }
    }

    /// How many objects are drawn.
    pub fn objects(&self) -> usize {
        self.items.len()
    }

    /// The update at `t`: everything an earlier episode drew is deleted, then the table and the
    /// objects are drawn until the next update.
    pub(crate) fn update(&self, t: Time) -> Value {
        let time = json!({"sec": t.sec, "nsec": t.nanosec});
        let pose = |x: f32, y: f32, z: f32, yaw: f32| {
            let h = 0.5 * yaw as f64;
            json!({"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": h.sin(), "w": h.cos()}})
        };
        let rgba = |c: [u8; 3], a: f64| json!({"r": c[0] as f64 / 255.0, "g": c[1] as f64 / 255.0, "b": c[2] as f64 / 255.0, "a": a});
        let entity = |id: &str, cubes: Vec<Value>, spheres: Vec<Value>, cylinders: Vec<Value>, texts: Vec<Value>| {
            json!({
                "timestamp": time, "frame_id": ODOM_FRAME, "id": id, "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false,
                "metadata": [], "arrows": [], "cubes": cubes, "spheres": spheres, "cylinders": cylinders, "lines": [],
                "triangles": [], "texts": texts, "models": [],
            })
        };
        let top = TABLE_HEIGHT - 0.5 * TABLE_TOP_THICKNESS;
        let d = 2.0 * TABLE_RADIUS;
        let table = json!({
            "pose": pose(0.0, 0.0, top, 0.0), "size": {"x": d, "y": d, "z": TABLE_TOP_THICKNESS},
            "bottom_scale": 1.0, "top_scale": 1.0, "color": rgba([150, 111, 76], 1.0),
        });
        let mut entities = vec![entity("table", vec![], vec![], vec![table], vec![])];
        for (i, item) in self.items.iter().enumerate() {
            let [w, dp, h] = item.size;
            let [x, y] = item.at;
            let centre = pose(x, y, TABLE_HEIGHT + 0.5 * h, item.yaw);
            let color = rgba(item.color, 1.0);
            let (mut cubes, mut spheres, mut cylinders) = (vec![], vec![], vec![]);
            match item.shape {
                Shape::Box | Shape::Laptop => cubes.push(json!({"pose": centre, "size": {"x": w, "y": dp, "z": h}, "color": color})),
                Shape::Cylinder => {
                    let dia = w.max(dp);
                    cylinders.push(json!({"pose": centre, "size": {"x": dia, "y": dia, "z": h}, "bottom_scale": 1.0, "top_scale": 1.0, "color": color}))
                }
                Shape::Sphere => {
                    let dia = w.max(dp).max(h);
                    spheres.push(json!({"pose": pose(x, y, TABLE_HEIGHT + 0.5 * dia, item.yaw), "size": {"x": dia, "y": dia, "z": dia}, "color": color}))
                }
            }
            let label = json!({
                "pose": pose(x, y, TABLE_HEIGHT + h + 0.04, 0.0), "billboard": true, "font_size": 14.0, "scale_invariant": true,
                "color": rgba([255, 255, 255], 1.0), "text": item.name,
            });
            entities.push(entity(&format!("object {i}: {}", item.name), cubes, spheres, cylinders, vec![label]));
        }
        json!({"deletions": [{"timestamp": time, "type": 1, "id": ""}], "entities": entities})
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_object_is_one_entity_of_its_shape_standing_on_the_table() {
        let catalog = Catalog::embedded();
        let scene =
            roep_sim::Scenario::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/table_a1_2.toml")), catalog)
                .unwrap()
                .scene;
        let m = SceneMarkers::new(catalog, &scene);
        assert_eq!(m.objects(), scene.objects.len());
        let u = m.update(Time { sec: 3, nanosec: 0 });
        assert_eq!(u["deletions"][0]["type"], 1, "an update replaces what an earlier episode drew");
        let entities = u["entities"].as_array().unwrap();
        assert_eq!(entities.len(), 1 + scene.objects.len());
        assert_eq!(entities[0]["id"], "table");
        for (e, o) in entities[1..].iter().zip(&scene.objects) {
            let spec = catalog.get(o.id);
            assert!(e["id"].as_str().unwrap().ends_with(&spec.name), "{}", e["id"]);
            assert_eq!(e["frame_id"], ODOM_FRAME);
            let prims: usize = ["cubes", "spheres", "cylinders"].iter().map(|k| e[k].as_array().unwrap().len()).sum();
            assert_eq!(prims, 1, "{e}");
            let p = ["cubes", "spheres", "cylinders"].iter().find_map(|k| e[k].as_array().unwrap().first()).unwrap();
            assert!((p["pose"]["position"]["x"].as_f64().unwrap() - o.x as f64).abs() < 1e-6);
            // The bottom of every primitive rests on the table top.
            let bottom = p["pose"]["position"]["z"].as_f64().unwrap() - 0.5 * p["size"]["z"].as_f64().unwrap();
            assert!((bottom - TABLE_HEIGHT as f64).abs() < 1e-6, "{e}");
            assert_eq!(e["texts"][0]["text"], spec.name.as_str());
        }
    }
}
