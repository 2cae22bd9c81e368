//! The strict action parser: one of the three actions out of a reply, or an error.
//!
//! Case, punctuation, `=>`, `Action:` prefixes and prose around the action are tolerated.
//! When a reply names more than one action, only the actions written right after the word
//! "action" count (the examples end with "Action: ..."), and those must agree.

use roep_sim::world::Direction;

use crate::policy::{Answer, Ask, Decision};

/// Number words a count may be written as, by value.
const NUMBERS: [&str; 11] = ["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten"];

/// Why no decision could be read from a reply.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    /// The reply names none of the three actions.
    #[error("no action named")]
    NoAction,
    /// It names different actions, and those written after "action" do not agree either.
    #[error("more than one action named")]
    Ambiguous,
    /// `stop_and_predict` with no yes or no after it.
    #[error("stop_and_predict without a yes or no answer")]
    MissingAnswer,
    /// `stop_and_predict` with no number after it, to a counting question.
    #[error("stop_and_predict without a number for the count")]
    MissingCount,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Act {
    Left,
    Right,
    Stop,
}

/// The decision a reply to a yes-or-no question names.
pub fn parse_action(reply: &str) -> Result<Decision, ParseError> {
    parse_reply(reply, Ask::Exists)
}

/// The decision a reply to a question of kind `ask` names: after `stop_and_predict`, the first
/// yes or no, or for a count the first number (digits, or a word from zero to ten; "none" is 0).
pub fn parse_reply(reply: &str, ask: Ask) -> Result<Decision, ParseError> {
    let lower = reply.to_lowercase();
    // Words of letters and digits; `rotate_left`, `Rotate-Left` and `rotate left` all become
    // the two words "rotate left".
    let words: Vec<&str> = lower.split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).collect();
    let mut found: Vec<(usize, usize, Act)> = Vec::new(); // (start, end, act)
    for i in 0..words.len() {
        let rest = &words[i..];
        let hit = match rest {
            ["rotate", "left", ..] => Some((2, Act::Left)),
            ["rotate", "right", ..] => Some((2, Act::Right)),
            ["stop", "and", "predict", ..] => Some((3, Act::Stop)),
            _ => None,
        };
        if let Some((len, act)) = hit {
            found.push((i, i + len, act));
        }
    }
    let (_, end, act) = pick(&words, &found)?;
    match act {
        Act::Left => Ok(Decision::Rotate(Direction::Left)),
        Act::Right => Ok(Decision::Rotate(Direction::Right)),
        Act::Stop => words[end..]
            .iter()
            .find_map(|w| match (*w, ask) {
                ("yes", Ask::Exists) => Some(Answer::YES),
                ("no", Ask::Exists) => Some(Answer::NO),
                (_, Ask::Exists) => None,
                ("none" | "no", Ask::Count) => Some(Answer::Count(0)),
                (w, Ask::Count) => {
                    NUMBERS.iter().position(|n| *n == w).map(|n| n as u8).or_else(|| w.parse::<u8>().ok()).map(Answer::Count)
                }
            })
            .map(Decision::Answer)
            .ok_or(match ask {
                Ask::Exists => ParseError::MissingAnswer,
                Ask::Count => ParseError::MissingCount,
            }),
    }
}

fn pick(words: &[&str], found: &[(usize, usize, Act)]) -> Result<(usize, usize, Act), ParseError> {
    let first = *found.first().ok_or(ParseError::NoAction)?;
    if found.iter().all(|f| f.2 == first.2) {
        return Ok(first);
    }
    let marked: Vec<_> = found.iter().filter(|f| f.0 > 0 && matches!(words[f.0 - 1], "action" | "actions")).collect();
    match marked.first() {
        Some(m) if marked.iter().all(|f| f.2 == m.2) => Ok(**m),
        _ => Err(ParseError::Ambiguous),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const LEFT: Decision = Decision::Rotate(Direction::Left);
    const RIGHT: Decision = Decision::Rotate(Direction::Right);

    #[test]
    fn reads_the_thesis_formats() {
        let r = "The robot observes three objects. Therefore, the robot should take the action: stop_and_predict => The answer is: YES!";
        assert_eq!(parse_action(r), Ok(Decision::Answer(Answer::YES)));
        assert_eq!(parse_action("Therefore, the robot should take the action: rotate_right."), Ok(RIGHT));
        assert_eq!(parse_action("Action: stop_and_predict => Answer: no"), Ok(Decision::Answer(Answer::NO)));
        assert_eq!(parse_action("  ACTION:Rotate-Left  "), Ok(LEFT));
        assert_eq!(parse_action("I will rotate left"), Ok(LEFT));
    }

    #[test]
    fn reads_counts_for_counting_questions_only() {
        let count = |r| parse_reply(r, Ask::Count);
        assert_eq!(count("Action: stop_and_predict => Answer: 2"), Ok(Decision::Answer(Answer::Count(2))));
        assert_eq!(count("stop_and_predict. The answer is three."), Ok(Decision::Answer(Answer::Count(3))));
        assert_eq!(count("stop_and_predict => none"), Ok(Decision::Answer(Answer::Count(0))));
        assert_eq!(count("Action: rotate_left"), Ok(LEFT));
        assert_eq!(count("stop_and_predict => yes"), Err(ParseError::MissingCount));
        assert_eq!(count("stop_and_predict => 999"), Err(ParseError::MissingCount));
        // A number in a reply to a yes-or-no question is no answer to it.
        assert_eq!(parse_action("stop_and_predict => 2"), Err(ParseError::MissingAnswer));
    }

    #[test]
    fn prefers_the_marked_action_when_prose_names_others() {
        let r = "I could rotate_left or stop_and_predict, but the laptop may hide it. Action: rotate_right";
        assert_eq!(parse_action(r), Ok(RIGHT));
    }

    #[test]
    fn rejects_what_is_not_one_action() {
        assert_eq!(parse_action(""), Err(ParseError::NoAction));
        assert_eq!(parse_action("rotate"), Err(ParseError::NoAction));
        assert_eq!(parse_action("rotateleft"), Err(ParseError::NoAction));
        assert_eq!(parse_action("rotate_left then rotate_right"), Err(ParseError::Ambiguous));
        assert_eq!(parse_action("Action: rotate_left. Action: stop_and_predict => yes"), Err(ParseError::Ambiguous));
        assert_eq!(parse_action("Action: stop_and_predict"), Err(ParseError::MissingAnswer));
        // "no" must be a word of its own: "nothing" and "know" are not answers.
        assert_eq!(parse_action("stop_and_predict, I know nothing"), Err(ParseError::MissingAnswer));
        // An answer before the action is not the action's answer.
        assert_eq!(parse_action("yes. stop_and_predict"), Err(ParseError::MissingAnswer));
    }

    fn action_text() -> impl Strategy<Value = (String, Decision)> {
        prop_oneof![
            Just(("rotate_left".to_string(), LEFT)),
            Just(("Rotate Right".to_string(), RIGHT)),
            Just(("stop_and_predict => The answer is: Yes".to_string(), Decision::Answer(Answer::YES))),
            Just(("STOP-AND-PREDICT. answer = no.".to_string(), Decision::Answer(Answer::NO))),
        ]
    }

    proptest! {
        #[test]
        fn arbitrary_text_gives_an_action_only_when_it_names_one(s in "\\PC{0,200}") {
            let lower = s.to_lowercase();
            match parse_action(&s) {
                Ok(Decision::Rotate(_)) => prop_assert!(lower.contains("rotate")),
                Ok(Decision::Answer(_)) => prop_assert!(lower.contains("stop") && lower.contains("predict")),
                Err(_) => {}
            }
        }

        #[test]
        fn an_action_in_prose_without_action_words_is_found(
            pre in "[a-z ,.]{0,60}", post in "[a-z ,.!]{0,40}", (act, want) in action_text()
        ) {
            // Prose of lowercase letters may spell an action word by chance; skip those cases.
            let noisy = |t: &str| ["rotate", "stop", "predict", "yes", "no"].iter().any(|w| t.split(|c: char| !c.is_alphanumeric()).any(|x| x == *w));
            prop_assume!(!noisy(&pre) && !noisy(&post));
            let text = format!("{pre} Action: {act} {post}");
            prop_assert_eq!(parse_action(&text), Ok(want));
        }
    }
}
