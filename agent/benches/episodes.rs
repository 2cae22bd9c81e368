//! Episodes per second of whole evaluation runs (generate, perceive by ray casting, decide),
//! on all cores. Prints medians over repeats and the ratio to the passive baseline measured
//! in the same run. `cargo bench -p roep-agent --bench episodes`

use roep_agent::eval::{factory, run_level, sim_robot};
use roep_agent::perception::Perception;
use roep_agent::policy::{BuildContext, PolicySpec};
use roep_sim::{Catalog, Generator, GeneratorConfig, Level};
use std::time::Instant;

fn main() {
    let c = Catalog::embedded();
    let g = Generator::new(c, GeneratorConfig::default());
    let robot = sim_robot(c, Perception::ray_cast_default(c, Default::default()));
    let n = 4000u64;
    let repeats = 5;
    println!("episodes per second, L4-overall, {n} episodes x {repeats} repeats, {} threads", rayon::current_num_threads());
    println!("| policy     | median eps/s | min eps/s | max eps/s | vs passive |");
    println!("|------------|--------------|-----------|-----------|------------|");
    let mut passive_median = None;
    for name in ["passive", "ideal", "exhaustive"] {
        let maker = PolicySpec::rule(name).with_max_objects(Some(2)).prepare(&BuildContext::new(c)).expect("known baseline");
        let factory = factory(&maker);
        let mut rates: Vec<f64> = (0..repeats)
            .map(|r| {
                let t = Instant::now();
                let recs = run_level(&g, Level::L4, n, 100 + r, &factory, &robot, &|| {}).expect("episodes run");
                assert_eq!(recs.len() as u64, n);
                n as f64 / t.elapsed().as_secs_f64()
            })
            .collect();
        rates.sort_by(f64::total_cmp);
        let med = rates[rates.len() / 2];
        let base = *passive_median.get_or_insert(med);
        println!("| {name:<10} | {med:>12.0} | {:>9.0} | {:>9.0} | {:>9.2}x |", rates[0], rates[rates.len() - 1], med / base);
    }
}
