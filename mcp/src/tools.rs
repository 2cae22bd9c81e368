//! The five tools: their arguments and results as Rust types, and the JSON schemas derived
//! from those types, so what is accepted, what is returned and what clients are told are one.

use std::sync::Arc;

use rmcp::handler::server::common::{schema_for_input, schema_for_output};
use rmcp::model::{JsonObject, Tool, ToolAnnotations};
use roep_sim::world::Direction;
use roep_sim::Level;
use schemars::JsonSchema;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::CallError;

/// The longest question `ask` takes, in characters: the longest in roep's dialogues is under 100.
pub const MAX_QUESTION_CHARS: usize = 300;
/// The longest scenario name `reset` takes, in characters.
pub const MAX_NAME_CHARS: usize = 64;

/// The tools' names, in the order they are listed.
pub const NAMES: [&str; 5] = ["ask", "look", "rotate", "status", "reset"];

/// `ask`'s arguments.
#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AskArgs {
    /// The question, e.g. "Is there an eraser on the table?".
    #[schemars(length(min = 1, max = 300))]
    pub question: String,
}

/// The arguments of `look` and `status`: none.
#[derive(Debug, Clone, Default, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoArgs {}

/// Which way to circle the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
#[schemars(inline)]
pub enum Turn {
    /// `rotate_left`: the robot steps to its own left (clockwise seen from above).
    Left,
    /// `rotate_right`: the robot steps to its own right.
    Right,
}

impl From<Turn> for Direction {
    fn from(t: Turn) -> Self {
        match t {
            Turn::Left => Direction::Left,
            Turn::Right => Direction::Right,
        }
    }
}

impl From<Direction> for Turn {
    fn from(d: Direction) -> Self {
        match d {
            Direction::Left => Turn::Left,
            Direction::Right => Turn::Right,
        }
    }
}

/// `rotate`'s arguments.
#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RotateArgs {
    /// `left` or `right`: one 30-degree step around the table.
    pub direction: Turn,
}

/// A generated scene's level (section 5.4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, JsonSchema)]
#[schemars(inline)]
pub enum LevelArg {
    /// One object.
    L1,
    /// Two objects, both visible from the start pose.
    L2,
    /// Two objects, the smaller occluded from the start pose.
    L3,
    /// An even mix of the three.
    L4,
}

impl From<LevelArg> for Level {
    fn from(l: LevelArg) -> Self {
        match l {
            LevelArg::L1 => Level::L1,
            LevelArg::L2 => Level::L2,
            LevelArg::L3 => Level::L3,
            LevelArg::L4 => Level::L4,
        }
    }
}

/// `reset`'s arguments: a scenario, or a generated scene (seed, level, index), or nothing
/// (the same scene again, from the start).
#[derive(Debug, Clone, Default, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ResetArgs {
    /// A scenario by name, as the `roep://scenarios/NAME` resources list them, e.g.
    /// `table_a1_2` (also `table_a1_2.toml` or `scenarios/table_a1_2.toml`).
    #[schemars(length(min = 1, max = 64))]
    pub scenario: Option<String>,
    /// The generator seed of a new scene (not with `scenario`).
    pub seed: Option<u64>,
    /// The generated scene's level [default: L4].
    pub level: Option<LevelArg>,
    /// The sample within (seed, level) [default: 0].
    pub index: Option<u64>,
}

/// A detection's box in image pixels.
#[derive(Debug, Clone, Serialize, JsonSchema)]
#[schemars(inline)]
pub struct BoxOut {
    /// Left edge.
    pub x0: f32,
    /// Top edge.
    pub y0: f32,
    /// Right edge.
    pub x1: f32,
    /// Bottom edge.
    pub y1: f32,
}

/// One detected object.
#[derive(Debug, Clone, Serialize, JsonSchema)]
#[schemars(inline)]
pub struct DetectionOut {
    /// The catalog name, e.g. `eraser` or `bank_card`.
    pub label: String,
    /// Confidence in 0..1.
    pub score: f32,
    /// Where it is in the image, when the detector gives a box.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bbox: Option<BoxOut>,
}

impl From<&roep_vision::Detection> for DetectionOut {
    fn from(d: &roep_vision::Detection) -> Self {
        DetectionOut {
            label: d.label.clone(),
            // A non-finite score would serialise as null, outside the schema.
            score: if d.score.is_finite() { d.score } else { 0.0 },
            bbox: d.bbox.map(|b| BoxOut { x0: b.x0, y0: b.y0, x1: b.x1, y1: b.y1 }),
        }
    }
}

/// `look`'s result (the image itself comes as MCP image content beside it).
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct LookResult {
    /// The pose (0..11) the robot believes it is at.
    pub pose: usize,
    /// Moves made in this episode.
    pub moves: usize,
    /// Moves this episode has left.
    pub moves_left: usize,
    /// The view in words, as roep's agent reads it, e.g. "I see a laptop and a mug.".
    pub description: String,
    /// The detections, left to right.
    pub detections: Vec<DetectionOut>,
    /// Where the view was saved as a PNG, when the robot keeps images (the simulated one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
}

/// How far a driven move ended from its target.
#[derive(Debug, Clone, Serialize, JsonSchema)]
#[schemars(inline)]
pub struct AccuracyOut {
    /// Arc driven less the 30-degree step, degrees.
    pub arc_error_deg: f64,
    /// Distance to the table centre less the circle's radius, m.
    pub radius_error_m: f64,
    /// Bearing of the table centre less the heading, degrees.
    pub heading_error_deg: f64,
}

/// `rotate`'s result.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct RotateResult {
    /// The way the robot circled.
    pub direction: Turn,
    /// The pose it reached.
    pub pose: usize,
    /// Moves made in this episode, this one included.
    pub moves: usize,
    /// Moves this episode has left.
    pub moves_left: usize,
    /// Seconds the move took (0 for the teleporting simulator).
    pub seconds: f64,
    /// How far the base ended from its target, when the robot knows (the driving simulator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub accuracy: Option<AccuracyOut>,
}

/// `status`'s result.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct StatusResult {
    /// Which robot: `sim` or `ros2`.
    pub robot: String,
    /// What is on the table, in words (a scenario's title, a generated scene's seed).
    pub scene: String,
    /// The episode's number, from 1; `reset` and `ask` each start one.
    pub episode: u64,
    /// The pose (0..11) the robot believes it is at.
    pub pose: usize,
    /// Moves made in this episode.
    pub moves: usize,
    /// Moves this episode has left.
    pub moves_left: usize,
    /// Moves an episode may make.
    pub max_moves: usize,
    /// Whether every motion waits for the operator's `yes` on roep's terminal.
    pub confirm: bool,
    /// Whether the emergency stop is engaged (robots that have one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estop: Option<bool>,
}

/// `reset`'s result.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ResetResult {
    /// What is on the table now, in words.
    pub scene: String,
    /// The question that comes with the scene, when it has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub question: Option<String>,
    /// The new episode's number.
    pub episode: u64,
    /// The pose the robot starts from.
    pub pose: usize,
    /// Moves the new episode has.
    pub moves_left: usize,
}

/// A yes/no answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[schemars(inline)]
#[serde(rename_all = "lowercase")]
pub enum YesNo {
    /// The object is on the table.
    Yes,
    /// It is not.
    No,
}

impl From<bool> for YesNo {
    fn from(b: bool) -> Self {
        if b {
            YesNo::Yes
        } else {
            YesNo::No
        }
    }
}

/// The agent's answer: `"yes"`/`"no"`, or a number for "how many" questions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum Reply {
    /// To "is there ...".
    YesNo(YesNo),
    /// To "how many ...".
    Count(u8),
}

impl From<roep_agent::Answer> for Reply {
    fn from(a: roep_agent::Answer) -> Self {
        match a {
            roep_agent::Answer::Exists(b) => Reply::YesNo(b.into()),
            roep_agent::Answer::Count(n) => Reply::Count(n),
        }
    }
}

/// `ask`'s result (each view comes as MCP image content beside it, in order).
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct AskResult {
    /// The question asked.
    pub question: String,
    /// The agent's answer.
    pub answer: Reply,
    /// Moves the agent made.
    pub moves: usize,
    /// Its actions in order: `rotate_left`, `rotate_right`, `stop_and_predict`.
    pub actions: Vec<String>,
    /// Its reasoning, one decision a line.
    pub reasoning: String,
    /// The saved views it decided on, in order (the simulated robot).
    pub views: Vec<String>,
    /// The policy that decided, e.g. `ideal` or `llm-paper`.
    pub policy: String,
    /// The pose it answered from.
    pub pose: usize,
    /// The episode the question ran as.
    pub episode: u64,
    /// Where the episode runner stepped in (`move_budget_exhausted`); empty normally.
    pub interventions: Vec<String>,
}

/// The tools as clients list them: name, description, input and output schema, hints.
pub fn list() -> Vec<Tool> {
    let hints = |read_only: bool, idempotent: bool| {
        ToolAnnotations::default().read_only(read_only).destructive(false).idempotent(idempotent).open_world(false)
    };
    vec![
        tool::<AskArgs, AskResult>(
            "ask",
            "Ask roep's own agent whether an object is on the table. It starts a new episode (the simulated robot from the scene's start pose, the ROS 2 robot from where it stands), looks, circles the table up to six 30-degree moves and answers yes or no, with its reasoning and the views it saw.",
        )
        .annotate(hints(false, false)),
        tool::<NoArgs, LookResult>(
            "look",
            "The robot's current view: the scene description, the detections with their boxes and, on the simulated robot, the camera image.",
        )
        .annotate(hints(true, true)),
        tool::<RotateArgs, RotateResult>(
            "rotate",
            "Circle the table by one 30-degree step, left or right. An episode has six moves; a seventh is refused until `reset`.",
        )
        .annotate(hints(false, false)),
        tool::<NoArgs, StatusResult>("status", "Where the robot is: pose, moves used and left, the episode, the scene, the e-stop.")
            .annotate(hints(true, true)),
        tool::<ResetArgs, ResetResult>(
            "reset",
            "Start a new episode at the start pose: on a scenario by name (`scenario`), on a generated scene (`seed`, with `level` and `index`), or, with no arguments, on the same scene. The ROS 2 robot takes no scene: reset only renews its move budget.",
        )
        .annotate(hints(false, true)),
    ]
}

fn tool<A: JsonSchema + 'static, R: JsonSchema + 'static>(name: &'static str, description: &'static str) -> Tool {
    // The argument types are plain structs, so their schemas always have the object root MCP wants.
    let input: Arc<JsonObject> = schema_for_input::<A>().unwrap_or_else(|e| panic!("the schema of {name}'s arguments: {e}"));
    Tool::new(name, description, input).with_raw_output_schema(schema_for_output::<R>())
}

/// A tool's arguments, checked against its schema: missing, mistyped or unknown fields and
/// values outside their bounds are all refused with what is wrong.
pub fn parse<A: DeserializeOwned>(tool: &'static str, arguments: Option<JsonObject>) -> Result<A, CallError> {
    let value = serde_json::Value::Object(arguments.unwrap_or_default());
    serde_json::from_value(value).map_err(|e| CallError::InvalidArguments { tool, why: e.to_string() })
}

/// Bounds the schema states that serde does not check: text lengths and the reset choice.
pub fn check_ask(a: &AskArgs) -> Result<(), CallError> {
    let n = a.question.chars().count();
    if a.question.trim().is_empty() || n > MAX_QUESTION_CHARS {
        return Err(CallError::InvalidArguments {
            tool: "ask",
            why: format!("`question` must be 1 to {MAX_QUESTION_CHARS} characters, not {n}"),
        });
    }
    Ok(())
}

/// See [`check_ask`].
pub fn check_reset(a: &ResetArgs) -> Result<(), CallError> {
    let bad = |why: String| Err(CallError::InvalidArguments { tool: "reset", why });
    if let Some(s) = &a.scenario {
        let n = s.chars().count();
        if n == 0 || n > MAX_NAME_CHARS {
            return bad(format!("`scenario` must be 1 to {MAX_NAME_CHARS} characters, not {n}"));
        }
        if a.seed.is_some() || a.level.is_some() || a.index.is_some() {
            return bad("`scenario` names a scene; `seed`, `level` and `index` generate one: give one or the other".into());
        }
    } else if a.seed.is_none() && (a.level.is_some() || a.index.is_some()) {
        return bad("`level` and `index` need a `seed`".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(v: serde_json::Value) -> Option<JsonObject> {
        v.as_object().cloned()
    }

    #[test]
    fn every_tool_has_an_object_input_schema_and_an_output_schema() {
        let tools = list();
        assert_eq!(tools.iter().map(|t| t.name.as_ref()).collect::<Vec<_>>(), NAMES);
        for t in &tools {
            assert_eq!(t.input_schema.get("type").and_then(|v| v.as_str()), Some("object"), "{}", t.name);
            assert_eq!(t.input_schema.get("additionalProperties"), Some(&serde_json::json!(false)), "{}", t.name);
            assert!(t.output_schema.is_some(), "{}", t.name);
        }
        // Inlined, not behind `$ref`: some clients hand schemas to models as they are.
        let rotate = serde_json::to_value(&tools[2].input_schema).unwrap().to_string();
        assert!(rotate.contains(r#""left""#) && rotate.contains(r#""right""#) && !rotate.contains("$ref"), "{rotate}");
        let ask = serde_json::to_value(&tools[0].input_schema).unwrap();
        assert_eq!(ask["properties"]["question"]["maxLength"], MAX_QUESTION_CHARS, "{ask}");
    }

    #[test]
    fn arguments_outside_the_schema_are_refused() {
        let bad = [
            ("rotate", serde_json::json!({})),
            ("rotate", serde_json::json!({"direction": "up"})),
            ("rotate", serde_json::json!({"direction": "left", "speed": 9})),
            ("rotate", serde_json::json!({"direction": 1})),
        ];
        for (tool, a) in bad {
            let e = parse::<RotateArgs>(tool, args(a.clone())).unwrap_err();
            assert!(e.is_protocol(), "{a}: {e}");
        }
        assert_eq!(parse::<RotateArgs>("rotate", args(serde_json::json!({"direction": "right"}))).unwrap().direction, Turn::Right);
        assert!(parse::<NoArgs>("look", None).is_ok());
        assert!(parse::<NoArgs>("look", args(serde_json::json!({"x": 1}))).is_err());
        let long = AskArgs { question: "x".repeat(MAX_QUESTION_CHARS + 1) };
        assert!(check_ask(&long).is_err());
        assert!(check_ask(&AskArgs { question: " ".into() }).is_err());
        assert!(check_ask(&AskArgs { question: "Is there a mug on the table?".into() }).is_ok());
        let both: ResetArgs = parse("reset", args(serde_json::json!({"scenario": "table_a1_2", "seed": 3}))).unwrap();
        assert!(check_reset(&both).is_err());
        let level_only: ResetArgs = parse("reset", args(serde_json::json!({"level": "L3"}))).unwrap();
        assert!(check_reset(&level_only).is_err());
        assert!(parse::<ResetArgs>("reset", args(serde_json::json!({"seed": -1}))).is_err());
        assert!(parse::<ResetArgs>("reset", args(serde_json::json!({"seed": 3, "level": "L9"}))).is_err());
    }
}
