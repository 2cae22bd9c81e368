//! Counting what the robot has seen. Each sighting of a class is located on the table from its
//! image box and the pose the robot believes it is at ([`Camera::table_point`]); sightings from
//! different views that fall close together are one object, two in the same view never are.
//! This is what lets "How many coins?" be answered after circling the table: the coin seen from
//! the front and the coin seen from the side are one coin if they stand in one place.

use roep_sim::world::{at_edge, Camera, CameraModel};

use crate::robot::Observation;

/// Sightings this close on the table (metres) are taken for one object. Measured in
/// `sim/tests/generator_stats.rs` on ray-cast boxes: a sighting lies within 3.7 cm of its
/// object 95% of the time, 4.6 cm 99%, and counting tables keep instances' footprints 8 cm
/// apart (`roep_sim::generator::INSTANCE_GAP`).
pub const SAME_OBJECT: f32 = 0.08;

/// One object of the class, as located so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// Mean table position of its sightings, world metres (`None`: seen only without a usable
    /// box, so it could not be placed).
    pub at: Option<[f32; 2]>,
    /// How many views saw it.
    pub sightings: usize,
}

/// The distinct objects labelled `label` in `observations`, in the order first seen.
pub fn locate(observations: &[Observation], label: &str) -> Vec<Located> {
    let model = CameraModel::default();
    let mut found: Vec<Located> = Vec::new();
    for o in observations {
        let camera = Camera::of_pose(o.pose, model);
        // Objects matched in this view: one view never shows the same object twice.
        let mut taken: Vec<usize> = Vec::new();
        let mut unplaced = 0;
        for d in o.detections.iter().filter(|d| d.label == label) {
            let b = d.bbox.map(|b| [b.x0, b.y0, b.x1, b.y1]);
            let Some(p) = b.filter(|b| !at_edge(*b, &model)).and_then(|b| camera.table_point(b)) else {
                unplaced += 1;
                continue;
            };
            let near = found
                .iter()
                .enumerate()
                .filter(|(k, f)| !taken.contains(k) && f.at.is_some())
                .map(|(k, f)| (k, dist(f.at.expect("filtered"), p)))
                .filter(|&(_, d)| d <= SAME_OBJECT)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match near {
                Some((k, _)) => {
                    let f = &mut found[k];
                    let [x, y] = f.at.expect("filtered");
                    let n = f.sightings as f32;
                    f.at = Some([(x * n + p[0]) / (n + 1.0), (y * n + p[1]) / (n + 1.0)]);
                    f.sightings += 1;
                    taken.push(k);
                }
                None => {
                    taken.push(found.len());
                    found.push(Located { at: Some(p), sightings: 1 });
                }
            }
        }
        // A sighting that cannot be placed is a new object only when this view shows more of
        // the class than have been placed so far: the count never falls below one view's.
        let in_view = taken.len() + unplaced;
        for _ in found.len()..in_view {
            found.push(Located { at: None, sightings: 1 });
        }
    }
    found
}

/// How many distinct objects labelled `label` the observations show.
pub fn count(observations: &[Observation], label: &str) -> usize {
    locate(observations, label).len()
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::physics::SceneWorld;
    use roep_sim::world::PoseIndex;
    use roep_sim::{Catalog, Generator, GeneratorConfig, Level};
    use roep_vision::{BBox, Detection};

    fn observe(world: &SceneWorld, catalog: &Catalog, scene: &roep_sim::Scene, pose: PoseIndex) -> Observation {
        let cam = Camera::of_pose(pose, CameraModel::default());
        let detections = (0..scene.objects.len())
            .filter_map(|k| {
                let v = world.view_of(k, &cam);
                let b = v.bbox.filter(|_| v.fraction >= 0.5)?;
                Some(Detection {
                    label: catalog.get(scene.objects[k].id).name.clone(),
                    score: 1.0,
                    bbox: Some(BBox::from_corners(b[0], b[1], b[2], b[3])),
                })
            })
            .collect();
        Observation { pose, detections, base: None, scan: None, image_path: None, features: None, frame: None }
    }

    /// On counting tables seen from all twelve poses with ray-cast boxes, the tally finds
    /// exactly the instances on the table nearly always: each is seen from several poses and
    /// must be merged across them without being merged with another. Measured: 289 of 300 (a
    /// 10 cm merge radius gave 291); twelve views give a bad sighting more chances than the
    /// two or three views an episode holds.
    #[test]
    fn all_twelve_views_of_a_counting_table_count_its_instances_exactly() {
        let c = Catalog::embedded();
        let g = Generator::new(c, GeneratorConfig::default());
        let (mut right, n) = (0u64, 300u64);
        for i in 0..n {
            let s = g.sample(3, Level::C2, i);
            let w = SceneWorld::new(c, &s.scene);
            let views: Vec<Observation> = PoseIndex::all().map(|p| observe(&w, c, &s.scene, p)).collect();
            right += (count(&views, &c.get(s.query).name) == s.count.unwrap()) as u64;
        }
        assert!(right >= n * 95 / 100, "{right} of {n} counted exactly");
    }

    #[test]
    fn two_sightings_in_one_view_are_two_objects_and_unplaced_ones_still_count() {
        let c = Catalog::embedded();
        let g = Generator::new(c, GeneratorConfig::default());
        let s = (0..).map(|i| g.sample(5, Level::C2, i)).find(|s| s.count == Some(3)).unwrap();
        let w = SceneWorld::new(c, &s.scene);
        let mut o = observe(&w, c, &s.scene, PoseIndex::START);
        let label = c.get(s.query).name.clone();
        let seen = o.detections.iter().filter(|d| d.label == label).count();
        assert_eq!(count(std::slice::from_ref(&o), &label), seen);
        // The same view again adds nothing; boxes lost add nothing beyond the view's own count.
        assert_eq!(count(&[o.clone(), o.clone()], &label), seen);
        o.detections.iter_mut().for_each(|d| d.bbox = None);
        assert_eq!(count(&[o.clone(), o], &label), seen);
    }
}
