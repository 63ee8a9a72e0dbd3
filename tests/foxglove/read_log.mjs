// Read a gaitsync MCAP log with Foxglove's own libraries and print what it sees as JSON:
// the channels with their schema encodings, message counts per topic, every message
// decoded (columns of the CDR topics, the JSON messages) and the messages of every topic
// at the indexes given (Foxglove Studio opens files with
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
// every message of every topic is read and decoded: CDR by the ros2msg definition, JSON
// by JSON.parse (as Foxglove does); per CDR topic a few scalar columns of every message
// (and the CAN payloads as hex), every JSON message as parsed, and the messages at the
// indexes given decoded in full
const COLUMNS = { "/tick": ["tick", "t_sched_ns", "state"],
                  "/can/rx": ["t_ns", "tick", "can_id", "len"],
                  "/can/tx": ["t_ns", "tick", "can_id", "len"] };
const plain = (msg) => JSON.parse(JSON.stringify(msg, (k, v) =>
  typeof v === "bigint" ? v.toString() : v instanceof Uint8Array ? Array.from(v) : v));
const counts = {};
const picked = { "/tick": {}, "/can/rx": {} };
const columns = {};
const json = {};
for await (const m of reader.readMessages({ validateCrcs: true })) {
  const ch = reader.channelsById.get(m.channelId);
  const topic = ch.topic;
  const i = counts[topic] ?? 0;
  counts[topic] = i + 1;
  let msg;
  if (ch.messageEncoding === "json") {
    msg = JSON.parse(new TextDecoder().decode(m.data));
    (json[topic] ??= []).push(msg);
  } else {
    msg = decoders.get(m.channelId).readMessage(m.data);
    const cols = (columns[topic] ??= {});
    for (const name of COLUMNS[topic] ?? []) (cols[name] ??= []).push(String(msg[name]));
    if ("data" in msg) (cols.data ??= []).push(Buffer.from(msg.data).toString("hex"));
  }
  if (want.has(i)) (picked[topic] ??= {})[i] = plain(msg);
}
const metadata = [];
for await (const md of reader.readMetadata()) metadata.push(md.name);
console.log(JSON.stringify({ channels, counts, picked, columns, json, metadata,
                             statistics: { messageCount: reader.statistics.messageCount.toString() } }));
await fh.close();
