// ThrowLab participant page, the 3D view: viser's client (served by us at /viser/, same origin)
// playing a throw's recording, in two frames so that the participant never sees a blank or
// half-built picture. No words of its own (participant.js writes the notices).
//
// Two frames, "front" (the one seen) and "standby" (behind it, covered). The next throw always
// loads in the standby frame and is brought to the front only once its picture is complete: the
// robot and the floor drawn (viser draws with preserveDrawingBuffer, so the picture can be read
// from here; see viewComplete). Until then the previous throw stays in view.
//
// Fast: a recording's URL is known only once the server has answered the rating, but most of the
// viewer's start (decompressing and running its 2.5 MB bundle, the React app, the WebGL context)
// does not need it. So the standby frame is started early, when the throw in front has landed
// (not during the flight: frames of one origin share the page's main thread), with a placeholder
// recording path; its fetch of that path is held back (a wrapped window.fetch) until load() hands
// it the real URL. If the wrapper came too late (the viewer fetched the placeholder itself, a
// 404), the standby is started again.
//
// Playback: viser's client reports its clock on its playback slider (role="slider",
// aria-valuenow / aria-valuemax = playback time / recording length, s). A recording ends with a
// hold of holdSeconds on the landing; the landing is at valuemax - hold. A replay seeks the loaded
// recording back to the start through the client's own controls (Home on the slider, then its
// play button) instead of loading it again.
"use strict";

(() => {
  const PLACEHOLDER = "/viser/throwlab-standby.viser"; // never fetched: viewer_gate.js holds it
  const SAMPLE_WIDTH = 240; // the picture is judged on a copy this wide (px)
  const COMPLETE_TIMEOUT_MS = 8000; // a picture never judged complete is shown anyway after this
  const SEEK_TIMEOUT_MS = 3000; // a replay whose seek never shows is given up after this

  // True when the viewer's opening picture (the overview) is complete: its 3D canvas shows the
  // robot (its blue joint housings) and the floor (light neutral grey). The strict half of the
  // rule in tests/browser/view_pixels.py and the benchmark's probe (which also accept the ball in
  // flight or the target of the landing shot, where the camera has left the robot).
  let sampler = null;
  function viewComplete(doc) {
    let canvas = null; // the largest canvas is the 3D one (viser also has an empty 2D canvas)
    for (const c of doc.querySelectorAll("canvas")) {
      if (!canvas || c.width * c.height > canvas.width * canvas.height) canvas = c;
    }
    if (!canvas || !canvas.width || !canvas.height) return false;
    const w = Math.min(SAMPLE_WIDTH, canvas.width);
    const h = Math.max(1, Math.round((canvas.height * w) / canvas.width));
    sampler = sampler || document.createElement("canvas");
    sampler.width = w;
    sampler.height = h;
    const ctx = sampler.getContext("2d", { willReadFrequently: true });
    ctx.clearRect(0, 0, w, h);
    ctx.drawImage(canvas, 0, 0, w, h);
    const px = ctx.getImageData(0, 0, w, h).data;
    let blue = 0;
    let floor = 0;
    for (let i = 0; i < px.length; i += 4) {
      const r = px[i], g = px[i + 1], b = px[i + 2];
      if (b > r + 40 && b > g + 15) blue += 1;
      else if (r >= 190 && r <= 245 && Math.max(r, g, b) - Math.min(r, g, b) <= 14) floor += 1;
    }
    const n = w * h;
    return blue >= Math.max(3, n * 0.0002) && floor >= n * 0.08;
  }

  // view_camera.js widens the field of view for a view narrower than the recordings' design.
  function viewerUrl(recordingUrl, frame) {
    return `/viser/?playbackPath=${encodeURIComponent(recordingUrl)}&hideViserLogo`
      + window.throwlabViewCamera.query(frame);
  }

  // The viewer's document in a frame, or null while it is not (yet) the viser client.
  function viewerDocument(frame) {
    try {
      const doc = frame.contentDocument;
      return doc && doc.head && doc.URL.includes("/viser/") ? doc : null;
    } catch (err) {
      return null;
    }
  }

  function slider(doc) {
    return doc.querySelector('[role="slider"]');
  }

  // The client's clock: {now, max} in seconds, or null before the recording has loaded.
  function clock(doc) {
    const s = slider(doc);
    if (!s) return null;
    const now = parseFloat(s.getAttribute("aria-valuenow"));
    const max = parseFloat(s.getAttribute("aria-valuemax"));
    return Number.isFinite(now) && Number.isFinite(max) && max > 0 ? { now, max } : null;
  }

  // The client's play/pause button: the first button of its playback bar.
  function playButton(doc) {
    const s = slider(doc);
    const bar = s && s.closest(".mantine-Paper-root");
    return bar ? bar.querySelector("button") : null;
  }

  // The client's playback is paused: its button shows the "play" icon.
  function isPaused(doc) {
    const button = playButton(doc);
    return Boolean(button && button.querySelector('[class*="player-play"]'));
  }

  // Pause or play the client's playback (its button toggles); true once it is in that state.
  // Call once per animation frame, so that React has drawn the button's state in between.
  function setPaused(doc, paused) {
    const button = playButton(doc);
    if (!button) return false;
    const now = isPaused(doc);
    if (now !== paused) button.click();
    return now === paused;
  }

  /**
   * The view. options: frames (two iframes), holdSeconds, shownAfterLandingS, onKey (keydown in a
   * viewer), and callbacks onFront(slot) (a throw is in view), onClock(slot, landed) (each frame of the
   * throw in view), onLanded(slot), onShown(slot)
   * (the landing has been in view shownAfterLandingS, or the playback looped).
   */
  function create(options) {
    const frames = options.frames;
    let front = null; // the slot in view: {url, frame, doc, landed, shown, replaying, ...}
    let loading = null; // the slot being loaded in the standby frame
    let standby = null; // the started standby: {frame, doc, url (once load() names it)}
    let timer = null;

    const standbyFrame = () => (front && front.frame === frames[0] ? frames[1] : frames[0]);

    // Hide the client's playback bar and notifications (our page has the replay button), stop
    // its space-bar pause, and pass our shortcuts on when the view has the keyboard focus.
    function adopt(doc) {
      if (doc.getElementById("throwlab-embed-style")) return;
      const style = doc.createElement("style");
      style.id = "throwlab-embed-style";
      style.textContent = '.mantine-Paper-root:has([role="slider"]) { display: none !important; }\n'
        + ".mantine-Notifications-root { display: none !important; }\n";
      doc.head.append(style);
      doc.defaultView.addEventListener("keydown", (event) => {
        if (event.code === "Space") {
          event.stopImmediatePropagation();
          event.preventDefault();
        }
        options.onKey(event);
      }, true);
    }

    // Start the viser client in the standby frame on the placeholder path: viewer_gate.js, in the
    // client's document, holds its recording fetch until load() opens the gate.
    function startStandby() {
      const frame = standbyFrame();
      const s = { frame, doc: null, url: null };
      standby = s;
      const old = frame.contentDocument;
      frame.src = viewerUrl(PLACEHOLDER, frame);
      const find = () => {
        if (standby !== s) return;
        const doc = viewerDocument(frame);
        if (!doc || doc === old || !doc.defaultView.throwlabOpenGate) {
          setTimeout(find, 2);
          return;
        }
        s.doc = doc;
        adopt(doc);
        if (s.url) doc.defaultView.throwlabOpenGate(s.url);
      };
      find();
    }

    function openGate(s, url) {
      s.url = url;
      if (s.doc) s.doc.defaultView.throwlabOpenGate(url);
    }

    /** Load the recording at `url` behind the current picture; it comes to the front when its
     * picture is complete. `again`: a fresh viewer even if one is loading it (a stuck load).
     * Returns its slot. */
    function load(url, again) {
      if (loading && loading.url === url && !again) return loading;
      if (again) standby = null;
      const slot = { url, frame: null, doc: null, since: performance.now(), pausing: false,
        landed: false, shown: false, replaying: false, lastTime: -1 };
      loading = slot;
      if (standby && !standby.url) {
        slot.standby = standby;
        slot.frame = standby.frame;
        openGate(standby, url);
      } else {
        standby = null;
        slot.frame = standbyFrame();
        slot.oldDoc = slot.frame.contentDocument;
        slot.frame.src = viewerUrl(url, slot.frame);
      }
      schedule();
      return slot;
    }

    function schedule() {
      if (timer === null) timer = requestAnimationFrame(tick);
    }

    function tick() {
      timer = null;
      if (loading) watchLoading(loading);
      if (front) watchFront(front);
      if (loading || front) schedule();
    }

    function watchLoading(slot) {
      const doc = slot.standby ? slot.standby.doc : viewerDocument(slot.frame);
      if (!doc || doc === slot.oldDoc) return;
      if (!slot.doc) {
        slot.doc = doc;
        adopt(doc);
      }
      const c = clock(doc);
      if (!c || c.now <= 0) return; // the first messages (the scene) go out at the first tick
      const late = performance.now() - slot.since > COMPLETE_TIMEOUT_MS;
      if (viewComplete(doc) || late) {
        if (slot.pausing) {
          if (!isPaused(doc)) return; // the pause is not drawn yet: a click now would not play
          playButton(doc).click(); // plays on
        }
        bringToFront(slot);
        return;
      }
      // Hold the playback near its start until the picture is complete, so the participant sees
      // the whole lead-in.
      if (!slot.pausing) {
        setPaused(doc, true);
        slot.pausing = true;
      }
    }

    function bringToFront(slot) {
      const previous = front;
      front = slot;
      loading = null;
      if (slot.standby) standby = null;
      slot.frame.classList.add("front");
      slot.frame.removeAttribute("aria-hidden");
      slot.frame.inert = false;
      for (const f of frames) {
        if (f === slot.frame) continue;
        f.classList.remove("front");
        f.setAttribute("aria-hidden", "true");
        f.inert = true;
      }
      // The old picture is covered now; free its viewer (a new standby starts after the landing).
      if (previous && previous.frame !== slot.frame) previous.frame.src = "about:blank";
      options.onFront(slot);
    }

    function watchFront(slot) {
      const doc = viewerDocument(slot.frame);
      if (!doc) return;
      const c = clock(doc);
      if (!c) return;
      const landing = c.max > options.holdSeconds ? c.max - options.holdSeconds : c.max;
      if (slot.seeking) {
        // The seek to the start has paused the playback; go on once that is drawn (or give up
        // on the replay after SEEK_TIMEOUT_MS, leaving the landing in view).
        const stuck = performance.now() - slot.seeking > SEEK_TIMEOUT_MS;
        if (!stuck && (c.now > 0.2 || !setPaused(doc, false))) return;
        slot.seeking = false;
        slot.lastTime = -1;
      }
      // Nothing else pauses the throw in front (the client's bar is hidden, its space key
      // stopped): a click that was lost must not leave it standing still.
      if (!slot.shown && slot.lastTime === c.now && isPaused(doc)) setPaused(doc, false);
      const looped = slot.lastTime > 0 && c.now + 0.5 < slot.lastTime;
      slot.lastTime = c.now;
      options.onClock(slot, c.now >= landing);
      if (!slot.landed && c.now >= landing) {
        slot.landed = true;
        if (!standby && !loading) startStandby();
        options.onLanded(slot);
      }
      if ((c.now >= landing + options.shownAfterLandingS || looped) && !slot.shown) {
        slot.shown = true;
        slot.replaying = false;
        options.onShown(slot);
      }
    }

    /** Play the throw in front again from its start (seeking the loaded recording). */
    function replay() {
      const slot = front;
      const doc = slot && viewerDocument(slot.frame);
      const s = doc && slider(doc);
      if (!s || !playButton(doc)) return false;
      // Home on the slider seeks to 0 and pauses (viser's onChange); watchFront plays it on.
      s.dispatchEvent(new KeyboardEvent("keydown", { key: "Home", code: "Home", bubbles: true }));
      slot.seeking = performance.now();
      slot.replaying = true;
      slot.shown = false;
      slot.landed = true; // its standby is started already
      slot.lastTime = -1;
      schedule();
      return true;
    }

    /** Stop showing throws (another phase): both viewers closed. */
    function stop() {
      front = null;
      loading = null;
      standby = null;
      for (const f of frames) {
        f.classList.remove("front");
        if (f.getAttribute("src")) f.src = "about:blank";
      }
    }

    return {
      load,
      replay,
      stop,
      get front() { return front; },
      get loading() { return loading; },
      get standby() { return standby; },
    };
  }

  window.ThrowLabViewer = { create, viewComplete };
})();
