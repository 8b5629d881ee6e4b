// The 3D view's field of view for the shape of the view (server/participants/camera.py).
// Recordings are framed for a view `design_aspect` times as wide as it is tall. The viser client
// keeps the vertical field of view whatever the shape of its canvas, so on a narrower view (a
// phone held upright) the sides of the scene would be cut off: the robot's wind-up on the left,
// the landing zone on the right. This widens the vertical field of view there so the designed
// width of the scene stays in view (camera.fov_for_aspect is the same rule; a test checks both).
"use strict";

(() => {
  const view = JSON.parse(document.getElementById("throwlab-view").textContent);

  // Vertical field of view (radians) for a view `aspect` = width / height.
  function fovRadians(aspect) {
    const designed = (view.fov_degrees * Math.PI) / 180;
    const half = Math.tan(designed / 2) * Math.max(1, view.design_aspect / aspect);
    return 2 * Math.atan(half);
  }

  window.throwlabViewCamera = {
    fovRadians,
    // The viser client's URL parameter for a view element at its present size ("" when the view
    // is as wide as designed or wider, or not laid out: the recording's own camera then).
    query(element) {
      const box = element.clientWidth > 0 ? element : element.parentElement; // a hidden frame: its box
      const width = box.clientWidth;
      const height = box.clientHeight;
      if (!(width > 0 && height > 0) || width / height >= view.design_aspect) return "";
      return `&initialCameraFov=${fovRadians(width / height).toFixed(4)}`;
    },
  };
})();
