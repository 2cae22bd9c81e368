//! `roep ask`: one question, one episode, for people and scripts.

use anyhow::Context;
use roep_agent::policy::Question;
use serde::Serialize;

use super::narrate::{actions, SessionArgs};
use super::scene_pick::ScenePick;

/// Ask one question about a scene and get the answer.
///
/// The robot renders its view, detects objects (roep's trained detector by default), lets the
/// policy reason and move, and answers yes or no. Views are saved as PNGs.
///
/// Examples:
///   roep ask "Is there an eraser on the table?" --scenario scenarios/table_a1_2.toml
///   roep ask --scenario scenarios/table_a1_1.toml --chain paper
///   roep ask "Is there a mug on the table?" --seed 3 --level L3 --json
///   roep ask "Is there a mug?" --policy ideal --views /tmp/views
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// The question (default: the scenario's or the generated sample's question).
    pub question: Option<String>,
    #[command(flatten)]
    pub scene: ScenePick,
    #[command(flatten)]
    pub session: SessionArgs,
    /// Print one JSON object: answer, moves, actions, reasoning, views.
    #[arg(long)]
    pub json: bool,
    /// Episode seed.
    #[arg(long, default_value_t = 0)]
    pub episode_seed: u64,
}

#[derive(Serialize)]
struct AskJson {
    question: String,
    answer: String,
    moves: usize,
    actions: Vec<&'static str>,
    reasoning: String,
    views: Vec<String>,
    policy: String,
    /// The scenario's or generator's truth, when known.
    truth: String,
    correct: bool,
    /// Each move as driven (with `--motion drive`, how far the base ended from its target).
    moves_driven: Vec<roep_agent::robot::MoveReport>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = roep_sim::Catalog::embedded();
    let picked = args.scene.pick(catalog)?;
    let question = Question::new(args.question.clone().unwrap_or_else(|| picked.question.clone()));
    if let Err(why) = question.answerable(catalog) {
        if args.json {
            println!("{}", serde_json::json!({ "question": question.text, "answer": null, "error": why.to_string() }));
        } else {
            println!("{why}");
        }
        // Not an answer: scripts must not take it for one.
        return Err(super::common::Exit(2).into());
    }
    let senses = args.session.senses(catalog)?;
    let runner = args.session.runner(catalog, &senses, !args.json)?;
    if !args.json {
        println!("Scene: {}\nQuestion: {}", picked.title, question.text);
    }
    // Views are named after the scenario file, so one directory can hold several runs.
    let prefix = match &args.scene.scenario {
        Some(p) => format!("{}-", p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()),
        None => format!("{}-s{}-i{}-", args.scene.level, args.scene.seed, args.scene.index),
    };
    let mut trace = runner.run(&picked.scene, &question, &prefix, args.episode_seed)?;
    if let Some(path) = &args.session.record {
        let mut rec = super::narrate::open_recording(path)?;
        let info = roep_record::EpisodeInfo {
            label: prefix.trim_end_matches('-').to_string(),
            truth: super::narrate::scene_truth(catalog, &picked.scene, &question),
            scene: Some(roep_record::SceneMarkers::new(catalog, &picked.scene)),
        };
        rec.add(&trace, &info).with_context(|| format!("recording to {}", path.display()))?;
        super::narrate::finish_recording(rec, path, args.json)?;
    }
    let moves_driven = std::mem::take(&mut trace.move_reports);
    trace.drop_recorded_data();
    // A question the file did not ask has no known truth.
    let truth_known = args.question.is_none()
        || question.target(catalog).map(|t| t.id) == roep_agent::Question::new(picked.question.clone()).target(catalog).map(|t| t.id);
    let truth = super::narrate::scene_truth(catalog, &picked.scene, &question).filter(|_| truth_known);
    if let Some(path) = &args.session.traces {
        let source = match &args.scene.scenario {
            Some(p) => p.display().to_string(),
            None => prefix.trim_end_matches('-').to_string(),
        };
        let line = super::narrate::trace_line(&source, &picked, &question, truth, &trace)?;
        std::fs::write(path, format!("{line}\n")).with_context(|| format!("writing the trace to {}", path.display()))?;
    }
    if args.json {
        let j = AskJson {
            question: question.text.clone(),
            answer: trace.answer.to_string(),
            moves: trace.moves,
            actions: actions(&trace),
            reasoning: trace.steps.iter().map(|s| s.output.reasoning.as_str()).collect::<Vec<_>>().join("\n"),
            views: trace.steps.iter().filter_map(|s| s.observation.image_path.clone()).collect(),
            policy: trace.policy.clone(),
            truth: truth.map_or("unknown".to_string(), |t| t.to_string()),
            correct: truth == Some(trace.answer),
            moves_driven,
        };
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        print!("Answer: {} after {} move(s)", trace.answer, trace.moves);
        if let Some(truth) = truth {
            println!(" ({}; the truth is {truth})", if trace.answer == truth { "correct" } else { "wrong" });
        } else {
            println!();
        }
    }
    Ok(())
}
