//! End to end over DDS on loopback, two processes: `roep ros2 sim` and `roep ros2 agent`.
//! The question goes in on the question topic; the simulated robot drives (locomotion
//! controller on real scans) and the answer topic carries the right answer for a scene
//! whose queried object is hidden until the robot moves.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use roep_ros2::{AskClient, Ros2Config};

/// Kills the child when the test ends, however it ends.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn roep(args: &[&str]) -> Proc {
    Proc(
        Command::new(env!("CARGO_BIN_EXE_roep"))
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env_remove("ROS_DOMAIN_ID")
            // RustDDS logs routine discovery and shutdown events at warn level.
            .env("RUST_LOG", "warn,rustdds=off")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("roep starts"),
    )
}

#[test]
fn two_processes_answer_a_question_that_needs_a_move() {
    let t0 = Instant::now();
    let limit = Duration::from_secs(60);
    let domain = "93";
    // No start jitter: from the nominal pose the laptop is right of the image centre, `ideal`
    // turns right, and the eraser behind the laptop comes into view after one move.
    let _sim = roep(&[
        "ros2",
        "sim",
        "--domain-id",
        domain,
        "--scenario",
        "scenarios/table_a1_2.toml",
        "--no-jitter",
        "--seed",
        "1",
        "--duration",
        "90",
    ]);
    let mut agent = roep(&["ros2", "agent", "--domain-id", domain, "--policy", "ideal", "--questions", "1"]);

    let mut cfg = Ros2Config::default();
    cfg.network.domain_id = 93;
    let mut client = AskClient::new(&cfg).expect("client node");
    let truth = client.ground_truth(Duration::from_secs(20)).expect("the sim publishes its ground truth");
    assert_eq!(truth["answer"], "yes", "{truth}");
    let question = truth["question"].as_str().expect("the scenario's question").to_string();
    assert_eq!(question, "Is there an eraser on the table?");
    let reply = client.ask(&question, limit.saturating_sub(t0.elapsed())).expect("an answer within the time limit");
    assert_eq!(reply.error, None, "{reply:?}");
    assert_eq!(reply.answer.as_deref(), Some("yes"), "{reply:?}");
    let moves: Vec<&String> = reply.statuses.iter().filter(|s| s.contains("\"state\":\"moving\"")).collect();
    assert!(!moves.is_empty(), "the robot had to move: {:?}", reply.statuses);
    assert!(reply.reasoning.iter().any(|r| r.contains("rotate")), "{:?}", reply.reasoning);

    // The agent exits by itself after its one question, successfully.
    let status = loop {
        if let Some(s) = agent.0.try_wait().expect("wait on the agent") {
            break s;
        }
        assert!(t0.elapsed() < limit, "the agent did not exit after its question");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "agent exit status {status}");
    let mut out = String::new();
    use std::io::Read;
    agent.0.stdout.take().expect("piped").read_to_string(&mut out).expect("agent output");
    assert!(out.contains("Is there an eraser on the table?\tyes\t"), "{out}");
}
