//! Staleness and emergency-stop behaviour over DDS on loopback, each test on its own domain.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::*;
use roep_agent::robot::{Robot, RobotError};
use roep_msgs::{type_names, BoolMsg, LaserScan, Odometry, StringMsg, Twist};
use roep_ros2::{QosSpec, Ros2Config, Ros2Node, Ros2Robot, SimOptions, SimScene};
use roep_sim::world::Direction;

fn still() -> SimOptions {
    SimOptions { seed: 2, jitter: false, ..SimOptions::default() }
}

fn empty_scene() -> SimScene {
    SimScene { scene: Default::default(), source: "empty".into(), question: None, answer: None }
}

fn speed(o: &Odometry) -> f64 {
    o.twist.twist.linear.x.hypot(o.twist.twist.linear.y)
}

/// A test-side node: publishes commands and e-stops, records odometry with arrival times.
struct Probe {
    node: Ros2Node,
    cmd: roep_ros2::Topic<ros2_client::Publisher<Twist>>,
    estop: roep_ros2::Topic<ros2_client::Publisher<BoolMsg>>,
    odom: roep_ros2::Topic<ros2_client::Subscription<Odometry>>,
    t0: Instant,
    seen: Vec<(f64, Odometry)>,
}

impl Probe {
    fn new(cfg: &Ros2Config) -> Self {
        let mut node = Ros2Node::new("probe", &cfg.network).unwrap();
        let cmd = node.publisher(&cfg.topics.cmd_vel, type_names::TWIST, &cfg.qos.command).unwrap();
        let estop = node.publisher(&cfg.topics.estop, type_names::BOOL, &cfg.qos.latched).unwrap();
        let odom = node.subscription(&cfg.topics.odom, type_names::ODOMETRY, &cfg.qos.sensor).unwrap();
        Probe { node, cmd, estop, odom, t0: Instant::now(), seen: Vec::new() }
    }
    fn now(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }
    /// Spins for `secs`, publishing `cmd` at 20 Hz when given.
    fn run(&mut self, secs: f64, cmd: Option<Twist>) {
        let end = self.now() + secs;
        let mut next = 0.0;
        while self.now() < end {
            if let (Some(c), true) = (cmd, self.now() >= next) {
                self.cmd.publish(c).unwrap();
                next = self.now() + 0.05;
            }
            self.node.wait(Duration::from_millis(5));
            let t = self.now();
            for o in self.odom.drain() {
                self.seen.push((t, o));
            }
        }
    }
    fn speeds_between(&self, a: f64, b: f64) -> Vec<f64> {
        self.seen.iter().filter(|(t, _)| *t >= a && *t < b).map(|(_, o)| speed(o)).collect()
    }
}

#[test]
fn the_sim_clamps_commands_and_stops_the_base_when_cmd_vel_goes_stale() {
    let cfg = config(81);
    let sim = spawn_sim(cfg.clone(), empty_scene(), still());
    let mut p = Probe::new(&cfg);
    p.run(1.0, None); // discovery
                      // Far beyond the limits: 2 m/s and 3 rad/s.
    p.run(2.0, Some(Twist::planar(2.0, 0.0, 3.0)));
    let t_last = p.now();
    p.run(2.0, None);
    let stats = sim.finish();

    let moving = p.speeds_between(t_last - 0.5, t_last);
    assert!(!moving.is_empty() && moving.iter().all(|v| *v > 0.25), "cruising before the commands stop: {moving:?}");
    let peak = p.seen.iter().map(|(_, o)| speed(o)).fold(0.0, f64::max);
    // Encoder noise (0.5%) on top of the 0.35 m/s limit.
    assert!(peak < 0.35 * 1.05, "peak {peak} m/s above the limit");
    let wz_peak = p.seen.iter().map(|(_, o)| o.twist.twist.angular.z.abs()).fold(0.0, f64::max);
    assert!(wz_peak < 1.0 * 1.05 + 0.02, "peak yaw rate {wz_peak}");
    // 0.5 s of staleness, then at most 0.7 s of braking at 0.5 m/s^2; 0.3 s of slack for delivery.
    let rest = p.speeds_between(t_last + 1.5, t_last + 2.0);
    assert!(!rest.is_empty() && rest.iter().all(|v| *v < 1e-3), "at rest after the timeout: {rest:?}");
    // It did not stop before the timeout: still moving 0.3 s after the last command.
    let coasting = p.speeds_between(t_last + 0.05, t_last + 0.3);
    assert!(coasting.iter().any(|v| *v > 0.2), "kept the last command until the timeout: {coasting:?}");
    assert!(stats.clamped > 0, "{stats:?}");
    assert_eq!(stats.stale_stops, 1, "{stats:?}");
}

#[test]
fn the_sim_estop_halts_at_once_and_holds_until_released() {
    let cfg = config(82);
    let sim = spawn_sim(cfg.clone(), empty_scene(), still());
    let mut p = Probe::new(&cfg);
    p.run(1.0, None);
    let fwd = Twist::planar(0.3, 0.0, 0.0);
    p.run(1.5, Some(fwd));
    let t_stop = p.now();
    p.estop.publish(BoolMsg { data: true }).unwrap();
    // Commands keep coming while engaged: they must be ignored.
    p.run(1.0, Some(fwd));
    let t_release = p.now();
    p.estop.publish(BoolMsg { data: false }).unwrap();
    p.run(1.5, Some(fwd));
    let stats = sim.finish();

    let before = p.speeds_between(t_stop - 0.3, t_stop);
    assert!(before.iter().all(|v| *v > 0.25), "{before:?}");
    // Braking at the acceleration limit would still be at 0.2 m/s after 0.2 s: the e-stop is faster.
    let halted = p.speeds_between(t_stop + 0.2, t_release);
    assert!(!halted.is_empty() && halted.iter().all(|v| *v < 1e-3), "halted within 0.2 s and held: {halted:?}");
    let resumed = p.speeds_between(t_release + 1.0, t_release + 1.5);
    assert!(resumed.iter().any(|v| *v > 0.25), "moves again after release: {resumed:?}");
    assert_eq!(stats.estop_trips, 1);
}

/// A recorder of everything the agent publishes on /cmd_vel, with arrival times.
type Log = Arc<Mutex<Vec<(Instant, Twist)>>>;

fn record_cmd_vel(cfg: &Ros2Config, stop: Arc<AtomicBool>) -> (Log, std::thread::JoinHandle<()>) {
    let log: Arc<Mutex<Vec<(Instant, Twist)>>> = Arc::default();
    let (l, cfg) = (log.clone(), cfg.clone());
    let h = std::thread::spawn(move || {
        let mut node = Ros2Node::new("cmd_recorder", &cfg.network).unwrap();
        let sub = node.subscription::<Twist>(&cfg.topics.cmd_vel, type_names::TWIST, &cfg.qos.command).unwrap();
        while !stop.load(Ordering::Relaxed) {
            node.wait(Duration::from_millis(10));
            let now = Instant::now();
            l.lock().unwrap().extend(sub.drain().into_iter().map(|t| (now, t)));
        }
    });
    (log, h)
}

#[test]
fn the_agent_commands_zero_and_fails_the_move_when_scans_go_stale() {
    // The sim publishes its scans on /sim_scan; a relay forwards them to the agent's /scan
    // and goes quiet 1.5 s into the move.
    let agent_cfg = config(83);
    let mut sim_cfg = agent_cfg.clone();
    sim_cfg.topics.scan = "/sim_scan".into();
    let sim = spawn_sim(sim_cfg.clone(), empty_scene(), still());
    let stop = Arc::new(AtomicBool::new(false));
    let (cmds, rec) = record_cmd_vel(&agent_cfg, stop.clone());
    let cut = Arc::new(Mutex::new(None::<Instant>));
    let relay = {
        let (stop, cut, sim_cfg, agent_cfg) = (stop.clone(), cut.clone(), sim_cfg.clone(), agent_cfg.clone());
        std::thread::spawn(move || {
            let mut node = Ros2Node::new("scan_relay", &sim_cfg.network).unwrap();
            let inp = node.subscription::<LaserScan>(&sim_cfg.topics.scan, type_names::LASER_SCAN, &QosSpec::SENSOR).unwrap();
            let out = node.publisher::<LaserScan>(&agent_cfg.topics.scan, type_names::LASER_SCAN, &QosSpec::SENSOR).unwrap();
            while !stop.load(Ordering::Relaxed) {
                node.wait(Duration::from_millis(10));
                let open = cut.lock().unwrap().is_none_or(|t| Instant::now() < t);
                for s in inp.drain() {
                    if open {
                        out.publish(s).unwrap();
                    }
                }
            }
        })
    };
    let mut robot = Ros2Robot::new(agent_cfg.clone()).unwrap();
    let t0 = Instant::now();
    while robot.last_odometry().is_none() && t0.elapsed() < Duration::from_secs(10) {
        robot.spin(Duration::from_millis(20));
    }
    robot.spin(Duration::from_millis(500));
    let cut_at = Instant::now() + Duration::from_millis(1500);
    *cut.lock().unwrap() = Some(cut_at);
    let result = robot.execute(Direction::Left);
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::Relaxed);
    relay.join().unwrap();
    rec.join().unwrap();
    let stats = sim.finish();

    match &result {
        Err(RobotError::MoveFailed { reason, .. }) => assert!(reason.contains("scan"), "{reason}"),
        other => panic!("expected the move to fail on stale scans, got {other:?}"),
    }
    let cmds = cmds.lock().unwrap();
    let moving_before = cmds.iter().any(|(t, c)| *t < cut_at && c.linear.x.hypot(c.linear.y) > 0.05);
    assert!(moving_before, "the agent was driving before the scans stopped");
    // The scan timeout is 0.3 s; 0.2 s more for the last commands in flight.
    let late: Vec<_> = cmds.iter().filter(|(t, _)| *t > cut_at + Duration::from_millis(500)).collect();
    assert!(!late.is_empty(), "the agent keeps commanding zero while it settles");
    assert!(late.iter().all(|(_, c)| c.is_zero()), "non-zero commands after the scans went stale");
    assert_eq!(stats.stale_stops, 0, "the agent stopped the base itself, not the sim's cmd_vel timeout");
}

#[test]
fn an_estop_aborts_a_move_and_the_agent_refuses_to_move_while_engaged() {
    let cfg = config(84);
    let (scene, scenario) = scenario("table_a1_2.toml");
    let sim = spawn_sim(cfg.clone(), scene, still());
    let stop = Arc::new(AtomicBool::new(false));
    let (cmds, rec) = record_cmd_vel(&cfg, stop.clone());
    let mut p = Probe::new(&cfg);
    let mut robot = Ros2Robot::new(cfg.clone()).unwrap();
    let t0 = Instant::now();
    while robot.last_odometry().is_none() && t0.elapsed() < Duration::from_secs(10) {
        robot.spin(Duration::from_millis(20));
    }
    robot.spin(Duration::from_millis(500));
    // Engage the e-stop 1.5 s into the move, from another thread.
    let estop_at = Instant::now() + Duration::from_millis(1500);
    let engage = std::thread::spawn(move || {
        std::thread::sleep(estop_at.saturating_duration_since(Instant::now()));
        p.estop.publish(BoolMsg { data: true }).unwrap();
        p.run(0.5, None);
        p
    });
    let result = robot.execute(Direction::Right);
    let _p = engage.join().unwrap();
    match &result {
        Err(RobotError::MoveFailed { reason, .. }) => assert!(reason.contains("emergency stop"), "{reason}"),
        other => panic!("expected an e-stop failure, got {other:?}"),
    }
    assert!(robot.estopped());
    // A second move is refused while engaged, without a non-zero command.
    let n_before = cmds.lock().unwrap().len();
    assert!(robot.execute(Direction::Left).is_err());
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    rec.join().unwrap();
    drop(robot);
    let stats = sim.finish();
    let cmds = cmds.lock().unwrap();
    assert!(cmds.iter().any(|(t, c)| *t < estop_at && !c.is_zero()), "it was moving before the e-stop");
    let after: Vec<_> = cmds.iter().filter(|(t, _)| *t > estop_at + Duration::from_millis(100)).collect();
    assert!(after.iter().all(|(_, c)| c.is_zero()), "only zero after the e-stop");
    assert!(cmds[n_before..].iter().all(|(_, c)| c.is_zero()));
    assert_eq!(stats.estop_trips, 1);

    // The agent loop: a question asked while the e-stop is engaged is refused, not driven.
    let cfg = config(85);
    let (scene, _) = common::scenario("table_a1_2.toml");
    let sim = spawn_sim(cfg.clone(), scene, still());
    let mut p = Probe::new(&cfg);
    p.estop.publish(BoolMsg { data: true }).unwrap();
    let agent = spawn_agent(cfg.clone(), 1);
    let mut node = Ros2Node::new("asker", &cfg.network).unwrap();
    let q = node.publisher::<StringMsg>(&cfg.topics.question, type_names::STRING, &cfg.qos.text).unwrap();
    let status = node.subscription::<StringMsg>(&cfg.topics.status, type_names::STRING, &cfg.qos.text).unwrap();
    p.run(1.5, None);
    q.publish(StringMsg { data: scenario.question.clone() }).unwrap();
    // Read statuses as they come: a subscriber's unread samples may go with a departed writer.
    let mut statuses: Vec<String> = Vec::new();
    let t0 = Instant::now();
    while !agent.is_finished() && t0.elapsed() < TEST_LIMIT {
        node.wait(Duration::from_millis(20));
        statuses.extend(status.drain().into_iter().map(|s| s.data));
    }
    let outcomes = agent.join_within(Duration::from_secs(5)).expect("the agent handled the question");
    sim.finish();
    assert_eq!(outcomes.len(), 1);
    let err = outcomes[0].1.clone().expect_err("no answer while e-stopped");
    assert!(err.contains("emergency stop"), "{err}");
    assert!(statuses.iter().any(|s| s.contains("\"state\":\"estop\"")), "{statuses:?}");
    assert!(!statuses.iter().any(|s| s.contains("\"state\":\"moving\"")), "{statuses:?}");
}
