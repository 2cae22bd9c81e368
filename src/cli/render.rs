//! `roep render`: render the robot's view of a generated scene or a scenario file.

use std::path::PathBuf;

use anyhow::Context;
use roep_render::image::{contact_sheet, write_depth_mm, write_mask};
use roep_render::{Backend, Look, Randomization, RenderOptions, Renderer};
use roep_sim::world::{Camera, CameraModel, PoseIndex};
use roep_sim::{Catalog, Generator, GeneratorConfig, Level, Scenario, Scene};

/// Render the robot's camera view (RGB, and optionally depth and instance mask) of a scene.
///
/// The scene is the generator's sample (--seed, --level, --index) or a scenario file.
/// Depth PNGs are 16-bit millimetres along the camera axis; mask PNGs hold the scene object
/// index + 1 per pixel (0: table, room).
///
/// Examples:
///   roep render --seed 3 --level L3 --pose 0 --out view.png --depth depth.png --mask mask.png
///   roep render --scenario scenarios/table_a1_2.toml --sheet sheet.png
///   roep render --seed 1 --level L4 --pose 5 --out big.png --size 640x480 --randomize
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Generator seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Level of the generated scene: L1, L2, L3 or L4 (or its full name, e.g. L3-2-occ).
    #[arg(long, default_value = "L4")]
    pub level: String,
    /// Index of the sample within (seed, level).
    #[arg(long, default_value_t = 0)]
    pub index: u64,
    /// Render this scenario (TOML) instead of a generated scene.
    #[arg(long, conflicts_with_all = ["seed", "level", "index"])]
    pub scenario: Option<PathBuf>,
    /// Robot pose 0..11 around the table (0 is the start pose).
    #[arg(long, default_value_t = 0)]
    pub pose: i64,
    /// Where to write the RGB image (PNG).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Also write depth (16-bit PNG, millimetres).
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Also write the instance mask (8-bit PNG, object index + 1).
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// Write a labelled contact sheet of all 12 poses.
    #[arg(long)]
    pub sheet: Option<PathBuf>,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "256x256")]
    pub size: String,
    /// Domain randomisation (light, colours, camera jitter), seeded by --look-seed.
    #[arg(long)]
    pub randomize: bool,
    #[arg(long, default_value_t = 0)]
    pub look_seed: u64,
    /// Graphics backend: auto, vulkan or gl.
    #[arg(long, default_value = "auto")]
    pub backend: String,
}

pub fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s.split_once(['x', 'X']).with_context(|| format!("--size `{s}` is not WIDTHxHEIGHT, e.g. 256x256"))?;
    let w: u32 = w.trim().parse().with_context(|| format!("--size `{s}`: width `{w}` is not a number"))?;
    let h: u32 = h.trim().parse().with_context(|| format!("--size `{s}`: height `{h}` is not a number"))?;
    anyhow::ensure!((1..=8192).contains(&w) && (1..=8192).contains(&h), "--size `{s}`: each side must be 1..8192 pixels");
    Ok((w, h))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.out.is_some() || args.sheet.is_some() || args.depth.is_some() || args.mask.is_some(),
        "nothing to write: give --out view.png, --depth, --mask or --sheet sheet.png"
    );
    anyhow::ensure!((0..12).contains(&args.pose), "--pose {} is out of range: poses are 0..11", args.pose);
    let (width, height) = parse_size(&args.size)?;
    let backend: Backend = args.backend.parse().map_err(anyhow::Error::msg)?;
    let catalog = Catalog::embedded();
    let (scene, title): (Scene, String) = match &args.scenario {
        Some(path) => {
            let s = Scenario::load(path, catalog).with_context(|| format!("loading scenario {}", path.display()))?;
            let t = format!("{}: {}", path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(), s.question);
            (s.scene, t)
        }
        None => {
            let level: Level = args.level.parse().map_err(anyhow::Error::msg)?;
            let g = Generator::new(catalog, GeneratorConfig::default());
            let s = g.sample(args.seed, level, args.index);
            let names: Vec<&str> = s.scene.objects.iter().map(|o| catalog.get(o.id).name.as_str()).collect();
            (s.scene, format!("seed {} {} #{}: {}", args.seed, level.name(), args.index, names.join(", ")))
        }
    };
    let mut renderer = Renderer::new(catalog, &RenderOptions { backend }).context("starting the renderer")?;
    let rz = Randomization::default();
    let look = if args.randomize { rz.look(args.look_seed, scene.objects.len()) } else { Look::default() };
    let prepared = renderer.prepare_with(&scene, &look)?;
    let model = CameraModel { width, height, ..CameraModel::default() };
    let camera_of = |k: i64| {
        let c = Camera::of_pose(PoseIndex::new(k), model);
        if args.randomize {
            rz.jitter(&c, args.look_seed.wrapping_add(k as u64))
        } else {
            c
        }
    };
    if args.out.is_some() || args.depth.is_some() || args.mask.is_some() {
        let camera = camera_of(args.pose);
        let frame = renderer.render(&prepared, &camera)?;
        if let Some(p) = &args.out {
            // The scene and camera go into the PNG, for `roep detect --detector gt`.
            let record = roep_render::provenance::ViewRecord::new(catalog, &scene, &camera);
            roep_render::image::write_rgb_view(p, width, height, &frame.rgb, &record)?;
            eprintln!("wrote {}", p.display());
        }
        if let Some(p) = &args.depth {
            write_depth_mm(p, &frame)?;
            eprintln!("wrote {} (16-bit depth, mm)", p.display());
        }
        if let Some(p) = &args.mask {
            write_mask(p, &frame)?;
            eprintln!("wrote {} (mask: object index + 1)", p.display());
        }
    }
    if let Some(p) = &args.sheet {
        let mut tiles = Vec::with_capacity(12);
        for k in 0..12 {
            let cam = camera_of(k);
            let frame = renderer.render(&prepared, &cam)?;
            let views = roep_render::mask_views(&mut renderer, &prepared, &cam)?;
            let seen: Vec<String> = views
                .iter()
                .zip(&scene.objects)
                .filter(|(v, _)| v.fraction >= roep_sim::visibility::Thresholds::default().visible)
                .map(|(_, o)| catalog.get(o.id).name.clone())
                .collect();
            let label = format!("pose {k}: {}", if seen.is_empty() { "-".to_string() } else { seen.join(",") });
            let max_chars = (width / 8) as usize;
            tiles.push((label.chars().take(max_chars).collect(), frame));
        }
        contact_sheet(&tiles, 4, &title).save(p)?;
        eprintln!("wrote {} (12 poses)", p.display());
    }
    Ok(())
}
