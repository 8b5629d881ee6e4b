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
// viewComplete and view_pixels.js). Until then the previous picture stays in view.
//
// Playback: the player's clock (seconds; the recording's length). A recording ends with a hold of
// holdSeconds on the landing; the landing is at max - hold. A replay seeks the loaded recording
// back to the start instead of loading it again.
//
// Fallback: when the feed cannot take over a viewer's client (throwlabPlayer.failed: a viser
// release changed what viewer_feed.js relies on), the page plays every throw in viser's own
// player instead (?playbackPath=<recording>, one fresh viewer per throw and per replay, its
// clock read from its slider by viewer_feed.js), so the view still shows the throws.
"use strict";

(() => {
  const COMPLETE_TIMEOUT_MS = 8000; // a picture never judged complete is shown anyway after this

  // True when the viewer's opening picture (the overview) is complete: its 3D canvas shows the
  // robot (its blue joint housings) and the floor (light neutral grey): the strict half of the
  // pixel rule of view_pixels.js (which also accepts the ball in flight or the target of the
  // landing shot, where the camera has left the robot).
  function viewComplete(doc) {
    const pixels = window.throwlabViewPixels;
    const counts = pixels.census(doc);
    return counts !== null && pixels.overviewComplete(counts);
  }

  // view_camera.js widens the field of view for a view narrower than the recordings' design.
  // Without ?playbackPath= the client is viser's live viewer, which viewer_feed.js feeds; with it
  // (the fallback, `url` the recording), viser's own player.
  function viewerUrl(frame, url) {
    const playback = url ? "&playbackPath=" + encodeURIComponent(url) : "";
    return "/viser/?hideViserLogo" + playback + window.throwlabViewCamera.query(frame);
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
    let playback = false; // the feed failed: every throw in viser's own player (see above)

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
      const reuse = !again && !playback && front && !front.failed && viewerDocument(front.frame) === front.doc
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
      slot.frame.src = viewerUrl(slot.frame, playback ? slot.url : null);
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
      if (player.failed && !player.playback) {
        playback = true; // this viewer cannot be fed: viser's own player, from now on
        startViewer(slot);
        return;
      }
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
      if (slot.replaced && slot.replaced !== slot.frame) slot.replaced.src = "about:blank";
      slot.replaced = null;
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
      if (player.playback) {
        // viser's own player plays one recording from its start: a fresh one behind this one
        slot.replaced = slot.frame;
        slot.since = performance.now();
        startViewer(slot);
        loading = slot;
      } else {
        player.seek(0);
      }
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
