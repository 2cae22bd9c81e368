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
    let (sim_file, agent_file) = (super::support::tmp("ros2", "sim.mcap"), super::support::tmp("ros2", "agent.mcap"));
    // No start jitter: from the nominal pose the laptop is right of the image centre, `ideal`
    // turns right, and the eraser behind the laptop comes into view after one move.
    let mut sim = roep(&[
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
        "--record",
        sim_file.to_str().unwrap(),
    ]);
    let mut agent =
        roep(&["ros2", "agent", "--domain-id", domain, "--policy", "ideal", "--questions", "1", "--record", agent_file.to_str().unwrap()]);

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

    // Both nodes' recordings, read by the independent Python readers: the sim's on Ctrl-C.
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(sim.0.id() as i32, libc::SIGINT) };
    let status = loop {
        if let Some(s) = sim.0.try_wait().expect("wait on the sim") {
            break s;
        }
        assert!(t0.elapsed() < limit + Duration::from_secs(10), "the sim did not stop on SIGINT");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "sim exit status {status}");
    let Some(py) = super::support::python() else { return };
    let a = super::support::read_mcap(&py, &agent_file, serde_json::json!({}));
    assert_eq!(a["answers"], serde_json::json!(["yes"]), "{a}");
    assert!(a["decisions"].as_array().unwrap().len() >= 2, "{a}");
    let s = super::support::read_mcap(&py, &sim_file, serde_json::json!({ "scene_objects": 4 }));
    assert_eq!(s["counts"]["/scene"], 1, "the table drawn once: {s}");
    for topic in ["/odom", "/tf", "/scan", "/camera/image", "/camera/detections", "/cmd_vel"] {
        assert!(s["counts"][topic].as_u64().unwrap_or(0) > 0, "{topic}: {s}");
    }
    let replayed = super::support::ok(&super::support::roep(&["replay", agent_file.to_str().unwrap()]));
    assert!(replayed.contains("1 the same"), "{replayed}");
}

fn sim_args(domain: &str) -> Vec<String> {
    ["ros2", "sim", "--domain-id", domain, "--scenario", "scenarios/table_a1_2.toml", "--no-jitter", "--seed", "1", "--duration", "90"]
        .map(String::from)
        .to_vec()
}

/// A node that listens to what the agent says and commands: its statuses and `/cmd_vel`.
struct Listener {
    node: roep_ros2::Ros2Node,
    status: roep_ros2::Topic<ros2_client::Subscription<roep_msgs::StringMsg>>,
    cmd_vel: roep_ros2::Topic<ros2_client::Subscription<roep_msgs::Twist>>,
}

impl Listener {
    fn new(cfg: &Ros2Config) -> Listener {
        let mut node = roep_ros2::Ros2Node::new("fault_listener", &cfg.network).expect("listener node");
        let status = node.subscription(&cfg.topics.status, roep_msgs::type_names::STRING, &cfg.qos.text).expect("status");
        let cmd_vel = node.subscription(&cfg.topics.cmd_vel, roep_msgs::type_names::TWIST, &cfg.qos.command).expect("cmd_vel");
        Listener { node, status, cmd_vel }
    }

    /// Waits for a status containing `needle`; every `/cmd_vel` heard on the way lands in `cmds`.
    fn wait_status(&mut self, needle: &str, limit: Duration, cmds: &mut Vec<roep_msgs::Twist>) -> Option<String> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            self.node.wait(Duration::from_millis(10));
            cmds.extend(self.cmd_vel.drain());
            if let Some(s) = self.status.drain().into_iter().map(|m| m.data).find(|s| s.contains(needle)) {
                return Some(s);
            }
        }
        None
    }
}

fn is_zero(t: &roep_msgs::Twist) -> bool {
    t.linear.x == 0.0 && t.linear.y == 0.0 && t.angular.z == 0.0
}

#[test]
fn a_sim_node_killed_mid_move_stops_the_base_and_the_agent_answers_once_it_is_back() {
    let t0 = Instant::now();
    let limit = Duration::from_secs(90);
    let domain = "95";
    let args = sim_args(domain);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut sim = roep(&args);
    let mut agent = roep(&["ros2", "agent", "--domain-id", domain, "--policy", "ideal", "--questions", "2"]);
    let mut cfg = Ros2Config::default();
    cfg.network.domain_id = 95;
    let mut listener = Listener::new(&cfg);
    let question = "Is there an eraser on the table?";

    // The first question: the sim process dies (SIGKILL, no goodbye) while the base drives.
    let c = cfg.clone();
    let asking = std::thread::spawn(move || {
        let mut client = AskClient::new(&c).expect("client node");
        client.ask(question, Duration::from_secs(60))
    });
    let mut cmds = Vec::new();
    let moving = listener.wait_status("\"state\":\"moving\"", Duration::from_secs(45), &mut cmds);
    assert!(moving.is_some(), "the agent never started to move");
    // Kill it only once the controller commands real motion.
    let t_move = Instant::now();
    while !cmds.iter().any(|c| !is_zero(c)) {
        assert!(t_move.elapsed() < Duration::from_secs(15), "the agent never drove the base: {} zero commands heard", cmds.len());
        let _ = listener.wait_status("never", Duration::from_millis(50), &mut cmds);
    }
    sim.0.kill().expect("kill the sim");
    let _ = sim.0.wait();
    let reply = asking.join().expect("asking thread").expect("a reply, not a timeout");
    assert_eq!(reply.answer, None, "no answer without a robot: {reply:?}");
    let error = reply.error.clone().expect("the failure is reported");
    assert!(error.contains("scan") || error.contains("odometry"), "names the silent sensor: {error}");
    // The last word to the base was zero.
    let _ = listener.wait_status("never", Duration::from_millis(300), &mut cmds);
    let last = cmds.last().expect("commands heard");
    assert!(is_zero(last), "the agent's last command stops the base: {last:?}");

    // The node comes back: the agent answers the next question from its new start pose.
    let _sim = roep(&args);
    let mut client = AskClient::new(&cfg).expect("client node");
    let truth = client.ground_truth(Duration::from_secs(20)).expect("the restarted sim publishes its ground truth");
    assert_eq!(truth["answer"], "yes", "{truth}");
    let reply = client.ask(question, limit.saturating_sub(t0.elapsed())).expect("an answer after the restart");
    assert_eq!(reply.error, None, "{reply:?}");
    assert_eq!(reply.answer.as_deref(), Some("yes"), "{reply:?}");

    let status = loop {
        if let Some(s) = agent.0.try_wait().expect("wait on the agent") {
            break s;
        }
        assert!(t0.elapsed() < limit, "the agent did not exit after its two questions");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut out = String::new();
    use std::io::Read;
    agent.0.stdout.take().expect("piped").read_to_string(&mut out).expect("agent output");
    assert!(out.contains("Is there an eraser on the table?\tyes\t"), "the second question was answered: {out}");
    // One of its two questions failed, and the exit status says so.
    assert!(!status.success(), "agent exit status {status}: {out}");
}
