// The top-down inset of the landing zone ([view] landing_inset = true in the study's
// configuration; the page includes this script only then). Once the ball has landed in the 3D
// view, a small picture from above shows the target and where the ball came down, at a fixed
// scale, nothing else: no rings or scale that would suggest where a rating's borders lie.
//
// participant.js tells it how the playback goes with a "throwlab:playback" event on the document
// (detail: {throw, landed}: the state's throw in the view, and whether its playback has reached
// the landing); a replay hides the inset again until the ball lands again.
"use strict";

(() => {
  const HALF_ALONG_M = 0.8; // floor shown either side of the target along the throw (m)
  const HALF_ACROSS_M = 0.4; // and across it
  const CROSS_ARM_M = 0.16; // the landing cross, as in the 3D view (recording.MARKER_ARM)
  const CROSS_BAR_M = 0.022;
  const EDGE_M = 0.05; // a landing beyond the picture is drawn this far inside its edge
  const SVG = "http://www.w3.org/2000/svg";

  const STRINGS = JSON.parse(document.getElementById("throwlab-strings").textContent);
  const t = (key) => (Object.prototype.hasOwnProperty.call(STRINGS, key) ? STRINGS[key] : key);

  const box = document.createElement("figure");
  box.className = "landing-inset";
  box.id = "landing-inset";
  box.hidden = true;
  const caption = document.createElement("figcaption");
  caption.textContent = t("inset.caption");
  const svg = document.createElementNS(SVG, "svg");
  svg.setAttribute("viewBox", `${-HALF_ALONG_M} ${-HALF_ACROSS_M} ${2 * HALF_ALONG_M} ${2 * HALF_ACROSS_M}`);
  svg.setAttribute("role", "img");
  svg.setAttribute("aria-label", t("inset.label"));
  box.append(caption, svg);
  document.getElementById("viewer-b").after(box); // over both viewer frames

  let drawn = null; // id of the throw drawn

  function shape(name, attributes) {
    const element = document.createElementNS(SVG, name);
    for (const [key, value] of Object.entries(attributes)) element.setAttribute(key, String(value));
    return element;
  }

  // Picture coordinates: metres from the target, x along the throw (right = long), y across it
  // (up = away from the 3D view's camera, as on screen there).
  function draw(thrown) {
    const dx = thrown.landing[0] - thrown.target[0];
    const dy = -(thrown.landing[1] - thrown.target[1]);
    const limitX = HALF_ALONG_M - EDGE_M;
    const limitY = HALF_ACROSS_M - EDGE_M;
    const scale = Math.min(1, limitX / Math.max(Math.abs(dx), 1e-9), limitY / Math.max(Math.abs(dy), 1e-9));
    const floor = shape("rect", { x: -HALF_ALONG_M, y: -HALF_ACROSS_M, width: 2 * HALF_ALONG_M,
      height: 2 * HALF_ACROSS_M, class: "inset-floor" });
    const target = shape("circle", { cx: 0, cy: 0, r: thrown.target_radius, class: "inset-target" });
    let landing;
    if (scale >= 1) {
      // The cross, centred where the ball came down (a "+" along and across the throw).
      landing = shape("g", { class: "inset-landing", transform: `translate(${dx} ${dy})` });
      const half = CROSS_ARM_M / 2;
      landing.append(
        shape("rect", { x: -half, y: -CROSS_BAR_M / 2, width: CROSS_ARM_M, height: CROSS_BAR_M }),
        shape("rect", { x: -CROSS_BAR_M / 2, y: -half, width: CROSS_BAR_M, height: CROSS_ARM_M }));
    } else {
      // Beyond the picture: an arrowhead at its edge, pointing the way the ball went.
      const angle = (Math.atan2(dy, dx) * 180) / Math.PI;
      landing = shape("g", { class: "inset-landing",
        transform: `translate(${dx * scale} ${dy * scale}) rotate(${angle})` });
      landing.classList.add("inset-beyond");
      const size = CROSS_ARM_M / 2;
      landing.append(shape("path", { d: `M ${size} 0 L ${-size} ${-size} L ${-size} ${size} Z` }));
    }
    svg.replaceChildren(floor, target, landing);
    drawn = thrown.id;
  }

  document.addEventListener("throwlab:playback", (event) => {
    const thrown = event.detail && event.detail.throw;
    if (!event.detail.landed || !thrown || !thrown.landing) {
      box.hidden = true;
      return;
    }
    if (drawn !== thrown.id) draw(thrown);
    box.hidden = false;
  });
})();
