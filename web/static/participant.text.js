// ThrowLab participant page, its words: t("key", values) reads the translation table the server
// put in the page (server/core/strings.py, the study's overrides applied). No words of its own.
"use strict";

(() => {
  const STRINGS = JSON.parse(document.getElementById("throwlab-strings").textContent);

  // The string `key` of the translation table with its {placeholders} filled in from `values`.
  function t(key, values) {
    const text = Object.prototype.hasOwnProperty.call(STRINGS, key) ? STRINGS[key] : key;
    return text.replace(/\{(\w+)\}/g, (all, name) => (values && name in values ? String(values[name]) : all));
  }

  window.ThrowLabText = { t };
})();
