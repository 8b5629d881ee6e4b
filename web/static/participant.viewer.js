// ThrowLab participant page, the 3D view: viser's client (served by us at /viser/, same origin)
// playing the throws' recordings, in two frames so that the participant never sees a blank or
// half-built picture. No words of its own (participant.js writes the notices).
//
// One viewer plays throw after throw: viewer_feed.js, in the client's document, hands the client
// one recording after another (window.throwlabPlayer), so the scene (robot, floor, lights,
// target, and the shaders drawing them) is built once and the next throw only moves what moves.
// The previous throw's landing stays in view until the next throw's start is drawn in its place.
//
// Two frames, "front" (the one seen) and "standby" (behind it, covered): a viewer is started
// in the standby frame for the first throw, or when the one in front failed or is stuck (load()
// with `again`), and is brought to the front only once its picture is complete: the robot and the
// floor drawn (viser draws with preserveDrawingBuffer, so the picture can be read from here; see
// viewComplete). Until then the previous picture stays in view.
//
// Playback: the player's clock (seconds; the recording's length). A recording ends with a hold of
// holdSeconds on the landing; the landing is at max - hold. A replay seeks the loaded recording
// back to the start instead of loading it again.
"use strict";

(() => {
  const SAMPLE_WIDTH = 240; // the picture is judged on a copy this wide (px)
  const COMPLETE_TIMEOUT_MS = 8000; // a picture never judged complete is shown anyway after this

  // True when the viewer's opening picture (the overview) is complete: its 3D canvas shows the
  // robot (its blue joint housings) and the floor (light neutral grey). The strict half of the
  // rule in tests/utils/view_pixels.py and the benchmark's probe (which also accept the ball in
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
  // Without ?playbackPath= the client is viser's live viewer, which viewer_feed.js feeds.
  function viewerUrl(frame) {
    return "/viser/?hideViserLogo" + window.throwlabViewCamera.query(frame);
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

  // The recording player of a viewer's document (viewer_feed.js), or null.
  function playerOf(doc) {
    return (doc && doc.defaultView && doc.defaultView.throwlabPlayer) || null;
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
    let loading = null; // the slot being loaded (in the front viewer, or a fresh one behind it)
    let timer = null;

    const standbyFrame = () => (front && front.frame === frames[0] ? frames[1] : frames[0]);

    // Hide the client's own panels and notifications (our page has the controls), and pass our
    // shortcuts on when the view has the keyboard focus.
    function adopt(doc) {
      if (doc.getElementById("throwlab-embed-style")) return;
      const style = doc.createElement("style");
      style.id = "throwlab-embed-style";
      style.textContent = ".mantine-Paper-root { display: none !important; }\n"
        + ".mantine-Notifications-root { display: none !important; }\n";
      doc.head.append(style);
      doc.defaultView.addEventListener("keydown", (event) => options.onKey(event), true);
    }

    /** Load the recording at `url`: in the viewer in front when it has one (its scene is built),
     * else in a fresh viewer behind the current picture; it is shown when its picture is
     * complete. `again`: a fresh viewer even if one is loading it (a stuck load). Returns its
     * slot. */
    function load(url, again) {
      if (loading && loading.url === url && !again) return loading;
      const slot = { url, frame: null, doc: null, since: performance.now(), requested: false,
        fresh: false, failed: false, landed: false, shown: false, replaying: false,
        lastTime: -1 };
      loading = slot;
      const reuse = !again && front && !front.failed && viewerDocument(front.frame) === front.doc
        && playerOf(front.doc);
      if (reuse) {
        slot.frame = front.frame;
        slot.doc = front.doc;
        watchLoading(slot); // hands it the recording now, not at the next animation frame
      } else {
        startViewer(slot);
      }
      schedule();
      return slot;
    }

    // A fresh viewer for `slot` in the frame behind the picture.
    function startViewer(slot) {
      slot.fresh = true;
      slot.frame = standbyFrame();
      slot.doc = null;
      slot.requested = false;
      slot.oldDoc = slot.frame.contentDocument;
      slot.frame.src = viewerUrl(slot.frame);
    }

    function schedule() {
      if (timer === null) timer = requestAnimationFrame(tick);
    }

    function tick() {
      timer = null;
      if (loading) watchLoading(loading);
      // While the viewer in front loads the next throw its clock is that throw's.
      if (front && !(loading && loading.frame === front.frame)) watchFront(front);
      if (loading || front) schedule();
    }

    function watchLoading(slot) {
      if (!slot.doc) {
        const doc = viewerDocument(slot.frame);
        if (!doc || doc === slot.oldDoc || !playerOf(doc)) return;
        slot.doc = doc;
        adopt(doc);
      }
      const player = playerOf(slot.doc);
      if (!slot.requested) {
        if (!player.connected) return; // the client is not running yet
        slot.requested = true;
        // Judged as soon as the client has drawn it (in that animation frame), not at the
        // page's next one. A recording the viewer in front cannot play is tried once in a
        // fresh viewer; after that participant.js's watchdog loads it again.
        player.load(slot.url).then(() => {
          if (loading === slot) watchLoading(slot);
        }, () => {
          if (loading !== slot || slot.fresh) return;
          if (front && front.frame === slot.frame) front.failed = true;
          startViewer(slot);
        });
        return;
      }
      const c = player.clock(); // once the client has drawn the recording's start
      if (!c || c.url !== slot.url) return;
      const late = performance.now() - slot.since > COMPLETE_TIMEOUT_MS;
      if (viewComplete(slot.doc) || late) {
        player.play();
        bringToFront(slot);
      }
    }

    function bringToFront(slot) {
      const previous = front;
      front = slot;
      loading = null;
      slot.frame.classList.add("front");
      slot.frame.removeAttribute("aria-hidden");
      slot.frame.inert = false;
      for (const f of frames) {
        if (f === slot.frame) continue;
        f.classList.remove("front");
        f.setAttribute("aria-hidden", "true");
        f.inert = true;
      }
      // The old picture is covered now; free its viewer.
      if (previous && previous.frame !== slot.frame) previous.frame.src = "about:blank";
      options.onFront(slot);
    }

    function watchFront(slot) {
      const player = playerOf(viewerDocument(slot.frame));
      const c = player && player.clock();
      if (!c || c.url !== slot.url) return;
      const landing = c.max > options.holdSeconds ? c.max - options.holdSeconds : c.max;
      const looped = slot.lastTime > 0 && c.now + 0.5 < slot.lastTime;
      slot.lastTime = c.now;
      options.onClock(slot, c.now >= landing);
      if (!slot.landed && c.now >= landing) {
        slot.landed = true;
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
      const player = slot && playerOf(viewerDocument(slot.frame));
      if (!player || loading || !player.clock()) return false;
      player.seek(0);
      player.play();
      slot.replaying = true;
      slot.shown = false;
      slot.lastTime = -1;
      schedule();
      return true;
    }

    /** Stop showing throws (another phase): both viewers closed. */
    function stop() {
      front = null;
      loading = null;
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
    };
  }

  window.ThrowLabViewer = { create, viewComplete };
})();
