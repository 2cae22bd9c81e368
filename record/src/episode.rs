//! Finished episodes (their traces) turned into a recording's messages on the episode clock.
//!
//! The clock: an episode starts where the previous one ended plus [`GAP_S`]. Each observation
//! is at the time the robot took it; the world is still while the agent thinks (a simulated
//! episode's clock does not run during decisions), so decisions, prompts and replies follow the
//! observation by a millisecond. A driven move lasts as long as the simulator drove it, every
//! control tick recorded; a teleporting robot's move is given [`TELEPORT_S`].

use roep_agent::episode::Trace;
use roep_agent::policy::Decision;
use roep_agent::robot::{CameraFrame, MoveReport, Observation};
use roep_msgs::{
    CameraInfo, Header, LaserScan, Odometry, Point, Pose, PoseWithCovariance, Quaternion, TfMessage, Time, Transform, TransformStamped,
    Twist, TwistWithCovariance, Vector3,
};
use roep_sim::world::{head_pitch, BasePose, CAMERA_HEIGHT};
use serde_json::{json, Value};

use crate::topics::{self, BASE_FRAME, CAMERA_FRAME, LASER_FRAME, ODOM_FRAME, OPTICAL_FRAME};
use crate::writer::{JsonSchema, PixelData, Pixels, Recorder, Written};
use crate::RecordError;

/// Seconds between one episode's end and the next one's start.
pub const GAP_S: f64 = 1.0;
/// Seconds a teleporting robot's move takes on the recording's clock.
pub const TELEPORT_S: f64 = 1.0;
/// Seconds from an observation to the decision taken on it.
const THINK_S: f64 = 0.001;

/// What a recording says of an episode besides its trace.
#[derive(Debug, Clone, Default)]
pub struct EpisodeInfo {
    /// A name for the episode: `L3 #12`, a scenario's file, `question 2`.
    pub label: String,
    /// The right answer, when it is known (simulated scenes).
    pub truth: Option<roep_agent::Answer>,
    /// The table's objects, when the scene is simulated: drawn on `/scene`.
    pub scene: Option<crate::SceneMarkers>,
}

/// A recording episodes are added to one after another.
pub struct EpisodeRecorder {
    recorder: Recorder,
    /// Where the next episode starts on the recording's clock, seconds.
    next_start: f64,
    episodes: u64,
}

impl EpisodeRecorder {
    /// Episodes go to `recorder`, the first at time 0.
    pub fn new(recorder: Recorder) -> Self {
        EpisodeRecorder { recorder, next_start: 0.0, episodes: 0 }
    }

    /// Episodes recorded so far.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// Adds one finished episode.
    pub fn add(&mut self, trace: &Trace, info: &EpisodeInfo) -> Result<(), RecordError> {
        let r = &mut self.recorder;
        let k = self.episodes;
        let mut t = self.next_start;
        let policy = trace.policy.as_str();
        r.json(
            topics::EPISODE,
            EPISODE_SCHEMA,
            stamp(t),
            &json!({"event": "start", "episode": k, "label": info.label, "policy": policy, "seed": trace.seed}),
        )?;
        r.json(topics::QUESTION, QUESTION_SCHEMA, stamp(t), &json!({"episode": k, "text": trace.question.text}))?;
        if let Some(scene) = &info.scene {
            r.json(topics::SCENE, crate::scene::SCENE_SCHEMA, stamp(t), &scene.update(stamp(t)))?;
        }
        let mut scanned_during_move = false;
        for (i, step) in trace.steps.iter().enumerate() {
            observation(r, t, &step.observation, !scanned_during_move)?;
            let think = t + THINK_S;
            for (j, call) in step.output.calls.iter().enumerate() {
                let (prompt, reply) = split_call(call);
                r.json(topics::PROMPT, CALL_SCHEMA, stamp(think), &json!({"episode": k, "step": i, "call": j, "prompt": prompt}))?;
                r.json(topics::REPLY, CALL_SCHEMA, stamp(think), &json!({"episode": k, "step": i, "call": j, "reply": reply}))?;
            }
            let o = &step.output;
            r.json(
                topics::DECISION,
                DECISION_SCHEMA,
                stamp(think),
                &json!({"episode": k, "step": i, "action": o.decision.action_name(), "decision": o.decision, "reasoning": o.reasoning}),
            )?;
            match o.decision {
                Decision::Answer(answer) => {
                    let correct = info.truth.map(|truth| truth == answer);
                    r.json(
                        topics::ANSWER,
                        ANSWER_SCHEMA,
                        stamp(think),
                        &json!({"episode": k, "answer": answer.to_string(), "truth": info.truth, "correct": correct, "moves": trace.moves}),
                    )?;
                    t = think;
                }
                Decision::Rotate(_) => {
                    let report = trace.move_reports.get(i);
                    scanned_during_move = report.and_then(|m| m.motion.as_ref()).is_some_and(|m| !m.scans.is_empty());
                    t = drive(r, think + THINK_S, report)?;
                }
            }
        }
        let trace_json =
            serde_json::to_value(trace).map_err(|e| RecordError::Encode { topic: topics::EPISODE.into(), reason: e.to_string() })?;
        r.json(
            topics::EPISODE,
            EPISODE_SCHEMA,
            stamp(t),
            &json!({"event": "end", "episode": k, "label": info.label, "policy": policy, "truth": info.truth, "trace": trace_json}),
        )?;
        self.next_start = t + GAP_S;
        self.episodes += 1;
        Ok(())
    }

    /// Closes the file (writes its index).
    pub fn finish(self) -> Result<Written, RecordError> {
        self.recorder.finish()
    }
}

fn stamp(t: f64) -> Time {
    Time::from_secs_f64(t)
}

fn header(t: f64, frame: &str) -> Header {
    Header { stamp: stamp(t), frame_id: frame.to_string() }
}

/// Everything one observation holds: pose (odometry and TF), scan, camera and detections.
fn observation(r: &mut Recorder, t: f64, o: &Observation, with_scan: bool) -> Result<(), RecordError> {
    let base = o.base.unwrap_or_else(|| o.pose.base_pose());
    pose(r, t, base, Twist::zero())?;
    if let (true, Some(scan)) = (with_scan, &o.scan) {
        laser(r, t, scan)?;
    }
    if let Some(f) = &o.frame {
        camera(r, t, f)?;
    }
    r.ros(topics::DETECTIONS, stamp(t), &roep_ros2::detections::to_msg(header(t, OPTICAL_FRAME), &o.detections))?;
    r.json(topics::ANNOTATIONS, ANNOTATIONS_SCHEMA, stamp(t), &annotations(t, o))
}

/// A move: every tick's command, pose and TF, and the scans taken, from `t`; returns when it ended.
fn drive(r: &mut Recorder, t: f64, report: Option<&MoveReport>) -> Result<f64, RecordError> {
    let Some(report) = report else { return Ok(t + TELEPORT_S) };
    let Some(motion) = &report.motion else { return Ok(t + report.seconds.max(TELEPORT_S)) };
    for (dt, base, cmd) in &motion.ticks {
        r.ros(topics::CMD_VEL, stamp(t + dt), cmd)?;
        pose(r, t + dt, *base, *cmd)?;
    }
    for (dt, _, scan) in &motion.scans {
        laser(r, t + dt, scan)?;
    }
    let last = motion.ticks.last().map_or(0.0, |(dt, _, _)| *dt);
    Ok(t + report.seconds.max(last))
}

fn pose(r: &mut Recorder, t: f64, b: BasePose, velocity: Twist) -> Result<(), RecordError> {
    let orientation = Quaternion::from_yaw(b.theta as f64);
    let odom = Odometry {
        header: header(t, ODOM_FRAME),
        child_frame_id: BASE_FRAME.into(),
        pose: PoseWithCovariance {
            pose: Pose { position: Point { x: b.x as f64, y: b.y as f64, z: 0.0 }, orientation },
            ..Default::default()
        },
        twist: TwistWithCovariance { twist: velocity, ..Default::default() },
    };
    r.ros(topics::ODOM, stamp(t), &odom)?;
    // The camera is pitched down about the base's y axis (positive pitch tips +x downward).
    let half = 0.5 * head_pitch() as f64;
    let tf = TfMessage {
        transforms: vec![
            TransformStamped {
                header: header(t, ODOM_FRAME),
                child_frame_id: BASE_FRAME.into(),
                transform: Transform { translation: Vector3 { x: b.x as f64, y: b.y as f64, z: 0.0 }, rotation: orientation },
            },
            TransformStamped {
                header: header(t, BASE_FRAME),
                child_frame_id: CAMERA_FRAME.into(),
                transform: Transform {
                    translation: Vector3 { x: 0.0, y: 0.0, z: CAMERA_HEIGHT as f64 },
                    rotation: Quaternion { x: 0.0, y: half.sin(), z: 0.0, w: half.cos() },
                },
            },
            TransformStamped {
                header: header(t, CAMERA_FRAME),
                child_frame_id: OPTICAL_FRAME.into(),
                // x forward, y left, z up -> z forward, x right, y down (REP 103's optical frame).
                transform: Transform { translation: Vector3::default(), rotation: Quaternion { x: -0.5, y: 0.5, z: -0.5, w: 0.5 } },
            },
        ],
    };
    r.ros(topics::TF, stamp(t), &tf)
}

fn laser(r: &mut Recorder, t: f64, scan: &LaserScan) -> Result<(), RecordError> {
    let mut s = scan.clone();
    s.header = header(t, LASER_FRAME);
    r.ros(topics::SCAN, stamp(t), &s)
}

fn camera(r: &mut Recorder, t: f64, f: &CameraFrame) -> Result<(), RecordError> {
    let (w, h) = (f.width, f.height);
    let px = |encoding, step, data| Pixels { frame_id: OPTICAL_FRAME, width: w, height: h, encoding, step, data };
    // roep's pixel u runs from the image's left edge, so the centre 0.5 * w is ROS's (w - 1) / 2,
    // where a pixel's centre is an integer.
    let (cx, cy) = (0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
    r.ros(topics::CAMERA_INFO, stamp(t), &CameraInfo::pinhole(header(t, OPTICAL_FRAME), w, h, f.focal_px as f64, cx, cy))?;
    if f.rgb.len() == 3 * w as usize * h as usize {
        r.image(topics::IMAGE, stamp(t), &px("rgb8", 3 * w, PixelData::Bytes(&f.rgb)))?;
    }
    if f.depth.len() == w as usize * h as usize {
        r.image(topics::DEPTH, stamp(t), &px("16UC1", 2 * w, PixelData::Millimetres(&f.depth)))?;
    }
    Ok(())
}

/// The detections as Foxglove image annotations: a box outline and a label per detection.
fn annotations(t: f64, o: &Observation) -> Value {
    let ts = stamp(t);
    let time = json!({"sec": ts.sec, "nsec": ts.nanosec});
    let boxed: Vec<_> = o.detections.iter().filter_map(|d| d.bbox.map(|b| (d, b))).collect();
    let points: Vec<Value> = boxed
        .iter()
        .map(|(_, b)| {
            let (x0, y0, x1, y1) = (b.x0, b.y0, b.x1, b.y1);
            json!({
                "timestamp": time, "type": 2, "thickness": 2.0,
                "points": [{"x": x0, "y": y0}, {"x": x1, "y": y0}, {"x": x1, "y": y1}, {"x": x0, "y": y1}],
                "outline_color": {"r": 1.0, "g": 0.85, "b": 0.1, "a": 1.0},
                "outline_colors": [], "fill_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}
            })
        })
        .collect();
    let texts: Vec<Value> = boxed
        .iter()
        .map(|(d, b)| {
            json!({
                "timestamp": time, "position": {"x": b.x0, "y": (b.y0 - 2.0).max(0.0)},
                "text": format!("{} {:.2}", d.label, d.score), "font_size": 10.0,
                "text_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 1.0},
                "background_color": {"r": 1.0, "g": 0.85, "b": 0.1, "a": 0.9}
            })
        })
        .collect();
    json!({"circles": [], "points": points, "texts": texts})
}

/// A model call as its prompt and its reply.
fn split_call(call: &roep_llm::ModelCall) -> (Value, Value) {
    let mut v = serde_json::to_value(call).unwrap_or(Value::Null);
    let prompt = v.as_object_mut().and_then(|o| o.remove("request").or_else(|| o.remove("prompt"))).unwrap_or(Value::Null);
    (prompt, v)
}

const EPISODE_SCHEMA: JsonSchema = JsonSchema {
    name: "roep.Episode",
    schema: r#"{"type":"object","properties":{"event":{"enum":["start","end"]},"episode":{"type":"integer"},"label":{"type":"string"},"policy":{"type":"string"},"seed":{"type":"integer"},"truth":{"type":["boolean","integer","null"],"description":"true/false, or the count on a counting question"},"trace":{"type":"object","description":"the episode's trace, as roep's --traces files hold it"}},"required":["event","episode"]}"#,
};
const QUESTION_SCHEMA: JsonSchema = JsonSchema {
    name: "roep.Question",
    schema: r#"{"type":"object","properties":{"episode":{"type":"integer"},"text":{"type":"string"}},"required":["episode","text"]}"#,
};
const CALL_SCHEMA: JsonSchema = JsonSchema {
    name: "roep.ModelCall",
    schema: r#"{"type":"object","properties":{"episode":{"type":"integer"},"step":{"type":"integer"},"call":{"type":"integer"},"prompt":{},"reply":{}},"required":["episode","step","call"]}"#,
};
const DECISION_SCHEMA: JsonSchema = JsonSchema {
    name: "roep.Decision",
    schema: r#"{"type":"object","properties":{"episode":{"type":"integer"},"step":{"type":"integer"},"action":{"enum":["rotate_left","rotate_right","stop_and_predict"]},"decision":{},"reasoning":{"type":"string"}},"required":["episode","step","action"]}"#,
};
const ANSWER_SCHEMA: JsonSchema = JsonSchema {
    name: "roep.Answer",
    schema: r#"{"type":"object","properties":{"episode":{"type":"integer"},"answer":{"type":"string","description":"yes, no, or the count on a counting question"},"truth":{"type":["boolean","integer","null"]},"correct":{"type":["boolean","null"]},"moves":{"type":"integer"}},"required":["episode","answer"]}"#,
};
const ANNOTATIONS_SCHEMA: JsonSchema = JsonSchema {
    name: "foxglove.ImageAnnotations",
    schema: r#"{"type":"object","properties":{"circles":{"type":"array"},"points":{"type":"array"},"texts":{"type":"array"}}}"#,
};

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use roep_agent::policy::{BuildContext, PolicySpec};
    use roep_agent::{run_episode, Question, SimRobot};
    use roep_sim::Catalog;

    /// Table A.1 scenario 2 played by `ideal` on ray-cast views, with `seed`.
    pub(crate) fn episode(c: &'static Catalog, seed: u64) -> Trace {
        let scenario =
            roep_sim::Scenario::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/table_a1_2.toml")), c)
                .unwrap();
        let mut robot = SimRobot::ray_cast_default(c, scenario.scene.clone());
        let spec: PolicySpec = "ideal".parse().unwrap();
        let mut policy = spec.prepare(&BuildContext::new(c)).unwrap().build().unwrap();
        run_episode(&mut robot, policy.as_mut(), &Question::new(scenario.question), c, seed).unwrap()
    }

    #[test]
    fn episodes_follow_one_another_and_their_traces_read_back() {
        let c = Catalog::embedded();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.mcap");
        let mut rec = EpisodeRecorder::new(Recorder::create(&path).unwrap());
        let (a, b) = (episode(c, 1), episode(c, 2));
        assert!(a.moves >= 1, "the eraser is hidden from the start");
        rec.add(&a, &EpisodeInfo { label: "first".into(), truth: Some(roep_agent::Answer::YES), scene: None }).unwrap();
        rec.add(&b, &EpisodeInfo { label: "second".into(), truth: Some(roep_agent::Answer::YES), scene: None }).unwrap();
        assert_eq!(rec.episodes(), 2);
        rec.finish().unwrap();

        let back = crate::read_traces(&path).unwrap();
        assert!(back.cut_short.is_none());
        let back = back.traces;
        assert_eq!(back.len(), 2);
        assert!(back[0].0.contains("episode 0") && back[1].0.contains("episode 1"), "{:?}", back.iter().map(|b| &b.0).collect::<Vec<_>>());
        assert_eq!(serde_json::to_value(&back[0].1).unwrap(), serde_json::to_value(&a).unwrap());

        let bytes = std::fs::read(&path).unwrap();
        let mut times: Vec<(String, u64)> = Vec::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            times.push((m.channel.topic.clone(), m.log_time));
        }
        let boundaries: Vec<u64> = times.iter().filter(|(t, _)| t == topics::EPISODE).map(|(_, ns)| *ns).collect();
        assert_eq!(boundaries.len(), 4);
        assert!(boundaries.windows(2).all(|w| w[0] < w[1]), "start < end < next start < next end: {boundaries:?}");
        // A teleporting robot's moves take TELEPORT_S each on the clock.
        let first_len = (boundaries[1] - boundaries[0]) as f64 * 1e-9;
        assert!(first_len >= a.moves as f64 * TELEPORT_S, "{first_len} s for {} moves", a.moves);
        let decisions = times.iter().filter(|(t, _)| t == topics::DECISION).count();
        assert_eq!(decisions, a.steps.len() + b.steps.len());
        // No renderer: no camera images, but the detections of every view.
        assert_eq!(times.iter().filter(|(t, _)| t == topics::IMAGE).count(), 0);
        assert_eq!(times.iter().filter(|(t, _)| t == topics::DETECTIONS).count(), decisions);
    }

    #[test]
    fn a_file_cut_short_keeps_the_episodes_before_the_cut() {
        let c = Catalog::embedded();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("long.mcap");
        let mut rec = EpisodeRecorder::new(Recorder::create(&path).unwrap());
        // Enough episodes for several chunks (each episode's end record holds its whole trace).
        let e = episode(c, 1);
        let n = 300;
        for k in 0..n {
            rec.add(&e, &EpisodeInfo { label: format!("e{k}"), truth: Some(roep_agent::Answer::YES), scene: None }).unwrap();
        }
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        // As a command killed mid-write leaves it: no summary, the last chunk unfinished.
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
        let back = crate::read_traces(&cut).unwrap();
        let why = back.cut_short.expect("the cut is reported");
        assert!((1..n).contains(&back.traces.len()), "{} of {n} episodes before the cut", back.traces.len());
        assert!(back.traces.len() >= n * 4 / 10, "only {} of {n} before a cut at 60%: {why}", back.traces.len());
        for (k, (at, t)) in back.traces.iter().enumerate() {
            assert!(at.contains(&format!("(episode {k})")), "{at}");
            assert_eq!(t.seed, e.seed);
        }
        // Cut inside the first chunk: nothing complete, an error that says the file ends early.
        std::fs::write(&cut, &bytes[..64]).unwrap();
        let err = crate::read_traces(&cut).unwrap_err().to_string();
        assert!(err.contains("cut.mcap") && err.contains("ends early"), "{err}");
    }

    #[test]
    fn a_file_without_episodes_or_not_mcap_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let empty = dir.path().join("empty.mcap");
        Recorder::create(&empty).unwrap().finish().unwrap();
        let e = crate::read_traces(&empty).unwrap_err().to_string();
        assert!(e.contains("empty.mcap") && e.contains("no roep episodes"), "{e}");
        let junk = dir.path().join("junk.mcap");
        std::fs::write(&junk, b"\x89MCAP0\r\n then nothing sensible").unwrap();
        let e = crate::read_traces(&junk).unwrap_err().to_string();
        assert!(e.contains("junk.mcap"), "{e}");
    }
}
