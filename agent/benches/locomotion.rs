//! Closed-loop locomotion benchmark: 1,000 random moves (100 robots x 10 moves, random start
//! poses within 5 cm / 5 degrees, random directions) with 1 cm range noise, 1% dropouts, 5%
//! wheel slip and odometry drift. Prints error percentiles and the real-time factor.
//!
//!   cargo bench -p roep-agent --bench locomotion [-- ROBOTS MOVES_PER_ROBOT]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::time::Instant;

use roep_agent::locomotion::{DriveConfig, DriveSim, MoveRecord};
use roep_sim::physics::SceneWorld;
use roep_sim::world::{Direction, PoseIndex};
use roep_sim::{Catalog, Scene};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[k.min(sorted.len() - 1)]
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let robots = args.first().copied().unwrap_or(100);
    let per = args.get(1).copied().unwrap_or(10);
    let catalog = Catalog::embedded();
    let cfg = DriveConfig::jittered();
    let t0 = Instant::now();
    let records: Vec<MoveRecord> = (0..robots as u64)
        .into_par_iter()
        .flat_map_iter(|seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(0xbe7c ^ seed);
            let start = PoseIndex::new(rng.gen_range(0..12));
            let world = SceneWorld::new(catalog, &Scene::default());
            let mut sim = match DriveSim::new(cfg.clone(), world, start.base_pose(), seed) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("robot {seed}: {e}");
                    return Vec::new();
                }
            };
            (0..per).map(|_| sim.run_move(if rng.gen_bool(0.5) { Direction::Left } else { Direction::Right })).collect::<Vec<_>>()
        })
        .collect();
    let wall = t0.elapsed().as_secs_f64();
    let failed: Vec<_> = records.iter().filter(|r| r.outcome.is_err()).collect();
    let col = |f: &dyn Fn(&MoveRecord) -> f64| {
        let mut v: Vec<f64> = records.iter().map(|r| f(r).abs()).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        (percentile(&v, 50.0), percentile(&v, 99.0), v.last().copied().unwrap_or(f64::NAN))
    };
    let sim_s: f64 = records.iter().map(|r| r.seconds).sum();
    println!(
        "locomotion benchmark: {} moves ({robots} robots x {per}), {} failed, {} threads",
        records.len(),
        failed.len(),
        rayon::current_num_threads()
    );
    println!(
        "noise: range sigma {} m, dropout {}, slip {}, start jitter {} m / {:.1} deg",
        cfg.lidar.range_sigma,
        cfg.lidar.dropout,
        cfg.base.noise.slip,
        cfg.start_jitter_m,
        cfg.start_jitter_rad.to_degrees()
    );
    println!();
    println!("| metric | median | p99 | max | target (p99) |");
    println!("|---|---|---|---|---|");
    type Row<'a> = (&'a str, &'a dyn Fn(&MoveRecord) -> f64, &'a str);
    let rows: [Row; 4] = [
        ("arc-angle error (deg)", &|r| r.arc_error.to_degrees(), "<= 1.5"),
        ("radius error (cm)", &|r| r.radius_error * 100.0, "<= 3"),
        ("heading error (deg)", &|r| r.heading_error.to_degrees(), "<= 2"),
        ("simulated s per move", &|r| r.seconds, "<= 8"),
    ];
    for (name, f, target) in rows {
        let (m, p, x) = col(f);
        println!("| {name} | {m:.3} | {p:.3} | {x:.3} | {target} |");
    }
    println!();
    println!("simulated {sim_s:.1} s in {wall:.2} s wall: real-time factor {:.0}x (target >= 50x)", sim_s / wall);
    for r in failed.iter().take(5) {
        println!("failed: {:?} from {:?}: {:?}", r.direction, r.start, r.outcome);
    }
}
