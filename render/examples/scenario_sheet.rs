//! A labelled 12-pose contact sheet of a scenario file (what `roep render --sheet` writes).
//!
//! `cargo run --release -p roep-render --example scenario_sheet -- scenarios/table_a1_2.toml docs/sheets/table_a1_2.png`

use roep_render::{image::contact_sheet, mask_views, RenderOptions, Renderer};
use roep_sim::world::{Camera, CameraModel, PoseIndex};
use roep_sim::{Catalog, Scenario};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut a = std::env::args().skip(1);
    let (input, out) =
        (a.next().ok_or("usage: scenario_sheet SCENARIO.toml OUT.png")?, a.next().ok_or("usage: scenario_sheet SCENARIO.toml OUT.png")?);
    let catalog = Catalog::embedded();
    let s = Scenario::load(std::path::Path::new(&input), catalog)?;
    let mut r = Renderer::new(catalog, &RenderOptions::default())?;
    let p = r.prepare(&s.scene)?;
    let mut tiles = Vec::new();
    for pose in PoseIndex::all() {
        let cam = Camera::of_pose(pose, CameraModel::default());
        let f = r.render(&p, &cam)?;
        let v = mask_views(&mut r, &p, &cam)?;
        let seen: Vec<&str> =
            v.iter().zip(&s.scene.objects).filter(|(v, _)| v.fraction >= 0.5).map(|(_, o)| catalog.get(o.id).name.as_str()).collect();
        tiles.push((format!("pose {}: {}", pose.index(), seen.join(",")).chars().take(32).collect(), f));
    }
    contact_sheet(&tiles, 4, &format!("{}: {}", s.title, s.question)).save(std::path::Path::new(&out))?;
    println!("wrote {out}");
    Ok(())
}
