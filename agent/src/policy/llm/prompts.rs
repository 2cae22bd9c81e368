//! The prompt templates in `prompts/`, read at run time with embedded copies as fallback, and
//! the initial prompt of appendix A (task, actions, examples, constraints + the question).

use std::path::{Path, PathBuf};

use roep_llm::Message;
use roep_sim::world::{MAX_MOVES, POSE_STEP, ROBOT_RADIUS, TABLE_HEIGHT, TABLE_RADIUS};

/// Environment variable naming the prompts directory.
pub const PROMPTS_ENV: &str = "ROEP_PROMPTS_DIR";

/// The template files, by name, with the copies compiled into the binary.
const EMBEDDED: [(&str, &str); 7] = [
    ("task.txt", include_str!("../../../../prompts/task.txt")),
    ("actions.txt", include_str!("../../../../prompts/actions.txt")),
    ("examples.txt", include_str!("../../../../prompts/examples.txt")),
    ("constraints.txt", include_str!("../../../../prompts/constraints.txt")),
    ("correction.txt", include_str!("../../../../prompts/correction.txt")),
    ("structured_target.txt", include_str!("../../../../prompts/structured_target.txt")),
    ("structured_size.txt", include_str!("../../../../prompts/structured_size.txt")),
];

/// Stop sequences that keep the model from writing the user's turns itself.
pub const STOP_SEQUENCES: [&str; 3] = ["Observation:", "Question:", "\nExample"];

/// The templates of both chains.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PromptSet {
    /// `task.txt`: the setting and the task (part A of appendix A's initial prompt).
    pub task: String,
    /// `actions.txt`: the three actions and the move limit (part B).
    pub actions: String,
    /// `examples.txt`: the three examples (part C).
    pub examples: String,
    /// `constraints.txt`: the model's role and the reply's form (part D).
    pub constraints: String,
    /// `correction.txt`: the re-ask after a reply without a readable action (`{problem}`).
    pub correction: String,
    /// `structured_target.txt`: the structured chain's target question (`{question}`).
    pub structured_target: String,
    /// `structured_size.txt`: the structured chain's size question (`{hint}`, `{target}`,
    /// `{object}`).
    pub structured_size: String,
    /// Where the files were read from; `None` when every template is the embedded copy.
    pub source: Option<PathBuf>,
}

impl PromptSet {
    /// The copies compiled into the binary.
    pub fn embedded() -> Self {
        Self::from_fn(|name| embedded(name).to_string(), None)
    }

    /// Templates from [`find_dir`], each file falling back to its embedded copy when the
    /// directory lacks it or it cannot be read.
    pub fn load() -> Self {
        match find_dir() {
            Some(dir) => Self::from_dir(&dir),
            None => Self::embedded(),
        }
    }

    /// Templates from `dir`, with the same per-file fallback.
    pub fn from_dir(dir: &Path) -> Self {
        Self::from_fn(
            |name| std::fs::read_to_string(dir.join(name)).unwrap_or_else(|_| embedded(name).to_string()),
            Some(dir.to_path_buf()),
        )
    }

    fn from_fn(read: impl Fn(&str) -> String, source: Option<PathBuf>) -> Self {
        PromptSet {
            task: read("task.txt"),
            actions: read("actions.txt"),
            examples: read("examples.txt"),
            constraints: read("constraints.txt"),
            correction: read("correction.txt"),
            structured_target: read("structured_target.txt"),
            structured_size: read("structured_size.txt"),
            source,
        }
    }

    /// The system message: parts A-D of appendix A's initial prompt, with the geometry filled in.
    pub fn system(&self) -> String {
        let geometry = geometry_values();
        let vars: Vec<(&str, &str)> = geometry.iter().map(|(k, v)| (*k, v.as_str())).collect();
        [
            fill(&self.task, &vars),
            fill(&self.actions, &vars),
            format!("Here are three examples.\n\n{}", self.examples.trim_end()),
            fill(&self.constraints, &vars),
        ]
        .iter()
        .map(|s| s.trim_end().to_string())
        .collect::<Vec<_>>()
        .join("\n\n")
    }

    /// The conversation that opens an episode: the system prompt, then the user's question with
    /// the first scene description.
    pub fn initial_prompt(&self, question: &str, first_observation: &str) -> Vec<Message> {
        vec![Message::system(self.system()), Message::user(format!("Question: {question}\nObservation: {first_observation}"))]
    }

    /// The user turn that reports what the robot sees after a move.
    pub fn observation(&self, description: &str) -> Message {
        Message::user(format!("Observation: {description}"))
    }

    /// The user turn that asks again after a reply without a readable action.
    pub fn correction(&self, problem: &str) -> Message {
        Message::user(fill(&self.correction, &[("problem", problem)]).trim_end().to_string())
    }
}

fn embedded(name: &str) -> &'static str {
    EMBEDDED.iter().find(|(n, _)| *n == name).map(|(_, t)| *t).unwrap_or("")
}

/// The prompts directory: `$ROEP_PROMPTS_DIR`, else the `prompts/` holding `task.txt` of the
/// repository found from the executable ([`roep_locate::roots`]; never the working directory).
pub fn find_dir() -> Option<PathBuf> {
    roep_locate::find_dir(PROMPTS_ENV, Path::new("prompts"), "task.txt").ok()
}

/// Replaces each `{key}` with its value; unknown placeholders stay as written.
pub fn fill(template: &str, vars: &[(&str, &str)]) -> String {
    let mut out = template.to_string();
    for (k, v) in vars {
        out = out.replace(&format!("{{{k}}}"), v);
    }
    out
}

/// The simulator's geometry in the units the task description uses.
fn geometry_values() -> Vec<(&'static str, String)> {
    let cm = |m: f32| format!("{:.0}", m * 100.0);
    vec![
        ("robot_distance_cm", cm(ROBOT_RADIUS)),
        ("table_height_cm", cm(TABLE_HEIGHT)),
        ("table_radius_cm", cm(TABLE_RADIUS)),
        ("step_deg", format!("{:.0}", POSE_STEP.to_degrees())),
        ("max_moves", MAX_MOVES.to_string()),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_files_on_disk_are_the_embedded_copies() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../prompts");
        assert_eq!(PromptSet::from_dir(&dir).task, PromptSet::embedded().task);
        assert_eq!(PromptSet::from_dir(&dir).structured_size, PromptSet::embedded().structured_size);
    }

    #[test]
    fn the_system_prompt_has_no_unfilled_placeholders() {
        let s = PromptSet::embedded().system();
        assert!(!s.contains('{'), "{s}");
        assert!(s.contains("30 degrees") && s.contains("72 cm"), "{s}");
    }

    #[test]
    fn a_missing_file_falls_back_to_the_embedded_copy() {
        let dir = std::env::temp_dir().join(format!("roep-prompts-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("task.txt"), "custom task {table_height_cm}").unwrap();
        let p = PromptSet::from_dir(&dir);
        assert_eq!(p.task, "custom task {table_height_cm}");
        assert_eq!(p.actions, PromptSet::embedded().actions);
        assert!(p.system().starts_with("custom task 72"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
