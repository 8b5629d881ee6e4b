// Runs in the viser client's document before the client itself (server/app.py puts it first in
// the client's <head>). It lets one viser client play throw after throw without building its
// scene again.
//
// Why: viser's file playback (?playbackPath=) fetches one recording when the client starts and
// cannot be handed another, so every throw needed a fresh client that built the whole scene
// (the PA-10's meshes, floor, lights, a WebGL context and its shaders: about 0.6 s of software
// WebGL after the recording had arrived). The client started without ?playbackPath= is viser's
// live viewer: it applies the messages its server sends to the scene it has, the way a Python
// viser server drives it. Its connection lives in a worker that the client creates; this script
// stands in for that worker (window.Worker is wrapped: the first message the client posts to the
// connection worker hands it the zstd module or asks it to connect, VISER below) and hands the
// client the messages of our recordings instead of a server's, at their recorded times. So the scene is built once, at the
// first throw, and the next throw only moves what moves.
//
// window.throwlabPlayer (for participant.viewer.js): load(url) fetches and decodes a .viser
// recording (viser's format: 8-byte size, zstd, msgpack; recording.py writes it) and shows its
// start, paused; play(), seek(seconds), clock() -> {url, now, max} or null.
// Starting a recording or seeking back does what viser's own playback does (every node's pose
// back to identity, then the messages from the start), except that a scene-node message equal
// byte for byte to the one the node was made from is not sent again: the client would rebuild
// the node (its meshes, its materials) for an equal message. When the clock reaches the end the
// recording loops, as in viser's playback.
//
// The client's names this relies on (its connection messages, the loader's zstd global) are
// server/core/viser_seam.py's CLIENT_NAMES, written in below as the server serves this file. When
// the feed cannot take over the client (no names, the client never connects to the stand-in
// within TAKEOVER_TIMEOUT_MS, no zstd module) throwlabPlayer.failed says why, and
// participant.viewer.js plays the throws in viser's own player (?playbackPath=) instead. In a
// client started with ?playbackPath= this script takes nothing over: throwlabPlayer reads that
// player's clock from its slider.
"use strict";

(() => {
  const VISER = /* CLIENT_NAMES: server/core/viser_seam.py writes them here */ null;
  const TICK_MS = 1000 / 120; // viser's own playback steps at 120 Hz
  const TAKEOVER_TIMEOUT_MS = 10000; // the client connects within this, or the feed has failed
  const PLAYBACK = new URLSearchParams(window.location.search).get("playbackPath");

  // -- viser's own player (the fallback) ----------------------------------------------------
  if (PLAYBACK !== null) {
    const clock = () => {
      const slider = document.querySelector('[role="slider"]');
      if (!slider) return null;
      const now = parseFloat(slider.getAttribute("aria-valuenow"));
      const max = parseFloat(slider.getAttribute("aria-valuemax"));
      return Number.isFinite(now) && max > 0 ? { url: PLAYBACK, now, max } : null;
    };
    window.throwlabPlayer = {
      playback: true,
      failed: null,
      connected: true,
      lastStart: null,
      /** Resolves once the player shows the recording it was started with (the only one). */
      load(url) {
        if (url !== PLAYBACK) return Promise.reject(new Error("viewer_feed: playback-one-recording"));
        return new Promise((resolve) => {
          const poll = () => (clock() ? resolve() : requestAnimationFrame(poll));
          poll();
        });
      },
      play() {}, // viser's player plays from its start
      seek() {},
      clock,
    };
    return;
  }

  // -- the client's connection worker, stood in for --------------------------------------
  let client = null; // the stand-in the client talks to: {deliver(messages)}
  let failure = VISER ? null : "no-client-names"; // why the feed cannot take over, or null
  const RealWorker = window.Worker;
  const CONNECTION_MESSAGES = new Set(VISER ? [VISER.zstd, VISER.connect] : []);
  setTimeout(() => {
    if (client === null && failure === null) failure = "no-connection";
  }, TAKEOVER_TIMEOUT_MS);

  // A worker that decides at the first message the client posts whether it is the connection
  // (then it is ours) or any other module worker (then the real one is made and used).
  class StandInWorker extends EventTarget {
    constructor(url, options) {
      super();
      this._args = [url, options];
      this._real = null;
      this._ours = false;
      this.onmessage = null;
      this.onerror = null;
    }

    postMessage(data, transfer) {
      if (!this._real && !this._ours) {
        if (data && CONNECTION_MESSAGES.has(data.type)) {
          this._ours = true;
        } else {
          this._real = new RealWorker(...this._args);
          this._real.onmessage = (e) => this._emit(e.data);
          this._real.onerror = (e) => this.onerror && this.onerror(e);
        }
      }
      if (this._real) {
        this._real.postMessage(data, transfer);
        return;
      }
      // The connection: VISER.connect asks it to connect; we are connected at once. The
      // client clears its scene and message queue when it hears that, so messages go to it
      // only from then on. What the client sends (its camera, ...) has no server to go to.
      if (data && data.type === VISER.connect) {
        setTimeout(() => {
          this._emit({ type: VISER.connected });
          client = this;
        });
      }
    }

    terminate() {
      if (this._real) this._real.terminate();
      if (client === this) client = null;
    }

    deliver(messages) {
      if (messages.length) this._emit({ type: VISER.batch, messages });
    }

    _emit(data) {
      const event = new MessageEvent("message", { data });
      if (this.onmessage) this.onmessage(event);
      this.dispatchEvent(event);
    }
  }

  window.Worker = function Worker(url, options) {
    if (options && options.type === "module") return new StandInWorker(url, options);
    return new RealWorker(url, options);
  };

  // -- the .viser format ------------------------------------------------------------------
  let zstd = null;
  async function zstdDecoder() {
    if (zstd) return zstd;
    // viser's single-file loader publishes its compiled zstd module here before the client runs.
    const module = globalThis[VISER.zstdGlobal];
    if (!module) {
      failure = "zstd-module-missing";
      throw new Error("viewer_feed: zstd-module-missing");
    }
    let heap;
    const { exports } = await WebAssembly.instantiate(module, {
      env: { emscripten_notify_memory_growth: () => { heap = new Uint8Array(exports.memory.buffer); } },
    });
    heap = new Uint8Array(exports.memory.buffer);
    zstd = (input, size) => {
      const src = exports.malloc(input.byteLength);
      heap.set(input, src);
      const dst = exports.malloc(size);
      const n = exports.ZSTD_decompress(dst, size, src, input.byteLength);
      const out = heap.slice(dst, dst + n);
      exports.free(src);
      exports.free(dst);
      if (n !== size) throw new Error(`viewer_feed: zstd-size ${n}/${size}`);
      return out;
    };
    return zstd;
  }

  // msgpack, as viser's client decodes it (maps to objects, bin to Uint8Array). decode() of
  // the recording's top level also returns each message's own bytes, to compare messages.
  function msgpackReader(bytes) {
    const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
    const text = new TextDecoder();
    let pos = 0;
    const str = (n) => { const s = text.decode(bytes.subarray(pos, pos + n)); pos += n; return s; };
    const bin = (n) => { const b = bytes.slice(pos, pos + n); pos += n; return b; };
    const arr = (n) => { const a = new Array(n); for (let i = 0; i < n; i++) a[i] = read(); return a; };
    const map = (n) => {
      const o = {};
      for (let i = 0; i < n; i++) { const k = read(); o[k] = read(); }
      return o;
    };
    function read() {
      const b = bytes[pos++];
      if (b <= 0x7f) return b;
      if (b >= 0xe0) return b - 0x100;
      if ((b & 0xf0) === 0x80) return map(b & 0x0f);
      if ((b & 0xf0) === 0x90) return arr(b & 0x0f);
      if ((b & 0xe0) === 0xa0) return str(b & 0x1f);
      let v;
      switch (b) {
        case 0xc0: return null;
        case 0xc2: return false;
        case 0xc3: return true;
        case 0xc4: v = bytes[pos]; pos += 1; return bin(v);
        case 0xc5: v = view.getUint16(pos); pos += 2; return bin(v);
        case 0xc6: v = view.getUint32(pos); pos += 4; return bin(v);
        case 0xca: v = view.getFloat32(pos); pos += 4; return v;
        case 0xcb: v = view.getFloat64(pos); pos += 8; return v;
        case 0xcc: v = bytes[pos]; pos += 1; return v;
        case 0xcd: v = view.getUint16(pos); pos += 2; return v;
        case 0xce: v = view.getUint32(pos); pos += 4; return v;
        case 0xcf: v = Number(view.getBigUint64(pos)); pos += 8; return v;
        case 0xd0: v = view.getInt8(pos); pos += 1; return v;
        case 0xd1: v = view.getInt16(pos); pos += 2; return v;
        case 0xd2: v = view.getInt32(pos); pos += 4; return v;
        case 0xd3: v = Number(view.getBigInt64(pos)); pos += 8; return v;
        case 0xd9: v = bytes[pos]; pos += 1; return str(v);
        case 0xda: v = view.getUint16(pos); pos += 2; return str(v);
        case 0xdb: v = view.getUint32(pos); pos += 4; return str(v);
        case 0xdc: v = view.getUint16(pos); pos += 2; return arr(v);
        case 0xdd: v = view.getUint32(pos); pos += 4; return arr(v);
        case 0xde: v = view.getUint16(pos); pos += 2; return map(v);
        case 0xdf: v = view.getUint32(pos); pos += 4; return map(v);
        default: throw new Error(`viewer_feed: msgpack-type-0x${b.toString(16)}`);
      }
    }
    // The length of an array or map header at pos (advancing past it).
    function header(fix, n16, n32) {
      const b = bytes[pos++];
      if ((b & 0xf0) === fix) return b & 0x0f;
      if (b === n16) { pos += 2; return view.getUint16(pos - 2); }
      if (b === n32) { pos += 4; return view.getUint32(pos - 4); }
      throw new Error("viewer_feed: msgpack-layout");
    }
    return { read, header, get pos() { return pos; } };
  }

  // {durationSeconds, messages: [{time, message, bytes}]}: the recording's top-level map read
  // key by key so that each message keeps its encoded bytes.
  function decodeRecording(payload) {
    const r = msgpackReader(payload);
    const out = { durationSeconds: 0, messages: [], binaryBufferLengths: [] };
    const keys = r.header(0x80, 0xde, 0xdf);
    for (let k = 0; k < keys; k++) {
      const key = r.read();
      if (key !== "messages") {
        out[key] = r.read();
        continue;
      }
      const n = r.header(0x90, 0xdc, 0xdd);
      for (let i = 0; i < n; i++) {
        r.header(0x90, 0xdc, 0xdd); // [time, message]
        const time = r.read();
        const start = r.pos;
        const message = r.read();
        out.messages.push({ time, message, bytes: payload.subarray(start, r.pos) });
      }
    }
    if (out.binaryBufferLengths && out.binaryBufferLengths.length) {
      // recording.py's scene has none (viser puts numpy arrays there); a recording with them
      // fails here, and participant.viewer.js starts a fresh viewer.
      throw new Error("viewer_feed: binary-buffers");
    }
    return out;
  }

  async function fetchRecording(url) {
    const response = await fetch(url);
    if (!response.ok) throw new Error(`viewer_feed: http-${response.status}`);
    const data = new Uint8Array(await response.arrayBuffer());
    const view = new DataView(data.buffer);
    const inner = (await zstdDecoder())(data.subarray(8), Number(view.getBigUint64(0, true)));
    const innerView = new DataView(inner.buffer);
    const length = Number(innerView.getBigUint64(0, true));
    return decodeRecording(inner.subarray(8, 8 + length));
  }

  // -- the player ---------------------------------------------------------------------------
  const built = new Map(); // node or setting -> bytes of the message it was last made from
  const nodes = new Set(); // named scene nodes ever made
  let recording = null;
  let recordingUrl = null;
  let delivered = false; // the recording's first messages have gone to the client
  let drawn = false; // ... and the client has drawn them
  let onDrawn = null; // resolves load()'s promise
  let index = 0; // next message to send
  let now = 0;
  let paused = true;
  let last = 0;
  let timer = null;

  const equal = (a, b) => {
    if (!a || a.length !== b.length) return false;
    for (let i = 0; i < a.length; i++) if (a[i] !== b[i]) return false;
    return true;
  };
  const isUpdate = (type) => /^(Set|Remove)/.test(type);

  // Every node's pose back to identity (what viser's playback does before its first message).
  function resetPoses(batch) {
    const position = recording.messages.find((m) => m.message.type === "SetPositionMessage");
    const orientation = recording.messages.find((m) => m.message.type === "SetOrientationMessage");
    for (const name of nodes) {
      if (position) batch.push({ ...position.message, name, position: [0, 0, 0] });
      if (orientation) batch.push({ ...orientation.message, name, wxyz: [1, 0, 0, 0] });
    }
  }

  // Scene-node and setting messages of the last start: sent to the client, and not sent
  // (equal to what the client has).
  const lastStart = { built: 0, kept: 0 };

  // Send the messages up to the clock (from the start if index is 0).
  function step() {
    if (!recording || !client) return;
    const batch = [];
    const start = index === 0;
    if (start) {
      resetPoses(batch);
      lastStart.built = 0;
      lastStart.kept = 0;
    }
    const messages = recording.messages;
    for (; index < messages.length && messages[index].time <= now; index++) {
      const { message, bytes } = messages[index];
      if (!isUpdate(message.type)) {
        const key = `${message.type}\u0000${message.name === undefined ? "" : message.name}`;
        const same = equal(built.get(key), bytes);
        if (start) lastStart[same ? "kept" : "built"] += 1;
        if (same) continue;
        built.set(key, bytes);
        if (typeof message.name === "string" && message.name) nodes.add(message.name);
      }
      batch.push(message);
    }
    client.deliver(batch);
    if (!delivered) {
      delivered = true;
      // The client applies what it got in its next animation frame, then draws; a callback
      // asked for now runs after the client's in that frame.
      const loaded = recording;
      requestAnimationFrame(() => {
        if (recording !== loaded) return;
        drawn = true;
        if (onDrawn) onDrawn();
        onDrawn = null;
      });
    }
  }

  function tick() {
    const t = performance.now();
    if (!paused) now += (t - last) / 1000;
    last = t;
    if (recording.durationSeconds > 0 && now >= recording.durationSeconds) {
      now = 0; // loops, as viser's playback does
      index = 0;
    }
    step();
  }

  function run() {
    if (timer === null && recording) {
      last = performance.now();
      timer = setInterval(tick, TICK_MS);
    }
  }

  window.throwlabPlayer = {
    /** Fetch and decode the recording at `url`, then show its start (paused); resolves in the
     * animation frame in which the client has drawn it. */
    async load(url) {
      const next = await fetchRecording(url);
      recording = next;
      recordingUrl = url;
      delivered = false;
      drawn = false;
      index = 0;
      now = 0;
      paused = true;
      const shown = new Promise((resolve) => { onDrawn = resolve; });
      step();
      run();
      return shown;
    },
    play() { paused = false; last = performance.now(); },
    seek(seconds) {
      if (!recording) return;
      if (seconds < now) index = 0;
      now = Math.max(0, seconds);
      step();
    },
    /** {built, kept}: at the last start of a recording, how many of its scene-node and
     * setting messages went to the client, and how many were equal to what it had. */
    get lastStart() { return { ...lastStart }; },
    /** True once the client runs and has connected to us (load() may be called). */
    get connected() { return client !== null; },
    /** Why the feed cannot take over the client (then the page uses viser's own player), or
     * null. */
    get failed() { return client === null || failure === "zstd-module-missing" ? failure : null; },
    /** {url, now, max} (seconds) of the recording whose start the client has drawn; null
     * before that. */
    clock() {
      return recording && drawn ? { url: recordingUrl, now, max: recording.durationSeconds } : null;
    },
  };
})();
