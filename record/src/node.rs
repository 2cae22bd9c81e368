//! A recording of the ROS 2 simulator node: what it publishes and the commands it receives,
//! stamped with its simulated clock, as `ros2 bag record` would store them, plus TF.

use roep_msgs::{Header, TfMessage, Time, Transform, TransformStamped, Vector3};
use roep_ros2::Published;

use crate::topics;
use crate::writer::{Recorder, Written};
use crate::RecordError;

/// Records a [`roep_ros2::SimNode`] through its tap. A write error is kept and reported by
/// [`NodeRecorder::finish`] (a node must not stop publishing because a disk filled).
pub struct NodeRecorder {
    recorder: Recorder,
    error: Option<RecordError>,
}

impl NodeRecorder {
    /// Messages go to `recorder`.
    pub fn new(recorder: Recorder) -> Self {
        NodeRecorder { recorder, error: None }
    }

    /// Records one message the node published (or a command it received) at simulated time `t`.
    pub fn message(&mut self, t: f64, m: Published<'_>) {
        if self.error.is_some() {
            return;
        }
        let at = Time::from_secs_f64(t);
        let r = &mut self.recorder;
        let written = match m {
            Published::Odometry(o) => r.ros(topics::ODOM, at, o).and_then(|()| {
                let p = &o.pose.pose;
                let tf = TfMessage {
                    transforms: vec![TransformStamped {
                        header: Header { stamp: o.header.stamp, frame_id: o.header.frame_id.clone() },
                        child_frame_id: o.child_frame_id.clone(),
                        transform: Transform {
                            translation: Vector3 { x: p.position.x, y: p.position.y, z: p.position.z },
                            rotation: p.orientation,
                        },
                    }],
                };
                r.ros(topics::TF, at, &tf)
            }),
            Published::Scan(s) => r.ros(topics::SCAN, at, s),
            Published::Image(i) => r.ros(topics::IMAGE, at, i),
            Published::Detections(d) => r.ros(topics::DETECTIONS, at, d),
            Published::Command(c) => r.ros(topics::CMD_VEL, at, c),
        };
        if let Err(e) = written {
            self.error = Some(e);
        }
    }

    /// Draws the simulated table and its objects on `/scene` at simulated time `t`.
    pub fn scene(&mut self, t: f64, markers: &crate::SceneMarkers) {
        if self.error.is_some() {
            return;
        }
        let at = Time::from_secs_f64(t);
        if let Err(e) = self.recorder.json(topics::SCENE, crate::scene::SCENE_SCHEMA, at, &markers.update(at)) {
            self.error = Some(e);
        }
    }

    /// Closes the file; the first write error, if any, is returned instead.
    pub fn finish(self) -> Result<Written, RecordError> {
        if let Some(e) = self.error {
            return Err(e);
        }
        self.recorder.finish()
    }
}
