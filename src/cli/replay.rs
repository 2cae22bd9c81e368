//! `roep replay`: re-run recorded episodes with the recorded model outputs and check that the
//! same actions follow.

use std::path::PathBuf;

use anyhow::bail;
use roep_agent::policy::BuildContext;
use roep_agent::replay::{read_traces, replay, Verdict};
use roep_sim::Catalog;

/// Re-run the episodes of a JSONL trace file (`roep eval --traces`) or of an MCAP recording
/// (`--record FILE.mcap` on ask, chat, eval and the ROS 2 agent) offline: the robot replays
/// the recorded observations, the policy is built again from the trace's spec (rule baselines,
/// the RL checkpoint, the LLM chains), an LLM's outputs come from the record, and the actions
/// and answer must come out the same. A prompt that changed since the recording (an edited
/// template, a different decision path) is reported with the first difference.
///
/// Examples:
///   roep eval --policy llm --scenarios scenarios --level none --traces t.jsonl && roep replay t.jsonl
///   roep eval --policy rl,ideal --level L3 --episodes 20 --traces t.jsonl && roep replay t.jsonl
///   roep ask --scenario scenarios/table_a1_2.toml --record a.mcap && roep replay a.mcap
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// JSONL file of traces (episode records or scenario results, one per line), or a `.mcap`
    /// recording.
    pub trace: PathBuf,
    /// Print every episode, not only the ones that differ.
    #[arg(long)]
    pub verbose: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let ctx = BuildContext::new(Catalog::embedded());
    let (mut same, mut differ, mut calls) = (0usize, 0usize, 0usize);
    let traces = if args.trace.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap")) {
        let back = roep_record::read_traces(&args.trace)?;
        if let Some(why) = &back.cut_short {
            eprintln!(
                "warning: {} ends early ({why}), as a command killed while recording leaves it; replaying the {} episode(s) before the cut",
                args.trace.display(),
                back.traces.len()
            );
        }
        back.traces
    } else {
        read_traces(&args.trace)?
    };
    for (at, recorded) in traces {
        let r = replay(&recorded, &ctx, &at)?;
        calls += r.model_calls;
        match r.verdict {
            Verdict::Same => {
                same += 1;
                if args.verbose {
                    println!("same     {at} {} \"{}\"", recorded.policy, recorded.question.text);
                }
            }
            Verdict::Differs(why) => {
                differ += 1;
                println!("DIFFERS  {at} {} \"{}\": {why}", recorded.policy, recorded.question.text);
            }
        }
    }
    println!("{} episodes replayed ({calls} recorded model calls): {same} the same, {differ} different", same + differ);
    if differ > 0 {
        bail!("{differ} replayed episode(s) took other actions than recorded");
    }
    Ok(())
}
