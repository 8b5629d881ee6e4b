// ThrowLab participant page: one page for the whole session, driven by the server's state
// (GET /api/participants/{token}). Plain JavaScript, no build step, no third-party code.
//
// Robustness: every request is retried with backoff while the network or the server is away
// (a "Reconnecting" notice shows); a rating is kept in localStorage until the server has answered
// it and re-sent after a reload (the server treats a repeated rating as a no-op), so no click is
// lost. Reloading the page or restarting the server resumes at the same throw.
//
// Words: every string this script shows comes from the translation table the server put in the
// page (t("key", values); server/core/strings.py), every text from the study's configuration
// (rendered and sanitised on the server, in the page already). A test fails on a participant-
// facing string written here.
//
// "Shown": the 3D view (participant.viewer.js) plays the throw's recording in viser's client and
// reports when the landing has been in view SHOWN_AFTER_LANDING_S; the page then reports the
// throw shown and enables rating. A recording ends with a hold of VIEW_HOLD_SECONDS on the
// landing, so the landing is at the recording's length minus the hold.
"use strict";

(() => {
  const VIEW_HOLD_SECONDS = 60.0; // = HOLD_SECONDS in server/participants/recording.py (a test checks)
  const SHOWN_AFTER_LANDING_S = 0.6; // the landing stays in view this long before rating opens
  const VIEW_TIMEOUT_MS = 20000; // no playback by then: reload the view (longer each time)
  const MAX_BACKOFF_MS = 8000;
  const REDIRECT_DELAY_MS = 4000; // the completion code stays in view this long before the redirect

  const token = decodeURIComponent(location.pathname.replace(/\/+$/, "").split("/").pop() || "");
  const apiBase = `/api/participants/${encodeURIComponent(token)}`;
  const pendingKey = `throwlab:${token}:pending-rating`;

  const $ = (id) => document.getElementById(id);
  const t = window.ThrowLabText.t;
  // What the page knows of the study's rating conditions beyond their labels (the server's
  // registry, study/conditions.py): each one's hit label and the spoken names of labels shown as
  // symbols (the stars).
  const CONDITIONS = JSON.parse($("throwlab-conditions").textContent);
  const conditionOf = (name) => CONDITIONS[name] || { hit: null, spoken: {} };
  const questionnaire = window.ThrowLabQuestionnaire;

  let state = null; // last ParticipantState from the server
  let busy = false; // a state-changing request is in flight
  let view = null; // the throw in the 3D view: {id, url, reported, shownAt, slot, watchdog, ...}

  // ---- network ---------------------------------------------------------------------------

  class ApiError extends Error {
    constructor(status, detail) {
      super(detail);
      this.status = status;
    }
  }

  const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));
  let offlineCount = 0;

  function setOffline(offline) {
    const notice = $("notice");
    if (offline) {
      notice.textContent = t("notice.offline");
      notice.hidden = false;
    } else if (!notice.dataset.sticky) {
      notice.hidden = true;
    }
  }

  // One API call; retried with exponential backoff on network errors and 5xx answers. Resolves
  // with the JSON body of a 2xx answer; rejects with ApiError on any other 4xx.
  async function request(method, path, body) {
    let delay = 400;
    for (;;) {
      let res;
      try {
        res = await fetch(apiBase + path, {
          method,
          cache: "no-store",
          headers: body === undefined ? {} : { "Content-Type": "application/json" },
          body: body === undefined ? undefined : JSON.stringify(body),
        });
      } catch (err) {
        res = null; // network down or server restarting
      }
      if (res && res.status < 500 && res.status !== 408 && res.status !== 429) {
        if (offlineCount) {
          offlineCount = 0;
          setOffline(false);
        }
        const data = await res.json().catch(() => ({}));
        if (!res.ok) throw new ApiError(res.status, data.detail || res.statusText);
        return data;
      }
      offlineCount += 1;
      setOffline(true);
      await sleep(Math.max(delay, retryAfterMs(res)) + Math.random() * 200);
      delay = Math.min(delay * 2, MAX_BACKOFF_MS);
    }
  }

  // A 503's Retry-After (the database restarting, a full disk), capped at the longest backoff.
  function retryAfterMs(res) {
    const seconds = res ? parseFloat(res.headers.get("Retry-After") || "") : NaN;
    return Number.isFinite(seconds) ? Math.min(seconds * 1000, MAX_BACKOFF_MS) : 0;
  }

  // ---- phases ----------------------------------------------------------------------------

  function showPhase(phase) {
    const changed = document.body.dataset.phase !== phase;
    document.body.dataset.phase = phase;
    for (const section of document.querySelectorAll("main > section")) {
      section.hidden = section.dataset.phase !== phase;
    }
    if (changed && phase !== "rating") {
      const heading = document.querySelector(`section[data-phase="${phase}"] h1`);
      if (heading) {
        heading.tabIndex = -1;
        heading.focus({ preventScroll: true });
      }
      window.scrollTo(0, 0);
    }
  }

  function showError(text) {
    $("error-text").textContent = text;
    showPhase("error");
  }

  function render(next) {
    state = next;
    $("study-title").textContent = next.study && next.study.title ? next.study.title : t("page.title");
    document.title = $("study-title").textContent;
    let header = "";
    if (next.phase === "rating" && next.iteration) {
      const values = { part: next.condition_index + 1, parts: next.n_conditions,
        iteration: next.iteration, max: next.max_iterations };
      header = t(next.n_conditions > 1 ? "progress.part_throw" : "progress.throw", values);
    }
    if (next.phase !== "rating") {
      stopView();
      stopRobot();
    }
    switch (next.phase) {
      case "consent":
        $("consent-button").disabled = !$("consent-checkbox").checked; // a restored tick counts
        break;
      case "declined":
        if (next.return_url) {
          location.assign(next.return_url);
          return;
        }
        break;
      case "instructions":
        fillControlsHelp($("instructions-controls"), next.condition, next.labels);
        break;
      case "rating":
        renderRating(next);
        break;
      case "break":
        fillControlsHelp($("break-controls"), next.condition, next.labels);
        break;
      case "questionnaire":
        questionnaire.render(next.questionnaire || []);
        break;
      case "done":
        renderDone(next.completion_code, next.completion_url);
        break;
      default:
        showError(t("error.unknown_step"));
        return;
    }
    // While the previous landing is still in view (the next throw loads behind it) the header
    // names the throw in view: it changes when the next throw starts (onFront).
    if (next.phase === "rating" && previousInView()) view.header = header;
    else $("progress").textContent = header;
    showPhase(next.phase);
  }

  // The throw to rate is loading behind the previous one, whose landing is still on screen.
  function previousInView() {
    return Boolean(view && !view.playing && viewer.front);
  }

  // A state-changing call whose answer is the next state.
  async function act(method, path, body) {
    if (busy) return;
    busy = true;
    try {
      render(await request(method, path, body));
    } catch (err) {
      console.error(err);
      await recover(err);
    } finally {
      busy = false;
    }
  }

  // After a 4xx: show it if the link is bad, otherwise re-read the state and carry on.
  async function recover(err) {
    if (err instanceof ApiError && err.status === 404 && !state) {
      showError(t("error.bad_link"));
      return;
    }
    try {
      render(await request("GET", ""));
    } catch (again) {
      console.error(again); // for the researchers' console; the participant reads the table's text
      showError(t("error.generic"));
    }
  }

  // ---- instructions and break ------------------------------------------------------------

  function fillControlsHelp(container, condition, labels) {
    container.replaceChildren();
    // The condition's text, rendered and sanitised by the server into a <template>.
    const template = document.querySelector(`template.condition-text[data-condition="${CSS.escape(condition || "")}"]`);
    const text = document.createElement("div");
    text.className = "study-text condition-help";
    if (template) text.append(template.content.cloneNode(true));
    const preview = document.createElement("div");
    preview.className = "preview";
    preview.setAttribute("aria-hidden", "true");
    for (const label of labels || []) preview.append(labelButton(label, condition, true));
    container.append(text, preview);
  }

  // ---- rating ----------------------------------------------------------------------------

  // A label shown as a symbol (a star) has a spoken name; a worded label is its words.
  const spokenName = (label, condition) => conditionOf(condition).spoken[label.value];
  const labelName = (label, condition) => spokenName(label, condition) || label.text;

  function labelButton(label, condition, preview) {
    const button = document.createElement("button");
    const symbols = Object.keys(conditionOf(condition).spoken).length > 0;
    button.type = "button";
    button.className = `label-button${symbols ? " stars" : ""}`
      + `${label.value === conditionOf(condition).hit ? " hit" : ""}`;
    button.dataset.label = label.value;
    const text = document.createElement("span");
    text.className = "label-text";
    text.textContent = label.text;
    const key = document.createElement("kbd");
    key.textContent = label.key.toUpperCase();
    key.setAttribute("aria-hidden", "true"); // announced by aria-keyshortcuts
    button.append(text, key);
    if (preview) {
      button.tabIndex = -1;
    } else {
      // Stars are shown as symbols: they get a spoken name. A worded label keeps its visible
      // words as its name (a different aria-label would not match what a voice user says).
      if (spokenName(label, condition)) {
        button.setAttribute("aria-label", t("rating.button_name",
          { name: labelName(label, condition), key: label.key.toUpperCase() }));
      }
      button.setAttribute("aria-keyshortcuts", label.key.toUpperCase());
      button.addEventListener("click", () => rate(label.value));
    }
    return button;
  }

  function renderRating(next) {
    const box = $("label-buttons");
    const signature = `${next.condition}:${next.labels.map((l) => l.value).join(",")}`;
    if (box.dataset.signature !== signature) {
      box.replaceChildren(...next.labels.map((l) => labelButton(l, next.condition, false)));
      box.dataset.signature = signature;
    }
    const current = next.throw;
    if (!current) {
      // No throw to show yet (should not happen); look again shortly.
      setControls(false);
      $("rating-status").textContent = t("rating.wait");
      stopView();
      setTimeout(() => !busy && request("GET", "").then(render).catch(recover), 2000);
      return;
    }
    const distance = Math.hypot(current.target[0], current.target[1]);
    $("target-info").textContent = t("rating.target", { distance: distance.toFixed(2) });
    for (const b of box.querySelectorAll("button")) b.classList.remove("chosen");
    if (current.robot) {
      renderRobot(current);
      return;
    }
    stopRobot();
    if (!view || view.id !== current.id) startView(current);
    // On once the throw has been shown in this page: after a reload, once it has played again.
    setControls(view && view.id === current.id && view.shownAt !== null);
  }

  function setControls(enabled) {
    const ready = Boolean(enabled) && !busy && !(view && view.replaying);
    for (const b of $("label-buttons").querySelectorAll("button")) b.disabled = !ready;
    $("replay-button").disabled = !ready;
    // "Watch the throw" once it starts; until then the previous throw's "Thanks" stays.
    if (ready || !previousInView()) {
      $("rating-status").textContent = ready ? t("rating.rate") : t("rating.watch");
    }
  }

  async function rate(value) {
    const watched = view || robotWait; // the 3D view, or the real robot
    if (busy || !state || state.phase !== "rating" || !state.throw || !watched) return;
    if (view ? view.shownAt === null || view.replaying : !state.throw.shown) return;
    const throwId = state.throw.id;
    const responseTime =
      watched.shownAt === null ? null : Math.round(performance.now() - watched.shownAt);
    const pending = { throwId, label: value, responseTime };
    localStorage.setItem(pendingKey, JSON.stringify(pending));
    busy = true;
    for (const b of $("label-buttons").querySelectorAll("button")) {
      b.disabled = true;
      b.classList.toggle("chosen", b.dataset.label === value);
    }
    $("replay-button").disabled = true;
    // No highlight carried to the next throw: the clicked button loses the focus (a touch
    // screen's tap leaves it focused, and :hover on it, until the next tap elsewhere).
    if (document.activeElement instanceof HTMLElement) document.activeElement.blur();
    $("rating-status").textContent = t("rating.thanks");
    try {
      await sendRating(pending);
    } finally {
      busy = false;
    }
  }

  async function sendRating(pending) {
    const body = { label: pending.label };
    if (pending.responseTime !== null && pending.responseTime >= 0) {
      body.response_time_ms = pending.responseTime;
    }
    try {
      const next = await request("POST", `/throws/${pending.throwId}/rating`, body);
      localStorage.removeItem(pendingKey);
      render(next);
    } catch (err) {
      localStorage.removeItem(pendingKey);
      await recover(err); // 409: not the current throw any more; re-read where we are
    }
  }

  function takePending() {
    try {
      const pending = JSON.parse(localStorage.getItem(pendingKey) || "null");
      return pending && typeof pending.throwId === "number" ? pending : null;
    } catch (err) {
      return null;
    }
  }

  // ---- a real robot (executor "external") -------------------------------------------------
  // The participant watches the robot in the room, so there is no 3D view: the page says that
  // the robot is about to throw (or is paused) and asks the server every ROBOT_POLL_MS until the
  // robot bridge has reported the throw executed (the server then marks it shown); then the
  // rating opens.

  const ROBOT_POLL_MS = 100;
  let robotWait = null; // the robot's throw being waited for: {id, shownAt, timer}

  function renderRobot(thrown) {
    stopView();
    if (!robotWait || robotWait.id !== thrown.id) {
      stopRobot();
      robotWait = { id: thrown.id, shownAt: null, timer: null };
    }
    const w = robotWait;
    const panel = $("robot-status");
    panel.hidden = false;
    panel.dataset.robot = thrown.robot;
    $("viewer-status").hidden = true;
    $("replay-button").hidden = true;
    if (thrown.shown) {
      if (w.shownAt === null) w.shownAt = performance.now();
      panel.textContent = t("robot.thrown");
      setControls(true);
      return;
    }
    const paused = thrown.robot === "paused";
    panel.textContent = paused ? t("robot.paused") : t("robot.about_to_throw");
    setControls(false);
    $("rating-status").textContent = paused ? t("robot.status_paused") : t("robot.status_watch");
    clearTimeout(w.timer);
    w.timer = setTimeout(() => pollRobot(w), ROBOT_POLL_MS);
  }

  async function pollRobot(w) {
    if (robotWait !== w) return;
    if (busy) {
      w.timer = setTimeout(() => pollRobot(w), ROBOT_POLL_MS);
      return;
    }
    try {
      const next = await request("GET", "");
      if (robotWait === w && !busy) render(next);
      else if (robotWait === w) w.timer = setTimeout(() => pollRobot(w), ROBOT_POLL_MS);
    } catch (err) {
      await recover(err);
    }
  }

  function stopRobot() {
    if (!robotWait) return;
    clearTimeout(robotWait.timer);
    robotWait = null;
    $("robot-status").hidden = true;
    $("replay-button").hidden = false;
  }

  // ---- the 3D view (participant.viewer.js) ---------------------------------------------
  // `view` is the current throw as this page shows it; `viewer` holds the frames. The throw
  // counts as shown when the viewer reports it (landing + SHOWN_AFTER_LANDING_S); after a reload
  // it plays again first. Rating and replay are off from a rating click until the next throw has
  // been shown, and during a replay.

  const viewer = window.ThrowLabViewer.create({
    frames: [$("viewer-a"), $("viewer-b")],
    holdSeconds: VIEW_HOLD_SECONDS,
    shownAfterLandingS: SHOWN_AFTER_LANDING_S,
    onKey: (event) => onKey(event),
    onFront: (slot) => {
      if (!view || view.slot !== slot) return;
      view.playing = true;
      clearTimeout(view.watchdog);
      $("viewer-status").hidden = true;
      if (view.header !== undefined) $("progress").textContent = view.header;
      if (!view.replaying && view.shownAt === null) $("rating-status").textContent = t("rating.watch");
    },
    onLanded: () => {},
    // for landing_inset.js: the throw in front and whether it has come down
    onClock: (slot, landed) => {
      const thrown = view && view.slot === slot ? view.thrown : null;
      document.dispatchEvent(new CustomEvent("throwlab:playback",
        { detail: { throw: thrown, landed } }));
    },
    onShown: (slot) => {
      if (view && view.slot === slot) throwShown(view);
    },
  });

  function stopView() {
    if (!view) return;
    clearTimeout(view.watchdog);
    view = null;
    viewer.stop();
  }

  function startView(thrown) {
    if (view) clearTimeout(view.watchdog);
    view = {
      id: thrown.id,
      thrown,
      url: thrown.recording_url,
      reported: thrown.shown,
      // After a reload the response time runs from the moment the throw has been shown again,
      // not from the page load.
      shownAt: null,
      playing: false,
      replaying: false,
      slot: null,
      watchdog: null,
      attempts: 0,
    };
    loadView(view);
  }

  async function loadView(v) {
    // The previous throw stays in view until this one is drawn; with none, a notice.
    const status = $("viewer-status");
    status.textContent = t(v.attempts ? "rating.loading_again" : "rating.loading");
    status.hidden = Boolean(viewer.front) && !v.attempts;
    // Fetch the recording first (retried): it is cached (immutable), so the viewer's own request
    // is served from the cache and a dropped connection cannot leave the view half-loaded.
    await prefetch(v.url);
    if (view !== v) return;
    v.slot = viewer.load(v.url, v.attempts > 0);
    armWatchdog(v);
  }

  async function prefetch(url) {
    let delay = 400;
    for (;;) {
      try {
        const res = await fetch(url);
        if (res.ok || (res.status >= 400 && res.status < 500)) {
          await res.arrayBuffer();
          if (offlineCount) {
            offlineCount = 0;
            setOffline(false);
          }
          return;
        }
      } catch (err) {
        // retry below
      }
      offlineCount += 1;
      setOffline(true);
      await sleep(delay);
      delay = Math.min(delay * 2, MAX_BACKOFF_MS);
    }
  }

  function armWatchdog(v) {
    clearTimeout(v.watchdog);
    v.watchdog = setTimeout(() => {
      if (view !== v || v.playing) return;
      v.attempts += 1;
      loadView(v);
    }, VIEW_TIMEOUT_MS * (1 + v.attempts)); // a slow machine gets longer each time
  }

  // The viewer has had the landing in view long enough (or the playback looped).
  function throwShown(v) {
    if (v.replaying) {
      v.replaying = false;
      if (!busy) setControls(true);
      return;
    }
    if (!v.reported) reportShown(v);
    else if (v.shownAt === null) {
      v.shownAt = performance.now();
      if (!busy) setControls(true);
    }
  }

  async function reportShown(v) {
    if (v.reporting) return;
    v.reporting = true;
    try {
      const next = await request("POST", `/throws/${v.id}/shown`);
      if (view !== v) return;
      v.reported = true;
      v.shownAt = performance.now();
      if (!busy) render(next);
    } catch (err) {
      v.reporting = false;
      if (!busy) await recover(err);
    }
  }

  function replay() {
    const v = view;
    if (busy || !v || v.replaying || v.shownAt === null) return;
    if (!viewer.replay()) return;
    v.replaying = true;
    setControls(false);
    $("rating-status").textContent = t("rating.replaying");
    request("POST", `/throws/${v.id}/replayed`).catch(() => {});
  }

  // ---- questionnaire and completion ------------------------------------------------------

  async function sendAnswers(answers) {
    if (busy) return;
    busy = true;
    try {
      render(await request("POST", "/next", { from_phase: "questionnaire", answers }));
    } catch (err) {
      if (err instanceof ApiError && err.status === 422) {
        $("questionnaire-error").textContent = t("questionnaire.invalid", { problem: err.message });
        $("questionnaire-error").hidden = false;
      } else {
        await recover(err);
      }
    } finally {
      busy = false;
    }
  }

  let redirectTimer = null;

  // The end: the code, then (with a completion URL) the way back to the platform, taken by
  // itself after REDIRECT_DELAY_MS.
  function renderDone(code, completionUrl) {
    $("completion").hidden = !code;
    $("no-code").hidden = Boolean(code) || Boolean(completionUrl);
    $("code-hint").hidden = Boolean(completionUrl);
    $("completion-code").textContent = code || "";
    $("redirect").hidden = !completionUrl;
    if (completionUrl) {
      $("redirect-link").href = completionUrl;
      clearTimeout(redirectTimer);
      redirectTimer = setTimeout(() => location.assign(completionUrl), REDIRECT_DELAY_MS);
    }
  }

  async function copyCode() {
    const code = $("completion-code").textContent;
    try {
      await navigator.clipboard.writeText(code);
      $("copy-code").textContent = t("done.copied");
    } catch (err) {
      const range = document.createRange();
      range.selectNodeContents($("completion-code"));
      const selection = window.getSelection();
      selection.removeAllRanges();
      selection.addRange(range);
      $("copy-code").textContent = t("done.selected");
    }
  }

  // ---- client context -------------------------------------------------------------------

  // The browser as the consent records it: user agent, viewport, pixel ratio, WebGL renderer.
  function clientContext() {
    const context = {
      user_agent: navigator.userAgent.slice(0, 1000),
      viewport_width: Math.round(window.innerWidth),
      viewport_height: Math.round(window.innerHeight),
      device_pixel_ratio: window.devicePixelRatio || 1,
    };
    try {
      const gl = document.createElement("canvas").getContext("webgl");
      if (gl) {
        const info = gl.getExtension("WEBGL_debug_renderer_info");
        const renderer = gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER);
        if (renderer) context.webgl_renderer = String(renderer).slice(0, 500);
      }
    } catch (err) {
      // no WebGL: the renderer stays unknown
    }
    return context;
  }

  // Tab switches: logged once the participant has a session (never after declining).
  function pageEvent(kind) {
    if (!state || state.phase === "declined") return;
    fetch(`${apiBase}/page-events`, {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ kind, client_time_ms: Date.now() }),
      keepalive: true,
    }).catch(() => {});
  }

  // ---- keyboard --------------------------------------------------------------------------

  function onKey(event) {
    document.body.classList.add("keys-used"); // there is a keyboard: show the key hints
    if (event.ctrlKey || event.metaKey || event.altKey || event.repeat) return;
    const target = event.target;
    if (target && (target.tagName === "INPUT" || target.tagName === "TEXTAREA")) return;
    if (!state || state.phase !== "rating") return;
    const key = (event.key || "").toLowerCase();
    if (key === "r") {
      event.preventDefault();
      replay();
      return;
    }
    const label = state.labels.find((l) => l.key.toLowerCase() === key);
    if (label) {
      event.preventDefault();
      rate(label.value);
    }
  }

  // ---- start -----------------------------------------------------------------------------

  function wire() {
    $("consent-checkbox").addEventListener("change", () => {
      $("consent-button").disabled = !$("consent-checkbox").checked;
    });
    $("consent-form").addEventListener("submit", (event) => {
      event.preventDefault();
      if ($("consent-checkbox").checked) act("POST", "/consent", clientContext());
    });
    $("decline-button").addEventListener("click", () => act("POST", "/decline"));
    $("instructions-button").addEventListener("click",
      () => act("POST", "/next", { from_phase: "instructions" }));
    $("break-button").addEventListener("click", () => act("POST", "/next", { from_phase: "break" }));
    $("questionnaire-form").addEventListener("submit", (event) => {
      event.preventDefault();
      sendAnswers(questionnaire.answers(state.questionnaire || []));
    });
    $("questionnaire-skip").addEventListener("click",
      () => act("POST", "/next", { from_phase: "questionnaire" }));
    $("replay-button").addEventListener("click", replay);
    $("copy-code").addEventListener("click", copyCode);
    document.addEventListener("keydown", onKey);
    window.addEventListener("focus", () => pageEvent("focus"));
    window.addEventListener("blur", () => pageEvent("blur"));
  }

  async function start() {
    wire();
    if (!token) {
      showError(t("error.bad_link"));
      return;
    }
    let first;
    try {
      first = await request("GET", "");
    } catch (err) {
      await recover(err);
      return;
    }
    const pending = takePending();
    if (pending && first.phase === "rating" && first.throw && first.throw.id === pending.throwId) {
      // A rating was clicked but its answer never arrived: send it again (idempotent).
      render(first);
      busy = true;
      $("rating-status").textContent = t("rating.sending");
      try {
        await sendRating(pending);
      } finally {
        busy = false;
      }
      return;
    }
    if (pending) localStorage.removeItem(pendingKey);
    render(first);
  }

  // Exposed for the browser tests and for debugging in the console.
  window.throwlab = {
    get state() { return state; },
    get view() { return view; },
    get viewer() { return viewer; },
    get robot() { return robotWait; },
  };

  start();
})();
