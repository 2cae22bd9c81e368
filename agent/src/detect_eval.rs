//! A trained detector judged twice: on fresh renders it has not seen (boxes against the
//! renderer's instance masks, counted by [`roep_vision::scoring`]), and in the ROEP task (the
//! ideal policy answering with it, against ground truth from the same rendered views).

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use roep_render::dataset::{plan, DatasetConfig};
use roep_render::{RenderError, RendererPool};
use roep_sim::generator::{Generator, GeneratorConfig, Level};
use roep_sim::Catalog;
use roep_vision::detection::BBox;
use roep_vision::runtime::RuntimeOptions;
use roep_vision::scoring::{Scored, AP_FLOOR};
use roep_vision::{GroundTruthDetector, RgbImage, TrainedDetector, VisionError};

use crate::eval::{factory, run_level, sim_robot, EvalError, LevelResult};
use crate::perception::Perception;
use crate::policy::{BuildContext, PolicySpec};

/// Why scoring stopped.
#[derive(Debug, thiserror::Error)]
pub enum DetectEvalError {
    /// Rendering a planned image failed.
    #[error("image {image}: rendering")]
    Render {
        /// The image's number in the dataset plan.
        image: u64,
        /// The renderer's error.
        #[source]
        source: RenderError,
    },
    /// The detector failed on a rendered image.
    #[error("image {image}: detecting")]
    Detect {
        /// The image's number in the dataset plan.
        image: u64,
        /// The detector's error.
        #[source]
        source: Box<VisionError>,
    },
    /// The trained detector could not be loaded from its directory.
    #[error("loading the detector")]
    Load(#[source] Box<VisionError>),
    /// No renderer could be taken from the pool.
    #[error("no renderer")]
    Renderer(#[source] RenderError),
    /// A scoring thread panicked.
    #[error("a scoring thread panicked")]
    Panicked,
    /// The task-effect episodes failed.
    #[error(transparent)]
    Eval(#[from] EvalError),
}

/// Renders and detects `cfg.n` images on `threads` threads, each with its own renderer and
/// detector; `tick` after each image. The result is in image order whatever the threads.
pub fn score_images(
    catalog: &Catalog,
    renderers: &RendererPool,
    detector_dir: &Path,
    cfg: &DatasetConfig,
    threads: u64,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<Scored>, DetectEvalError> {
    let stop = AtomicBool::new(false);
    let parts: Vec<Result<Vec<(u64, Scored)>, DetectEvalError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let stop = &stop;
                s.spawn(move || -> Result<Vec<(u64, Scored)>, DetectEvalError> {
                    let mut renderer = renderers.take().map_err(DetectEvalError::Renderer)?;
                    let mut detector = TrainedDetector::load(detector_dir, catalog, RuntimeOptions { threads: 1 })
                        .map_err(|e| DetectEvalError::Load(Box::new(e)))?;
                    let mut out = Vec::new();
                    for k in (t..cfg.n).step_by(threads as usize) {
                        if stop.load(Ordering::Relaxed) {
                            break;
                        }
                        match score_one(catalog, &mut renderer, &mut detector, cfg, cfg.first + k) {
                            Ok(sc) => out.push((k, sc)),
                            Err(e) => {
                                stop.store(true, Ordering::Relaxed);
                                return Err(e);
                            }
                        }
                        tick();
                    }
                    Ok(out)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or(Err(DetectEvalError::Panicked))).collect()
    });
    let mut all = Vec::with_capacity(cfg.n as usize);
    for p in parts {
        all.extend(p?);
    }
    all.sort_by_key(|(k, _)| *k);
    Ok(all.into_iter().map(|(_, s)| s).collect())
}

fn score_one(
    catalog: &Catalog,
    renderer: &mut roep_render::Renderer,
    detector: &mut TrainedDetector,
    cfg: &DatasetConfig,
    image: u64,
) -> Result<Scored, DetectEvalError> {
    let render = |source| DetectEvalError::Render { image, source };
    let p = plan(catalog, cfg, image);
    let prepared = renderer.prepare_with(&p.scene, &p.look).map_err(render)?;
    let (frame, alone) = renderer.render_with_alone(&prepared, &p.camera, true).map_err(render)?;
    let views = roep_render::views_from(&frame.mask, &alone, frame.width);
    let truth = p
        .scene
        .objects
        .iter()
        .zip(&views)
        .filter_map(|(o, v)| v.bbox.map(|b| (o.id, BBox::from_corners(b[0], b[1], b[2], b[3]), v.fraction)))
        .collect();
    let detect = |source| DetectEvalError::Detect { image, source: Box::new(source) };
    let rgb = RgbImage::new(frame.width, frame.height, frame.rgb).map_err(detect)?;
    let found = detector
        .find(&rgb, AP_FLOOR)
        .map_err(detect)?
        .into_iter()
        .map(|f| {
            let t = detector.threshold(f.object).unwrap_or(1.0);
            (f, f.score >= t)
        })
        .collect();
    Ok(Scored { truth, found })
}

/// The ideal policy on one level with the trained detector and with ground truth from the same
/// rendered views.
#[derive(Debug, Clone)]
pub struct TaskEffect {
    /// The level the episodes were drawn from.
    pub level: Level,
    /// The ideal policy answering from the trained detector.
    pub detector: LevelResult,
    /// The ideal policy answering from ground truth (the rendered instance masks).
    pub ground_truth: LevelResult,
}

/// [`TaskEffect`] for every level, `episodes` each, seeded by `seed`; `tick` per episode.
pub fn task_effect<'c>(
    catalog: &'c Catalog,
    renderers: &'c RendererPool<'c>,
    detectors: Arc<dyn roep_vision::DetectorSource<'c> + 'c>,
    episodes: u64,
    seed: u64,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<TaskEffect>, DetectEvalError> {
    let generator = Generator::new(catalog, GeneratorConfig::default());
    let maker = PolicySpec::rule("ideal").with_max_objects(Some(2)).prepare(&BuildContext::new(catalog)).map_err(EvalError::from)?;
    let trained = Perception::new(catalog, detectors, Some(renderers)).map_err(|e| EvalError::Episode(e.into()))?.seed(seed);
    let truth = Perception::rendered_truth(catalog, GroundTruthDetector::default(), renderers).seed(seed);
    let mut out = Vec::new();
    for level in Level::ALL {
        let run = |perception: &Perception<'c>| -> Result<LevelResult, DetectEvalError> {
            let robot = sim_robot(catalog, perception.clone());
            let records = run_level(&generator, level, episodes, seed, &factory(&maker), &robot, tick)?;
            Ok(LevelResult::from_records(level, &records))
        };
        out.push(TaskEffect { level, detector: run(&trained)?, ground_truth: run(&truth)? });
    }
    Ok(out)
}
