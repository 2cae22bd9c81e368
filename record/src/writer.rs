//! An MCAP file being written: one channel per topic, ROS 2 messages as CDR with `ros2msg`
//! schemas, roep's own messages as JSON with a JSON schema.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use roep_msgs::{RosMessage, Time};
use serde::Serialize;

use crate::RecordError;

/// A JSON channel's schema: its name (what Foxglove matches on, e.g. `foxglove.ImageAnnotations`)
/// and a JSON Schema of its messages.
#[derive(Debug, Clone, Copy)]
pub struct JsonSchema {
    /// The schema's name.
    pub name: &'static str,
    /// A JSON Schema document, as text.
    pub schema: &'static str,
}

/// An image's pixels and layout, borrowed, for [`Recorder::image`].
#[derive(Debug, Clone, Copy)]
pub struct Pixels<'a> {
    /// The camera's frame.
    pub frame_id: &'a str,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// As in `sensor_msgs/image_encodings`: `rgb8`, `32FC1`, ...
    pub encoding: &'a str,
    /// Bytes per row.
    pub step: u32,
    /// The pixels, row by row from the top.
    pub data: PixelData<'a>,
}

/// Pixel values as the camera gave them.
#[derive(Debug, Clone, Copy)]
pub enum PixelData<'a> {
    /// Bytes (`rgb8`, `mono8`, ...).
    Bytes(&'a [u8]),
    /// Depths in metres, written as `16UC1` millimetres (REP 118): half the bytes of `32FC1`, and
    /// a millimetre is finer than the renderer's depth is accurate at table range. A depth that
    /// is not finite, not positive or beyond 65.535 m is written 0, REP 118's "no reading".
    Millimetres(&'a [f32]),
}

/// How much a finished recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Written {
    /// Messages written.
    pub messages: u64,
    /// Channels (topics) written to.
    pub channels: usize,
}

/// An MCAP file open for writing. Messages may come in any order of time; readers sort by the
/// index written when the file is finished ([`Recorder::finish`]).
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    channels: HashMap<String, (u16, &'static str)>,
    sequence: u32,
    messages: u64,
    /// The image encoder's buffer, kept: a fresh one per view was a large share of recording.
    scratch: Vec<u8>,
    /// A depth image's millimetres before they become bytes, kept for the same reason.
    depth_mm: Vec<u16>,
}

/// A depth in metres as `16UC1` millimetres, rounded; 0 (no reading) where there is none.
pub fn millimetres(metres: f32) -> u16 {
    // `f32::round` is a libm call per pixel on baseline x86-64 (no rounding instruction), which
    // kept this loop from vectorising. Adding 0.5 in f64 is exact for any f32, so truncating it
    // rounds half away from zero as `round` does; the saturating casts send NaN and negatives to
    // 0 and infinity past the bound, which is 0 too.
    let mm = (f64::from(metres * 1000.0) + 0.5) as u32;
    // A select, not a branch, so that the conversion loop vectorises.
    if mm > u32::from(u16::MAX) {
        0
    } else {
        mm as u16
    }
}

impl Recorder {
    /// Creates (or truncates) the file at `path`.
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io { path: path.to_path_buf(), source };
        let file = File::create(path).map_err(io)?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("roep ", env!("CARGO_PKG_VERSION")))
            .compression(None)
            .create(BufWriter::new(file))
            .map_err(|source| RecordError::Mcap { path: path.to_path_buf(), source })?;
        Ok(Recorder {
            writer,
            path: path.to_path_buf(),
            channels: HashMap::new(),
            sequence: 0,
            messages: 0,
            scratch: Vec::new(),
            depth_mm: Vec::new(),
        })
    }

    /// Where the file is being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `msg` on `topic` at `t` as CDR (little-endian, with the 4-byte encapsulation
    /// header DDS puts in front of every sample).
    pub fn ros<M: RosMessage>(&mut self, topic: &str, t: Time, msg: &M) -> Result<(), RecordError> {
        let def = M::DEFINITION;
        let channel = self.channel(topic, def.name, || (def.name, "ros2msg", def.schema_text().into_bytes(), "cdr"))?;
        let mut data = vec![0x00, 0x01, 0x00, 0x00];
        data.extend(
            cdr_encoding::to_vec::<M, byteorder::LittleEndian>(msg)
                .map_err(|e| RecordError::Encode { topic: topic.to_string(), reason: e.to_string() })?,
        );
        self.write(channel, t, &data)
    }

    /// Writes a `sensor_msgs/msg/Image` on `topic` at `t` from borrowed pixel bytes, encoded
    /// directly: serde's CDR writes a `uint8[]` byte by byte, which made recording a view cost
    /// more than rendering it.
    pub fn image(&mut self, topic: &str, t: Time, image: &Pixels<'_>) -> Result<(), RecordError> {
        let Pixels { frame_id, width, height, encoding, step, data } = *image;
        let def = <roep_msgs::Image as RosMessage>::DEFINITION;
        let channel = self.channel(topic, def.name, || (def.name, "ros2msg", def.schema_text().into_bytes(), "cdr"))?;
        let bytes = match data {
            PixelData::Bytes(b) => b.len(),
            PixelData::Millimetres(f) => 2 * f.len(),
        };
        let mut c = Cdr::reusing(std::mem::take(&mut self.scratch), 64 + bytes);
        c.u32(t.sec as u32);
        c.u32(t.nanosec);
        c.string(frame_id);
        c.u32(height);
        c.u32(width);
        c.string(encoding);
        c.out.push(0); // is_bigendian: little-endian
        c.u32(step);
        c.u32(bytes as u32);
        match data {
            PixelData::Bytes(b) => c.out.extend_from_slice(b),
            PixelData::Millimetres(f) => {
                // Converted into a u16 buffer (a loop LLVM vectorises), then appended in one copy:
                // two bytes at a time into the byte buffer did not vectorise, and was a third of
                // the recorder's instructions per view.
                self.depth_mm.clear();
                self.depth_mm.resize(f.len(), 0);
                for (out, &m) in self.depth_mm.iter_mut().zip(f) {
                    *out = millimetres(m);
                }
                if cfg!(target_endian = "little") {
                    c.out.extend_from_slice(bytemuck::cast_slice(&self.depth_mm));
                } else {
                    for v in &self.depth_mm {
                        c.out.extend_from_slice(&v.to_le_bytes());
                    }
                }
            }
        }
        let written = self.write(channel, t, &c.out);
        self.scratch = c.out;
        written
    }

    /// Writes `msg` on `topic` at `t` as JSON under `schema`.
    pub fn json<T: Serialize>(&mut self, topic: &str, schema: JsonSchema, t: Time, msg: &T) -> Result<(), RecordError> {
        let channel = self.channel(topic, schema.name, || (schema.name, "jsonschema", schema.schema.as_bytes().to_vec(), "json"))?;
        let data = serde_json::to_vec(msg).map_err(|e| RecordError::Encode { topic: topic.to_string(), reason: e.to_string() })?;
        self.write(channel, t, &data)
    }

    /// Writes the summary and index and closes the file.
    pub fn finish(mut self) -> Result<Written, RecordError> {
        self.writer.finish().map_err(|source| RecordError::Mcap { path: self.path.clone(), source })?;
        Ok(Written { messages: self.messages, channels: self.channels.len() })
    }

    fn channel(
        &mut self,
        topic: &str,
        type_name: &'static str,
        schema: impl FnOnce() -> (&'static str, &'static str, Vec<u8>, &'static str),
    ) -> Result<u16, RecordError> {
        if let Some(&(id, ty)) = self.channels.get(topic) {
            if ty != type_name {
                return Err(RecordError::TopicType { topic: topic.to_string(), first: ty, now: type_name });
            }
            return Ok(id);
        }
        let (name, encoding, data, message_encoding) = schema();
        let mcap = |source| RecordError::Mcap { path: self.path.clone(), source };
        let schema_id = self.writer.add_schema(name, encoding, &data).map_err(mcap)?;
        let id = self.writer.add_channel(schema_id, topic, message_encoding, &BTreeMap::new()).map_err(mcap)?;
        self.channels.insert(topic.to_string(), (id, type_name));
        Ok(id)
    }

    fn write(&mut self, channel_id: u16, t: Time, data: &[u8]) -> Result<(), RecordError> {
        let ns = t.sec.max(0) as u64 * 1_000_000_000 + t.nanosec as u64;
        let header = mcap::records::MessageHeader { channel_id, sequence: self.sequence, log_time: ns, publish_time: ns };
        self.sequence = self.sequence.wrapping_add(1);
        self.messages += 1;
        self.writer.write_to_known_channel(&header, data).map_err(|source| RecordError::Mcap { path: self.path.clone(), source })
    }
}

/// A little-endian CDR buffer after its encapsulation header; alignment counts from the end
/// of that header, as DDS does.
struct Cdr {
    out: Vec<u8>,
}

impl Cdr {
    /// An empty message in `buf`'s memory, room for `n` bytes.
    fn reusing(mut buf: Vec<u8>, n: usize) -> Self {
        buf.clear();
        buf.reserve(n + 4);
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Cdr { out: buf }
    }
    fn align(&mut self, n: usize) {
        while !(self.out.len() - 4).is_multiple_of(n) {
            self.out.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    /// A CDR string: its length with the terminating NUL, the bytes, the NUL.
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_msgs::{StringMsg, Twist};

    /// REP 118 millimetres by the plain definition, to check the fast one against.
    fn millimetres_by_definition(metres: f32) -> u16 {
        let mm = (metres * 1000.0).round();
        if mm.is_finite() && mm >= 1.0 && mm <= u16::MAX as f32 {
            mm as u16
        } else {
            0
        }
    }

    #[test]
    fn millimetres_round_half_away_and_write_no_reading_as_zero() {
        let edges = [
            0.0,
            -0.0,
            0.0004999,
            0.0005,
            0.0015,
            0.0025,
            1.2345,
            1.2355,
            65.535,
            65.5354,
            65.5355,
            65.536,
            1e9,
            -0.0005,
            -1.0,
            0.49999997e-3,
            f32::MIN_POSITIVE,
            f32::MAX,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        for m in edges {
            assert_eq!(millimetres(m), millimetres_by_definition(m), "{m:e}");
        }
        assert_eq!((millimetres(0.0005), millimetres(1.2345), millimetres(f32::NAN)), (1, 1235, 0));
        // Every f32 from 0 to 70 m in steps of 2^-20 m, and a spread of bit patterns beyond.
        for i in 0..(70u32 << 20) {
            let m = i as f32 / (1u32 << 20) as f32;
            assert_eq!(millimetres(m), millimetres_by_definition(m), "{m:e}");
        }
        for bits in (0..u32::MAX).step_by(65_537) {
            let m = f32::from_bits(bits);
            assert_eq!(millimetres(m), millimetres_by_definition(m), "{bits:#x}");
        }
    }

    #[test]
    fn messages_read_back_with_their_channels_schemas_and_times() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.mcap");
        let mut r = Recorder::create(&path).unwrap();
        r.ros("/cmd_vel", Time { sec: 1, nanosec: 5 }, &Twist::planar(0.5, 0.0, -0.25)).unwrap();
        r.ros("/cmd_vel", Time { sec: 2, nanosec: 0 }, &Twist::zero()).unwrap();
        let s = JsonSchema { name: "roep.Note", schema: r#"{"type":"object"}"# };
        r.json("/note", s, Time { sec: 3, nanosec: 0 }, &serde_json::json!({"a": 1})).unwrap();
        let err = r.ros("/cmd_vel", Time::default(), &StringMsg { data: "x".into() }).unwrap_err();
        assert!(err.to_string().contains("/cmd_vel"), "{err}");
        let w = r.finish().unwrap();
        assert_eq!(w, Written { messages: 3, channels: 2 });

        let bytes = std::fs::read(&path).unwrap();
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().map(|m| m.unwrap()).collect();
        assert_eq!(msgs.len(), 3);
        let c = &msgs[0].channel;
        assert_eq!((c.topic.as_str(), c.message_encoding.as_str()), ("/cmd_vel", "cdr"));
        let schema = c.schema.as_ref().unwrap();
        assert_eq!((schema.name.as_str(), schema.encoding.as_str()), ("geometry_msgs/msg/Twist", "ros2msg"));
        assert_eq!(msgs[0].log_time, 1_000_000_005);
        // Encapsulation header, then the six doubles.
        assert_eq!(&msgs[0].data[..4], &[0, 1, 0, 0]);
        let (back, _) = cdr_encoding::from_bytes::<Twist, byteorder::LittleEndian>(&msgs[0].data[4..]).unwrap();
        assert_eq!(back, Twist::planar(0.5, 0.0, -0.25));
        assert_eq!(msgs[2].channel.message_encoding, "json");
        assert_eq!(&msgs[2].data[..], br#"{"a":1}"#);
    }

    #[test]
    fn the_direct_image_encoding_is_serdes_cdr_byte_for_byte() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("i.mcap");
        let data: Vec<u8> = (0..3 * 5 * 3).map(|i| (i * 7) as u8).collect();
        let t = Time { sec: 7, nanosec: 9 };
        let image = roep_msgs::Image {
            header: roep_msgs::Header { stamp: t, frame_id: "cam".into() },
            height: 3,
            width: 5,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 15,
            data: data.clone(),
        };
        let mut r = Recorder::create(&path).unwrap();
        r.ros("/a", t, &image).unwrap();
        r.image("/b", t, &Pixels { frame_id: "cam", width: 5, height: 3, encoding: "rgb8", step: 15, data: PixelData::Bytes(&data) })
            .unwrap();
        r.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().map(|m| m.unwrap()).collect();
        assert_eq!(msgs[0].data, msgs[1].data);
    }

    #[test]
    fn depth_is_written_as_16uc1_millimetres_with_0_where_there_is_no_reading() {
        assert_eq!([1.2345, 0.0004, 0.0006, 65.535, 65.6, -1.0, f32::NAN, f32::INFINITY].map(millimetres), [1235, 0, 1, 65535, 0, 0, 0, 0]);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.mcap");
        let depth = [0.5f32, 1.0, 2.25, f32::INFINITY, 0.0, 3.001];
        let mut r = Recorder::create(&path).unwrap();
        let px = Pixels { frame_id: "cam", width: 3, height: 2, encoding: "16UC1", step: 6, data: PixelData::Millimetres(&depth) };
        r.image("/depth", Time::default(), &px).unwrap();
        r.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let msg = mcap::MessageStream::new(&bytes).unwrap().next().unwrap().unwrap();
        let (back, _) = cdr_encoding::from_bytes::<roep_msgs::Image, byteorder::LittleEndian>(&msg.data[4..]).unwrap();
        assert_eq!((back.encoding.as_str(), back.step, back.width, back.height), ("16UC1", 6, 3, 2));
        let mm: Vec<u16> = back.data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
        assert_eq!(mm, [500, 1000, 2250, 0, 0, 3001]);
    }
}
