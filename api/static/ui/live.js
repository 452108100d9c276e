// Live updates: the service's change stream when it has one, polling as the fallback.
//
// The stream is server-sent events from GET /events?changes=1, read with fetch() (not
// EventSource) so that the request carries the Authorization header. Each chunk of
// events read calls onChanges(records) with the change records it held (the page moves
// a triad from a record at once, without asking the service); a resync or a record it
// cannot read calls onTick() (the page reads the graph). Under a stream, onTick() also
// runs once a second as a safety net (ages, staleness).
//
// Without a stream (or with ?live=polling in the page's address) onTick(true) runs in
// one chain, never two at once: the page's reads are conditional (If-None-Match) long
// polls that the service holds until a write lands (then answers) or for a second (then
// a 304 and no body); the next follows POLL_MS after (also after the unconditional read
// the page makes once a second for ages). With a service that does not tag its answers,
// a read is followed by the next UNTAGGED_POLL_MS after it started, or by as long a pause
// as it took when that was longer. A hidden tab reads once a second.

import { headers, url } from "./api.js";

export const POLL_MS = 50;
const UNTAGGED_POLL_MS = 100; // a service without ETags: every read is a whole answer
const POLL_MAX_MS = 1000;
const SAFETY_MS = 1000;
const RETRY_MAX_MS = 30000;

export class Live {
  // onTick(): read the graph, returns a promise; onChanges(records); onMode(mode)
  constructor({ onTick, onChanges, onMode, streamAllowed = true }) {
    this.onTick = onTick;
    this.onChanges = onChanges;
    this.onMode = onMode;
    this.streamAllowed = streamAllowed;
    this.mode = null;
    this.timer = null;
    this.pollMs = POLL_MS;
    this.retryMs = 2000;
    this.abort = null;
    this.generation = 0; // a restart ends the previous poll chain
  }

  start() {
    this._poll("polling");
    if (this.streamAllowed) this._stream();
  }

  restart() {
    if (this.abort) this.abort.abort();
    this.retryMs = 2000;
    this.start();
  }

  // One chain of reads, the next pollMs after the previous finished: a loaded service is
  // not asked faster than it answers.
  _poll(mode) {
    clearTimeout(this.timer);
    const gen = ++this.generation;
    this._setMode(mode);
    const every = mode === "stream" ? SAFETY_MS : UNTAGGED_POLL_MS;
    const tick = async () => {
      if (gen !== this.generation) return;
      const t0 = performance.now();
      let res = null;
      try {
        res = await this.onTick(mode === "polling");
      } catch {
        // the page shows its own errors
      }
      if (gen !== this.generation) return;
      const took = performance.now() - t0;
      // when the service holds the page's reads (long polls) the next follows POLL_MS
      // after; else reads start `every` ms apart, and a slow answer waits as long again
      // (half the time idle); a hidden tab reads once a second
      const base = document.hidden ? POLL_MAX_MS : every;
      this.pollMs = res === "held" && !document.hidden ? POLL_MS
        : Math.min(POLL_MAX_MS, Math.max(base - took, took));
      this.timer = setTimeout(tick, this.pollMs);
    };
    this.timer = setTimeout(tick, mode === "stream" ? SAFETY_MS : 0);
  }

  _setMode(mode) {
    this.mode = mode;
    this.onMode(mode);
  }

  async _stream() {
    const abort = new AbortController();
    this.abort = abort;
    let resp;
    try {
      resp = await fetch(url("/events", { changes: 1 }), {
        headers: headers({ Accept: "text/event-stream" }), signal: abort.signal, cache: "no-store",
      });
    } catch {
      return this._retry(abort);
    }
    const type = resp.headers.get("content-type") || "";
    if (!resp.ok || !type.startsWith("text/event-stream") || !resp.body) {
      if (resp.body) resp.body.cancel().catch(() => {});
      return this._retry(abort);
    }
    this._poll("stream");
    this.retryMs = 2000;
    this.onTick(); // what changed while the stream was being set up
    const reader = resp.body.pipeThrough(new TextDecoderStream()).getReader();
    let buf = "";
    try {
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buf += value;
        // an event ends with a blank line
        const records = [];
        let unknown = false;
        let end;
        while ((end = buf.search(/\r?\n\r?\n/)) >= 0) {
          const block = buf.slice(0, end);
          buf = buf.slice(end).replace(/^\r?\n\r?\n/, "");
          const ev = parseEvent(block);
          if (ev.event === "change" && ev.data) {
            try {
              records.push(JSON.parse(ev.data).change);
            } catch {
              unknown = true;
            }
          } else if (ev.data) {
            unknown = true; // resync_required, or an event this page does not know
          }
        }
        if (records.length) this.onChanges(records);
        if (unknown) this.onTick();
      }
    } catch {
      // the stream broke; fall back below
    }
    this._retry(abort);
  }

  _retry(abort) {
    if (abort.signal.aborted && this.abort !== abort) return; // replaced by restart()
    this._poll("polling");
    const ms = this.retryMs;
    this.retryMs = Math.min(this.retryMs * 2, RETRY_MAX_MS);
    setTimeout(() => {
      if (this.abort === abort) this._stream();
    }, ms);
  }
}

// One server-sent event's fields: { event, data } (data lines joined by newlines).
export function parseEvent(block) {
  let event = "message";
  const data = [];
  for (const line of block.split(/\r?\n/)) {
    if (line.startsWith(":")) continue;
    const i = line.indexOf(":");
    const field = i < 0 ? line : line.slice(0, i);
    const value = i < 0 ? "" : line.slice(i + 1).replace(/^ /, "");
    if (field === "event") event = value;
    else if (field === "data") data.push(value);
  }
  return { event, data: data.length ? data.join("\n") : null };
}
