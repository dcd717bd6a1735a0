"""The viewer's page: one HTML document with inline CSS and JavaScript."""

from __future__ import annotations

import base64
import hashlib

__all__ = ["PAGE_HTML", "PAGE_CSP"]

_CSS = """
body { font-family: system-ui, sans-serif; background: #20242a; color: #eee; margin: 0; }
main { max-width: 720px; margin: 0 auto; padding: 24px; text-align: center; }
h1 { font-size: 1.4em; font-weight: 600; }
#stage { background: #000; display: flex; justify-content: center; align-items: center;
         min-height: 300px; border-radius: 6px; }
video { max-width: 100%; width: 480px; background: #000; }
.buttons { margin: 18px 0; display: flex; gap: 14px; justify-content: center; }
button { font-size: 1.1em; padding: 10px 22px; border-radius: 6px; border: 2px solid #888;
         background: #333a44; color: #fff; cursor: pointer; }
button:disabled { opacity: .4; cursor: default; }
button:focus-visible { outline: 3px solid #ffd24d; outline-offset: 2px; }
#real { border-color: #5cb85c; } #synthetic { border-color: #d9534f; }
kbd { border: 1px solid #999; border-radius: 3px; padding: 0 5px; font-size: .9em; }
#status { min-height: 1.5em; color: #ccc; }
#error { color: #ff8a80; min-height: 1.2em; }
.hidden { display: none; }
progress { width: 60%; }
"""

_JS = r"""
(function () {
  "use strict";
  const $ = (id) => document.getElementById(id);
  const video = $("clip"), status = $("status"), error = $("error");
  const KEY = "vsynth-turing-viewer";
  let viewer = sessionStorage.getItem(KEY), clip = null, total = 0, busy = false;
  let ready = false, watched = false, replays = 0, t0 = 0;

  async function api(path, body) {
    let r;
    try {
      r = await fetch(path, {method: "POST", headers: {"Content-Type": "application/json"},
                             body: JSON.stringify(body), credentials: "same-origin"});
    } catch (e) {
      return {status: 0, data: {error: "cannot reach the server"}};
    }
    let data = {};
    try { data = await r.json(); } catch (e) { data = {error: "bad reply from server"}; }
    return {status: r.status, data: data};
  }
  function show(which) {
    for (const id of ["intro", "trial", "done"]) $(id).classList.toggle("hidden", id !== which);
  }
  function setAnswerable(on) {
    ready = on;
    $("real").disabled = !on; $("synthetic").disabled = !on;
    status.textContent = on ? "Real or synthetic?" : "Watch the clip\u2026";
  }
  let starting = false;
  async function start() {
    if (starting) return;
    starting = true; error.textContent = "";
    if (!viewer) {
      const r = await api("/api/start", {});
      if (r.status !== 200) { error.textContent = r.data.error || "cannot start";
                              starting = false; return; }
      viewer = r.data.viewer; sessionStorage.setItem(KEY, viewer);
    }
    show("trial");
    await next();
  }
  async function next() {
    const r = await api("/api/next", {viewer: viewer});
    if (r.status === 403) { sessionStorage.removeItem(KEY); viewer = null; show("intro");
                            starting = false; error.textContent = r.data.error; return; }
    if (r.status !== 200) { error.textContent = r.data.error || "server error"; return; }
    total = r.data.total;
    $("progress").max = total; $("progress").value = r.data.position;
    $("count").textContent = "Clip " + Math.min(r.data.position + 1, total) + " of " + total;
    if (r.data.done) { finish(r.data.total); return; }
    clip = r.data.clip; watched = false; replays = 0;
    setAnswerable(false);
    video.dataset.clip = clip;
    video.src = r.data.url;
    t0 = performance.now();
    video.play().catch(() => {});
    $("replay").focus();
  }
  function finish(n) {
    show("done");
    $("thanks").textContent = "Thank you! Your " + n + " answers have been recorded.";
    sessionStorage.removeItem(KEY);
    $("thanks").focus();
  }
  async function answer(a) {
    if (!ready || busy || !clip) return;
    busy = true; setAnswerable(false); error.textContent = "";
    const body = {viewer: viewer, clip: clip, answer: a, replays: replays, watched: watched,
                  elapsed_ms: Math.max(0, Math.round(performance.now() - t0))};
    const r = await api("/api/answer", body);
    busy = false;
    if (r.status === 200 || r.status === 409) {
      if (r.status === 409) error.textContent = r.data.error;
      await next();
    } else {
      error.textContent = (r.data.error || "could not record the answer") + " \u2014 try again";
      setAnswerable(true);
    }
  }
  function replay() {
    if (!clip) return;
    replays += 1; video.currentTime = 0; video.play().catch(() => {});
  }
  video.addEventListener("ended", () => { watched = true; setAnswerable(true); });
  video.addEventListener("error", () => {
    error.textContent = "This browser cannot play the clip; answer if you saw it.";
    setAnswerable(true);
  });
  video.addEventListener("contextmenu", (e) => e.preventDefault());
  $("start").addEventListener("click", start);
  $("real").addEventListener("click", () => answer("real"));
  $("synthetic").addEventListener("click", () => answer("synthetic"));
  $("replay").addEventListener("click", replay);
  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const k = e.key.toLowerCase();
    // Enter or Space on a focused button is that button's click: leave it to the browser.
    if (e.target instanceof HTMLButtonElement && (k === "enter" || k === " ")) return;
    if (!$("intro").classList.contains("hidden")) {
      if (k === "enter" || k === " ") { e.preventDefault(); start(); }
      return;
    }
    if ($("trial").classList.contains("hidden")) return;
    if (k === "r") { e.preventDefault(); answer("real"); }
    else if (k === "s") { e.preventDefault(); answer("synthetic"); }
    else if (k === " " || k === "spacebar") { e.preventDefault(); replay(); }
  });
  $("start").focus();
})();
"""

_BODY = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="referrer" content="no-referrer">
<title>Real or synthetic?</title>
<style>{css}</style>
</head>
<body>
<main>
<h1>Real or synthetic?</h1>
<section id="intro">
  <p>You will see a series of short silent clips of a talking face; the eyes and everything
  above them are hidden. Some clips are real recordings and some are synthetic.
  For each clip, say which you think it is.</p>
  <p><kbd>R</kbd> real &nbsp; <kbd>S</kbd> synthetic &nbsp; <kbd>Space</kbd> replay</p>
  <button id="start" type="button">Start (Enter)</button>
</section>
<section id="trial" class="hidden" aria-labelledby="count">
  <p id="count" aria-live="polite"></p>
  <progress id="progress" value="0" max="1"></progress>
  <div id="stage"><video id="clip" muted playsinline preload="auto"
    disablepictureinpicture disableremoteplayback
    controlslist="nodownload noplaybackrate noremoteplayback"
    aria-label="clip to judge"></video></div>
  <p id="status" aria-live="polite"></p>
  <div class="buttons">
    <button id="real" type="button" disabled>Real <kbd>R</kbd></button>
    <button id="replay" type="button">Replay <kbd>Space</kbd></button>
    <button id="synthetic" type="button" disabled>Synthetic <kbd>S</kbd></button>
  </div>
</section>
<section id="done" class="hidden">
  <p id="thanks" tabindex="-1" aria-live="polite"></p>
  <p>You may close this page.</p>
</section>
<p id="error" role="alert"></p>
<noscript><p>This page needs JavaScript.</p></noscript>
</main>
<script>{js}</script>
</body>
</html>
"""


def _sha(s: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(s.encode()).digest()).decode() + "'"


PAGE_HTML = _BODY.replace("{css}", _CSS).replace("{js}", _JS).encode()
PAGE_CSP = ("default-src 'none'; media-src 'self'; connect-src 'self'; "
            f"script-src {_sha(_JS)}; style-src {_sha(_CSS)}; base-uri 'none'; "
            "form-action 'none'; frame-ancestors 'none'")
