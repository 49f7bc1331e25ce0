// Bench of the live view (not a test): at 100 Hz strain with one client, the time from a strain
// frame's arrival (its host receive time) to its bytes written to the client's socket, and the
// CPU of the server's thread, beside `clf-rig infer` without `--live`, in the same run.
//
// One virtual rig (`clf-rig sim --strain-rate-hz 100`, seed 3, cv3) feeds two `infer` runs of
// the same length one after the other (the simulated interrogator serves one client at a
// time): first without `--live`, then with `--live` and one client (Foxglove's own
// `FoxgloveClient`) subscribed to every topic and decoding every message from the advertised
// schemas. Printed for both: frames seen, estimates, cascade latency p50/p99 and the whole
// process's CPU (from /proc); for the live run also the server's figures from infer's summary
// (frame in to socket p50/p99/max, server thread CPU as % of a core). Targets: p99 <= 2 ms,
// server CPU <= 5 % of a core.
//
// Run from the repository root, under the bench lock, with a release build:
//   flock /tmp/clf-bench.lock bash -c 'cargo build --release -p clf-rig && node tests/live/bench.cjs'
// Options: --bin PATH (default target/release/clf-rig), --seconds S (30).
"use strict";

const { spawn } = require("node:child_process");
const fs = require("node:fs");
const path = require("node:path");
const readline = require("node:readline");
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const { parse: parseMsgDef } = require("@foxglove/rosmsg");

const ROOT = path.resolve(__dirname, "..", "..");
const arg = (name, dflt) => {
  const i = process.argv.indexOf(name);
  return i > 0 ? process.argv[i + 1] : dflt;
};
const BIN = path.resolve(arg("--bin", path.join(ROOT, "target", "release", "clf-rig")));
const SECONDS = Number(arg("--seconds", "30"));
const MODEL = path.join(ROOT, "models", "default");
const TICK = 100; // clock ticks per second of /proc/<pid>/stat (Linux default)

function start(args) {
  const child = spawn(BIN, args, { stdio: ["ignore", "pipe", "pipe"] });
  child.err = "";
  child.stderr.on("data", (d) => { child.err += d.toString(); });
  child.exited = new Promise((r) => child.on("exit", (code) => r(code)));
  return child;
}

function cpuSeconds(pid) {
  try {
    const f = fs.readFileSync(`/proc/${pid}/stat`, "utf8").split(") ")[1].split(" ");
    return (Number(f[11]) + Number(f[12])) / TICK; // utime + stime
  } catch {
    return null;
  }
}

async function runInfer(ep, live) {
  const args = ["infer", "--model", MODEL, "--odisi", ep.odisi, "--sim-control", ep.control, "--sim-token", ep.token, "--duration", String(SECONDS)];
  if (live) args.push("--live", "127.0.0.1:0");
  const p = start(args);
  p.stdout.resume();
  let cpu = null;
  const poll = setInterval(() => { cpu = cpuSeconds(p.pid) ?? cpu; }, 200);
  let client = null;
  let decoded = 0;
  if (live) {
    for (let i = 0; i < 300 && !/live view: ws:\/\//.test(p.err); i++) await new Promise((r) => setTimeout(r, 50));
    const url = /live view: (ws:\/\/[0-9.]+:\d+)/.exec(p.err)[1];
    client = new FoxgloveClient({ ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]) });
    const readers = new Map();
    client.on("advertise", (chs) => {
      for (const ch of chs) readers.set(client.subscribe(ch.id), new MessageReader(parseMsgDef(ch.schema, { ros2: true })));
    });
    client.on("message", ({ subscriptionId, data }) => {
      readers.get(subscriptionId).readMessage(data);
      decoded++;
    });
  }
  const code = await p.exited;
  clearInterval(poll);
  if (client) client.close();
  if (code !== 0) throw new Error(`infer exited ${code}:\n${p.err}`);
  const s = p.err;
  const num = (re) => { const m = re.exec(s); return m ? m.slice(1).map(Number) : null; };
  return {
    est: num(/frames seen (\d+), estimates (\d+)/),
    cascade: num(/cascade latency µs: p50 ([\d.]+), p90 ([\d.]+), p99 ([\d.]+)/),
    frameToSocket: num(/strain frame in to socket µs: p50 ([\d.]+), p99 ([\d.]+), max ([\d.]+)/),
    serverCpu: num(/server thread CPU ([\d.]+) s/),
    sent: num(/client [0-9.:]+: sent (\d+), dropped (\d+)/),
    cpu,
    decoded,
  };
}

(async () => {
  if (!fs.existsSync(BIN)) throw new Error(`no ${BIN} (cargo build --release -p clf-rig)`);
  const sim = start(["sim", "--seed", "3", "--test", "cv3", "--strain-rate-hz", "100"]);
  const ep = await new Promise((resolve, reject) => {
    readline.createInterface({ input: sim.stdout }).once("line", (l) => resolve(JSON.parse(l)));
    sim.once("exit", () => reject(new Error(sim.err)));
  });
  try {
    const base = await runInfer(ep, false);
    const live = await runInfer(ep, true);
    const pct = (x) => (x === null ? "-" : `${((100 * x) / SECONDS).toFixed(2)} %`);
    const f = (v, i) => (v ? v[i].toFixed(1) : "-");
    console.log(`live view bench: ${SECONDS} s at 100 Hz strain, ${BIN}`);
    console.log("| run | frames | estimates | cascade p50 µs | cascade p99 µs | infer process CPU | frame in to socket p50 / p99 / max µs | server thread CPU | client sent / dropped / decoded |");
    console.log("|---|---|---|---|---|---|---|---|---|");
    for (const [name, r] of [["infer", base], ["infer --live, 1 client", live]]) {
      const fts = r.frameToSocket ? `${f(r.frameToSocket, 0)} / ${f(r.frameToSocket, 1)} / ${f(r.frameToSocket, 2)}` : "-";
      const server = r.serverCpu ? `${r.serverCpu[0].toFixed(3)} s (${pct(r.serverCpu[0])} of a core)` : "-";
      const client = r.sent ? `${r.sent[0]} / ${r.sent[1]} / ${r.decoded}` : "-";
      console.log(`| ${name} | ${r.est?.[0]} | ${r.est?.[1]} | ${f(r.cascade, 0)} | ${f(r.cascade, 2)} | ${pct(r.cpu)} | ${fts} | ${server} | ${client} |`);
    }
    const p99 = live.frameToSocket?.[1];
    const cpu = live.serverCpu ? (100 * live.serverCpu[0]) / SECONDS : null;
    console.log(`targets: frame in to socket p99 ${p99} µs (<= 2000: ${p99 <= 2000 ? "met" : "NOT met"}), server CPU ${cpu?.toFixed(2)} % of a core (<= 5: ${cpu <= 5 ? "met" : "NOT met"})`);
  } finally {
    sim.kill("SIGINT");
    await sim.exited;
  }
})().catch((e) => { console.error(e.message); process.exit(1); });
