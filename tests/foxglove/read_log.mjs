// Read a gaitsync MCAP log with Foxglove's own libraries and print what it sees as JSON:
// the channels with their schema encodings, message counts per topic, and the decoded
// /tick and /can/rx messages at the indexes given (Foxglove Studio opens files with
// these packages: @mcap/core's indexed reader, @foxglove/rosmsg's ros2msg parser and
// @foxglove/rosmsg2-serialization's CDR reader).
// usage: node read_log.mjs FILE.mcap INDEX...
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { decompress } from "fzstd";

const [file, ...idx] = process.argv.slice(2);
const want = new Set(idx.map(Number));
const fh = await open(file, "r");
const readable = {
  size: async () => BigInt((await fh.stat()).size),
  read: async (offset, size) => {
    const buf = new Uint8Array(Number(size));
    await fh.read(buf, 0, Number(size), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
});
const decoders = new Map();
const channels = [];
for (const ch of reader.channelsById.values()) {
  const schema = reader.schemasById.get(ch.schemaId);
  channels.push({ topic: ch.topic, messageEncoding: ch.messageEncoding,
                  schemaEncoding: schema.encoding, schemaName: schema.name });
  if (schema.encoding === "ros2msg") {
    const defs = parse(new TextDecoder().decode(schema.data), { ros2: true });
    decoders.set(ch.id, new MessageReader(defs));
  }
}
const counts = {};
const picked = { "/tick": {}, "/can/rx": {} };
for await (const m of reader.readMessages({ topics: ["/tick", "/can/rx", "/supervisor/events"],
                                            validateCrcs: true })) {
  const topic = reader.channelsById.get(m.channelId).topic;
  const i = counts[topic] ?? 0;
  counts[topic] = i + 1;
  if (topic in picked && want.has(i)) {
    const msg = decoders.get(m.channelId).readMessage(m.data);
    picked[topic][i] = JSON.parse(JSON.stringify(msg, (k, v) =>
      typeof v === "bigint" ? v.toString() : v instanceof Uint8Array ? Array.from(v) : v));
  }
}
const metadata = [];
for await (const md of reader.readMetadata()) metadata.push(md.name);
console.log(JSON.stringify({ channels, counts, picked, metadata,
                             statistics: { messageCount: reader.statistics.messageCount.toString() } }));
await fh.close();
