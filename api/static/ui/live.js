// Live updates: the service's change stream when it has one, polling as the fallback.
//
// The stream is server-sent events from GET /events?changes=1, read with fetch() (not
// EventSource) so that the request carries the Authorization header. Every event (or
// every poll tick) calls onTick(); the page then reads the graph once, coalescing
// bursts. Polling runs at 10 Hz while there is no stream, and at 1 Hz under a stream as
// a safety net.

import { headers, url } from "./api.js";

const POLL_MS = 100;
const SAFETY_MS = 1000;
const RETRY_MAX_MS = 30000;

export class Live {
  constructor(onTick, onMode) {
    this.onTick = onTick;
    this.onMode = onMode;
    this.mode = null;
    this.timer = null;
    this.retryMs = 2000;
    this.abort = null;
  }

  start() {
    this._poll(POLL_MS, "polling");
    this._stream();
  }

  restart() {
    if (this.abort) this.abort.abort();
    this.retryMs = 2000;
    this.start();
  }

  _poll(ms, mode) {
    clearInterval(this.timer);
    this.timer = setInterval(() => this.onTick(), ms);
    this._setMode(mode);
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
    this._poll(SAFETY_MS, "stream");
    this.retryMs = 2000;
    const reader = resp.body.pipeThrough(new TextDecoderStream()).getReader();
    let buf = "";
    try {
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buf += value;
        // an event ends with a blank line; a data line in it means a change
        let end;
        let changed = false;
        while ((end = buf.search(/\r?\n\r?\n/)) >= 0) {
          const block = buf.slice(0, end);
          buf = buf.slice(end).replace(/^\r?\n\r?\n/, "");
          if (/^data:/m.test(block)) changed = true;
        }
        if (changed) this.onTick();
      }
    } catch {
      // the stream broke; fall back below
    }
    this._retry(abort);
  }

  _retry(abort) {
    if (abort.signal.aborted && this.abort !== abort) return; // replaced by restart()
    this._poll(POLL_MS, "polling");
    const ms = this.retryMs;
    this.retryMs = Math.min(this.retryMs * 2, RETRY_MAX_MS);
    setTimeout(() => {
      if (this.abort === abort) this._stream();
    }, ms);
  }
}
