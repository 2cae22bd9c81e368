//! Every catalog object alone on the table, seen close up from the front-left and from pose 0:
//! a contact sheet for checking that the procedural models are recognisable.
//!
//! `cargo run --release -p roep-render --example gallery -- docs/sheets/gallery.png`

use roep_render::{image::contact_sheet, look_at, Frame, RenderOptions, Renderer};
use roep_sim::scene::{PlacedObject, Scene};
use roep_sim::world::{CameraModel, TABLE_HEIGHT};
use roep_sim::Catalog;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "docs/sheets/gallery.png".into());
    let catalog = Catalog::embedded();
    let mut r = Renderer::new(catalog, &RenderOptions::default())?;
    let model = CameraModel { width: 160, height: 160, hfov_deg: 40.0 };
    let mut tiles: Vec<(String, Frame)> = Vec::new();
    for spec in catalog.objects() {
        let scene = Scene { objects: vec![PlacedObject { id: spec.id, x: 0.0, y: 0.0, yaw: 0.0 }] };
        let prepared = r.prepare(&scene)?;
        let size = spec.size.iter().cloned().fold(0.0f32, f32::max);
        let dist = (size * 2.2).max(0.08);
        let target = [0.0, 0.0, TABLE_HEIGHT + 0.45 * spec.height()];
        let eye = [-0.45 * dist, -0.85 * dist, TABLE_HEIGHT + 0.45 * spec.height() + 0.5 * dist];
        let cam = look_at(eye, target, model);
        tiles.push((spec.name.clone(), r.render(&prepared, &cam)?));
    }
    contact_sheet(&tiles, 6, "roep-render: catalog objects close up").save(std::path::Path::new(&out))?;
    println!("wrote {out} ({} objects) on {}", tiles.len(), r.adapter());
    Ok(())
}
