//! Choosing one scene for the interactive commands: a scenario file or a generated sample.

use std::path::PathBuf;

use anyhow::Context;
use roep_sim::{Catalog, Generator, GeneratorConfig, Level, Scenario, Scene};

use super::common::parse_seed;

#[derive(clap::Args, Debug, Clone)]
pub struct ScenePick {
    /// A scenario file (TOML); its question is the default question.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Generator seed of the scene (without --scenario).
    #[arg(long, default_value = "0", value_parser = parse_seed, allow_hyphen_values = true)]
    pub seed: u64,
    /// Level of the generated scene: L1..L4.
    #[arg(long, default_value = "L4")]
    pub level: String,
    /// Sample index within (seed, level).
    #[arg(long, default_value_t = 0)]
    pub index: u64,
}

/// The chosen scene, with what the file or generator says about it.
pub struct Picked {
    pub scene: Scene,
    pub title: String,
    /// The scenario's question, or the generator's question about its query object.
    pub question: String,
}

impl ScenePick {
    pub fn pick(&self, catalog: &Catalog) -> anyhow::Result<Picked> {
        if let Some(path) = &self.scenario {
            let s = Scenario::load(path, catalog).with_context(|| format!("loading the scenario {}", path.display()))?;
            return Ok(Picked { scene: s.scene, title: s.title, question: s.question });
        }
        let level: Level = self.level.parse().map_err(anyhow::Error::msg)?;
        generated(catalog, self.seed, level, self.index)
    }
}

pub fn generated(catalog: &Catalog, seed: u64, level: Level, index: u64) -> anyhow::Result<Picked> {
    let generator = Generator::new(catalog, GeneratorConfig::default());
    let sample = generator.sample(seed, level, index);
    let (question, _) = roep_agent::eval::question_and_truth(catalog, &sample);
    Ok(Picked {
        title: format!("{level} seed {seed} index {index} ({:?})", sample.scene_type),
        question: question.text,
        scene: sample.scene,
    })
}
