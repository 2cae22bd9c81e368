//! `roep prompt show`: the exact prompt the paper chain opens an episode with.

use anyhow::Context;
use roep_agent::policy::llm::PromptSet;
use roep_agent::policy::Question;
use roep_agent::robot::Robot;
use roep_agent::SimRobot;
use roep_llm::{EmbeddedBackend, EmbeddedConfig, Message, Prompt};
use roep_vision::describe;

use super::scene_pick::ScenePick;

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// Print the initial prompt for a scene: the templates (task, actions, examples,
    /// constraints) filled in, then the question and the first scene description.
    ///
    /// Examples:
    ///   roep prompt show --scenario scenarios/table_a1_2.toml
    ///   roep prompt show --seed 4 --level L3 --question "Is there a coin on the table?"
    ///   roep prompt show --scenario scenarios/table_a1_1.toml --template
    #[command(verbatim_doc_comment)]
    Show(ShowArgs),
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(clap::Args, Debug)]
pub struct ShowArgs {
    #[command(flatten)]
    pub scene: ScenePick,
    /// The question (default: the scenario's or the generated sample's).
    #[arg(long)]
    pub question: Option<String>,
    /// Print the text exactly as the embedded model reads it, through its chat template.
    #[arg(long)]
    pub template: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let Command::Show(a) = args.command;
    let catalog = roep_sim::Catalog::embedded();
    let picked = a.scene.pick(catalog)?;
    let question = Question::new(a.question.clone().unwrap_or(picked.question));
    let mut robot = SimRobot::ray_cast_default(catalog, picked.scene);
    let first = describe(&robot.observe()?.detections, catalog);
    let prompts = PromptSet::load();
    let messages = prompts.initial_prompt(&question.text, &first);
    eprintln!(
        "# templates from {}",
        prompts.source.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "the embedded copies".into())
    );
    if a.template {
        let model = EmbeddedBackend::load(&EmbeddedConfig::default()).context("loading the embedded model for its chat template")?;
        print!("{}", model.render(&Prompt::Chat(messages))?);
        return Ok(());
    }
    for Message { role, content } in &messages {
        println!("=== {} ===\n{}\n", role.as_str(), content);
    }
    Ok(())
}
