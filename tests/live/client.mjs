// An independent client of vservo's live view (tests/live.rs runs it): the Foxglove WebSocket
// protocol through @foxglove/ws-protocol over `ws`, protobuf decoded with protobufjs from the
// schemas the server advertises. No vservo code.
//
//   node client.mjs record URL DIR
//     Subscribe to every channel, decode every message (protobuf with the advertised
//     FileDescriptorSet, JSON) until the /vservo/live/status message; write DIR/received.json
//     and the frames' pixels (one .bin per image topic).
//   node client.mjs compare RECEIVED_DIR EXPECTED_DIR
//     Compare with EXPECTED_DIR/expected.json (what tests/live.rs read from the run.mcap of the
//     same run): same topics and message counts, same frames (size, encoding, stamp, pixels),
//     same annotation points and texts, same camera calibrations (foxglove.CameraCalibration
//     live for each sensor_msgs/msg/CameraInfo recorded: size, model, D, K, R, P, stamp), same
//     JSON. Exits 1 with the first difference.
//   node client.mjs stall URL PAUSE_AFTER_FRAMES
//     Subscribe to everything, stop reading (pause the socket) after PAUSE_AFTER_FRAMES frames,
//     and then connect a second client mid-run. When the second client has seen the end of the
//     run, the first resumes reading to the end. Prints one JSON line: frames each received.
//   node client.mjs rate URL
//     Subscribe to every channel and count the frames (not decoded: the rate is the server's);
//     prints frames and frames per second (first to last frame) as one JSON line.

import { createRequire } from "node:module";
import fs from "node:fs";
import path from "node:path";
import WebSocket from "ws";
import wsProtocol from "@foxglove/ws-protocol";

const require = createRequire(import.meta.url);
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");
const { FoxgloveClient } = wsProtocol;

const SUBPROTOCOL = "foxglove.sdk.v1";
const STATUS_TOPIC = "/vservo/live/status";

function fail(msg) {
  console.error(`client: ${msg}`);
  process.exit(1);
}

/** A decoder for one advertised channel. */
function decoderFor(channel) {
  if (channel.encoding === "protobuf") {
    if (channel.schemaEncoding !== "protobuf") {
      fail(`${channel.topic}: protobuf messages with a ${channel.schemaEncoding} schema`);
    }
    const bytes = Buffer.from(channel.schema, "base64");
    const set = descriptor.FileDescriptorSet.decode(bytes);
    const root = protobuf.Root.fromDescriptor(set);
    const type = root.lookupType(channel.schemaName);
    return (data) =>
      type.toObject(type.decode(data), { longs: Number, bytes: Buffer, defaults: true, arrays: true });
  }
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (data) => JSON.parse(text.decode(data));
  }
  // cdr (sensor_msgs/msg/JointState): counted, not decoded.
  return () => null;
}

/**
 * Connect, subscribe to every channel as it is advertised, call onMessage(topic, channel,
 * decoded, raw) per message. Resolves to { client, ws } once open.
 */
function connect(url, onMessage, onClose, decode = true) {
  const ws = new WebSocket(url, [SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  const channels = new Map(); // subscription id -> { channel, decode }
  client.on("error", (e) => fail(`${url}: ${e?.message ?? e}`));
  client.on("advertise", (list) => {
    for (const channel of list) {
      const id = client.subscribe(channel.id);
      channels.set(id, { channel, decode: decode ? decoderFor(channel) : () => null });
    }
  });
  client.on("message", ({ subscriptionId, data }) => {
    const c = channels.get(subscriptionId);
    if (!c) fail(`message for unknown subscription ${subscriptionId}`);
    const raw = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
    onMessage(c.channel.topic, c.channel, c.decode(raw), raw);
  });
  client.on("close", () => onClose?.());
  return { client, ws };
}

/** Per-topic tallies of what a client received. */
class Received {
  constructor() {
    this.topics = {};
    this.frames = 0;
    this.firstFrameMs = null;
    this.lastFrameMs = null;
  }
  add(topic, channel, msg) {
    const t = (this.topics[topic] ??= { schema: channel.schemaName, encoding: channel.encoding, messages: [] });
    t.messages.push(msg);
    if (channel.schemaName === "foxglove.RawImage" || channel.schemaName === "foxglove.CompressedImage") {
      if (!topic.startsWith("/vservo/taught")) {
        this.frames += 1;
        const now = performance.now();
        this.firstFrameMs ??= now;
        this.lastFrameMs = now;
      }
    }
  }
}

function stampNs(ts) {
  return BigInt(ts?.seconds ?? 0) * 1000000000n + BigInt(ts?.nanos ?? 0);
}

function record(url, dir) {
  // Everything received, decoded: frames' pixels appended to one file per topic, the rest as
  // JSON (received.json).
  fs.mkdirSync(dir, { recursive: true });
  const out = { topics: {}, status: null };
  const files = new Map();
  const { client } = connect(url, (topic, channel, msg) => {
    const t = (out.topics[topic] ??= { schema: channel.schemaName, encoding: channel.encoding, messages: [] });
    if (topic === STATUS_TOPIC) {
      out.status = msg;
      for (const fd of files.values()) fs.closeSync(fd);
      fs.writeFileSync(path.join(dir, "received.json"), JSON.stringify(out));
      client.close();
      console.log(JSON.stringify({ ok: true, topics: Object.keys(out.topics).length, status: msg }));
      process.exit(0);
    }
    if (channel.schemaName === "foxglove.RawImage") {
      const file = `${topic.replaceAll("/", "_")}.bin`;
      if (!files.has(file)) files.set(file, fs.openSync(path.join(dir, file), "w"));
      fs.writeSync(files.get(file), msg.data);
      t.file = file;
      t.messages.push({ width: msg.width, height: msg.height, encoding: msg.encoding, step: msg.step,
        frame_id: msg.frame_id, stamp_ns: String(stampNs(msg.timestamp)), bytes: msg.data.length });
    } else if (channel.schemaName === "foxglove.CameraCalibration") {
      t.messages.push({ frame_id: msg.frame_id, stamp_ns: String(stampNs(msg.timestamp)),
        width: msg.width, height: msg.height, distortion_model: msg.distortion_model,
        d: msg.D, k: msg.K, r: msg.R, p: msg.P });
    } else if (channel.schemaName === "foxglove.ImageAnnotations") {
      t.messages.push({
        points: msg.points.map((p) => p.points.map((q) => [q.x, q.y])),
        texts: msg.texts.map((x) => x.text),
      });
    } else if (channel.encoding === "protobuf" || channel.encoding === "json") {
      t.messages.push(msg);
    } else {
      t.messages.push(null);
    }
  }, () => fail("the server closed before the end-of-run status"));
}

function compare(got, expected) {
  const say = (m) => fail(m);
  for (const [topic, want] of Object.entries(expected.counts)) {
    const have = got.topics[topic]?.messages.length ?? 0;
    if (have !== want) say(`${topic}: ${have} messages live, ${want} in run.mcap`);
  }
  for (const topic of Object.keys(got.topics)) {
    if (!(topic in expected.counts) && topic !== STATUS_TOPIC) say(`${topic}: live only, not in run.mcap`);
  }
  let frames = 0;
  let pixels = 0;
  for (const [topic, want] of Object.entries(expected.frames)) {
    const live = got.topics[topic];
    if (live.schema !== "foxglove.RawImage") say(`${topic}: schema ${live.schema}, expected foxglove.RawImage`);
    const haveData = fs.readFileSync(path.join(got.dir, live.file));
    const wantData = fs.readFileSync(path.join(expected.dir, want.file));
    let offset = 0;
    want.frames.forEach((w, k) => {
      const m = live.messages[k];
      const where = `${topic} frame ${k}`;
      for (const key of ["width", "height", "encoding", "step", "frame_id", "stamp_ns", "bytes"]) {
        if (m[key] !== w[key]) say(`${where}: ${key} ${m[key]} live, ${w[key]} in run.mcap`);
      }
      const a = haveData.subarray(offset, offset + w.bytes);
      const b = wantData.subarray(offset, offset + w.bytes);
      if (Buffer.compare(a, b) !== 0) say(`${where}: pixels differ from run.mcap`);
      offset += w.bytes;
      frames += 1;
      pixels += w.bytes;
    });
  }
  let points = 0;
  for (const [topic, msgs] of Object.entries(expected.annotations)) {
    const live = got.topics[topic];
    if (live.schema !== "foxglove.ImageAnnotations") say(`${topic}: schema ${live.schema}`);
    msgs.forEach((w, k) => {
      const m = live.messages[k];
      if (JSON.stringify(m.points) !== JSON.stringify(w.points)) say(`${topic} message ${k}: points differ from run.mcap`);
      if (JSON.stringify(m.texts) !== JSON.stringify(w.texts)) say(`${topic} message ${k}: texts differ from run.mcap`);
      points += w.points.flat().length;
    });
  }
  let calibrations = 0;
  for (const [topic, msgs] of Object.entries(expected.calibrations ?? {})) {
    const live = got.topics[topic];
    if (live.schema !== "foxglove.CameraCalibration") say(`${topic}: schema ${live.schema}, expected foxglove.CameraCalibration`);
    msgs.forEach((w, k) => {
      const m = live.messages[k];
      for (const key of ["frame_id", "stamp_ns", "width", "height", "distortion_model", "d", "k", "r", "p"]) {
        if (JSON.stringify(m[key]) !== JSON.stringify(w[key])) say(`${topic} message ${k}: ${key} ${JSON.stringify(m[key])} live, ${JSON.stringify(w[key])} in run.mcap`);
      }
      calibrations += 1;
    });
  }
  let json = 0;
  for (const [topic, msgs] of Object.entries(expected.json)) {
    msgs.forEach((w, k) => {
      if (JSON.stringify(got.topics[topic].messages[k]) !== JSON.stringify(w)) say(`${topic} message ${k}: JSON differs from run.mcap`);
      json += 1;
    });
  }
  console.log(JSON.stringify({ ok: true, frames, pixel_bytes: pixels, points, calibrations, json_messages: json }));
  process.exit(0);
}

function stall(url, pauseAfter) {
  const first = new Received();
  const second = new Received();
  let firstDone = false;
  let secondDone = false;
  let paused = false;
  let joinerStarted = false;
  const finish = () => {
    if (firstDone && secondDone) {
      console.log(JSON.stringify({ ok: true, stalled_frames: first.frames, joiner_frames: second.frames, joiner_topics: Object.keys(second.topics).length }));
      process.exit(0);
    }
  };
  const a = connect(url, (topic, channel) => {
    if (topic === STATUS_TOPIC) {
      firstDone = true;
      a.client.close();
      finish();
      return;
    }
    first.add(topic, channel, null);
    if (!paused && first.frames >= pauseAfter) {
      paused = true;
      a.ws.pause();
      if (!joinerStarted) {
        joinerStarted = true;
        const b = connect(url, (topic2, channel2) => {
          if (topic2 === STATUS_TOPIC) {
            secondDone = true;
            b.client.close();
            a.ws.resume();
            finish();
            return;
          }
          second.add(topic2, channel2, null);
        }, () => {
          if (!secondDone) fail("the server closed the mid-run client before the end-of-run status");
        });
      }
    }
  }, () => {
    if (!firstDone) fail("the server closed the stalled client before the end-of-run status");
  });
}

function rate(url) {
  const got = new Received();
  const { client } = connect(url, (topic, channel) => {
    if (topic === STATUS_TOPIC) {
      client.close();
      const s = (got.lastFrameMs - got.firstFrameMs) / 1000;
      console.log(JSON.stringify({ ok: true, frames: got.frames, seconds: s, fps: s > 0 ? (got.frames - 1) / s : null }));
      process.exit(0);
    }
    got.add(topic, channel, null);
  }, () => fail("closed before the end-of-run status"), false);
}

const [mode, url, arg] = process.argv.slice(2);
if (!url) fail("usage: client.mjs record URL DIR | compare RECEIVED_DIR EXPECTED_DIR | stall URL N | rate URL");
if (mode === "record") record(url, arg);
else if (mode === "compare") {
  const load = (dir, name) => ({ ...JSON.parse(fs.readFileSync(path.join(dir, name), "utf8")), dir });
  compare(load(url, "received.json"), load(arg, "expected.json"));
}
else if (mode === "stall") stall(url, Number(arg ?? 3));
else if (mode === "rate") rate(url);
else fail(`unknown mode ${mode}`);
