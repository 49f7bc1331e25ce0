// clf-rig's live view seen by an independent client: Foxglove's own `FoxgloveClient`
// (@foxglove/ws-protocol) and ROS 2 CDR reader (@foxglove/rosmsg2-serialization, schemas parsed
// by @foxglove/rosmsg), against `clf-rig infer --live` on the virtual rig (`clf-rig sim`).
//
// 1. Decode from the advertised schemas alone and compare with infer's JSON lines (same
//    sequence numbers / frame times), while a second client subscribes and never reads: the
//    stalled client's drops are counted in infer's summary, the healthy one loses nothing, and
//    the estimator's frame count and latency percentiles match a run without the live view.
// 2. `--live` without an address listens on loopback only (the listening socket in
//    /proc/net/tcp*).
// 3. `replay --live --speed X` serves a recording at X times its pace: the recorded messages
//    and the estimates, shapes and scenes made from it, decoded from the advertised schemas.
// 4. `record --infer --live` serves every stream it records, with the estimates, shapes and
//    scenes, while the protocol runs (one repetition of cv3 on the in-process virtual rig).
//
// Environment: CLF_RIG (the binary; default target/debug/clf-rig), LIVE_SECONDS (30).
"use strict";

const { test, before, after } = require("node:test");
const assert = require("node:assert/strict");
const { spawn } = require("node:child_process");
const fs = require("node:fs");
const path = require("node:path");
const readline = require("node:readline");
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const { parse: parseMsgDef } = require("@foxglove/rosmsg");

const ROOT = path.resolve(__dirname, "..", "..");
const BIN = process.env.CLF_RIG || path.join(ROOT, "target", "debug", "clf-rig");
const MODEL = path.join(ROOT, "models", "default");
const SECONDS = Number(process.env.LIVE_SECONDS || 30);

const children = [];

function start(args, name) {
  const child = spawn(BIN, args, { stdio: ["ignore", "pipe", "pipe"] });
  child.name = name;
  child.stderrText = "";
  child.stdoutText = "";
  if (name === "record") child.stdout.on("data", (d) => { child.stdoutText += d.toString(); });
  child.stderr.on("data", (d) => {
    child.stderrText += d.toString();
  });
  child.exited = new Promise((resolve) => child.on("exit", (code, signal) => resolve({ code, signal })));
  children.push(child);
  return child;
}

async function waitFor(predicate, what, timeoutMs = 60000) {
  const t0 = Date.now();
  for (;;) {
    const v = predicate();
    if (v) return v;
    if (Date.now() - t0 > timeoutMs) throw new Error(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

let endpoints;

before(async () => {
  assert.ok(fs.existsSync(BIN), `no clf-rig binary at ${BIN} (cargo build -p clf-rig)`);
  const sim = start(["sim", "--seed", "3", "--test", "cv3"], "sim");
  const lines = readline.createInterface({ input: sim.stdout });
  endpoints = await new Promise((resolve, reject) => {
    lines.once("line", (l) => resolve(JSON.parse(l)));
    sim.once("exit", () => reject(new Error(`sim exited: ${sim.stderrText}`)));
  });
});

after(async () => {
  for (const c of children) {
    if (c.exitCode === null && c.signalCode === null) c.kill("SIGTERM");
  }
  await Promise.all(children.map((c) => c.exited));
});

// Runs infer for `seconds`; resolves with its JSON lines (by sequence), raw times and summary.
function runInfer(extraArgs, seconds) {
  const infer = start(
    [
      "infer",
      "--model", MODEL,
      "--odisi", endpoints.odisi,
      "--sim-control", endpoints.control,
      "--sim-token", endpoints.token,
      "--duration", String(seconds),
      ...extraArgs,
    ],
    "infer",
  );
  const bySequence = new Map();
  const rl = readline.createInterface({ input: infer.stdout });
  rl.on("line", (l) => {
    const j = JSON.parse(l);
    // u64 nanoseconds do not fit a double: take the digits from the text.
    j.time_ns = BigInt(/"time_ns":(\d+)/.exec(l)[1]);
    bySequence.set(j.sequence, j);
  });
  const done = infer.exited.then((r) => ({ ...r, lines: bySequence, summary: infer.stderrText }));
  return { infer, lines: bySequence, done };
}

function liveUrl(infer) {
  const m = /live view: (ws:\/\/[0-9.]+:\d+)/.exec(infer.stderrText);
  return m && m[1];
}

function summaryNumbers(summary) {
  const est = /frames seen (\d+), estimates (\d+).*dropped \(newest-only, sequence gaps\) (\d+)/.exec(summary);
  const lat = /cascade latency µs: p50 ([\d.]+), p90 ([\d.]+), p99 ([\d.]+)/.exec(summary);
  assert.ok(est && lat, `no estimate counts or latencies in the summary:\n${summary}`);
  return { frames: Number(est[1]), estimates: Number(est[2]), dropped: Number(est[3]), p50: Number(lat[1]), p90: Number(lat[2]), p99: Number(lat[3]) };
}

function clientLines(summary) {
  const out = [];
  const re = /client ([0-9.]+:\d+): sent (\d+), dropped (\d+)/g;
  let m;
  while ((m = re.exec(summary))) out.push({ addr: m[1], sent: Number(m[2]), dropped: Number(m[3]) });
  return out;
}

// A client that subscribes to every channel and then stops reading its socket.
function stalledClient(url) {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
    ws.on("error", reject);
    ws.on("message", (data, isBinary) => {
      if (isBinary) return;
      const msg = JSON.parse(data.toString());
      if (msg.op !== "advertise") return;
      ws.send(JSON.stringify({
        op: "subscribe",
        subscriptions: msg.channels.map((c, i) => ({ id: 100 + i, channelId: c.id })),
      }));
      // Never read again: the kernel buffers fill, then the server's queue for this client.
      setTimeout(() => {
        ws._socket.pause();
        resolve({ ws, port: ws._socket.localPort });
      }, 100);
    });
  });
}

// The healthy client: FoxgloveClient, decoding with readers built from the advertised schemas.
function decodingClient(url, topics) {
  const client = new FoxgloveClient({ ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]) });
  const state = { advertised: new Map(), bySubscription: new Map(), decoded: new Map(), errors: [] };
  for (const t of topics) state.decoded.set(t, []);
  client.on("advertise", (channels) => {
    for (const ch of channels) {
      state.advertised.set(ch.topic, ch);
      if (!topics.includes(ch.topic)) continue;
      assert.equal(ch.encoding, "cdr");
      assert.equal(ch.schemaEncoding, "ros2msg");
      const reader = new MessageReader(parseMsgDef(ch.schema, { ros2: true }));
      const id = client.subscribe(ch.id);
      state.bySubscription.set(id, { topic: ch.topic, reader });
    }
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const sub = state.bySubscription.get(subscriptionId);
    if (!sub) return;
    try {
      state.decoded.get(sub.topic).push({ timestamp, msg: sub.reader.readMessage(data) });
    } catch (e) {
      state.errors.push(`${sub.topic}: ${e}`);
    }
  });
  client.on("error", (e) => state.errors.push(String(e)));
  state.client = client;
  return state;
}

const close = (a, b, tol) => (a === null || a === undefined ? Number.isNaN(b) : Math.abs(a - b) <= tol * Math.max(1, Math.abs(a)));

test("live topics decode from the advertised schemas alone and match infer's JSON lines", async () => {
  const seconds = Math.min(SECONDS, 10);
  const run = runInfer(["--live", "127.0.0.1:0"], seconds);
  const url = await waitFor(() => liveUrl(run.infer), "the live view's address");
  const topics = ["/clf/estimate", "/odisi/strain", "/clf/shape", "/clf/scene"];
  const healthy = decodingClient(url, topics);
  const res = await run.done;
  assert.equal(res.code, 0, res.summary);
  assert.deepEqual(healthy.errors, []);
  healthy.client.close();

  // Advertised: the recording's topics and types.
  assert.equal(healthy.advertised.get("/odisi/strain").schemaName, "clf_msgs/msg/StrainFrame");
  assert.equal(healthy.advertised.get("/clf/estimate").schemaName, "clf_msgs/msg/ContactEstimate");
  assert.equal(healthy.advertised.get("/clf/shape").schemaName, "clf_msgs/msg/Shape");
  assert.equal(healthy.advertised.get("/sim/truth").schemaName, "clf_msgs/msg/ContactTruth");
  assert.equal(healthy.advertised.get("/clf/scene").schemaName, "visualization_msgs/msg/MarkerArray");

  const lines = res.lines;
  const byTime = new Map([...lines.values()].map((l) => [l.time_ns, l]));
  const strain = healthy.decoded.get("/odisi/strain");
  const estimates = healthy.decoded.get("/clf/estimate");
  const shapes = healthy.decoded.get("/clf/shape");
  const minimum = seconds * 20; // the rig streams 100 Hz; at least a fifth must have arrived
  assert.ok(strain.length >= minimum && estimates.length >= minimum && shapes.length >= minimum,
    `too few messages: strain ${strain.length}, estimate ${estimates.length}, shape ${shapes.length}`);

  for (const { timestamp, msg } of strain) {
    const line = lines.get(msg.sequence);
    assert.ok(line, `strain frame ${msg.sequence} has no JSON line`);
    assert.equal(msg.host_time_ns, line.time_ns);
    assert.equal(timestamp, msg.host_time_ns, "message-data time is the MCAP log time");
    assert.equal(msg.strain.length, 263);
    assert.equal(msg.channel, 1);
    assert.equal(line.nan_gauges, msg.strain.filter((v) => Number.isNaN(v)).length);
  }
  for (const { msg } of estimates) {
    const line = byTime.get(msg.frame_host_time_ns);
    assert.ok(line, `estimate of frame time ${msg.frame_host_time_ns} has no JSON line`);
    assert.ok(close(line.contact_probability, msg.contact_probability, 1e-12));
    assert.equal(msg.contact, line.contact);
    assert.ok(close(line.location_mm, msg.location_mm, 1e-12), `${line.location_mm} vs ${msg.location_mm}`);
    assert.ok(close(line.refined_location_mm, msg.refined_location_mm, 1e-12));
    assert.ok(close(line.force_n, msg.force_n, 1e-12));
    assert.equal(msg.force_distribution.length, line.contact && !line.regressor_skipped ? 64 : 0);
  }
  for (const { msg } of shapes) {
    const line = lines.get(msg.sequence);
    assert.ok(line, `shape of frame ${msg.sequence} has no JSON line`);
    assert.equal(msg.frame_host_time_ns, line.time_ns);
    assert.equal(msg.s_mm.length, msg.x_mm.length);
    assert.equal(msg.s_mm[0], 0);
    assert.ok(Math.abs(msg.s_mm[msg.s_mm.length - 1] - 170) < 1e-3);
    const n = msg.x_mm.length;
    assert.ok(Math.abs(msg.x_mm[n - 1] - msg.tip_x_mm) < 1e-3 && Math.abs(msg.y_mm[n - 1] - msg.tip_y_mm) < 1e-3);
    // Consecutive points are at most their arc-length step apart (an arc is never longer
    // than its chord... the other way round).
    for (let i = 1; i < n; i++) {
      const chord = Math.hypot(msg.x_mm[i] - msg.x_mm[i - 1], msg.y_mm[i] - msg.y_mm[i - 1]);
      assert.ok(chord <= msg.s_mm[i] - msg.s_mm[i - 1] + 1e-3);
    }
    assert.equal(Number.isNaN(msg.contact_s_mm), !line.contact || line.location_mm === null);
  }
  // The 3D scene: drawn from the shape of the same moment, in metres, in the base frame.
  const scenes = healthy.decoded.get("/clf/scene");
  assert.ok(scenes.length >= minimum, `too few scenes: ${scenes.length}`);
  const shapeByTime = new Map(shapes.map(({ msg }) => [String(msg.host_time_ns), msg]));
  let matched = 0;
  for (const { msg } of scenes) {
    const m = msg.markers;
    assert.equal(m[0].action, 3, "the first marker deletes the previous scene");
    const backbone = m.find((k) => k.ns === "backbone");
    assert.ok(backbone && backbone.type === 4 && backbone.header.frame_id === "clf_base");
    const stamp = BigInt(backbone.header.stamp.sec) * 1000000000n + BigInt(backbone.header.stamp.nanosec);
    const shape = shapeByTime.get(String(stamp));
    if (!shape) continue; // its shape was not among the ones decoded
    matched++;
    // Every step-th point of the shape (at most 64), then its tip.
    const n = shape.x_mm.length;
    const step = Math.max(1, Math.ceil(n / 64));
    const idx = [];
    for (let i = 0; i < n; i += step) idx.push(i);
    if ((n - 1) % step !== 0) idx.push(n - 1);
    assert.equal(backbone.points.length, idx.length);
    backbone.points.forEach((p, k) => {
      const i = idx[k];
      assert.ok(Math.abs(p.x * 1000 - shape.x_mm[i]) < 1e-3 && Math.abs(p.y * 1000 - shape.y_mm[i]) < 1e-3 && p.z === 0);
    });
    assert.equal(m.some((k) => k.ns === "probe"), !Number.isNaN(shape.contact_s_mm));
  }
  assert.ok(matched >= minimum, `only ${matched} scenes matched a shape`);
  const clients = clientLines(res.summary);
  assert.equal(clients.length, 1, res.summary);
  assert.equal(clients[0].dropped, 0, res.summary);
  assert.equal(clients[0].sent, strain.length + estimates.length + shapes.length + scenes.length, "every frame sent was decoded");
});

test("a stalled client loses messages, counted, and the estimator does not notice", async () => {
  // Baseline: the same run without a live view.
  const base = await runInfer([], SECONDS).done;
  assert.equal(base.code, 0, base.summary);
  const b = summaryNumbers(base.summary);

  const run = runInfer(["--live", "127.0.0.1:0"], SECONDS);
  const url = await waitFor(() => liveUrl(run.infer), "the live view's address");
  const stalled = await stalledClient(url);
  const res = await run.done;
  assert.equal(res.code, 0, res.summary);
  stalled.ws.terminate();
  if (process.env.LIVE_VERBOSE) console.log(base.summary, res.summary);

  const clients = clientLines(res.summary);
  assert.equal(clients.length, 1, res.summary);
  assert.equal(Number(clients[0].addr.split(":")[1]), stalled.port);
  assert.ok(clients[0].dropped > 0, `the stalled client shows no drops:\n${res.summary}`);

  // Same frame rate, latency percentiles within noise. On a busy machine the estimator misses
  // frames in both runs (newest-only): the noise allowed is 5 % or twice the baseline's share
  // of missed frames. A server that held the estimator up would stop it outright once the
  // stalled client's socket filled.
  const l = summaryNumbers(res.summary);
  const rate = (x) => x.estimates / SECONDS;
  const noise = Math.max(0.05, (2 * b.dropped) / (b.estimates + b.dropped));
  assert.ok(Math.abs(rate(l) - rate(b)) <= noise * rate(b), `estimates ${l.estimates} with the stalled client vs ${b.estimates} without a live view`);
  for (const q of ["p50", "p90"]) {
    assert.ok(l[q] <= b[q] * 1.5 + 100, `${q} ${l[q]} µs with the stalled client vs ${b[q]} µs without`);
  }
  assert.ok(l.p99 <= b.p99 * 2 + 500, `p99 ${l.p99} µs with the stalled client vs ${b.p99} µs without`);
});

test("replay --live --speed serves a recording at its pace, with its shapes and scenes", async () => {
  // Slow enough that the replay without pacing (a few s in a debug build) could not pass.
  const speed = 1.5;
  const file = path.join(ROOT, "tests", "fixtures", "recordings", "cv3.mcap");
  const replay = start(["replay", file, "--model", MODEL, "--json", "--live", "127.0.0.1:0", "--speed", String(speed)], "replay");
  let out = "";
  replay.stdout.on("data", (d) => { out += d.toString(); });
  const t0 = Date.now();
  const url = await waitFor(() => liveUrl(replay), "the replay's live address");
  const topics = ["/odisi/strain", "/clf/shape", "/clf/scene", "/gauge/force", "/clf/estimate"];
  const client = decodingClient(url, topics);
  const res = await replay.exited;
  const wall = (Date.now() - t0) / 1000;
  client.client.close();
  assert.equal(res.code, 0, replay.stderrText);
  assert.deepEqual(client.errors, []);
  const report = JSON.parse(out);
  for (const [topic, type] of [["/gauge/force", "clf_msgs/msg/Force"], ["/actuator/state", "clf_msgs/msg/ActuatorState"], ["/sim/truth", "clf_msgs/msg/ContactTruth"], ["/clf/scene", "visualization_msgs/msg/MarkerArray"]]) {
    assert.equal(client.advertised.get(topic)?.schemaName, type, topic);
  }
  const strain = client.decoded.get("/odisi/strain");
  const shapes = client.decoded.get("/clf/shape");
  const scenes = client.decoded.get("/clf/scene");
  const force = client.decoded.get("/gauge/force");
  // Connected after the first few frames at most; nothing is lost after that.
  assert.ok(strain.length >= 0.8 * report.strain_frames, `${strain.length} of ${report.strain_frames} strain frames`);
  assert.ok(force.length > 0, "no force message");
  assert.ok(shapes.length >= 0.8 * report.shapes, `${shapes.length} of ${report.shapes} shapes`);
  // One scene per shape, at the shape's time, from the moment both subscriptions are in place
  // (the client subscribes channel by channel) to the end (the server delivers its queues
  // before it closes).
  assert.ok(scenes.length > 0, "no scene");
  const since = [shapes[0].timestamp, scenes[0].timestamp].reduce((a, b) => (a > b ? a : b));
  const times = (xs) => xs.filter(({ timestamp }) => timestamp >= since).map(({ timestamp }) => String(timestamp));
  assert.deepEqual(times(scenes), times(shapes), "the scenes' times are the shapes' times");
  assert.ok(times(shapes).length >= 0.8 * report.shapes, `${times(shapes).length} of ${report.shapes} shapes with both subscriptions`);
  // At its pace: the frames received span this much recorded time, the run took at least
  // that over the speed.
  const span = Number(strain[strain.length - 1].msg.host_time_ns - strain[0].msg.host_time_ns) / 1e9;
  assert.ok(span > 5, `${span} s of recording`);
  assert.ok(wall >= 0.95 * span / speed, `${wall} s for ${span} s of recording at ${speed}x`);
  // Each shape belongs to a frame of the recording, and keeps its time base.
  const frames = new Map(strain.map(({ msg }) => [msg.sequence, msg]));
  for (const { msg } of shapes) {
    const f = frames.get(msg.sequence);
    if (!f) continue;
    assert.equal(String(msg.frame_host_time_ns), String(f.host_time_ns));
    assert.equal(String(msg.host_time_ns), String(f.host_time_ns));
  }
  assert.match(replay.stderrText, /live view ws:\/\/127\.0\.0\.1:\d+: 1 clients/);
});

test("record --infer --live serves the recording's streams with the estimates and shapes", async () => {
  const out = fs.mkdtempSync(path.join(require("node:os").tmpdir(), "clf-live-record-"));
  const rec = start(["record", "--config", path.join(ROOT, "scripts", "demo-rig.toml"), "--test", "cv3", "--out", out, "--quiet", "--force", "--infer", MODEL, "--live", "127.0.0.1:0"], "record");
  const url = await waitFor(() => liveUrl(rec), "record's live address", 120000);
  const topics = ["/odisi/strain", "/actuator/state", "/gauge/force", "/protocol/event", "/sim/truth", "/clf/estimate", "/clf/shape", "/clf/scene"];
  const client = decodingClient(url, topics);
  const res = await rec.exited;
  client.client.close();
  try {
    assert.equal(res.code, 0, rec.stdoutText + rec.stderrText);
    assert.deepEqual(client.errors, []);
    for (const t of topics) assert.ok(client.decoded.get(t).length > 0, `nothing on ${t}`);
    // The protocol's own events arrive, and the shapes come from the frames served.
    const events = client.decoded.get("/protocol/event").map(({ msg }) => msg.event);
    assert.ok(events.length >= 2, events.join(", "));
    const seqs = new Set(client.decoded.get("/odisi/strain").map(({ msg }) => msg.sequence));
    const shapes = client.decoded.get("/clf/shape");
    assert.ok(shapes.filter(({ msg }) => seqs.has(msg.sequence)).length >= 0.9 * shapes.length);
    assert.match(rec.stderrText, /shape from strain: \d+ shapes \(0 refused\); tip error against the rig's true tip mm: mean/);
    assert.match(rec.stderrText, /live view ws:\/\/127\.0\.0\.1:\d+: 1 clients/);
  } finally {
    fs.rmSync(out, { recursive: true, force: true });
  }
});

function listeners(port) {
  const out = [];
  for (const file of ["/proc/net/tcp", "/proc/net/tcp6"]) {
    if (!fs.existsSync(file)) continue;
    for (const row of fs.readFileSync(file, "utf8").split("\n").slice(1)) {
      const f = row.trim().split(/\s+/);
      if (f.length < 4 || f[3] !== "0A") continue; // LISTEN
      const [addr, p] = f[1].split(":");
      if (parseInt(p, 16) === port) out.push({ file, addr });
    }
  }
  return out;
}

test("--live without an address listens on 127.0.0.1:8765 only", { skip: !fs.existsSync("/proc/net/tcp") && "needs /proc/net/tcp" }, async () => {
  assert.deepEqual(listeners(8765), [], "port 8765 is already taken on this machine");
  const run = runInfer(["--live"], 8);
  const url = await waitFor(() => liveUrl(run.infer), "the live view's address");
  assert.equal(url, "ws://127.0.0.1:8765");
  const socks = listeners(8765);
  // 0100007F is 127.0.0.1 in /proc's byte order; any other address (0.0.0.0, ::) is wrong.
  assert.deepEqual(socks, [{ file: "/proc/net/tcp", addr: "0100007F" }]);
  const res = await run.done;
  assert.equal(res.code, 0, res.summary);
});
