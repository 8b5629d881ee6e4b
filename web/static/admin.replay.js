// ThrowLab dashboard: the 3D replay of one throw, the viser client in an iframe with our own
// playback bar. Plain JavaScript, no dependency, no build step. Exposes window.ThrowReplay.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);

  function viewerUrl(recordingUrl, frame) {
    // The same viser client and flags as the participant page (web/static/participant.js), and
    // its field of view for a view narrower than the recordings' design (view_camera.js): the
    // replay's 4:3 box cut off the robot's wind-up at the left and top.
    const fov = frame && window.throwlabViewCamera ? window.throwlabViewCamera.query(frame) : "";
    return `/viser/?playbackPath=${encodeURIComponent(recordingUrl)}&hideViserLogo${fov}`;
  }

  // A recording ends with a hold of this long on the landing (the participant rates meanwhile).
  const REPLAY_HOLD_SECONDS = 60.0; // = HOLD_SECONDS in server/participants/recording.py (a test checks)

  // The replay's own bar: it spans the throw (lead-in, flight, landing) and not the hold after
  // it, which the viser client's bar would include (so the throw filled its first 5 %). It drives
  // the client's playback through the controls of the client's bar, which stays hidden.
  function replayControls(viewer) {
    let timer = null;
    let staleDoc = null; // the previous throw's document, until the new one replaces it
    // Whether the client plays, from its clock: its time moved within the last 300 ms. A click
    // or seek takes effect a frame later: the clock's moves until then say nothing.
    let lastNow = NaN;
    let movedAt = 0;
    let settleUntil = 0;
    let stoppedAtLanding = false; // paused there by us: not again until the next play
    const settle = () => { settleUntil = performance.now() + 250; };
    const client = () => {
      let doc = null;
      try {
        doc = viewer.contentDocument;
      } catch (err) {
        return null;
      }
      if (!doc || doc === staleDoc || doc.location.href === "about:blank") return null;
      adopt(doc);
      const slider = doc.querySelector('[role="slider"]');
      if (!slider) return null;
      const bar = slider.closest(".mantine-Paper-root");
      return {
        doc, slider,
        now: parseFloat(slider.getAttribute("aria-valuenow")),
        max: parseFloat(slider.getAttribute("aria-valuemax")),
        playButton: bar && bar.querySelector("button"),
        timeInput: bar && bar.querySelector("input.mantine-NumberInput-input"),
      };
    };
    const landingOf = (c) => (c.max > REPLAY_HOLD_SECONDS ? c.max - REPLAY_HOLD_SECONDS : c.max);
    const paused = () => performance.now() - movedAt > 300;

    function show(c) {
      const landing = landingOf(c);
      const at = Math.min(c.now, landing);
      const range = $("replay-time");
      range.max = landing.toFixed(2);
      if (document.activeElement !== range) range.value = at.toFixed(2);
      $("replay-clock").textContent = `${at.toFixed(1)} / ${landing.toFixed(1)} s`;
      range.setAttribute("aria-valuetext", `${at.toFixed(1)} of ${landing.toFixed(1)} seconds`);
      $("replay-play").textContent = paused() ? "Play" : "Pause";
    }

    // The client's time field: typing a time there seeks (and pauses) its playback.
    function seek(c, seconds) {
      if (!c.timeInput) return;
      const win = c.doc.defaultView;
      const setter = Object.getOwnPropertyDescriptor(win.HTMLInputElement.prototype, "value").set;
      setter.call(c.timeInput, seconds.toFixed(2));
      c.timeInput.dispatchEvent(new win.Event("input", { bubbles: true }));
      movedAt = 0; // a seek pauses the client
      lastNow = parseFloat(seconds.toFixed(2));
      settle();
    }

    function togglePlay(c) {
      if (!c.playButton) return;
      const wasPaused = paused();
      if (wasPaused && c.now >= landingOf(c) - 0.01) seek(c, 0); // at the end: from the start
      c.playButton.click();
      movedAt = wasPaused ? performance.now() : 0;
      stoppedAtLanding = false;
      settle();
    }

    $("replay-time").oninput = () => {
      const c = client();
      if (c) seek(c, parseFloat($("replay-time").value));
    };
    $("replay-play").onclick = () => {
      const c = client();
      if (c) togglePlay(c);
    };
    return {
      // Follow the recording the iframe is loading now (call it when its src changes).
      start() {
        clearInterval(timer);
        staleDoc = viewer.contentDocument;
        $("replay-bar").hidden = true;
        lastNow = NaN;
        movedAt = 0;
        stoppedAtLanding = false;
        timer = setInterval(() => {
          const c = client();
          if (!c || !Number.isFinite(c.now) || !Number.isFinite(c.max) || c.max <= 0) return;
          $("replay-bar").hidden = false;
          if (c.now !== lastNow) {
            if (Number.isFinite(lastNow) && performance.now() > settleUntil) movedAt = performance.now();
            lastNow = c.now;
          }
          // Once the throw has landed, stop there: the hold shows the same picture anyway.
          if (!paused() && !stoppedAtLanding && c.now >= landingOf(c) + 0.5 && c.playButton) {
            c.playButton.click();
            movedAt = 0;
            stoppedAtLanding = true;
            settle();
          }
          show(c);
        }, 100);
      },
    };
  }

  // The viewer is the same-origin viser client: hide its notifications (e.g. "software WebGL")
  // as the participant page does, and its playback bar (ours is under the view).
  function adopt(doc) {
    if (!doc.head || doc.getElementById("throwlab-admin-style")) return;
    const style = doc.createElement("style");
    style.id = "throwlab-admin-style";
    style.textContent = '.mantine-Paper-root:has([role="slider"]) { display: none !important; }\n'
      + ".mantine-Notifications-root { display: none !important; }\n";
    doc.head.append(style);
  }

  window.ThrowReplay = { controls: replayControls, viewerUrl };
})();
