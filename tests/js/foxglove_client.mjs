// Foxglove's own client of its WebSocket protocol, for the viewer's end-to-end test:
// @foxglove/ws-protocol's FoxgloveClient over the `ws` WebSocket (Node 20 has none built in), the
// CDR decoded by @foxglove/rosmsg2-serialization from the advertised ros2msg schema alone (parsed
// by @foxglove/rosmsg), as Foxglove's apps do.
//
// usage: node foxglove_client.mjs --url ws://127.0.0.1:PORT --subprotocol NAME [--subprotocol NAME…]
//          --subscribe TOPIC [--subscribe TOPIC…] --until-topic TOPIC [--count N] [--timeout S]
//
// Prints JSON lines: {"connected": the subprotocol the server chose}, {"advertised": [channels]},
// {"subscribed": true}, then one {"topic", "log_time", "message"} per MessageData frame, and
// {"done": {topic: count}} after --count messages of --until-topic (or --timeout seconds).
// A CommonJS package to Node (its ESM build is for bundlers): its exports come as the default.
import wsProtocol from "@foxglove/ws-protocol";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const args = { subprotocol: [], subscribe: [], count: 100, timeout: 60, "connect-timeout": 20 };
for (let i = 2; i < process.argv.length; i += 2) {
  const key = process.argv[i].replace(/^--/, "");
  const value = process.argv[i + 1];
  if (Array.isArray(args[key])) args[key].push(value);
  else args[key] = typeof args[key] === "number" ? Number(value) : value;
}
const print = (line) => process.stdout.write(line + "\n");
const fail = (message) => {
  process.stderr.write(`foxglove_client: ${message}\n`);
  process.exit(1);
};
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

// Decoded messages as JSON: 64-bit integers come as BigInt, non-finite floats as their names.
function plain(value) {
  if (typeof value === "bigint") return Number.isSafeInteger(Number(value)) ? Number(value) : value.toString();
  if (typeof value === "number" && !Number.isFinite(value)) return String(value);
  if (ArrayBuffer.isView(value)) return Array.from(value, plain);
  if (Array.isArray(value)) return value.map(plain);
  if (value && typeof value === "object") return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
  return value;
}

// Connect, retrying while the server is not up yet (a refusal is final only at the deadline).
// `listen` attaches the handlers before the connection opens: the server's first messages may
// arrive in the same read as its handshake answer.
async function connect(listen) {
  const deadline = Date.now() + args["connect-timeout"] * 1000;
  for (;;) {
    const ws = new WebSocket(args.url, args.subprotocol);
    const client = new FoxgloveClient({ ws });
    listen(client);
    const outcome = await new Promise((resolve) => {
      client.on("open", () => resolve(null));
      client.on("error", (error) => resolve(error ?? new Error("WebSocket error")));
    });
    if (outcome === null) return { ws, client };
    if (Date.now() > deadline) fail(`cannot connect to ${args.url} offering ${args.subprotocol}: ${outcome.message}`);
    ws.terminate();
    await sleep(100);
  }
}

const channels = new Map();
const counts = Object.fromEntries(args.subscribe.map((t) => [t, 0]));
const readers = new Map(); // subscription id → [topic, MessageReader]
// Once finished, later frames (already read in the same chunk) are not counted or printed.
let stopped = false;
let resolveFinished;
const finished = new Promise((resolve) => (resolveFinished = resolve));
const finish = () => {
  stopped = true;
  resolveFinished();
};
let advertisedAll;
const allAdvertised = new Promise((resolve) => (advertisedAll = resolve));

const { ws, client } = await connect((client) => {
  channels.clear(); // a failed attempt's, if any
  client.on("advertise", (list) => {
    for (const channel of list) channels.set(channel.id, channel);
    const topics = new Set([...channels.values()].map((c) => c.topic));
    if (args.subscribe.every((t) => topics.has(t))) advertisedAll();
  });
  client.on("message", onMessage);
});
if (!args.subprotocol.includes(ws.protocol)) fail(`server chose ${ws.protocol}, offered ${args.subprotocol}`);
print(JSON.stringify({ connected: ws.protocol }));

function onMessage({ subscriptionId, timestamp, data }) {
  if (stopped) return;
  const entry = readers.get(subscriptionId);
  if (!entry) fail(`a message for subscription ${subscriptionId}, never made`);
  const [topic, reader] = entry;
  const message = reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  counts[topic] += 1;
  // The log time as its exact digits (a u64 nanosecond count exceeds a double's integers).
  print(`{"topic":${JSON.stringify(topic)},"log_time":${timestamp.toString()},"message":${JSON.stringify(plain(message))}}`);
  if (counts[args["until-topic"]] >= args.count) finish();
}
client.on("error", (error) => fail(`client error: ${error?.message ?? error}`));
client.on("close", () => finish());

const stop = setTimeout(() => finish(), args.timeout * 1000);
await Promise.race([allAdvertised, sleep(args.timeout * 1000)]);
await sleep(300); // the rest of a batched advertisement
print(JSON.stringify({ advertised: [...channels.values()] }));

const byTopic = new Map([...channels.values()].map((c) => [c.topic, c]));
for (const topic of args.subscribe) {
  const channel = byTopic.get(topic);
  if (!channel) fail(`${topic} was not advertised`);
  if (channel.encoding !== "cdr" || channel.schemaEncoding !== "ros2msg") {
    fail(`${topic}: encoding ${channel.encoding}/${channel.schemaEncoding}`);
  }
  const reader = new MessageReader(parse(channel.schema, { ros2: true }));
  readers.set(client.subscribe(channel.id), [topic, reader]);
}
print(JSON.stringify({ subscribed: true }));

await finished;
clearTimeout(stop);
print(JSON.stringify({ done: counts }));
client.close();
process.exit(0);
