//! `roep drive`: drive moves with the simulated base, LiDAR and locomotion controller, print
//! each move's errors against the truth, and draw the trajectory.

use anyhow::{bail, Context};
use std::path::PathBuf;

use roep_agent::locomotion::{DriveConfig, DriveSim};
use roep_sim::physics::SceneWorld;
use roep_sim::svg::TopDown;
use roep_sim::world::{Direction, PoseIndex};
use roep_sim::{Catalog, Scene};

use super::common::parse_seed;

/// Drive moves around the table in the closed-loop simulator (base + LiDAR + controller).
///
/// Examples:
///   roep drive --moves "L L R"
///   roep drive --moves "rotate_left rotate_left rotate_left" --seed 7 --svg drive.svg
///   roep drive --moves "R R" --no-jitter --range-sigma 0.02
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Moves separated by spaces or commas: L / R (or rotate_left / rotate_right).
    #[arg(long)]
    pub moves: String,
    /// Seed of the noise (slip, drift, range noise, start perturbation).
    #[arg(long, default_value = "0", value_parser = parse_seed)]
    pub seed: u64,
    /// Start pose index (0..11).
    #[arg(long, default_value = "0")]
    pub start: u8,
    /// Start exactly on the nominal pose instead of within 5 cm / 5 degrees of it.
    #[arg(long)]
    pub no_jitter: bool,
    /// LiDAR range noise (std, metres).
    #[arg(long, default_value = "0.01")]
    pub range_sigma: f32,
    /// Write a top-down SVG of the trajectory, the scan points and the estimated table.
    #[arg(long, value_name = "PATH")]
    pub svg: Option<PathBuf>,
}

fn parse_moves(s: &str) -> anyhow::Result<Vec<Direction>> {
    let mut out = Vec::new();
    for tok in s.split(|c: char| c.is_whitespace() || c == ',').filter(|t| !t.is_empty()) {
        out.push(match tok.to_ascii_lowercase().as_str() {
            "l" | "left" | "rotate_left" => Direction::Left,
            "r" | "right" | "rotate_right" => Direction::Right,
            other => bail!("unknown move `{other}`: use L or R (rotate_left / rotate_right), e.g. --moves \"L L R\""),
        });
    }
    if out.is_empty() {
        bail!("--moves is empty: give moves such as --moves \"L L R\"");
    }
    Ok(out)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let moves = parse_moves(&args.moves)?;
    if args.start >= 12 {
        bail!("--start {} is not a pose: use 0..11", args.start);
    }
    if !(args.range_sigma >= 0.0 && args.range_sigma.is_finite()) {
        bail!("--range-sigma must be a non-negative number of metres");
    }
    let mut cfg = if args.no_jitter { DriveConfig::default() } else { DriveConfig::jittered() };
    cfg.lidar.range_sigma = args.range_sigma;
    let world = SceneWorld::new(Catalog::embedded(), &Scene::default());
    let start = PoseIndex::new(args.start as i64);
    let mut sim = DriveSim::new(cfg, world, start.base_pose(), args.seed).context("building the drive simulation")?;
    sim.record(true);

    println!("| # | move | outcome | arc err (deg) | radius err (cm) | heading err (deg) | seconds |");
    println!("|---|---|---|---|---|---|---|");
    let mut pose = start;
    let mut records = Vec::new();
    for (i, d) in moves.iter().enumerate() {
        let m = sim.run_move(*d);
        let outcome = match &m.outcome {
            Ok(_) => {
                pose = pose.after(*d);
                format!("ok, at {pose}")
            }
            Err(e) => format!("failed: {e}"),
        };
        println!(
            "| {} | {} | {} | {:+.2} | {:+.2} | {:+.2} | {:.2} |",
            i + 1,
            d.action_name(),
            outcome,
            m.arc_error.to_degrees(),
            100.0 * m.radius_error,
            m.heading_error.to_degrees(),
            m.seconds
        );
        let failed = m.outcome.is_err();
        records.push(m);
        if failed {
            println!("stopping: the robot does not move on after a failed move");
            break;
        }
    }

    if let Some(path) = &args.svg {
        let svg = draw(&sim, &records);
        std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn draw(sim: &DriveSim, records: &[roep_agent::locomotion::MoveRecord]) -> String {
    let mut t = TopDown::new();
    t.poses();
    // Scan points (every 5th scan, to keep the file small) in the world, from the true pose
    // they were taken at, and the table each of those scans was fitted to.
    let model = sim.config().controller.table;
    let est_cfg = sim.config().controller.estimator;
    for (k, (p, scan)) in sim.recorded_scans().iter().enumerate() {
        if k % 5 != 0 {
            continue;
        }
        let (s, c) = p.theta.sin_cos();
        let to_world = |x: f32, y: f32| [p.x + c * x - s * y, p.y + s * x + c * y];
        for (x, y) in scan.points() {
            let [wx, wy] = to_world(x, y);
            t.circle(wx, wy, 0.006, "#1f77b4", "none", 0.0);
        }
        if let Ok(e) = roep_agent::locomotion::estimate_table(scan, &model, &est_cfg, None) {
            let [wx, wy] = to_world(e.centre[0] as f32, e.centre[1] as f32);
            t.circle(wx, wy, e.rim_radius as f32, "none", "#2ca02c", 0.8);
            t.circle(wx, wy, 0.01, "#2ca02c", "none", 0.0);
        }
    }
    let path: Vec<[f32; 2]> = sim.trajectory().iter().map(|s| [s.truth.x, s.truth.y]).collect();
    t.polyline(&path, "#d62728", 2.0);
    for r in records {
        t.circle(r.end.x, r.end.y, 0.02, "none", "#d62728", 1.5);
        let (s, c) = r.end.theta.sin_cos();
        t.line([r.end.x, r.end.y], [r.end.x + 0.12 * c, r.end.y + 0.12 * s], "#d62728", 1.5, false);
    }
    t.finish("roep drive: true path (red), scan points (blue), estimated table (green)")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moves_parse_in_both_spellings_and_reject_nonsense() {
        assert_eq!(parse_moves("L l, rotate_right R").unwrap(), vec![Direction::Left, Direction::Left, Direction::Right, Direction::Right]);
        assert!(parse_moves("L X").is_err());
        assert!(parse_moves("  ").is_err());
    }
}
