//! `roep dialogues`: the training dialogues of roep's reasoning adapter (llm/train/).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use roep_agent::policy::llm::dialogues::{episode_dialogue, mark_decisions, size_dialogues, Dialogue, DialogueConfig, Share, Source};
use roep_llm::{EmbeddedBackend, EmbeddedConfig};
use roep_sim::generator::Holdout;
use roep_sim::{Catalog, ObjectSet};
use serde::Serialize;

use super::agent_args::{DetectorArgs, Senses};
use super::common::parse_seed;

/// Write training dialogues for roep's reasoning adapter: simulated episodes told in roep's
/// prompt format (the detector's description of each rendered view, the reply table 5.2's rule
/// writes with the catalog's sizes, the next observation after each move), plus the structured
/// chain's size questions, as JSON lines of token ids (the embedded model's tokenizer and chat
/// template) with the tokens to learn marked. Table 5.5's held-out pairs never appear.
///
/// Examples:
///   roep dialogues --episodes 6000 --seed 1 --out target/llm/dialogues.jsonl
///   roep dialogues --episodes 200 --seed 9 --holdout 42 --out /tmp/d.jsonl --text /tmp/d.txt
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Episodes to write (each one dialogue); the size questions come on top.
    #[arg(long, default_value_t = 6000)]
    pub episodes: usize,
    /// Seed of the scenes, questions and phrasings.
    #[arg(long, default_value = "1", value_parser = parse_seed)]
    pub seed: u64,
    /// Table 5.5's split held out of the dialogues: 21, 42 or 0 (none).
    #[arg(long, default_value_t = 21)]
    pub holdout: usize,
    /// Seed that picks the held-out pairs (as `roep eval --holdout-seed`).
    #[arg(long, default_value = "0", value_parser = parse_seed)]
    pub holdout_seed: u64,
    /// Share of the episodes (0 to 0.3, out of the cluttered tables' 30%) on tables where
    /// nothing could hide the target: one or two objects of its size or smaller, its
    /// look-alikes (a button battery for a battery) half the time, the target itself on 40%.
    /// 0 leaves them out; the shipped adapter was trained with 0.1.
    #[arg(long, default_value = "0", value_parser = parse_share)]
    pub no_larger: Share,
    /// Share of the episodes (out of the cluttered tables' 30% after --no-larger) on tables
    /// of the target and exactly one object a size category larger: the contrast that keeps
    /// "nothing in view is larger" where it is true. 0 leaves them out and every other dialogue
    /// as it was; the shipped adapter was trained with 0.06 (docs/llm.md).
    #[arg(long, default_value = "0", value_parser = parse_share)]
    pub one_up: Share,
    /// Mark with 2 instead of 1 in `train` the first N tokens of each reply's decision, right
    /// after its opening "Target: ... In view: ....": the words that choose between "The X is
    /// in view", "No X. The Y is larger" and "No X, and nothing in view is larger" (the rest
    /// of the reply follows from them). train.py weights them by the config's
    /// `decision_weight`. Off leaves the data byte for byte as before; the shipped adapter was
    /// trained with 6.
    #[arg(long, value_name = "N")]
    pub mark_decisions: Option<usize>,
    /// Mark with 2 as well each reply's action line after "Action:" (" rotate|_|left", where the
    /// side is chosen; " stop|_and|_predict| =>| Answer|:| no"). Off by default; the shipped
    /// adapter was trained with it.
    #[arg(long)]
    pub mark_actions: bool,
    #[command(flatten)]
    pub detector: DetectorArgs,
    /// The JSON-lines file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the first 40 dialogues as readable text here.
    #[arg(long)]
    pub text: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn parse_share(s: &str) -> Result<Share, String> {
    Share::new(s.trim().parse::<f64>().map_err(|e| format!("{s:?}: {e}"))?)
}

#[derive(Serialize)]
struct Line<'a> {
    source: Source,
    ids: &'a [u32],
    /// 1 where the model should learn the token, 2 where it is marked (`--mark-decisions`,
    /// `--mark-actions`).
    train: Vec<u8>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = Catalog::embedded();
    let holdout = match args.holdout {
        0 => None,
        n => Some(Holdout::thesis(catalog, ObjectSet::Thesis, n, args.holdout_seed)?),
    };
    let spec = args.detector.spec(roep_vision::Visibility::Masks)?;
    let senses = Senses::new(&spec, catalog, Default::default(), 1, false)?;
    let perception = senses.perception(catalog, args.seed)?;
    let config = DialogueConfig::new(args.episodes, args.seed, holdout.clone(), args.no_larger, args.one_up).map_err(anyhow::Error::msg)?;
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(args.episodes as u64) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut dialogues: Vec<Dialogue> = (0..args.episodes as u64)
        .into_par_iter()
        .map(|i| {
            let d = episode_dialogue(catalog, &config, &perception, i).with_context(|| format!("episode {i}"));
            bar.inc(1);
            d
        })
        .collect::<anyhow::Result<_>>()?;
    bar.finish_and_clear();
    dialogues.extend(size_dialogues(catalog, &holdout));
    let tokenizer = EmbeddedBackend::load(&EmbeddedConfig::default()).context("loading the base model's tokenizer and chat template")?;
    if let Some(parent) = args.out.parent() {
        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    }
    let mut out = std::io::BufWriter::new(std::fs::File::create(&args.out).with_context(|| format!("creating {}", args.out.display()))?);
    let (mut tokens, mut trained, mut skipped, mut marked, mut unmarked) = (0usize, 0usize, 0usize, 0usize, 0usize);
    for d in &dialogues {
        let (ids, train) = match tokenizer.training_tokens(&d.messages) {
            Ok(t) => t,
            Err(e) => {
                tracing::warn!("skipping a dialogue: {e}");
                skipped += 1;
                continue;
            }
        };
        tokens += ids.len();
        trained += train.iter().filter(|t| **t).count();
        let mut train: Vec<u8> = train.iter().map(|&t| t as u8).collect();
        if (args.mark_decisions.is_some() || args.mark_actions) && d.source != Source::Size {
            let (m, u) = mark_decisions(&tokenizer, &d.messages, &ids, &mut train, args.mark_decisions, args.mark_actions)
                .context("marking a dialogue's decisions")?;
            marked += m;
            unmarked += u;
        }
        serde_json::to_writer(&mut out, &Line { source: d.source, ids: &ids, train })?;
        writeln!(out)?;
    }
    out.flush()?;
    if let Some(path) = &args.text {
        let mut t = String::new();
        for d in dialogues.iter().take(40) {
            t.push_str(&format!("### {:?}\n", d.source));
            for m in &d.messages {
                t.push_str(&format!("[{}] {}\n", m.role.as_str(), m.content));
            }
            t.push('\n');
        }
        std::fs::write(path, t).with_context(|| format!("writing {}", path.display()))?;
    }
    println!(
        "wrote {} dialogues ({} episodes, {} size questions, {skipped} skipped) to {}: {tokens} tokens, {trained} to learn",
        dialogues.len() - skipped,
        args.episodes,
        dialogues.len() - args.episodes,
        args.out.display()
    );
    if args.mark_decisions.is_some() || args.mark_actions {
        let what = match (args.mark_decisions, args.mark_actions) {
            (Some(n), true) => format!("the decision's first {n} tokens and the action line"),
            (Some(n), false) => format!("the decision's first {n} tokens"),
            (None, _) => "the action line".to_string(),
        };
        println!("marked {what} in {marked} replies ({unmarked} without a clean split, left at 1)");
    }
    Ok(())
}
