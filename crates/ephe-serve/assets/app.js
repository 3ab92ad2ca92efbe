"use strict";
// ephe serve: both pages poll the JSON API once a second. Text goes in with textContent
// only; charts are <img> of server-drawn SVG, swapped when the run's version changes.

function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) e.textContent = String(text);
  if (cls) e.className = cls;
  return e;
}

function num(v, digits) {
  if (v === null || v === undefined || Number.isNaN(v)) return "–";
  const a = Math.abs(v);
  if (digits === undefined) digits = a >= 100 ? 1 : a >= 1 ? 3 : 4;
  return Number(v).toFixed(digits);
}

function ago(unixSeconds) {
  if (!unixSeconds) return "–";
  const s = Math.max(0, Date.now() / 1000 - unixSeconds);
  if (s < 90) return Math.round(s) + " s ago";
  if (s < 5400) return Math.round(s / 60) + " min ago";
  if (s < 172800) return Math.round(s / 3600) + " h ago";
  return Math.round(s / 86400) + " days ago";
}

function duration(s) {
  if (s === null || s === undefined) return "–";
  if (s < 120) return s.toFixed(1) + " s";
  if (s < 7200) return (s / 60).toFixed(1) + " min";
  return (s / 3600).toFixed(1) + " h";
}

function activity(a) {
  if (!a) return el("span", "–");
  if (a.state === "running") return el("span", "running (pid " + a.pid + ")", "running");
  if (a.state === "active") return el("span", "active", "active");
  return el("span", "idle", "idle");
}

function setStatus(text) {
  const s = document.getElementById("status");
  if (s) s.textContent = text;
}

function clear(node) {
  while (node.firstChild) node.removeChild(node.firstChild);
}

async function getJson(url) {
  const r = await fetch(url, { cache: "no-store", credentials: "same-origin" });
  if (r.status === 404) return { gone: true };
  if (!r.ok) throw new Error("HTTP " + r.status);
  return r.json();
}

async function pollIndex() {
  try {
    const data = await getJson("/api/runs");
    const body = document.querySelector("#runs tbody");
    clear(body);
    for (const run of data.runs || []) {
      const tr = el("tr");
      tr.dataset.id = run.id;
      const name = el("td");
      const a = el("a", run.name);
      a.href = "/run/" + encodeURIComponent(run.id);
      name.appendChild(a);
      if (run.error) name.appendChild(el("span", " (unreadable)", "invalid"));
      else if (run.warnings) name.appendChild(el("span", " (" + run.warnings + " warning(s))", "invalid"));
      tr.appendChild(name);
      tr.appendChild(el("td", run.source));
      tr.appendChild(el("td", run.method || "–"));
      tr.appendChild(el("td", run.task || "–"));
      tr.appendChild(el("td", run.generation, "num"));
      tr.appendChild(el("td", num(run.best), "num"));
      tr.appendChild(el("td", ago(run.updated)));
      const st = el("td");
      st.appendChild(activity(run.activity));
      tr.appendChild(st);
      body.appendChild(tr);
    }
    document.getElementById("empty").hidden = (data.runs || []).length > 0;
    setStatus((data.runs || []).length + " run(s), updated " + new Date().toLocaleTimeString());
  } catch (e) {
    setStatus("cannot reach the server (" + e.message + "); retrying");
  }
}

let shownVersion = -1;

function fact(tbody, label, value) {
  const tr = el("tr");
  tr.appendChild(el("th", label));
  const td = el("td", value);
  tr.appendChild(td);
  tbody.appendChild(tr);
}

async function pollRun() {
  const id = decodeURIComponent(location.pathname.split("/").pop());
  try {
    const run = await getJson("/api/run/" + encodeURIComponent(id));
    if (run.gone) {
      setStatus("this run is gone (deleted or moved)");
      return;
    }
    document.getElementById("title").textContent = run.name;
    document.title = "ephe: " + run.name;
    const err = document.getElementById("error");
    err.hidden = !run.error;
    err.textContent = run.error || "";
    const warnings = document.getElementById("warnings");
    clear(warnings);
    for (const w of run.warnings || []) warnings.appendChild(el("li", w));

    const facts = document.querySelector("#facts tbody");
    clear(facts);
    fact(facts, "kind", run.source);
    fact(facts, "method", run.method || "–");
    if (run.task) fact(facts, "task", run.task);
    fact(facts, run.kind === "experiment" ? "generations (all jobs)" : "generations", run.generation);
    if (run.kind === "experiment") fact(facts, "runs per method", run.runs_per_method);
    fact(facts, "best return", num(run.best));
    const last = (run.curve || [])[run.curve.length - 1];
    if (last) {
      fact(facts, "last iteration", last.iteration + ": mean " + num(last.mean) + ", max " + num(last.max) +
        (last.std !== null && last.std !== undefined ? ", mean std " + num(last.std) : ""));
    }
    if (run.population) fact(facts, "population", run.population);
    fact(facts, "episode time", run.episode_seconds ? num(run.episode_seconds, 3) + " s (mean of the last journaled)" : "–");
    fact(facts, "time per generation", run.generation_seconds ? duration(run.generation_seconds) + " (measured while serving)" : "–");
    if (run.budget) fact(facts, "budget", run.budget + " generations");
    if (run.drive) fact(facts, "budget", "this drive: --generations " + run.drive.generations +
      ", running for " + duration(run.drive.running_seconds));
    fact(facts, "time left", run.finished ? "none: finished"
      : run.seconds_left !== null && run.seconds_left !== undefined ? duration(run.seconds_left)
      : (run.budget || run.drive ? "measuring… (two generations seen while serving)"
        : "unknown (no generation budget in the run's files)"));
    fact(facts, "last update", ago(run.updated));
    const st = el("tr");
    st.appendChild(el("th", "state"));
    const std = el("td");
    std.appendChild(activity(run.activity));
    st.appendChild(std);
    facts.appendChild(st);

    const charts = document.getElementById("charts");
    if (run.version !== shownVersion) {
      for (const name of run.charts || []) {
        let img = document.getElementById("chart-" + name);
        if (!img) {
          img = el("img");
          img.id = "chart-" + name;
          img.alt = name + " chart";
          charts.appendChild(img);
        }
        const url = "/api/run/" + encodeURIComponent(run.id) + "/chart/" + name + "?v=" + run.version;
        // Swap only once the new image has loaded, so the chart never blinks.
        const next = new Image();
        next.onload = () => { img.src = url; img.dataset.version = String(run.version); };
        next.src = url;
      }
      shownVersion = run.version;
    }

    const section = document.getElementById("candidates-section");
    const cands = run.candidates || [];
    section.hidden = cands.length === 0;
    if (cands.length) {
      document.getElementById("candidates-title").textContent =
        "generation " + run.pending_generation + " in progress: " +
        cands.filter(c => c.status === "returned").length + " of " + cands.length + " returned";
      const body = document.querySelector("#candidates tbody");
      clear(body);
      for (const c of cands) {
        const tr = el("tr");
        tr.appendChild(el("td", c.id, "num"));
        tr.appendChild(el("td", c.status, c.status.replace(" ", "-")));
        tr.appendChild(el("td", num(c.return), "num"));
        tr.appendChild(el("td", c.attempts ? c.attempts + (c.attempts > 1 ? " (" + (c.attempts - 1) + " retries)" : "") : "–", "num"));
        tr.appendChild(el("td", c.seconds !== null && c.seconds !== undefined ? num(c.seconds, 3) : "–", "num"));
        tr.appendChild(el("td", c.reason || ""));
        body.appendChild(tr);
      }
    }
    setStatus("iteration " + run.iteration + ", updated " + new Date().toLocaleTimeString());
  } catch (e) {
    setStatus("cannot reach the server (" + e.message + "); retrying");
  }
}

function start() {
  const page = document.body.dataset.page;
  const poll = page === "run" ? pollRun : pollIndex;
  poll();
  setInterval(poll, 1000);
}

document.addEventListener("DOMContentLoaded", start);
