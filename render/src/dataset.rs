//! Detector training data: rendered views with COCO-format annotations whose boxes and visible
//! fractions come from the instance masks.
//!
//! Every image is a pure function of (seed, image index), so a large set can be written in
//! shards (`first`, `n`) by several processes and merged by image id.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_sim::catalog::{Catalog, ObjectId, ObjectSet};
use roep_sim::scene::{apart, PlacedObject, Scene};
use roep_sim::world::{Camera, CameraModel, PoseIndex, PLACEMENT_RADIUS};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;

use crate::error::RenderError;
use crate::image::encode_rgb_view;
use crate::look::{Look, Randomization};
use crate::perception::views_from;
use crate::pool::RendererPool;
use crate::provenance::ViewRecord;

/// What to write.
#[derive(Debug, Clone)]
pub struct DatasetConfig {
    /// Number of images.
    pub n: u64,
    /// Index of the first image (for shards).
    pub first: u64,
    /// Seed of the whole set; with the image index it fixes each image's scene, pose and look.
    pub seed: u64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Domain randomisation of light, colours and camera (jittered poses).
    pub randomize: bool,
    /// At most this many objects per image (at least one).
    pub max_objects: usize,
    /// Which catalog objects to draw from (the thesis's set or all of them).
    pub objects: ObjectSet,
    /// Rendering threads, each with its own renderer.
    pub renderers: usize,
    /// PNG encoder threads beside the rendering threads.
    pub encoders: usize,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            n: 1000,
            first: 0,
            seed: 0,
            width: 256,
            height: 256,
            randomize: false,
            max_objects: 4,
            objects: ObjectSet::All,
            renderers: 2,
            encoders: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2).clamp(1, 8),
        }
    }
}

/// One image's content before rendering.
#[derive(Debug, Clone)]
pub struct ImagePlan {
    /// Image index, also its COCO image id and file name stem.
    pub index: u64,
    /// The objects on the table.
    pub scene: Scene,
    /// Which of the 12 poses around the table the view is taken from.
    pub pose: PoseIndex,
    /// The camera to render from: the pose's nominal camera, jittered when randomising.
    pub camera: Camera,
    /// Light and colours, randomised when the config asks for it.
    pub look: Look,
    /// Whether `camera` was jittered away from the pose's nominal camera.
    pub jittered: bool,
}

/// Draws image `index`: one to `max_objects` distinct objects on the table, some of them
/// placed right behind another as seen from the chosen pose (partial occlusions).
pub fn plan(catalog: &Catalog, cfg: &DatasetConfig, index: u64) -> ImagePlan {
    let mut rng =
        ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ index.wrapping_mul(0xd1b5_4a32_d192_ed03) ^ 0x64617461);
    let ids = catalog.set(cfg.objects);
    let pose = PoseIndex::new(rng.gen_range(0..12));
    let model = CameraModel { width: cfg.width, height: cfg.height, ..CameraModel::default() };
    let nominal = Camera::of_pose(pose, model);
    let want = rng.gen_range(1..=cfg.max_objects.max(1)).min(ids.len());
    let chosen: Vec<ObjectId> = ids.choose_multiple(&mut rng, want).copied().collect();
    let mut placed: Vec<PlacedObject> = Vec::with_capacity(want);
    for id in chosen {
        let r = catalog.get(id).footprint_radius();
        for _ in 0..60 {
            let yaw = rng.gen_range(0.0..std::f32::consts::TAU);
            let (x, y) = if !placed.is_empty() && rng.gen_bool(0.45) {
                // Behind an object already placed, along the view ray, offset sideways.
                let a = placed[rng.gen_range(0..placed.len())];
                let ra = catalog.get(a.id).footprint_radius();
                let (dx, dy) = (a.x - nominal.eye[0], a.y - nominal.eye[1]);
                let l = dx.hypot(dy).max(1e-6);
                let (ux, uy) = (dx / l, dy / l);
                let back = ra + r + rng.gen_range(0.01..0.08);
                let side = rng.gen_range(-1.0..1.0) * ra;
                (a.x + ux * back - uy * side, a.y + uy * back + ux * side)
            } else {
                let rr = PLACEMENT_RADIUS * rng.gen::<f32>().sqrt();
                let t = rng.gen_range(0.0..std::f32::consts::TAU);
                (rr * t.cos(), rr * t.sin())
            };
            let p = PlacedObject { id, x, y, yaw };
            if x.hypot(y) <= PLACEMENT_RADIUS && placed.iter().all(|q| apart(catalog, q, &p, 0.005)) {
                placed.push(p);
                break;
            }
        }
    }
    if placed.is_empty() {
        // Unreachable for a single object (the centre is always free), kept as a fallback.
        placed.push(PlacedObject { id: ids[0], x: 0.0, y: 0.0, yaw: 0.0 });
    }
    let scene = Scene { objects: placed };
    let rz = Randomization::default();
    let look_seed = rng.gen::<u64>();
    let (look, camera) =
        if cfg.randomize { (rz.look(look_seed, scene.objects.len()), rz.jitter(&nominal, look_seed)) } else { (Look::default(), nominal) };
    ImagePlan { index, scene, pose, camera, look, jittered: cfg.randomize }
}

#[derive(Serialize)]
struct CocoImage {
    id: u64,
    file_name: String,
    width: u32,
    height: u32,
    seed: u64,
    pose: usize,
    jittered: bool,
    randomized: bool,
    eye: [f32; 3],
    forward: [f32; 3],
}

#[derive(Serialize)]
struct CocoAnnotation {
    id: u64,
    image_id: u64,
    category_id: usize,
    /// [x, y, width, height] in pixels, from the mask.
    bbox: [f32; 4],
    area: u32,
    iscrowd: u8,
    /// Pixels seen over pixels when the object stands alone, from this camera.
    visible_fraction: f32,
    visible_pixels: u32,
    unoccluded_pixels: u32,
    /// World pose of the object on the table.
    x: f32,
    y: f32,
    yaw: f32,
}

#[derive(Serialize)]
struct CocoCategory {
    id: usize,
    name: String,
    supercategory: String,
}

/// What was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Summary {
    /// Number of images written.
    pub images: u64,
    /// Number of object annotations written, one per object with at least one visible pixel.
    pub annotations: u64,
    /// Path of the COCO `annotations.json`.
    pub annotations_file: PathBuf,
}

/// Renders and writes `cfg.n` images to `dir/images/` and their annotations to
/// `dir/annotations.json`; `progress` is called with the number of images done.
///
/// `cfg.renderers` threads each render every `cfg.renderers`-th image on a renderer of their
/// own from `pool` (one software rasteriser's fences and read-backs leave the CPU idle that
/// another one fills); PNGs are encoded on `cfg.encoders` more threads. The files and the
/// annotations do not depend on the thread counts.
pub fn write(pool: &RendererPool, cfg: &DatasetConfig, dir: &Path, progress: &(dyn Fn(u64) + Sync)) -> Result<Summary, RenderError> {
    if cfg.max_objects == 0 {
        return Err(RenderError::BadOption("the dataset needs at least one object per image (max_objects >= 1)".into()));
    }
    let catalog = pool.catalog();
    let images_dir = dir.join("images");
    std::fs::create_dir_all(&images_dir).map_err(|source| RenderError::Io { path: images_dir.clone(), source })?;
    let (tx, rx) = mpsc::sync_channel::<(PathBuf, Vec<u8>, ViewRecord)>(32);
    let rx = std::sync::Mutex::new(rx);
    let (w, h) = (cfg.width, cfg.height);
    let done = AtomicU64::new(0);
    let stop = AtomicBool::new(false);
    let renderers = cfg.renderers.clamp(1, 8) as u64;
    type Parts = Vec<(Vec<CocoImage>, Vec<CocoAnnotation>)>;
    let result: Result<Parts, RenderError> = std::thread::scope(|s| {
        let mut encoders = Vec::new();
        for _ in 0..cfg.encoders.max(1) {
            let rx = &rx;
            encoders.push(s.spawn(move || -> Result<(), RenderError> {
                loop {
                    let job = rx.lock().map_err(|_| RenderError::BadOption("an encoder thread panicked".into()))?.recv();
                    let Ok((path, rgb, record)) = job else { return Ok(()) };
                    let png = encode_rgb_view(w, h, &rgb, &record, true)
                        .map_err(|e| RenderError::Png { path: path.clone(), reason: e.to_string() })?;
                    std::fs::write(&path, png).map_err(|source| RenderError::Io { path, source })?;
                }
            }));
        }
        let mut workers = Vec::new();
        for r in 0..renderers {
            let (tx, done, stop, images_dir) = (tx.clone(), &done, &stop, &images_dir);
            workers.push(s.spawn(move || -> Result<(Vec<CocoImage>, Vec<CocoAnnotation>), RenderError> {
                let mut renderer = pool.take()?;
                let (mut images, mut annotations) = (Vec::new(), Vec::new());
                for k in (r..cfg.n).step_by(renderers as usize) {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let index = cfg.first + k;
                    let p = plan(catalog, cfg, index);
                    let rendered = renderer
                        .prepare_with(&p.scene, &p.look)
                        .and_then(|prepared| renderer.render_with_alone(&prepared, &p.camera, true));
                    let (frame, alone) = match rendered {
                        Ok(f) => f,
                        Err(e) => {
                            stop.store(true, Ordering::Relaxed);
                            return Err(e);
                        }
                    };
                    let file_name = format!("{index:07}.png");
                    annotate(&p, &frame.mask, &alone, w, &mut annotations);
                    images.push(CocoImage {
                        id: index,
                        file_name: format!("images/{file_name}"),
                        width: w,
                        height: h,
                        seed: cfg.seed,
                        pose: p.pose.index(),
                        jittered: p.jittered,
                        randomized: cfg.randomize,
                        eye: p.camera.eye,
                        forward: p.camera.forward,
                    });
                    let record = ViewRecord::new(catalog, &p.scene, &p.camera);
                    if tx.send((images_dir.join(&file_name), frame.rgb, record)).is_err() {
                        break;
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                }
                Ok((images, annotations))
            }));
        }
        drop(tx);
        let rendered: Vec<_> =
            workers.into_iter().map(|wk| wk.join().map_err(|_| RenderError::BadOption("a rendering thread panicked".into()))?).collect();
        for wk in encoders {
            wk.join().map_err(|_| RenderError::BadOption("a PNG encoder thread panicked".into()))??;
        }
        rendered.into_iter().collect()
    });
    let (mut images, mut annotations): (Vec<CocoImage>, Vec<CocoAnnotation>) = (Vec::with_capacity(cfg.n as usize), Vec::new());
    for (i, a) in result? {
        images.extend(i);
        annotations.extend(a);
    }
    images.sort_by_key(|i| i.id);
    annotations.sort_by_key(|a| a.id);
    let categories: Vec<CocoCategory> = catalog
        .objects()
        .iter()
        .map(|o| CocoCategory { id: o.id.index() + 1, name: o.name.clone(), supercategory: o.category.name().to_string() })
        .collect();
    let n_ann = annotations.len() as u64;
    let doc = serde_json::json!({
        "info": {
            "description": "roep-render synthetic table-top views (ROEP); boxes and visible fractions from instance masks",
            "seed": cfg.seed,
            "first_image": cfg.first,
            "randomized": cfg.randomize,
            "renderer": pool.adapter(),
        },
        "images": images,
        "annotations": annotations,
        "categories": categories,
    });
    let path = dir.join("annotations.json");
    let text = serde_json::to_string(&doc).map_err(|e| RenderError::BadOption(format!("serialising annotations: {e}")))?;
    std::fs::write(&path, text).map_err(|source| RenderError::Io { path: path.clone(), source })?;
    Ok(Summary { images: cfg.n, annotations: n_ann, annotations_file: path })
}

/// The annotations of one rendered image: a box and visible fraction per object in view.
fn annotate(p: &ImagePlan, mask: &[u16], alone: &[u32], width: u32, out: &mut Vec<CocoAnnotation>) {
    for (i, v) in views_from(mask, alone, width).iter().enumerate() {
        let Some(b) = v.bbox else { continue };
        let o = p.scene.objects[i];
        out.push(CocoAnnotation {
            id: p.index * 16 + i as u64 + 1,
            image_id: p.index,
            category_id: o.id.index() + 1,
            bbox: [b[0], b[1], b[2] - b[0], b[3] - b[1]],
            area: v.seen,
            iscrowd: 0,
            visible_fraction: v.fraction,
            visible_pixels: v.seen,
            unoccluded_pixels: v.unoccluded,
            x: o.x,
            y: o.y,
            yaw: o.yaw,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_are_seeded_valid_and_use_the_whole_catalog() {
        let c = Catalog::embedded();
        let cfg = DatasetConfig::default();
        let mut seen = std::collections::BTreeSet::new();
        let mut poses = std::collections::BTreeSet::new();
        let mut multi = 0;
        for i in 0..400 {
            let p = plan(c, &cfg, i);
            let q = plan(c, &cfg, i);
            assert_eq!(p.scene, q.scene);
            assert!(!p.scene.objects.is_empty() && p.scene.objects.len() <= 4);
            for (k, a) in p.scene.objects.iter().enumerate() {
                assert!(a.x.hypot(a.y) <= PLACEMENT_RADIUS + 1e-5);
                for b in &p.scene.objects[k + 1..] {
                    assert!(apart(c, a, b, 0.0), "overlap in image {i}");
                }
                seen.insert(a.id);
            }
            multi += (p.scene.objects.len() > 1) as usize;
            poses.insert(p.pose);
        }
        assert_eq!(seen.len(), c.len(), "every catalog object appears");
        assert_eq!(poses.len(), 12);
        assert!(multi > 200);
    }
}
