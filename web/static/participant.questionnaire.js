// ThrowLab participant page, the questionnaire: its items as form fields and the answers read
// back. Words from the study's configuration and the translation table (participant.text.js).
"use strict";

(() => {
  const t = window.ThrowLabText.t;
  const $ = (id) => document.getElementById(id);

  // One item of the questionnaire as a form field (the browser checks required answers and a
  // number's bounds before sending; the server checks everything again).
  function questionField(q, i) {
    const id = `q-${i}`;
    const title = q.required ? `${q.text} ${t("questionnaire.required")}` : q.text;
    if (q.kind === "text" || q.kind === "number") {
      const wrap = document.createElement("div");
      wrap.className = "field";
      const label = document.createElement("label");
      label.className = "q-label";
      label.htmlFor = id;
      label.textContent = title;
      let input;
      if (q.kind === "text") {
        input = document.createElement("textarea");
        input.maxLength = q.max_length || 2000;
      } else {
        input = document.createElement("input");
        input.type = "number";
        input.step = q.integer ? "1" : "any";
        if (q.min !== null && q.min !== undefined) input.min = String(q.min);
        if (q.max !== null && q.max !== undefined) input.max = String(q.max);
      }
      input.id = id;
      input.name = q.id;
      input.required = Boolean(q.required);
      wrap.append(label, input);
      return wrap;
    }
    const scale = q.kind === "scale";
    const options = scale ? Array.from({ length: q.points || 5 }, (_, j) => String(j + 1)) : q.choices || [];
    const fieldset = document.createElement("fieldset");
    fieldset.dataset.question = q.id;
    const legend = document.createElement("legend");
    legend.textContent = title;
    const choices = document.createElement("div");
    choices.className = "choices";
    choices.classList.toggle("scale", scale);
    // A scale is one row of its points on every screen (the measure must not differ by device),
    // its end labels on the line below under the first and the last point.
    const row = scale ? document.createElement("div") : choices;
    if (scale) {
      row.className = "scale-points";
      row.style.setProperty("--points", String(options.length));
      choices.append(row);
    }
    options.forEach((option, j) => {
      const label = document.createElement("label");
      const input = document.createElement("input");
      input.type = "radio";
      input.name = q.id;
      input.value = option;
      input.id = `${id}-${j}`;
      input.required = Boolean(q.required);
      label.append(input, document.createTextNode(option));
      row.append(label);
    });
    if (scale && (q.low_label || q.high_label)) {
      const ends = document.createElement("div");
      ends.className = "scale-ends";
      for (const [cls, text] of [["low", q.low_label], ["high", q.high_label]]) {
        const end = document.createElement("span");
        end.className = `scale-end muted ${cls}`;
        end.textContent = text || "";
        ends.append(end);
      }
      choices.append(ends);
    }
    fieldset.append(legend, choices);
    return fieldset;
  }

  function render(questions) {
    const box = $("questions");
    const signature = questions.map((q) => q.id).join(",");
    if (box.dataset.signature === signature) return;
    box.dataset.signature = signature;
    const required = questions.some((q) => q.required);
    $("questionnaire-intro").textContent = t(required ? "questionnaire.intro_required"
      : "questionnaire.intro_optional");
    $("questionnaire-skip").hidden = required;
    $("questionnaire-error").hidden = true;
    box.replaceChildren(...questions.map(questionField));
  }

  function answers(questions) {
    const out = {};
    for (const q of questions) {
      const name = CSS.escape(q.id);
      if (q.kind === "text" || q.kind === "number") {
        const value = document.querySelector(`[name="${name}"]`).value.trim();
        if (value) out[q.id] = q.kind === "number" ? Number(value) : value;
      } else {
        const checked = document.querySelector(`input[name="${name}"]:checked`);
        if (checked) out[q.id] = q.kind === "scale" ? Number(checked.value) : checked.value;
      }
    }
    return out;
  }

  window.ThrowLabQuestionnaire = { render, answers };
})();
