// A Foxglove WebSocket client built on the official libraries (@foxglove/ws-protocol for the
// protocol, @foxglove/rosmsg + @foxglove/rosmsg2-serialization to decode the ROS 2 CDR as
// Foxglove does), run by tests/fsm_bringup/test_foxglove.py against a live graph.
//
//   node client.mjs ws://127.0.0.1:PORT /fsm/controller
//
// It subscribes, decodes, reads a parameter, sets it, sends a refused value, an unknown
// parameter and a wrong type, checks the loop still runs, and prints one JSON object.
import wsProtocol from "@foxglove/ws-protocol"; // CommonJS: named exports via the default
import rosmsg from "@foxglove/rosmsg";
import serialization from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";
import net from "node:net";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = serialization;

const [url, target] = process.argv.slice(2);
const SUBSCRIBE = ["/fsm/measured", "/fsm/command", "/fsm/controller/mode", "/diagnostics"];
const param = `${target}.pid.p`;
const out = { channels: [], decoded: {}, statuses: [], values: {} };
// The server binds its port a moment after the bridge logs that it is ready: wait for it.
const { hostname, port } = new URL(url);
for (let i = 0; ; i++) {
  const up = await new Promise((resolve) => {
    const s = net.connect(Number(port), hostname, () => (s.end(), resolve(true)));
    s.on("error", () => resolve(false));
  });
  if (up) break;
  if (i > 150) {
    console.log(JSON.stringify({ error: `nothing listens on ${url}` }));
    process.exit(1);
  }
  await new Promise((r) => setTimeout(r, 100));
}
// foxglove-sdk servers speak the v1 protocol under the name foxglove.sdk.v1; the Foxglove app
// offers both names, and so does this client (ws-protocol 0.8 names it foxglove.websocket.v1).
const client = new FoxgloveClient({
  ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]),
});
const readers = new Map(); // subscription id -> [topic, MessageReader]
const waiters = [];

function fail(text) {
  out.error = text;
  console.log(JSON.stringify(out));
  process.exit(1);
}
setTimeout(() => fail("timed out"), 90_000);

function until(what, cond, timeoutMs = 30_000) {
  return new Promise((resolve, reject) => {
    const t0 = Date.now();
    const check = () => {
      if (cond()) return resolve();
      if (Date.now() - t0 > timeoutMs) return reject(new Error(`timed out waiting for ${what}`));
      setTimeout(check, 20);
    };
    check();
  });
}

client.on("error", (e) => fail(`websocket error: ${e}`));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    out.channels.push({ topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName });
    if (SUBSCRIBE.includes(ch.topic)) {
      const reader = new MessageReader(parse(ch.schema, { ros2: true }));
      readers.set(client.subscribe(ch.id), [ch.topic, reader]);
    }
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const [topic, reader] = readers.get(subscriptionId);
  const msg = reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  const d = (out.decoded[topic] ??= { count: 0, first: null, last: null, log_times: [] });
  d.count += 1;
  d.first ??= msg;
  d.last = msg;
  if (d.log_times.length < 5) d.log_times.push(timestamp.toString());
});
client.on("status", (s) => out.statuses.push({ level: s.level, message: s.message }));
client.on("parameterValues", ({ parameters, id }) => {
  out.values[id ?? "update"] = parameters.map((p) => ({ name: p.name, value: p.value }));
});

const count = (topic) => out.decoded[topic]?.count ?? 0;
const valueOf = (id) => out.values[id]?.find((p) => p.name === param)?.value;

try {
  await until("measured messages", () => count("/fsm/measured") >= 10);
  client.getParameters([param], "get");
  await until("the parameter", () => valueOf("get") !== undefined);
  client.getParameters([], "all");
  await until("all parameters", () => out.values.all !== undefined);
  client.setParameters([{ name: param, value: 120.5 }], "set");
  await until("the set value", () => valueOf("set") !== undefined);
  let n = out.statuses.length;
  client.setParameters([{ name: param, value: -1.0 }], "refused");
  await until("the refusal", () => out.statuses.length > n);
  n = out.statuses.length;
  client.setParameters([{ name: `${target}.no_such_gain`, value: 1.0 }], "unknown");
  await until("the unknown-parameter error", () => out.statuses.length > n);
  n = out.statuses.length;
  client.setParameters([{ name: param, value: "fast" }], "wrongtype");
  await until("the wrong-type error", () => out.statuses.length > n);
  client.getParameters([param], "after");
  await until("the value after the bad requests", () => valueOf("after") !== undefined);
  // every subscribed topic, not only what came during the requests (diagnostics are ~1 Hz)
  for (const topic of SUBSCRIBE) await until(`a message on ${topic}`, () => count(topic) >= 1);
  const before = count("/fsm/measured");
  await until("the loop to keep running", () => count("/fsm/measured") >= before + 10);
} catch (e) {
  fail(String(e));
}
out.value_get = valueOf("get");
out.value_set = valueOf("set");
out.value_after = valueOf("after");
out.n_all = out.values.all.length;
client.close();
console.log(JSON.stringify(out, (_k, v) => (typeof v === "bigint" ? v.toString() : v)));
process.exit(0);
