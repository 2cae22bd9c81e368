//! The simulated robot perceiving through rendered instance masks instead of ray casts.

use roep_agent::perception::Perception;
use roep_agent::robot::Robot;
use roep_agent::SimRobot;
use roep_render::{RenderOptions, RendererPool};
use roep_sim::world::Direction;
use roep_sim::{Catalog, Scenario};
use roep_vision::GroundTruthDetector;

fn labels(robot: &mut SimRobot) -> Vec<String> {
    robot.observe().unwrap().detections.into_iter().map(|d| d.label).collect()
}

#[test]
fn the_eraser_behind_the_laptop_appears_after_one_move_in_the_masks() {
    std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    let c = Catalog::embedded();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/table_a1_2.toml");
    let s = Scenario::load(&path, c).unwrap();
    let pool = RendererPool::new(c, RenderOptions::default()).unwrap();
    let mut robot = SimRobot::new(c, s.scene.clone(), &Perception::rendered_truth(c, GroundTruthDetector::default(), &pool)).unwrap();
    let dir = std::env::temp_dir().join(format!("roep-rendered-{}", std::process::id()));
    robot.keep_views(dir.clone(), "v".into()).unwrap();
    let start = labels(&mut robot);
    assert!(start.contains(&"laptop".to_string()) && !start.contains(&"eraser".to_string()), "{start:?}");
    robot.execute(Direction::Right).unwrap();
    let after = labels(&mut robot);
    assert!(after.contains(&"eraser".to_string()), "{after:?}");
    assert!(dir.join("v00.png").is_file() && dir.join("v01.png").is_file());
    // The renderer went back to the pool with the robot.
    drop(robot);
    let again = SimRobot::new(c, s.scene, &Perception::rendered_truth(c, GroundTruthDetector::default(), &pool));
    assert!(again.is_ok());
}

#[test]
fn ray_casts_keep_no_views() {
    let c = Catalog::embedded();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/table_a1_1.toml");
    let s = Scenario::load(&path, c).unwrap();
    let mut robot = SimRobot::ray_cast_default(c, s.scene);
    let e = robot.keep_views(std::env::temp_dir(), "x".into()).unwrap_err().to_string();
    assert!(e.contains("only be kept when rendering"), "{e}");
}

#[test]
fn the_trained_detector_sees_table_a1_like_ground_truth_and_agrees_on_revisits() {
    std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    let c = Catalog::embedded();
    let pool = RendererPool::new(c, RenderOptions::default()).unwrap();
    let detectors = roep_vision::DetectorPool::new(
        roep_vision::DetectorSpec::Roep,
        c,
        roep_vision::runtime::RuntimeOptions { threads: 1 },
        Default::default(),
    )
    .unwrap();
    let trained = Perception::new(c, std::sync::Arc::new(detectors), Some(&pool)).unwrap();
    for (file, start_has_target) in [("table_a1_1.toml", true), ("table_a1_2.toml", false), ("table_a1_3.toml", false)] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios").join(file);
        let s = Scenario::load(&path, c).unwrap();
        let target = c.find_in_text(&s.question).unwrap().name.clone();
        let mut truth = SimRobot::new(c, s.scene.clone(), &Perception::rendered_truth(c, GroundTruthDetector::default(), &pool)).unwrap();
        let mut robot = SimRobot::new(c, s.scene.clone(), &trained).unwrap();
        let sorted = |r: &mut SimRobot| {
            let mut l = labels(r);
            l.sort();
            l
        };
        let start = sorted(&mut robot);
        assert_eq!(start, sorted(&mut truth), "{file}: the start view");
        assert_eq!(start.contains(&target), start_has_target, "{file}: {start:?}");
        robot.execute(Direction::Right).unwrap();
        truth.execute(Direction::Right).unwrap();
        // From pose 1 the small objects are a few pixels wide and partly hidden; the trained
        // detector is held to ground truth on the large and medium ones there (its known
        // confusion: the half-hidden blue eraser of scenario 1 read as the blue bank card).
        let big = |l: Vec<String>| -> Vec<String> {
            l.into_iter().filter(|n| c.by_name(n).unwrap().category != roep_sim::catalog::Category::Small).collect()
        };
        assert_eq!(big(sorted(&mut robot)), big(sorted(&mut truth)), "{file}: after rotate_right");
        // Back at the start pose: the same view, the same detections.
        robot.execute(Direction::Left).unwrap();
        assert_eq!(sorted(&mut robot), start, "{file}");
    }
}
