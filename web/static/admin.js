// ThrowLab experimenter dashboard: studies, live participant progress, one participant's runs
// with a 3D replay, and study results. Plain JavaScript, no build step, no third-party code.
// Every request goes to our own /api/admin/... with the HttpOnly session cookie the log-in set.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const POLL_MS = 2000;

  // ---- helpers ---------------------------------------------------------------------------

  class ApiError extends Error {
    constructor(status, detail) {
      super(detail);
      this.status = status;
    }
  }

  async function api(method, path, body) {
    const res = await fetch(`/api/admin${path}`, {
      method,
      cache: "no-store",
      credentials: "same-origin",
      headers: body === undefined ? {} : { "Content-Type": "application/json" },
      body: body === undefined ? undefined : JSON.stringify(body),
    });
    if (res.status === 401) {
      // The session ended: the page itself now answers with the log-in form.
      location.reload();
      throw new ApiError(401, "not logged in");
    }
    const data = await res.json().catch(() => ({}));
    if (!res.ok) throw new ApiError(res.status, data.detail || res.statusText);
    return data;
  }

  function h(tag, attrs, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === undefined || v === null || v === false) continue;
      if (k === "class") node.className = v;
      else if (k === "style") node.style.cssText = v; // CSSOM: allowed by the page's CSP
      else if (k === "text") node.textContent = v;
      else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
      else node.setAttribute(k, v === true ? "" : String(v));
    }
    for (const c of children.flat()) {
      if (c === null || c === undefined || c === false) continue;
      node.append(c instanceof Node ? c : document.createTextNode(String(c)));
    }
    return node;
  }

  function showError(err) {
    const box = $("error");
    if (!box) return;
    if (!err) {
      box.hidden = true;
      return;
    }
    box.textContent = err.message || String(err);
    box.hidden = false;
  }

  const num = (v, digits = 3) => (v === null || v === undefined || !Number.isFinite(v) ? "–" : v.toFixed(digits));
  const pct = (v) => (v === null || v === undefined ? "–" : `${Math.round(v * 100)} %`);

  function localTime(iso) {
    if (!iso) return "–";
    const d = new Date(iso);
    return d.toLocaleString(undefined, { year: "numeric", month: "short", day: "numeric", hour: "2-digit", minute: "2-digit", second: "2-digit" });
  }

  // Time of day for today's times, else the date.
  function shortTime(iso, serverNow) {
    if (!iso) return "–";
    const d = new Date(iso);
    const today = new Date(serverNow).toDateString() === d.toDateString();
    return today ? d.toLocaleTimeString(undefined, { hour: "2-digit", minute: "2-digit", second: "2-digit" })
      : d.toLocaleDateString(undefined, { year: "numeric", month: "short", day: "numeric" });
  }

  // "12 s ago", measured against the server's clock (serverNow) so a skewed laptop clock is fine.
  function ago(iso, serverNow) {
    if (!iso) return "–";
    const s = Math.max(0, (serverNow - new Date(iso).getTime()) / 1000);
    if (s < 60) return `${Math.round(s)} s ago`;
    if (s < 3600) return `${Math.floor(s / 60)} min ago`;
    if (s < 86400) return `${Math.floor(s / 3600)} h ${Math.floor((s % 3600) / 60)} min ago`;
    return `${Math.floor(s / 86400)} d ago`;
  }

  const CONDITION_NAMES = { unsigned: "Five stars", signed: "Signed buttons", exact: "Exact distance", relative: "Relative" };
  const condName = (c) => CONDITION_NAMES[c] || c;
  const condDot = (c, i) => h("span", { class: "cond", style: `background:${window.ThrowCharts ? window.ThrowCharts.colorFor(c, i || 0) : "#888"}`, "aria-hidden": "true" });

  const LABEL_TEXT = {
    1: "★", 2: "★★", 3: "★★★", 4: "★★★★", 5: "★★★★★",
    too_short: "Too short", short: "Short", hit: "Hit", long: "Long", too_long: "Too long",
  };
  // Which throw of a run, in words: the proposal only when the robot could not execute the
  // iteration's first (attempt counts from 0).
  const throwName = (t) => (t.attempt ? `iteration ${t.iteration}, proposal ${t.attempt + 1}` : `iteration ${t.iteration}`);
  const labelText = (l) => (l === null || l === undefined ? "–" : LABEL_TEXT[l] || l);

  const PHASES = {
    consent: ["Consent", ""], instructions: ["Instructions", "info"], rating: ["Rating", "info"],
    break: ["Break", "warn"], questionnaire: ["Questionnaire", "warn"], done: ["Done", "ok"],
    withdrawn: ["Withdrawn", "bad"],
  };
  // The experimenter's flags of a participant, as badges.
  const flagBadges = (p) => [p.is_test && ["Test", "info"], p.excluded && ["Excluded", "bad"], p.dropped && ["Dropped", "warn"]]
    .filter(Boolean).map(([t, c]) => h("span", { class: `badge ${c} flag`, title: t === "Excluded" ? p.exclusion_reason || "" : "" }, t));
  const phaseBadge = (p) => h("span", { class: `badge ${(PHASES[p] || ["", ""])[1]}` }, (PHASES[p] || [p])[0]);

  // A run's end, named with its learner when that is not PoWER (a study may cross learners).
  function endText(run) {
    const who = run.learner && run.learner !== "power" ? `${run.learner}: ` : "";
    if (run.status !== "finished") return `${who}${run.iterations} rated so far`;
    if (run.end_reason === "success") return `${who}success at ${run.first_success_iteration}`;
    if (run.end_reason === "max_iterations") return `${who}no success in ${run.iterations}`;
    return `${who}${run.end_reason || "ended"} after ${run.iterations}`;
  }

  async function copyText(text, button) {
    try {
      await navigator.clipboard.writeText(text);
    } catch (err) {
      // Without clipboard access (plain http on another host): select it for Ctrl+C.
      const input = h("input", { type: "text", value: text, readonly: true, style: "position:fixed;left:-9999px" });
      document.body.append(input);
      input.select();
      document.execCommand("copy");
      input.remove();
    }
    if (button) {
      const old = button.textContent;
      button.textContent = "Copied";
      setTimeout(() => { button.textContent = old; }, 1500);
    }
  }

  const joinUrl = (s) => new URL(s.join_path, location.origin).href;

  function pathPart(index) {
    return decodeURIComponent(location.pathname.replace(/\/+$/, "").split("/")[index] || "");
  }

  function setNav(slug) {
    const p = $("nav-participants");
    const r = $("nav-results");
    if (p) p.href = `/admin/studies/${encodeURIComponent(slug)}`;
    if (r) r.href = `/admin/studies/${encodeURIComponent(slug)}/results`;
  }

  // Polling that pauses while the tab is hidden.
  function poll(fn, ms) {
    let timer = null;
    const tick = async () => {
      timer = null;
      try {
        await fn();
      } finally {
        if (!document.hidden) timer = setTimeout(tick, ms);
      }
    };
    document.addEventListener("visibilitychange", () => {
      if (!document.hidden && timer === null) tick();
    });
    tick();
  }

  // ---- studies ---------------------------------------------------------------------------

  async function studiesPage() {
    const body = $("studies-body");

    async function act(button, fn) {
      button.disabled = true;
      try {
        await fn();
        await load();
      } catch (err) {
        flash(err.message, true);
      } finally {
        button.disabled = false;
      }
    }

    async function load() {
      const archived = $("show-archived").checked;
      const studies = await api("GET", `/studies${archived ? "?include_archived=true" : ""}`);
      const now = Date.now();
      body.replaceChildren(...(studies.length ? studies.map((s) => {
        const path = `/studies/${encodeURIComponent(s.slug)}`;
        const preview = h("button", {
          type: "button", class: "preview", title: "Take part yourself as a test participant (not counted, left out of results and export)",
          onclick: () => act(preview, async () => {
            const joined = await api("POST", `${path}/preview`);
            window.open(joined.url, "_blank", "noopener");
            flash(`Test participant made: ${joined.url}`);
          }),
        }, "Preview");
        const duplicate = h("button", {
          type: "button", class: "duplicate",
          onclick: () => {
            const slug = window.prompt(`Link name (slug) of the copy of “${s.title}”:`, `${s.slug}-copy`);
            if (!slug) return;
            act(duplicate, async () => {
              const copy = await api("POST", `${path}/duplicate`, { slug: slug.trim() });
              flash(`Duplicated as “${copy.title}” (${copy.slug}).`);
            });
          },
        }, "Duplicate");
        const archive = h("button", {
          type: "button", class: "archive",
          onclick: () => {
            if (!s.archived && !window.confirm(`Archive “${s.title}”? It is closed and hidden; its data are kept.`)) return;
            act(archive, () => api("PATCH", path, { archived: !s.archived }));
          },
        }, s.archived ? "Unarchive" : "Archive");
        const toggle = h("button", {
          type: "button", class: "toggle", "data-slug": s.slug,
          onclick: async () => {
            toggle.disabled = true;
            try {
              await api("PATCH", `/studies/${encodeURIComponent(s.slug)}`, { is_open: !s.is_open });
              await load();
            } catch (err) {
              flash(err.message, true);
            }
          },
        }, s.is_open ? "Close" : "Open");
        const copy = h("button", { type: "button", class: "copy", onclick: () => copyText(joinUrl(s), copy) }, "Copy link");
        return h("tr", { "data-slug": s.slug },
          h("td", {}, h("a", { href: `/admin/studies/${encodeURIComponent(s.slug)}` }, s.title), h("div", { class: "small muted" }, s.slug)),
          h("td", {}, s.archived ? h("span", { class: "badge warn" }, "Archived")
            : h("span", { class: `badge ${s.is_open ? "ok" : "bad"}` }, s.is_open ? "Open" : "Closed"),
          s.max_participants ? h("div", { class: "small muted" }, `quota ${s.max_participants}`) : null),
          h("td", {}, `v${s.config_version}`, h("div", { class: "small muted" }, `≤ ${s.max_iterations} throws/run`)),
          h("td", {}, s.conditions.map((c, i) => h("div", { class: "nowrap" }, condDot(c, i), condName(c)))),
          h("td", { class: "num" }, s.participants,
            [["dropped", s.dropped], ["excluded", s.excluded], ["withdrawn", s.withdrawn], ["test", s.tests]]
              .filter(([, n]) => n).map(([k, n]) => h("div", { class: "small muted nowrap" }, `${n} ${k}`))),
          h("td", { class: "num" }, s.in_progress),
          h("td", { class: "num" }, s.done),
          h("td", { class: "nowrap" }, s.last_activity_at ? ago(s.last_activity_at, now) : "–"),
          h("td", {}, h("span", { class: "link-box" }, joinUrl(s))),
          h("td", {}, h("div", { class: "actions" }, copy, s.archived ? null : toggle, preview,
            h("a", { class: "button", href: `/admin/studies/${encodeURIComponent(s.slug)}/results` }, "Results"),
            duplicate, archive)));
      }) : [h("tr", {}, h("td", { colspan: 10, class: "muted" }, "No studies yet."))]));
    }

    function flash(text, isError) {
      const box = isError ? $("create-error") : $("flash");
      (isError ? $("flash") : $("create-error")).hidden = true; // one message at a time
      box.textContent = text;
      box.hidden = false;
      if (!isError) setTimeout(() => { box.hidden = true; }, 6000);
    }

    $("show-archived").addEventListener("change", () => load().catch((e) => flash(e.message, true)));

    async function loadDefault() {
      const d = await api("GET", "/config/default");
      $("config-text").value = d.config_toml;
      $("config-text").dataset.source = "default_study.toml";
    }

    $("config-file").addEventListener("change", async (event) => {
      const file = event.target.files[0];
      if (!file) return;
      if (file.size > 60000) {
        flash(`${file.name}: larger than 60 kB; is this a study configuration?`, true);
        return;
      }
      $("config-text").value = await file.text();
      $("config-text").dataset.source = file.name;
      $("create-error").hidden = true;
    });
    $("config-text").addEventListener("input", () => {
      $("config-text").dataset.source = "";
      $("create-error").hidden = true; // the message was about the old text
    });
    $("default-button").addEventListener("click", () => loadDefault().catch((e) => flash(e.message, true)));
    $("create-form").addEventListener("submit", async (event) => {
      event.preventDefault();
      $("create-error").hidden = true;
      $("flash").hidden = true;
      const payload = { config_toml: $("config-text").value };
      const slug = $("new-slug").value.trim();
      const title = $("new-title").value.trim();
      if (slug) payload.slug = slug;
      if (title) payload.title = title;
      if ($("config-text").dataset.source) payload.source = $("config-text").dataset.source;
      $("create-button").disabled = true;
      try {
        const s = await api("POST", "/studies", payload);
        flash(`Created “${s.title}”. Participant link: ${joinUrl(s)}`);
        $("new-slug").value = "";
        $("new-title").value = "";
        await load();
      } catch (err) {
        flash(err.message, true);
      } finally {
        $("create-button").disabled = false;
      }
    });

    await loadDefault().catch(() => {});
    poll(() => load().catch((e) => flash(e.message, true)), 5000);
  }

  // ---- participants of a study -------------------------------------------------------------

  async function participantsPage() {
    const slug = pathPart(3);
    setNav(slug);
    const downloads = $("downloads");
    const withTests = h("input", { type: "checkbox", id: "include-test" });
    const links = ["participants", "runs", "throws", "proposals", "events", "questionnaire"].map((t) =>
      h("a", { class: "button", download: `${t}.csv`, "data-table": t }, `${t}.csv`));
    links.push(h("a", { class: "button", download: "export.zip", "data-zip": "1" }, "All files (zip)"));
    const setLinks = () => links.forEach((a) => {
      const query = `?study=${encodeURIComponent(slug)}${withTests.checked ? "&include_test=true" : ""}`;
      a.href = a.dataset.zip ? `/api/admin/export.zip${query}` : `/api/admin/export/${a.dataset.table}.csv${query}`;
    });
    withTests.addEventListener("change", setLinks);
    setLinks();
    downloads.append("Download (this study): ", ...links, h("label", { class: "check" }, withTests, " with test participants"));
    $("preview-button").addEventListener("click", async () => {
      $("preview-button").disabled = true;
      try {
        const joined = await api("POST", `/studies/${encodeURIComponent(slug)}/preview`);
        window.open(joined.url, "_blank", "noopener");
        await load();
      } catch (err) {
        showError(err);
      } finally {
        $("preview-button").disabled = false;
      }
    });
    let lastOk = 0;
    let configShown = 0;

    async function loadConfig(force) {
      const d = await api("GET", `/studies/${encodeURIComponent(slug)}`);
      const latest = d.configs[d.configs.length - 1];
      if (!force && configShown === latest.version) return;
      configShown = latest.version;
      $("config-edit").value = latest.toml;
      $("config-versions").replaceChildren(...d.configs.map((c) => h("li", {}, `v${c.version}: ${localTime(c.created_at)}, ${c.participants} participant${c.participants === 1 ? "" : "s"}`)));
    }
    $("config-edit").addEventListener("input", () => { $("config-error").hidden = true; $("config-ok").hidden = true; });
    $("config-form").addEventListener("submit", async (event) => {
      event.preventDefault();
      $("config-error").hidden = true;
      $("config-ok").hidden = true;
      $("config-save").disabled = true;
      try {
        const d = await api("POST", `/studies/${encodeURIComponent(slug)}/configs`, { config_toml: $("config-edit").value });
        $("config-ok").textContent = `Saved as version ${d.config_version}: participants who join from now on get it; those who started keep theirs.`;
        $("config-ok").hidden = false;
        await loadConfig(true);
      } catch (err) {
        $("config-error").textContent = err.message;
        $("config-error").hidden = false;
      } finally {
        $("config-save").disabled = false;
      }
    });
    loadConfig(true).catch(showError);

    async function load() {
      const data = await api("GET", `/studies/${encodeURIComponent(slug)}/participants`);
      lastOk = Date.now();
      showError(null);
      const s = data.study;
      document.title = `${s.title} · Participants · ThrowLab`;
      $("study-title").textContent = s.title;
      const meta = $("study-meta");
      const copy = h("button", { type: "button", class: "copy", onclick: () => copyText(joinUrl(s), copy) }, "Copy link");
      meta.replaceChildren(
        h("span", { class: `badge ${s.is_open ? "ok" : "bad"}` }, s.is_open ? "Open" : "Closed"), " ",
        `config v${s.config_version} · `, h("span", { class: "link-box" }, joinUrl(s)), " ", copy);
      const serverNow = new Date(data.server_time).getTime();
      // Listed apart: test participants, dropouts and withdrawn ones; the main list and its
      // counts are the study's real participants.
      const groups = { main: [], dropped: [], withdrawn: [], test: [] };
      for (const p of data.participants) {
        groups[p.withdrawn ? "withdrawn" : p.is_test ? "test" : p.dropped && p.phase !== "done" ? "dropped" : "main"].push(p);
      }
      const real = groups.main;
      const counts = { total: real.length };
      for (const p of real) counts[p.phase] = (counts[p.phase] || 0) + 1;
      const active = real.filter((p) => p.phase !== "done" && p.phase !== "declined" && serverNow - new Date(p.last_activity_at).getTime() < 120000).length;
      $("stats").replaceChildren(
        ...[["Participants", counts.total], ["Active now (≤ 2 min)", active], ["Rating", counts.rating || 0],
          ["Break", counts.break || 0], ["Done", counts.done || 0], ["Excluded", real.filter((p) => p.excluded).length],
          ["Dropped out", groups.dropped.length], ["Withdrawn", groups.withdrawn.length], ["Test", groups.test.length]]
          .map(([k, v]) => h("div", { class: "stat" }, h("b", {}, v), h("span", {}, k))));
      for (const [name, list] of Object.entries(groups)) {
        const body = $(`${name}-body`);
        if (name !== "main") body.closest("section").hidden = list.length === 0;
        if (!list.length) {
          body.replaceChildren(h("tr", {}, h("td", { colspan: 11, class: "muted" }, "Nobody has joined yet. Share the participant link.")));
          continue;
        }
        body.replaceChildren(...list.map(row));
      }

      function row(p) {
        return h("tr", { "data-participant": p.id, "data-phase": p.phase },
        h("td", { class: "num" }, p.seq + 1),
        h("td", {}, p.withdrawn ? `P${p.id}` : h("a", { href: `/admin/participants/${p.id}` }, `P${p.id}`)),
        h("td", { class: "nowrap" }, p.external_id || h("span", { class: "muted" }, "–")),
        h("td", {}, phaseBadge(p.phase), " ", flagBadges(p)),
        h("td", { class: "num" }, `v${p.config_version}`),
        h("td", { class: "nowrap" }, p.condition_order.map((c, i) => h("span", {}, i ? " → " : "", condDot(c, s.conditions.indexOf(c)), condName(c)))),
        h("td", { class: "nowrap" }, p.phase === "rating" && p.condition ? [condDot(p.condition, s.conditions.indexOf(p.condition)), condName(p.condition), h("span", { class: "muted small" }, ` (part ${p.condition_index + 1})`)] : "–"),
        h("td", { class: "num" }, p.iteration ? [`${p.iteration} / ${p.max_iterations}`,
          h("span", { class: "bar", "aria-hidden": "true" }, h("span", { style: `width:${Math.round((100 * p.iteration) / p.max_iterations)}%` }))] : "–"),
        h("td", { class: "small" }, p.runs.length ? p.runs.map((r) => h("div", { class: "nowrap" }, condName(r.condition), ": ", endText(r))) : h("span", { class: "muted" }, "–")),
        h("td", { class: "nowrap", title: localTime(p.last_activity_at) }, ago(p.last_activity_at, serverNow)),
        h("td", { class: "nowrap small", title: localTime(p.created_at) }, shortTime(p.created_at, serverNow)));
      }
    }

    // Runs paused by an aborted robot throw (executor "external"), each with a Resume button.
    async function loadPaused() {
      const paused = await api("GET", `/robot/paused?study=${encodeURIComponent(slug)}`);
      $("robot-paused").hidden = paused.length === 0;
      $("robot-paused-list").replaceChildren(...paused.map((r) => {
        const button = h("button", { type: "button", class: "primary", "data-run": r.run_id,
          onclick: async () => {
            button.disabled = true;
            try {
              await api("POST", `/runs/${r.run_id}/resume`);
            } catch (err) {
              showError(err);
            }
            await loadPaused().catch(showError);
          } }, "Resume");
        return h("li", { "data-run": r.run_id },
          h("a", { href: `/admin/participants/${r.participant_id}` }, `P${r.participant_id}`),
          ` throw ${r.iteration}: `, h("span", { class: "muted" }, r.abort_reason || "aborted"), " ", button);
      }));
    }

    setInterval(() => {
      const live = $("live");
      const age = (Date.now() - lastOk) / 1000;
      live.classList.toggle("stale", age > 6);
      live.textContent = lastOk ? (age > 6 ? `Not updated for ${Math.round(age)} s` : "Live") : "Loading…";
    }, 1000);
    poll(() => Promise.all([load(), loadPaused()]).catch(showError), POLL_MS);
  }

  // ---- one participant ---------------------------------------------------------------------

  async function participantPage() {
    const pid = pathPart(3);
    let lastJson = "";
    let selected = null;
    const controls = window.ThrowReplay.controls($("viewer"));

    function replay(run, t) {
      selected = t.id;
      $("viewer-placeholder").hidden = true;
      const viewer = $("viewer");
      viewer.removeAttribute("src");
      viewer.src = window.ThrowReplay.viewerUrl(t.recording_url, viewer);
      viewer.dataset.throwId = String(t.id);
      $("replay-caption").textContent = `Throw ${t.id}: ${condName(run.condition)} run, ${throwName(t)}; `
        + `rated ${labelText(t.label)}; landed ${num(t.distance)} m from the target centre (signed error ${num(t.signed_error)} m).`;
      for (const tr of document.querySelectorAll("tr[data-throw]")) tr.classList.toggle("selected", tr.dataset.throw === String(t.id));
      controls.start();
      if (window.innerWidth < 1100) $("replay").scrollIntoView({ behavior: "smooth", block: "start" });
    }

    function render(d) {
      const p = d.progress;
      setNav(d.study_slug);
      document.title = `P${p.id} · ${d.study_title} · ThrowLab`;
      $("participant-title").textContent = `Participant P${p.id}${p.external_id ? ` (${p.external_id})` : ""}`;
      $("participant-sub").replaceChildren(phaseBadge(p.phase), " ", ...flagBadges(p), ` ${d.study_title} · config v${d.config_version}`);
      $("exclude-button").textContent = p.excluded ? "Change the reason" : "Exclude";
      $("include-button").hidden = !p.excluded;
      $("test-button").textContent = p.is_test ? "Mark as a real participant" : "Mark as test";
      $("test-button").dataset.test = p.is_test ? "1" : "0";
      if (p.excluded && document.activeElement !== $("exclude-reason")) $("exclude-reason").value = p.exclusion_reason || "";
      const rows = [
        ["Joined", localTime(p.created_at)], ["Consent", localTime(d.consent_at)],
        ["Condition order", p.condition_order.map(condName).join(" → ")],
        ["Target", d.runs.length ? `${num(d.runs[0].target[0], 2)} m (target ${p.target_index + 1})` : `target ${p.target_index + 1}`],
        ["Hit radius", `${num(d.target_radius * 100, 1)} cm`],
        ["Last activity", localTime(p.last_activity_at)], ["Completed", localTime(p.completed_at)],
        ["Completion code", d.completion_code || "–"],
      ];
      if (d.questionnaire) {
        for (const [k, v] of Object.entries(d.questionnaire)) rows.push([`Answer: ${k}`, String(v)]);
      }
      $("meta").replaceChildren(...rows.flatMap(([k, v]) => [h("dt", {}, k), h("dd", {}, v)]));

      // Plot: distance of every shown throw against its iteration, one line per run.
      const series = d.runs.map((r, i) => ({
        label: `${condName(r.condition)} (part ${r.condition_index + 1})`,
        color: window.ThrowCharts.colorFor(r.condition, i),
        markers: true,
        points: r.throws.filter((t) => t.recording_url && t.distance !== null).map((t) => [t.iteration, t.distance,
          `${condName(r.condition)}, iteration ${t.iteration}: ${num(t.distance)} m, ${labelText(t.label)}`]),
      }));
      const maxIt = Math.max(2, ...d.runs.flatMap((r) => r.throws.map((t) => t.iteration)));
      window.ThrowCharts.line($("distance-chart"), {
        series, xLabel: "Iteration", yLabel: "Distance to target (m)", xMin: 1, xMax: maxIt, integerX: true,
        refLines: [{ y: d.target_radius, label: `hit radius ${num(d.target_radius, 2)} m` }],
        title: "Distance against iteration", height: 320,
      });

      // One table per run (the proposals the robot could not execute only on request).
      const rejected = d.runs.reduce((n, r) => n + r.throws.filter((t) => !t.recording_url).length, 0);
      const toggle = $("show-rejected");
      toggle.parentElement.hidden = rejected === 0;
      $("rejected-count").textContent = rejected;
      const showRejected = toggle.checked;
      const timeOnly = (iso) => new Date(iso).toLocaleTimeString(undefined, { hour: "2-digit", minute: "2-digit", second: "2-digit" });
      $("runs").replaceChildren(...d.runs.map((r, i) => h("section", { class: "card run", "data-run": r.id },
        h("div", { class: "card-head" },
          h("h2", {}, condDot(r.condition, i), `Part ${r.condition_index + 1}: ${condName(r.condition)}`),
          h("span", { class: "muted small" }, `${endText(r)} · target ${num(r.target[0], 2)} m`)),
        h("div", { class: "table-wrap table-scroll" }, h("table", { class: "throws" },
          h("thead", {}, h("tr", {}, [["It.", "Iteration, and which proposal of it when the robot could not execute the first"], ["Label", "The rating"], ["Reward", "PoWER reward of the label"],
            ["Dist. (m)", "Distance of the landing from the target centre (m)"], ["Signed (m)", "Signed error along the throw: − short, + long (m)"],
            ["Resp. (s)", "Response time: throw shown → rating click (s)"], ["Repl.", "Replays"], ["Rated", "Rated at (local time)"], ["", "3D replay"]]
            .map(([c, title], j) => h("th", { class: j >= 2 && j <= 6 ? "num" : "", title: c ? title : null },
              c || h("span", { class: "visually-hidden" }, title))))),
          h("tbody", {}, r.throws.filter((t) => showRejected || t.recording_url).map((t) => h("tr", { "data-throw": t.id, "data-kind": t.kind, class: `${t.recording_url ? "" : "dim"} ${t.id === selected ? "selected" : ""}` },
            h("td", { class: t.attempt ? "small proposal" : "num" }, t.attempt ? throwName(t) : t.iteration),
            t.recording_url
              ? h("td", { class: "label nowrap" }, labelText(t.label), t.kind === "mean" ? h("span", { class: "muted small" }, " (mean θ)") : null)
              : h("td", { class: "small", title: t.violation || "" }, t.kind === "infeasible" ? "not executed: outside the limits" : "no landing"),
            h("td", { class: "num" }, num(t.reward)),
            h("td", { class: "num" }, num(t.distance)),
            h("td", { class: "num" }, num(t.signed_error)),
            h("td", { class: "num" }, t.response_time_ms === null ? "–" : (t.response_time_ms / 1000).toFixed(2)),
            h("td", { class: "num" }, t.recording_url ? t.replays : ""),
            h("td", { class: "small nowrap", title: t.rated_at ? localTime(t.rated_at) : "" }, t.rated_at ? timeOnly(t.rated_at) : (t.recording_url ? "waiting" : "")),
            h("td", {}, t.recording_url ? h("button", { type: "button", class: "replay", onclick: () => replay(r, t) }, "Replay") : null)))))))));
      toggle.onchange = () => render(d);
    }

    async function decide(fn) {
      showError(null);
      try {
        await fn();
        await load();
      } catch (err) {
        showError(err);
      }
    }
    $("exclude-form").addEventListener("submit", (event) => {
      event.preventDefault();
      const reason = $("exclude-reason").value.trim();
      if (!reason) {
        showError(new Error("Give a reason for the exclusion (it is kept with the flag)."));
        return;
      }
      decide(() => api("PUT", `/participants/${encodeURIComponent(pid)}/exclusion`, { reason }));
    });
    $("include-button").addEventListener("click", () => decide(() => api("DELETE", `/participants/${encodeURIComponent(pid)}/exclusion`)));
    $("test-button").addEventListener("click", () => decide(() => api($("test-button").dataset.test === "1" ? "DELETE" : "PUT", `/participants/${encodeURIComponent(pid)}/test`)));
    $("withdraw-button").addEventListener("click", () => { $("withdraw-confirm").hidden = false; $("withdraw-yes").focus(); });
    $("withdraw-no").addEventListener("click", () => { $("withdraw-confirm").hidden = true; });
    $("withdraw-yes").addEventListener("click", async () => {
      $("withdraw-yes").disabled = true;
      try {
        const d = JSON.parse(lastJson || "{}");
        await api("DELETE", `/participants/${encodeURIComponent(pid)}`);
        location.assign(`/admin/studies/${encodeURIComponent(d.study_slug || "")}?withdrawn=${encodeURIComponent(pid)}`);
      } catch (err) {
        showError(err);
        $("withdraw-yes").disabled = false;
      }
    });

    async function load() {
      const d = await api("GET", `/participants/${encodeURIComponent(pid)}`);
      showError(null);
      const json = JSON.stringify(d);
      if (json !== lastJson) {
        lastJson = json;
        render(d);
      }
      return d;
    }

    poll(() => load().catch(showError), POLL_MS);
  }

  // ---- study results -----------------------------------------------------------------------

  async function resultsPage() {
    const slug = pathPart(3);
    setNav(slug);
    const params = new URLSearchParams(location.search);
    let timer = null;

    function statCell(st) {
      if (!st || st.median === null) return "–";
      return `${num(st.median, 1)} (${num(st.mean, 1)}; ${st.min}–${st.max})`;
    }

    function render(res) {
      $("study-title").textContent = `Results: ${res.title}`;
      document.title = `Results · ${res.title} · ThrowLab`;
      $("results-sub").textContent = `Configuration v${res.config_version} · ${res.participants} participants (${res.participants_done} done) · `
        + `${res.runs_finished} finished runs, ${res.runs_active} in progress · hit radius ${num(res.target_radius * 100, 1)} cm`
        + ` · counted apart: ${res.participants_dropped} dropped out, ${res.participants_excluded} excluded (left out), `
        + `${res.participants_test} test (${res.include_test ? "included" : "left out"})`;
      const withTests = $("include-test");
      withTests.checked = res.include_test;
      withTests.onchange = () => {
        if (withTests.checked) params.set("include_test", "true"); else params.delete("include_test");
        location.search = params.toString();
      };
      if (res.config_versions.length > 1) {
        const sel = h("select", { id: "version-select", onchange: () => { params.set("config_version", sel.value); location.search = params.toString(); } },
          res.config_versions.map((v) => h("option", { value: v, selected: v === res.config_version }, `config v${v}`)));
        $("version-pick").replaceChildren("Version ", sel);
      }
      const b = res.baseline || {};
      const badge = $("baseline-status");
      badge.className = `badge ${b.status === "ready" ? "ok" : b.status === "computing" ? "warn" : "bad"}`;
      badge.textContent = b.status === "ready" ? `Baseline: ${b.trials_per_target} simulated trials × ${b.targets_used} of ${b.targets.length} targets (the participants') = n ${b.trials_per_target * b.targets_used} per condition (${b.physics})`
        : b.status === "computing" ? "Baseline: computing the simulated raters…" : `Baseline: ${b.status || "none"}`;

      // Learning curves: participants (solid, ± 1 SE band) and the baseline (dashed), up to the
      // longest finished run (after it every run only carries its last distance forward).
      const xMax = Math.max(10, Math.min(res.max_iterations, res.longest_run || 10));
      const series = [];
      res.curves.forEach((c, i) => {
        const color = window.ThrowCharts.colorFor(c.condition, i);
        const pts = c.mean.slice(0, xMax).map((m, j) => [j + 1, m, `${condName(c.condition)}, iteration ${j + 1}: mean ${num(m)} m (n = ${c.n[j]})`]);
        series.push({
          label: `${condName(c.condition)}: participants (n = ${c.n[0] || 0})`, color, width: 2.6, points: pts,
          band: c.mean.slice(0, xMax).map((m, j) => (m === null || c.se[j] === null ? [j + 1, NaN, NaN] : [j + 1, m - c.se[j], m + c.se[j]])),
          markers: xMax <= 40,
        });
        const bc = b.status === "ready" ? b.curves.find((x) => x.condition === c.condition) : null;
        if (bc) {
          series.push({
            label: `${condName(c.condition)}: simulated raters (n = ${bc.n[0] || 0})`, color, dash: "7 5", width: 2,
            points: bc.mean.slice(0, xMax).map((m, j) => [j + 1, m]),
          });
        }
      });
      window.ThrowCharts.line($("curve-chart"), {
        series, xLabel: "Iteration (throw number in the run)", yLabel: "Mean distance to target (m)", xMin: 1, xMax,
        integerX: true, refLines: [{ y: res.target_radius, label: `hit radius ${num(res.target_radius, 2)} m` }],
        title: "Mean distance against iteration per condition", height: 380,
      });
      $("curve-caption").textContent = "Solid: participants' mean (shaded: ± 1 standard error); dashed: the simulated-rater baseline for the same targets. "
        + "A run that ended with a success keeps its last distance afterwards.";

      // First success.
      const baseFirst = b.status === "ready" ? b.first_success : [];
      const head = h("thead", {}, h("tr", {}, ["Condition", "Who", "Runs", "Success", "Iterations to success", "True hit", "Iterations to true hit"].map((c, j) => h("th", { class: j >= 2 && j !== 4 && j !== 6 ? "num" : "" }, c))));
      const rowsFor = (f, who) => h("tr", { "data-condition": f.condition, "data-who": who },
        h("td", { class: "nowrap" }, condDot(f.condition, res.conditions.indexOf(f.condition)), condName(f.condition)),
        h("td", {}, who),
        h("td", { class: "num" }, f.runs),
        h("td", { class: "num" }, `${f.successes} (${pct(f.success_rate)})`),
        h("td", { class: "nowrap" }, statCell(f.iteration)),
        h("td", { class: "num" }, f.true_hits),
        h("td", { class: "nowrap" }, statCell(f.true_hit_iteration)));
      $("first-table").replaceChildren(head, h("tbody", {}, res.first_success.flatMap((f) => {
        const bf = baseFirst.find((x) => x.condition === f.condition);
        return [rowsFor(f, "participants"), bf ? rowsFor(bf, "simulated") : null];
      })));

      // Order: iterations to success by position, per condition.
      const positions = [...new Set(res.order.map((o) => o.position))].sort();
      window.ThrowCharts.bars($("order-chart"), {
        groups: res.conditions.map(condName),
        bars: positions.map((pos) => ({
          label: pos === 0 ? "rated first" : "rated second", color: pos === 0 ? "#4d5b73" : "#a9b4c8",
          values: res.conditions.map((c) => {
            const o = res.order.find((x) => x.condition === c && x.position === pos);
            return o && o.runs ? o.iterations_to_success.mean : null;
          }),
          notes: res.conditions.map((c) => {
            const o = res.order.find((x) => x.condition === c && x.position === pos);
            return o && o.runs ? `n=${o.runs}` : "";
          }),
        })),
        xLabel: "Condition", yLabel: "Mean iterations to success", height: 260, title: "Iterations to success by condition order",
      });
      $("order-table").replaceChildren(
        h("thead", {}, h("tr", {}, ["Condition", "Rated", "Runs", "Success", "Iterations to success", "Final distance (m)"].map((c) => h("th", {}, c)))),
        h("tbody", {}, res.order.map((o) => h("tr", { "data-condition": o.condition, "data-position": o.position },
          h("td", { class: "nowrap" }, condName(o.condition)),
          h("td", {}, o.position === 0 ? "first" : "second"),
          h("td", { class: "num" }, o.runs),
          h("td", { class: "num" }, `${o.successes} (${pct(o.success_rate)})`),
          h("td", { class: "nowrap" }, o.iterations_to_success.median === null ? "–" : `${num(o.iterations_to_success.median, 1)} (${num(o.iterations_to_success.mean, 1)})`),
          h("td", { class: "num" }, o.final_distance.median === null ? "–" : num(o.final_distance.median, 3))))));
      const tests = res.order_tests.map((t) => `${condName(t.condition)} first vs second: ${t.test.split(",")[0]}, n = ${t.n_first} + ${t.n_second}, p = ${t.p === null ? "n/a" : t.p.toFixed(3)}`);
      if (res.paired && res.paired.test) {
        tests.push(`Conditions within participants: ${res.paired.test.split(",")[0]}, n = ${res.paired.n}, mean difference ${num(res.paired.mean_difference, 1)} iterations, p = ${res.paired.p === null ? "n/a" : res.paired.p.toFixed(3)}`);
      }
      $("order-caption").textContent = `Runs without a success count as their maximum iterations (censored). Median (mean). ${tests.join(". ")}.`;
      const notes = res.notes.map((n) => h("li", {}, n));
      if (b.status === "ready") notes.push(h("li", {}, `Baseline computed in ${num(b.seconds, 1)} s with the batch runner (cached per configuration, ${b.fingerprint}).`));
      $("notes").replaceChildren(...notes);
    }

    async function load() {
      clearTimeout(timer);
      const query = new URLSearchParams();
      if (params.get("config_version")) query.set("config_version", params.get("config_version"));
      if (params.get("include_test") === "true") query.set("include_test", "true");
      const q = query.toString() ? `?${query}` : "";
      const res = await api("GET", `/studies/${encodeURIComponent(slug)}/results${q}`);
      showError(null);
      render(res);
      // Poll while the baseline computes, then refresh now and then for new participants.
      timer = setTimeout(() => load().catch(showError), res.baseline && res.baseline.status === "computing" ? POLL_MS : 15000);
    }

    const reportBase = `/api/admin/studies/${encodeURIComponent(slug)}/report`;
    $("report-zip").href = `${reportBase}.zip`;
    $("report-make").addEventListener("click", async () => {
      const button = $("report-make");
      button.disabled = true;
      $("report-status").textContent = "Drawing the figures …";
      try {
        const made = await api("GET", `/studies/${encodeURIComponent(slug)}/report`);
        const stamp = Date.now();
        $("report-figures").replaceChildren(...made.figures.map((name) => h("figure", {},
          h("a", { href: `${reportBase}/${name.replace(".png", ".svg")}`, target: "_blank", rel: "noopener" },
            h("img", { src: `${reportBase}/${name}?v=${stamp}`, alt: name, loading: "lazy" })),
          h("figcaption", {}, name.replace(".png", "")))));
        $("report-status").textContent = made.baseline_status === "ready"
          ? "Figures of the data as of now, beside the simulated raters. Click a figure for its SVG."
          : `Figures of the data as of now; the simulated-rater baseline is ${made.baseline_status}, draw again once it is ready.`;
      } catch (err) {
        $("report-status").textContent = "";
        showError(err);
      } finally {
        button.disabled = false;
      }
    });

    load().catch(showError);
  }

  const PAGES = { studies: studiesPage, participants: participantsPage, participant: participantPage, results: resultsPage };
  document.addEventListener("DOMContentLoaded", () => {
    const page = PAGES[document.body.dataset.page];
    if (page) page().catch(showError);
  });
})();
