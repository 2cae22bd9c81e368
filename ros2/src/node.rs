//! DDS participant setup (loopback by default) and typed endpoints named by ROS 2 conventions:
//! `rt/<topic>` DDS topics with `package::msg::dds_::Type_` type names.

use std::time::Duration;

use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, Subscription};
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::Ros2Error;
use crate::topics::{NetworkConfig, QosSpec};

/// One ROS 2 node on its own DDS participant.
pub struct Ros2Node {
    // Dropping the context shuts the participant down; keep it alive with the node.
    _context: Context,
    node: Node,
    poll: Poll,
    events: Events,
    next_token: usize,
}

/// A ROS 2 type name from its DDS spelling, e.g. `sensor_msgs::msg::dds_::LaserScan_`.
pub fn message_type(dds_name: &str) -> Result<MessageTypeName, Ros2Error> {
    let bad = || Ros2Error::Config(format!("`{dds_name}` is not a ROS 2 DDS type name like pkg::msg::dds_::Type_"));
    let (pkg, rest) = dds_name.split_once("::msg::dds_::").ok_or_else(bad)?;
    let ty = rest.strip_suffix('_').filter(|t| !t.is_empty() && !pkg.is_empty()).ok_or_else(bad)?;
    Ok(MessageTypeName::new(pkg, ty))
}

impl Ros2Node {
    /// A node named `name` on the configured domain and interfaces.
    pub fn new(name: &str, net: &NetworkConfig) -> Result<Self, Ros2Error> {
        net.validate()?;
        let mut b = DomainParticipantBuilder::new(net.domain_id);
        if !net.interfaces.is_empty() {
            b = b.with_only_networks(net.interfaces.iter().copied());
        }
        // RustDDS binds its sockets to 0.0.0.0 whatever the networks; see bind_guard.
        let address = crate::bind_guard::bind_address(net)?;
        let participant = crate::bind_guard::with_bound_sockets(address, net.domain_id, || b.build())
            .map_err(|e| Ros2Error::dds("creating the DDS participant", e))?;
        let context = Context::from_domain_participant(participant).map_err(|e| Ros2Error::dds("creating the ROS 2 context", e))?;
        let node_name = NodeName::new("/", name).map_err(|e| Ros2Error::Config(format!("node name `{name}`: {e:?}")))?;
        let options = NodeOptions::new().enable_rosout(false).start_parameter_services(false);
        let node = context.new_node(node_name, options).map_err(|e| Ros2Error::dds(format!("creating node {name}"), format!("{e:?}")))?;
        let poll = Poll::new().map_err(|e| Ros2Error::dds("creating the event poll", e))?;
        tracing::info!(node = name, domain = net.domain_id, interfaces = ?net.interfaces, "ROS 2 node up");
        Ok(Ros2Node { _context: context, node, poll, events: Events::with_capacity(64), next_token: 0 })
    }

    fn topic(&mut self, topic: &str, type_name: &str, qos: &QosSpec) -> Result<ros2_client::dds::rustdds::Topic, Ros2Error> {
        let name = Name::parse(topic).map_err(|e| Ros2Error::Config(format!("topic `{topic}`: {e:?}")))?;
        self.node.create_topic(&name, message_type(type_name)?, &qos.profile()).map_err(|e| Ros2Error::dds(format!("topic {topic}"), e))
    }

    /// A publisher of `M` on `topic` with the DDS type name `type_name` and the QoS `qos`.
    pub fn publisher<M: Serialize>(&mut self, topic: &str, type_name: &str, qos: &QosSpec) -> Result<Topic<Publisher<M>>, Ros2Error> {
        let t = self.topic(topic, type_name, qos)?;
        let p = self.node.create_publisher(&t, Some(qos.profile())).map_err(|e| Ros2Error::dds(format!("publisher on {topic}"), e))?;
        Ok(Topic { name: topic.to_string(), inner: p })
    }

    /// A subscription, registered with this node's poll so that [`Ros2Node::wait`] wakes on it.
    pub fn subscription<M: DeserializeOwned + 'static>(
        &mut self,
        topic: &str,
        type_name: &str,
        qos: &QosSpec,
    ) -> Result<Topic<Subscription<M>>, Ros2Error> {
        let t = self.topic(topic, type_name, qos)?;
        let mut s = self
            .node
            .create_subscription::<M>(&t, Some(qos.profile()))
            .map_err(|e| Ros2Error::dds(format!("subscription to {topic}"), e))?;
        self.poll
            .registry()
            .register(&mut s, Token(self.next_token), Interest::READABLE)
            .map_err(|e| Ros2Error::dds(format!("polling {topic}"), e))?;
        self.next_token += 1;
        Ok(Topic { name: topic.to_string(), inner: s })
    }

    /// Sleeps until data arrives on a subscription or `timeout` passes. Wake-ups are
    /// edge-triggered: callers drain every subscription after each wait.
    pub fn wait(&mut self, timeout: Duration) {
        if let Err(e) = self.poll.poll(&mut self.events, Some(timeout)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                tracing::warn!("poll: {e}");
                std::thread::sleep(timeout.min(Duration::from_millis(5)));
            }
        }
    }
}

/// A publisher or subscription with its topic name, for messages and errors.
pub struct Topic<T> {
    /// The ROS 2 topic name, e.g. `/scan`.
    pub name: String,
    /// The `ros2_client` publisher or subscription.
    pub inner: T,
}

impl<M: Serialize> Topic<Publisher<M>> {
    /// Publishes `m`; fails with [`Ros2Error::Publish`] naming the topic.
    pub fn publish(&self, m: M) -> Result<(), Ros2Error> {
        self.inner.publish(m).map_err(|e| Ros2Error::Publish { topic: self.name.clone(), reason: e.to_string() })
    }

    /// Publishes, logging instead of failing: for telemetry that must not stop the robot.
    pub fn publish_or_warn(&self, m: M) {
        if let Err(e) = self.publish(m) {
            tracing::warn!("{e}");
        }
    }
}

impl<M: DeserializeOwned + 'static> Topic<Subscription<M>> {
    /// Everything that has arrived, oldest first. A sample that fails to decode is logged
    /// and dropped: bad input from the network never stops a node.
    pub fn drain(&self) -> Vec<M> {
        let mut out = Vec::new();
        loop {
            match self.inner.take() {
                Ok(Some((m, _info))) => out.push(m),
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(topic = %self.name, "dropped a sample: {e}");
                    break;
                }
            }
        }
        out
    }

    /// The newest sample that has arrived, if any.
    pub fn latest(&self) -> Option<M> {
        self.drain().pop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dds_type_names_split_into_package_and_type() {
        let t = message_type(roep_msgs::type_names::LASER_SCAN).unwrap();
        assert_eq!((t.package_name(), t.type_name()), ("sensor_msgs", "LaserScan"));
        assert_eq!(t.dds_msg_type(), "sensor_msgs::msg::dds_::LaserScan_");
        assert!(message_type("LaserScan").is_err());
        assert!(message_type("sensor_msgs::msg::dds_::_").is_err());
    }
}
