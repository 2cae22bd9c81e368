//! Triangle meshes built from primitives: boxes with painted faces, surfaces of revolution
//! (lathes) with circular, elliptic or rounded-rectangle sections, spheres, tori and decals.
//!
//! Colours are per cell (each quad gets the colour of its centre), so a surface can be
//! "textured" procedurally by a colour function of the cell's parameters. The fourth colour
//! byte is how much the light affects the cell: 255 for ordinary surfaces, 0 for self-lit
//! ones (the laptop's screen).

use bytemuck::{Pod, Zeroable};
use std::f32::consts::TAU;

/// A cell colour: red, green, blue, then how much the light affects it (255 lit, 0 self-lit).
pub type Rgba = [u8; 4];

/// An opaque lit colour.
pub const fn rgb(r: u8, g: u8, b: u8) -> Rgba {
    [r, g, b, 255]
}

/// A colour from a catalog `[u8; 3]`.
pub fn lit(c: [u8; 3]) -> Rgba {
    [c[0], c[1], c[2], 255]
}

/// Scales a colour's brightness, keeping its light factor.
pub fn shade(c: Rgba, k: f32) -> Rgba {
    let f = |v: u8| (v as f32 * k).round().clamp(0.0, 255.0) as u8;
    [f(c[0]), f(c[1]), f(c[2]), c[3]]
}

/// Linear mix of two colours, `t` = 0 gives `a`.
pub fn mix(a: Rgba, b: Rgba, t: f32) -> Rgba {
    let t = t.clamp(0.0, 1.0);
    let f = |x: u8, y: u8| (x as f32 + (y as f32 - x as f32) * t).round() as u8;
    [f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])]
}

/// One vertex as uploaded to the GPU's vertex buffer.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    /// Position in the mesh's frame, metres, z up.
    pub pos: [f32; 3],
    /// Unit outward normal in the mesh's frame.
    pub normal: [f32; 3],
    /// Colour and light factor of the cell the vertex belongs to.
    pub color: Rgba,
}

/// A 3D point or vector `[x, y, z]`.
pub type V3 = [f32; 3];

/// Sum `a + b`.
pub fn v_add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// Difference `a - b`.
pub fn v_sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// `a` scaled by `k`.
pub fn v_scale(a: V3, k: f32) -> V3 {
    [a[0] * k, a[1] * k, a[2] * k]
}
/// Cross product `a x b` (right-handed).
pub fn v_cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
/// `a` scaled to unit length; +z for a (near) zero vector.
pub fn v_norm(a: V3) -> V3 {
    let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if l < 1e-12 {
        [0.0, 0.0, 1.0]
    } else {
        v_scale(a, 1.0 / l)
    }
}

/// An affine map: `p -> m p + t`, with `m` stored by rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Xf {
    /// The linear part, row by row.
    pub m: [[f32; 3]; 3],
    /// The translation, added after `m`, metres.
    pub t: V3,
}

impl Xf {
    /// The map that leaves every point where it is.
    pub const IDENTITY: Xf = Xf { m: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t: [0.0; 3] };

    /// A pure translation by `t`.
    pub fn translate(t: V3) -> Xf {
        Xf { t, ..Xf::IDENTITY }
    }
    /// Scaling by `s[0]`, `s[1]`, `s[2]` along x, y and z.
    pub fn scale(s: V3) -> Xf {
        Xf { m: [[s[0], 0.0, 0.0], [0.0, s[1], 0.0], [0.0, 0.0, s[2]]], t: [0.0; 3] }
    }
    /// Right-handed rotation by `a` radians about the x axis.
    pub fn rot_x(a: f32) -> Xf {
        let (s, c) = a.sin_cos();
        Xf { m: [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]], t: [0.0; 3] }
    }
    /// Right-handed rotation by `a` radians about the y axis.
    pub fn rot_y(a: f32) -> Xf {
        let (s, c) = a.sin_cos();
        Xf { m: [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], t: [0.0; 3] }
    }
    /// Right-handed rotation by `a` radians about the z axis (counter-clockwise seen from above).
    pub fn rot_z(a: f32) -> Xf {
        let (s, c) = a.sin_cos();
        Xf { m: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], t: [0.0; 3] }
    }
    /// `self` after `other`: first `other`, then `self`.
    pub fn then_after(&self, other: &Xf) -> Xf {
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.m[i][k] * other.m[k][j]).sum();
            }
        }
        Xf { m, t: self.point(other.t) }
    }
    /// The image `m p + t` of the point `p`.
    pub fn point(&self, p: V3) -> V3 {
        let m = &self.m;
        [
            m[0][0] * p[0] + m[0][1] * p[1] + m[0][2] * p[2] + self.t[0],
            m[1][0] * p[0] + m[1][1] * p[1] + m[1][2] * p[2] + self.t[1],
            m[2][0] * p[0] + m[2][1] * p[1] + m[2][2] * p[2] + self.t[2],
        ]
    }
    /// Normals map by the inverse transpose (the cofactor matrix, up to scale).
    pub fn normal(&self, n: V3) -> V3 {
        let m = &self.m;
        let c0 = v_cross(m_col(m, 1), m_col(m, 2));
        let c1 = v_cross(m_col(m, 2), m_col(m, 0));
        let c2 = v_cross(m_col(m, 0), m_col(m, 1));
        v_norm([
            c0[0] * n[0] + c1[0] * n[1] + c2[0] * n[2],
            c0[1] * n[0] + c1[1] * n[1] + c2[1] * n[2],
            c0[2] * n[0] + c1[2] * n[1] + c2[2] * n[2],
        ])
    }
}

fn m_col(m: &[[f32; 3]; 3], j: usize) -> V3 {
    [m[0][j], m[1][j], m[2][j]]
}

/// Composes transforms applied left to right: `chain(&[a, b])` applies `a` first.
pub fn chain(xs: &[Xf]) -> Xf {
    xs.iter().fold(Xf::IDENTITY, |acc, x| x.then_after(&acc))
}

/// An indexed triangle list.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// The vertices; cells do not share vertices, so each carries its cell's colour.
    pub vertices: Vec<Vertex>,
    /// Three indices into `vertices` per triangle.
    pub indices: Vec<u32>,
}

impl Mesh {
    /// An empty mesh.
    pub fn new() -> Self {
        Mesh::default()
    }

    /// Appends `other` mapped by `xf`.
    pub fn add(&mut self, other: Mesh, xf: Xf) {
        let base = self.vertices.len() as u32;
        self.vertices.extend(other.vertices.into_iter().map(|v| Vertex {
            pos: xf.point(v.pos),
            normal: xf.normal(v.normal),
            color: v.color,
        }));
        self.indices.extend(other.indices.into_iter().map(|i| i + base));
    }

    /// A quad `a b c d` (counter-clockwise seen from its front) with per-corner normals.
    pub fn quad(&mut self, p: [V3; 4], n: [V3; 4], color: Rgba) {
        let base = self.vertices.len() as u32;
        for k in 0..4 {
            self.vertices.push(Vertex { pos: p[k], normal: n[k], color });
        }
        self.indices.extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
    }

    /// A triangle with the normal `n` at all three corners.
    pub fn tri(&mut self, p: [V3; 3], n: V3, color: Rgba) {
        let base = self.vertices.len() as u32;
        for q in p {
            self.vertices.push(Vertex { pos: q, normal: n, color });
        }
        self.indices.extend_from_slice(&[base, base + 1, base + 2]);
    }

    /// Axis-aligned bounds of the vertices.
    pub fn bounds(&self) -> Option<(V3, V3)> {
        let mut it = self.vertices.iter();
        let first = it.next()?.pos;
        Some(it.fold((first, first), |(lo, hi), v| {
            (
                [lo[0].min(v.pos[0]), lo[1].min(v.pos[1]), lo[2].min(v.pos[2])],
                [hi[0].max(v.pos[0]), hi[1].max(v.pos[1]), hi[2].max(v.pos[2])],
            )
        }))
    }
}

/// Which face of a box: the axis (0 x, 1 y, 2 z) and the sign of its outward normal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Face {
    /// The axis the face is perpendicular to: 0 x, 1 y, 2 z.
    pub axis: usize,
    /// Whether the outward normal points along the positive axis.
    pub positive: bool,
}

/// A box centred at the origin with half extents `half`, each face split into `n x n` cells
/// coloured by `paint(face, u, v)`, where `u, v` in [0, 1] run along the face's two other axes
/// (in increasing axis order, as seen in world coordinates, not mirrored per face).
pub fn cuboid(half: V3, n: usize, paint: impl Fn(Face, f32, f32) -> Rgba) -> Mesh {
    let mut m = Mesh::new();
    let n = n.max(1);
    for axis in 0..3 {
        let (ua, va) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        for positive in [false, true] {
            let face = Face { axis, positive };
            let s = if positive { 1.0 } else { -1.0 };
            let mut nrm = [0.0; 3];
            nrm[axis] = s;
            for i in 0..n {
                for j in 0..n {
                    let (u0, u1) = (i as f32 / n as f32, (i + 1) as f32 / n as f32);
                    let (w0, w1) = (j as f32 / n as f32, (j + 1) as f32 / n as f32);
                    let at = |u: f32, w: f32| {
                        let mut p = [0.0; 3];
                        p[axis] = s * half[axis];
                        p[ua] = half[ua] * (2.0 * u - 1.0);
                        p[va] = half[va] * (2.0 * w - 1.0);
                        p
                    };
                    let c = paint(face, 0.5 * (u0 + u1), 0.5 * (w0 + w1));
                    let mut q = [at(u0, w0), at(u1, w0), at(u1, w1), at(u0, w1)];
                    // Keep the winding counter-clockwise seen from outside.
                    let e = v_cross(v_sub(q[1], q[0]), v_sub(q[2], q[0]));
                    if e[axis] * s < 0.0 {
                        q.swap(1, 3);
                    }
                    m.quad(q, [nrm; 4], c);
                }
            }
        }
    }
    m
}

/// A plain box.
pub fn block(half: V3, color: Rgba) -> Mesh {
    cuboid(half, 1, |_, _, _| color)
}

/// The horizontal cross-section of a lathe: the unit circle, an ellipse, or a rounded
/// rectangle (a superellipse of exponent `n`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Section {
    /// The unit circle: the profile's radius is the same in every direction.
    Circle,
    /// An ellipse whose semi-axes are the profile's radius times `sx` along x and `sy` along y.
    Ellipse {
        /// Scale of the profile's radius along x.
        sx: f32,
        /// Scale of the profile's radius along y.
        sy: f32,
    },
    /// A rounded rectangle `|x/sx|^n + |y/sy|^n = 1`, scaled by the profile's radius.
    Superellipse {
        /// Scale of the profile's radius along x.
        sx: f32,
        /// Scale of the profile's radius along y.
        sy: f32,
        /// Exponent: 2 is an ellipse, larger values give squarer corners.
        n: f32,
    },
}

impl Section {
    fn at(&self, a: f32) -> [f32; 2] {
        let (s, c) = a.sin_cos();
        match *self {
            Section::Circle => [c, s],
            Section::Ellipse { sx, sy } => [sx * c, sy * s],
            Section::Superellipse { sx, sy, n } => {
                let e = 2.0 / n;
                [sx * c.signum() * c.abs().powf(e), sy * s.signum() * s.abs().powf(e)]
            }
        }
    }
    /// Outward horizontal normal at angle `a`.
    fn normal(&self, a: f32) -> [f32; 2] {
        let h = 1e-3;
        let p0 = self.at(a - h);
        let p1 = self.at(a + h);
        let t = [p1[0] - p0[0], p1[1] - p0[1]];
        let l = t[0].hypot(t[1]).max(1e-9);
        [t[1] / l, -t[0] / l]
    }
}

/// A surface of revolution about z. `profile` lists (radius, z) from bottom to top; the
/// outward normal is to the right of the direction of travel, so a profile that climbs the
/// outside of a cup and comes down its inside draws both walls. Corners sharper than 40
/// degrees stay creased. `paint(angle, z)` colours each cell.
pub fn lathe(profile: &[[f32; 2]], segs: usize, section: Section, paint: impl Fn(f32, f32) -> Rgba) -> Mesh {
    lathe_rows(profile, segs, section, 0, paint)
}

/// A lathe whose profile is also cut into about `rows` rows of equal length, so that `paint`
/// can draw bands and labels across long straight segments (0: no extra rows). Rows cost
/// triangles, and triangles are what a software rasteriser pays for, so only labelled models
/// ask for them.
pub fn lathe_rows(profile: &[[f32; 2]], segs: usize, section: Section, rows: usize, paint: impl Fn(f32, f32) -> Rgba) -> Mesh {
    let mut m = Mesh::new();
    if profile.len() < 2 {
        return m;
    }
    let seg_n: Vec<[f32; 2]> = profile
        .windows(2)
        .map(|w| {
            let (dr, dz) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            let l = dr.hypot(dz).max(1e-9);
            [dz / l, -dr / l]
        })
        .collect();
    let crease = 40f32.to_radians().cos();
    // Normals at both ends of each segment, smoothed with the neighbour unless creased.
    let ends: Vec<([f32; 2], [f32; 2])> = (0..seg_n.len())
        .map(|s| {
            let n = seg_n[s];
            let smooth = |o: [f32; 2]| {
                if n[0] * o[0] + n[1] * o[1] > crease {
                    let v = [n[0] + o[0], n[1] + o[1]];
                    let l = v[0].hypot(v[1]).max(1e-9);
                    [v[0] / l, v[1] / l]
                } else {
                    n
                }
            };
            let a = if s > 0 { smooth(seg_n[s - 1]) } else { n };
            let b = if s + 1 < seg_n.len() { smooth(seg_n[s + 1]) } else { n };
            (a, b)
        })
        .collect();
    let segs = segs.max(3);
    let total: f32 = profile.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
    let max_row = if rows == 0 { f32::INFINITY } else { (total / rows as f32).max(1e-4) };
    for s in 0..seg_n.len() {
        let (p0, p1) = (profile[s], profile[s + 1]);
        if (p0[0] - p1[0]).abs() < 1e-9 && (p0[1] - p1[1]).abs() < 1e-9 {
            continue;
        }
        let (na, nb) = ends[s];
        // Long segments are cut into rows so that `paint` can draw bands and labels.
        let pieces = ((p1[0] - p0[0]).hypot(p1[1] - p0[1]) / max_row).ceil().max(1.0) as usize;
        for piece in 0..pieces {
            let (t0, t1) = (piece as f32 / pieces as f32, (piece + 1) as f32 / pieces as f32);
            let lerp2 = |a: [f32; 2], b: [f32; 2], t: f32| [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
            let (q0, q1) = (lerp2(p0, p1, t0), lerp2(p0, p1, t1));
            let (m0, m1) = (lerp2(na, nb, t0), lerp2(na, nb, t1));
            lathe_row(&mut m, q0, q1, m0, m1, segs, section, &paint);
        }
    }
    m
}

#[allow(clippy::too_many_arguments)]
fn lathe_row(
    m: &mut Mesh,
    p0: [f32; 2],
    p1: [f32; 2],
    na: [f32; 2],
    nb: [f32; 2],
    segs: usize,
    section: Section,
    paint: &impl Fn(f32, f32) -> Rgba,
) {
    {
        for k in 0..segs {
            let a0 = k as f32 * TAU / segs as f32;
            let a1 = (k + 1) as f32 * TAU / segs as f32;
            let pt = |p: [f32; 2], a: f32| {
                let c = section.at(a);
                [p[0] * c[0], p[0] * c[1], p[1]]
            };
            let nr = |n: [f32; 2], a: f32| {
                let h = section.normal(a);
                v_norm([n[0] * h[0], n[0] * h[1], n[1]])
            };
            let c = paint(0.5 * (a0 + a1), 0.5 * (p0[1] + p1[1]));
            m.quad([pt(p0, a0), pt(p0, a1), pt(p1, a1), pt(p1, a0)], [nr(na, a0), nr(na, a1), nr(nb, a1), nr(nb, a0)], c);
        }
    }
}

/// A closed upright cylinder from z = 0 to z = `h`.
pub fn cylinder(r: f32, h: f32, segs: usize, color: Rgba) -> Mesh {
    lathe(&[[0.0, 0.0], [r, 0.0], [r, h], [0.0, h]], segs, Section::Circle, |_, _| color)
}

/// Profile points of a sphere of radius `r` centred at z = `r` (bottom on z = 0).
pub fn sphere_profile(r: f32, rings: usize) -> Vec<[f32; 2]> {
    (0..=rings)
        .map(|i| {
            let phi = std::f32::consts::PI * i as f32 / rings as f32;
            [r * phi.sin(), r - r * phi.cos()]
        })
        .collect()
}

/// A sphere centred at the origin, painted by `(angle, z)`.
pub fn sphere(r: f32, segs: usize, rings: usize, paint: impl Fn(f32, f32) -> Rgba) -> Mesh {
    let mut m = lathe(&sphere_profile(r, rings), segs, Section::Circle, |a, z| paint(a, z - r));
    for v in &mut m.vertices {
        v.pos[2] -= r;
    }
    m
}

/// A torus around the z axis (major radius `big`, tube radius `small`), swept over the
/// angle range `a0..a1` about z.
pub fn torus(big: f32, small: f32, a0: f32, a1: f32, segs: usize, tube: usize, color: Rgba) -> Mesh {
    let mut m = Mesh::new();
    let at = |a: f32, b: f32| {
        let (sa, ca) = a.sin_cos();
        let (sb, cb) = b.sin_cos();
        let n = [cb * ca, cb * sa, sb];
        ([(big + small * cb) * ca, (big + small * cb) * sa, small * sb], n)
    };
    for i in 0..segs {
        for j in 0..tube {
            let (u0, u1) = (a0 + (a1 - a0) * i as f32 / segs as f32, a0 + (a1 - a0) * (i + 1) as f32 / segs as f32);
            let (w0, w1) = (TAU * j as f32 / tube as f32, TAU * (j + 1) as f32 / tube as f32);
            let (p00, n00) = at(u0, w0);
            let (p10, n10) = at(u1, w0);
            let (p11, n11) = at(u1, w1);
            let (p01, n01) = at(u0, w1);
            m.quad([p00, p10, p11, p01], [n00, n10, n11, n01], color);
        }
    }
    m
}

/// A flat disc of radius `r` in the z = 0 plane facing +z.
pub fn disc(r: f32, segs: usize, color: Rgba) -> Mesh {
    let mut m = Mesh::new();
    for k in 0..segs {
        let a0 = k as f32 * TAU / segs as f32;
        let a1 = (k + 1) as f32 * TAU / segs as f32;
        m.tri([[0.0; 3], [r * a0.cos(), r * a0.sin(), 0.0], [r * a1.cos(), r * a1.sin(), 0.0]], [0.0, 0.0, 1.0], color);
    }
    m
}

/// A flat rectangle of half extents `hx, hy` in the z = 0 plane facing +z.
pub fn rect(hx: f32, hy: f32, color: Rgba) -> Mesh {
    let mut m = Mesh::new();
    let n = [0.0, 0.0, 1.0];
    m.quad([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]], [n; 4], color);
    m
}

/// A ribbon of width `w` along a polyline lying on a surface, offset along the given normals.
pub fn ribbon(points: &[V3], normals: &[V3], w: f32, color: Rgba) -> Mesh {
    let mut m = Mesh::new();
    for k in 0..points.len().saturating_sub(1) {
        let (p0, p1) = (points[k], points[k + 1]);
        let (n0, n1) = (normals[k], normals[k + 1]);
        let t = v_norm(v_sub(p1, p0));
        let s0 = v_scale(v_norm(v_cross(n0, t)), 0.5 * w);
        let s1 = v_scale(v_norm(v_cross(n1, t)), 0.5 * w);
        m.quad([v_sub(p0, s0), v_add(p0, s0), v_add(p1, s1), v_sub(p1, s1)], [n0, n0, n1, n1], color);
    }
    m
}

/// A tiny deterministic hash in [0, 1) for procedural speckle.
pub fn hash01(a: f32, b: f32) -> f32 {
    let x = (a * 127.1 + b * 311.7).sin() * 43758.547;
    x - x.floor()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cuboid_has_outward_counter_clockwise_faces() {
        let m = cuboid([0.1, 0.2, 0.3], 2, |_, _, _| rgb(1, 2, 3));
        assert_eq!(m.vertices.len(), 6 * 4 * 4);
        for t in m.indices.chunks(3) {
            let [a, b, c] = [t[0], t[1], t[2]].map(|i| m.vertices[i as usize]);
            let e = v_cross(v_sub(b.pos, a.pos), v_sub(c.pos, a.pos));
            let d = e[0] * a.normal[0] + e[1] * a.normal[1] + e[2] * a.normal[2];
            assert!(d > 0.0, "inward triangle {a:?}");
        }
        let (lo, hi) = m.bounds().unwrap();
        assert_eq!(lo, [-0.1, -0.2, -0.3]);
        assert_eq!(hi, [0.1, 0.2, 0.3]);
    }

    #[test]
    fn a_lathe_cylinder_has_outward_normals_and_the_right_extent() {
        let m = cylinder(0.05, 0.1, 24, rgb(9, 9, 9));
        let (lo, hi) = m.bounds().unwrap();
        assert!((hi[0] - 0.05).abs() < 1e-5 && lo[2].abs() < 1e-6 && (hi[2] - 0.1).abs() < 1e-6);
        for v in &m.vertices {
            let c = v_sub(v.pos, [0.0, 0.0, 0.05]);
            // Outward: the normal points away from the centre.
            assert!(c[0] * v.normal[0] + c[1] * v.normal[1] + c[2] * v.normal[2] > -1e-4, "{v:?}");
        }
    }

    #[test]
    fn transforms_compose_in_order_and_keep_normals_unit() {
        let x = chain(&[Xf::translate([1.0, 0.0, 0.0]), Xf::rot_z(std::f32::consts::FRAC_PI_2)]);
        let p = x.point([0.0, 0.0, 0.0]);
        assert!((p[0]).abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-6);
        let s = Xf::scale([2.0, 1.0, 1.0]);
        let n = s.normal([1.0, 1.0, 0.0]);
        assert!(((n[0] * n[0] + n[1] * n[1]).sqrt() - 1.0).abs() < 1e-5);
        assert!(n[1] > n[0], "normals shrink along stretched axes: {n:?}");
    }
}
