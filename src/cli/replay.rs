//! `roep replay`: re-run recorded episodes with the recorded model outputs and check that the
//! same actions follow.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context};
use roep_agent::llm::{LlmConfig, LlmPolicy, LlmStats, ModelCall, ReplayBackend};
use roep_agent::policy::{baseline, Decision, Policy};
use roep_agent::robot::{MoveReport, Observation, Robot, RobotError};
use roep_agent::{run_episode, Trace};
use roep_sim::world::Direction;
use roep_sim::Catalog;

/// Re-run the episodes of a JSONL trace file (`roep eval --traces`) offline: the robot replays
/// the recorded observations, the model is replaced by its recorded outputs, and the policy's
/// actions and answer must come out the same. A prompt that changed since the recording (an
/// edited template, a different decision path) is reported with the first difference.
///
/// Examples:
///   roep eval --policy llm --scenarios scenarios --level none --traces t.jsonl && roep replay t.jsonl
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// JSONL file of traces (episode records or scenario results, one per line).
    pub trace: PathBuf,
    /// Print every episode, not only the ones that differ.
    #[arg(long)]
    pub verbose: bool,
}

/// Hands out the recorded observations in order.
struct ReplayRobot {
    observations: Vec<Observation>,
    next: usize,
}

impl Robot for ReplayRobot {
    fn observe(&mut self) -> Result<Observation, RobotError> {
        let o = self.observations.get(self.next).cloned();
        self.next += 1;
        o.ok_or_else(|| RobotError::Perception(format!("the trace has {} observations; the replay asked for more", self.observations.len())))
    }
    fn execute(&mut self, direction: Direction) -> Result<MoveReport, RobotError> {
        let pose = self.observations.get(self.next).map(|o| o.pose).unwrap_or(roep_sim::world::PoseIndex::START);
        Ok(MoveReport { direction, pose, seconds: 0.0 })
    }
}

fn policy_for<'c>(trace: &Trace, catalog: &'c Catalog) -> anyhow::Result<(Box<dyn Policy + Send + 'c>, usize)> {
    let calls: Vec<ModelCall> = trace.steps.iter().flat_map(|s| s.output.calls.iter().cloned()).collect();
    let n = calls.len();
    if trace.policy.starts_with("llm-") {
        let config: LlmConfig = serde_json::from_value(trace.config.clone()).with_context(|| format!("the trace's {} config", trace.policy))?;
        let backend = ReplayBackend::new("recorded", calls);
        let p = LlmPolicy::new(catalog, Some(Box::new(backend)), config).with_stats(Arc::new(LlmStats::default()));
        return Ok((Box::new(p), n));
    }
    let max_objects = trace.config.get("max_objects").and_then(|v| v.as_u64()).map(|v| v as usize);
    match baseline(&trace.policy, catalog, max_objects) {
        Some(p) => Ok((p, 0)),
        None => bail!("policy `{}` cannot be replayed (llm-* chains and the rule baselines can)", trace.policy),
    }
}

fn decisions(t: &Trace) -> Vec<Decision> {
    t.steps.iter().map(|s| s.output.decision).collect()
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let catalog = Catalog::embedded();
    let file = std::fs::File::open(&args.trace).with_context(|| format!("opening {}", args.trace.display()))?;
    let (mut same, mut differ, mut calls) = (0usize, 0usize, 0usize);
    for (k, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", args.trace.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let at = format!("{}:{}", args.trace.display(), k + 1);
        let v: serde_json::Value = serde_json::from_str(&line).with_context(|| format!("{at}: not JSON"))?;
        let t = v.get("trace").cloned().unwrap_or(v);
        let recorded: Trace = serde_json::from_value(t).with_context(|| format!("{at}: not an episode trace (expected the lines `roep eval --traces` writes)"))?;
        let (mut policy, n) = policy_for(&recorded, catalog).with_context(|| at.clone())?;
        calls += n;
        let mut robot = ReplayRobot { observations: recorded.steps.iter().map(|s| s.observation.clone()).collect(), next: 0 };
        let outcome = run_episode(&mut robot, policy.as_mut(), &recorded.question, catalog, recorded.seed);
        let verdict = match outcome {
            Ok(t) if decisions(&t) == decisions(&recorded) && t.answer == recorded.answer => Ok(()),
            Ok(t) => Err(format!("actions {:?} now, {:?} recorded", decisions(&t), decisions(&recorded))),
            Err(e) => Err(e.to_string()),
        };
        match verdict {
            Ok(()) => {
                same += 1;
                if args.verbose {
                    println!("same     {at} {} \"{}\"", recorded.policy, recorded.question.text);
                }
            }
            Err(why) => {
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
