//! Latency of the bridge's topics over DDS on loopback, against an in-process channel.
//!
//! `cargo bench -p roep-ros2 --bench latency`. Two ROS 2 nodes (two DDS participants) in one
//! process, so one monotonic clock times both ends: the publisher records when it sent
//! message `seq`, the subscriber when it took it. The sequence number rides in the header
//! stamp (scan, image) or in `angular.x`, which a planar base ignores (cmd_vel). The baseline
//! sends the same messages at the same rate through `std::sync::mpsc` between two threads:
//! what is left of the DDS number after the ratio is serialisation, UDP and discovery
//! machinery. Set ROEP_BENCH_SCALE (default 1) to run longer.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use roep_msgs::{type_names, Header, Image, LaserScan, Time, Twist};
use roep_ros2::{NetworkConfig, QosSpec, Ros2Node};
use serde::de::DeserializeOwned;
use serde::Serialize;

trait Stamped: Clone + Send + Serialize + DeserializeOwned + 'static {
    const TYPE: &'static str;
    fn with_seq(&self, seq: u32) -> Self;
    fn seq(&self) -> u32;
    fn bytes(&self) -> usize;
}

impl Stamped for LaserScan {
    const TYPE: &'static str = type_names::LASER_SCAN;
    fn with_seq(&self, seq: u32) -> Self {
        let mut m = self.clone();
        m.header.stamp = Time { sec: seq as i32, nanosec: 0 };
        m
    }
    fn seq(&self) -> u32 {
        self.header.stamp.sec as u32
    }
    fn bytes(&self) -> usize {
        4 * (self.ranges.len() + self.intensities.len()) + 64
    }
}

impl Stamped for Image {
    const TYPE: &'static str = type_names::IMAGE;
    fn with_seq(&self, seq: u32) -> Self {
        let mut m = self.clone();
        m.header.stamp = Time { sec: seq as i32, nanosec: 0 };
        m
    }
    fn seq(&self) -> u32 {
        self.header.stamp.sec as u32
    }
    fn bytes(&self) -> usize {
        self.data.len() + 64
    }
}

impl Stamped for Twist {
    const TYPE: &'static str = type_names::TWIST;
    fn with_seq(&self, seq: u32) -> Self {
        let mut m = *self;
        m.angular.x = seq as f64;
        m
    }
    fn seq(&self) -> u32 {
        self.angular.x as u32
    }
    fn bytes(&self) -> usize {
        48
    }
}

struct Run {
    sent: usize,
    latencies_ms: Vec<f64>,
    seconds: f64,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Publishes `n` messages at `hz` from one node and times their arrival at another.
fn over_dds<M: Stamped>(domain: u16, topic: &str, qos: QosSpec, msg: &M, hz: f64, n: usize) -> Run {
    let net = NetworkConfig { domain_id: domain, ..NetworkConfig::default() };
    let sent_at: Arc<Mutex<Vec<Option<Instant>>>> = Arc::new(Mutex::new(vec![None; n]));
    let done = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicBool::new(false));
    let rx = {
        let (sent_at, done, ready, net, topic) = (sent_at.clone(), done.clone(), ready.clone(), net.clone(), topic.to_string());
        std::thread::spawn(move || {
            let mut node = Ros2Node::new("bench_sub", &net).expect("subscriber node");
            let sub = node.subscription::<M>(&topic, M::TYPE, &qos).expect("subscription");
            let mut lat = Vec::new();
            let mut warm = false;
            while !done.load(Ordering::Relaxed) {
                node.wait(Duration::from_millis(50));
                let now = Instant::now();
                for m in sub.drain() {
                    if m.seq() == u32::MAX {
                        warm = true;
                        continue;
                    }
                    if let Some(Some(t)) = sent_at.lock().unwrap().get(m.seq() as usize) {
                        lat.push((now - *t).as_secs_f64() * 1e3);
                    }
                }
                if warm {
                    ready.store(true, Ordering::Relaxed);
                }
            }
            lat
        })
    };
    let mut node = Ros2Node::new("bench_pub", &net).expect("publisher node");
    let publ = node.publisher::<M>(topic, M::TYPE, &qos).expect("publisher");
    // Warm-up until the subscriber has matched and heard a message.
    let t0 = Instant::now();
    while !ready.load(Ordering::Relaxed) && t0.elapsed() < Duration::from_secs(20) {
        let _ = publ.publish(msg.with_seq(u32::MAX));
        std::thread::sleep(Duration::from_millis(100));
    }
    let period = Duration::from_secs_f64(1.0 / hz);
    let start = Instant::now();
    for seq in 0..n {
        let due = start + period * seq as u32;
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        let m = msg.with_seq(seq as u32);
        sent_at.lock().unwrap()[seq] = Some(Instant::now());
        let _ = publ.publish(m);
    }
    let seconds = start.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(300));
    done.store(true, Ordering::Relaxed);
    let latencies_ms = rx.join().expect("subscriber thread");
    Run { sent: n, latencies_ms, seconds }
}

/// The same messages at the same rate through an in-process channel.
fn over_channel<M: Stamped>(msg: &M, hz: f64, n: usize) -> Run {
    let (tx, rx) = mpsc::channel::<(Instant, M)>();
    let h = std::thread::spawn(move || {
        let mut lat = Vec::new();
        while let Ok((t, m)) = rx.recv() {
            std::hint::black_box(&m);
            lat.push(t.elapsed().as_secs_f64() * 1e3);
        }
        lat
    });
    let period = Duration::from_secs_f64(1.0 / hz);
    let start = Instant::now();
    for seq in 0..n {
        let due = start + period * seq as u32;
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        let m = msg.with_seq(seq as u32);
        let _ = tx.send((Instant::now(), m));
    }
    let seconds = start.elapsed().as_secs_f64();
    drop(tx);
    Run { sent: n, latencies_ms: h.join().expect("channel thread"), seconds }
}

fn main() {
    let scale: f64 = std::env::var("ROEP_BENCH_SCALE").ok().and_then(|s| s.parse::<f64>().ok()).unwrap_or(1.0).max(0.1);
    let scan = LaserScan {
        header: Header { stamp: Time::default(), frame_id: "laser".into() },
        angle_min: -2.356,
        angle_max: 2.356,
        angle_increment: 0.00873,
        range_min: 0.05,
        range_max: 8.0,
        scan_time: 0.1,
        ranges: vec![1.5; 541],
        intensities: Vec::new(),
        ..Default::default()
    };
    let twist = Twist::planar(0.2, -0.1, 0.3);
    let image = Image {
        header: Header { stamp: Time::default(), frame_id: "camera_front".into() },
        height: 256,
        width: 256,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 768,
        data: (0..256 * 256 * 3).map(|i| (i % 251) as u8).collect(),
    };
    let n = |hz: f64, secs: f64| ((hz * secs * scale).round() as usize).max(20);
    println!("roep-ros2 latency: two DDS participants on loopback (RustDDS via ros2-client) vs std::sync::mpsc");
    println!();
    println!("| topic | QoS | rate Hz | payload B | sent | recv | p50 ms (median) | p99 ms | max ms | channel p50 ms | channel p99 ms | DDS/channel p50 | DDS/channel p99 | MB/s |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut domain = 150;
    let row = |name: &str, qos_name: &str, bytes: usize, hz: f64, dds: Run, ch: Run| {
        let mut d = dds.latencies_ms.clone();
        d.sort_by(f64::total_cmp);
        let mut c = ch.latencies_ms.clone();
        c.sort_by(f64::total_cmp);
        let (p50, p99) = (percentile(&d, 50.0), percentile(&d, 99.0));
        let (c50, c99) = (percentile(&c, 50.0), percentile(&c, 99.0));
        let mbps = d.len() as f64 * bytes as f64 / dds.seconds / 1e6;
        println!(
            "| {name} | {qos_name} | {hz:.0} | {bytes} | {} | {} | {p50:.3} | {p99:.3} | {:.3} | {c50:.4} | {c99:.4} | {:.0}x | {:.0}x | {mbps:.2} |",
            dds.sent,
            d.len(),
            d.last().copied().unwrap_or(f64::NAN),
            p50 / c50,
            p99 / c99
        );
    };
    for hz in [10.0, 50.0] {
        domain += 1;
        let dds = over_dds(domain, "/bench/scan", QosSpec::SENSOR, &scan, hz, n(hz, if hz < 20.0 { 10.0 } else { 5.0 }));
        let ch = over_channel(&scan, hz, dds.sent);
        row("scan (LaserScan, 541 beams)", "sensor", scan.bytes(), hz, dds, ch);
    }
    for hz in [10.0, 50.0] {
        domain += 1;
        let dds = over_dds(domain, "/bench/cmd_vel", QosSpec::DEFAULT, &twist, hz, n(hz, if hz < 20.0 { 10.0 } else { 5.0 }));
        let ch = over_channel(&twist, hz, dds.sent);
        row("cmd_vel (Twist)", "reliable", twist.bytes(), hz, dds, ch);
    }
    for (qos, qn) in [(QosSpec::SENSOR, "sensor"), (QosSpec::DEFAULT, "reliable")] {
        domain += 1;
        let dds = over_dds(domain, "/bench/image", qos, &image, 10.0, n(10.0, 10.0));
        let ch = over_channel(&image, 10.0, dds.sent);
        row("image (256x256 rgb8)", qn, image.bytes(), 10.0, dds, ch);
    }
}
