// An independent reader for tests/test_mcap_writer.py: reads an MCAP file with @mcap/core's indexed reader
// (summary, chunk and message indexes, CRCs) and its stream reader (every record in file order, CRCs), and
// prints one JSON digest of what both saw. Usage: node mcap_digest.mjs FILE.mcap
import { readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";

const decompressHandlers = { zstd: (buffer, size) => decompress(buffer, new Uint8Array(Number(size))) };
const bytes = new Uint8Array(await readFile(process.argv[2]));
const readable = {
  size: async () => BigInt(bytes.length),
  read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
};
const text = new TextDecoder();

const indexed = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const messages = [];
for await (const m of indexed.readMessages({ validateCrcs: true })) {
  messages.push([indexed.channelsById.get(m.channelId).topic, m.logTime.toString(), m.sequence, text.decode(m.data)]);
}
const metadata = {};
for await (const m of indexed.readMetadata()) metadata[m.name] = Object.fromEntries(m.metadata);
const attachments = [];
for await (const a of indexed.readAttachments({ validateCrcs: true })) {
  attachments.push([a.name, a.mediaType, a.logTime.toString(), a.data.length]);
}

const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(bytes);
const streamed = {};
let record;
while ((record = stream.nextRecord())) streamed[record.type] = (streamed[record.type] ?? 0) + 1;
if (!stream.done()) throw new Error("stream reader: file ends before the footer's magic");

const st = indexed.statistics;
console.log(JSON.stringify({
  header: { profile: indexed.header.profile, library: indexed.header.library },
  schemas: [...indexed.schemasById.values()].map((s) => [s.id, s.name, s.encoding]),
  channels: [...indexed.channelsById.values()].map((c) => [c.id, c.topic, c.schemaId, c.messageEncoding]),
  statistics: { messageCount: Number(st.messageCount), chunkCount: st.chunkCount,
    attachmentCount: st.attachmentCount, metadataCount: st.metadataCount,
    start: st.messageStartTime.toString(), end: st.messageEndTime.toString() },
  dataSectionCrc: indexed.dataSectionCrc ?? null,
  messages, metadata, attachments, streamed,
}));
