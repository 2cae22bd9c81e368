//! How many moves each direction needs to reveal the hidden object of L3 scenes, against the
//! occluder's horizontal image position: the evidence behind the `ideal` policy's turn rule.
//! `cargo run --release -p roep-sim --example reveal [N]`

use roep_sim::physics::SceneWorld;
use roep_sim::world::{Camera, CameraModel, Direction, PoseIndex};
use roep_sim::{Catalog, Generator, GeneratorConfig, Level};

fn main() {
    let n: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(3000);
    let c = Catalog::embedded();
    let g = Generator::new(c, GeneratorConfig::default());
    let vis = GeneratorConfig::default().thresholds.visible;
    let model = CameraModel::default();
    // [occluder on left/right half][rule: toward side / away] -> histogram of moves needed
    let mut hist = [[[0u32; 8]; 2]; 2];
    let mut best_hist = [0u32; 8];
    for i in 0..n {
        let s = g.sample(1, Level::L3, i);
        let w = SceneWorld::new(c, &s.scene);
        let cam0 = Camera::of_pose(PoseIndex::START, model);
        let occ = w.view_of(0, &cam0);
        let u = occ.bbox.map(|b| 0.5 * (b[0] + b[2])).unwrap_or(128.0);
        let side = if u < 128.0 { 0 } else { 1 };
        let need = |d: Direction| {
            let mut p = PoseIndex::START;
            for k in 1..=6 {
                p = p.after(d);
                if w.view_of(1, &Camera::of_pose(p, model)).fraction >= vis {
                    return k;
                }
            }
            7
        };
        let (l, r) = (need(Direction::Left), need(Direction::Right));
        let toward = if side == 0 { l } else { r };
        let away = if side == 0 { r } else { l };
        hist[side][0][toward] += 1;
        hist[side][1][away] += 1;
        best_hist[l.min(r)] += 1;
    }
    for side in 0..2 {
        for rule in 0..2 {
            println!(
                "occluder {} of centre, turn {}: moves needed histogram {:?}",
                ["left", "right"][side],
                ["toward its side", "away from its side"][rule],
                &hist[side][rule][1..]
            );
        }
    }
    println!("best of both directions: {:?}", &best_hist[1..]);
}
