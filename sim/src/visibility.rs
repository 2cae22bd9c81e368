//! Ray-cast visibility: how much of each object a camera sees.
//!
//! An object's visible fraction from a camera is the number of its surface samples that the
//! camera sees, divided by the number it would see if the object stood alone on the table (its
//! unoccluded count from that camera). A sample is seen when it lies inside the image and the
//! ray from the eye to it meets no collider on the way: not the object itself (the sample is on
//! its far side) and not another object or the table. This is the ray-cast twin of counting an
//! object's pixels in an instance mask against its pixels rendered alone.

use serde::{Deserialize, Serialize};

use crate::physics::{Body, SceneWorld};
use crate::world::{dot, norm, sub, Camera};

/// Samples sit this far outside the surface so that the ray to them does not graze it.
const SURFACE_OFFSET: f32 = 1e-3;

/// Visible-fraction thresholds shared by the scene generator and ground-truth perception.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    /// An object counts as visible (and is detected by ground-truth perception) at or above
    /// this fraction.
    pub visible: f32,
    /// An object counts as occluded below this fraction (type-3 scenes need their smaller
    /// object this hidden from the start pose; not necessarily fully, as in the thesis).
    pub occluded: f32,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds { visible: 0.5, occluded: 0.25 }
    }
}

impl Thresholds {
    /// Checks 0 <= occluded <= visible <= 1; the error says what was given.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f32| v.is_finite() && (0.0..=1.0).contains(&v);
        if !ok(self.visible) || !ok(self.occluded) || self.occluded > self.visible {
            return Err(format!(
                "visibility thresholds need 0 <= occluded <= visible <= 1, got occluded {} and visible {}",
                self.occluded, self.visible
            ));
        }
        Ok(())
    }
}

/// How one object looks from one camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ObjectView {
    /// Samples seen.
    pub seen: u32,
    /// Samples that would be seen with the object alone.
    pub unoccluded: u32,
    /// `seen / unoccluded`, 0 when nothing of it could be seen at all.
    pub fraction: f32,
    /// Pixel box around the seen samples, when any are seen: [x0, y0, x1, y1].
    pub bbox: Option<[f32; 4]>,
}

impl SceneWorld {
    /// How object `i` looks from `camera`.
    pub fn view_of(&self, i: usize, camera: &Camera) -> ObjectView {
        let (mut seen, mut unoccluded) = (0u32, 0u32);
        let mut bbox = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
        for s in self.samples(i) {
            let to = sub(s.p, camera.eye);
            // Back-facing samples are hidden by the object itself; skip the ray.
            if dot(to, s.n) >= 0.0 {
                continue;
            }
            let target = [s.p[0] + SURFACE_OFFSET * s.n[0], s.p[1] + SURFACE_OFFSET * s.n[1], s.p[2] + SURFACE_OFFSET * s.n[2]];
            let Some((u, v, _)) = camera.project(target).filter(|_| camera.sees(target)) else { continue };
            let d = sub(target, camera.eye);
            let len = norm(d);
            let dir = [d[0] / len, d[1] / len, d[2] / len];
            match self.cast(camera.eye, dir, len) {
                None => {
                    unoccluded += 1;
                    seen += 1;
                    bbox = [bbox[0].min(u), bbox[1].min(v), bbox[2].max(u), bbox[3].max(v)];
                }
                // Another object is in the way: would it be seen without the other objects?
                Some((Body::Object(j), _)) if j != i => {
                    if !self.hits_fixture_or_self(i, camera.eye, dir, len) {
                        unoccluded += 1;
                    }
                }
                // Hidden by itself or by the table: hidden even when alone.
                Some(_) => {}
            }
        }
        let fraction = if unoccluded == 0 { 0.0 } else { seen as f32 / unoccluded as f32 };
        ObjectView { seen, unoccluded, fraction, bbox: (seen > 0).then_some(bbox) }
    }

    /// How every object looks from `camera`, in scene order.
    pub fn views(&self, camera: &Camera) -> Vec<ObjectView> {
        (0..self.object_count()).map(|i| self.view_of(i, camera)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalog::Catalog;
    use crate::scene::{PlacedObject, Scene};
    use crate::world::{CameraModel, PoseIndex};

    fn place(name: &str, x: f32, y: f32) -> PlacedObject {
        PlacedObject { id: Catalog::embedded().by_name(name).unwrap().id, x, y, yaw: 0.0 }
    }

    /// The size the robot can measure of an object it sees (its ray-cast box through the
    /// camera's geometry) is within 6 cm of its real height for every catalog object at several
    /// places and turns, and sorts tall objects above small ones: what the RL agent's `sizes`
    /// observation relies on to judge pairs it never trained on.
    #[test]
    fn measured_heights_follow_real_heights() {
        let c = Catalog::embedded();
        let cam = Camera::of_pose(PoseIndex::START, CameraModel::default());
        let (mut tall_min, mut small_max) = (f32::MAX, f32::MIN);
        for o in c.objects() {
            for (x, y, yaw) in [(0.0, 0.0, 0.0), (0.2, -0.25, 0.7), (-0.3, 0.2, 1.3), (0.1, 0.3, 2.0)] {
                let scene = Scene { objects: vec![PlacedObject { id: o.id, x, y, yaw }] };
                let v = SceneWorld::new(c, &scene).view_of(0, &cam);
                let m = cam.measure(v.bbox.unwrap()).unwrap();
                assert!((m.height - o.height()).abs() < 0.06, "{} at ({x}, {y}): {m:?}, really {:?}", o.name, o.size);
                let d = (x - cam.eye[0]).hypot(y - cam.eye[1]);
                assert!((m.distance - d).abs() < 0.2, "{} at ({x}, {y}): {m:?}, {d} m away", o.name);
                if o.height() > 0.2 {
                    tall_min = tall_min.min(m.height);
                } else if o.height() < 0.1 {
                    small_max = small_max.max(m.height);
                }
            }
        }
        assert!(tall_min > small_max + 0.05, "tall objects measure at least {tall_min}, small ones up to {small_max}");
    }

    #[test]
    fn an_object_alone_is_fully_visible_from_every_pose() {
        let c = Catalog::embedded();
        for o in c.objects() {
            let scene = Scene { objects: vec![PlacedObject { id: o.id, x: 0.1, y: -0.2, yaw: 0.7 }] };
            let w = SceneWorld::new(c, &scene);
            for p in PoseIndex::all() {
                let v = w.view_of(0, &Camera::of_pose(p, CameraModel::default()));
                assert!(v.unoccluded > 5, "{} from {p}: {v:?}", o.name);
                assert_eq!(v.fraction, 1.0, "{} from {p}", o.name);
            }
        }
    }

    #[test]
    fn an_eraser_behind_a_cracker_box_is_hidden_from_the_front_and_seen_from_the_back() {
        // Pose 0 looks along +y; the eraser stands right behind the box.
        let c = Catalog::embedded();
        let scene = Scene { objects: vec![place("cracker_box", 0.0, 0.0), place("eraser", 0.0, 0.08)] };
        let w = SceneWorld::new(c, &scene);
        let front = w.view_of(1, &Camera::of_pose(PoseIndex::START, CameraModel::default()));
        assert!(front.fraction < 0.1, "{front:?}");
        let back = w.view_of(1, &Camera::of_pose(PoseIndex::new(6), CameraModel::default()));
        assert_eq!(back.fraction, 1.0);
        // The eraser is hidden by the box, not by the table or itself.
        assert!(front.unoccluded > 10, "{front:?}");
        // The box is never hidden by the eraser.
        let boxv = w.view_of(0, &Camera::of_pose(PoseIndex::START, CameraModel::default()));
        assert!(boxv.fraction > 0.99);
        let bb = boxv.bbox.unwrap();
        assert!(bb[0] < 128.0 && bb[2] > 128.0, "{bb:?}");
    }

    #[test]
    fn thresholds_must_be_ordered() {
        assert!(Thresholds::default().validate().is_ok());
        assert!(Thresholds { visible: 0.2, occluded: 0.3 }.validate().is_err());
        assert!(Thresholds { visible: f32::NAN, occluded: 0.3 }.validate().is_err());
    }
}
