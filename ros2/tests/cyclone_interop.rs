//! Interop with an independent DDS implementation: Eclipse Cyclone DDS (the `cyclonedds`
//! wheel in the repository's .venv, installed by scripts/setup.sh) publishes a question and a
//! Twist and receives LaserScans and the answer, with ROS 2 type names on `rt/` topics.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::*;
use roep_msgs::{type_names, Header, LaserScan, Time, Twist, Vector3};
use roep_ros2::{QosSpec, Ros2Node, SimOptions};

/// The scan the Python side checks field by field.
fn known_scan() -> LaserScan {
    LaserScan {
        header: Header { stamp: Time { sec: 12, nanosec: 345_000_000 }, frame_id: "interop_laser".into() },
        angle_min: -1.5,
        angle_max: 1.5,
        angle_increment: 1.0,
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.05,
        range_max: 8.0,
        ranges: vec![0.5, 1.25, f32::INFINITY, 7.75],
        intensities: vec![10.0, 20.0, 30.0, 40.0],
    }
}

#[test]
fn cyclone_dds_asks_a_question_echoes_a_twist_and_reads_scans() {
    let root = repo_root();
    let python = root.join(".venv/bin/python");
    if !python.exists() {
        eprintln!("SKIPPED: {} is missing; run scripts/setup.sh to create it with cyclonedds", python.display());
        return;
    }
    let t0 = Instant::now();
    let domain = 71;
    let cfg = config(domain);
    // Scenario 1: the pencil is in plain view from the start pose.
    let (scene, scenario) = scenario("table_a1_1.toml");
    let expect = if scenario.truth { "yes" } else { "no" };
    let sim = spawn_sim(cfg.clone(), scene, SimOptions { seed: 5, ..SimOptions::default() });
    let agent = spawn_agent(cfg.clone(), 1);

    // Echo node: Twist in, the same Twist out; and the known scan at 10 Hz.
    let stop = Arc::new(AtomicBool::new(false));
    let received: Arc<Mutex<Vec<Twist>>> = Arc::default();
    let echo = {
        let (stop, received, net) = (stop.clone(), received.clone(), cfg.network.clone());
        std::thread::spawn(move || {
            let mut node = Ros2Node::new("interop_echo", &net).expect("echo node");
            let rel = QosSpec::DEFAULT;
            let twist_in = node.subscription::<Twist>("/interop/twist_in", type_names::TWIST, &rel).unwrap();
            let twist_out = node.publisher::<Twist>("/interop/twist_out", type_names::TWIST, &rel).unwrap();
            let scan = node.publisher::<LaserScan>("/interop/scan", type_names::LASER_SCAN, &QosSpec::SENSOR).unwrap();
            let mut last_scan = Instant::now() - Duration::from_secs(1);
            while !stop.load(Ordering::Relaxed) {
                node.wait(Duration::from_millis(20));
                for t in twist_in.drain() {
                    received.lock().unwrap().push(t);
                    twist_out.publish(t).unwrap();
                }
                if last_scan.elapsed() > Duration::from_millis(100) {
                    scan.publish(known_scan()).unwrap();
                    last_scan = Instant::now();
                }
            }
        })
    };

    let mut child = Command::new(&python)
        .arg(root.join("ros2/tests/cyclone_interop.py"))
        .args(["--domain", &domain.to_string(), "--question", &scenario.question, "--expect-answer", expect, "--timeout", "40"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("python starts");
    let stdout = child.stdout.take().expect("piped");
    let lines = std::thread::spawn(move || BufReader::new(stdout).lines().map_while(Result::ok).collect::<Vec<_>>());
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait on python") {
            break Some(s);
        }
        if t0.elapsed() > TEST_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let lines = lines.join().unwrap_or_default();
    stop.store(true, Ordering::Relaxed);
    echo.join().expect("echo thread");
    let outcomes = agent.join_within(Duration::from_secs(5));
    let stats = sim.finish();
    for l in &lines {
        println!("{l}");
    }
    let status = status.expect("the Cyclone DDS side finished within the test's time limit");

    let checks: Vec<serde_json::Value> = lines.iter().filter_map(|l| serde_json::from_str(l).ok()).collect();
    for name in ["scan_exact", "scan_sim", "twist_echo", "answer"] {
        let c = checks.iter().find(|c| c["check"] == name).unwrap_or_else(|| panic!("no result for {name}: {lines:?}"));
        assert_eq!(c["ok"], true, "{name} failed: {c}");
    }
    assert!(status.success(), "python exited with {status}");
    // The Rust side read the Cyclone-encoded Twist field by field too.
    let want = Twist { linear: Vector3 { x: 0.125, y: -0.0625, z: 1e-3 }, angular: Vector3 { x: -0.5, y: 0.25, z: 0.75 } };
    let got = received.lock().unwrap().clone();
    assert!(!got.is_empty() && got.iter().all(|t| *t == want), "{got:?}");
    let outcomes = outcomes.expect("the agent ended after its one question");
    assert_eq!(outcomes.len(), 1);
    assert_eq!(outcomes[0].0, scenario.question);
    assert_eq!(outcomes[0].1.as_ref().map(|r| r.0), Ok(roep_agent::Answer::Exists(scenario.truth)));
    assert!(stats.scans > 0);
}
