//! Procedural models of the catalog's objects, one function per `model` name, and the room.
//!
//! Each model is built in its object's local frame (origin at the centre of its footprint on
//! the table top, x along the catalog width, y along its depth, z up) and kept inside the
//! object's collision parts (`roep_sim::geometry::parts`) where that is sensible, so mask
//! visibility and ray-cast visibility talk about the same solid. Pose 0 looks along +y, so the
//! -y side is an object's front at yaw 0.

use roep_sim::catalog::ObjectSpec;
use roep_sim::geometry::{self, Primitive};
use roep_sim::physics::{table_legs, TABLE_LEG_RADIUS, TABLE_TOP_THICKNESS};
use roep_sim::world::{TABLE_HEIGHT, TABLE_RADIUS};
use std::f32::consts::{FRAC_PI_2, PI, TAU};

use crate::mesh::*;

/// Decals sit this far above the surface they are printed on.
const DECAL: f32 = 0.0004;

/// The procedural model names the renderer knows.
pub const MODELS: &[&str] = &[
    "cracker_box",
    "cleanser_bottle",
    "laptop",
    "pitcher",
    "potted_plant",
    "wine_bottle",
    "teddy_bear",
    "electric_kettle",
    "apple",
    "baseball",
    "foam_brick",
    "mug",
    "rubiks_cube",
    "meat_can",
    "coffee_can",
    "pear",
    "bolt",
    "dice",
    "key",
    "marble",
    "playing_card",
    "battery",
    "button_battery",
    "pencil",
    "eraser",
    "coin",
    "bank_card",
];

/// The mesh of a catalog object, or `None` when its `model` is unknown.
pub fn object_mesh(spec: &ObjectSpec) -> Option<Mesh> {
    let [w, d, h] = spec.size;
    let c = lit(spec.color);
    Some(match spec.model.as_str() {
        "cracker_box" => cracker_box(w, d, h, c),
        "cleanser_bottle" => cleanser_bottle(w, d, h, c),
        "laptop" => laptop(spec, c),
        "pitcher" => pitcher(w, d, h, c),
        "potted_plant" => potted_plant(w, d, h, c),
        "wine_bottle" => wine_bottle(w, d, h, c),
        "teddy_bear" => teddy_bear(w, d, h, c),
        "electric_kettle" => electric_kettle(w, d, h, c),
        "apple" => apple(w, d, h, c),
        "baseball" => baseball(w, d, h, c),
        "foam_brick" => foam_brick(w, d, h, c),
        "mug" => mug(w, d, h, c),
        "rubiks_cube" => rubiks_cube(w, d, h, c),
        "meat_can" => meat_can(w, d, h, c),
        "coffee_can" => coffee_can(w, d, h, c),
        "pear" => pear(w, d, h, c),
        "bolt" => bolt(w, d, h, c),
        "dice" => dice(w, d, h, c),
        "key" => key(w, d, h, c),
        "marble" => marble(w, d, h, c),
        "playing_card" => playing_card(w, d, h, c),
        "battery" => battery(w, d, h, c),
        "button_battery" => button_battery(w, d, h, c),
        "pencil" => pencil(w, d, h, c),
        "eraser" => eraser(w, d, h, c),
        "coin" => coin(w, d, h, c),
        "bank_card" => bank_card(w, d, h, c),
        _ => return None,
    })
}

fn at(x: f32, y: f32, z: f32) -> Xf {
    Xf::translate([x, y, z])
}

/// Offsets along a face's outward normal: a decal on face `f` of a box with half `half`.
fn face_decal(half: V3, f: Face, centre_u: f32, centre_v: f32, hu: f32, hv: f32, color: Rgba) -> Mesh {
    // A rect in the z = 0 plane facing +z, rotated onto the face.
    let mut m = Mesh::new();
    let r = rect(hu, hv, color);
    let s = if f.positive { 1.0 } else { -1.0 };
    let xf = match (f.axis, f.positive) {
        (2, true) => at(centre_u, centre_v, half[2] + DECAL),
        (2, false) => chain(&[Xf::rot_x(PI), at(centre_u, centre_v, -half[2] - DECAL)]),
        // Faces of y: u along x, v along z.
        (1, _) => chain(&[Xf::rot_x(-s * FRAC_PI_2), at(centre_u, s * (half[1] + DECAL), centre_v)]),
        // Faces of x: u along y, v along z.
        _ => chain(&[Xf::rot_z(FRAC_PI_2), Xf::rot_y(s * FRAC_PI_2), at(s * (half[0] + DECAL), centre_u, centre_v)]),
    };
    let r = match f.axis {
        // rot_x(-pi/2) maps the rect's y to z, so (hu, hv) stay (x, z) extents.
        1 => r,
        // For x faces build the rect with u along the rect's y after rot_z: swap extents.
        0 => rect(hv, hu, color),
        _ => r,
    };
    m.add(r, xf);
    m
}

// ------------------------------------------------------------------------------------ Large

fn cracker_box(w: f32, d: f32, h: f32, red: Rgba) -> Mesh {
    let yellow = rgb(246, 200, 40);
    let white = rgb(250, 246, 235);
    let mut m = cuboid([0.5 * w, 0.5 * d, 0.5 * h], 20, |f, u, v| {
        if f.axis == 2 {
            return shade(red, 0.9);
        }
        let band = (0.52..0.7).contains(&v);
        let logo = f.axis == 1 && (0.22..0.45).contains(&v) && ((u - 0.5) / 0.32).powi(2) + ((v - 0.335) / 0.1).powi(2) < 1.0;
        let cracker = f.axis == 1 && (0.05..0.18).contains(&v) && (0.15..0.85).contains(&u);
        if logo {
            white
        } else if band {
            yellow
        } else if cracker {
            rgb(214, 160, 80)
        } else {
            red
        }
    });
    for v in &mut m.vertices {
        v.pos[2] += 0.5 * h;
    }
    m
}

fn cleanser_bottle(w: f32, d: f32, h: f32, blue: Rgba) -> Mesh {
    let white = rgb(245, 245, 245);
    let (rx, ry) = (0.5 * w, 0.5 * d);
    // Unit-radius profile, stretched to the footprint by the elliptic section.
    let prof = [
        [0.0, 0.0],
        [0.9, 0.0],
        [1.0, 0.01 * h],
        [1.0, 0.6 * h],
        [0.9, 0.66 * h],
        [0.55, 0.74 * h],
        [0.36, 0.8 * h],
        [0.34, 0.84 * h],
        [0.0, 0.84 * h],
    ];
    let section = Section::Superellipse { sx: rx, sy: ry, n: 3.0 };
    let mut m = lathe_rows(&prof, 40, section, 40, |a, z| {
        // The label faces -y (front) and +y.
        let s = a.sin();
        if (0.18 * h..0.5 * h).contains(&z) && s.abs() > 0.55 {
            if (0.36 * h..0.42 * h).contains(&z) {
                rgb(220, 40, 40)
            } else {
                white
            }
        } else {
            blue
        }
    });
    let cap = lathe(
        &[[0.0, 0.84 * h], [0.4, 0.84 * h], [0.4, 0.95 * h], [0.3, h], [0.0, h]],
        24,
        Section::Ellipse { sx: rx.min(ry), sy: rx.min(ry) },
        |_, _| white,
    );
    m.add(cap, Xf::IDENTITY);
    m
}

fn laptop(spec: &ObjectSpec, silver: Rgba) -> Mesh {
    let mut m = Mesh::new();
    let parts = geometry::parts(spec);
    let keys = rgb(38, 38, 42);
    let screen = [70, 140, 235, 0];
    for (k, part) in parts.iter().enumerate() {
        let Primitive::Cuboid { half } = part.primitive else { continue };
        let xf = chain(&[Xf::rot_x(part.tilt_x), Xf::translate(part.centre)]);
        if k == 0 {
            // Base: a keyboard well and a trackpad on top.
            let base = cuboid(half, 24, |f, u, v| {
                if f.axis == 2 && f.positive {
                    let kb = (0.07..0.93).contains(&u) && (0.45..0.93).contains(&v);
                    let key_gap = kb && ((u * 60.0).fract() < 0.15 || (v * 24.0).fract() < 0.2);
                    let pad = (0.36..0.64).contains(&u) && (0.08..0.36).contains(&v);
                    if key_gap {
                        shade(keys, 0.6)
                    } else if kb {
                        keys
                    } else if pad {
                        shade(silver, 0.85)
                    } else {
                        silver
                    }
                } else {
                    shade(silver, 0.95)
                }
            });
            m.add(base, xf);
        } else {
            // Lid: the -y face (towards the user) is the screen inside a dark bezel.
            let lid = cuboid(half, 24, |f, u, v| {
                if f.axis == 1 && !f.positive {
                    if (0.05..0.95).contains(&u) && (0.07..0.93).contains(&v) {
                        // A lit desktop: a gradient with a window.
                        let win = (0.2..0.6).contains(&u) && (0.45..0.8).contains(&v);
                        if win {
                            [235, 240, 250, 0]
                        } else {
                            mix(screen, [30, 70, 170, 0], v)
                        }
                    } else {
                        rgb(20, 20, 22)
                    }
                } else {
                    silver
                }
            });
            m.add(lid, xf);
        }
    }
    m
}

fn pitcher(w: f32, d: f32, h: f32, blue: Rgba) -> Mesh {
    let r = 0.5 * w.max(d);
    // Body radius leaves room for the handle (+x) and the spout (-x) inside the cylinder.
    let rb = 0.8 * r;
    let prof = [
        [0.0, 0.0],
        [0.85 * rb, 0.0],
        [rb, 0.04 * h],
        [rb, 0.55 * h],
        [0.9 * rb, 0.85 * h],
        [0.95 * rb, h],
        [0.9 * rb, h],
        [0.85 * rb, 0.85 * h],
        [0.92 * rb, 0.55 * h],
        [0.0, 0.1 * h],
    ];
    let mut m = lathe(&prof, 40, Section::Circle, |_, z| if z > 0.97 * h { shade(blue, 1.1) } else { blue });
    // Spout: a wedge at -x near the rim.
    let spout =
        lathe(&[[0.0, 0.0], [0.02 * r, 0.0], [0.24 * r, 0.14 * h], [0.0, 0.14 * h]], 12, Section::Ellipse { sx: 1.0, sy: 0.6 }, |_, _| {
            blue
        });
    m.add(spout, chain(&[Xf::rot_y(-0.6), at(-0.85 * rb, 0.0, 0.83 * h)]));
    // Handle: a squashed half torus on +x.
    let hh = torus(0.3 * h, 0.06 * r, -FRAC_PI_2, FRAC_PI_2, 16, 8, shade(blue, 0.9));
    m.add(hh, chain(&[Xf::rot_x(FRAC_PI_2), Xf::scale([(r - rb) / (0.3 * h) * 0.8, 1.0, 1.0]), at(0.9 * rb, 0.0, 0.55 * h)]));
    m
}

fn potted_plant(w: f32, d: f32, h: f32, green: Rgba) -> Mesh {
    let r = 0.5 * w.min(d);
    let terracotta = rgb(190, 95, 55);
    let ph = 0.38 * h;
    let rp = 0.72 * r;
    let pot = [
        [0.0, 0.0],
        [0.75 * rp, 0.0],
        [0.92 * rp, 0.8 * ph],
        [rp, 0.82 * ph],
        [rp, ph],
        [0.9 * rp, ph],
        [0.88 * rp, 0.92 * ph],
        [0.0, 0.92 * ph],
    ];
    let mut m = lathe(&pot, 32, Section::Circle, |_, z| {
        if z > 0.92 * ph - 1e-4 && z < ph - 0.002 && z > 0.93 * ph {
            shade(terracotta, 0.9)
        } else if z >= 0.915 * ph && z <= 0.925 * ph {
            rgb(70, 45, 30)
        } else {
            terracotta
        }
    });
    m.add(disc(0.88 * rp, 24, rgb(72, 48, 30)), at(0.0, 0.0, 0.92 * ph + 0.0005));
    // Leaves on stems in a spiral, each tilted outwards, tips inside the footprint.
    let n = 11;
    for i in 0..n {
        let t = i as f32 / (n - 1) as f32;
        let a = i as f32 * 2.4;
        let zc = ph + (0.12 + 0.62 * t) * (h - ph);
        let len = 0.3 * r + 0.15 * r * (1.0 - t);
        let tilt = 1.1 - 0.6 * t;
        let rc = (r - len * tilt.sin() - 0.01).max(0.15 * r) * (0.5 + 0.5 * (1.0 - t));
        let shade_k = 0.8 + 0.35 * mesh::hash01(i as f32, 3.0);
        let leaf_c = shade(green, shade_k);
        let leaf = sphere(1.0, 12, 8, |_, z| if z.abs() < 0.1 { shade(leaf_c, 0.85) } else { leaf_c });
        // Ellipsoid: long along local z, flat along local y; tilted out and turned to angle a.
        let tip_z = zc + len * tilt.cos();
        let clamp = if tip_z > h - 0.003 { (h - 0.003 - zc) / (len * tilt.cos()).max(1e-4) } else { 1.0 };
        let lenc = len * clamp.min(1.0);
        m.add(
            leaf,
            chain(&[
                Xf::scale([0.16 * r, 0.025 * r, 0.5 * lenc]),
                at(0.0, 0.0, 0.5 * lenc),
                Xf::rot_y(tilt),
                Xf::translate([rc, 0.0, zc]),
                Xf::rot_z(a),
            ]),
        );
        // Stem from the soil to the leaf's base.
        let base = [rc * a.cos(), rc * a.sin(), zc];
        let soil = [0.2 * rc * a.cos(), 0.2 * rc * a.sin(), 0.92 * ph];
        let v = v_sub(base, soil);
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let stem = cylinder(0.025 * r, l, 6, shade(green, 0.7));
        let pitch = (v[0].hypot(v[1])).atan2(v[2]);
        m.add(stem, chain(&[Xf::rot_y(pitch), Xf::rot_z(v[1].atan2(v[0])), Xf::translate(soil)]));
    }
    m
}

use crate::mesh;

fn wine_bottle(w: f32, _d: f32, h: f32, glass: Rgba) -> Mesh {
    let r = 0.5 * w;
    let mut prof = vec![[0.0, 0.0], [0.95 * r, 0.0], [r, 0.01 * h], [r, 0.6 * h]];
    // Shoulder: a quarter curve down to the neck.
    for i in 1..=8 {
        let t = i as f32 / 8.0;
        let rr = 0.32 * r + (r - 0.32 * r) * (1.0 - (t * FRAC_PI_2).sin());
        prof.push([rr, 0.6 * h + 0.15 * h * t]);
    }
    prof.extend_from_slice(&[[0.32 * r, 0.97 * h], [0.36 * r, 0.975 * h], [0.36 * r, h], [0.0, h]]);
    let label = rgb(236, 226, 196);
    let foil = rgb(120, 20, 35);
    lathe_rows(&prof, 32, Section::Circle, 40, |a, z| {
        if z > 0.86 * h {
            foil
        } else if (0.18 * h..0.45 * h).contains(&z) && a.sin() < 0.55 {
            if (0.3 * h..0.34 * h).contains(&z) {
                rgb(150, 30, 40)
            } else {
                label
            }
        } else {
            glass
        }
    })
}

fn teddy_bear(w: f32, d: f32, h: f32, fur: Rgba) -> Mesh {
    let (sx, sy, sz) = (w / 0.2, d / 0.15, h / 0.25);
    let light = mix(fur, rgb(235, 205, 160), 0.55);
    let black = rgb(20, 15, 12);
    let mut m = Mesh::new();
    let mut blob = |c: V3, semi: V3, col: Rgba, tilt: f32| {
        let s = sphere(1.0, 20, 12, |_, _| col);
        m.add(s, chain(&[Xf::scale(semi), Xf::rot_y(tilt), at(c[0] * sx, c[1] * sy, c[2] * sz)]));
    };
    blob([0.0, 0.008, 0.078], [0.062, 0.052, 0.075], fur, 0.0); // body
    blob([0.0, -0.022, 0.075], [0.04, 0.03, 0.05], light, 0.0); // belly
    blob([0.0, 0.0, 0.185], [0.05, 0.046, 0.046], fur, 0.0); // head
    blob([0.0, -0.04, 0.175], [0.022, 0.016, 0.017], light, 0.0); // muzzle
    blob([0.0, -0.055, 0.182], [0.008, 0.006, 0.006], black, 0.0); // nose
    for s in [-1.0f32, 1.0] {
        blob([s * 0.036, 0.004, 0.226], [0.017, 0.01, 0.017], fur, 0.0); // ears
        blob([s * 0.036, -0.005, 0.226], [0.009, 0.008, 0.009], light, 0.0);
        blob([s * 0.018, -0.04, 0.2], [0.0055, 0.004, 0.0055], black, 0.0); // eyes
        blob([s * 0.066, -0.012, 0.1], [0.02, 0.022, 0.045], fur, s * 0.35); // arms
        blob([s * 0.04, -0.04, 0.025], [0.024, 0.034, 0.024], fur, 0.0); // legs
        blob([s * 0.04, -0.071, 0.025], [0.017, 0.003, 0.017], light, 0.0); // foot pads
    }
    m
}

fn electric_kettle(w: f32, d: f32, h: f32, white: Rgba) -> Mesh {
    let r = 0.5 * w.max(d);
    let black = rgb(30, 30, 32);
    let steel = rgb(170, 174, 180);
    let rb = 0.62 * r;
    let mut m = lathe(&[[0.0, 0.0], [1.05 * rb, 0.0], [1.05 * rb, 0.08 * h], [0.0, 0.08 * h]], 40, Section::Circle, |_, _| black);
    let body = [
        [0.0, 0.08 * h],
        [rb, 0.08 * h],
        [rb, 0.15 * h],
        [0.95 * rb, 0.6 * h],
        [0.85 * rb, 0.82 * h],
        [0.78 * rb, 0.86 * h],
        [0.5 * rb, 0.9 * h],
        [0.0, 0.91 * h],
    ];
    m.add(
        lathe_rows(&body, 40, Section::Circle, 30, |a, z| {
            // A water window facing the front.
            if (0.25 * h..0.6 * h).contains(&z) && (a - 1.5 * PI).abs() < 0.18 {
                rgb(120, 160, 190)
            } else if z > 0.84 * h {
                steel
            } else {
                white
            }
        }),
        Xf::IDENTITY,
    );
    // Lid knob.
    m.add(
        lathe(&[[0.0, 0.9 * h], [0.18 * rb, 0.9 * h], [0.14 * rb, 0.95 * h], [0.0, 0.95 * h]], 16, Section::Circle, |_, _| black),
        Xf::IDENTITY,
    );
    // Handle on +x: a vertical grip joined to the body at top and bottom.
    let gx = 0.5 * (rb + r);
    let grip_h = 0.6 * h;
    m.add(block([0.08 * r, 0.1 * r, 0.5 * grip_h], black), at(gx + 0.05 * r, 0.0, 0.22 * h + 0.5 * grip_h));
    for z in [0.25 * h, 0.8 * h] {
        m.add(block([0.5 * (gx - 0.9 * rb) + 0.05 * r, 0.09 * r, 0.06 * h], black), at(0.5 * (gx + 0.9 * rb) + 0.05 * r, 0.0, z));
    }
    // Spout on -x.
    let spout = lathe(&[[0.0, 0.0], [0.2 * r, 0.0], [0.12 * r, 0.3 * r], [0.0, 0.3 * r]], 16, Section::Circle, |_, _| white);
    m.add(spout, chain(&[Xf::rot_y(-0.9), at(-0.82 * rb, 0.0, 0.7 * h)]));
    m
}

// ----------------------------------------------------------------------------------- Medium

fn apple(w: f32, d: f32, h: f32, red: Rgba) -> Mesh {
    let r = 0.5 * w.max(d).max(h) * 0.97;
    let n = 28;
    let prof: Vec<[f32; 2]> = (0..=n)
        .map(|i| {
            let phi = PI * i as f32 / n as f32;
            // Dimples at both poles, a little wider at the top.
            let dimple = 1.0 - 0.22 * (-(phi - PI).powi(2) / 0.12).exp() - 0.14 * (-(phi * phi) / 0.1).exp();
            let widen = 1.0 + 0.05 * (-phi.cos());
            let rr = r * dimple;
            [rr * phi.sin() * widen, r - rr * phi.cos() * 0.96]
        })
        .collect();
    let yellow = rgb(230, 190, 60);
    let mut m = lathe(&prof, 36, Section::Circle, |a, z| {
        let streak = 0.5 + 0.5 * (7.0 * a + 20.0 * z).sin();
        let t = 0.12 + 0.25 * streak * (1.0 - z / (2.0 * r));
        mix(red, yellow, t + 0.15 * mesh::hash01(a, z))
    });
    let top = r + r * 0.96 * (1.0 - 0.22);
    let stem = cylinder(0.06 * r, 0.4 * r, 6, rgb(90, 60, 30));
    m.add(stem, chain(&[Xf::rot_y(0.25), at(0.0, 0.0, top - 0.15 * r)]));
    let leaf = sphere(1.0, 10, 6, |_, _| rgb(60, 140, 50));
    m.add(leaf, chain(&[Xf::scale([0.28 * r, 0.1 * r, 0.03 * r]), Xf::rot_z(0.5), Xf::rot_y(-0.3), at(0.2 * r, 0.08 * r, top + 0.15 * r)]));
    m
}

fn baseball(w: f32, d: f32, h: f32, white: Rgba) -> Mesh {
    let r = 0.5 * w.max(d).max(h);
    let mut m = shift_up(sphere(r, 32, 20, |a, z| mix(white, rgb(215, 205, 185), 0.3 * mesh::hash01(a, z))), r);
    // Seam: the classic two-lobed curve on the sphere, two red stitched rows.
    let red = rgb(200, 30, 30);
    let seam = |t: f32| {
        let theta = FRAC_PI_2 + 0.85 * (2.0 * t).sin();
        v_norm([theta.sin() * t.cos(), theta.sin() * t.sin(), theta.cos()])
    };
    let k = 160;
    let pts: Vec<V3> = (0..=k).map(|i| seam(TAU * i as f32 / k as f32)).collect();
    let lift = |n: V3| v_scale(n, r * 1.004);
    m.add(ribbon(&pts.iter().map(|&n| lift(n)).collect::<Vec<_>>(), &pts, 0.05 * r, shade(red, 0.8)), at(0.0, 0.0, r));
    // Stitches: short dashes across the seam.
    for i in (0..k).step_by(2) {
        let (p, q) = (pts[i], pts[i + 1]);
        let t = v_norm(v_sub(q, p));
        let side = v_norm(v_cross(p, t));
        let a = v_add(lift(p), v_scale(side, 0.1 * r));
        let b = v_sub(lift(p), v_scale(side, 0.1 * r));
        m.add(
            ribbon(&[lift(v_norm(a)), lift(v_norm(b))].map(|x| v_scale(v_norm(x), r * 1.005)), &[v_norm(a), v_norm(b)], 0.035 * r, red),
            at(0.0, 0.0, r),
        );
    }
    m
}

fn foam_brick(w: f32, d: f32, h: f32, red: Rgba) -> Mesh {
    let mut m = cuboid([0.5 * w, 0.5 * d, 0.5 * h], 14, |f, u, v| {
        let k = 0.85 + 0.25 * mesh::hash01(u * 31.0 + f.axis as f32, v * 17.0 + f.positive as u8 as f32);
        shade(red, k)
    });
    for v in &mut m.vertices {
        v.pos[2] += 0.5 * h;
    }
    m
}

fn mug(w: f32, d: f32, h: f32, white: Rgba) -> Mesh {
    let r = 0.5 * w.max(d);
    let rb = 0.8 * r;
    let prof = [[0.0, 0.0], [0.9 * rb, 0.0], [rb, 0.03 * h], [rb, h], [0.9 * rb, h], [0.9 * rb, 0.1 * h], [0.0, 0.1 * h]];
    let blue = rgb(40, 90, 190);
    let mut m = lathe_rows(&prof, 40, Section::Circle, 40, |a, z| {
        // A blue band and an emblem facing the front.
        if (0.72 * h..0.8 * h).contains(&z) && (z < h - 1e-4) {
            blue
        } else if (0.3 * h..0.58 * h).contains(&z) && (a - 1.5 * PI).abs() < 0.35 {
            rgb(200, 50, 50)
        } else {
            white
        }
    });
    // Coffee inside.
    m.add(disc(0.9 * rb, 24, rgb(70, 40, 20)), at(0.0, 0.0, 0.75 * h));
    // Handle: a half torus on +x, squashed to stay near the cylinder.
    let big = 0.3 * h;
    let tube = 0.09 * r;
    let handle = torus(big, tube, -FRAC_PI_2, FRAC_PI_2, 16, 8, white);
    let reach = r + 0.1 * r - rb - tube;
    m.add(handle, chain(&[Xf::rot_x(FRAC_PI_2), Xf::scale([reach / big, 1.0, 1.0]), at(rb - 0.2 * tube, 0.0, 0.52 * h)]));
    m
}

fn rubiks_cube(w: f32, d: f32, h: f32, black: Rgba) -> Mesh {
    let half = [0.5 * w, 0.5 * d, 0.5 * h];
    let mut m = block(half, black);
    let colours = |f: Face| match (f.axis, f.positive) {
        (2, true) => rgb(245, 245, 245),
        (2, false) => rgb(250, 215, 0),
        (1, false) => rgb(0, 155, 72),
        (1, true) => rgb(0, 70, 173),
        (0, true) => rgb(200, 20, 30),
        _ => rgb(255, 110, 0),
    };
    for axis in 0..3 {
        for positive in [false, true] {
            let f = Face { axis, positive };
            if axis == 2 && !positive {
                // The face on the table is never seen, and its decals would poke through it.
                continue;
            }
            let (ua, va) = match axis {
                0 => (1, 2),
                1 => (0, 2),
                _ => (0, 1),
            };
            for i in 0..3 {
                for j in 0..3 {
                    let cu = half[ua] * (2.0 * (i as f32 + 0.5) / 3.0 - 1.0);
                    let cv = half[va] * (2.0 * (j as f32 + 0.5) / 3.0 - 1.0);
                    m.add(face_decal(half, f, cu, cv, 0.42 * half[ua] * 2.0 / 3.0, 0.42 * half[va] * 2.0 / 3.0, colours(f)), Xf::IDENTITY);
                }
            }
        }
    }
    shift_up(m, 0.5 * h)
}

fn shift_up(mut m: Mesh, dz: f32) -> Mesh {
    for v in &mut m.vertices {
        v.pos[2] += dz;
    }
    m
}

fn meat_can(w: f32, d: f32, h: f32, blue: Rgba) -> Mesh {
    let section = Section::Superellipse { sx: 0.5 * w, sy: 0.5 * d, n: 5.0 };
    let yellow = rgb(245, 200, 30);
    let tin = rgb(190, 192, 196);
    let prof = [[0.0, 0.0], [0.96, 0.0], [1.0, 0.03 * h], [1.0, 0.9 * h], [0.97, 0.94 * h], [0.97, h], [0.0, h]];
    lathe_rows(&prof, 48, section, 40, |a, z| {
        if z > 0.93 * h || z < 0.02 * h {
            tin
        } else if (0.55 * h..0.85 * h).contains(&z) && a.sin().abs() > 0.4 {
            yellow
        } else if (0.2 * h..0.45 * h).contains(&z) && a.sin() < -0.6 && a.cos().abs() < 0.35 {
            rgb(230, 110, 90)
        } else {
            blue
        }
    })
}

fn coffee_can(w: f32, d: f32, h: f32, blue: Rgba) -> Mesh {
    let r = 0.5 * w.max(d);
    let gold = rgb(205, 165, 70);
    let prof = [[0.0, 0.0], [0.97 * r, 0.0], [r, 0.02 * h], [r, 0.96 * h], [0.97 * r, h], [0.0, h]];
    lathe_rows(&prof, 48, Section::Circle, 40, |a, z| {
        if z > 0.97 * h {
            shade(blue, 0.8)
        } else if z < 0.04 * h || (0.92 * h..0.97 * h).contains(&z) {
            gold
        } else if (0.35 * h..0.7 * h).contains(&z) && (a - 1.5 * PI).abs() < 0.6 {
            // A white cup emblem with a red drop on the front.
            if (0.48 * h..0.58 * h).contains(&z) && (a - 1.5 * PI).abs() < 0.2 {
                rgb(200, 30, 40)
            } else {
                rgb(240, 240, 235)
            }
        } else {
            blue
        }
    })
}

fn pear(w: f32, d: f32, h: f32, green: Rgba) -> Mesh {
    let r = 0.5 * w.max(d);
    let body_h = 0.9 * h;
    let n = 30;
    let prof: Vec<[f32; 2]> = (0..=n)
        .map(|i| {
            let t = i as f32 / n as f32;
            let z = body_h * (1.0 - (PI * t).cos()) * 0.5;
            // A wide bottom bulb and a narrow neck.
            let bulb = (PI * (z / body_h).powf(0.75)).sin();
            let neck = 0.45 * (PI * (z / body_h)).sin();
            let rr = r * 0.97 * (0.62 * bulb + 0.38 * neck).max(0.0) * if i == 0 || i == n { 0.0 } else { 1.0 };
            [rr, z]
        })
        .collect();
    let blush = rgb(200, 120, 50);
    let mut m = lathe(&prof, 32, Section::Circle, |a, z| {
        mix(green, blush, 0.35 * (0.5 + 0.5 * a.cos()) * (1.0 - z / body_h) + 0.1 * mesh::hash01(a, z))
    });
    m.add(cylinder(0.05 * r, h - body_h + 0.01, 6, rgb(90, 60, 30)), chain(&[Xf::rot_y(0.2), at(0.0, 0.0, body_h - 0.01)]));
    m
}

// ------------------------------------------------------------------------------------ Small

/// An upright lathe laid along +x, centred on the box of length `len` and height `2 r`.
fn along_x(m: Mesh, len: f32, r: f32) -> Xf {
    let _ = m;
    chain(&[Xf::translate([0.0, 0.0, -0.5 * len]), Xf::rot_y(FRAC_PI_2), Xf::translate([0.0, 0.0, r])])
}

fn bolt(w: f32, d: f32, h: f32, grey: Rgba) -> Mesh {
    let r = 0.5 * d.min(h);
    let head_len = 0.18 * w;
    let shaft_r = 0.5 * r;
    // Built upright along z from 0 to w, then laid along x.
    let mut m = lathe(&[[0.0, 0.0], [r, 0.0], [r, head_len], [0.0, head_len]], 6, Section::Circle, |_, _| shade(grey, 1.1));
    let thread = shade(grey, 0.7);
    let mut prof = vec![[0.0, head_len], [shaft_r, head_len]];
    let turns = 24;
    for i in 0..turns {
        let z = head_len + (w - head_len) * (i as f32 + 0.5) / turns as f32;
        prof.push([shaft_r * if i % 2 == 0 { 1.0 } else { 0.85 }, z]);
    }
    prof.extend_from_slice(&[[0.85 * shaft_r, w], [0.0, w]]);
    m.add(lathe(&prof, 12, Section::Circle, |_, z| if ((z - head_len) * 400.0).fract() < 0.5 { thread } else { grey }), Xf::IDENTITY);
    let xf = along_x(Mesh::new(), w, r);
    let mut out = Mesh::new();
    out.add(m, xf);
    out
}

fn dice(w: f32, d: f32, h: f32, white: Rgba) -> Mesh {
    let half = [0.5 * w, 0.5 * d, 0.5 * h];
    let mut m = block(half, white);
    let pip = rgb(15, 15, 15);
    let pr = 0.09 * w;
    // Opposite faces sum to seven.
    let faces = [((2, true), 1), ((2, false), 6), ((1, false), 2), ((1, true), 5), ((0, true), 3), ((0, false), 4)];
    let layout = |n: u32| -> Vec<(f32, f32)> {
        let (a, b) = (-0.5, 0.5);
        match n {
            1 => vec![(0.0, 0.0)],
            2 => vec![(a, a), (b, b)],
            3 => vec![(a, a), (0.0, 0.0), (b, b)],
            4 => vec![(a, a), (a, b), (b, a), (b, b)],
            5 => vec![(a, a), (a, b), (b, a), (b, b), (0.0, 0.0)],
            _ => vec![(a, a), (a, 0.0), (a, b), (b, a), (b, 0.0), (b, b)],
        }
    };
    for ((axis, positive), n) in faces {
        let f = Face { axis, positive };
        if axis == 2 && !positive {
            continue;
        }
        let (ua, va) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        for (u, v) in layout(n) {
            // Round pips: a disc rotated onto the face.
            let s = if positive { 1.0 } else { -1.0 };
            let (cu, cv) = (u * half[ua], v * half[va]);
            let xf = match axis {
                2 => chain(&[Xf::rot_x(if positive { 0.0 } else { PI }), at(cu, cv, s * (half[2] + DECAL))]),
                1 => chain(&[Xf::rot_x(-s * FRAC_PI_2), at(cu, s * (half[1] + DECAL), cv)]),
                _ => chain(&[Xf::rot_y(s * FRAC_PI_2), at(s * (half[0] + DECAL), cu, cv)]),
            };
            let _ = f;
            m.add(disc(pr, 12, pip), xf);
        }
    }
    shift_up(m, 0.5 * h)
}

fn key(w: f32, d: f32, h: f32, brass: Rgba) -> Mesh {
    let t = h.min(0.0025);
    let head_r = 0.5 * d;
    let hx = -0.5 * w + head_r;
    // Head: a ring with a hole.
    let ring =
        lathe(&[[0.3 * head_r, 0.0], [head_r, 0.0], [head_r, t], [0.3 * head_r, t], [0.3 * head_r, 0.0]], 28, Section::Circle, |_, _| {
            brass
        });
    let mut m = Mesh::new();
    m.add(ring, at(hx, 0.0, 0.0));
    // Blade with teeth along -y.
    let blade_len = w - 2.0 * head_r + 0.2 * head_r;
    let bw = 0.28 * d;
    let bx = 0.5 * w - 0.5 * blade_len;
    m.add(block([0.5 * blade_len, 0.5 * bw, 0.5 * t * 0.8], shade(brass, 0.95)), at(bx, 0.1 * d, 0.4 * t));
    for k in 0..5 {
        let x = bx - 0.25 * blade_len + k as f32 * 0.14 * blade_len;
        let depth = 0.1 * d + 0.06 * d * ((k * 7 % 3) as f32);
        m.add(block([0.05 * blade_len, 0.5 * depth, 0.4 * t * 0.8], shade(brass, 0.9)), at(x, 0.1 * d - 0.5 * bw - 0.5 * depth, 0.4 * t));
    }
    m
}

fn marble(w: f32, d: f32, h: f32, blue: Rgba) -> Mesh {
    let r = 0.5 * w.max(d).max(h);
    let white = rgb(240, 245, 255);
    shift_up(
        sphere(r, 20, 14, |a, z| {
            let swirl = (3.0 * a + 6.0 * z / r).sin();
            if swirl > 0.7 {
                white
            } else {
                shade(blue, 0.9 + 0.2 * (a.cos()))
            }
        }),
        r,
    )
}

fn playing_card(w: f32, d: f32, h: f32, white: Rgba) -> Mesh {
    let t = h.min(0.0015);
    let red = rgb(200, 20, 30);
    let mut m = cuboid([0.5 * w, 0.5 * d, 0.5 * t], 30, |f, u, v| {
        if f.axis == 2 && f.positive {
            let (x, y) = (u - 0.5, v - 0.5);
            let big = (x / 0.22).abs() + (y / 0.2).abs() < 1.0;
            let corner = |cx: f32, cy: f32| ((u - cx) / 0.07).abs() + ((v - cy) / 0.05).abs() < 1.0;
            if big || corner(0.12, 0.88) || corner(0.88, 0.12) {
                red
            } else {
                white
            }
        } else if f.axis == 2 {
            rgb(40, 60, 160)
        } else {
            white
        }
    });
    for v in &mut m.vertices {
        v.pos[2] += 0.5 * t;
    }
    m
}

fn battery(w: f32, d: f32, h: f32, black: Rgba) -> Mesh {
    let r = 0.5 * d.min(h);
    let nub = 0.04 * w;
    let body = w - nub;
    let copper = rgb(200, 120, 50);
    let mut m = lathe_rows(
        &[[0.0, 0.0], [0.97 * r, 0.0], [r, 0.01 * w], [r, body - 0.01 * w], [0.97 * r, body], [0.0, body]],
        24,
        Section::Circle,
        12,
        |_, z| {
            if z > 0.7 * body {
                copper
            } else if z < 0.02 * body {
                rgb(160, 160, 165)
            } else {
                black
            }
        },
    );
    m.add(cylinder(0.35 * r, nub, 12, rgb(190, 190, 195)), at(0.0, 0.0, body));
    let mut out = Mesh::new();
    out.add(m, along_x(Mesh::new(), w, r));
    out
}

fn button_battery(w: f32, d: f32, h: f32, silver: Rgba) -> Mesh {
    let r = 0.5 * w.max(d);
    lathe(
        &[[0.0, 0.0], [0.92 * r, 0.0], [r, 0.2 * h], [r, 0.75 * h], [0.9 * r, 0.8 * h], [0.88 * r, h], [0.0, h]],
        32,
        Section::Circle,
        |_, z| {
            if z > 0.78 * h && z < 0.99 * h {
                shade(silver, 0.75)
            } else {
                silver
            }
        },
    )
}

fn pencil(w: f32, d: f32, h: f32, yellow: Rgba) -> Mesh {
    let r = 0.5 * d.min(h);
    let (eraser, ferrule, tip) = (0.055 * w, 0.05 * w, 0.11 * w);
    let body = w - eraser - ferrule - tip;
    let mut m = lathe(&[[0.0, 0.0], [0.9 * r, 0.0], [0.9 * r, eraser], [0.0, eraser]], 12, Section::Circle, |_, _| rgb(235, 130, 150));
    m.add(
        lathe_rows(
            &[[0.0, eraser], [0.95 * r, eraser], [0.95 * r, eraser + ferrule], [0.0, eraser + ferrule]],
            12,
            Section::Circle,
            16,
            |_, z| {
                if ((z - eraser) / ferrule * 5.0).fract() < 0.3 {
                    rgb(150, 150, 155)
                } else {
                    rgb(195, 195, 200)
                }
            },
        ),
        Xf::IDENTITY,
    );
    let z0 = eraser + ferrule;
    m.add(lathe(&[[0.0, z0], [r, z0], [r, z0 + body], [0.0, z0 + body]], 6, Section::Circle, |_, _| yellow), Xf::IDENTITY);
    let z1 = z0 + body;
    m.add(
        lathe(&[[0.0, z1], [0.95 * r, z1], [0.3 * r, z1 + 0.75 * tip], [0.0, w]], 12, Section::Circle, |_, z| {
            if z > z1 + 0.7 * tip {
                rgb(50, 50, 55)
            } else {
                rgb(225, 185, 135)
            }
        }),
        Xf::IDENTITY,
    );
    let mut out = Mesh::new();
    out.add(m, along_x(Mesh::new(), w, r));
    out
}

fn eraser(w: f32, d: f32, h: f32, pink: Rgba) -> Mesh {
    let sleeve = rgb(40, 90, 200);
    let white = rgb(240, 240, 240);
    let m = cuboid([0.5 * w, 0.5 * d, 0.5 * h], 16, |f, u, v| {
        if f.axis == 0 {
            return pink;
        }
        if (0.3..1.0).contains(&u) {
            if f.axis == 2 && f.positive && (0.4..0.65).contains(&u) && (0.3..0.7).contains(&v) {
                white
            } else {
                sleeve
            }
        } else {
            pink
        }
    });
    shift_up(m, 0.5 * h)
}

fn coin(w: f32, d: f32, h: f32, gold: Rgba) -> Mesh {
    let r = 0.5 * w.max(d);
    lathe(&[[0.0, 0.0], [r, 0.0], [r, h], [0.88 * r, h], [0.86 * r, 0.8 * h], [0.0, 0.8 * h]], 36, Section::Circle, |a, z| {
        if z < 0.81 * h && z > 0.79 * h {
            // A relief: darker rays on the face.
            if (a * 8.0 / TAU).fract() < 0.5 {
                shade(gold, 0.85)
            } else {
                gold
            }
        } else {
            shade(gold, 1.08)
        }
    })
}

fn bank_card(w: f32, d: f32, h: f32, blue: Rgba) -> Mesh {
    let t = h.min(0.0012);
    let gold = rgb(215, 180, 90);
    let m = cuboid([0.5 * w, 0.5 * d, 0.5 * t], 30, |f, u, v| {
        if f.axis == 2 && f.positive {
            let chip = (0.1..0.25).contains(&u) && (0.45..0.68).contains(&v);
            let number = (0.1..0.9).contains(&u) && (0.22..0.3).contains(&v) && (u * 40.0).fract() < 0.6;
            let stripe = (0.0..1.0).contains(&u) && (0.8..0.86).contains(&v);
            if chip {
                gold
            } else if number {
                rgb(230, 235, 245)
            } else if stripe {
                shade(blue, 1.3)
            } else {
                mix(blue, rgb(20, 40, 100), u)
            }
        } else {
            shade(blue, 0.8)
        }
    });
    shift_up(m, 0.5 * t)
}

/// A soft contact shadow under an object: an elliptic disc just above the table whose
/// colour's fourth byte is its opacity (drawn blended, black).
pub fn shadow_mesh(spec: &ObjectSpec) -> Mesh {
    let (rx, ry) = match spec.shape {
        roep_sim::Shape::Box | roep_sim::Shape::Laptop => (0.5 * spec.width(), 0.5 * spec.depth()),
        _ => (spec.footprint_radius(), spec.footprint_radius()),
    };
    let grow = 1.0 + (0.25 * spec.height() / rx.min(ry).max(1e-3)).min(0.6);
    let (rx, ry) = (rx * grow + 0.004, ry * grow + 0.004);
    let strength = 0.42f32;
    let rings = [(0.0, strength), (0.55, strength), (0.8, 0.5 * strength), (1.0, 0.0)];
    let segs = 32;
    let mut m = Mesh::new();
    let up = [0.0, 0.0, 1.0];
    let z = 0.0006;
    for w in rings.windows(2) {
        let ((r0, a0), (r1, a1)) = (w[0], w[1]);
        for k in 0..segs {
            let (t0, t1) = (k as f32 * TAU / segs as f32, (k + 1) as f32 * TAU / segs as f32);
            let p = |r: f32, t: f32| [r * rx * t.cos(), r * ry * t.sin(), z];
            let c = |a: f32| [0, 0, 0, (a * 255.0) as u8];
            let base = m.vertices.len() as u32;
            for (pp, cc) in [(p(r0, t0), c(a0)), (p(r1, t0), c(a1)), (p(r1, t1), c(a1)), (p(r0, t1), c(a0))] {
                m.vertices.push(Vertex { pos: pp, normal: up, color: cc });
            }
            m.indices.extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
        }
    }
    m
}

// --------------------------------------------------------------------------------- The room

/// The table (top and the four legs of `roep_sim::physics`), floor and walls, as separate
/// meshes so each can be tinted.
pub struct Room {
    /// The round wooden table top and its four legs, in world coordinates.
    pub table: Mesh,
    /// The checkered floor in the z = 0 plane, covering the whole room.
    pub floor: Mesh,
    /// The four walls with skirting boards and one coloured picture each, facing the room centre.
    pub walls: Mesh,
}

/// Half the side of the square room.
pub const ROOM_HALF: f32 = 3.0;
/// Height of the walls above the floor, metres.
pub const ROOM_HEIGHT: f32 = 2.8;

/// Builds the room's meshes, centred on the table, in world coordinates (metres, z up).
pub fn room() -> Room {
    let wood = rgb(176, 128, 84);
    let top_z0 = TABLE_HEIGHT - TABLE_TOP_THICKNESS;
    let mut table =
        lathe(&[[0.0, top_z0], [TABLE_RADIUS, top_z0], [TABLE_RADIUS, TABLE_HEIGHT], [0.0, TABLE_HEIGHT]], 96, Section::Circle, |_, z| {
            if z < TABLE_HEIGHT - 1e-4 {
                shade(wood, 0.8)
            } else {
                wood
            }
        });
    for [x, y] in table_legs() {
        table.add(cylinder(TABLE_LEG_RADIUS, top_z0, 16, shade(wood, 0.75)), at(x, y, 0.0));
    }
    let tile = ROOM_HALF * 2.0 / 14.0;
    let floor = {
        let n = 14;
        let mut m = Mesh::new();
        for i in 0..n {
            for j in 0..n {
                let x0 = -ROOM_HALF + i as f32 * tile;
                let y0 = -ROOM_HALF + j as f32 * tile;
                let c = if (i + j) % 2 == 0 { rgb(150, 148, 140) } else { rgb(130, 128, 122) };
                let up = [0.0, 0.0, 1.0];
                m.quad([[x0, y0, 0.0], [x0 + tile, y0, 0.0], [x0 + tile, y0 + tile, 0.0], [x0, y0 + tile, 0.0]], [up; 4], c);
            }
        }
        m
    };
    let walls = {
        let mut m = Mesh::new();
        let wall = rgb(214, 210, 196);
        let skirting = rgb(90, 80, 70);
        for k in 0..4 {
            let a = k as f32 * FRAC_PI_2;
            // A wall facing the room centre along -x in its local frame, then turned.
            let mut w = Mesh::new();
            let inward = [-1.0, 0.0, 0.0];
            let (h0, h1) = (0.0, ROOM_HEIGHT);
            w.quad(
                [[ROOM_HALF, -ROOM_HALF, h0], [ROOM_HALF, -ROOM_HALF, 0.12], [ROOM_HALF, ROOM_HALF, 0.12], [ROOM_HALF, ROOM_HALF, h0]],
                [inward; 4],
                skirting,
            );
            w.quad(
                [[ROOM_HALF, -ROOM_HALF, 0.12], [ROOM_HALF, -ROOM_HALF, h1], [ROOM_HALF, ROOM_HALF, h1], [ROOM_HALF, ROOM_HALF, 0.12]],
                [inward; 4],
                shade(wall, 0.94 + 0.03 * k as f32),
            );
            // A picture frame on each wall, so poses differ in their backgrounds.
            let pic = [rgb(60, 90, 140), rgb(150, 70, 60), rgb(70, 120, 80), rgb(180, 150, 60)][k];
            let (py0, py1) = (-0.6 + 0.3 * k as f32, 0.4 + 0.3 * k as f32);
            let x = ROOM_HALF - 0.005;
            w.quad([[x, py0, 1.2], [x, py0, 1.9], [x, py1, 1.9], [x, py1, 1.2]], [inward; 4], pic);
            m.add(w, Xf::rot_z(a));
        }
        m
    };
    Room { table, floor, walls }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::Catalog;

    #[test]
    fn every_catalog_model_is_known_and_stays_near_its_collision_box() {
        for spec in Catalog::embedded().objects() {
            let m = object_mesh(spec).unwrap_or_else(|| panic!("{}: unknown model {}", spec.name, spec.model));
            assert!(MODELS.contains(&spec.model.as_str()));
            let (lo, hi) = m.bounds().unwrap();
            let [w, d, h] = spec.size;
            let r = spec.footprint_radius();
            // Horizontal extent within the footprint (cylinders and spheres: its radius), with
            // a small allowance for handles and stems.
            let slack = 0.012f32.max(0.1 * w.max(d));
            let reach = lo[0].abs().max(hi[0]).max(lo[1].abs()).max(hi[1]);
            assert!(reach <= r.max(0.5 * w.max(d)) + slack, "{}: reach {reach} vs {r}", spec.name);
            assert!(lo[2] >= -1e-4, "{}: below the table {lo:?}", spec.name);
            assert!(hi[2] <= h + 0.012f32.max(0.05 * h), "{}: top {} vs height {h}", spec.name, hi[2]);
            // Cards are drawn thinner than their collision slab; everything else nearly fills it.
            assert!(hi[2] >= (0.6 * h).min(0.0012), "{}: only {} of {h} tall", spec.name, hi[2]);
        }
    }
}
