// A Foxglove viewer for bench/graph.py --foxglove: subscribes every channel the server
// advertises and counts what arrives until SIGTERM, then prints the counts as JSON.
//
//   node watch.mjs ws://127.0.0.1:PORT [TOPIC,TOPIC,...]   (default: every channel)
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";
import net from "node:net";
import fs from "node:fs";

const { FoxgloveClient } = wsProtocol;
const url = process.argv[2];
const only = process.argv[3] ? new Set(process.argv[3].split(",")) : null;
const { hostname, port } = new URL(url);
const counts = {};
const topicOf = new Map();
for (let i = 0; i < 600; i++) {
  const up = await new Promise((resolve) => {
    const s = net.connect(Number(port), hostname, () => (s.end(), resolve(true)));
    s.on("error", () => resolve(false));
  });
  if (up) break;
  await new Promise((r) => setTimeout(r, 100));
}
const client = new FoxgloveClient({
  ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]),
});
client.on("advertise", (channels) => {
  for (const ch of channels) {
    if (!only || only.has(ch.topic)) topicOf.set(client.subscribe(ch.id), ch.topic);
  }
});
client.on("message", ({ subscriptionId }) => {
  const t = topicOf.get(subscriptionId);
  counts[t] = (counts[t] ?? 0) + 1;
});
function report() {
  fs.writeSync(1, JSON.stringify(counts) + "\n"); // sync: a pipe's async write dies with exit
  process.exit(0);
}
process.on("SIGTERM", report);
client.on("close", report); // the bridge left first (the run ended)
