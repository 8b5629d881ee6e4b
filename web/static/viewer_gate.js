// Runs in the viser client's document before the client itself (server/app.py puts it first in
// the client's <head>). participant.viewer.js starts the next throw's viewer while the participant
// still rates the current one, on a placeholder recording path; this holds the client's fetch of
// that path until the page opens the gate with the real recording's URL, so the client has
// started (and only the recording is left to load) when the rating is answered. Installed before
// any of the client's code runs, the wrapper cannot miss the client's request. Any other path is
// fetched as usual (the dashboard's replay, a throw loaded directly).
"use strict";

(() => {
  const PLACEHOLDER = "/viser/throwlab-standby.viser";
  const realFetch = window.fetch.bind(window);
  let open;
  const gate = new Promise((resolve) => { open = resolve; });
  window.throwlabOpenGate = (url) => open(url);
  window.fetch = (input, init) => {
    const url = typeof input === "string" ? input : input && input.url;
    if (url && url.includes(PLACEHOLDER)) return gate.then((real) => realFetch(real, init));
    return realFetch(input, init);
  };
})();
