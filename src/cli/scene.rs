//! `roep scene`: a generated (or hand-written) scene, what every pose sees, and a drawing.

use anyhow::Context;
use serde::Serialize;
use std::path::PathBuf;

use roep_sim::generator::Level;
use roep_sim::physics::SceneWorld;
use roep_sim::svg::TopDown;
use roep_sim::world::{Camera, CameraModel, PoseIndex};
use roep_sim::{Catalog, Generator, Scenario, Scene};

use super::common::{parse_seed, WorldArgs};

/// Show a scene: objects, query and truth, and per pose which objects are visible.
///
/// Examples:
///   roep scene --seed 3 --level L3
///   roep scene --seed 3 --level L3 --index 7 --json --svg scene.svg
///   roep scene --scenario scenarios/table_a1_2.toml --svg a1.svg
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    #[arg(long, default_value = "0", value_parser = parse_seed, allow_hyphen_values = true)]
    pub seed: u64,
    #[arg(long, default_value = "L4-overall")]
    pub level: Level,
    /// Which episode of the (seed, level) stream.
    #[arg(long, default_value = "0")]
    pub index: u64,
    /// A scenario file instead of a generated scene.
    #[arg(long, value_name = "TOML", conflicts_with_all = ["seed", "level", "index"])]
    pub scenario: Option<PathBuf>,
    /// Print JSON (the public description of the scene) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Draw the scene top-down.
    #[arg(long, value_name = "PATH")]
    pub svg: Option<PathBuf>,
    #[command(flatten)]
    pub world: WorldArgs,
}

#[derive(Serialize)]
struct ObjectOut {
    name: String,
    category: String,
    x: f32,
    y: f32,
    yaw_deg: f32,
    size: [f32; 3],
    /// From the start pose: `visible` (at or above the visible fraction), `partly` (between the
    /// two thresholds) or `hidden` (below the occluded fraction).
    start: &'static str,
    /// The poses from which the object counts as visible.
    visible_from: Vec<usize>,
}

#[derive(Serialize)]
struct CountsOut {
    objects: usize,
    visible_from_start: usize,
    partly_hidden_from_start: usize,
    hidden_from_start: usize,
}

#[derive(Serialize)]
struct PoseOut {
    pose: usize,
    visible: Vec<String>,
    fractions: Vec<(String, f32)>,
}

#[derive(Serialize)]
struct SceneOut {
    source: String,
    question: String,
    query: String,
    /// true/false, or how many of the query object on a counting level (or question).
    truth: roep_agent::Answer,
    scene_type: Option<String>,
    counts: CountsOut,
    objects: Vec<ObjectOut>,
    poses: Vec<PoseOut>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = args.world.catalog()?;
    let config = args.world.generator_config(catalog, &[args.level])?;
    let thresholds = config.thresholds;
    let (source, scene, query, truth, scene_type, question) = match &args.scenario {
        Some(path) => {
            let s = Scenario::load(path, catalog).with_context(|| format!("loading {}", path.display()))?;
            let q = roep_agent::Question::new(s.question.clone());
            let truth = super::narrate::scene_truth(catalog, &s.scene, &q).unwrap_or(s.truth.into());
            (path.display().to_string(), s.scene, s.query, truth, None, s.question)
        }
        None => {
            let g = Generator::new(catalog, config);
            let s = g.sample(args.seed, args.level, args.index);
            let (q, truth) = roep_agent::eval::question_and_truth(catalog, &s);
            (
                format!("seed {} level {} index {}", args.seed, args.level, args.index),
                s.scene,
                s.query,
                truth,
                Some(format!("{:?}", s.scene_type)),
                q.text,
            )
        }
    };
    let world = SceneWorld::new(catalog, &scene);
    let poses: Vec<PoseOut> = PoseIndex::all()
        .map(|p| {
            let views = world.views(&Camera::of_pose(p, CameraModel::default()));
            let name = |i: usize| catalog.get(scene.objects[i].id).name.clone();
            PoseOut {
                pose: p.index(),
                visible: views.iter().enumerate().filter(|(_, v)| v.fraction >= thresholds.visible).map(|(i, _)| name(i)).collect(),
                fractions: views.iter().enumerate().map(|(i, v)| (name(i), v.fraction)).collect(),
            }
        })
        .collect();
    let start_state = |i: usize| {
        let f = poses[0].fractions[i].1;
        if f >= thresholds.visible {
            "visible"
        } else if f >= thresholds.occluded {
            "partly"
        } else {
            "hidden"
        }
    };
    let n_in = |state: &str| (0..scene.objects.len()).filter(|&i| start_state(i) == state).count();
    let counts = CountsOut {
        objects: scene.objects.len(),
        visible_from_start: n_in("visible"),
        partly_hidden_from_start: n_in("partly"),
        hidden_from_start: n_in("hidden"),
    };
    let out = SceneOut {
        source,
        question,
        query: catalog.get(query).name.clone(),
        truth,
        scene_type,
        counts,
        objects: scene
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let s = catalog.get(o.id);
                ObjectOut {
                    name: s.name.clone(),
                    category: s.category.name().into(),
                    x: o.x,
                    y: o.y,
                    yaw_deg: o.yaw.to_degrees(),
                    size: s.size,
                    start: start_state(i),
                    visible_from: poses.iter().filter(|p| p.fractions[i].1 >= thresholds.visible).map(|p| p.pose).collect(),
                }
            })
            .collect(),
        poses,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_text(&out);
    }
    if let Some(path) = &args.svg {
        std::fs::write(path, draw(catalog, &scene, &world, &out)).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn print_text(out: &SceneOut) {
    println!("{}: \"{}\" truth: {}", out.source, out.question, out.truth);
    if let Some(t) = &out.scene_type {
        println!("scene type: {t}");
    }
    for o in &out.objects {
        println!(
            "  {:<16} {:<6} at ({:+.3}, {:+.3}) m, yaw {:>6.1} deg, size {:.3} x {:.3} x {:.3} m, {} from the start, visible from poses {:?}",
            o.name, o.category, o.x, o.y, o.yaw_deg, o.size[0], o.size[1], o.size[2], o.start, o.visible_from
        );
    }
    let c = &out.counts;
    println!(
        "{} objects: {} visible, {} partly hidden, {} hidden from the start pose",
        c.objects, c.visible_from_start, c.partly_hidden_from_start, c.hidden_from_start
    );
    println!("visible fraction per pose:");
    for p in &out.poses {
        let f: Vec<String> = p.fractions.iter().map(|(n, v)| format!("{n} {:.2}", v)).collect();
        println!("  pose {:>2}: sees [{}]  ({})", p.pose, p.visible.join(", "), f.join(", "));
    }
}

fn draw(catalog: &Catalog, scene: &Scene, _world: &SceneWorld, out: &SceneOut) -> String {
    let mut t = TopDown::new();
    t.poses();
    // Lines of sight from the start pose: solid to seen objects, dashed to hidden ones.
    let eye = PoseIndex::START.base_pose();
    for (o, (name, frac)) in scene.objects.iter().zip(&out.poses[0].fractions) {
        let seen = out.poses[0].visible.contains(name);
        t.line([eye.x, eye.y], [o.x, o.y], if seen { "#2ca02c" } else { "#d62728" }, 1.2, !seen);
        let _ = frac;
    }
    t.objects(catalog, scene);
    t.finish(&format!("{} | {} (truth {})", out.source, out.question, out.truth))
}
