//! Ground-truth perception: detections read off the simulator instead of an image model.
//!
//! Without rendering, an object is detected when its ray-cast visible fraction from the camera
//! reaches the visible threshold; its box is the pixel box of its seen surface samples.

use roep_sim::physics::SceneWorld;
use roep_sim::visibility::Thresholds;
use roep_sim::world::Camera;
use roep_sim::{Catalog, Scene};

use crate::detection::{BBox, Detection};

/// Perfect perception from ray-cast visibility.
#[derive(Debug, Clone, Copy, Default)]
pub struct RayCastPerception {
    pub thresholds: Thresholds,
}

impl RayCastPerception {
    pub fn new(thresholds: Thresholds) -> Self {
        RayCastPerception { thresholds }
    }

    /// Objects of `scene` visible from `camera`, left to right.
    pub fn detect(&self, catalog: &Catalog, scene: &Scene, world: &SceneWorld, camera: &Camera) -> Vec<Detection> {
        let mut out: Vec<Detection> = world
            .views(camera)
            .into_iter()
            .zip(&scene.objects)
            .filter(|(v, _)| v.fraction >= self.thresholds.visible)
            .map(|(v, o)| Detection {
                label: catalog.get(o.id).name.clone(),
                score: 1.0,
                bbox: v.bbox.map(|[x0, y0, x1, y1]| BBox { x0, y0, x1, y1 }),
            })
            .collect();
        sort_left_to_right(&mut out);
        out
    }
}

/// Orders detections by box centre, then label: a stable reading order for descriptions.
pub fn sort_left_to_right(dets: &mut [Detection]) {
    let key = |d: &Detection| d.bbox.map(|b| b.center().0).unwrap_or(f32::MAX);
    dets.sort_by(|a, b| key(a).total_cmp(&key(b)).then_with(|| a.label.cmp(&b.label)));
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::scene::PlacedObject;
    use roep_sim::world::{CameraModel, PoseIndex};

    #[test]
    fn sees_what_is_visible_and_not_what_is_hidden() {
        let c = Catalog::embedded();
        let id = |n: &str| c.by_name(n).unwrap().id;
        let scene = Scene {
            objects: vec![
                PlacedObject { id: id("cracker_box"), x: 0.0, y: 0.0, yaw: 0.0 },
                PlacedObject { id: id("eraser"), x: 0.0, y: 0.08, yaw: 0.0 },
                PlacedObject { id: id("mug"), x: -0.25, y: 0.0, yaw: 0.0 },
            ],
        };
        let w = SceneWorld::new(c, &scene);
        let p = RayCastPerception::default();
        let front = p.detect(c, &scene, &w, &Camera::of_pose(PoseIndex::START, CameraModel::default()));
        let labels: Vec<_> = front.iter().map(|d| d.label.as_str()).collect();
        assert_eq!(labels, ["mug", "cracker_box"]);
        let back = p.detect(c, &scene, &w, &Camera::of_pose(PoseIndex::new(6), CameraModel::default()));
        assert!(back.iter().any(|d| d.label == "eraser"));
        // From the back the mug is on the right of the picture.
        assert_eq!(back.last().unwrap().label, "mug");
    }
}
