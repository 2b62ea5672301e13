// Reads an MCAP file with Foxglove's TypeScript reader (@mcap/core, decoders from @mcap/support)
// through its summary and indexes, CRCs checked; prints one JSON line per message (topic, times,
// schema) in log-time order. Exits 1 with the reader's error on a file it rejects.
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";

const path = process.argv[2];
const file = await open(path, "r");
const size = BigInt((await file.stat()).size);
const readable = {
  size: async () => size,
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    const { bytesRead } = await file.read(buf, 0, Number(length), Number(offset));
    if (bytesRead !== Number(length)) throw new Error(`short read at ${offset}`);
    return buf;
  },
};
try {
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: await loadDecompressHandlers() });
  if (reader.header.profile !== "ros2") throw new Error(`profile ${reader.header.profile}`);
  const lines = [];
  for await (const m of reader.readMessages({ validateCrcs: true })) {
    const channel = reader.channelsById.get(m.channelId);
    const schema = reader.schemasById.get(channel.schemaId);
    if (m.data[0] !== 0 || m.data[1] !== 1) throw new Error(`${channel.topic}: payload is not little-endian CDR`);
    lines.push(JSON.stringify({ topic: channel.topic, log_time: m.logTime.toString(), publish_time: m.publishTime.toString(), schema: schema.name }));
  }
  const count = reader.statistics ? Number(reader.statistics.messageCount) : lines.length;
  if (count !== lines.length) throw new Error(`read ${lines.length} messages, statistics say ${count}`);
  process.stdout.write(lines.join("\n") + (lines.length ? "\n" : ""));
} catch (e) {
  console.error(`${path}: ${e.stack ?? e}`);
  process.exit(1);
} finally {
  await file.close();
}
