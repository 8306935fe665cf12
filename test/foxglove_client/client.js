#!/usr/bin/env node
// A Foxglove WebSocket client for the tests, built on @foxglove/ws-protocol (the client library
// the Foxglove app uses), ws and protobufjs: it connects to the view, lists the advertised
// channels, subscribes to every one, decodes what arrives (protobuf with the channel's own
// FileDescriptorSet, JSON as JSON) and writes one JSON line per event to --out.
//
//   node client.js --url ws://127.0.0.1:8765 --out events.jsonl [--seconds 60]
//                  [--abuse] [--hangup-after N] [--slow-ms MS] [--retry-s S]
//
// Events: {"event":"server"|"advertise"|"subscribed"|"message"|"closed"|"error", ...}; a message
// line has topic, schema, log_time_ns (string) and the decoded message (bytes as base64).
// --abuse first sends what a broken client sends (garbage text, a binary frame of no known op,
// a subscription to a channel that does not exist, an unsubscribe of one never made) before
// subscribing normally; --hangup-after N destroys the socket without a close handshake after N
// messages (a client that vanishes mid-frame); --slow-ms blocks the event loop that long after
// each message (a slow client).  Prints "subscribed <n>" on stdout once subscribed.
"use strict";
const fs = require("fs");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

function parseArgs(argv) {
  const args = { url: "ws://127.0.0.1:8765", out: "events.jsonl", seconds: 60, abuse: false,
    hangupAfter: 0, slowMs: 0, retryS: 0 };
  for (let i = 2; i < argv.length; i++) {
    const a = argv[i];
    if (a === "--url") args.url = argv[++i];
    else if (a === "--out") args.out = argv[++i];
    else if (a === "--seconds") args.seconds = Number(argv[++i]);
    else if (a === "--abuse") args.abuse = true;
    else if (a === "--hangup-after") args.hangupAfter = Number(argv[++i]);
    else if (a === "--slow-ms") args.slowMs = Number(argv[++i]);
    else if (a === "--retry-s") args.retryS = Number(argv[++i]);
    else { console.error(`client.js: unknown argument ${a}`); process.exit(2); }
  }
  return args;
}

const args = parseArgs(process.argv);
const out = fs.openSync(args.out, "w");
const write = (obj) => fs.writeSync(out, JSON.stringify(obj, (k, v) =>
  typeof v === "bigint" ? v.toString() : v) + "\n");

const channels = new Map(); // subscription id -> {channel, decode}
let received = 0;
let ws = null;
let client = null;

function decoderFor(channel) {
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (data) => JSON.parse(text.decode(data));
  }
  if (channel.encoding === "protobuf") {
    const set = descriptor.FileDescriptorSet.decode(Buffer.from(channel.schema, "base64"));
    const type = protobuf.Root.fromDescriptor(set).lookupType(channel.schemaName);
    return (data) => type.toObject(type.decode(data), { longs: String, bytes: String, defaults: true });
  }
  return null;
}

// The SDK's server speaks the "foxglove.sdk.v1" subprotocol (the successor of
// "foxglove.websocket.v1", which ws-protocol's constant still names); the messages are the same.
// Until --retry-s runs out, a refused connection is tried again (the server may not be up yet).
const retryUntil = Date.now() + args.retryS * 1000;
function connect() {
  ws = new WebSocket(args.url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  let opened = false;
  ws.on("open", () => { opened = true; });
  ws.on("error", (err) => {
    if (!opened && Date.now() < retryUntil) { ws.removeAllListeners(); setTimeout(connect, 200); return; }
    write({ event: "error", text: String(err) });
  });
  client = new FoxgloveClient({ ws });
  listen(client);
}

function listen(client) {
client.on("serverInfo", (info) => write({ event: "server", name: info.name,
  capabilities: info.capabilities }));
client.on("advertise", (list) => {
  if (args.abuse) {
    ws.send("this is not JSON");
    ws.send(JSON.stringify({ op: "no_such_op", id: 1 }));
    ws.send(JSON.stringify({ op: "subscribe", subscriptions: [{ id: 9001, channelId: 987654 }] }));
    ws.send(JSON.stringify({ op: "unsubscribe", subscriptionIds: [424242] }));
    ws.send(Buffer.from([0x7f, 0x00, 0x01, 0x02, 0x03]));
  }
  for (const channel of list) {
    write({ event: "advertise", topic: channel.topic, encoding: channel.encoding,
      schema: channel.schemaName });
    const id = client.subscribe(channel.id);
    channels.set(id, { channel, decode: decoderFor(channel) });
  }
  write({ event: "subscribed", count: channels.size });
  process.stdout.write(`subscribed ${channels.size}\n`);
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const entry = channels.get(subscriptionId);
  if (!entry) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  let message = null, error = null;
  try { message = entry.decode ? entry.decode(bytes) : null; } catch (e) { error = String(e); }
  write({ event: "message", topic: entry.channel.topic, schema: entry.channel.schemaName,
    log_time_ns: timestamp, message, error });
  received += 1;
  if (args.hangupAfter && received >= args.hangupAfter) {
    write({ event: "hangup", after: received });
    fs.closeSync(out);
    ws._socket.destroy(); // no close frame: the server sees the connection die mid-stream
    process.exit(0);
  }
  if (args.slowMs) { const end = Date.now() + args.slowMs; while (Date.now() < end) { /* busy */ } }
});
client.on("close", (ev) => {
  if (!channels.size && Date.now() < retryUntil) return; // a refused try: connect() goes on
  write({ event: "closed", code: ev.code }); fs.closeSync(out); process.exit(0);
});
}

connect();
setTimeout(() => { write({ event: "timeout" }); fs.closeSync(out); process.exit(0); }, args.seconds * 1000);
