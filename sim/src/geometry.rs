//! Solid geometry of a placed object: its collision parts and the surface points on which
//! visibility is measured.
//!
//! Each object is one or more primitives (cuboid, upright cylinder, ball) in a local frame whose
//! origin is the centre of its footprint on the table top, x along its width, z up. The same
//! parts become the rapier colliders and carry the surface samples, so the ray-cast visibility
//! and the occlusion tests always agree about what an object is.

use crate::catalog::{ObjectSpec, Shape};
use std::f32::consts::{PI, TAU};

/// A primitive in an object's local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    /// A box centred on the part's centre.
    Cuboid {
        /// Half the box's extent along local x, y and z, metres.
        half: [f32; 3],
    },
    /// Axis along local z.
    Cylinder {
        /// Radius, metres.
        radius: f32,
        /// Half the length along the axis, metres.
        half_height: f32,
    },
    /// A sphere centred on the part's centre.
    Ball {
        /// Radius, metres.
        radius: f32,
    },
}

/// A primitive placed in the object's frame: centre and a tilt about the local x axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Part {
    /// The primitive's shape and size.
    pub primitive: Primitive,
    /// Centre of the primitive in the object's frame, metres.
    pub centre: [f32; 3],
    /// Rotation about the object's x axis, radians (the laptop's lid).
    pub tilt_x: f32,
}

/// Fraction of the laptop's depth taken by its base; the lid leans back over the rest.
pub const LAPTOP_BASE_DEPTH: f32 = 0.70;
/// Height of the laptop's base slab (the keyboard part), metres.
pub const LAPTOP_BASE_HEIGHT: f32 = 0.018;
/// Thickness of the laptop's lid, metres.
pub const LAPTOP_LID_THICKNESS: f32 = 0.008;

/// The parts of an object of this catalog entry.
pub fn parts(spec: &ObjectSpec) -> Vec<Part> {
    let [w, d, h] = spec.size;
    match spec.shape {
        Shape::Box => {
            vec![Part { primitive: Primitive::Cuboid { half: [0.5 * w, 0.5 * d, 0.5 * h] }, centre: [0.0, 0.0, 0.5 * h], tilt_x: 0.0 }]
        }
        Shape::Cylinder => vec![Part {
            primitive: Primitive::Cylinder { radius: 0.5 * w.max(d), half_height: 0.5 * h },
            centre: [0.0, 0.0, 0.5 * h],
            tilt_x: 0.0,
        }],
        Shape::Sphere => {
            let r = 0.5 * w.max(d).max(h);
            vec![Part { primitive: Primitive::Ball { radius: r }, centre: [0.0, 0.0, r], tilt_x: 0.0 }]
        }
        Shape::Laptop => {
            let (bd, bh) = (LAPTOP_BASE_DEPTH * d, LAPTOP_BASE_HEIGHT);
            // The lid's hinge is the base's back edge; its top reaches the box's back top edge.
            let hinge = [-0.5 * d + bd, bh];
            let top = [0.5 * d, h];
            let (dy, dz) = (top[0] - hinge[0], top[1] - hinge[1]);
            let len = dy.hypot(dz);
            // A slab standing on +z rotated about x by `tilt` leans towards +y for tilt < 0.
            let tilt = -(dy.atan2(dz));
            vec![
                Part {
                    primitive: Primitive::Cuboid { half: [0.5 * w, 0.5 * bd, 0.5 * bh] },
                    centre: [0.0, -0.5 * d + 0.5 * bd, 0.5 * bh],
                    tilt_x: 0.0,
                },
                Part {
                    primitive: Primitive::Cuboid { half: [0.5 * w, 0.5 * LAPTOP_LID_THICKNESS, 0.5 * len] },
                    centre: [0.0, hinge[0] + 0.5 * dy, hinge[1] + 0.5 * dz],
                    tilt_x: tilt,
                },
            ]
        }
    }
}

/// A point on an object's surface with its outward normal, in the object's local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// Position in the object's local frame, metres.
    pub p: [f32; 3],
    /// Unit outward normal in the object's local frame.
    pub n: [f32; 3],
}

/// About `n` points spread evenly (by area) over the surface of the parts.
pub fn surface_points(parts: &[Part], n: usize) -> Vec<SurfacePoint> {
    let areas: Vec<f32> = parts.iter().map(|p| area(&p.primitive)).collect();
    let total: f32 = areas.iter().sum();
    let mut out = Vec::with_capacity(n + 16);
    for (part, a) in parts.iter().zip(&areas) {
        let k = ((n as f32 * a / total).round() as usize).max(6);
        for sp in primitive_points(&part.primitive, k) {
            out.push(SurfacePoint { p: add(rot_x(sp.p, part.tilt_x), part.centre), n: rot_x(sp.n, part.tilt_x) });
        }
    }
    out
}

fn area(p: &Primitive) -> f32 {
    match *p {
        Primitive::Cuboid { half: [a, b, c] } => 8.0 * (a * b + b * c + a * c),
        Primitive::Cylinder { radius: r, half_height: hh } => TAU * r * r + TAU * r * 2.0 * hh,
        Primitive::Ball { radius: r } => 2.0 * TAU * r * r,
    }
}

fn primitive_points(p: &Primitive, n: usize) -> Vec<SurfacePoint> {
    match *p {
        Primitive::Cuboid { half } => cuboid_points(half, n),
        Primitive::Cylinder { radius, half_height } => cylinder_points(radius, half_height, n),
        Primitive::Ball { radius } => ball_points(radius, n),
    }
}

fn cuboid_points(h: [f32; 3], n: usize) -> Vec<SurfacePoint> {
    let faces = [(0usize, 1usize, 2usize), (1, 0, 2), (2, 0, 1)];
    let total = 8.0 * (h[0] * h[1] + h[1] * h[2] + h[0] * h[2]);
    let mut out = Vec::new();
    for (axis, u, v) in faces {
        let face_area = 4.0 * h[u] * h[v];
        let k = (n as f32 * face_area / total).max(1.0);
        // A grid with cells as square as the face allows.
        let nu = ((k * h[u] / h[v]).sqrt().round() as usize).max(1);
        let nv = ((k / nu as f32).ceil() as usize).max(1);
        for sign in [-1.0f32, 1.0] {
            for i in 0..nu {
                for j in 0..nv {
                    let mut p = [0.0; 3];
                    let mut nrm = [0.0; 3];
                    p[axis] = sign * h[axis];
                    p[u] = h[u] * (2.0 * (i as f32 + 0.5) / nu as f32 - 1.0);
                    p[v] = h[v] * (2.0 * (j as f32 + 0.5) / nv as f32 - 1.0);
                    nrm[axis] = sign;
                    out.push(SurfacePoint { p, n: nrm });
                }
            }
        }
    }
    out
}

fn cylinder_points(r: f32, hh: f32, n: usize) -> Vec<SurfacePoint> {
    let cap = PI * r * r;
    let side = TAU * r * 2.0 * hh;
    let n_cap = ((n as f32 * cap / (2.0 * cap + side)).round() as usize).max(3);
    let n_side = n.saturating_sub(2 * n_cap).max(6);
    let mut out = Vec::with_capacity(2 * n_cap + n_side);
    // Sunflower spiral on each cap: even coverage without a grid's seams.
    let golden = PI * (3.0 - 5f32.sqrt());
    for (z, nz) in [(hh, 1.0), (-hh, -1.0)] {
        for i in 0..n_cap {
            let rr = r * ((i as f32 + 0.5) / n_cap as f32).sqrt();
            let a = i as f32 * golden;
            out.push(SurfacePoint { p: [rr * a.cos(), rr * a.sin(), z], n: [0.0, 0.0, nz] });
        }
    }
    let rings = (((n_side as f32) * (2.0 * hh) / (TAU * r)).sqrt().round() as usize).max(1);
    let segs = (n_side / rings).max(6);
    for i in 0..rings {
        let z = hh * (2.0 * (i as f32 + 0.5) / rings as f32 - 1.0);
        for j in 0..segs {
            let a = (j as f32 + 0.5 * (i % 2) as f32) * TAU / segs as f32;
            out.push(SurfacePoint { p: [r * a.cos(), r * a.sin(), z], n: [a.cos(), a.sin(), 0.0] });
        }
    }
    out
}

fn ball_points(r: f32, n: usize) -> Vec<SurfacePoint> {
    let golden = PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let rr = (1.0 - z * z).sqrt();
            let a = i as f32 * golden;
            let nrm = [rr * a.cos(), rr * a.sin(), z];
            SurfacePoint { p: [r * nrm[0], r * nrm[1], r * nrm[2]], n: nrm }
        })
        .collect()
}

pub(crate) fn rot_x(p: [f32; 3], a: f32) -> [f32; 3] {
    let (s, c) = a.sin_cos();
    [p[0], c * p[1] - s * p[2], s * p[1] + c * p[2]]
}

pub(crate) fn rot_z(p: [f32; 3], a: f32) -> [f32; 3] {
    let (s, c) = a.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]
}

pub(crate) fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalog::Catalog;

    #[test]
    fn every_object_gets_about_the_asked_number_of_points_on_its_surface() {
        for spec in Catalog::embedded().objects() {
            let ps = parts(spec);
            let pts = surface_points(&ps, 96);
            assert!((60..=200).contains(&pts.len()), "{}: {}", spec.name, pts.len());
            for sp in &pts {
                let len = (sp.n[0].powi(2) + sp.n[1].powi(2) + sp.n[2].powi(2)).sqrt();
                assert!((len - 1.0).abs() < 1e-4);
                assert!(sp.p[2] >= -1e-5 && sp.p[2] <= spec.height() + 1e-4, "{} z {}", spec.name, sp.p[2]);
                assert!(sp.p[0].abs() <= 0.5 * spec.width().max(spec.depth()) + 1e-4, "{}", spec.name);
            }
        }
    }

    #[test]
    fn laptop_lid_reaches_the_catalog_height_at_the_back() {
        let c = Catalog::embedded();
        let laptop = c.by_name("laptop").unwrap();
        let pts = surface_points(&parts(laptop), 200);
        let top = pts.iter().map(|s| s.p[2]).fold(0.0, f32::max);
        let back = pts.iter().map(|s| s.p[1]).fold(f32::MIN, f32::max);
        assert!((top - laptop.height()).abs() < 0.01, "top {top}");
        assert!((back - 0.5 * laptop.depth()).abs() < 0.01, "back {back}");
    }
}
