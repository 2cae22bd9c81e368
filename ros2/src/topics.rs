//! What the bridge talks on: topic names, QoS, rates, limits and the network, from defaults
//! (a Pepper-like robot), a TOML file and command-line overrides.

use std::net::{IpAddr, Ipv4Addr};
use std::path::Path;

use roep_sim::base::BaseLimits;
use serde::{Deserialize, Serialize};

use crate::error::Ros2Error;

/// Every topic the agent and the simulator use. The defaults follow common ROS 2 drivers
/// (naoqi_driver for Pepper remaps easily: `--remap reasoning:=/speech` speaks the reasoning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Topics {
    /// Camera image (`sensor_msgs/Image`, `rgb8`), published by the simulator.
    pub image: String,
    /// LiDAR scans (`sensor_msgs/LaserScan`) that the agent's locomotion controller reads.
    pub scan: String,
    /// Base odometry (`nav_msgs/Odometry`); each message ticks the agent's controller.
    pub odom: String,
    /// Velocity commands to the base (`geometry_msgs/Twist`).
    pub cmd_vel: String,
    /// Detections of the camera view (`vision_msgs/Detection2DArray`).
    pub detections: String,
    /// Questions to the agent (`std_msgs/String`), e.g. "Is there a mug on the table?".
    pub question: String,
    /// The agent's answers, `yes` or `no` (`std_msgs/String`).
    pub answer: String,
    /// The agent's reasoning as sentences (`std_msgs/String`), e.g. for text-to-speech.
    pub reasoning: String,
    /// The agent's JSON status (`std_msgs/String`): idle, thinking, moving, answered, failed or estop.
    pub status: String,
    /// Emergency stop (`std_msgs/Bool`, latched): `true` engages, `false` releases.
    pub estop: String,
    /// The simulator's ground truth as JSON (`std_msgs/String`, latched), for tests; the agent never reads it.
    pub ground_truth: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            image: "/camera/front/image_raw".into(),
            scan: "/scan".into(),
            odom: "/odom".into(),
            cmd_vel: "/cmd_vel".into(),
            detections: "/roep/detections".into(),
            question: "/roep/question".into(),
            answer: "/roep/answer".into(),
            reasoning: "/roep/reasoning".into(),
            status: "/roep/status".into(),
            estop: "/roep/estop".into(),
            ground_truth: "/roep/ground_truth".into(),
        }
    }
}

impl Topics {
    /// The keys that name each topic in remappings and in the `[topics]` table.
    pub const KEYS: [&'static str; 11] =
        ["image", "scan", "odom", "cmd_vel", "detections", "question", "answer", "reasoning", "status", "estop", "ground_truth"];

    fn slot(&mut self, key: &str) -> Option<&mut String> {
        Some(match key {
            "image" => &mut self.image,
            "scan" => &mut self.scan,
            "odom" => &mut self.odom,
            "cmd_vel" => &mut self.cmd_vel,
            "detections" => &mut self.detections,
            "question" => &mut self.question,
            "answer" => &mut self.answer,
            "reasoning" => &mut self.reasoning,
            "status" => &mut self.status,
            "estop" => &mut self.estop,
            "ground_truth" => &mut self.ground_truth,
            _ => return None,
        })
    }

    /// Applies a ROS-style remapping `key:=/topic` (also `key=/topic`).
    pub fn remap(&mut self, rule: &str) -> Result<(), Ros2Error> {
        let (key, topic) = rule
            .split_once(":=")
            .or_else(|| rule.split_once('='))
            .ok_or_else(|| Ros2Error::Config(format!("remap `{rule}` is not KEY:=TOPIC, e.g. scan:=/base_scan")))?;
        let key = key.trim();
        let slot = self
            .slot(key)
            .ok_or_else(|| Ros2Error::Config(format!("remap `{rule}`: unknown topic key `{key}`; keys are {}", Topics::KEYS.join(", "))))?;
        *slot = topic.trim().to_string();
        Ok(())
    }

    fn all(&self) -> [(&'static str, &str); 11] {
        [
            ("image", &self.image),
            ("scan", &self.scan),
            ("odom", &self.odom),
            ("cmd_vel", &self.cmd_vel),
            ("detections", &self.detections),
            ("question", &self.question),
            ("answer", &self.answer),
            ("reasoning", &self.reasoning),
            ("status", &self.status),
            ("estop", &self.estop),
            ("ground_truth", &self.ground_truth),
        ]
    }

    /// Fails with [`Ros2Error::Config`] when a topic is not a valid ROS 2 topic name.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        for (key, name) in self.all() {
            ros2_client::Name::parse(name)
                .map_err(|e| Ros2Error::Config(format!("topics.{key} = `{name}` is not a ROS 2 topic name: {e:?}")))?;
        }
        Ok(())
    }
}

/// Whether lost samples are resent (DDS reliability QoS).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    /// Lost samples are resent until acknowledged.
    Reliable,
    /// Samples may be lost and are not resent.
    BestEffort,
}

/// Whether subscribers that join late get earlier samples (DDS durability QoS).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Durability {
    /// Late joiners get only samples published after they subscribe.
    Volatile,
    /// Late joiners get the last `depth` samples (ROS "latched").
    TransientLocal,
}

/// One QoS profile in ROS terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QosSpec {
    /// Whether lost samples are resent.
    pub reliability: Reliability,
    /// Whether late joiners get earlier samples.
    pub durability: Durability,
    /// Keep-last history depth.
    pub depth: usize,
}

impl QosSpec {
    /// ROS 2's `SensorDataQoS`: best effort, volatile, keep last 5.
    pub const SENSOR: QosSpec = QosSpec { reliability: Reliability::BestEffort, durability: Durability::Volatile, depth: 5 };
    /// ROS 2's default: reliable, volatile, keep last 10.
    pub const DEFAULT: QosSpec = QosSpec { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 10 };
    /// Latched state: reliable, transient local, keep last 1.
    pub const LATCHED: QosSpec = QosSpec { reliability: Reliability::Reliable, durability: Durability::TransientLocal, depth: 1 };

    /// The spec as a `ros2_client` QoS profile (keep-last history, depth at least 1).
    pub fn profile(&self) -> ros2_client::QosProfile {
        use ros2_client::qos::{Durability as D, History, WhenFull};
        let p = ros2_client::QosProfile::subscription_default().history(History::KeepLast { depth: self.depth.max(1) });
        let p = match self.reliability {
            Reliability::Reliable => p.reliability_reliable(WhenFull::DEFAULT),
            Reliability::BestEffort => p.reliability_best_effort(),
        };
        p.durability(match self.durability {
            Durability::Volatile => D::Volatile,
            Durability::TransientLocal => D::TransientLocal,
        })
    }
}

/// QoS per kind of traffic. Publisher and subscriber read the same table, so they match.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QosConfig {
    /// scan, odom, image, detections.
    pub sensor: QosSpec,
    /// cmd_vel.
    pub command: QosSpec,
    /// question, answer, reasoning, status.
    pub text: QosSpec,
    /// estop and ground_truth: the latest state reaches late joiners.
    pub latched: QosSpec,
}

impl Default for QosConfig {
    fn default() -> Self {
        QosConfig { sensor: QosSpec::SENSOR, command: QosSpec::DEFAULT, text: QosSpec::DEFAULT, latched: QosSpec::LATCHED }
    }
}

/// Where DDS runs. The default keeps every participant on the loopback interface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetworkConfig {
    /// DDS domain (ROS_DOMAIN_ID), 0..=232.
    pub domain_id: u16,
    /// Local interface addresses DDS may use; empty means every interface.
    pub interfaces: Vec<IpAddr>,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        NetworkConfig { domain_id: 0, interfaces: vec![IpAddr::V4(Ipv4Addr::LOCALHOST)] }
    }
}

impl NetworkConfig {
    /// Fails with [`Ros2Error::Config`] when the domain id is above 232.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        // RTPS port mapping (7400 + 250 * domain) runs out of UDP ports above 232.
        if self.domain_id > 232 {
            return Err(Ros2Error::Config(format!("domain_id {} is out of range: use 0..=232", self.domain_id)));
        }
        Ok(())
    }
}

/// Publishing rates of the simulated robot, Hz.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rates {
    /// Base integration and odometry; the agent's controller ticks on each odometry message.
    pub odom_hz: f64,
    /// LiDAR scans, Hz.
    pub scan_hz: f64,
    /// Camera image and detections.
    pub camera_hz: f64,
    /// Ground-truth JSON, Hz.
    pub ground_truth_hz: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Rates { odom_hz: 100.0, scan_hz: 10.0, camera_hz: 10.0, ground_truth_hz: 1.0 }
    }
}

/// Timeouts that keep the base safe when something goes quiet.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// The robot zeroes its velocity when no /cmd_vel arrived for this long, s.
    pub cmd_timeout_s: f64,
    /// The agent commands zero and fails the move when no scan arrived for this long, s.
    pub scan_timeout_s: f64,
    /// Likewise for odometry, s.
    pub odom_timeout_s: f64,
    /// How long the agent waits for detections stamped after the move, s.
    pub detections_timeout_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig { cmd_timeout_s: 0.5, scan_timeout_s: 0.3, odom_timeout_s: 0.3, detections_timeout_s: 2.0 }
    }
}

/// Everything the two nodes are configured by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Config {
    /// DDS domain and interfaces (`[network]`).
    pub network: NetworkConfig,
    /// Topic names (`[topics]`).
    pub topics: Topics,
    /// QoS per kind of traffic (`[qos]`).
    pub qos: QosConfig,
    /// Publishing rates of the simulator (`[rates]`).
    pub rates: Rates,
    /// Staleness timeouts (`[safety]`).
    pub safety: SafetyConfig,
    /// Velocity limits, enforced by the agent before publishing and by the robot on receipt.
    pub limits: BaseLimits,
}

impl Ros2Config {
    /// Parses a TOML config, defaults filling what it omits; `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, Ros2Error> {
        toml::from_str(text).map_err(|e| Ros2Error::Config(format!("{origin}: {e}")))
    }

    /// Reads and parses the TOML config file at `path`.
    pub fn load(path: &Path) -> Result<Self, Ros2Error> {
        let text = std::fs::read_to_string(path).map_err(|source| Ros2Error::Io { path: path.to_path_buf(), source })?;
        Ros2Config::from_toml(&text, &path.display().to_string())
    }

    /// Fails with [`Ros2Error::Config`] on a bad domain, topic name, rate, timeout, limit or QoS depth.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        self.network.validate()?;
        self.topics.validate()?;
        let r = self.rates;
        for (name, v) in
            [("odom_hz", r.odom_hz), ("scan_hz", r.scan_hz), ("camera_hz", r.camera_hz), ("ground_truth_hz", r.ground_truth_hz)]
        {
            if !(v > 0.0 && v.is_finite() && v <= 10_000.0) {
                return Err(Ros2Error::Config(format!("rates.{name} = {v}: must be in (0, 10000] Hz")));
            }
        }
        if r.scan_hz > r.odom_hz || r.camera_hz > r.odom_hz {
            return Err(Ros2Error::Config("rates: scan_hz and camera_hz cannot exceed odom_hz (the simulator's tick)".into()));
        }
        let s = self.safety;
        for (name, v) in [
            ("cmd_timeout_s", s.cmd_timeout_s),
            ("scan_timeout_s", s.scan_timeout_s),
            ("odom_timeout_s", s.odom_timeout_s),
            ("detections_timeout_s", s.detections_timeout_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Ros2Error::Config(format!("safety.{name} = {v}: must be a positive number of seconds")));
            }
        }
        if s.scan_timeout_s <= 1.0 / r.scan_hz {
            return Err(Ros2Error::Config(format!(
                "safety.scan_timeout_s = {} is not longer than one scan period ({:.3} s at {} Hz)",
                s.scan_timeout_s,
                1.0 / r.scan_hz,
                r.scan_hz
            )));
        }
        let l = self.limits;
        for (name, v) in [
            ("max_linear", l.max_linear),
            ("max_angular", l.max_angular),
            ("max_linear_accel", l.max_linear_accel),
            ("max_angular_accel", l.max_angular_accel),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Ros2Error::Config(format!("limits.{name} = {v}: must be positive")));
            }
        }
        for q in [self.qos.sensor, self.qos.command, self.qos.text, self.qos.latched] {
            if q.depth == 0 {
                return Err(Ros2Error::Config("qos: depth must be at least 1".into()));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_loopback_only() {
        let c = Ros2Config::default();
        c.validate().unwrap();
        assert_eq!(c.network.interfaces, vec![IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        assert_eq!(c.limits.max_linear, 0.35);
    }

    #[test]
    fn a_partial_file_overrides_only_what_it_names() {
        let c = Ros2Config::from_toml(
            "[network]\ndomain_id = 7\ninterfaces = []\n[topics]\nscan = \"/base_scan\"\n[qos.sensor]\nreliability = \"reliable\"\ndurability = \"volatile\"\ndepth = 3\n",
            "test",
        )
        .unwrap();
        assert_eq!(c.network.domain_id, 7);
        assert!(c.network.interfaces.is_empty());
        assert_eq!(c.topics.scan, "/base_scan");
        assert_eq!(c.topics.odom, "/odom");
        assert_eq!(c.qos.sensor.depth, 3);
        assert_eq!(c.qos.command, QosSpec::DEFAULT);
        c.validate().unwrap();
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert!(Ros2Config::from_toml("[topics]\nscann = \"/x\"\n", "t").is_err());
        let mut c = Ros2Config::default();
        assert!(c.topics.remap("nonsense").is_err());
        assert!(c.topics.remap("laser:=/x").is_err());
        c.topics.remap("scan:=/base scan").unwrap();
        assert!(c.validate().is_err(), "a space is not allowed in a topic name");
        let mut c = Ros2Config::default();
        c.topics.remap("reasoning:=/speech").unwrap();
        assert_eq!(c.topics.reasoning, "/speech");
        c.network.domain_id = 300;
        assert!(c.validate().is_err());
        let mut c = Ros2Config::default();
        c.safety.scan_timeout_s = 0.05;
        assert!(c.validate().is_err());
        let mut c = Ros2Config::default();
        c.limits.max_linear = f64::NAN;
        assert!(c.validate().is_err());
    }
}
