//! The trace viewer's side: traces files (the JSON lines `roep eval --traces` writes, and the
//! questions asked on the page) indexed once, and each episode read back on demand as a
//! timeline of views, boxes, prompts, replies and decisions.

use std::collections::VecDeque;
use std::io::{BufRead, Read, Seek};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

use roep_agent::eval::{EpisodeRecord, ScenarioResult, MAX_TRACE_LINE};
use roep_agent::Trace;
use roep_llm::{ModelCall, Prompt};
use roep_sim::world::BasePose;
use roep_sim::{Catalog, Scenario, Scene};
use roep_vision::Detection;
use serde::Serialize;

use crate::scenes::{arc, Drawing, SceneRef};
use crate::WebError;

/// Files listed at most.
const MAX_FILES: usize = 500;
/// Episodes listed per file at most (the rest are reached by number).
const MAX_LISTED: usize = 5000;
/// Files whose index is kept.
const INDEXES_KEPT: usize = 4;
/// The largest scenario file read back to draw a trace's table.
const MAX_SCENARIO_BYTES: u64 = 1 << 20;

/// A traces file in the directory.
#[derive(Debug, Clone, Serialize)]
pub struct FileInfo {
    /// Its name.
    pub name: String,
    /// Its size.
    pub bytes: u64,
}

/// One episode of a file, in a line.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The episode's number in the file, from 0.
    pub i: usize,
    /// The line it is on, from 1.
    pub line: usize,
    /// Where it came from: `L3-2-occ #4`, or the scenario.
    pub label: String,
    /// The question.
    pub question: String,
    /// The policy's name.
    pub policy: String,
    /// The answer given.
    pub answer: roep_agent::Answer,
    /// The truth, when the file records it.
    pub truth: Option<roep_agent::Answer>,
    /// Whether the answer was right, when the truth is recorded.
    pub correct: Option<bool>,
    /// Moves made.
    pub moves: usize,
    /// Decisions taken.
    pub decisions: usize,
}

/// A file's episodes.
#[derive(Debug, Clone, Serialize)]
pub struct Listing {
    /// The file.
    pub name: String,
    /// Episodes in it.
    pub total: usize,
    /// The first of them.
    pub episodes: Vec<Summary>,
    /// Anything the reader should know (a last line cut short, episodes not listed).
    pub note: Option<String>,
}

/// One model call, as text.
#[derive(Debug, Clone, Serialize)]
pub struct CallView {
    /// `complete` or `score`.
    pub kind: &'static str,
    /// The prompt, each chat message headed by its role.
    pub prompt: String,
    /// The reply, or each choice with its log-probability.
    pub reply: String,
    /// Wall time, ms.
    pub ms: f64,
    /// Whether the response cache answered.
    pub cached: bool,
}

/// One decision of a recorded episode.
#[derive(Debug, Clone, Serialize)]
pub struct StepDetail {
    /// The decision's number, from 0.
    pub k: usize,
    /// The pose the robot believed it was at.
    pub pose: usize,
    /// Where the base really was, when recorded.
    pub base: Option<BasePose>,
    /// The detections it decided on.
    pub detections: Vec<Detection>,
    /// Where the page fetches the saved view, when it is still there.
    pub view_url: Option<String>,
    /// Why there is no view to show.
    pub view_note: Option<String>,
    /// `rotate_left`, `rotate_right` or `stop_and_predict`.
    pub action: String,
    /// With `stop_and_predict`: the answer.
    pub answer: Option<roep_agent::Answer>,
    /// The reasoning.
    pub reasoning: String,
    /// The model calls behind the decision.
    pub calls: Vec<CallView>,
    /// The table top-down with the robot here and its path so far.
    pub topdown: String,
}

/// A recorded episode, step by step.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeDetail {
    /// The file.
    pub file: String,
    /// The episode in a line.
    pub summary: Summary,
    /// The policy as the trace states it (what `roep replay` rebuilds).
    pub spec: serde_json::Value,
    /// Its decisions.
    pub steps: Vec<StepDetail>,
    /// Where the runner stepped in.
    pub interventions: Vec<String>,
}

struct Index {
    name: String,
    len: u64,
    modified: Option<SystemTime>,
    /// Each episode's byte range in the file.
    ranges: Vec<(u64, usize)>,
    listing: Listing,
}

/// A parsed line.
struct Record {
    trace: Trace,
    label: String,
    truth: Option<roep_agent::Answer>,
    correct: Option<bool>,
    /// A scene to draw it on, when the record names one that can be had again.
    scene: Option<String>,
}

/// The traces directory, and the indexes of the files opened lately.
pub struct TraceFiles {
    dir: PathBuf,
    max_bytes: u64,
    indexes: Mutex<VecDeque<Arc<Index>>>,
}

impl TraceFiles {
    /// The files of `dir`, each opened only up to `max_bytes`.
    pub fn new(dir: PathBuf, max_bytes: u64) -> Self {
        TraceFiles { dir, max_bytes, indexes: Mutex::new(VecDeque::new()) }
    }

    /// The `*.jsonl` files, sorted by name.
    pub fn list(&self) -> Vec<FileInfo> {
        let Ok(entries) = std::fs::read_dir(&self.dir) else { return Vec::new() };
        let mut files: Vec<FileInfo> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let meta = e.metadata().ok().filter(|m| m.is_file())?;
                let name = e.file_name().into_string().ok().filter(|n| n.ends_with(".jsonl"))?;
                Some(FileInfo { name, bytes: meta.len() })
            })
            .collect();
        files.sort_by(|a, b| a.name.cmp(&b.name));
        files.truncate(MAX_FILES);
        files
    }

    /// The path of a listed file; anything else (another directory, a path) is not found.
    fn path(&self, name: &str) -> Result<PathBuf, WebError> {
        if self.list().iter().any(|f| f.name == name) {
            Ok(self.dir.join(name))
        } else {
            Err(WebError::NotFound(format!("no traces file `{name}` in {}", self.dir.display())))
        }
    }

    fn index(&self, name: &str) -> Result<Arc<Index>, WebError> {
        let path = self.path(name)?;
        let meta = std::fs::metadata(&path).map_err(|e| WebError::Trace(format!("{name}: {e}")))?;
        let modified = meta.modified().ok();
        let mut kept = self.indexes.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(i) = kept.iter().find(|i| i.name == name && i.len == meta.len() && i.modified == modified) {
            return Ok(i.clone());
        }
        if meta.len() > self.max_bytes {
            return Err(WebError::Trace(format!(
                "{name} is {} bytes; this server opens traces files of up to {} bytes (--max-trace-bytes)",
                meta.len(),
                self.max_bytes
            )));
        }
        let index = Arc::new(read_index(name, &path, meta.len(), modified)?);
        kept.retain(|i| i.name != name);
        kept.push_back(index.clone());
        while kept.len() > INDEXES_KEPT {
            kept.pop_front();
        }
        Ok(index)
    }

    /// The episodes of file `name`.
    pub fn listing(&self, name: &str) -> Result<Listing, WebError> {
        Ok(self.index(name)?.listing.clone())
    }

    fn record(&self, name: &str, i: usize) -> Result<(Arc<Index>, Record), WebError> {
        let index = self.index(name)?;
        let &(offset, len) = index
            .ranges
            .get(i)
            .ok_or_else(|| WebError::NotFound(format!("{name} holds {} episodes; there is no episode {i}", index.ranges.len())))?;
        let mut f = std::fs::File::open(self.dir.join(name)).map_err(|e| WebError::Trace(format!("{name}: {e}")))?;
        f.seek(std::io::SeekFrom::Start(offset)).map_err(|e| WebError::Trace(format!("{name}: {e}")))?;
        let mut buf = vec![0; len];
        f.read_exact(&mut buf).map_err(|e| WebError::Trace(format!("{name}: {e}")))?;
        let record = parse(&buf).map_err(|e| WebError::Trace(format!("{name} episode {i}: {e}")))?;
        Ok((index, record))
    }

    /// Episode `i` of file `name`, step by step.
    pub fn episode(&self, name: &str, i: usize) -> Result<EpisodeDetail, WebError> {
        let (index, r) = self.record(name, i)?;
        let catalog = Catalog::embedded();
        let scene = r.scene.as_deref().and_then(|s| scene_of(s, catalog));
        let summary = index.listing.episodes.get(i).cloned().unwrap_or_else(|| summarise(i, 0, &r));
        let bases: Vec<BasePose> =
            r.trace.steps.iter().map(|s| s.observation.base.unwrap_or_else(|| s.observation.pose.base_pose())).collect();
        let title = format!("{} | {}", summary.label, r.trace.question.text);
        let title = if scene.is_some() { title } else { format!("{title} (objects not recorded)") };
        let steps = r
            .trace
            .steps
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let mut path = vec![[bases[0].x, bases[0].y]];
                for w in bases[..=k].windows(2) {
                    path.extend(arc(w[0], w[1]).into_iter().skip(1));
                }
                let topdown =
                    Drawing { catalog, scene: scene.as_ref(), path: &path, robot: Some(bases[k]), scan: None, title: &title }.svg();
                let (view_url, view_note) = match &s.observation.image_path {
                    Some(p) if Path::new(p).is_file() => (Some(format!("/api/traces/{name}/{i}/view/{k}")), None),
                    Some(p) => (None, Some(format!("the view was saved at {p}, which is not there any more"))),
                    None => (None, Some("this run kept no images (ray-cast perception renders none); the boxes are drawn alone".into())),
                };
                let answer = match s.output.decision {
                    roep_agent::Decision::Answer(a) => Some(a),
                    roep_agent::Decision::Rotate(_) => None,
                };
                StepDetail {
                    k,
                    pose: s.observation.pose.index(),
                    base: s.observation.base,
                    detections: s.observation.detections.clone(),
                    view_url,
                    view_note,
                    action: s.output.decision.action_name().to_string(),
                    answer,
                    reasoning: s.output.reasoning.clone(),
                    calls: s.output.calls.iter().map(call_view).collect(),
                    topdown,
                }
            })
            .collect();
        Ok(EpisodeDetail {
            file: name.to_string(),
            summary,
            spec: serde_json::to_value(&r.trace.spec).unwrap_or_default(),
            steps,
            interventions: r.trace.interventions.iter().map(|i| format!("{i:?}")).collect(),
        })
    }

    /// The saved view of decision `k` of episode `i`: a PNG, bounded in size.
    pub fn view(&self, name: &str, i: usize, k: usize) -> Result<Vec<u8>, WebError> {
        let (_, r) = self.record(name, i)?;
        let step = r.trace.steps.get(k).ok_or_else(|| WebError::NotFound(format!("episode {i} has no decision {k}")))?;
        let path = step.observation.image_path.as_deref().ok_or_else(|| WebError::NotFound("no view was saved".into()))?;
        crate::live::read_png(Path::new(path)).map_err(|e| WebError::NotFound(format!("{path}: {e}")))
    }
}

/// Reads every line once: each episode's range and summary. A line that is not a record is
/// an error naming it, except a last line cut short (a run stopped while writing it), which
/// is left out with a note, as `roep eval --resume` leaves it out.
fn read_index(name: &str, path: &Path, len: u64, modified: Option<SystemTime>) -> Result<Index, WebError> {
    let file = std::fs::File::open(path).map_err(|e| WebError::Trace(format!("{name}: {e}")))?;
    let mut reader = std::io::BufReader::new(file);
    let (mut ranges, mut episodes, mut note) = (Vec::new(), Vec::new(), None);
    let (mut offset, mut line, mut buf) = (0u64, 0usize, Vec::new());
    loop {
        buf.clear();
        let n = (&mut reader)
            .take(MAX_TRACE_LINE as u64 + 1)
            .read_until(b'\n', &mut buf)
            .map_err(|e| WebError::Trace(format!("{name}: {e}")))?;
        if n == 0 {
            break;
        }
        line += 1;
        if n > MAX_TRACE_LINE {
            return Err(WebError::Trace(format!("{name} line {line}: longer than {MAX_TRACE_LINE} bytes")));
        }
        let whole = buf.ends_with(b"\n");
        let start = offset;
        offset += n as u64;
        if buf.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        match parse(&buf) {
            Ok(r) => {
                if episodes.len() < MAX_LISTED {
                    episodes.push(summarise(ranges.len(), line, &r));
                }
                ranges.push((start, n));
            }
            Err(e) if !whole && line > 1 => {
                note = Some(format!("line {line} was cut short ({e}) and is left out"));
            }
            Err(e) => return Err(WebError::Trace(format!("{name} line {line}: {e}"))),
        }
    }
    if ranges.is_empty() {
        return Err(WebError::Trace(format!("{name} holds no trace records (expected the JSON lines `roep eval --traces` writes)")));
    }
    if ranges.len() > MAX_LISTED {
        let more = format!("{} episodes; the first {MAX_LISTED} are listed, the rest can be opened by number", ranges.len());
        note = Some(note.map_or(more.clone(), |n| format!("{n}; {more}")));
    }
    let listing = Listing { name: name.to_string(), total: ranges.len(), episodes, note };
    Ok(Index { name: name.to_string(), len, modified, ranges, listing })
}

/// One line: an evaluation's episode, a scenario's result, or a bare trace.
fn parse(line: &[u8]) -> Result<Record, String> {
    let v: serde_json::Value = serde_json::from_slice(line).map_err(|e| format!("not JSON ({e})"))?;
    let has = |k: &str| v.get(k).is_some();
    if has("trace") && has("level") {
        let r: EpisodeRecord = serde_json::from_value(v).map_err(|e| format!("not an episode record ({e})"))?;
        Ok(Record {
            label: format!("{} #{}", r.level.name(), r.index),
            truth: Some(r.truth),
            correct: Some(r.correct),
            scene: None,
            trace: r.trace,
        })
    } else if has("trace") {
        let r: ScenarioResult = serde_json::from_value(v).map_err(|e| format!("not a scenario result ({e})"))?;
        let label = if r.title.is_empty() { r.file.clone() } else { r.title.clone() };
        Ok(Record { label, truth: Some(r.truth), correct: Some(r.correct), scene: Some(r.file), trace: r.trace })
    } else if has("steps") {
        let trace: Trace = serde_json::from_value(v).map_err(|e| format!("not a trace ({e})"))?;
        Ok(Record { label: "trace".into(), truth: None, correct: None, scene: None, trace })
    } else {
        Err("JSON, but not a trace record: it has no `trace` or `steps` field".into())
    }
}

fn summarise(i: usize, line: usize, r: &Record) -> Summary {
    Summary {
        i,
        line,
        label: r.label.clone(),
        question: r.trace.question.text.clone(),
        policy: r.trace.policy.clone(),
        answer: r.trace.answer,
        truth: r.truth,
        correct: r.correct,
        moves: r.trace.moves,
        decisions: r.trace.steps.len(),
    }
}

/// The scene a scenario result names: a scenario file that is still there, or a generated
/// scene as the page writes its source (`generated L4-overall seed 3 index 0`).
fn scene_of(source: &str, catalog: &Catalog) -> Option<Scene> {
    let words: Vec<&str> = source.split_whitespace().collect();
    if let ["generated", level, "seed", seed, "index", index] = words[..] {
        let r = SceneRef { scenario: None, seed: seed.parse().ok()?, level: Some(level.to_string()), index: index.parse().ok()? };
        return r.pick(catalog, Path::new("")).ok().map(|p| p.scene);
    }
    let path = Path::new(source);
    let small = std::fs::metadata(path).is_ok_and(|m| m.is_file() && m.len() <= MAX_SCENARIO_BYTES);
    (small && source.ends_with(".toml")).then(|| Scenario::load(path, catalog).ok().map(|s| s.scene)).flatten()
}

fn call_view(call: &ModelCall) -> CallView {
    let prompt_text = |p: &Prompt| match p {
        Prompt::Raw(s) => s.clone(),
        Prompt::Chat(messages) => messages
            .iter()
            .map(|m| {
                let role = serde_json::to_value(m.role).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default();
                format!("[{role}]\n{}", m.content)
            })
            .collect::<Vec<_>>()
            .join("\n\n"),
    };
    match call {
        ModelCall::Complete { request, text, ms, cached, .. } => {
            CallView { kind: "complete", prompt: prompt_text(&request.prompt), reply: text.clone(), ms: *ms, cached: *cached }
        }
        ModelCall::Score { prompt, choices, scores, ms } => CallView {
            kind: "score",
            prompt: prompt_text(prompt),
            reply: choices.iter().zip(scores).map(|(c, s)| format!("{c}: {s:.3}")).collect::<Vec<_>>().join("\n"),
            ms: *ms,
            cached: false,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("roep-web-traces-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn a_trace_line() -> String {
        let c = Catalog::embedded();
        let scene = SceneRef { scenario: None, seed: 1, level: Some("L3".into()), index: 0 }.pick(c, Path::new("")).unwrap();
        let mut robot = roep_agent::SimRobot::ray_cast_default(c, scene.scene.clone());
        let mut policy = roep_agent::policy::Ideal::new(c, None);
        let q = roep_agent::Question::new(scene.question.clone());
        let trace = roep_agent::run_episode(&mut robot, &mut policy, &q, c, 0).unwrap();
        let r = ScenarioResult {
            file: scene.source.clone(),
            title: scene.title,
            question: q.text,
            truth: roep_agent::Answer::YES,
            answer: trace.answer,
            correct: trace.answer == roep_agent::Answer::YES,
            moves: trace.moves,
            trace,
            scene: None,
        };
        serde_json::to_string(&r).unwrap()
    }

    #[test]
    fn a_file_of_records_is_listed_and_each_episode_read_back_step_by_step() {
        let d = dir("good");
        let line = a_trace_line();
        // A last line cut short, as an interrupted run leaves it.
        std::fs::write(d.join("t.jsonl"), format!("{line}\n{line}\n{}", &line[..40])).unwrap();
        let files = TraceFiles::new(d.clone(), 1 << 20);
        assert_eq!(files.list().iter().map(|f| f.name.as_str()).collect::<Vec<_>>(), ["t.jsonl"]);
        let l = files.listing("t.jsonl").unwrap();
        assert_eq!(l.total, 2);
        assert!(l.note.as_deref().unwrap_or("").contains("line 3 was cut short"), "{:?}", l.note);
        let e = files.episode("t.jsonl", 1).unwrap();
        assert!(e.steps.len() >= 2, "an L3 scene asks the ideal policy to look again");
        assert_eq!(e.steps[0].action, e.steps[0].action.to_lowercase());
        assert!(e.steps[1].topdown.contains("<polyline"), "the path to the second pose is drawn");
        assert!(e.steps[0].topdown.contains("<text"), "the generated scene's objects are drawn again");
        assert!(matches!(files.episode("t.jsonl", 2), Err(WebError::NotFound(_))));
    }

    #[test]
    fn bad_files_are_refused_with_the_line_that_is_wrong() {
        let d = dir("bad");
        std::fs::write(d.join("broken.jsonl"), format!("{}\n{{\"not\": \"a trace\"}}\n", a_trace_line())).unwrap();
        std::fs::write(d.join("garbage.jsonl"), "this is not json\n").unwrap();
        std::fs::write(d.join("big.jsonl"), vec![b' '; 4096]).unwrap();
        let files = TraceFiles::new(d.clone(), 3000);
        let e = files.listing("broken.jsonl").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("no `trace` or `steps`"), "{e}");
        let e = files.listing("garbage.jsonl").unwrap_err().to_string();
        assert!(e.contains("line 1: not JSON"), "{e}");
        let e = files.listing("big.jsonl").unwrap_err().to_string();
        assert!(e.contains("--max-trace-bytes"), "{e}");
        for name in ["../t.jsonl", "/etc/passwd", "missing.jsonl"] {
            assert!(matches!(files.listing(name), Err(WebError::NotFound(_))), "{name}");
        }
    }
}
