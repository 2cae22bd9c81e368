//! Top-down drawings of scenes as SVG: table, legs, objects, the 12 poses, lines of sight.

use std::fmt::Write;

use crate::catalog::{Catalog, Shape};
use crate::physics::{table_legs, TABLE_LEG_RADIUS};
use crate::scene::Scene;
use crate::world::{PoseIndex, PLACEMENT_RADIUS, TABLE_RADIUS};

/// Pixels per metre.
const SCALE: f32 = 260.0;
const HALF: f32 = 1.25;

fn px(x: f32) -> f32 {
    (x + HALF) * SCALE
}
fn py(y: f32) -> f32 {
    (HALF - y) * SCALE
}

/// An SVG picture being drawn in world coordinates.
pub struct TopDown {
    body: String,
}

impl Default for TopDown {
    fn default() -> Self {
        Self::new()
    }
}

impl TopDown {
    /// A canvas with the table, its legs and the placement disc.
    pub fn new() -> Self {
        let mut t = TopDown { body: String::new() };
        t.circle(0.0, 0.0, TABLE_RADIUS, "#e9dcc3", "#8a6d3b", 2.0);
        t.circle(0.0, 0.0, PLACEMENT_RADIUS, "none", "#c9b48f", 1.0);
        for [x, y] in table_legs() {
            t.circle(x, y, TABLE_LEG_RADIUS, "#8a6d3b", "none", 0.0);
        }
        t
    }

    /// Draws a circle of radius `r` metres at world (x, y); `width` is the stroke width in SVG pixels.
    pub fn circle(&mut self, x: f32, y: f32, r: f32, fill: &str, stroke: &str, width: f32) {
        let _ = writeln!(
            self.body,
            r#"<circle cx="{:.1}" cy="{:.1}" r="{:.1}" fill="{fill}" stroke="{stroke}" stroke-width="{width}"/>"#,
            px(x),
            py(y),
            r * SCALE
        );
    }

    /// Draws a line between world points `a` and `b`, dashed when `dash`.
    pub fn line(&mut self, a: [f32; 2], b: [f32; 2], stroke: &str, width: f32, dash: bool) {
        let d = if dash { r#" stroke-dasharray="4 3""# } else { "" };
        let _ = writeln!(
            self.body,
            r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{stroke}" stroke-width="{width}"{d}/>"#,
            px(a[0]),
            py(a[1]),
            px(b[0]),
            py(b[1])
        );
    }

    /// Draws an open path through world points.
    pub fn polyline(&mut self, pts: &[[f32; 2]], stroke: &str, width: f32) {
        let p: Vec<String> = pts.iter().map(|q| format!("{:.1},{:.1}", px(q[0]), py(q[1]))).collect();
        let _ = writeln!(self.body, r#"<polyline points="{}" fill="none" stroke="{stroke}" stroke-width="{width}"/>"#, p.join(" "));
    }

    /// Writes `s` horizontally centred on world (x, y), its baseline there; `size` is the font size in SVG pixels.
    pub fn text(&mut self, x: f32, y: f32, s: &str, size: f32, fill: &str) {
        let esc = s.replace('&', "&amp;").replace('<', "&lt;");
        let _ = writeln!(
            self.body,
            r#"<text x="{:.1}" y="{:.1}" font-family="sans-serif" font-size="{size}" fill="{fill}" text-anchor="middle">{esc}</text>"#,
            px(x),
            py(y)
        );
    }

    /// The scene's objects as footprints in their colours, labelled.
    pub fn objects(&mut self, catalog: &Catalog, scene: &Scene) {
        for o in &scene.objects {
            let spec = catalog.get(o.id);
            let [r, g, b] = spec.color;
            let fill = format!("#{r:02x}{g:02x}{b:02x}");
            match spec.shape {
                Shape::Box | Shape::Laptop => {
                    let (hw, hd) = (0.5 * spec.width(), 0.5 * spec.depth());
                    let (s, c) = o.yaw.sin_cos();
                    let corner = |u: f32, v: f32| [o.x + c * u - s * v, o.y + s * u + c * v];
                    let pts = [corner(-hw, -hd), corner(hw, -hd), corner(hw, hd), corner(-hw, hd)];
                    let p: Vec<String> = pts.iter().map(|q| format!("{:.1},{:.1}", px(q[0]), py(q[1]))).collect();
                    let _ = writeln!(self.body, r##"<polygon points="{}" fill="{fill}" stroke="#333" stroke-width="1"/>"##, p.join(" "));
                }
                Shape::Cylinder | Shape::Sphere => {
                    self.circle(o.x, o.y, spec.footprint_radius(), &fill, "#333", 1.0);
                }
            }
            self.text(o.x, o.y - spec.footprint_radius() - 0.035, &spec.name, 11.0, "#222");
        }
    }

    /// The 12 poses as small triangles facing the table, the start pose highlighted.
    pub fn poses(&mut self) {
        for p in PoseIndex::all() {
            let b = p.base_pose();
            let (s, c) = b.theta.sin_cos();
            let tip = [b.x + 0.06 * c, b.y + 0.06 * s];
            let l = [b.x - 0.03 * c - 0.035 * s, b.y - 0.03 * s + 0.035 * c];
            let r = [b.x - 0.03 * c + 0.035 * s, b.y - 0.03 * s - 0.035 * c];
            let fill = if p == PoseIndex::START { "#d62728" } else { "#777" };
            let _ = writeln!(
                self.body,
                r#"<polygon points="{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}" fill="{fill}"/>"#,
                px(tip[0]),
                py(tip[1]),
                px(l[0]),
                py(l[1]),
                px(r[0]),
                py(r[1])
            );
            self.text(b.x * 1.12, b.y * 1.12 - 0.015, &p.index().to_string(), 11.0, "#555");
        }
    }

    /// The finished SVG document, with `title` written at the top left.
    pub fn finish(self, title: &str) -> String {
        let size = 2.0 * HALF * SCALE;
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{size}\" height=\"{size}\" viewBox=\"0 0 {size} {size}\">\n<rect width=\"100%\" height=\"100%\" fill=\"#fafafa\"/>\n{}<text x=\"10\" y=\"20\" font-family=\"sans-serif\" font-size=\"14\">{}</text>\n</svg>\n",
            self.body,
            title.replace('&', "&amp;").replace('<', "&lt;")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::PlacedObject;

    #[test]
    fn drawing_names_every_object() {
        let c = Catalog::embedded();
        let scene = Scene {
            objects: vec![
                PlacedObject { id: c.by_name("laptop").unwrap().id, x: 0.0, y: 0.0, yaw: 0.3 },
                PlacedObject { id: c.by_name("marble").unwrap().id, x: 0.2, y: 0.2, yaw: 0.0 },
            ],
        };
        let mut t = TopDown::new();
        t.objects(c, &scene);
        t.poses();
        let svg = t.finish("test <scene>");
        assert!(svg.starts_with("<svg") && svg.contains(">laptop<") && svg.contains(">marble<"));
        assert!(svg.contains("test &lt;scene>"));
        assert_eq!(svg.matches("<polygon").count(), 1 + 12);
    }
}
