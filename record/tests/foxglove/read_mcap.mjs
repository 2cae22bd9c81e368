// Reads a roep MCAP recording with the libraries Foxglove decodes recordings with: @mcap/core's
// indexed reader (the summary, chunk indexes and CRCs a seekable file is opened by),
// @foxglove/rosmsg for ros2msg schemas and @foxglove/rosmsg2-serialization for CDR payloads.
// JSON channels are validated against the JSON schema of their own channel, and
// foxglove.ImageAnnotations also against Foxglove's published schema (@foxglove/schemas).
//
//   node read_mcap.mjs FILE.mcap [EXPECT.json]
//
// EXPECT may hold "rgb_sha256": the SHA-256 of the first /camera/image's pixel bytes.
// Prints one JSON object (message counts per topic, episodes, answers, decisions, checks made)
// and exits non-zero with the reason when a check fails.

import { createHash } from "node:crypto";
import { open, readFile } from "node:fs/promises";

import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import foxgloveSchemas from "@foxglove/schemas/jsonschema.js";
import Ajv from "ajv";

function fail(why) {
  console.log(JSON.stringify({ error: why }));
  process.exit(1);
}

const [path, expectPath] = process.argv.slice(2);
const expect = expectPath ? JSON.parse(await readFile(expectPath, "utf8")) : {};
const file = await open(path, "r");
const { size } = await file.stat();
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buf = Buffer.alloc(Number(length));
    await file.read(buf, 0, Number(length), Number(offset));
    return new Uint8Array(buf.buffer, buf.byteOffset, buf.byteLength);
  },
};
let reader;
try {
  reader = await McapIndexedReader.Initialize({ readable });
} catch (e) {
  fail(`@mcap/core cannot open the file as Foxglove does: ${e.message}`);
}

const ajv = new Ajv({ strict: false, allErrors: true });
const foxgloveAnnotations = ajv.compile(foxgloveSchemas.ImageAnnotations);
const decoders = new Map();
function decoderFor(channel) {
  if (decoders.has(channel.id)) return decoders.get(channel.id);
  const schema = reader.schemasById.get(channel.schemaId);
  if (!schema) fail(`${channel.topic}: no schema`);
  const text = new TextDecoder().decode(schema.data);
  let decode;
  if (channel.messageEncoding === "cdr") {
    if (schema.encoding !== "ros2msg") fail(`${channel.topic}: CDR with a ${schema.encoding} schema`);
    const msgReader = new MessageReader(parse(text, { ros2: true }));
    decode = (data) => msgReader.readMessage(data);
  } else if (channel.messageEncoding === "json") {
    if (schema.encoding !== "jsonschema") fail(`${channel.topic}: JSON with a ${schema.encoding} schema`);
    const own = ajv.compile(JSON.parse(text));
    decode = (data) => {
      const value = JSON.parse(new TextDecoder().decode(data));
      if (!own(value)) fail(`${channel.topic}: does not match its channel's schema: ${ajv.errorsText(own.errors)}`);
      if (schema.name === "foxglove.ImageAnnotations" && !foxgloveAnnotations(value)) {
        fail(`${channel.topic}: not a foxglove.ImageAnnotations: ${ajv.errorsText(foxgloveAnnotations.errors)}`);
      }
      return value;
    };
  } else {
    fail(`${channel.topic}: unexpected encoding ${channel.messageEncoding}`);
  }
  const entry = { schema, decode };
  decoders.set(channel.id, entry);
  return entry;
}

const counts = {};
const checks = [];
const episodes = [];
const answers = [];
const decisions = [];
const first = {};
const lastTime = {};
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  const topic = channel.topic;
  counts[topic] = (counts[topic] ?? 0) + 1;
  if (message.logTime < (lastTime[topic] ?? 0n)) fail(`${topic}: log times go backwards`);
  lastTime[topic] = message.logTime;
  const { decode } = decoderFor(channel);
  let value;
  try {
    value = decode(message.data);
  } catch (e) {
    fail(`${topic}: ${e.message}`);
  }
  if (channel.messageEncoding === "cdr" && value.header) {
    const stamp = BigInt(value.header.stamp.sec) * 1_000_000_000n + BigInt(value.header.stamp.nanosec);
    if (stamp !== message.logTime) fail(`${topic}: header stamp ${stamp} is not the log time ${message.logTime}`);
  }
  if (!(topic in first)) first[topic] = value;
  if (topic === "/roep/episode") {
    episodes.push({
      event: value.event,
      episode: value.episode,
      label: value.label ?? null,
      steps: value.event === "end" ? value.trace.steps.length : null,
    });
  } else if (topic === "/roep/answer") {
    answers.push(value.answer);
  } else if (topic === "/roep/decision") {
    decisions.push(value.action);
  }
}
checks.push("indexed and decoded as Foxglove does");

const image = first["/camera/image"];
if (image) {
  if (image.encoding !== "rgb8" || image.step !== 3 * image.width || image.data.length !== image.step * image.height) {
    fail(`/camera/image: ${image.encoding} ${image.width}x${image.height} step ${image.step} with ${image.data.length} bytes`);
  }
  if (expect.rgb_sha256) {
    const got = createHash("sha256").update(image.data).digest("hex");
    if (got !== expect.rgb_sha256) fail("/camera/image pixels differ from the expected hash");
    checks.push("image bytes exact");
  }
}
const depth = first["/camera/depth"];
if (depth) {
  if (depth.encoding !== "16UC1" || depth.data.length !== 2 * depth.width * depth.height) {
    fail(`/camera/depth: ${depth.encoding} with ${depth.data.length} bytes`);
  }
  // Millimetres, 0 where there is no reading (REP 118).
  const view = new DataView(depth.data.buffer, depth.data.byteOffset, depth.data.byteLength);
  const readings = [];
  for (let i = 0; i < depth.width * depth.height; i++) {
    const mm = view.getUint16(2 * i, true);
    if (mm > 0) readings.push(mm);
  }
  readings.sort((a, b) => a - b);
  if (readings.length < (depth.width * depth.height) / 2) fail(`/camera/depth: only ${readings.length} pixels hold a reading`);
  const medianMm = readings[readings.length >> 1];
  if (!(medianMm >= 300 && medianMm <= 20000)) fail(`/camera/depth: median ${medianMm} mm`);
  checks.push("depth decodes");
}
const info = first["/camera/camera_info"];
if (info && image) {
  const k = Array.from(info.k);
  const [w, h] = [image.width, image.height];
  if (info.width !== w || info.height !== h || info.header.frame_id !== image.header.frame_id) {
    fail(`/camera/camera_info: ${info.width}x${info.height} in ${info.header.frame_id}, the image ${w}x${h} in ${image.header.frame_id}`);
  }
  if (k[0] !== k[4] || k[2] !== (w - 1) / 2 || k[5] !== (h - 1) / 2 || k[8] !== 1 || Array.from(info.p).slice(0, 3).join() !== k.slice(0, 3).join()) {
    fail(`/camera/camera_info: K ${k}`);
  }
  if (expect.focal_px !== undefined && Math.abs(k[0] - expect.focal_px) > 1e-3) fail(`/camera/camera_info: focal length ${k[0]} px`);
  const children = new Set((first["/tf"]?.transforms ?? []).map((t) => t.child_frame_id));
  if (!children.has(info.header.frame_id)) fail(`/camera/camera_info: its frame ${info.header.frame_id} is not in /tf`);
  checks.push("camera info fits the image");
}
const scene = first["/scene"];
if (scene) {
  const entities = scene.entities ?? [];
  if (entities.length === 0 || entities[0].id !== "table" || entities.some((e) => e.frame_id !== "odom")) {
    fail(`/scene: ${JSON.stringify(entities.map((e) => [e.id, e.frame_id]))}`);
  }
  for (const e of entities) {
    if (["cubes", "spheres", "cylinders"].reduce((n, k) => n + (e[k]?.length ?? 0), 0) !== 1) fail(`/scene: entity ${e.id} is not one primitive`);
  }
  if (expect.scene_objects !== undefined && entities.length - 1 !== expect.scene_objects) {
    fail(`/scene: ${entities.length - 1} objects, expected ${expect.scene_objects}`);
  }
  checks.push("scene drawn");
}
if (first["/tf"] && first["/tf"].transforms.length === 0) fail("/tf holds no transform");
if (first["/camera/annotations"]) checks.push("annotations are foxglove.ImageAnnotations");
console.log(JSON.stringify({ counts, episodes, answers, decisions, checks }));
await file.close();
