//! The table from one LiDAR scan: leg clusters, then a circle through them with outliers
//! rejected by consensus.
//!
//! 1. Valid returns are split into clusters where consecutive points are more than
//!    `cluster_gap` apart (up to `bridge_beams` dropped beams are bridged). A cluster no wider
//!    than a leg (plus slack) is a leg candidate; walls and large obstacles are not.
//! 2. A candidate's centre is its centroid pushed back by `pi/4 * r_leg` along the beam: the
//!    mean depth of the visible half of a circle, sampled evenly across its width.
//! 3. Every pair of candidates proposes the two circles of the model's leg-circle radius
//!    (0.42 m) through them. A candidate supports a circle when it lies on it (within
//!    `inlier_tol`) *and* at a multiple of the legs' angular spacing (90 degrees) from the
//!    pair, so a small object on the floor that happens to lie on the circle is still
//!    rejected. The circle with most support wins; ties go to the one nearest the prior (the
//!    tracked centre) or, without one, the one farther from the robot, which stands outside.
//! 4. The winner's inliers are refined by Gauss-Newton with the radius fixed to the model's
//!    (the centre estimate); with three or more inliers a free-radius fit reports the leg
//!    circle's radius as measured. The rim radius is the model's (0.50 m): the scan plane is
//!    below the top, so the rim is never seen; it is offset from the measured leg circle.

use roep_msgs::LaserScan;
use serde::Serialize;
use std::f64::consts::{FRAC_PI_4, TAU};

/// What the controller knows about the table beforehand (the roep table: `roep_sim::physics`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TableModel {
    /// Legs, evenly spaced on the leg circle.
    pub leg_count: usize,
    /// Radius of one (round) leg, m.
    pub leg_radius: f64,
    /// Radius of the circle through the legs' centres.
    pub leg_circle: f64,
    /// Radius of the table top, m (above the scan plane: never measured).
    pub rim_radius: f64,
}

impl Default for TableModel {
    fn default() -> Self {
        TableModel {
            leg_count: roep_sim::physics::TABLE_LEG_COUNT,
            leg_radius: roep_sim::physics::TABLE_LEG_RADIUS as f64,
            leg_circle: roep_sim::physics::TABLE_LEG_CIRCLE as f64,
            rim_radius: roep_sim::world::TABLE_RADIUS as f64,
        }
    }
}

/// Thresholds of the estimator's steps (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimatorConfig {
    /// Consecutive returns farther apart than this start a new cluster, m.
    pub cluster_gap: f64,
    /// Dropped beams bridged within a cluster.
    pub bridge_beams: usize,
    /// A leg candidate is at most `2 r_leg + leg_slack` wide.
    pub leg_slack: f64,
    /// How much farther a leg's neighbouring returns must be, m.
    pub edge_jump: f64,
    /// How far from a hypothesis's circle a candidate may lie and still support it, m.
    pub inlier_tol: f64,
    /// Angular tolerance of the leg pattern, radians.
    pub pattern_tol: f64,
    /// A hypothesis farther than this from the prior is not considered.
    pub prior_gate: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            cluster_gap: 0.05,
            bridge_beams: 2,
            leg_slack: 0.04,
            edge_jump: 0.10,
            inlier_tol: 0.03,
            pattern_tol: 8f64.to_radians(),
            prior_gate: 0.20,
        }
    }
}

/// The table as seen in one scan, in the scanner's frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableEstimate {
    /// The table centre (the leg circle's, radius fixed to the model's), m.
    pub centre: [f64; 2],
    /// Radius of the leg circle as fitted freely (the model's value with fewer than 3 legs).
    pub leg_circle_radius: f64,
    /// The rim: the fitted leg circle plus the model's rim-to-leg offset.
    pub rim_radius: f64,
    /// Angle of the leg pattern, in `[-pi/n, pi/n)` for n legs: legs at `pattern + k 2pi/n`.
    pub pattern: f64,
    /// Centres of the legs that support the fit.
    pub legs: Vec<[f64; 2]>,
    /// Leg candidates rejected as outliers.
    pub outliers: Vec<[f64; 2]>,
    /// RMS distance of the inliers from the fitted circle, m.
    pub rms: f64,
}

/// Why a scan gave no table.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// Fewer than two leg candidates.
    #[error("only {candidates} leg-sized clusters in the scan; need at least 2 legs")]
    TooFewLegs {
        /// Leg candidates found.
        candidates: usize,
    },
    /// No two candidates lie on a leg circle of the model's radius at the legs' spacing.
    #[error("no two leg candidates fit a table of leg circle {leg_circle} m ({candidates} candidates)")]
    NoConsistentCircle {
        /// The model's leg-circle radius, m.
        leg_circle: f64,
        /// Leg candidates found.
        candidates: usize,
    },
    /// A table is tracked, but no circle within `prior_gate` of its centre is supported by two
    /// candidates.
    #[error("no table within {gate} m of where it was tracked")]
    LostTrack {
        /// The gate, m.
        gate: f64,
    },
}

/// Leg-sized clusters of a scan set off from their surroundings (both neighbouring returns
/// absent or at a depth step of more than `edge_jump`): estimated leg centres in the scanner frame.
/// The edge test keeps short fragments of an oblique wall, whose ranges run on smoothly,
/// out of the candidates.
pub fn leg_candidates(scan: &LaserScan, model: &TableModel, cfg: &EstimatorConfig) -> Vec<[f64; 2]> {
    let point = |i: usize| {
        let (a, r) = (scan.angle(i) as f64, scan.ranges[i] as f64);
        [r * a.cos(), r * a.sin()]
    };
    // Clusters as (first beam, last beam).
    let mut clusters: Vec<(usize, usize)> = Vec::new();
    let mut last: Option<usize> = None;
    for i in (0..scan.ranges.len()).filter(|&i| scan.is_valid(i)) {
        match (last, clusters.last_mut()) {
            (Some(j), Some(c)) if i - j <= cfg.bridge_beams + 1 && dist(point(i), point(j)) <= cfg.cluster_gap => c.1 = i,
            _ => clusters.push((i, i)),
        }
        last = Some(i);
    }
    let max_width = 2.0 * model.leg_radius + cfg.leg_slack;
    let n = scan.ranges.len();
    let stands_out = |near: f64, beams: &mut dyn Iterator<Item = usize>| {
        match beams.take(cfg.bridge_beams + 1).find(|&k| scan.is_valid(k)) {
            // A depth step either way: background behind, or an occluder (another leg) in front.
            Some(k) => (scan.ranges[k] as f64 - near).abs() > cfg.edge_jump,
            None => true,
        }
    };
    let mut out = Vec::new();
    for &(a, b) in &clusters {
        let members: Vec<usize> = (a..=b).filter(|&i| scan.is_valid(i)).collect();
        if members.len() < 2 || dist(point(a), point(b)) > max_width {
            continue;
        }
        let near = members.iter().map(|&i| scan.ranges[i] as f64).fold(f64::INFINITY, f64::min);
        if !stands_out(near, &mut (0..a).rev()) || !stands_out(near, &mut (b + 1..n)) {
            continue;
        }
        let k = members.len() as f64;
        let (mx, my) = members.iter().map(|&i| point(i)).fold((0.0, 0.0), |(x, y), p| (x + p[0] / k, y + p[1] / k));
        let d = mx.hypot(my);
        let push = (d + FRAC_PI_4 * model.leg_radius) / d;
        out.push([mx * push, my * push]);
    }
    out
}

/// Estimates the table from a scan; `prior` is where the centre is expected (scanner frame).
pub fn estimate_table(
    scan: &LaserScan,
    model: &TableModel,
    cfg: &EstimatorConfig,
    prior: Option<[f64; 2]>,
) -> Result<TableEstimate, EstimateError> {
    let legs = leg_candidates(scan, model, cfg);
    fit_table(&legs, model, cfg, prior)
}

/// The consensus circle fit of step 3 and 4 on leg candidates.
pub fn fit_table(
    cands: &[[f64; 2]],
    model: &TableModel,
    cfg: &EstimatorConfig,
    prior: Option<[f64; 2]>,
) -> Result<TableEstimate, EstimateError> {
    if cands.len() < 2 {
        return Err(EstimateError::TooFewLegs { candidates: cands.len() });
    }
    let r = model.leg_circle;
    let spacing = TAU / model.leg_count.max(1) as f64;
    // (support, tie-break cost, centre, inlier mask)
    let mut best: Option<(usize, f64, [f64; 2], Vec<bool>)> = None;
    let mut any_circle = false;
    for i in 0..cands.len() {
        for j in i + 1..cands.len() {
            for c in circles_through(cands[i], cands[j], r, cfg.inlier_tol) {
                any_circle = true;
                if let Some(p) = prior {
                    if dist(c, p) > cfg.prior_gate {
                        continue;
                    }
                }
                let ref_angle = angle_about(cands[i], c);
                let mask: Vec<bool> = cands
                    .iter()
                    .map(|&l| {
                        let on_circle = (dist(l, c) - r).abs() <= cfg.inlier_tol;
                        let off = angle_about(l, c) - ref_angle;
                        let k = (off / spacing).round();
                        on_circle && (off - k * spacing).abs() <= cfg.pattern_tol
                    })
                    .collect();
                let support = mask.iter().filter(|m| **m).count();
                let cost = match prior {
                    Some(p) => dist(c, p),
                    None => -(c[0].hypot(c[1])),
                };
                let better = match &best {
                    None => true,
                    Some((s, bc, _, _)) => support > *s || (support == *s && cost < *bc),
                };
                if support >= 2 && better {
                    best = Some((support, cost, c, mask));
                }
            }
        }
    }
    let Some((_, _, c0, mask)) = best else {
        return Err(if prior.is_some() && any_circle {
            EstimateError::LostTrack { gate: cfg.prior_gate }
        } else {
            EstimateError::NoConsistentCircle { leg_circle: r, candidates: cands.len() }
        });
    };
    let inliers: Vec<[f64; 2]> = cands.iter().zip(&mask).filter(|(_, m)| **m).map(|(l, _)| *l).collect();
    let outliers: Vec<[f64; 2]> = cands.iter().zip(&mask).filter(|(_, m)| !**m).map(|(l, _)| *l).collect();
    let centre = refine_fixed_radius(&inliers, c0, r);
    let leg_circle_radius = if inliers.len() >= 3 { refine_free_radius(&inliers, centre, r).1 } else { r };
    let n = model.leg_count.max(1) as f64;
    let (s, co) = inliers.iter().fold((0.0, 0.0), |(s, co), &l| {
        let a = n * angle_about(l, centre);
        (s + a.sin(), co + a.cos())
    });
    let pattern = s.atan2(co) / n;
    let rms = (inliers.iter().map(|&l| (dist(l, centre) - r).powi(2)).sum::<f64>() / inliers.len() as f64).sqrt();
    Ok(TableEstimate {
        centre,
        leg_circle_radius,
        rim_radius: leg_circle_radius + (model.rim_radius - model.leg_circle),
        pattern,
        legs: inliers,
        outliers,
        rms,
    })
}

/// The (up to two) circles of radius `r` through `a` and `b`.
fn circles_through(a: [f64; 2], b: [f64; 2], r: f64, slack: f64) -> Vec<[f64; 2]> {
    let d = dist(a, b);
    // Opposite legs are a diameter apart; noise may put them a little more than 2r apart.
    if d < 1e-6 || d > 2.0 * r + 2.0 * slack {
        return Vec::new();
    }
    let m = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
    let h = (r * r - 0.25 * d * d).max(0.0).sqrt();
    let u = [-(b[1] - a[1]) / d, (b[0] - a[0]) / d];
    vec![[m[0] + h * u[0], m[1] + h * u[1]], [m[0] - h * u[0], m[1] - h * u[1]]]
}

/// Gauss-Newton on the centre for points on a circle of known radius.
fn refine_fixed_radius(pts: &[[f64; 2]], mut c: [f64; 2], r: f64) -> [f64; 2] {
    for _ in 0..10 {
        let (mut jtj, mut jtr) = ([[0.0; 2]; 2], [0.0; 2]);
        for &p in pts {
            let d = dist(p, c).max(1e-9);
            let res = d - r;
            let g = [(c[0] - p[0]) / d, (c[1] - p[1]) / d];
            for a in 0..2 {
                jtr[a] += g[a] * res;
                for b in 0..2 {
                    jtj[a][b] += g[a] * g[b];
                }
            }
        }
        let det = jtj[0][0] * jtj[1][1] - jtj[0][1] * jtj[1][0];
        if det.abs() < 1e-12 {
            break;
        }
        let dx = (jtj[1][1] * jtr[0] - jtj[0][1] * jtr[1]) / det;
        let dy = (jtj[0][0] * jtr[1] - jtj[1][0] * jtr[0]) / det;
        c = [c[0] - dx, c[1] - dy];
        if dx.hypot(dy) < 1e-9 {
            break;
        }
    }
    c
}

/// Gauss-Newton on centre and radius (needs three or more points).
fn refine_free_radius(pts: &[[f64; 2]], c: [f64; 2], r: f64) -> ([f64; 2], f64) {
    let mut x = [c[0], c[1], r];
    for _ in 0..10 {
        let mut jtj = [[0.0; 3]; 3];
        let mut jtr = [0.0; 3];
        for &p in pts {
            let d = dist(p, [x[0], x[1]]).max(1e-9);
            let res = d - x[2];
            let g = [(x[0] - p[0]) / d, (x[1] - p[1]) / d, -1.0];
            for a in 0..3 {
                jtr[a] += g[a] * res;
                for b in 0..3 {
                    jtj[a][b] += g[a] * g[b];
                }
            }
        }
        let Some(step) = solve3(jtj, jtr) else { break };
        for k in 0..3 {
            x[k] -= step[k];
        }
        if step.iter().map(|s| s.abs()).sum::<f64>() < 1e-10 {
            break;
        }
    }
    if x.iter().all(|v| v.is_finite()) && (x[2] - r).abs() < 0.1 {
        ([x[0], x[1]], x[2])
    } else {
        (c, r)
    }
}

fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    if d.abs() < 1e-12 {
        return None;
    }
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut m = a;
        for row in 0..3 {
            m[row][k] = b[row];
        }
        *o = det(m) / d;
    }
    Some(out)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn angle_about(p: [f64; 2], c: [f64; 2]) -> f64 {
    (p[1] - c[1]).atan2(p[0] - c[0])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A synthetic scan by exact ray-circle intersection: circles (x, y, r) and optional wall
    /// at distance `wall` along +x; noise sigma and beams' dropped indices.
    pub(crate) fn synth(circles: &[[f64; 3]], wall: Option<f64>, sigma: f64, seed: u64, fov: (f64, f64)) -> LaserScan {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = 541;
        let inc = (fov.1 - fov.0) / (n - 1) as f64;
        let ranges = (0..n)
            .map(|i| {
                let a = fov.0 + inc * i as f64;
                let (dx, dy) = (a.cos(), a.sin());
                let mut best = f64::INFINITY;
                for &[cx, cy, r] in circles {
                    let b = dx * cx + dy * cy;
                    let disc = b * b - (cx * cx + cy * cy - r * r);
                    if disc >= 0.0 {
                        let t = b - disc.sqrt();
                        if t > 0.0 {
                            best = best.min(t);
                        }
                    }
                }
                if let Some(w) = wall {
                    if dx > 1e-3 {
                        best = best.min(w / dx);
                    }
                }
                if best.is_finite() {
                    let u1: f64 = rng.gen::<f64>().max(1e-12);
                    let u2: f64 = rng.gen();
                    let g = (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos();
                    (best + sigma * g) as f32
                } else {
                    f32::INFINITY
                }
            })
            .collect();
        LaserScan {
            angle_min: fov.0 as f32,
            angle_max: fov.1 as f32,
            angle_increment: inc as f32,
            range_min: 0.05,
            range_max: 8.0,
            ranges,
            ..Default::default()
        }
    }

    pub(crate) fn legs_about(c: [f64; 2], yaw: f64) -> Vec<[f64; 3]> {
        (0..4)
            .map(|k| {
                let a = yaw + FRAC_PI_4 + k as f64 * std::f64::consts::FRAC_PI_2;
                [c[0] + 0.42 * a.cos(), c[1] + 0.42 * a.sin(), 0.025]
            })
            .collect()
    }

    pub(crate) const FOV: (f64, f64) = (-2.356, 2.356);

    #[test]
    fn finds_a_known_centre_under_noise() {
        let m = TableModel::default();
        let cfg = EstimatorConfig::default();
        for (seed, c, yaw) in [(1, [1.0, 0.0], 0.0), (2, [0.9, 0.3], 0.4), (3, [1.1, -0.2], -0.7)] {
            let scan = synth(&legs_about(c, yaw), Some(3.0), 0.01, seed, FOV);
            let e = estimate_table(&scan, &m, &cfg, None).unwrap();
            assert!(dist(e.centre, c) < 0.015, "seed {seed}: {:?} vs {c:?}", e.centre);
            assert!(e.legs.len() >= 3);
            assert!((e.leg_circle_radius - 0.42).abs() < 0.03, "{}", e.leg_circle_radius);
            assert!((e.rim_radius - e.leg_circle_radius - 0.08).abs() < 1e-6);
            let d = (4.0 * (e.pattern - yaw - FRAC_PI_4)).sin().abs();
            assert!(d < 4.0 * 3f64.to_radians(), "pattern {} vs {yaw}", e.pattern);
        }
    }

    #[test]
    fn a_partial_arc_of_two_legs_still_fits_with_the_model_radius() {
        let m = TableModel::default();
        let cfg = EstimatorConfig::default();
        let c = [1.0, 0.0];
        // Only the two near legs: the far two hidden, so the centre rests on the model radius.
        let legs: Vec<_> = legs_about(c, 0.0).into_iter().filter(|l| l[0] < 1.0).collect();
        assert_eq!(legs.len(), 2);
        let scan = synth(&legs, None, 0.005, 4, FOV);
        let e = estimate_table(&scan, &m, &cfg, None).unwrap();
        assert_eq!(e.legs.len(), 2);
        assert!(dist(e.centre, c) < 0.02, "{:?}", e.centre);
        assert!((e.leg_circle_radius - 0.42).abs() < 1e-6);
    }

    #[test]
    fn an_object_on_the_floor_and_outliers_are_rejected() {
        let m = TableModel::default();
        let cfg = EstimatorConfig::default();
        let c = [1.0, 0.1];
        let mut world = legs_about(c, 0.2);
        // A leg-sized bottle on the floor next to the table, one right on the leg circle but
        // off the pattern, and a big bin that is no leg at all.
        world.push([0.55, -0.5, 0.03]);
        world.push([c[0] + 0.42, c[1], 0.025]);
        world.push([0.3, 0.8, 0.15]);
        let scan = synth(&world, Some(3.5), 0.01, 5, FOV);
        let cands = leg_candidates(&scan, &m, &cfg);
        assert!(cands.len() >= 5, "{cands:?}");
        let e = estimate_table(&scan, &m, &cfg, None).unwrap();
        assert!(dist(e.centre, c) < 0.015, "{:?}", e.centre);
        assert!(e.legs.len() >= 3 && e.legs.len() <= 4);
        assert!(e.outliers.iter().any(|o| dist(*o, [0.55, -0.5]) < 0.05));
        assert!(e.outliers.iter().any(|o| dist(*o, [c[0] + 0.42, c[1]]) < 0.05));
    }

    #[test]
    fn on_a_diagonal_the_near_leg_hides_the_far_one_and_the_side_legs_are_a_diameter_apart() {
        let m = TableModel::default();
        let cfg = EstimatorConfig::default();
        let c = [1.0, 0.0];
        // Legs at 180 degrees (towards the scanner), 270, 0 (hidden behind the first) and 90.
        let legs = legs_about(c, 135f64.to_radians());
        for seed in 0..20 {
            let scan = synth(&legs, Some(3.0), 0.01, 100 + seed, FOV);
            let e = estimate_table(&scan, &m, &cfg, None).unwrap_or_else(|err| panic!("seed {seed}: {err}"));
            assert!(dist(e.centre, c) < 0.02, "seed {seed}: {:?}", e.centre);
            assert!(e.legs.len() >= 3, "seed {seed}: {} legs", e.legs.len());
        }
    }

    #[test]
    fn no_legs_is_an_error_and_the_prior_gates() {
        let m = TableModel::default();
        let cfg = EstimatorConfig::default();
        let scan = synth(&[], Some(2.0), 0.01, 6, FOV);
        assert!(matches!(estimate_table(&scan, &m, &cfg, None), Err(EstimateError::TooFewLegs { .. })));
        let scan = synth(&legs_about([1.0, 0.0], 0.0), None, 0.01, 7, FOV);
        assert!(matches!(estimate_table(&scan, &m, &cfg, Some([3.0, 0.0])), Err(EstimateError::LostTrack { .. })));
        assert!(estimate_table(&scan, &m, &cfg, Some([1.05, 0.05])).is_ok());
    }
}
