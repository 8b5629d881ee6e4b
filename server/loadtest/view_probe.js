// Injected by `throwlab bench view` (server/loadtest/view.py) into the participant page before
// its own script runs, after the pixel rule (web/static/view_pixels.js). It times each rating from outside the page's code, so that two versions
// of the page (today's and the baseline) are measured by the same rule:
//
//   click      the rating button's click event (event.timeStamp: when the browser got the input,
//              so a busy main thread counts against the page)
//   dispatched when the click event reached the page (before it, the page cannot have reacted:
//              the browser tests judge the controls from here)
//   answer     the rating request's response has arrived (resource timing)
//   fetched    the next throw's recording has arrived (the first fetch of it, in any frame)
//   started    the viewer of the next throw has its playback running (viser's slider exists in
//              the frame that fetched the recording, or its player reports that recording)
//   playing    that viewer is the front of the view (not covered by another frame or a loading
//              notice), its picture is complete (the floor and the robot, ball or target drawn)
//              and its playback clock has moved: the participant sees the next throw play.
//
// The page exposes its state as window.throwlab.state (both versions); nothing else of the page
// is used. Times are performance.now() of the top page (frames' clocks are converted).
(() => {
  if (window.top !== window) return;
  // front(), complete() and census() are exposed for the browser tests of the view, which sample
  // with them.
  const probe = { ratings: [], current: null, front: (box) => front(box),
    complete: (doc) => complete(doc), census: (doc) => census(doc) };
  window.__viewProbe = probe;

  // The pixel rule is web/static/view_pixels.js (window.throwlabViewPixels), injected before this
  // probe (server/loadtest/view.py: PROBE_SCRIPTS): a picture is complete when it shows the robot
  // (the overview, the start of the flight), or the floor with the ball or the target (the
  // landing shot).
  const census = (doc) => window.throwlabViewPixels.census(doc);
  function complete(doc) {
    const c = census(doc);
    return c !== null && window.throwlabViewPixels.complete(c);
  }

  // The element the participant sees on top in the view box: among the box's children that are
  // drawn and cover most of it, the highest in stacking order (z-index, then document order).
  function front(box) {
    const area = box.clientWidth * box.clientHeight;
    let best = null;
    let bestZ = -Infinity;
    for (const el of box.children) {
      const style = getComputedStyle(el);
      if (el.hidden || style.display === "none" || style.visibility !== "visible") continue;
      if (parseFloat(style.opacity) < 0.5) continue;
      const rect = el.getBoundingClientRect();
      if (rect.width * rect.height < area * 0.5) continue;
      const z = style.position === "static" ? 0 : parseInt(style.zIndex, 10) || 0;
      if (z >= bestZ) {
        best = el;
        bestZ = z;
      }
    }
    return best;
  }

  const toTop = (win, t) => t + win.performance.timeOrigin - performance.timeOrigin;

  function fetchedAt(win, path, after) {
    let first = null;
    for (const e of win.performance.getEntriesByType("resource")) {
      if (!e.name.includes(path)) continue;
      const start = toTop(win, e.startTime);
      if (start < after - 1) continue;
      const end = toTop(win, e.responseEnd);
      if (first === null || end < first) first = end;
    }
    return first;
  }

  // A viewer's playback clock (s) for the recording at `path`, or null before it plays it:
  // viser's file playback shows it on its slider; the player of viewer_feed.js (one viewer
  // playing throw after throw) reports it with the recording's URL.
  function playbackTime(win, doc, path) {
    const player = win.throwlabPlayer;
    if (player) {
      const clock = player.clock();
      return clock && new URL(clock.url, location.href).pathname === path ? clock.now : null;
    }
    const slider = doc.querySelector('[role="slider"]');
    return slider ? parseFloat(slider.getAttribute("aria-valuenow")) : null;
  }

  function tick() {
    const c = probe.current;
    if (!c) return;
    const now = performance.now();
    const state = window.throwlab && window.throwlab.state;
    if (!c.path && state) {
      if (state.phase !== "rating" || !state.throw) {
        c.end = "left the rating phase";
        finish(c);
        return;
      }
      if (state.throw.id !== c.throwId) {
        c.nextId = state.throw.id;
        c.path = new URL(state.throw.recording_url, location.href).pathname;
      }
    }
    if (c.path) {
      const box = document.querySelector(".viewer-wrap");
      for (const frame of document.querySelectorAll(".viewer-wrap iframe")) {
        let win, doc;
        try {
          win = frame.contentWindow;
          doc = frame.contentDocument;
        } catch (err) {
          continue;
        }
        if (!win || !doc || fetchedAt(win, c.path, c.click) === null) continue;
        const time = playbackTime(win, doc, c.path);
        if (time === null) continue;
        if (c.started === undefined) c.started = now;
        if (box && front(box) === frame && time > 0 && complete(doc)) {
          c.playing = now;
          c.fetched = Math.min(...[window, win].map((w) => fetchedAt(w, c.path, c.click))
            .filter((t) => t !== null));
          finish(c);
          return;
        }
      }
    }
    requestAnimationFrame(tick);
  }

  function finish(c) {
    for (const e of performance.getEntriesByType("resource")) {
      if (e.name.endsWith("/rating") && e.startTime >= c.click - 1) {
        c.answer = e.responseEnd;
        break;
      }
    }
    probe.ratings.push(c);
    probe.current = null;
  }

  window.addEventListener("click", (event) => {
    const button = event.target.closest && event.target.closest("#label-buttons button");
    const state = window.throwlab && window.throwlab.state;
    if (!button || button.disabled || probe.current || !state || !state.throw) return;
    probe.current = { throwId: state.throw.id, click: event.timeStamp,
                      dispatched: performance.now() };
    requestAnimationFrame(tick);
  }, true);
})();
