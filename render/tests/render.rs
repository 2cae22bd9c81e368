//! End-to-end renderer tests: determinism, golden images, mask and depth sanity.
//!
//! Golden images live in tests/golden/; regenerate them with `ROEP_BLESS=1 cargo test -p
//! roep-render --test render` after a deliberate change to the models or the lighting.

use roep_render::image::{read_rgb, write_rgb};
use roep_render::{mask_views, Frame, RenderOptions, Renderer};
use roep_sim::catalog::Catalog;
use roep_sim::physics::SceneWorld;
use roep_sim::scene::{PlacedObject, Scene};
use roep_sim::world::{dot, norm, sub, Camera, CameraModel, PoseIndex, TABLE_HEIGHT};
use roep_sim::{Generator, GeneratorConfig, Level};
use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

/// One renderer for all tests: device creation is the slow part on a software rasteriser.
fn renderer() -> std::sync::MutexGuard<'static, Renderer> {
    static R: OnceLock<Mutex<Renderer>> = OnceLock::new();
    R.get_or_init(|| {
        Mutex::new(Renderer::new(Catalog::embedded(), &RenderOptions::default()).expect("a renderer (install mesa-vulkan-drivers)"))
    })
    .lock()
    .unwrap_or_else(|e| e.into_inner())
}

fn place(name: &str, x: f32, y: f32, yaw: f32) -> PlacedObject {
    PlacedObject { id: Catalog::embedded().by_name(name).unwrap().id, x, y, yaw }
}

fn demo_scene() -> Scene {
    Scene {
        objects: vec![
            place("laptop", 0.05, 0.08, 0.0),
            place("mug", 0.25, -0.15, 0.0),
            place("apple", -0.2, -0.1, 0.0),
            place("eraser", 0.2, 0.32, 0.3),
        ],
    }
}

fn small() -> CameraModel {
    CameraModel { width: 64, height: 64, ..CameraModel::default() }
}

#[test]
fn the_same_scene_and_pose_render_to_identical_bytes() {
    let mut r = renderer();
    let p = r.prepare(&demo_scene()).unwrap();
    let cam = Camera::of_pose(PoseIndex::new(2), CameraModel::default());
    let a = r.render(&p, &cam).unwrap();
    // Another frame in between, so state left behind by a different scene would show.
    let other = r.prepare(&Scene { objects: vec![place("teddy_bear", 0.0, 0.0, 1.0)] }).unwrap();
    r.render(&other, &Camera::of_pose(PoseIndex::new(7), CameraModel::default())).unwrap();
    let b = r.render(&p, &cam).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.rgb.len(), 256 * 256 * 3);
}

fn golden(name: &str, frame: &Frame) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name);
    if std::env::var_os("ROEP_BLESS").is_some() {
        write_rgb(&path, frame.width, frame.height, &frame.rgb).unwrap();
        return;
    }
    let (w, h, want) = read_rgb(&path).unwrap_or_else(|e| panic!("{e}; run with ROEP_BLESS=1 to create it"));
    assert_eq!((w, h), (frame.width, frame.height));
    // Backends may differ by rounding and at edges: a few levels per channel everywhere,
    // anything at no more than 2% of the pixels.
    let mut off = 0;
    for (a, b) in frame.rgb.chunks(3).zip(want.chunks(3)) {
        if a.iter().zip(b).any(|(x, y)| x.abs_diff(*y) > 6) {
            off += 1;
        }
    }
    let n = (w * h) as usize;
    assert!(off * 50 <= n, "{name}: {off} of {n} pixels differ from the golden image (ROEP_BLESS=1 regenerates it)");
}

#[test]
fn views_match_the_golden_images() {
    let mut r = renderer();
    let p = r.prepare(&demo_scene()).unwrap();
    for k in [0, 4, 9] {
        let f = r.render(&p, &Camera::of_pose(PoseIndex::new(k), small())).unwrap();
        golden(&format!("demo_pose{k}.png"), &f);
    }
}

#[test]
fn a_visible_laptop_covers_far_more_pixels_than_a_marble() {
    let mut r = renderer();
    let scene = Scene { objects: vec![place("laptop", -0.1, 0.1, 0.0), place("marble", 0.25, -0.1, 0.0)] };
    let p = r.prepare(&scene).unwrap();
    let f = r.render(&p, &Camera::of_pose(PoseIndex::START, CameraModel::default())).unwrap();
    let c = f.mask_counts(2);
    assert!(c[1] > 0, "the marble is in view");
    assert!(c[0] > 50 * c[1], "laptop {} vs marble {}", c[0], c[1]);
}

#[test]
fn an_object_the_generator_hid_at_l3_is_mostly_hidden_in_the_start_view_mask() {
    let catalog = Catalog::embedded();
    let g = Generator::new(catalog, GeneratorConfig::default());
    let mut r = renderer();
    let cam = Camera::of_pose(PoseIndex::START, CameraModel::default());
    let (mut hidden, mut small) = (0, 0);
    let n = 12;
    for i in 0..n {
        let s = g.sample(5, Level::L3, i);
        let world = SceneWorld::new(catalog, &s.scene);
        let rays = world.views(&cam);
        // The occluded one is the object the ray casts see least of.
        let k = if rays[0].fraction < rays[1].fraction { 0 } else { 1 };
        let p = r.prepare(&s.scene).unwrap();
        let views = mask_views(&mut r, &p, &cam).unwrap();
        eprintln!(
            "sample {i}: {} behind {}: mask {:.2} ray {:.2}",
            catalog.get(s.scene.objects[k].id).name,
            catalog.get(s.scene.objects[1 - k].id).name,
            views[k].fraction,
            rays[k].fraction
        );
        hidden += (views[k].fraction < 0.25) as usize;
        small += (views[k].fraction < 0.5) as usize;
        assert!(views[1 - k].fraction > 0.9, "sample {i}: the occluder is in full view");
    }
    // Models are a little slimmer than their collision solids (a pitcher's handle leaves air
    // in its cylinder), so a few occluded objects peek out more in the mask than to the rays.
    assert!(small + 2 >= n as usize, "only {small} of {n} occluded objects are under half visible in the mask");
    assert!(hidden * 3 >= 2 * n as usize, "only {hidden} of {n} occluded objects are well hidden in the mask");
}

#[test]
fn depth_at_the_table_centre_is_the_distance_along_the_view_axis() {
    let mut r = renderer();
    let p = r.prepare(&Scene::default()).unwrap();
    for k in [0, 5] {
        let cam = Camera::of_pose(PoseIndex::new(k), CameraModel::default());
        let f = r.render(&p, &cam).unwrap();
        // The table centre projects to the image centre; depth there is along `forward`.
        let want = dot(sub([0.0, 0.0, TABLE_HEIGHT], cam.eye), cam.forward);
        let got = 0.25 * (f.depth_at(127, 127) + f.depth_at(128, 127) + f.depth_at(127, 128) + f.depth_at(128, 128));
        assert!((got - want).abs() < 0.01, "pose {k}: depth {got}, expected {want}");
        assert!((want - norm(sub([0.0, 0.0, TABLE_HEIGHT], cam.eye))).abs() < 1e-3);
        assert!(f.mask.iter().all(|&m| m == 0), "an empty table has no instances");
        // Floor in the lower corners is farther than the table.
        assert!(f.depth_at(2, 253) > got || f.depth_at(253, 253) > got);
    }
}

#[test]
fn a_lone_object_is_fully_visible_and_its_box_matches_its_projection() {
    let mut r = renderer();
    let catalog = Catalog::embedded();
    let scene = Scene { objects: vec![place("cracker_box", 0.1, 0.0, 0.4)] };
    let p = r.prepare(&scene).unwrap();
    let cam = Camera::of_pose(PoseIndex::new(3), CameraModel::default());
    let v = mask_views(&mut r, &p, &cam).unwrap();
    assert_eq!(v[0].fraction, 1.0);
    let ray = SceneWorld::new(catalog, &scene).view_of(0, &cam);
    let (mb, rb) = (v[0].bbox.unwrap(), ray.bbox.unwrap());
    for k in 0..4 {
        assert!((mb[k] - rb[k]).abs() < 6.0, "mask box {mb:?} vs ray-cast box {rb:?}");
    }
}

#[test]
fn bad_sizes_are_errors_not_panics() {
    let mut r = renderer();
    let p = r.prepare(&Scene::default()).unwrap();
    let cam = Camera::of_pose(PoseIndex::START, CameraModel { width: 0, height: 10, ..CameraModel::default() });
    let e = r.render(&p, &cam).unwrap_err();
    assert!(e.to_string().contains("between 1 and"), "{e}");
}

#[test]
fn a_scene_with_more_objects_than_the_atlas_holds_says_so() {
    // 4,900 marbles: the image size is fine; the error must name the object count instead.
    let mut r = renderer();
    let objects = (0..4900).map(|i| place("marble", -0.35 + 0.01 * (i % 70) as f32, -0.35 + 0.01 * (i / 70) as f32, 0.0)).collect();
    let p = r.prepare(&Scene { objects }).unwrap();
    let cam = Camera::of_pose(PoseIndex::START, CameraModel::default());
    let e = r.render_with_alone(&p, &cam, false).unwrap_err();
    assert!(matches!(e, roep_render::RenderError::TooManyObjects { objects: 4900, .. }), "{e}");
    assert!(e.to_string().contains("4900 objects") && e.to_string().contains("at most"), "{e}");
    // The renderer still works afterwards.
    let p = r.prepare(&demo_scene()).unwrap();
    assert_eq!(r.render_with_alone(&p, &Camera::of_pose(PoseIndex::START, small()), false).unwrap().1.len(), 4);
}

#[test]
fn the_alone_atlas_counts_what_each_object_covers_on_its_own() {
    // The atlas draws each object only inside its projected bounds; the single-object pass
    // draws the whole frame. They must agree pixel for pixel, at every pose, with jitter, and
    // for objects near the image border or partly out of view.
    let catalog = Catalog::embedded();
    let g = Generator::new(catalog, GeneratorConfig::default());
    let rz = roep_render::Randomization::default();
    let mut r = renderer();
    let mut checked = 0;
    for i in 0..6u64 {
        let s = g.sample(11, Level::L4, i);
        let mut scene = s.scene.clone();
        scene.objects.push(place("laptop", 0.0, -0.45, 1.0));
        let p = r.prepare(&scene).unwrap();
        for k in [0i64, 3, 7, 11] {
            let nominal = Camera::of_pose(PoseIndex::new(k), CameraModel { width: 96, height: 80, ..CameraModel::default() });
            for cam in [nominal, rz.jitter(&nominal, i * 31 + k as u64)] {
                let (_, alone) = r.render_with_alone(&p, &cam, false).unwrap();
                for (j, &n) in alone.iter().enumerate() {
                    assert_eq!(n, r.alone_pixels(&p, &cam, j).unwrap(), "scene {i}, pose {k}, object {j}");
                    checked += (n > 0) as usize;
                }
            }
        }
    }
    assert!(checked > 60, "only {checked} objects were in view");
}

#[test]
fn a_dataset_is_the_same_whatever_the_thread_counts_and_its_boxes_are_sound() {
    use roep_render::dataset::{self, DatasetConfig};
    let pool = roep_render::RendererPool::new(Catalog::embedded(), RenderOptions::default()).unwrap();
    let base = std::env::temp_dir().join(format!("roep-dataset-test-{}", std::process::id()));
    let write = |renderers: usize, encoders: usize| {
        let dir = base.join(format!("r{renderers}e{encoders}"));
        let cfg = DatasetConfig { n: 14, seed: 3, renderers, encoders, randomize: true, ..DatasetConfig::default() };
        let s = dataset::write(&pool, &cfg, &dir, &|_| {}).unwrap();
        assert_eq!(s.images, 14);
        dir
    };
    let (a, b) = (write(1, 1), write(3, 2));
    let text = std::fs::read_to_string(a.join("annotations.json")).unwrap();
    assert_eq!(text, std::fs::read_to_string(b.join("annotations.json")).unwrap());
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let images = doc["images"].as_array().unwrap();
    assert_eq!(images.iter().map(|i| i["id"].as_u64().unwrap()).collect::<Vec<_>>(), (0..14).collect::<Vec<_>>());
    for i in images {
        let f = i["file_name"].as_str().unwrap();
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f}");
        let img = read_rgb(&a.join(f)).unwrap();
        assert_eq!((img.0, img.1), (256, 256));
    }
    let anns = doc["annotations"].as_array().unwrap();
    let mut partly = 0;
    for an in anns {
        let bb: Vec<f64> = an["bbox"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(bb[0] >= 0.0 && bb[1] >= 0.0 && bb[2] > 0.0 && bb[3] > 0.0 && bb[0] + bb[2] <= 256.0 && bb[1] + bb[3] <= 256.0, "{an}");
        let (seen, alone) = (an["visible_pixels"].as_u64().unwrap(), an["unoccluded_pixels"].as_u64().unwrap());
        assert!(seen <= alone && seen as f64 <= bb[2] * bb[3], "{an}");
        partly += (an["visible_fraction"].as_f64().unwrap() < 0.9) as usize;
    }
    assert!(anns.len() >= 14 && partly > 0, "{} annotations, {partly} partly hidden", anns.len());
    let _ = std::fs::remove_dir_all(&base);
}
