//! The scene picker (scenario files or a generated scene) and the top-down drawing of a table
//! with the robot on it.

use std::path::{Path, PathBuf};

use roep_agent::Question;
use roep_msgs::LaserScan;
use roep_sim::svg::TopDown;
use roep_sim::world::BasePose;
use roep_sim::{Catalog, Generator, GeneratorConfig, Level, Scenario, Scene};
use serde::{Deserialize, Serialize};

use crate::WebError;

/// Scenario files listed at most: a picker, not a file browser.
const MAX_SCENARIOS: usize = 500;
/// Scan points drawn per scan at most (a LiDAR gives several hundred; a drawing needs fewer).
const MAX_SCAN_POINTS: usize = 240;
/// Half the width of the area `TopDown` draws, metres: scan points beyond it (the room's
/// walls) fall off the drawing and are left out.
const DRAWN_HALF: f32 = 1.25;
/// Points of the drawn path at most.
const MAX_PATH_POINTS: usize = 400;

/// Which scene: a scenario file by name, or a generated one by seed, level and index.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SceneRef {
    /// A file name in the scenario directory; when given, the rest is ignored.
    #[serde(default)]
    pub scenario: Option<String>,
    /// Generator seed.
    #[serde(default)]
    pub seed: u64,
    /// Level, L1..L4 (default L4).
    #[serde(default)]
    pub level: Option<String>,
    /// Sample index within (seed, level).
    #[serde(default)]
    pub index: u64,
}

/// A scene picked, with what its file or the generator says about it.
#[derive(Debug, Clone)]
pub struct Picked {
    /// The objects on the table.
    pub scene: Scene,
    /// A title for the page.
    pub title: String,
    /// The scenario's question, or the generator's.
    pub question: String,
    /// Where it came from: the scenario's path, or `generated L3 seed 1 index 0`.
    pub source: String,
}

/// What the page shows of a scene before anything is asked.
#[derive(Debug, Clone, Serialize)]
pub struct SceneInfo {
    /// The title.
    pub title: String,
    /// The default question.
    pub question: String,
    /// The objects on the table (the truth, for the person watching; the robot never gets it).
    pub objects: Vec<String>,
    /// The table drawn top-down, the robot at the start pose.
    pub topdown: String,
}

/// The scenario files of `dir`, sorted: names only.
pub fn list(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    names.truncate(MAX_SCENARIOS);
    names
}

impl SceneRef {
    /// The scene this names. A scenario is looked up among the directory's files by name, so
    /// no path the page sends can reach outside it.
    pub fn pick(&self, catalog: &Catalog, dir: &Path) -> Result<Picked, WebError> {
        if let Some(name) = &self.scenario {
            let known = list(dir);
            if !known.iter().any(|k| k == name) {
                let known = if known.is_empty() { format!("none (no *.toml in {})", dir.display()) } else { known.join(", ") };
                return Err(WebError::UnknownScenario { name: name.clone(), known });
            }
            let path: PathBuf = dir.join(name);
            let s = Scenario::load(&path, catalog).map_err(|e| WebError::Scene(format!("{name}: {e}")))?;
            let title = if s.title.is_empty() { name.clone() } else { s.title.clone() };
            return Ok(Picked { scene: s.scene, title, question: s.question, source: path.display().to_string() });
        }
        let level: Level = self.level.as_deref().unwrap_or("L4").parse().map_err(WebError::Scene)?;
        let sample = Generator::new(catalog, GeneratorConfig::default()).sample(self.seed, level, self.index);
        Ok(Picked {
            scene: sample.scene,
            title: format!("{} seed {} index {} ({:?})", level.name(), self.seed, self.index, sample.scene_type),
            question: Question::about(catalog.get(sample.query)).text,
            source: format!("generated {} seed {} index {}", level.name(), self.seed, self.index),
        })
    }
}

impl Picked {
    /// What the page shows before a question.
    pub fn info(&self, catalog: &Catalog) -> SceneInfo {
        SceneInfo {
            title: self.title.clone(),
            question: self.question.clone(),
            objects: self.scene.objects.iter().map(|o| catalog.get(o.id).name.clone()).collect(),
            topdown: Drawing { catalog, scene: Some(&self.scene), title: &self.title, ..Drawing::default() }.svg(),
        }
    }

    /// Whether the object `question` names is on the table: in a simulated scene the truth
    /// is known for any question about a catalog object.
    pub fn truth(&self, question: &Question, catalog: &Catalog) -> Option<roep_agent::Answer> {
        let t = question.target(catalog)?;
        Some(roep_agent::Answer::from_sightings(question.asks(), self.scene.objects.iter().filter(|o| o.id == t.id).count()))
    }
}

/// A top-down drawing: the table, the poses, the objects when known, the robot's path, where
/// it stands and its last LiDAR scan.
pub struct Drawing<'a> {
    /// The catalog the objects are drawn from.
    pub catalog: &'a Catalog,
    /// The objects, when known (a trace holds none).
    pub scene: Option<&'a Scene>,
    /// The path so far, world x and y.
    pub path: &'a [[f32; 2]],
    /// Where the robot is, and which way it faces.
    pub robot: Option<BasePose>,
    /// The last scan and the pose it was taken from.
    pub scan: Option<(BasePose, &'a LaserScan)>,
    /// The caption.
    pub title: &'a str,
}

impl Default for Drawing<'_> {
    fn default() -> Self {
        Drawing { catalog: Catalog::embedded(), scene: None, path: &[], robot: None, scan: None, title: "" }
    }
}

impl Drawing<'_> {
    /// The SVG document.
    pub fn svg(&self) -> String {
        let mut t = TopDown::new();
        t.poses();
        if let Some((p, scan)) = &self.scan {
            let (s, c) = p.theta.sin_cos();
            let world: Vec<[f32; 2]> = scan
                .points()
                .into_iter()
                .map(|(x, y)| [p.x + c * x - s * y, p.y + s * x + c * y])
                .filter(|q| q[0].abs() <= DRAWN_HALF && q[1].abs() <= DRAWN_HALF)
                .collect();
            let step = world.len().div_ceil(MAX_SCAN_POINTS).max(1);
            for q in world.into_iter().step_by(step) {
                t.circle(q[0], q[1], 0.012, "#1f77b4", "none", 0.0);
            }
        }
        if let Some(scene) = self.scene {
            t.objects(self.catalog, scene);
        }
        if self.path.len() > 1 {
            let step = self.path.len().div_ceil(MAX_PATH_POINTS).max(1);
            let mut pts: Vec<[f32; 2]> = self.path.iter().step_by(step).copied().collect();
            if let Some(last) = self.path.last().filter(|l| pts.last() != Some(*l)) {
                pts.push(*last);
            }
            t.polyline(&pts, "#d62728", 2.0);
        }
        if let Some(r) = self.robot {
            let (s, c) = r.theta.sin_cos();
            t.circle(r.x, r.y, 0.045, "#d62728", "#7a1010", 1.5);
            t.line([r.x, r.y], [r.x + 0.14 * c, r.y + 0.14 * s], "#7a1010", 2.5, false);
        }
        t.finish(self.title)
    }
}

/// Points on the robot's circle from one pose's base to another's, the short way round: the
/// path of a teleporting robot, drawn as the arc it stands for.
pub fn arc(from: BasePose, to: BasePose) -> Vec<[f32; 2]> {
    let (a0, a1) = (from.y.atan2(from.x), to.y.atan2(to.x));
    let mut d = a1 - a0;
    while d > std::f32::consts::PI {
        d -= std::f32::consts::TAU;
    }
    while d < -std::f32::consts::PI {
        d += std::f32::consts::TAU;
    }
    let (r0, r1) = (from.x.hypot(from.y), to.x.hypot(to.y));
    (0..=8)
        .map(|i| i as f32 / 8.0)
        .map(|f| {
            let (a, r) = (a0 + d * f, r0 + (r1 - r0) * f);
            [r * a.cos(), r * a.sin()]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::world::PoseIndex;

    fn scenarios() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
    }

    #[test]
    fn a_scenario_is_found_by_file_name_and_nothing_else() {
        let c = Catalog::embedded();
        let p = SceneRef { scenario: Some("table_a1_2.toml".into()), ..Default::default() }.pick(c, &scenarios()).unwrap();
        assert!(p.question.contains("eraser"), "{}", p.question);
        assert_eq!(p.truth(&Question::new(p.question.clone()), c), Some(roep_agent::Answer::YES));
        for bad in ["nope.toml", "../Cargo.toml", "/etc/passwd", "table_a1_2"] {
            let e = SceneRef { scenario: Some(bad.into()), ..Default::default() }.pick(c, &scenarios()).unwrap_err();
            assert!(matches!(e, WebError::UnknownScenario { .. }), "{bad}: {e}");
            assert!(e.to_string().contains("table_a1_1.toml"), "{e}");
        }
    }

    #[test]
    fn a_generated_scene_needs_a_known_level() {
        let c = Catalog::embedded();
        let p = SceneRef { level: Some("L3".into()), seed: 2, ..Default::default() }.pick(c, &scenarios()).unwrap();
        assert_eq!(p.scene.objects.len(), 2);
        assert!(SceneRef { level: Some("L9".into()), ..Default::default() }.pick(c, &scenarios()).is_err());
    }

    #[test]
    fn the_drawing_shows_the_robot_its_path_and_the_objects() {
        let c = Catalog::embedded();
        let p = SceneRef { scenario: Some("table_a1_2.toml".into()), ..Default::default() }.pick(c, &scenarios()).unwrap();
        let path = arc(PoseIndex::START.base_pose(), PoseIndex::new(1).base_pose());
        let svg =
            Drawing { catalog: c, scene: Some(&p.scene), path: &path, robot: Some(PoseIndex::new(1).base_pose()), ..Drawing::default() }
                .svg();
        assert!(svg.contains(">eraser<") && svg.contains("<polyline"), "{svg}");
        let ends = (path[0], path[path.len() - 1]);
        let (a, b) = (PoseIndex::START.base_pose(), PoseIndex::new(1).base_pose());
        assert!((ends.0[0] - a.x).abs() < 1e-4 && (ends.1[1] - b.y).abs() < 1e-4);
    }
}
